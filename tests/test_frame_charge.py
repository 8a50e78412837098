"""The simulated loop's CPU-time charge (``latency.compute: cpu``) counts a parallel region of
the pipeline at its slowest thread: a step whose two threads each burn ~40 ms of CPU at once is
charged ~40 ms, as on a computer with two free cores, not the ~80 ms the process used.
CPU time, so the machine's load does not change the figure (tolerance: the clocks' granularity
and the step's own overhead)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from _cpu import burn_cpu
from go2_safety.config.latency import LatencyConfig
from go2_safety.experiment.frame_loop import FrameProcessor
from go2_safety.experiment.timeline import FrameTiming, PoseHistory
from poisson_h.workers import Workers


class _Source:
    def on_frame(self, stamp, jpeg):
        pass

    def pose_at(self, stamp):
        return SimpleNamespace(pose=(1.0, 2.0, 0.0), stamp=stamp)


class _Pipeline:
    """A pipeline step that runs one 2-thread region, each thread burning ``burn_s`` of CPU."""

    def __init__(self, threads: int, burn_s: float) -> None:
        self.workers, self.burn_s = Workers(threads), burn_s
        self.planning = SimpleNamespace(field=None, field_stamp=-np.inf)

    def step(self, stamp, jpeg, pose, now=None, received=None, plan=True):
        self.workers.run(lambda slot, stride: burn_cpu(self.burn_s), self.workers.threads)
        return SimpleNamespace(u=np.zeros(2), timings_ms={"total": 0.0})


def _charged(threads: int) -> tuple[float, tuple[float, ...]]:
    truth = PoseHistory()
    truth.add(0.0, (1.0, 2.0, 0.0))
    pipeline = _Pipeline(threads, 0.04)
    proc = FrameProcessor(_Source(), pipeline, truth, LatencyConfig(compute="cpu"))
    ft = FrameTiming(0, 0.0, 0.02)
    assert proc.begin(ft, b"", 0.02) is not None
    return ft.compute, pipeline.workers.last_thread_cpu_s


def test_a_two_thread_region_is_charged_its_slowest_thread():
    one, cpu1 = _charged(1)
    two, cpu2 = _charged(2)
    assert len(cpu1) == 1 and len(cpu2) == 2 and min(cpu2) >= 0.04
    assert 0.04 <= one <= 0.055          # one thread: its 40 ms
    assert max(cpu2) <= two <= max(cpu2) + 0.015   # two threads at once: the slowest, not the ~80 ms sum
    assert two <= sum(cpu2) - 0.03
