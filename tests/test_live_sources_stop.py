"""Issue 13, findings 1 and 5: a dead camera stops the robot, on each live source.

Finding 1: with a Zenoh camera the robot drove on blind after the camera died (frames
stamped with ``time.time()``, the planner's ``now`` on ``time.monotonic()``: the stale
check never fired). Now every source stamps on this host's monotonic clock (a foreign
publisher's stamps through a measured offset; here the publisher's clock is 1000 s off)
and the run loop, which never blocks on the source, has the guard stop and latch once the
newest safety field is older than ``camera.stale_s``.
Finding 5: ``--duration`` was ignored while no robot state had arrived; stops were not
in the MCAP. Each run here records ``/events``.

Each test runs ``go2-safety run`` (``run_live``) against an in-process guard and simulated
Go2 on loopback Zenoh, with the shipped recording's frames as the camera.
"""

from __future__ import annotations

import http.server
import json
import os
import threading
import time
from pathlib import Path

import pytest
import zenoh

from _bridge_testkit import loopback, peer_config, wait_until
from bridge.guard import Guard
from bridge.rig import streamed_moves
from go2_safety.config import load_config
from go2_safety.experiment.faultbench import robot_guard_and_motive
from go2_safety.experiment.live import run_live
from go2_safety.experiment.replay import replay_config
from go2_safety.recording import Recorder, RecordingReader, open_recording
from perception.sources.mcap import McapSource
from perception.sources.zenoh import encode_compressed_image

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"
pytestmark = pytest.mark.network
N_FRAMES = 90  # 1.5 s at 60 fps, then the camera dies
SLACK_S = 0.1  # the frame being processed when the camera dies, the loop's poll, the wire


@pytest.fixture(scope="module")
def frames() -> list[bytes]:
    out = []
    for raw in McapSource(open_recording(SHIPPED)):
        out.append(bytes(raw.payload))
        if len(out) == N_FRAMES:
            break
    return out


@pytest.fixture(scope="module")
def base_config(frames):
    from go2_safety.experiment.pipeline import Pipeline

    cfg = load_config(ROOT / "configs" / "sim.yaml")
    cfg = replay_config(cfg, RecordingReader(SHIPPED), "/camera/image")  # homography, prompts of the recording
    warm = Pipeline(cfg)  # compile and warm up once, so that each run arms the guard at its first frame
    for k, jpeg in enumerate(frames[:3]):
        warm.step(k / 60, jpeg, (1.75, 2.75, 0.0))
    return cfg


def _config(base, tmp_path, camera: dict, listen: tuple = ()):
    ep, gep = loopback(), loopback()
    guard = base.bridge.guard.replace(listen=(gep,), connect=(gep,))
    return base.replace(
        camera=base.camera.replace(**camera),
        # stale_s, state_stale_s: the simulated robot and the guard share this process with the
        # pipeline; a loaded machine must not make the planner or the state look stale (what is
        # tested here is the camera; the guard's own watchdog is tested in test_bridge_guard.py)
        bridge=base.bridge.replace(listen=listen, connect=(ep,), guard=guard,
                                   stale_s=1.0, state_stale_s=1.0),
        recording=base.recording.replace(out_dir=str(tmp_path)),
    )


def _run_in_thread(cfg, duration_s: float, **kw) -> tuple[threading.Thread, dict]:
    result: dict = {}

    def target():
        try:
            result["rc"] = run_live(cfg, assume_yes=True, duration_s=duration_s, **kw)
        except BaseException as err:  # noqa: BLE001 - reported by the test
            result["error"] = err

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th, result


def _assert_camera_stop(cfg, guard, seen, t_dead: float) -> float:
    """The guard stopped and latched for the camera; return when the robot got the Move(0,0,0)
    from which on every Move is zero, after the camera's death [s]."""
    assert wait_until(lambda: guard.link.latched is not None and "camera lost" in str(guard.link.latched), 10.0), \
        guard.link.stop_reason
    assert wait_until(lambda: seen.still_since(t_dead) is not None, 10.0), "no Move(0,0,0) after the camera died"
    return seen.still_since(t_dead) - t_dead


