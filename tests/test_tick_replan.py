"""``controller.replan: tick``: the planner at every command tick between frames (the authors'
Go2 code re-solves its MPC on a 4 ms timer from the newest OptiTrack pose on the newest h).

References: hand-computed tick and frame times (which field each tick may use, which tick
carries which plan), and the single integrator's own constraint xi_0 = x_k (a plan starts at
the pose it was given)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from go2_safety.config import load_config
from go2_safety.config.latency import LatencyConfig
from go2_safety.experiment.frame_loop import FrameJob, TickPlanner
from go2_safety.experiment.stages import CommandMsg
from go2_safety.experiment.timeline import FrameTiming
from go2_safety.pose.types import PoseSample
from _cpu import burn_cpu

ROOT = Path(__file__).resolve().parents[1]


class _Source:
    """A pose source whose estimate for t is (t, 0, 0): the plan's pose names its tick."""

    def pose_at(self, t):
        return PoseSample(t, t, 0.0, 0.0, "test")


class _Planning:
    """Records what each plan was asked with; ``burn_s`` of CPU per plan."""

    def __init__(self, burn_s=0.0):
        self.calls, self.burn_s = [], burn_s

    def plan(self, field, field_stamp, pose, now):
        if self.burn_s:
            burn_cpu(self.burn_s)
        self.calls.append((field, field_stamp, pose[0], now))
        return CommandMsg(field_stamp, np.array([now, 0.0]), "solved", 0.1, np.zeros((0, 2)), 0.0, {})


class _Pipeline:
    def __init__(self, planning):
        self.planning = planning


def _job(ready, field, stamp):
    ft = FrameTiming(0, stamp, stamp)
    ft.ready = ready
    cmd = CommandMsg(stamp, np.zeros(2), "field", float("nan"), np.zeros((0, 2)), 0.0, {})
    return FrameJob(ft, cmd, (0.0, 0.0, 0.0), stamp, (0.0, 0.0, 0.0), 0.0, field, stamp)


