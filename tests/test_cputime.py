"""The critical-path CPU clocks of :mod:`go2_safety.cputime` against hand-computed regions."""

from __future__ import annotations

import threading
import time

from _cpu import burn_cpu
from go2_safety import cputime


def _still_clocks(monkeypatch) -> None:
    """The OS clocks held still, so that only the regions' bookkeeping moves the critical clocks
    (the process clock also runs for the other threads a test session leaves running)."""
    monkeypatch.setattr(time, "process_time", lambda: 100.0)
    monkeypatch.setattr(time, "thread_time", lambda: 50.0)


def test_a_region_counts_once_at_its_slowest_thread(monkeypatch):
    """Caller 2 ms, helpers 5 ms and 1 ms: 2 + 5 + 1 - 5 = 3 ms less on the process clock, and the
    caller waited 5 - 2 = 3 ms for the slowest (tolerance 50 us)."""
    _still_clocks(monkeypatch)
    p0, t0 = cputime.critical_process_time(), cputime.critical_thread_time()
    cputime.record_parallel(0.002, (0.005, 0.001))
    p1, t1 = cputime.critical_process_time(), cputime.critical_thread_time()
    assert abs((p0 - p1) - 0.003) < 5e-5  # subtracted from the process clock
    assert abs((t1 - t0) - 0.003) < 5e-5  # added to the calling thread's clock


def test_no_helpers_changes_nothing(monkeypatch):
    _still_clocks(monkeypatch)
    p0 = cputime.critical_process_time()
    cputime.record_parallel(0.004, ())
    assert abs(cputime.critical_process_time() - p0) < 5e-5


def test_real_threads_a_region_is_charged_its_slowest_thread():
    """Two threads burn 40 ms and 60 ms of CPU at once: the process clock moves by about
    100 ms, the critical one by about 60 ms (the region's slowest thread), whatever the
    machine's load (CPU time, not wall time; tolerance: the clocks' 1-2 ms granularity)."""
    out: list[float] = []
    helper = threading.Thread(target=lambda: out.append(burn_cpu(0.06)))
    c0, p0 = cputime.critical_process_time(), time.process_time()
    helper.start()
    mine = burn_cpu(0.04)
    helper.join()
    cputime.record_parallel(mine, out)
    critical, used = cputime.critical_process_time() - c0, time.process_time() - p0
    assert used >= mine + out[0] - 0.002
    assert abs(critical - (used - mine - out[0] + max(mine, out[0]))) < 5e-5
    assert 0.058 <= critical <= used - 0.035
