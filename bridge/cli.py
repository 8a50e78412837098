"""CLI: ``go2-safety guard`` (the only writer of sport requests, beside zenoh-bridge-dds),
``go2-safety rearm`` (operator re-arm after a latched stop), ``go2-safety sim-go2`` (a simulated
Go2 on Zenoh, optionally with an in-process guard), ``go2-safety robot-cmd`` (one sport request
through the guard, e.g. RecoveryStand after an e-stop) and ``go2-safety bench bridge``."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import time

import numpy as np

from bridge.clock import wait_for
from bridge.guard import Guard
from bridge.guard_client import request_guard
from bridge.link import Go2Link
from bridge.requests import Api
from bridge.sim import SimGo2
from bridge.transport import free_port, loopback_endpoint, open_session, session_config
from go2_safety.cli_args import count, print_result, real
from go2_safety.config import Config, load_config
from go2_safety.config.bridge import BridgeConfig, EStopConfig
from go2_safety.errors import BridgeError
from go2_safety.liveview import add_foxglove_argument, open_live_view
from go2_safety.liveview.server import parse_endpoint
from go2_safety.liveview.sim_feed import SimGo2Feed
from go2_safety.pose.simulate import start_sim_pose

log = logging.getLogger(__name__)


def _bridge_config(args: argparse.Namespace) -> BridgeConfig:
    cfg = load_config(args.config).bridge if args.config else Config().bridge
    if getattr(args, "insecure", False):
        cfg = cfg.replace(insecure=True)
    return cfg


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _sleep_until(deadline: float | None) -> None:
    time.sleep(1.0 if deadline is None else max(0.0, min(1.0, deadline - time.monotonic())))


def _sim_go2(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _raise_interrupt)  # SIGTERM closes the session cleanly too
    cfg = _bridge_config(args)
    if getattr(args, "foxglove", None):
        parse_endpoint(args.foxglove)  # a bad --foxglove fails before the robot's session opens
    connect = tuple(args.connect or ())
    sim = SimGo2(cfg, endpoint=args.listen, connect=connect).start()  # default: listen where the bridge connects
    pose_pub = _start_sim_pose(args, sim)
    guard = None
    log.info(
        "simulated Go2 %s %s; requests on %r, state on %r at %.0f Hz (Ctrl-C to stop)",
        "connecting to" if connect else "listening on", ", ".join(connect or sim.listen),
        sim.keys.request, sim.keys.state, cfg.sim.rate_hz,
    )
    deadline = None if args.duration is None else time.monotonic() + args.duration

    try:
        if args.guard:
            robot = tuple(connect or sim.listen)
            guard = Guard(cfg, robot_listen=(), robot_connect=robot, simulator=True).start()
            log.info("in-process guard: planners connect to %s", ", ".join(guard.planner_listen))
        with open_live_view(getattr(args, "foxglove", None)) as live:
            _sim_loop(sim, deadline, live)
    finally:
        if guard is not None:
            guard.close()
        if pose_pub is not None:
            pose_pub.close()
        sim.close()
    return 0


def _sim_loop(sim, deadline: float | None, live) -> None:
    """Log the truth once a second; with a live view, publish it at 30 Hz."""
    feed = None
    if live is not None:
        feed = SimGo2Feed(live)
    period = 1.0 if feed is None else 1.0 / 30
    next_log = time.monotonic() + 1.0
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(period if deadline is None else max(0.0, min(period, deadline - time.monotonic())))
            tr = sim.truth()
            if feed is not None:
                feed.publish(tr)
            if time.monotonic() < next_log:
                continue
            next_log += 1.0
            log.info(
                "t=%.1f pose=(%.2f, %.2f, %.2f) v=(%.2f, %.2f) cmd=(%.2f, %.2f, %.2f)%s requests=%d malformed=%d",
                tr.t, tr.x, tr.y, tr.yaw, tr.vx, tr.vy, tr.cmd_vx, tr.cmd_vy, tr.cmd_vyaw,
                " DAMPED" if tr.damped else "", sim.received, sim.malformed,
            )
    finally:
        if feed is not None:
            feed.close()


def _guard(args: argparse.Namespace) -> int:
    signal.signal(signal.SIGTERM, _raise_interrupt)
    cfg = _bridge_config(args)
    guard = Guard(cfg).start()
    log.info("guard: robot at %s (requests on %r); planners on %s (prefix %s); %s",
             ", ".join(cfg.connect or cfg.listen), guard.link.keys.request, ", ".join(guard.planner_listen),
             guard.prefix, "armed" if cfg.guard.start_armed else "disarmed until a re-arm")
    deadline = None if args.duration is None else time.monotonic() + args.duration
    last = None
    try:
        while deadline is None or time.monotonic() < deadline:
            _sleep_until(deadline)
            st = guard.status()
            line = ("streaming" if st["streaming"] else f"stopped ({st['stop_kind']}{', latched' if st['latched'] else ''})")
            if line != last:
                log.info("guard: %s; robot peer %s, planner %s, %d commands, rejected %s", line,
                         st["robot_peer"], st["planner"], st["commands"], st["rejected"] or "none")
                last = line
    except KeyboardInterrupt:
        log.warning("guard interrupted: stopping the robot")
    finally:
        guard.close()
    return 0


def _guard_session(cfg: BridgeConfig):
    return open_session(session_config(cfg, listen=(), connect=cfg.guard.connect, mode="peer", what="operator"))


def _rearm(args: argparse.Namespace) -> int:
    cfg = _bridge_config(args)
    with _guard_session(cfg) as session:
        print(request_guard(session, f"{cfg.guard.prefix.strip('/')}/rearm", "go2-safety rearm", args.timeout))
    return 0


def _start_sim_pose(args: argparse.Namespace, sim):
    """The arena pose the simulator serves (go2_safety.pose.simulate): NatNet frames or a Zenoh key."""
    if args.pose_source is None:
        return None
    full = load_config(args.config) if args.config else Config()
    try:
        return start_sim_pose(full, sim, args.pose_source)
    except Exception:
        sim.close()
        raise


def bench_latency(duration_s: float = 10.0, rate_hz: float = 100.0) -> dict:
    """Publish -> simulated-robot receive latency of Go2Link's Moves over loopback Zenoh.

    A real-time SimGo2 (publishing state at 200 Hz) listens on a free loopback port; a
    Go2Link connects to it and ``tick`` s at ``rate_hz``. Latency per Move: from just before
    ``tick`` (which encodes and publishes) to the robot's decoded receipt [ms].
    """
    ep = loopback_endpoint()
    cfg = BridgeConfig(connect=(ep,), rate_hz=rate_hz)
    received: dict[int, int] = {}
    with SimGo2(cfg, endpoint=ep) as sim, Go2Link(cfg) as link:
        sim.add_listener(lambda req, t: received.setdefault(req.header.identity.id, time.perf_counter_ns()))
        sim.start()
        if not wait_for(lambda: link.peer_connected and link.latest_state() is not None, 10.0):
            raise RuntimeError("bench bridge: the link did not connect to the simulated robot")
        sent: dict[int, int] = {}
        period = 1.0 / rate_hz
        t_next = time.monotonic()
        t_end = t_next + duration_s
        while t_next < t_end:
            link.submit(0.2, 0.0)
            t0 = time.perf_counter_ns()
            for req in link.tick(link.clock.now()):
                sent[req.header.identity.id] = t0
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        wait_for(lambda: all(i in received for i in sent), 2.0)
        lat = np.array([(received[i] - t0) * 1e-6 for i, t0 in sent.items() if i in received])
        result = {
            "p50_ms": round(float(np.percentile(lat, 50)), 4) if lat.size else None,
            "p99_ms": round(float(np.percentile(lat, 99)), 4) if lat.size else None,
            "max_ms": round(float(lat.max()), 4) if lat.size else None,
            "mean_ms": round(float(lat.mean()), 4) if lat.size else None,
            "sent": len(sent),
            "received": int(lat.size),
            "rate_hz": rate_hz,
            "duration_s": duration_s,
            "malformed": sim.malformed,
            "target_p99_ms": 2.0,
        }
    return result


def bench_estop(presses: int = 20) -> dict:
    """CAN e-stop press (python-can ``virtual`` bus) -> Damp received by a real-time SimGo2 [ms]."""
    import can

    ep = loopback_endpoint()
    est = EStopConfig(enabled=True, interface="virtual", channel=f"bench-estop-{free_port()}", action="damp")
    cfg = BridgeConfig(connect=(ep,), estop=est, stale_s=1.0)
    frame = lambda pressed: can.Message(  # noqa: E731
        arbitration_id=est.arbitration_id, data=[int(pressed)] + [0] * 7, is_extended_id=False)
    damps: list[int] = []
    lat = []
    with can.Bus(interface="virtual", channel=est.channel) as dev:
        task = dev.send_periodic(frame(False), est.period_s)
        try:
            with SimGo2(cfg, endpoint=ep) as sim, Go2Link(cfg) as link:
                sim.add_listener(lambda req, t: req.header.identity.api_id == Api.DAMP and damps.append(time.perf_counter_ns()))
                sim.start()
                link.submit(0.2, 0.0)
                link.start()
                if not wait_for(lambda: link.stop_reason is None, 10.0):
                    raise RuntimeError(f"bench bridge: the link did not start streaming ({link.stop_reason})")
                for _ in range(presses):
                    n = len(damps)
                    task.stop()
                    t0 = time.perf_counter_ns()
                    dev.send(frame(True))
                    task = dev.send_periodic(frame(True), est.period_s)
                    if wait_for(lambda: len(damps) > n, 2.0):
                        lat.append((damps[n] - t0) * 1e-6)
                    task.stop()
                    task = dev.send_periodic(frame(False), est.period_s)
                    wait_for(lambda: not link.estop.pressed, 2.0)
                    link.reset_estop()
        finally:
            task.stop()
    return {
        "estop_damp_p50_ms": round(float(np.percentile(lat, 50)), 4) if lat else None,
        "estop_damp_max_ms": round(float(max(lat)), 4) if lat else None,
        "estop_presses": presses,
        "estop_damps_received": len(lat),
        "estop_target_ms": 50.0,
    }


def _bench(args: argparse.Namespace) -> int:
    result = bench_latency(args.duration, args.rate)
    if args.estop_presses > 0:
        result.update(bench_estop(args.estop_presses))
    print_result(result, args.json, "{k:>14}: {v}")
    return 0


ROBOT_COMMANDS = ("stop-move", "damp", "balance-stand", "stand-up", "stand-down", "recovery-stand")


def _robot_cmd(args: argparse.Namespace) -> int:
    """Send one sport request through the guard and print the robot's response (e.g. RecoveryStand after Damp)."""
    cfg = _bridge_config(args)
    key = f"{cfg.guard.prefix.strip('/')}/request"
    with _guard_session(cfg) as session:
        try:
            replies = list(session.get(key, payload=args.name, timeout=args.timeout + 2.0))
        except Exception as err:  # zenoh.ZError
            raise BridgeError(f"robot-cmd: query to the guard failed: {err}") from None
        answers = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
    if not answers:
        raise BridgeError(
            f"no guard answered on {key!r} within {args.timeout} s; is `go2-safety guard` (or "
            f"`go2-safety sim-go2 --guard`) running and reachable at {', '.join(cfg.guard.connect)}?"
        )
    print(answers[0].get("message", ""))
    return 0 if answers[0].get("ok") else 1



