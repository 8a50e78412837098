"""The Foxglove live view, checked with a client that speaks the Foxglove WebSocket protocol.

The client (tests/_foxglove_ws_client.py) is written from the protocol specification; images
are checked by tests/_foxglove_images.py (JPEG SOI/EOI markers, cv2.imdecode), grids by the
foxglove.Grid byte layout, poses against the recording the replay reads.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from _bridge_testkit import free_port, wait_until
from _foxglove_images import assert_images_open_in_foxglove, check_image
from _foxglove_ws_client import connect_when_up

from go2_safety.config import load_config
from go2_safety.errors import InputError
from go2_safety.liveview import ChannelSpec, LiveView, parse_endpoint
from go2_safety.recording import RecordingReader, Recorder

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"
pytestmark = pytest.mark.network


def _grid_values(g) -> np.ndarray:
    """A single-field float32/uint8 foxglove.Grid -> (rows, cols) array, row 0 at the grid origin (spec layout)."""
    (f,) = g.fields
    dtype = {7: np.float32, 1: np.uint8}[f.type]  # PackedElementField.NumericType: UINT8 = 1, FLOAT32 = 7
    rows = len(g.data) // g.row_stride
    assert rows * g.row_stride == len(g.data) and g.cell_stride == np.dtype(dtype).itemsize
    return np.frombuffer(g.data, dtype=np.dtype(dtype).newbyteorder("<")).reshape(rows, g.column_count)


def test_live_replay_streams_decodable_images_a_grid_and_a_pose(tmp_path):
    port = free_port()
    out = tmp_path / "annotated.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "go2_safety", "-q", "replay", str(SHIPPED), "--realtime", "--foxglove",
         f"127.0.0.1:{port}", "--out", str(out), "--json"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got: dict[str, list] = {}
    try:
        client = connect_when_up(f"ws://127.0.0.1:{port}", time.monotonic() + 120)
        with client:
            assert client.server_info == {} or client.server_info.get("op") == "serverInfo"
            wanted = ["/camera/image", "/safety/h", "/perception/occupancy", "/robot/pose", "/scene"]
            client.wait_for_topics(wanted, time.monotonic() + 120)
            schemas = {t: client.channels[c]["schemaName"] for t, c in client.topics().items()}
            assert schemas["/camera/image"] == "foxglove.CompressedImage" and schemas["/safety/h"] == "foxglove.Grid"
            assert schemas["/robot/pose"] == "foxglove.PoseInFrame" and schemas["/scene"] == "foxglove.SceneUpdate"
            client.subscribe(wanted)
            deadline = time.monotonic() + 120

            def enough() -> bool:
                return (len(got.get("/camera/image", [])) >= 5 and "/safety/h" in got and "/robot/pose" in got
                        and "/perception/occupancy" in got)

            while not enough() and time.monotonic() < deadline:
                try:
                    r = client.poll(1.0)
                except TimeoutError:
                    continue
                except Exception:  # the replay ended and closed the server
                    break
                if r is not None:
                    got.setdefault(r.topic, []).append(r.message)
    finally:
        stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr[-2000:]
    assert json.loads(stdout.strip().splitlines()[-1])["frames"] == 180
    assert len(got.get("/camera/image", [])) >= 5, {t: len(v) for t, v in got.items()}
    for img in got["/camera/image"]:
        assert check_image(bytes(img.data), img.format).shape[:2] == (480, 640)
    h = got["/safety/h"][0]
    arena = load_config(ROOT / "configs" / "sim.yaml").arena  # the replay's default config
    cols = int(round(arena.size[0] / arena.resolution))
    assert h.column_count == cols and math.isclose(h.cell_size.x, arena.resolution, rel_tol=1e-6)
    assert (h.pose.position.x, h.pose.position.y) == pytest.approx(tuple(arena.origin))
    hv = _grid_values(h)
    assert hv.shape[1] == cols and np.isfinite(hv).all() and hv.max() > 0.0 > hv.min()
    occ = _grid_values(got["/perception/occupancy"][0])
    assert set(np.unique(occ)) <= {0, 1, 2} and (occ > 0).any()
    # the pose is the recording's (the robot holds its start pose in the shipped recording)
    rec_pose = next(RecordingReader(SHIPPED).messages("/robot/pose")).message.pose.position
    live_pose = got["/robot/pose"][0].pose.position
    assert (live_pose.x, live_pose.y) == pytest.approx((rec_pose.x, rec_pose.y), abs=1e-9)
    # live bytes are the file's bytes; the file opens with every image visible
    file_images = {bytes(m.message.data) for m in RecordingReader(out).messages("/camera/image")}
    assert {bytes(m.data) for m in got["/camera/image"]} <= file_images
    assert assert_images_open_in_foxglove(out) == {"/camera/image": 180}


class _BlockingChannel:
    """Stands in for the SDK channel: the first log() blocks until released (a stalled publisher)."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self.release = threading.Event()
        self.logged: list[bytes] = []

    def has_sinks(self):
        return True  # a subscribed client

    def log(self, data, log_time=None):
        self.entered.set()
        self.release.wait(30)
        self.logged.append(data)

    def close(self):
        pass