def _events(tmp_path) -> list[dict]:
    (mcap,) = Path(tmp_path).glob("run_*.mcap")
    reader = RecordingReader(mcap)
    assert reader.channels()["/events"].schema_name == "go2_safety.Event"
    return [m.message for m in reader.messages("/events")]


def test_dead_zenoh_camera_on_another_clock_stops_the_robot_within_stale_s(base_config, frames, tmp_path):
    cam_ep = loopback()
    cfg = _config(base_config, tmp_path, {"source": "zenoh", "uri": "lab/camera"}, listen=(cam_ep,))
    with robot_guard_and_motive(cfg) as (sim, guard, seen, cfg):
        th, result = _run_in_thread(cfg, duration_s=N_FRAMES / 60 + 3.0)
        pub_session = zenoh.open(peer_config(connect=(cam_ep,)))
        try:
            pub = pub_session.declare_publisher("lab/camera")
            assert wait_until(lambda: pub.matching_status.matching or not th.is_alive(), 30.0), result
            assert th.is_alive(), result
            # stream until the run has armed the guard and streamed for N_FRAMES frames, then die
            period = 1.0 / 60
            t_next = time.monotonic()
            k, t_dead = 0, None
            while (k < N_FRAMES or streamed_moves(guard, seen) < 100) and k < 3000:  # >= 1 s of streaming
                jpeg = frames[k % len(frames)]
                pub.put(encode_compressed_image(time.time() + 1000.0, jpeg))  # the camera host's clock: 1000 s off
                t_dead = time.monotonic()
                k += 1
                t_next += period
                time.sleep(max(0.0, t_next - time.monotonic()))
            assert streamed_moves(guard, seen) >= 100, guard.link.stop_reason
        finally:
            pub_session.close()  # the camera dies
        delay = _assert_camera_stop(cfg, guard, seen, t_dead)
        assert delay <= cfg.camera.stale_s + SLACK_S, delay
        th.join(30.0)
    assert not th.is_alive() and result.get("rc") == 0, result
    ev = _events(tmp_path)
    kinds = [(e["kind"], e["reason"]) for e in ev]
    assert ("source_lost", "camera") in kinds and ("stop", "planner_fault") in kinds and ("rearm", "disarmed") in kinds


class _MjpegServer:
    """An HTTP MJPEG camera on loopback that serves frames at 60 fps until ``die`` is set, then
    hangs with the connection open (a dead camera) until ``release``."""

    def __init__(self, frames: list[bytes]) -> None:
        self.frames, self.release, self.die = frames, threading.Event(), threading.Event()
        self.t_dead: float | None = None
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - http.server's name
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                t_next = time.monotonic()
                try:
                    k = 0
                    while not outer.die.is_set():
                        jpeg = outer.frames[k % len(outer.frames)]
                        k += 1
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                                         % len(jpeg) + jpeg + b"\r\n")
                        self.wfile.flush()
                        outer.t_dead = time.monotonic()
                        t_next += 1.0 / 60
                        time.sleep(max(0.0, t_next - time.monotonic()))
                except OSError:
                    return
                outer.release.wait(60.0)  # hang with the connection open

            def log_message(self, *args):
                pass

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/stream.mjpg"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.release.set()
        self.server.shutdown()
        self.server.server_close()


def test_dead_opencv_stream_stops_the_robot_within_stale_s(base_config, frames, tmp_path):
    server = _MjpegServer(frames)
    cfg = _config(base_config, tmp_path, {"source": "opencv", "uri": server.url})
    try:
        with robot_guard_and_motive(cfg) as (sim, guard, seen, cfg):
            th, result = _run_in_thread(cfg, duration_s=60.0)
            assert wait_until(lambda: streamed_moves(guard, seen) >= 100 or not th.is_alive(), 60.0), result
            server.die.set()  # the camera dies
            assert wait_until(lambda: guard.link.latched is not None and "camera lost" in str(guard.link.latched), 30.0)
            t_dead = server.t_dead
            delay = _assert_camera_stop(cfg, guard, seen, t_dead)
            assert delay <= cfg.camera.stale_s + SLACK_S, delay
            server.release.set()  # the stream ends: reads fail, the source gives up, the run ends
            th.join(60.0)
        assert not th.is_alive() and result.get("rc") == 0, result
    finally:
        server.close()
    assert ("source_lost", "camera") in [(e["kind"], e["reason"]) for e in _events(tmp_path)]


