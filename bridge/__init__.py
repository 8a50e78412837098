"""Go2 sport-mode API over Zenoh: wire format, command streaming, watchdog, CAN e-stop, simulated Go2.

Main entry points:

* :class:`Go2Link` (``bridge.link``): planner -> robot link (session, streamer, state,
  watchdog, e-stop); ``submit(vx_world, vy_world, stamp)``, ``tick(now)``, ``start()``,
  ``latest_state()``, ``stop(reason)``; a context manager that sends StopMove on exit.
* :class:`SimGo2` (``bridge.sim``): a simulated Go2 on the same wire, real time
  (``start()``) or lock-stepped (``advance(dt)``, ``truth()``).
* :class:`Lockstep` (``bridge.lockstep``): the deterministic closed loop of the two.
* ``bridge.codec`` / ``bridge.requests``: CDR messages and request builders.
"""

from bridge.clock import Clock, ManualClock, MonotonicClock
from bridge.codec import RobotState, WireError
from bridge.dynamics import SimTruth
from bridge.link import Go2Link
from bridge.lockstep import Lockstep
from bridge.requests import Api, RequestFactory
from bridge.sim import SimGo2
from bridge.streamer import CommandStreamer

__all__ = [
    "Api", "Clock", "CommandStreamer", "Go2Link", "Lockstep", "ManualClock", "MonotonicClock",
    "RequestFactory", "RobotState", "SimGo2", "SimTruth", "WireError",
]
