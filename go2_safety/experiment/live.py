"""``go2-safety run``: the live experiment with a camera, the planner and the guard.

Frames come from ``camera.source`` (OpenCV device / file / RTSP, Zenoh, or an MCAP file)
on a reader thread; the robot's arena pose from ``pose.source`` (motion capture, the ArUco
marker, Zenoh, or the Go2's odometry only through a registration; :mod:`go2_safety.pose`),
extrapolated to each frame's capture time; the robot state and every command go through ``go2-safety guard``
(:class:`bridge.guard_client.GuardClient`): this process writes no sport request. The
guard streams ``Move`` at ``bridge.rate_hz`` and applies the watchdog, so a killed or
frozen ``run`` stops the robot within ``bridge.stale_s``.

Clocks: every stamp compared here (frame capture, robot state receipt, command) is on
this host's monotonic clock (sources map foreign stamps, see
:mod:`perception.sources.clock`); the recording is stamped with Unix time (each frame's
wall-clock capture time, events' wall time).

The loop wakes on every frame and at least every ``POLL_S``: each wake-up sends the
guard a command (the heartbeat). With ``controller.replan: tick`` a frame only updates h,
and the planner runs on the wake-ups, at most ``bridge.rate_hz`` times a second, from the
pose source's estimate for that instant on the newest h (the authors' Go2 code re-solves
between frames on a timer). Safety rules here, besides the pipeline's own:

* every command carries how long its safety field stays fresh (``valid_s``): the guard
  streams Move(0,0,0) after that, whatever this process does;
* the safety field older than ``camera.stale_s`` after the camera had delivered one
  (the camera died, stalled, or its frames turned bad) -> a latched stop at the guard
  (``source_lost`` event); the operator re-arms when the camera is back;
* no robot state yet -> a safety zero (the guard holds the robot anyway);
* ``--duration`` ends the run whether or not a state or a frame ever arrived.

Re-arm: the typed 'yes' (or ``--yes``) arms the guard once the pipeline has solved ``WARM_FRAMES``
frames in a row (its first steps compile and warm up its stages, the warm-started solve included,
longer than ``bridge.stale_s``; a gap report of the camera source, or a frame that went stale
before the planner ran, does not count);
after a latched stop, Enter on the run terminal (or ``go2-safety rearm``) re-arms. Every event (stops, re-arms, rejected
messages, source and peer losses, from the guard and from here) goes to the MCAP
``/events`` channel. Ctrl-C (SIGINT) and SIGTERM stop the robot before exit.
"""

from __future__ import annotations

import logging
import queue
import sys
import threading
import time
from pathlib import Path

import yaml

from bridge.events import EventLog
from bridge.guard_client import GuardClient
from go2_safety.config import Config
from go2_safety.errors import BridgeError, SafetyStop
from go2_safety.experiment.annotations import AnnotatedRecorder
from go2_safety.experiment.pipeline import Pipeline
from go2_safety.experiment.replay import replay_config
from go2_safety.experiment.simlab_faults import FREEZE_KEY
from go2_safety.pose.runtime import LivePose
from go2_safety.pose.sources import check_pose_source
from go2_safety.recording import RecordingReader
from perception.frames import RawFrame, put_newest
from perception.sources import open_source
from perception.sources.mcap import McapSource

log = logging.getLogger(__name__)

POLL_S = 0.005  #: longest wait for a frame before the loop re-checks the camera and beats [s]
WARM_FRAMES = 3  #: frames solved in a row before run arms the guard (the first ones compile and warm up) [-]
EVENT_SCHEMA = "go2_safety.Event"