def test_a_stalled_publisher_never_blocks_the_loop_and_drops_the_oldest():
    with LiveView("127.0.0.1", 0, queue_size=4) as view:
        view.advertise(ChannelSpec("/t", "go2_safety.Json", "jsonschema", b"{}", "json"))
        assert wait_until(lambda: "/t" in view._channels, 30.0)
        fake = view._channels["/t"] = _BlockingChannel()
        view.offer("/t", b"0")
        assert fake.entered.wait(30)            # the publisher holds message 0 and is stuck in log()
        for k in range(1, 10_001):              # the loop goes on: offer() returns while the publisher is stuck
            view.offer("/t", str(k).encode())
        assert view.dropped == 10_000 - 4
        fake.release.set()
        assert wait_until(lambda: len(fake.logged) == 5, 30.0)
    assert fake.logged == [b"0", b"9997", b"9998", b"9999", b"10000"]  # the newest 4 survive
    assert view.stats()["published"] == 5


def test_recorder_without_a_file_feeds_only_the_live_view(tmp_path):
    class Sink:
        def __init__(self):
            self.specs, self.msgs = [], []

        def advertise(self, spec):
            self.specs.append(spec)

        def offer(self, topic, data):
            self.msgs.append((topic, data))

    sink = Sink()
    with Recorder(None, live=sink) as rec:
        rec.write_pose("/robot/pose", 1.0, 1.75, 2.75, 0.5)
        rec.write_json("/planner/diagnostics", 1.0, {"h": 0.3, "alpha": 0.8, "solve_time_s": 1e-3, "status": "solved"},
                       schema="go2_safety.PlannerDiagnostics")
    assert [s.schema_name for s in sink.specs] == ["foxglove.PoseInFrame", "go2_safety.PlannerDiagnostics"]
    assert sink.specs[0].schema_encoding == "protobuf" and sink.specs[1].schema_encoding == "jsonschema"
    assert [t for t, _ in sink.msgs] == ["/robot/pose", "/planner/diagnostics"]
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(InputError, match="file path or a live view"):
        Recorder(None)


@pytest.mark.parametrize("text, expected", [("127.0.0.1:8765", ("127.0.0.1", 8765)), (":9000", ("127.0.0.1", 9000)),
                                            ("0.0.0.0:0", ("0.0.0.0", 0)), ("[::1]:8765", ("::1", 8765))])
def test_parse_endpoint(text, expected):
    assert parse_endpoint(text) == expected


@pytest.mark.parametrize("bad", ["127.0.0.1:http", "127.0.0.1:70000", "host:"])
def test_bad_endpoint_is_a_clear_error(bad):
    with pytest.raises(InputError, match="HOST:PORT"):
        parse_endpoint(bad)