def register(reg) -> None:
    p = reg.command(
        "sim-go2", "run a simulated Go2 on Zenoh (zenoh-bridge-dds keys, 516-byte SportModeState_)", _sim_go2
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--listen", metavar="ENDPOINT", help="Zenoh endpoint to listen on (default: bridge.listen, else bridge.connect: tcp/127.0.0.1:7447)")
    where.add_argument("--connect", metavar="ENDPOINT", action="append", help="Zenoh endpoint to connect to")
    p.add_argument("--config", metavar="FILE", help="YAML config (bridge section: keys, sim dynamics)")
    p.add_argument("--insecure", action="store_true", help="allow a plain listener on all interfaces")
    p.add_argument("--duration", type=real(0.0, 1e6, unit="s"), default=None,
                   help="stop after this many seconds (0: set up, then stop)")
    p.add_argument("--pose-source", choices=("natnet", "zenoh", "aruco", "odometry"), default=None,
                   help="also serve the true arena pose: natnet = a simulated Motive on pose.natnet.server:command_port, "
                        "zenoh = JSON on pose.zenoh.key (default: none)")

    add_foxglove_argument(p)
    p.add_argument("--guard", action="store_true", help="also run a guard in-process (planners connect to bridge.guard.listen)")
    g = reg.command("guard", "the only writer of sport requests: forwards planner commands, watchdog, latched stops", _guard)
    g.add_argument("--config", metavar="FILE", help="YAML config (bridge section: robot endpoints, guard, e-stop)")
    g.add_argument("--insecure", action="store_true", help="allow plain links off loopback (a trusted network only)")
    g.add_argument("--duration", type=real(0.0, 1e6, lo_open=True, unit="s"), default=None,
                   help="stop after this many seconds")
    a = reg.command("rearm", "re-arm the guard after a latched stop (the robot moves again on the next command)", _rearm)
    a.add_argument("--config", metavar="FILE", help="YAML config (bridge.guard.connect)")
    a.add_argument("--timeout", type=real(0.0, 3600.0, lo_open=True, unit="s"), default=3.0,
                   help="wait for the guard's answer [s]")
    r = reg.command("robot-cmd", "send one sport request (stop-move, damp, recovery-stand, ...)", _robot_cmd)
    r.add_argument("name", choices=ROBOT_COMMANDS, help="the request to send")
    r.add_argument("--config", metavar="FILE", help="YAML config (bridge section: endpoints, keys)")
    r.add_argument("--timeout", type=real(0.0, 3600.0, lo_open=True, unit="s"), default=5.0, help="wait for the robot and its response [s]")
    b = reg.bench("bridge", "Move publish -> simulated-robot receive latency over loopback Zenoh", _bench)
    b.add_argument("--duration", type=real(0.0, 600.0, lo_open=True, unit="s"), default=10.0, help="seconds to stream [s]")
    b.add_argument("--rate", type=real(20.0, 1000.0, unit="Hz"), default=100.0, help="Move rate, 20-1000 [Hz]")
    b.add_argument("--estop-presses", type=count(0, 1000), default=20, help="CAN e-stop presses to time (0: skip)")