def test_stalled_mcap_replay_stops_the_robot_then_enter_rearms(base_config, frames, tmp_path, monkeypatch):
    gap = tmp_path / "gap.mcap"
    with Recorder(gap) as rec:  # 1.5 s of frames, 2 s of nothing, 1 s of frames
        for k, jpeg in enumerate(frames + frames[:60]):
            rec.write_image("/camera/image", 1.0 + k / 60 + (2.0 if k >= N_FRAMES else 0.0), jpeg)
    yielded: list[float] = []  # when the replay hands out each frame
    original = McapSource.__iter__

    def spy(self):
        for raw in original(self):
            yielded.append(time.monotonic())
            yield raw

    monkeypatch.setattr(McapSource, "__iter__", spy)
    cfg = _config(base_config, tmp_path / "out", {"source": "mcap", "uri": str(gap)})
    r_fd, w_fd = os.pipe()
    with os.fdopen(r_fd, "r") as rearm_in, os.fdopen(w_fd, "w") as enter, robot_guard_and_motive(cfg) as (sim, guard, seen, cfg):
        th, result = _run_in_thread(cfg, duration_s=30.0, rearm_input=rearm_in)
        assert wait_until(lambda: guard.link.latched is not None and "camera lost" in str(guard.link.latched), 30.0)
        assert len(yielded) == N_FRAMES  # lost during the gap
        t_dead = yielded[-1]
        assert seen.after(t_dead)[0][0] - t_dead >= 0  # (a request after the last frame exists)
        delay = _assert_camera_stop(cfg, guard, seen, t_dead)
        assert delay <= cfg.camera.stale_s + SLACK_S, delay
        assert wait_until(lambda: len(yielded) >= N_FRAMES + 20, 20.0)  # frames are back ...
        assert guard.link.latched is not None  # ... but the stop stays latched
        assert all(it[2] in (None, (0.0, 0.0, 0.0)) for it in seen.after(t_dead + cfg.camera.stale_s + SLACK_S))
        enter.write("\n")  # the operator presses Enter on the run terminal
        enter.flush()
        assert wait_until(lambda: any(e.kind == "rearm" and "Enter" in e.message for e in guard.events.events), 10.0)
        th.join(60.0)  # the replay ends: the run stops the robot
    assert not th.is_alive() and result.get("rc") == 0, result
    kinds = [(e["kind"], e["reason"]) for e in _events(tmp_path / "out")]
    assert ("source_lost", "camera") in kinds and ("source_back", "camera") in kinds
    assert sum(k == "rearm" for k, _ in kinds) >= 2  # armed by the run, re-armed by Enter


def test_duration_is_honoured_while_no_robot_state_arrives(base_config, tmp_path):
    from go2_safety.pose.natnet_server import SimMotive

    cfg = _config(base_config, tmp_path, {"source": "zenoh", "uri": "lab/camera"})
    with Guard(cfg.bridge, robot_listen=(), robot_connect=cfg.bridge.connect) as guard, \
            SimMotive(cfg.pose.natnet.replace(command_port=0), cfg.pose.sim) as motive:
        guard.start()  # no robot behind the guard: no state ever arrives
        motive.start(lambda: (1.75, 2.75, 0.0), guard.clock)
        cfg = cfg.replace(pose=cfg.pose.replace(source="natnet",
                                                natnet=motive.client_config()))
        th, result = _run_in_thread(cfg, duration_s=1.0)
        th.join(60.0)
        assert not th.is_alive(), "run ignored --duration without a robot state"
        assert result.get("rc") == 0, result
    assert guard.link.latest_state() is None
    assert "run ended" in json.dumps(_events(tmp_path))