def test_port_in_use_is_a_clear_error_and_cli_exit_2(tmp_path):
    with LiveView("127.0.0.1", 0) as view:
        with pytest.raises(InputError, match="port in use"):
            LiveView("127.0.0.1", view.port)
        proc = subprocess.run([sys.executable, "-m", "go2_safety", "-q", "replay", str(SHIPPED), "--out",
                               str(tmp_path / "o.mcap"), "--foxglove", f"127.0.0.1:{view.port}"],
                              cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "port in use" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o.mcap").exists()  # nothing ran


def test_sim_go2_streams_the_simulated_robot(tmp_path):
    port, zport = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "go2_safety", "-q", "sim-go2", "--listen", f"tcp/127.0.0.1:{zport}",
                             "--duration", "120", "--foxglove", f"127.0.0.1:{port}"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got: dict[str, object] = {}
    try:
        with connect_when_up(f"ws://127.0.0.1:{port}", time.monotonic() + 120) as client:
            client.wait_for_topics(["/sim/pose", "/sim/state", "/sim/scene"], time.monotonic() + 60)
            client.subscribe(["/sim/pose", "/sim/state"])
            client.poll_until(lambda: len(got) >= 2, time.monotonic() + 60,
                              lambda r: got.__setitem__(r.topic, r.message))
    finally:
        proc.terminate()  # SIGTERM: the simulator closes its session and the live view
        _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-2000:]  # 130: ended by a signal, cleanly
    pose = got["/sim/pose"].pose
    assert got["/sim/pose"].frame_id == "world" and math.isfinite(pose.position.x) and math.isfinite(pose.position.y)
    assert abs(pose.orientation.x) + abs(pose.orientation.y) == 0.0  # planar: a rotation about z only
    state = got["/sim/state"]
    assert {"vx", "vy", "cmd_vx", "damped"} <= set(state) and state["damped"] is False


def test_stop_events_reach_the_client_as_messages_and_status_notices():
    with LiveView("127.0.0.1", 0) as view:
        with connect_when_up(view.url, time.monotonic() + 30) as client:
            rec = Recorder(None, live=view)
            event = {"kind": "stop", "reason": "source_lost", "message": "camera: no frame for 0.3 s", "origin": "planner",
                     "t": 1.0, "wall": 1.0, "count": 1}
            rec.write_json("/events", 1.0, event, schema="go2_safety.Event")
            client.wait_for_topics(["/events"], time.monotonic() + 30)
            client.subscribe(["/events"])
            got = None
            deadline = time.monotonic() + 30
            last_write = time.monotonic()
            while time.monotonic() < deadline and (got is None or not client.statuses):
                if got is None and time.monotonic() - last_write > 0.5:
                    # the first one may have gone out before the subscription: send it again until one arrives
                    # (status notices and other frames keep poll() busy, so this cannot wait for a timeout)
                    rec.write_json("/events", 1.1, event, schema="go2_safety.Event")
                    last_write = time.monotonic()
                try:
                    r = client.poll(0.5)
                except TimeoutError:
                    continue
                if r is not None:
                    got = r.message
            rec.close()
    assert got == event
    st = client.statuses[0]
    assert st["level"] == 2 and "camera: no frame for 0.3 s" in st["message"]  # 2: error (protocol's StatusLevel)


def test_the_sdk_server_speaks_foxglove_sdk_v1_only():
    """foxglove-sdk 0.30's server accepts the subprotocol foxglove.sdk.v1 and refuses the older name."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    with LiveView("127.0.0.1", 0) as view:
        with connect(view.url, subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"], open_timeout=30) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            info = json.loads(ws.recv(timeout=30))
            assert info["op"] == "serverInfo" and info["name"] == "go2-safety"
        with pytest.raises(InvalidStatus):
            with connect(view.url, subprotocols=["foxglove.websocket.v1"], open_timeout=30):
                pass
