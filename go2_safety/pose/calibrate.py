"""``go2-safety calibrate-robot``: measure the odom -> arena registration of the Go2's odometry.

Two ways:
* ``--points X,Y X,Y ...``: the operator places the robot at each known arena point (its body
  centre) and presses Enter; the odometry there is averaged over ``--settle`` seconds; a
  rigid 2-D least-squares fit (>= 2 points, >= 0.5 m apart) gives the registration and its
  residual.
* ``--reference aruco|natnet|zenoh``: one simultaneous pair of the robot's odometry pose and
  its arena pose from that source (the ArUco marker seen by the camera, say).

The robot is never commanded; only its SportModeState_ is read. The result is written as
YAML (``--out``) for ``pose.odometry.registration``; it is valid until the robot reboots.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np

from bridge import Go2Link
from go2_safety.cli_args import prepare_out_file, real
from go2_safety.config import Config, load_config
from go2_safety.errors import InputError, PoseError
from go2_safety.pose.odometry import Registration, fit_points, fit_pose
from go2_safety.pose.sources import open_pose_source
from go2_safety.recording import open_camera_recording
from perception.sources import open_source

log = logging.getLogger(__name__)


def parse_point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--points {text!r}: expected X,Y in metres, e.g. 1.0,2.5") from None
    if not (np.isfinite(x) and np.isfinite(y)):
        raise InputError(f"--points {text!r}: X,Y must be finite numbers [m]")
    return (x, y)


def _odometry(link, settle_s: float, timeout_s: float = 5.0, still_m: float = 0.005) -> tuple[float, float, float]:
    """Mean odometry pose [m, m, rad] over a window of ``settle_s`` of states in which the robot stood
    still (every state within ``still_m`` of the window's mean), after discarding ``settle_s`` of
    states (they may still be in flight from before the robot was placed)."""
    deadline = time.monotonic() + timeout_s
    while link.latest_state() is None:
        if time.monotonic() > deadline:
            raise PoseError("calibrate-robot: no SportModeState_ from the robot; is zenoh-bridge-dds (or sim-go2) running?")
        time.sleep(0.01)
    start = time.monotonic() + settle_s  # states received in the first settle_s may predate the placement
    while time.monotonic() < start:
        link.wait_state(link.state_seq + 1, max(0.0, start - time.monotonic()))
    deadline = time.monotonic() + max(timeout_s, 10 * settle_s)
    while time.monotonic() < deadline:
        xs = []
        seq = link.state_seq
        t_end = time.monotonic() + settle_s
        while time.monotonic() < t_end or len(xs) < 3:
            if not link.wait_state(seq + 1, timeout_s):
                raise PoseError("calibrate-robot: the robot's state stopped arriving")
            seq = link.state_seq
            st = link.latest_state()
            xs.append((st.x, st.y, np.cos(st.yaw), np.sin(st.yaw)))
        a = np.asarray(xs)
        m = a.mean(axis=0)
        if np.max(np.hypot(a[:, 0] - m[0], a[:, 1] - m[1])) <= still_m:
            return (float(m[0]), float(m[1]), float(np.arctan2(m[3], m[2])))
    raise PoseError(f"calibrate-robot: the robot did not stand still (within {still_m} m) for {settle_s} s; "
                    "let it settle before pressing Enter")


def register_points(link, points: list[tuple[float, float]], stream=None, out=None, settle_s: float = 0.5) -> Registration:
    """Prompt for each point, read the odometry there, fit (see the module docstring)."""
    stream, out = stream or sys.stdin, out or sys.stdout
    odom = []
    for i, (x, y) in enumerate(points):
        print(f"[{i + 1}/{len(points)}] place the robot's centre at arena ({x:.3f}, {y:.3f}) m, then press Enter",
              file=out, flush=True)
        if not stream.readline():
            raise InputError("calibrate-robot: input ended before every point was measured")
        odom.append(_odometry(link, settle_s)[:2])
        print(f"    odometry ({odom[-1][0]:.3f}, {odom[-1][1]:.3f}) m", file=out, flush=True)
    return fit_points(np.asarray(odom), np.asarray(points))


def register_reference(cfg: Config, link, reference: str, timeout_s: float = 10.0) -> Registration:
    """One (odometry, arena) pose pair from the ``reference`` source (camera frames for aruco)."""
    src = open_pose_source(cfg, link.clock, source=reference, link=link).start()
    camera = None
    try:
        deadline = time.monotonic() + timeout_s
        if reference == "aruco":
            camera = open_source(cfg, open_camera_recording(cfg.camera))
            frames = iter(camera)
        while True:
            if time.monotonic() > deadline:
                raise PoseError(f"calibrate-robot: no pose from {reference} within {timeout_s} s")
            if reference == "aruco":
                raw = next(frames, None)
                if raw is None:
                    raise PoseError("calibrate-robot: the camera source ended before the marker was seen")
                now = link.clock.now()
                src.on_frame(now, raw.payload)
            else:
                time.sleep(0.02)
                now = link.clock.now()
            state, _ = link.latest_state_stamped()
            ref = src.pose_at(now)
            if state is not None and ref is not None and src.tracker.age(now) < cfg.pose.stale_s:
                return fit_pose((state.x, state.y, state.yaw), ref.pose)
    finally:
        src.close()
        if camera is not None:
            camera.close()


def run_calibrate_robot(cfg: Config, out_path: str, points=None, reference: str | None = None,
                        settle_s: float = 0.5, stream=None) -> Registration:
    with Go2Link(cfg.bridge) as link:  # never started: no Move is sent, only the state is read
        if points:
            reg = register_points(link, points, stream, settle_s=settle_s)
        else:
            reg = register_reference(cfg, link, reference)
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    Path(out_path).write_text(reg.to_yaml(), encoding="utf-8")
    return reg


def _cmd(args) -> int:
    cfg = load_config(args.config)
    points = [parse_point(p) for p in args.points] if args.points else None
    prepare_out_file(args.out, (".yaml", ".yml"))  # before the robot is waited for
    reg = run_calibrate_robot(cfg, args.out, points, args.reference, args.settle)
    print(f"odom -> arena: x {reg.x:.4f} m, y {reg.y:.4f} m, yaw {reg.yaw:.4f} rad "
          f"({reg.method}, {reg.points} point(s), residual {reg.residual_m:.4f} m) -> {args.out}; "
          f"set pose.odometry.registration: {args.out}")
    return 0


def register(reg) -> None:
    p = reg.command("calibrate-robot", "register the Go2's odometry frame in the arena (odom -> arena) for "
                    "pose.source odometry", _cmd)
    p.add_argument("--config", required=True, help="config YAML (bridge endpoints; camera and pose for --reference)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--points", nargs="+", metavar="X,Y", help="known arena points to place the robot at (>= 2) [m]")
    g.add_argument("--reference", choices=("aruco", "natnet", "zenoh"), help="one pose from this source instead")
    p.add_argument("--settle", type=real(0.0, 60.0, lo_open=True, unit="s"), default=0.5, help="average the odometry this long at each point [s]")
    p.add_argument("--out", default="configs/odom_registration.yaml", help="registration YAML to write")
