"""``go2-safety bench pipeline``: frame -> command latency on a shipped recording.

Every frame of the recording goes through the whole chain as in the live system: JPEG
decode, segmentation, grid, flow (perception), the Poisson h slices, the planner, and the
bridge: the command is submitted to a :class:`bridge.Go2Link`, which publishes the ``Move``
over loopback Zenoh to a :class:`bridge.SimGo2`; the clock stops when the simulated robot
has received it. The first pass warms caches and the solver's warm start; later passes are
timed. Keys: ``median_ms``, ``p99_ms`` (end to end), ``stages`` (per-stage medians).
"""

from __future__ import annotations

import time

import numpy as np

from go2_safety.config import Config
from go2_safety.errors import BridgeError, InputError
from go2_safety.experiment.dodgeball import loopback_endpoint
from go2_safety.experiment.pipeline import Pipeline
from go2_safety.experiment.replay import CAMERA_TOPIC, POSE_TOPIC, _image_payload, replay_config
from go2_safety.recording import RecordingReader, pose_to_xyyaw


def bench_pipeline(config: Config, recording: str, controller: str = "mpc-dcbf", repeat: int = 2,
                   compare_threads: int | None = 2) -> dict:
    """The latency figures with ``config`` as given; with ``compare_threads`` the same run
    repeated with the Poisson solver on that many threads (key ``poisson_threads_N``)."""
    result = _bench_once(config, recording, controller, repeat)
    if compare_threads and compare_threads != config.poisson.threads:
        other = config.model_copy(update={"poisson": config.poisson.model_copy(update={"threads": compare_threads})})
        alt = _bench_once(other, recording, controller, repeat)
        result[f"poisson_threads_{compare_threads}"] = {k: alt[k] for k in ("median_ms", "p99_ms", "stages")}
    result["poisson_threads"] = config.poisson.threads
    return result


def _bench_once(config: Config, recording: str, controller: str, repeat: int) -> dict:
    from bridge import Go2Link, ManualClock, SimGo2

    if repeat < 2:
        raise InputError(f"repeat must be >= 2 (the first pass warms up), got {repeat}")
    reader = RecordingReader(recording)
    cfg = replay_config(config, reader, CAMERA_TOPIC)
    msgs = list(reader.messages([CAMERA_TOPIC, POSE_TOPIC]))
    ep = loopback_endpoint()
    bcfg = cfg.bridge.model_copy(update={"listen": (), "connect": (ep,)})
    clock = ManualClock(0.0)
    stages: dict[str, list[float]] = {}
    total: list[float] = []
    with SimGo2(bcfg, endpoint=ep, clock=clock) as sim, Go2Link(bcfg, clock=clock, connect=(ep,)) as link:
        deadline = time.monotonic() + 10.0
        while not link.peer_connected:
            if time.monotonic() > deadline:
                raise BridgeError("bench pipeline: the link did not discover the simulated robot in 10 s")
            time.sleep(0.005)
        sim.dynamics.t = clock.now()
        for rep in range(repeat):
            pipeline = Pipeline(cfg, controller)
            pose = tuple(float(v) for v in cfg.arena.goal) + (0.0,)
            t_offset = rep * (msgs[-1].stamp + 1.0)
            for msg in msgs:
                if msg.topic == POSE_TOPIC:
                    pose = pose_to_xyyaw(msg.message)
                    continue
                t = msg.stamp + t_offset
                step = max(t - clock.now(), 1e-6)  # keep the robot state fresh (not timed)
                seq = link.state_seq + 1
                clock.advance(step)
                sim.advance(step)
                if not link.wait_state(seq, 2.0):
                    raise BridgeError("bench pipeline: no robot state from the simulated robot within 2 s")
                target = sim.received
                w0 = time.perf_counter()
                cmd = pipeline.step(t, _image_payload(msg), pose)
                w1 = time.perf_counter()
                link.submit(float(cmd.u[0]), float(cmd.u[1]), stamp=t)
                sent = len(link.tick(t))
                ok = sim.wait_received(target + sent, 2.0)
                w2 = time.perf_counter()
                if not ok:
                    raise BridgeError("bench pipeline: the simulated robot did not receive the command within 2 s")
                if rep == 0:
                    continue
                for k, v in cmd.timings_ms.items():
                    if k != "total":
                        stages.setdefault(k, []).append(v)
                stages.setdefault("bridge", []).append((w2 - w1) * 1e3)
                total.append((w2 - w0) * 1e3)
    arr = np.asarray(total)
    return {
        "recording": recording, "controller": controller, "frames": int(arr.size),
        "median_ms": float(np.median(arr)), "p99_ms": float(np.percentile(arr, 99)),
        "max_ms": float(arr.max()), "mean_ms": float(arr.mean()),
        "stages": {k: float(np.median(v)) for k, v in stages.items()},
        "stages_p99": {k: float(np.percentile(v, 99)) for k, v in stages.items()},
        "target_p99_ms": 1000.0 / 60.0,
    }
