"""``go2-safety bench faults``: how fast each fault reaches the robot as a stop (the README's reliability table).

Every case runs the real pieces on loopback Zenoh with the default config values: a
simulated Go2 (real time), ``go2-safety guard``'s :class:`bridge.guard.Guard` beside it and
a planner. Times are from the fault to the simulated robot's receipt of the Move(0,0,0)
from which on every Move is zero (or the Damp), on one host's monotonic clock [ms].

* ``dead_camera``: ``go2-safety run`` (:func:`run_live`, the full pipeline) on a Zenoh
  camera that publishes the shipped recording's frames, stamped on a clock 1000 s off, and
  then stops; from the last frame published.
* ``killed_planner`` / ``frozen_planner``: the planner is another process
  (``python -m bridge.planner_probe``), ``kill -9`` / ``SIGSTOP``; from the signal.
* ``lost_planner_link``: the planner's Zenoh link to the guard is cut (a TCP proxy drops
  every connection); from the cut.
* ``lost_robot_peer``: the robot's Zenoh session goes away; from its close to the guard's
  stop (which cannot reach that robot: the Go2 then stops by its own 1 s Move hold).
* ``estop_damp``: a CAN e-stop press (python-can ``virtual`` bus) -> Damp at the robot.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from bridge.clock import wait_for
from bridge.faultproxy import TcpProxy
from bridge.guard import Guard
from bridge.guard_client import GuardClient
from bridge.requests import Api, parse_move
from bridge.sim import SimGo2
from bridge.transport import session_config
from go2_safety.config import load_config
from go2_safety.config.bridge import BridgeConfig, EStopConfig, GuardConfig
from go2_safety.experiment.live import run_live
from go2_safety.experiment.pipeline import Pipeline
from go2_safety.experiment.replay import replay_config
from go2_safety.pose.natnet_server import SimMotive
from go2_safety.recording import RecordingReader
from perception.sources.mcap import McapSource
from perception.sources.zenoh import encode_compressed_image

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"


def _free_ep() -> str:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class _Seen:
    """Requests the simulated robot received: (monotonic [s], api id, Move tuple or None)."""

    def __init__(self, sim) -> None:
        self.items: list = []
        self._lock = threading.Lock()
        sim.add_listener(self._on)

    def _on(self, req, _t) -> None:
        api = req.header.identity.api_id
        with self._lock:
            self.items.append((time.monotonic(), api, parse_move(req) if api == Api.MOVE else None))

    def after(self, t: float) -> list:
        with self._lock:
            return [it for it in self.items if it[0] > t]

    def still_since(self, t: float) -> float | None:
        """Receipt time of the Move(0,0,0) after t from which on every Move is zero (None: none yet)."""
        moves = [it for it in self.after(t) if it[1] == Api.MOVE]
        moving = [i for i, it in enumerate(moves) if it[2] != (0.0, 0.0, 0.0)]
        first = moving[-1] + 1 if moving else 0
        return moves[first][0] if first < len(moves) else None

    def first(self, t: float, api: int) -> float | None:
        return next((it[0] for it in self.after(t) if it[1] == api), None)


def _bridge(**kw):
    gep = _free_ep()
    return BridgeConfig(connect=(_free_ep(),), guard=GuardConfig(listen=(gep,), connect=(gep,)), **kw)


@contextlib.contextmanager
def _robot(bcfg, **guard_kw):
    with SimGo2(bcfg, endpoint=bcfg.connect[0]) as sim, \
            Guard(bcfg, robot_listen=(), robot_connect=bcfg.connect, **guard_kw) as guard:
        seen = _Seen(sim)
        sim.start()
        guard.start()
        yield sim, guard, seen


def _stats(values: list[float]) -> dict:
    v = np.asarray(values, dtype=float) * 1e3
    return {"n": int(v.size), "p50_ms": round(float(np.median(v)), 1) if v.size else None,
            "max_ms": round(float(v.max()), 1) if v.size else None}


def _streaming(guard, seen, n: int) -> bool:
    resumes = guard.events.of_kind("resume")
    return (guard.link.stop_reason is None and bool(resumes)
            and sum(it[1] == Api.MOVE for it in seen.after(resumes[-1].t)) >= n)


def bench_dead_camera(trials: int = 3, skipped: list[str] | None = None) -> list[float]:
    import zenoh

    reader = RecordingReader(SHIPPED)
    base = replay_config(load_config(ROOT / "configs" / "sim.yaml"), reader, "/camera/image")
    frames = []
    for raw in McapSource(reader):
        frames.append(bytes(raw.payload))
    skipped = [] if skipped is None else skipped
    warm = Pipeline(base)
    for k, jpeg in enumerate(frames[:3]):
        warm.step(k / 60, jpeg, (1.75, 2.75, 0.0))
    out = []
    for _ in range(3 * trials):  # a trial that stopped before the camera died (an overloaded host) is retried
        if len(out) == trials:
            break
        cam_ep = _free_ep()
        bcfg = _bridge().replace(listen=(cam_ep,))
        cfg = base.replace(bridge=bcfg, camera=base.camera.replace(
            source="zenoh", uri="lab/camera"), recording=base.recording.replace(enabled=False))
        with _robot(bcfg) as (sim, guard, seen), \
                SimMotive(cfg.pose.natnet.replace(command_port=0), cfg.pose.sim) as motive:
            motive.start(lambda: (lambda tr: (tr.x, tr.y, tr.yaw))(sim.truth()), sim.clock)
            cfg = cfg.replace(pose=cfg.pose.replace(source="natnet",
                                                    natnet=motive.client_config()))
            th = threading.Thread(target=run_live, args=(cfg,), kwargs={"assume_yes": True, "duration_s": 30.0},
                                  daemon=True)
            th.start()
            pub_cfg = session_config(bcfg, listen=(), connect=(cam_ep,), mode="peer", what="camera publisher")
            with zenoh.open(pub_cfg) as pub_session:
                pub = pub_session.declare_publisher("lab/camera")
                wait_for(lambda: pub.matching_status.matching, 30.0)
                t_next, k, t_dead = time.monotonic(), 0, None
                while (k < 90 or not _streaming(guard, seen, 100)) and k < 900 and th.is_alive():
                    pub.put(encode_compressed_image(time.time() + 1000.0, frames[k % len(frames)]))
                    t_dead = time.monotonic()
                    k += 1
                    t_next += 1 / 60
                    time.sleep(max(0.0, t_next - time.monotonic()))
                streaming = _streaming(guard, seen, 100)  # else the trial stopped before (e.g. an overloaded host)
            if streaming and wait_for(lambda: guard.link.latched is not None, 10.0) \
                    and seen.still_since(t_dead) is not None:
                out.append(seen.still_since(t_dead) - t_dead)
            else:
                skipped.append(str(guard.link.latched))
            guard.link.stop("bench trial ended")
            th.join(60.0)
    return out


def _probe(bcfg) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "bridge.planner_probe", bcfg.guard.connect[0], "0.4"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    if proc.stdout.readline().strip() != "armed":
        proc.kill()
        raise RuntimeError("bench faults: the planner probe did not arm the guard")
    return proc


def bench_planner(trials: int = 5, sig: int = signal.SIGKILL) -> list[float]:
    out = []
    for _ in range(trials):
        bcfg = _bridge()
        with _robot(bcfg) as (sim, guard, seen):
            proc = _probe(bcfg)
            try:
                if not wait_for(lambda: _streaming(guard, seen, 100), 30.0):
                    continue
                t0 = time.monotonic()
                os.kill(proc.pid, sig)
                if wait_for(lambda: guard.link.stop_reason is not None and seen.first(t0, Api.STOP_MOVE), 5.0):
                    out.append(seen.still_since(t0) - t0)
            finally:
                if sig == signal.SIGSTOP:
                    os.kill(proc.pid, signal.SIGCONT)
                proc.kill()
                proc.wait(30)
    return out


def bench_lost_planner_link(trials: int = 3) -> list[float]:
    out = []
    for _ in range(trials):
        bcfg = _bridge()
        with _robot(bcfg) as (sim, guard, seen):
            proxy = TcpProxy(int(bcfg.guard.listen[0].rsplit(":", 1)[1]))
            stop = threading.Event()
            with GuardClient(bcfg, connect=(f"tcp/127.0.0.1:{proxy.port}",)) as client:
                if not wait_for(lambda: client.guard_connected, 20.0):
                    continue
                client.rearm("bench")

                def stream():
                    while not stop.is_set():
                        client.submit(0.4, 0.0)
                        stop.wait(0.01)

                threading.Thread(target=stream, daemon=True).start()
                try:
                    if not wait_for(lambda: _streaming(guard, seen, 100), 20.0):
                        continue
                    t0 = time.monotonic()
                    proxy.drop()
                    if wait_for(lambda: guard.link.stop_reason is not None and seen.first(t0, Api.STOP_MOVE), 5.0):
                        out.append(seen.still_since(t0) - t0)
                finally:
                    stop.set()
    return out


def bench_lost_robot_peer(trials: int = 3) -> list[float]:
    out = []
    for _ in range(trials):
        bcfg = _bridge()
        stop = threading.Event()
        with _robot(bcfg) as (sim, guard, seen), GuardClient(bcfg) as client:
            if not wait_for(lambda: client.guard_connected, 20.0):
                continue
            client.rearm("bench")

            def stream():
                while not stop.is_set():
                    client.submit(0.4, 0.0)
                    stop.wait(0.01)

            threading.Thread(target=stream, daemon=True).start()
            try:
                if not wait_for(lambda: _streaming(guard, seen, 100), 20.0):
                    continue
                t0 = time.monotonic()
                sim.close()
                if wait_for(lambda: any(e.reason == "lost_peer" and e.t > t0 for e in guard.events.of_kind("stop")), 5.0):
                    ev = next(e for e in guard.events.of_kind("stop") if e.reason == "lost_peer" and e.t > t0)
                    out.append(ev.t - t0)
            finally:
                stop.set()
    return out


def bench_estop(presses: int = 10) -> list[float]:
    import can

    est = EStopConfig(enabled=True, interface="virtual", channel=f"bench-faults-{os.getpid()}", action="damp")
    bcfg = _bridge(estop=est)
    frame = lambda pressed: can.Message(  # noqa: E731
        arbitration_id=est.arbitration_id, data=[int(pressed)] + [0] * 7, is_extended_id=False)
    out = []
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=est.channel) as dev:
        task = dev.send_periodic(frame(False), est.period_s)
        try:
            with _robot(bcfg) as (sim, guard, seen), GuardClient(bcfg) as client:
                wait_for(lambda: client.guard_connected, 20.0)

                def stream():
                    while not stop.is_set():
                        client.submit(0.2, 0.0)
                        stop.wait(0.01)

                threading.Thread(target=stream, daemon=True).start()
                for _ in range(presses):
                    wait_for(lambda: not guard.link.estop.pressed, 2.0)
                    try:
                        client.rearm("bench")
                    except Exception:  # noqa: BLE001 - the heartbeat may still be settling
                        continue
                    if not wait_for(lambda: _streaming(guard, seen, 20), 10.0):
                        continue
                    task.stop()
                    t0 = time.monotonic()
                    dev.send(frame(True))
                    task = dev.send_periodic(frame(True), est.period_s)
                    if wait_for(lambda: seen.first(t0, Api.DAMP) is not None, 2.0):
                        out.append(seen.first(t0, Api.DAMP) - t0)
                    task.stop()
                    task = dev.send_periodic(frame(False), est.period_s)
                stop.set()
        finally:
            stop.set()
            task.stop()
    return out


def bench_faults(trials: int = 3) -> dict:
    """Every case of the module docstring; {case: {n, p50_ms, max_ms}} plus the targets."""
    skipped: list[str] = []
    res = {
        "dead_camera": {**_stats(bench_dead_camera(trials, skipped)), "skipped": skipped},
        "killed_planner": _stats(bench_planner(trials, signal.SIGKILL)),
        "frozen_planner": _stats(bench_planner(trials, signal.SIGSTOP)),
        "lost_planner_link": _stats(bench_lost_planner_link(trials)),
        "lost_robot_peer": _stats(bench_lost_robot_peer(trials)),
        "estop_damp": _stats(bench_estop(max(trials, 5))),
    }
    res["target_ms"] = {"dead_camera": 300.0, "killed_planner": 300.0, "frozen_planner": 250.0, "estop_damp": 50.0}
    res["load_avg_1min"] = round(os.getloadavg()[0], 2)
    return res