def test_each_tick_plans_on_the_newest_field_done_by_then_and_the_next_tick_sends_it():
    planning = _Planning()
    tp = TickPlanner(_Source(), _Pipeline(planning), LatencyConfig(compute="budget"))
    tp.field_ready(_job(0.030, "A", 0.0))       # frame 0's h done at 30 ms
    tp.field_ready(_job(0.047, "B", 1 / 60))    # frame 1's h done at 47 ms
    sent = [tp.tick(round(0.01 * m, 10)) for m in range(7)]
    # tick m plans at 10 m ms from the pose for that instant, on the newest field done by then
    assert [(c[0], c[3]) for c in planning.calls] == [
        (None, 0.0), (None, 0.01), (None, 0.02), ("A", 0.03), ("A", 0.04), ("B", 0.05), ("B", 0.06)]
    assert [c[2] for c in planning.calls] == [c[3] for c in planning.calls]  # the pose for the tick
    # nothing at tick 0; from then on each tick sends the plan made one tick before
    assert sent[0] is None
    assert [j.t for j in sent[1:]] == [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
    assert tp.effective is sent[-1] and tp.pending.t == 0.06


def test_a_plan_longer_than_a_tick_goes_out_when_done_and_the_planner_skips_ticks_while_busy():
    planning = _Planning(burn_s=0.015)  # 15 ms of CPU per plan > the 10 ms tick
    tp = TickPlanner(_Source(), _Pipeline(planning), LatencyConfig(compute="cpu"))
    tp.field_ready(_job(0.0, "A", 0.0))
    sent = [tp.tick(round(0.01 * m, 10)) for m in range(5)]
    # planned at 0 (busy until >= 15 ms): tick 10 ms sends nothing and does not plan; tick 20 ms
    # sends it and plans; tick 30 ms is busy again; tick 40 ms sends the plan of 20 ms
    assert [c[3] for c in planning.calls] == [0.0, 0.02, 0.04]
    assert [None if j is None else j.t for j in sent] == [None, None, 0.0, None, 0.02]
    assert all(j.ready - j.t >= 0.014 for j in sent if j is not None)


def test_a_frame_that_only_updates_h_then_plans_start_at_the_pose_they_are_given():
    """PlanningStage.step(plan=False) keeps the field and commands nothing; plan() from two poses
    gives two plans, each starting at its own pose (xi_0 = x_k)."""
    from go2_safety.experiment.pipeline import Pipeline
    from go2_safety.experiment.replay import replay_config
    from go2_safety.recording import RecordingReader, open_recording
    from perception.sources.mcap import McapSource

    shipped = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"
    base = load_config(ROOT / "configs" / "sim.yaml")
    cfg = replay_config(base.replace(controller=base.controller.replace(replan="tick")),
                        RecordingReader(shipped), "/camera/image")
    pipe = Pipeline(cfg)
    frames = [raw for _, raw in zip(range(3), McapSource(open_recording(shipped)))]
    for k, raw in enumerate(frames):
        cmd = pipe.step(k / 60, raw.payload, (1.75, 2.75, 0.0), plan=False)
        assert cmd.status == "field" and not cmd.fresh and not np.any(cmd.u)
    assert pipe.planning.field_stamp == pytest.approx(2 / 60)
    plans = []
    for k, pose in enumerate([(1.75, 2.75, 0.0), (1.70, 2.60, 0.0)]):
        cmd = pipe.planning.plan(pipe.field, pipe.planning.field_stamp, pose, 2 / 60 + 0.01 * (k + 1))
        assert cmd.fresh, cmd.status
        assert cmd.capture_stamp == pytest.approx(2 / 60)  # the frame the field came from
        plans.append(cmd.plan)
    assert np.allclose(plans[0][0], (1.75, 2.75), atol=1e-6) and np.allclose(plans[1][0], (1.70, 2.60), atol=1e-6)
    # a field older than camera.stale_s is no ground to plan on: zero
    late = pipe.planning.plan(pipe.field, pipe.planning.field_stamp, (1.75, 2.75, 0.0), 2 / 60 + cfg.camera.stale_s + 0.01)
    assert late.status == "stale" and not np.any(late.u)
    none = pipe.planning.plan(None, -np.inf, (1.75, 2.75, 0.0), 0.5)
    assert none.status == "stale" and none.capture_stamp == 0.5


@pytest.mark.network
def test_closed_loop_plans_at_every_move_tick(tmp_path):
    """One simulated second under replan: tick: a command per Move tick (bridge.rate_hz), on the
    10 ms tick grid, more than one per frame, most of them fresh plans."""
    from go2_safety.experiment.dodgeball import run_trial
    from go2_safety.recording import RecordingReader
    from go2_safety.scene import load_scenario

    base = load_config(ROOT / "configs" / "sim.yaml")
    cfg = base.replace(controller=base.controller.replace(replan="tick"),
                       latency=base.latency.replace(compute="budget", compute_budget_s=0.012))
    scenario = load_scenario(ROOT / "configs" / "scenarios" / "dodgeball.yaml")
    res = run_trial(cfg, scenario, "mpc-dcbf", duration_s=1.0, mcap_path=tmp_path / "t.mcap")
    reader = RecordingReader(res.mcap)
    cmds = [m for m in reader.messages(["/planner/command"])]
    images = reader.channels()["/camera/image"].count
    period = 1.0 / cfg.bridge.rate_hz
    assert 0.9 * cfg.bridge.rate_hz <= len(cmds) <= cfg.bridge.rate_hz and len(cmds) > images
    t = np.array([m.stamp for m in cmds])
    assert np.allclose(np.round(t / period) * period, t, atol=1e-6)  # on the tick grid
    fresh = [m.message["status"] in ("solved", "slack") for m in cmds]
    assert sum(fresh) >= 0.8 * len(cmds)
    assert res.log.summary()["statuses"].get("solved", 0) > 0