def confirm(cfg: Config, controller: str, assume_yes: bool, stream=None) -> bool:
    """Print what will run; ask 'yes' on the terminal unless ``assume_yes``."""
    out = sys.stdout
    b = cfg.bridge
    print(yaml.safe_dump({"controller": controller, "camera": cfg.camera.model_dump(mode="json"),
                          "bridge": {"mode": b.mode, "listen": list(b.listen), "connect": list(b.connect),
                                     "guard": list(b.guard.connect),
                                     "keys": b.key_preset, "rate_hz": b.rate_hz, "stale_s": b.stale_s,
                                     "vx_limit": list(b.vx_limit), "vy_limit": list(b.vy_limit),
                                     "estop": b.estop.model_dump(mode="json")},
                          "controller_settings": cfg.controller.model_dump(mode="json"),
                          "recording": cfg.recording.model_dump(mode="json"),
                          "pose": {"source": cfg.pose.source, "stale_s": cfg.pose.stale_s}}, sort_keys=False), file=out)
    if assume_yes:
        return True
    stream = stream or sys.stdin
    if not stream.isatty():
        print("refusing to move a robot without confirmation: run on a terminal or pass --yes", file=sys.stderr)
        return False
    print("Type 'yes' to start the robot: ", end="", flush=True, file=out)
    return stream.readline().strip().lower() == "yes"


class FrameFeed:
    """Reads a frame source on a thread; :meth:`get` waits at most ``timeout`` [s] for the newest frame.

    A source that blocks (a dead camera, a stalled stream) therefore never blocks the
    control loop. ``ended`` is set when the source is exhausted or raised (``error``).
    """

    def __init__(self, source, depth: int = 1) -> None:
        """``depth``: frames held while the loop is busy, the oldest dropped (``latency.frame_queue``;
        1: the loop always takes the newest frame)."""
        if depth < 1:
            raise ValueError(f"FrameFeed depth must be >= 1, got {depth}")
        self.source = source
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self.ended = threading.Event()
        self.error = ""
        self._thread = threading.Thread(target=self._run, name="frame-feed", daemon=True)

    def start(self) -> "FrameFeed":
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            for raw in self.source:
                put_newest(self._q, raw)
        except Exception as err:  # noqa: BLE001 - a source failure is a camera loss, reported by the loop
            self.error = f"{type(err).__name__}: {err}"
            log.error("camera source failed: %s", self.error)
        finally:
            self.ended.set()

    def get(self, timeout: float):
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None


class _Restamp:
    """A dry run from a recording: frames stamped on arrival, as a live camera's would be."""

    def __init__(self, source) -> None:
        self.source = source

    def __iter__(self):
        for raw in self.source:
            now = time.monotonic()
            yield RawFrame(now, raw.payload, now, time.time())

    def close(self) -> None:
        self.source.close()


def _rearm_on_enter(client, stream, stop: threading.Event) -> None:
    """Each line typed on the run terminal asks the guard to re-arm."""
    while not stop.is_set():
        line = stream.readline()
        if not line:
            return
        try:
            print(client.rearm("operator (Enter on the run terminal)"), flush=True)
        except BridgeError as err:
            print(f"re-arm refused: {err}", flush=True)


def _freeze(t_end: float | None) -> None:
    """A frozen planner (rehearsal fault): no solution, no heartbeat, until ``t_end`` (or a signal)."""
    hung = threading.Event()  # never set
    while t_end is None or time.monotonic() < t_end:
        hung.wait(0.5 if t_end is None else max(0.0, min(0.5, t_end - time.monotonic())))


