"""The live view's publisher: only what a client subscribes to is built and sent, heavy channels are
throttled, and a recorder without a file hands the loop's objects over by reference.

References: a counted stand-in for the SDK channel (what was handed to the SDK and when), the
arithmetic of a rate limit over synthetic log times, the grid's own array decoded from the bytes
a Foxglove protocol client (tests/_foxglove_ws_client.py) receives, and the MCAP file an
annotated recorder writes from the same pipeline outputs.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from _bridge_testkit import wait_until
from _foxglove_ws_client import connect_when_up

from go2_safety.config import LiveViewConfig, load_config
from go2_safety.errors import ConfigError
from go2_safety.liveview import ChannelSpec, LiveView
from go2_safety.recording import Recorder, RecordingReader
from go2_safety.recording import messages as m

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"
pytestmark = pytest.mark.network


class _CountingChannel:
    """Stands in for the SDK channel: a subscribed client, and what it was handed."""

    def __init__(self) -> None:
        self.log_times: list[int] = []

    def has_sinks(self) -> bool:
        return True

    def log(self, data, log_time=None) -> None:
        self.log_times.append(log_time)

    def close(self) -> None:
        pass


def _subscribe_until_live(client, view: LiveView, topics, timeout: float = 60.0) -> None:
    """Subscribe, and again to the channels the server has not taken the subscription for: on a loaded
    machine the SDK's server can refuse one for a channel it has just advertised ('unknown channel')."""
    deadline = time.monotonic() + timeout
    missing = list(topics)
    while missing:
        assert time.monotonic() < deadline, f"the server never took the subscriptions to {missing}"
        client.subscribe(missing)
        wait_until(lambda: all(view._channels[t].has_sinks() for t in missing), 2.0)
        missing = [t for t in missing if not view._channels[t].has_sinks()]


def _feed(view: LiveView, topic: str, schema: str, times_s) -> _CountingChannel:
    view._open(ChannelSpec(topic, schema, "protobuf", b"", "protobuf"))
    fake = view._channels[topic] = _CountingChannel()
    for t in times_s:
        view._publish(topic, int(round(t * 1e9)), b"x")
    return fake


def test_rate_limits_thin_fast_grids_to_the_limit_and_pass_the_camera_whole():
    cfg = LiveViewConfig(max_rate_hz={"foxglove.Grid": 10.0, "/fast/grid": 15.0})
    rng = np.random.default_rng(0)
    with LiveView("127.0.0.1", 0, config=cfg) as view:
        t60 = 1000.0 + np.arange(600) / 60.0  # 10 s at 60 Hz
        grid = _feed(view, "/safety/h", "foxglove.Grid", t60)
        # 10 s at 10 Hz: 100, and the bucket's 1.5 messages of burst at the start
        assert 100 <= len(grid.log_times) <= 102
        t = np.asarray(grid.log_times) / 1e9
        assert max(np.sum((t >= a) & (t < a + 1.0)) for a in t) <= 11  # any 1 s holds at most 10 (+1 of burst)
        camera = _feed(view, "/camera/image", "foxglove.CompressedImage", t60)
        assert len(camera.log_times) == 600  # not named in max_rate_hz: the camera's own rate
        jittered = 2000.0 + np.arange(100) / 10.0 + rng.uniform(-0.02, 0.02, 100)
        exact = _feed(view, "/perception/occupancy", "foxglove.Grid", jittered)
        assert len(exact.log_times) == 100  # a stream at the limit (20 ms jitter) passes whole
        fast = _feed(view, "/fast/grid", "foxglove.Grid", t60)  # the topic key wins over the schema key
        assert 150 <= len(fast.log_times) <= 152


def test_live_view_config_names_the_bad_field():
    with pytest.raises(ConfigError, match="max_rate_hz"):
        load_config_from({"liveview": {"max_rate_hz": {"foxglove.Grid": 0.0}}})
    with pytest.raises(ConfigError, match="queue_size"):
        load_config_from({"liveview": {"queue_size": 0}})


def load_config_from(data):
    from go2_safety.config import config_from_dict

    return config_from_dict(data, "test")


