"""The pose a real-time simulated Go2 (``go2-safety sim-go2 --pose-source ...``) makes available.

``natnet``: a simulated Motive on ``pose.natnet.server``:``command_port`` sending the true pose
at ``pose.sim.rate_hz`` (noise and latency from ``pose.sim``). ``zenoh``: the true pose as JSON
on ``pose.zenoh.key`` (peer session on the bridge's endpoints). ``aruco``, ``odometry``:
nothing to add (the camera shows the marker; the robot's state is its odometry).
"""

from __future__ import annotations

import logging
import threading

from bridge.transport import session_config
from go2_safety.config import Config
from go2_safety.errors import ConfigError, PoseError
from go2_safety.pose.natnet_server import SimMotive
from go2_safety.pose.types import PoseSample
from go2_safety.pose.zenoh_source import encode_pose

log = logging.getLogger(__name__)


class _ZenohTruth:
    def __init__(self, cfg: Config, sim) -> None:
        import zenoh

        z, b = cfg.pose.zenoh, cfg.bridge
        zc = session_config(b, listen=z.listen, connect=z.connect or (() if z.listen else b.connect), mode="peer",
                            what="pose.zenoh publisher")
        try:
            self.session = zenoh.open(zc)
            self.pub = self.session.declare_publisher(z.key)
        except zenoh.ZError as err:
            raise PoseError(f"pose.zenoh: cannot publish on {z.key!r}: {err}") from None
        self._stop = threading.Event()

        def run() -> None:
            period = 1.0 / cfg.pose.sim.rate_hz
            while not self._stop.wait(period):
                tr = sim.truth()
                try:
                    self.pub.put(encode_pose(PoseSample(sim.clock.now(), tr.x, tr.y, tr.yaw, "sim", tr.vx, tr.vy, tr.yaw_rate)))
                except zenoh.ZError:
                    return

        self._thread = threading.Thread(target=run, name="sim-pose-zenoh", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.session.close()


def start_sim_pose(cfg: Config, sim, source: str | None = None):
    """Start what the simulator publishes for ``source`` (default ``pose.source``); returns a closeable or None."""
    name = source or cfg.pose.source
    if name == "natnet":
        motive = SimMotive(cfg.pose.natnet, cfg.pose.sim).start(
            lambda: (lambda tr: (tr.x, tr.y, tr.yaw))(sim.truth()), sim.clock)
        log.info("simulated Motive: NatNet %d.%d %s on %s:%d, rigid body %d", *cfg.pose.sim.natnet_version,
                 "multicast" if cfg.pose.natnet.multicast else "unicast", cfg.pose.natnet.server, motive.port,
                 motive.rb_id)
        return motive
    if name == "zenoh":
        log.info("simulated pose on Zenoh key %r", cfg.pose.zenoh.key)
        return _ZenohTruth(cfg, sim)
    if name in ("aruco", "odometry"):
        return None
    raise ConfigError(f"sim-go2 --pose-source: {name!r} is not simulated (natnet, zenoh, aruco, odometry)")
