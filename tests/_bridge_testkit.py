"""Test helpers for the bridge tests: free loopback ports, deadline waits, a droppable TCP proxy,
loopback peer sessions for a test's own publishers and subscribers, a lock-stepped simulated
Go2 with a link to it. The guard rig (robot + guard + what the robot received) is
:mod:`bridge.rig`, shared with ``go2-safety bench faults``."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import zenoh

from bridge import Go2Link, ManualClock, SimGo2
from bridge.clock import wait_for as wait_until  # noqa: F401  (re-exported for the tests)
from bridge.faultproxy import TcpProxy  # noqa: F401  (re-exported for the tests)
from bridge.transport import free_port  # noqa: F401  (re-exported for the tests)
from bridge.transport import loopback_endpoint as loopback  # noqa: F401  (re-exported for the tests)
from bridge.transport import session_config
from go2_safety.config.bridge import BridgeConfig


def peer_config(listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()) -> zenoh.Config:
    """A test peer's session config, from the package's one builder (``bridge.transport.session_config``
    with default bridge settings: scouting off, exactly these endpoints, the loopback rule)."""
    return session_config(BridgeConfig(), listen=listen, connect=connect, mode="peer", what="test peer")


@contextlib.contextmanager
def sim_and_link(link_kw: dict | None = None, **cfg_kw) -> Iterator[tuple[SimGo2, Go2Link, ManualClock]]:
    """A lock-stepped SimGo2 on a free loopback port and a Go2Link to it, both on one ManualClock
    from 0 s; yields (sim, link, clock). ``cfg_kw``: further BridgeConfig fields; ``link_kw``: to Go2Link."""
    ep = loopback()
    clock = ManualClock(0.0)
    cfg = BridgeConfig(connect=(ep,), **cfg_kw)
    with SimGo2(cfg, endpoint=ep, clock=clock) as sim, Go2Link(cfg, clock=clock, **(link_kw or {})) as link:
        yield sim, link, clock