def run_live(cfg: Config, controller: str | None = None, assume_yes: bool = False,
             duration_s: float | None = None, live=None, pose_source: str | None = None,
             rearm_input=None, rehearsal_faults: bool = False) -> int:
    """Run until the camera source ends, ``duration_s`` [s] passes, Ctrl-C or an e-stop; returns the exit code.

    ``live``: a :class:`go2_safety.liveview.LiveView` fed with the recording's channels.
    ``pose_source``: overrides ``pose.source``.
    ``rearm_input``: a line stream whose lines re-arm the guard (default: the terminal, if any).
    ``rehearsal_faults``: obey sim-lab's planner-freeze trigger (a put to ``<guard prefix>/sim/freeze_planner``
    on the guard's session): the loop then hangs, as a stuck solver, and the guard's watchdog must stop
    the robot (``go2-safety run --rehearsal-faults``, dress rehearsals only; off, nothing is subscribed).
    """
    pose_source = check_pose_source(cfg, pose_source)  # refused before anything moves
    cfg = cfg.replace(pose=cfg.pose.replace(source=pose_source))

    controller = controller or cfg.controller.kind
    if not confirm(cfg, controller, assume_yes):
        return 1
    out = Path(cfg.recording.out_dir) / f"run_{time.strftime('%Y%m%d_%H%M%S')}_{controller}.mcap"
    if cfg.camera.source == "mcap":
        # A dry run from a recording: frames paced at their recorded rate and stamped on
        # arrival, so the pipeline sees them as a live camera; what the config lacks for
        # that recording (homography, prompts) comes from the recording as in `replay`.

        reader = RecordingReader(cfg.camera.uri)
        cfg = replay_config(cfg, reader, cfg.camera.topic)
        source = _Restamp(McapSource(reader, cfg.camera.topic, realtime=True))
    else:
        source = open_source(cfg)
    pipeline = Pipeline(cfg, controller)
    stale_s = cfg.camera.stale_s
    events = EventLog("planner")
    pending: queue.Queue = queue.Queue()
    events.add_listener(pending.put)
    with GuardClient(cfg.bridge) as client:
        client.add_event_listener(pending.put)
        wait = 5.0
        if not client.wait_guard(wait):
            source.close()
            raise BridgeError(f"no guard answered at {', '.join(cfg.bridge.guard.connect)} within {wait:.1f} s: "
                              "start `go2-safety guard` on the robot computer (or `go2-safety sim-go2 --guard`)")
        client.install_signal_handlers()
        stop_input = threading.Event()
        if rearm_input is None and sys.stdin.isatty():
            rearm_input = sys.stdin
        if rearm_input is not None:
            threading.Thread(target=_rearm_on_enter, args=(client, rearm_input, stop_input), daemon=True).start()
            print("after a stop: press Enter to re-arm", flush=True)
        freeze, freeze_sub = threading.Event(), None
        if rehearsal_faults:
            key = f"{cfg.bridge.guard.prefix.strip('/')}/{FREEZE_KEY}"
            freeze_sub = client.session.declare_subscriber(key, lambda _s: freeze.set())
            log.warning("rehearsal faults on: a put to %s freezes this planner (dress rehearsals only)", key)
        robot_pose = LivePose(cfg, client, pose_source).start()
        rec = (AnnotatedRecorder(out if cfg.recording.enabled else None, cfg, controller, {"mode": "live"}, live=live)
               if cfg.recording.enabled or live is not None else None)
        wall_offset = time.time() - time.monotonic()
        feed = FrameFeed(source, cfg.latency.frame_queue).start()
        u, hold = (0.0, 0.0), True
        had_field, lost, armed, solved = False, False, False, 0
        per_tick, t_plan, drawn = cfg.controller.replan == "tick", -1e9, None
        tick_s = 1.0 / cfg.bridge.rate_hz
        t_end = None if duration_s is None else time.monotonic() + duration_s  # from the first control step
        try:
            while t_end is None or time.monotonic() < t_end:
                if freeze.is_set():  # rehearsal fault: the planner hangs (no command, no heartbeat)
                    events.emit("fault_injected", "planner_freeze", "rehearsal fault: the planner froze", t=client.clock.now())
                    log.warning("rehearsal fault: the planner froze")
                    _freeze(t_end)
                    break
                raw = feed.get(POLL_S if t_end is None else max(0.0, min(POLL_S, t_end - time.monotonic())))
                now = client.clock.now()
                if raw is not None:
                    state = client.latest_state()
                    received = raw.received if raw.received is not None else now
                    used = None if state is None else robot_pose.for_frame(raw.stamp, received, raw.payload, now)
                    if used is None:
                        u, hold = (0.0, 0.0), True  # no robot state or arena pose yet: a safety zero
                    else:
                        pose = used.pose
                        cmd = pipeline.step(raw.stamp, raw.payload, pose, now=now, received=raw.received,
                                            plan=not per_tick)
                        cmd.timings_ms["pose"] = robot_pose.last_ms
                        cmd.timings_ms["total"] = cmd.timings_ms.get("total", 0.0) + robot_pose.last_ms
                        if per_tick:  # this frame's h is fresh; the plan comes at the wake-ups
                            fresh = pipeline.planning.field_stamp == raw.stamp
                        else:
                            u, hold, fresh = (float(cmd.u[0]), float(cmd.u[1])), not cmd.fresh, cmd.fresh
                        # WARM_FRAMES frames in a row that the whole pipeline solved (warm: segmenter built,
                        # perception, Poisson and planner kernels compiled, the warm-started solve too), not a
                        # gap report of the source nor a frame that went stale while it compiled: arm the guard
                        solved = solved + 1 if fresh else 0
                        if not armed and solved >= WARM_FRAMES and (not per_tick or not hold):
                            print(client.rearm("run (operator confirmed)"), flush=True)
                            armed = True
                        if rec is not None:
                            wall = raw.wall if getattr(raw, "wall", None) is not None else raw.stamp + wall_offset
                            rec.frame(wall, raw.payload if isinstance(raw.payload, (bytes, bytearray)) else None,
                                      pose, cmd if drawn is None else drawn, pipeline, with_command=not per_tick)
                            rec.write_json("/pose/used", wall, {
                                "stamp": raw.stamp, "source": used.source, "pose": list(pose), "pose_stamp": used.stamp,
                                "measured_age_s": robot_pose.source.tracker.age(now)}, "go2_safety.PoseUsed")
                if per_tick and now - t_plan >= tick_s - 1e-4:  # the planner between frames
                    t_plan, at = now, robot_pose.at(now)
                    if at is None or client.latest_state() is None:
                        u, hold = (0.0, 0.0), True
                    else:
                        drawn = pipeline.planning.plan(pipeline.field, pipeline.planning.field_stamp, at.pose, now)
                        u, hold = (float(drawn.u[0]), float(drawn.u[1])), not drawn.fresh
                        if rec is not None:
                            rec.command(now + wall_offset, drawn, pipeline.field)
                field_age = now - pipeline.planning.field_stamp
                had_field |= pipeline.field is not None
                if had_field and field_age > stale_s and not lost:
                    lost = True
                    msg = (f"camera lost: the newest safety field is {field_age:.3f} s old > camera.stale_s = "
                           f"{stale_s} s" + (f" ({feed.error})" if feed.error else ""))
                    client.fault(msg)
                    events.emit("source_lost", "camera", msg, t=now)
                elif lost and field_age <= stale_s:
                    lost = False
                    events.emit("source_back", "camera", "camera frames are back (the stop stays latched until a "
                                "re-arm)", t=now)
                if lost or field_age > stale_s:
                    u, hold = (0.0, 0.0), True
                # the heartbeat, also between frames; the guard streams it only while its safety field is fresh
                valid = pipeline.planning.field_stamp + stale_s - client.clock.now()
                client.submit(u[0], u[1], stamp=now, hold=hold or valid <= 0.0, valid_s=max(0.0, valid))
                while not pending.empty() and rec is not None:
                    ev = pending.get_nowait()
                    rec.write_json("/events", ev.wall, ev.to_json(), EVENT_SCHEMA)
                reason = client.stop_reason
                if reason is not None and reason.kind == "estop":
                    raise SafetyStop(f"e-stop: {reason}")
                if feed.ended.is_set() and raw is None and feed._q.empty():
                    if feed.error:
                        log.error("camera source ended with an error: %s", feed.error)
                    break
        except KeyboardInterrupt:
            log.warning("interrupted: stopping the robot")
        finally:
            client.stop("run ended")
            stop_input.set()
            if freeze_sub is not None:
                freeze_sub.undeclare()
            source.close()
            robot_pose.close()
            if rec is not None:
                deadline = time.monotonic() + 0.2  # the guard's events about the final stop
                while time.monotonic() < deadline:
                    try:
                        ev = pending.get(timeout=max(0.0, deadline - time.monotonic()))
                    except queue.Empty:
                        break
                    rec.write_json("/events", ev.wall, ev.to_json(), EVENT_SCHEMA)
                rec.close()
                if cfg.recording.enabled:
                    log.info("recorded %s", out)
    return 0
