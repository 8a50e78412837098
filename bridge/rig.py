"""The loopback fault rig: a simulated Go2 (real time) with ``go2-safety guard`` beside it.

``go2-safety bench faults`` (:mod:`go2_safety.experiment.faultbench`) and the guard's and
live run's stop tests build the same rig: free loopback endpoints for the robot and the
guard (:func:`rig_config`), the robot and the guard started together with a record of
every request the robot received (:func:`robot_and_guard`, :class:`ReceivedRequests`), a
planner in another process (:func:`planner_probe`) or a thread streaming commands through
a :class:`bridge.guard_client.GuardClient` (:func:`stream_commands`).

Times are this host's ``time.monotonic()`` [s].
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from bridge.guard import Guard
from bridge.requests import Api, parse_move
from bridge.sim import SimGo2
from bridge.transport import loopback_endpoint
from go2_safety.config.bridge import BridgeConfig, GuardConfig

ROOT = Path(__file__).resolve().parents[1]


def rig_config(**kw) -> BridgeConfig:
    """A bridge config whose robot and guard endpoints are free loopback ports (``kw``: other fields)."""
    gep = loopback_endpoint()
    return BridgeConfig(connect=(loopback_endpoint(),), guard=GuardConfig(listen=(gep,), connect=(gep,)), **kw)


class ReceivedRequests:
    """Every request the simulated robot received: ``items`` of (monotonic [s], api id, Move
    (vx, vy, vyaw) or None), appended on Zenoh's thread."""

    def __init__(self, sim: SimGo2) -> None:
        self.items: list[tuple[float, int, tuple | None]] = []
        self._lock = threading.Lock()
        sim.add_listener(self._on)

    def _on(self, req, _t) -> None:
        api = req.header.identity.api_id
        with self._lock:
            self.items.append((time.monotonic(), api, parse_move(req) if api == Api.MOVE else None))

    def after(self, t: float) -> list[tuple[float, int, tuple | None]]:
        """The requests received after t [s], oldest first."""
        with self._lock:
            return [it for it in self.items if it[0] > t]

    def first(self, t: float, api: int) -> float | None:
        """When the first request of kind ``api`` after t arrived (None: none yet)."""
        return next((it[0] for it in self.after(t) if it[1] == api), None)

    def still_since(self, t: float) -> float | None:
        """Receipt time of the Move(0,0,0) after t from which on every Move is zero (None: none yet)."""
        moves = [it for it in self.after(t) if it[1] == Api.MOVE]
        moving = [i for i, it in enumerate(moves) if it[2] != (0.0, 0.0, 0.0)]
        first = moving[-1] + 1 if moving else 0
        return moves[first][0] if first < len(moves) else None


def streamed_moves(guard: Guard, seen: ReceivedRequests) -> int:
    """Moves the robot received since the guard last resumed streaming (0 while it is stopped)."""
    resumes = guard.events.of_kind("resume")
    if guard.link.stop_reason is not None or not resumes:
        return 0
    return sum(it[1] == Api.MOVE for it in seen.after(resumes[-1].t))


@contextlib.contextmanager
def robot_and_guard(bcfg: BridgeConfig, **guard_kw) -> Iterator[tuple[SimGo2, Guard, ReceivedRequests]]:
    """The simulated Go2 listening on ``bcfg.connect[0]`` and the guard connected to it, both
    started; yields (sim, guard, the robot's received requests). ``guard_kw``: to :class:`Guard`."""
    with SimGo2(bcfg, endpoint=bcfg.connect[0]) as sim, \
            Guard(bcfg, robot_listen=(), robot_connect=bcfg.connect, **guard_kw) as guard:
        seen = ReceivedRequests(sim)
        sim.start()
        guard.start()
        yield sim, guard, seen


def planner_probe(bcfg: BridgeConfig, vx: float = 0.4) -> subprocess.Popen:
    """``python -m bridge.planner_probe``: a planner process that arms the guard at
    ``bcfg.guard.connect[0]`` and streams ``vx`` [m/s]; returned once it is armed
    (RuntimeError, with its stderr, if it does not arm)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    with tempfile.TemporaryFile("w+") as err:  # a file, not a pipe: a long run's log cannot block the probe
        proc = subprocess.Popen([sys.executable, "-m", "bridge.planner_probe", bcfg.guard.connect[0], str(vx)],
                                cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
        if proc.stdout.readline().strip() != "armed":
            proc.kill()
            proc.wait(30)
            err.seek(0)
            raise RuntimeError(f"the planner probe did not arm the guard: {err.read().strip()[-2000:]}")
    return proc


def stream_commands(client, stop: threading.Event, vx: float = 0.4) -> threading.Thread:
    """A daemon thread submitting (vx, 0) [m/s] through ``client`` every 10 ms until ``stop`` is set."""
    def run() -> None:
        while not stop.is_set():
            client.submit(vx, 0.0)
            stop.wait(0.01)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th
