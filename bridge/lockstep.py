"""Deterministic closed loop of a :class:`Go2Link` and an in-process :class:`SimGo2` over real Zenoh.

One :meth:`Lockstep.step` of dt [s]:
  1. ``link.tick(clock.now())`` sends this step's requests;
  2. wait (deadline ``timeout`` s of real time) until the simulated robot has received them;
  3. advance the shared ManualClock and the simulated robot by dt; the robot publishes its state;
  4. wait until the link has received that state.
Nothing depends on wall-clock timing, so runs are reproducible; a missed deadline raises
:class:`BridgeError` (the link is broken or far too slow).
"""

from __future__ import annotations


from bridge.clock import ManualClock, wait_for
from bridge.dynamics import SimTruth
from bridge.link import Go2Link
from bridge.sim import SimGo2
from go2_safety.errors import BridgeError


class Lockstep:
    def __init__(self, link: Go2Link, sim: SimGo2, clock: ManualClock, timeout: float = 5.0) -> None:
        if link.clock is not clock:
            raise BridgeError("Lockstep: the link must use the same ManualClock (Go2Link(..., clock=clock))")
        self.link, self.sim, self.clock, self.timeout = link, sim, clock, timeout
        self.sim.dynamics.t = clock.now()

    def wait_connected(self) -> None:
        """Wait until the link sees the robot's subscriber (call once before stepping)."""
        ok = wait_for(lambda: self.link.peer_connected, self.timeout)
        if not ok:
            raise BridgeError(f"Lockstep: the link did not discover the simulated robot within {self.timeout} s")

    def step(self, dt: float, *, deliver: bool = True) -> SimTruth:
        """One step of dt [s]; ``deliver=False`` skips the waits (a link known to be down)."""
        target = self.sim.received + len(self.link.tick(self.clock.now()))
        if deliver and not self.sim.wait_received(target, self.timeout):
            raise BridgeError(f"Lockstep: the simulated robot did not receive the requests within {self.timeout} s")
        seq = self.link.state_seq + 1
        self.clock.advance(dt)
        truth = self.sim.advance(dt)
        if deliver and not self.link.wait_state(seq, self.timeout):
            raise BridgeError(f"Lockstep: the link did not receive the robot state within {self.timeout} s")
        return truth

