"""`go2-safety run`: confirmation, a dry run against the simulated Go2, StopMove at the end."""

from __future__ import annotations

import io
import threading
from pathlib import Path

import pytest

from bridge import SimGo2
from bridge.guard import Guard
from bridge.requests import Api, parse_move
from go2_safety.config import load_config
from go2_safety.experiment.dodgeball import loopback_endpoint
from go2_safety.experiment.live import confirm, run_live
from go2_safety.recording import RecordingReader, open_recording
from _foxglove_images import assert_images_open_in_foxglove

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"
pytestmark = pytest.mark.network


def _dry_run_config(tmp_path, ep, guard_ep=None):
    cfg = load_config(ROOT / "configs" / "sim.yaml")
    gep = guard_ep or loopback_endpoint()
    guard = cfg.bridge.guard.replace(listen=(gep,), connect=(gep,))
    return cfg.replace(
        # camera.stale_s 0.5 s: a loaded test machine must not make every field stale before its
        # command is sent (the dead-camera timing with the default is tested in test_live_sources_stop.py)
        camera=cfg.camera.replace(source="mcap", uri=str(SHIPPED), stale_s=0.5),
        bridge=cfg.bridge.replace(listen=(), connect=(ep,), guard=guard),
        recording=cfg.recording.replace(out_dir=str(tmp_path)),
    )


class _LiveSink:
    """Stands in for go2_safety.liveview.LiveView: what run_live offers to it."""

    def __init__(self):
        self.specs, self.counts = [], {}

    def advertise(self, spec):
        self.specs.append(spec)

    def offer(self, topic, data):
        self.counts[topic] = self.counts.get(topic, 0) + 1


class _NotATerminal(io.StringIO):
    def isatty(self):
        return False


def test_no_confirmation_without_a_terminal(tmp_path, capsys):
    cfg = _dry_run_config(tmp_path, "tcp/127.0.0.1:9")
    assert confirm(cfg, "mpc-dcbf", assume_yes=False, stream=_NotATerminal("yes\n")) is False
    out = capsys.readouterr()
    assert "controller: mpc-dcbf" in out.out and "--yes" in out.err


@pytest.mark.parametrize("replan", ["frame", "tick"])
def test_dry_run_streams_moves_then_stop_move_and_records(tmp_path, replan):
    ep = loopback_endpoint()
    cfg = _dry_run_config(tmp_path, ep)
    cfg = cfg.replace(controller=cfg.controller.replace(replan=replan))
    from go2_safety.experiment.pipeline import Pipeline
    from go2_safety.experiment.replay import replay_config
    from perception.sources.mcap import McapSource

    # The pipeline's first step compiles its kernels (seconds); run warms up before it arms the
    # guard, and the shipped recording is only 3 s long: compile once here.
    warm = Pipeline(replay_config(cfg, RecordingReader(SHIPPED), "/camera/image"))
    for k, raw in zip(range(2), McapSource(open_recording(SHIPPED))):
        warm.step(k / 60, raw.payload, (1.75, 2.75, 0.0))
    seen: list[tuple[int, tuple | None]] = []
    lock = threading.Lock()

    def listener(request, _t):
        api = request.header.identity.api_id
        with lock:
            seen.append((api, parse_move(request) if api == Api.MOVE else None))

    from go2_safety.pose.natnet_server import SimMotive

    with SimGo2(cfg.bridge, endpoint=ep) as sim, Guard(cfg.bridge, simulator=True) as guard, \
            SimMotive(cfg.pose.natnet.replace(command_port=0), cfg.pose.sim) as motive:
        sim.add_listener(listener)
        sim.start()
        guard.start()
        motive.start(lambda: (lambda tr: (tr.x, tr.y, tr.yaw))(sim.truth()), sim.clock)  # the pose from "Motive"
        cfg = cfg.replace(pose=cfg.pose.replace(natnet=motive.client_config()))
        live = _LiveSink()
        assert run_live(cfg, assume_yes=True, duration_s=3.0, live=live) == 0  # the ball leaves the ramp at 0.7 s
    with lock:
        apis = [a for a, _ in seen]
    assert apis.count(Api.MOVE) >= 50          # ~100 Hz streaming for ~3 s
    assert Api.STOP_MOVE in apis[-3:]          # the run ends with StopMove
    moving = [m for a, m in seen if a == Api.MOVE and m is not None and abs(m[0]) + abs(m[1]) > 0.05]
    assert moving, "the planner commanded the robot out of the ball's way at least once"
    mcaps = list(Path(tmp_path).glob("run_*.mcap"))
    assert len(mcaps) == 1
    ch = RecordingReader(mcaps[0]).channels()
    # 2 s at 60 fps, less the frames before the first robot state arrived and those the loop
    # skipped for newer ones while busy (it always plans on the newest frame)
    assert ch["/camera/image"].count >= 10
    if replan == "frame":  # a command per frame
        assert ch["/planner/command"].count == ch["/camera/image"].count
    else:  # a plan at the loop's wake-ups (at most bridge.rate_hz; about one per frame on a busy
        # 2-core machine, where the loop seldom waits between frames), each recorded
        assert ch["/planner/command"].count >= 0.9 * ch["/camera/image"].count
        assert ch["/planner/diagnostics"].count == ch["/planner/command"].count
    assert assert_images_open_in_foxglove(mcaps[0])["/camera/image"] == ch["/camera/image"].count
    # the live view (--foxglove) got every recorded channel with the file's schemas, message for message
    assert {s.topic: s.schema_name for s in live.specs} == {t: c.schema_name for t, c in ch.items()}
    assert {t: live.counts[t] for t in ch} == {t: c.count for t, c in ch.items()}
