"""What ``sim-go2 --foxglove`` streams: the simulated Go2's ground truth.

Channels (through a file-less :class:`go2_safety.recording.Recorder`, so with the same
schemas as the recordings):

  /sim/pose    foxglove.PoseInFrame     true body pose in ``world`` (x, y [m], yaw [rad])
  /sim/scene   foxglove.SceneUpdate     the robot body (box L x W x 0.4 m at its yaw)
  /sim/state   go2_safety.SimState      world velocity, yaw rate, the active body command, damped
  /events      go2_safety.Event         a 'stop' when the robot goes limp (Damp, e-stop), 'info' when active again
"""

from __future__ import annotations

import time

from go2_safety.recording import Box, Recorder

SIM_STATE_SCHEMA = "go2_safety.SimState"
EVENT_SCHEMA = "go2_safety.Event"  # the stop/fault events of `run` (kind, reason, message, origin, t, wall, count)


class SimGo2Feed:
    """Publishes one :class:`bridge.dynamics.SimTruth` per :meth:`publish` to a live view.

    The messages are built on the live view's publisher thread (:meth:`LiveView.defer`); the
    simulator's thread only hands over the SimTruth.
    """

    def __init__(self, live, body: tuple[float, float, float] = (0.70, 0.31, 0.4)) -> None:
        self.live = live
        self.rec = Recorder(None, live=live.direct)
        self.body = body
        self._damped = False

    def publish(self, tr) -> None:
        """``tr``: a SimTruth (t [s] on the simulator clock, pose, velocities, command)."""
        self.live.defer(self._publish, tr)

    def _publish(self, tr) -> None:
        t = max(0.0, float(tr.t))
        rec = self.rec
        rec.write_pose("/sim/pose", t, tr.x, tr.y, tr.yaw)
        L, W, H = self.body
        rec.write_scene("/sim/scene", t, [Box("sim_robot", (tr.x, tr.y, H / 2), (L, W, H), tr.yaw,
                                              (0.2, 0.6, 0.9, 0.6))])
        rec.write_json("/sim/state", t, {
            "stamp": t, "vx": tr.vx, "vy": tr.vy, "yaw_rate": tr.yaw_rate, "vx_body": tr.vx_body,
            "vy_body": tr.vy_body, "cmd_vx": tr.cmd_vx, "cmd_vy": tr.cmd_vy, "cmd_vyaw": tr.cmd_vyaw,
            "damped": bool(tr.damped)}, schema=SIM_STATE_SCHEMA)
        if bool(tr.damped) != self._damped:
            self._damped = bool(tr.damped)
            rec.write_json("/events", t, {
                "kind": "stop" if self._damped else "info", "reason": "damped" if self._damped else "active",
                "message": "simulated Go2 damped (limp)" if self._damped else "simulated Go2 active again",
                "origin": "sim-go2", "t": t, "wall": time.time(), "count": 0}, schema=EVENT_SCHEMA)

    def close(self) -> None:
        self.live.defer(self.rec.close)