def test_nothing_is_built_or_sent_for_channels_no_client_subscribes_to(monkeypatch):
    built = []
    real_grid = m.grid

    def counting_grid(*args, **kwargs):
        built.append(args[0])
        return real_grid(*args, **kwargs)

    monkeypatch.setattr(m, "grid", counting_grid)
    arrays = [np.arange(12, dtype=np.float32).reshape(3, 4) * (k + 1) for k in range(8)]
    with LiveView("127.0.0.1", 0, config=LiveViewConfig(max_rate_hz={})) as view:
        rec = Recorder(None, live=view.direct)  # runs on the publisher thread, through defer()
        with connect_when_up(view.url, time.monotonic() + 30) as client:
            view.defer(rec.write_grid, "/g", 0.0, arrays[0], (0.0, 0.0), 0.05)  # opens the channel
            client.wait_for_topics(["/g"], time.monotonic() + 30)
            for k in (1, 2, 3):  # nobody subscribes: not even built
                view.defer(rec.write_grid, "/g", float(k), arrays[k], (0.0, 0.0), 0.05)
            assert wait_until(view.idle, 30.0)
            assert built == [0.0]
            _subscribe_until_live(client, view, ["/g"])
            for k in range(4, 8):
                view.defer(rec.write_grid, "/g", float(k), arrays[k], (0.0, 0.0), 0.05)
            got = []
            client.poll_until(lambda: len(got) >= 4, time.monotonic() + 30, lambda r: got.append(r.message))
    assert built == [0.0, 4.0, 5.0, 6.0, 7.0]
    assert len(got) == 4
    for k, g in zip(range(4, 8), got):
        vals = np.frombuffer(g.data, dtype="<f4").reshape(3, 4)
        assert np.array_equal(vals[::-1], arrays[k])  # row 0 of the message is the grid origin (largest y last)


@pytest.mark.parametrize("build", ["publisher", "loop"])
def test_without_a_file_a_subscribed_client_gets_the_file_bytes(tmp_path, build):
    """A file-less annotated recorder builds the subscribed channels (on the publisher thread from
    references the loop hands over, or on the loop thread); what a subscribed client receives equals
    what a file recorder writes from the same pipeline outputs, byte for byte."""
    from go2_safety.experiment.annotations import AnnotatedRecorder
    from go2_safety.experiment.pipeline import Pipeline
    from go2_safety.experiment.replay import CAMERA_TOPIC, POSE_TOPIC, _image_payload, _jpeg_or_none, replay_config
    from go2_safety.recording import pose_to_xyyaw

    reader = RecordingReader(SHIPPED)
    cfg = replay_config(load_config(ROOT / "configs" / "sim.yaml"), reader, CAMERA_TOPIC)
    cfg = cfg.replace(recording=cfg.recording.replace(record_h_every=2))
    pipeline = Pipeline(cfg, "mpc-dcbf")
    frames = [msg for msg in reader.messages([CAMERA_TOPIC, POSE_TOPIC], end=0.25)]
    pose = tuple(float(v) for v in cfg.arena.goal) + (0.0,)
    topics = ["/camera/image", "/robot/pose", "/perception/occupancy", "/safety/h", "/scene", "/camera/annotations",
              "/planner/command", "/planner/diagnostics"]
    got: dict[str, list[bytes]] = {}
    with LiveView("127.0.0.1", 0, config=LiveViewConfig(max_rate_hz={}, build_without_file=build)) as view:
        with connect_when_up(view.url, time.monotonic() + 60) as client, \
                AnnotatedRecorder(tmp_path / "file.mcap", cfg, "mpc-dcbf") as file_rec, \
                AnnotatedRecorder(None, cfg, "mpc-dcbf", live=view) as live_rec:
            subscribed_from = None
            for msg in frames:
                if msg.topic == POSE_TOPIC:
                    pose = pose_to_xyyaw(msg.message)
                    continue
                cmd = pipeline.step(msg.stamp, _image_payload(msg), pose)
                jpeg = _jpeg_or_none(msg)
                file_rec.frame(msg.stamp, jpeg, pose, cmd, pipeline)
                live_rec.frame(msg.stamp, jpeg, pose, cmd, pipeline)
                if subscribed_from is None:  # the first frame advertised the channels; subscribe, then go on
                    client.wait_for_topics(topics, time.monotonic() + 60)
                    _subscribe_until_live(client, view, topics)
                    subscribed_from = msg.stamp
            client.poll_until(lambda: view.idle() and len(got.get("/planner/command", [])) >= 2,
                              time.monotonic() + 30, lambda r: got.setdefault(r.topic, []).append(r.payload), 0.5)
            while True:  # what is left in the socket
                try:
                    r = client.poll(0.5)
                except TimeoutError:
                    break
                if r is not None:
                    got.setdefault(r.topic, []).append(r.payload)
    assert view.stats()["errors"] == 0 and view.stats()["dropped"] == 0
    assert (view.stats()["deferred"] > 0) == (build == "publisher")
    file_msgs: dict[str, list[bytes]] = {}
    for fm in RecordingReader(tmp_path / "file.mcap").messages(topics, decode=False):
        if fm.stamp > subscribed_from + 1e-9:  # the frames after the one that opened the channels
            file_msgs.setdefault(fm.topic, []).append(bytes(fm.data))
    n_frames = sum(1 for f in frames if f.topic == CAMERA_TOPIC and f.stamp > subscribed_from + 1e-9)
    assert n_frames >= 8
    for topic in topics:
        assert file_msgs.get(topic) and got.get(topic) == file_msgs[topic], (topic, len(got.get(topic, [])))
    assert len(got["/camera/image"]) == n_frames and len(got["/safety/h"]) >= n_frames // 2 - 1
