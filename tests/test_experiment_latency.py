"""The closed loop charges the lab's latencies: camera, pipeline compute, Move ticks.

A command computed from frame k must reach the simulated Go2 (over the real Zenoh wire) no
earlier than frame k's capture time + the camera latency + the compute charged for frame k,
and no later than the bridge's next Move tick (``bridge.rate_hz``, as the live guard streams
them) after it is handed over. Each frame's command is tagged by
the frame index (the planner's output replaced by vx = 0.004 (k + 1) m/s after the real pipeline
ran), and the Go2's receive times come from its own request listener.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bridge.requests import Api, parse_move
from go2_safety.config import load_config
from go2_safety.experiment.dodgeball import run_trial
from go2_safety.experiment.timeline import FrameQueue, boundaries
from go2_safety.scene import ScenarioConfig

ROOT = Path(__file__).resolve().parents[1]
STEP = 0.004  # [m/s] per frame index


def _tagged_trial(config, duration_s=1.0):
    received: list[tuple[float, float]] = []  # (t_recv [s], body vx [m/s]) of every Move
    used_poses: dict[int, tuple] = {}

    def fault(ctx):
        if ctx.k != 0:
            return
        ctx.sim.add_listener(lambda req, t: received.append((t, parse_move(req)[0]))
                             if req.header.identity.api_id == Api.MOVE else None)
        real = ctx.pipeline.step

        def tagged(stamp, image, pose, now=None, received=None, plan=True):
            cmd = real(stamp, image, pose, now=now, received=received, plan=plan)
            k = int(round(stamp * config.camera.fps))
            used_poses[k] = tuple(pose)
            return type(cmd)(cmd.capture_stamp, np.array([STEP * (k + 1), 0.0]), "solved", cmd.h, cmd.plan, 0.0,
                             cmd.timings_ms)
        ctx.pipeline.step = tagged

    res = run_trial(config, ScenarioConfig(), "mpc-dcbf", duration_s=duration_s, fault=fault)
    return res, received, used_poses


@pytest.mark.network
@pytest.mark.parametrize("compute, queue", [("cpu", 4), ("budget", 1)])
def test_a_command_reaches_the_robot_no_earlier_than_capture_plus_latencies(compute, queue):
    cfg = load_config(ROOT / "configs" / "sim.yaml")
    # budget: 30 ms per frame, longer than the 16.7 ms frame period, so frames queue up and are dropped
    cfg = cfg.replace(latency=cfg.latency.replace(
        compute=compute, compute_budget_s=0.030, frame_queue=queue, camera_s=0.020))
    res, received, _ = _tagged_trial(cfg)
    frames = {f.k: f for f in res.timings}
    dt = 1.0 / cfg.camera.fps
    tick = 1.0 / cfg.bridge.rate_hz  # 10 ms: Move ticks between the 16.7 ms captures
    seen = set()
    for t_recv, vx in received:
        k = int(round(vx / STEP)) - 1
        # the bridge rotates into the body frame with the pose source's (slightly noisy) yaw
        if k < 0 or abs(vx - STEP * (k + 1)) > 1e-4:
            continue  # Move(0, 0, 0) of a stop
        if k in seen:
            continue  # the bridge streams the latest command on every tick: its first receipt counts
        f = frames[k]
        assert f.ready is not None and not f.dropped
        charged = 0.030 if compute == "budget" else f.compute
        assert f.compute == pytest.approx(charged)
        assert t_recv >= f.capture + 0.020 + charged - 1e-9, (k, t_recv, f)
        assert t_recv <= f.ready + tick + 1e-9, (k, t_recv, f)  # out on the next Move tick
        assert f.sent == pytest.approx(np.ceil(f.ready / tick - 1e-9) * tick)  # the first tick at or after ready
        seen.add(k)
    assert len(seen) >= 15
    if compute == "budget":
        # one frame every 30 ms is processed (newest wins), the rest are dropped: exact and reproducible
        done = [f for f in res.timings if f.ready is not None]
        starts = np.diff([f.start for f in done])
        assert np.all(starts >= 0.030 - 1e-9) and np.all(starts <= 0.030 + dt + 1e-9)
        assert sum(f.dropped for f in res.timings) > 0.3 * len(res.timings)


def test_boundaries_merge_captures_and_ticks():
    b = boundaries(0.05, 1 / 60, 0.01)
    times = [round(t, 9) for t, _, _ in b]
    assert times == sorted(set(times))
    caps = [k for _, k, _ in b if k is not None]
    assert caps == [0, 1, 2]
    ticks = [round(t, 9) for t, _, tick in b if tick]
    assert ticks == [0.0, 0.01, 0.02, 0.03, 0.04]
    assert (0.0, 0, True) == b[0]


def test_frame_queue_drops_the_oldest():
    q = FrameQueue(2)
    assert q.push(1) is None and q.push(2) is None
    assert q.push(3) == 1
    assert [q.pop(), q.pop()] == [2, 3] and len(q) == 0
    q1 = FrameQueue(1)
    q1.push("a")
    assert q1.push("b") == "a" and q1.pop() == "b"  # newest wins
