"""MCAP replay source: the shipped recording through the pipeline against its ground truth;
RawImage channels, bad messages and truncated files."""

from __future__ import annotations


import cv2
import numpy as np
import pytest

from go2_safety.recording import Recorder, open_recording, read_messages
from perception.bench import SHIPPED, load_frames, make_pipeline
from perception.frames import FrameMonitor, FrameStatus
from perception.sources.mcap import McapSource
from go2_safety.scene import ScenarioConfig


def test_shipped_recording_replays_within_2cm_of_its_ground_truth():
    truth = {round(m.stamp, 6): m.message for m in read_messages(SHIPPED, "/truth/ground_truth")}
    frames = load_frames(SHIPPED)
    assert len(frames) == len(truth) == 180
    pipe = make_pipeline("prompt", ScenarioConfig().sample(0))
    errs = []
    for stamp, jpeg, pose in frames:
        res = pipe.step(stamp, jpeg, pose)
        assert res.ok, res.detail
        gt = truth[round(stamp, 6)]
        # floor phase, in view, and not touching the robot's mask (the robot holds its spot here)
        if gt["ball_phase"] != "floor" or gt["ball_robot_clearance"] < 0.25:
            continue
        assert len(res.centroids) == 1
        errs.append(np.linalg.norm(res.centroids[0] - np.array(gt["ball_position"][:2])))
    assert len(errs) > 30
    assert max(errs) <= 0.02, max(errs)


def _frame(k):
    img = np.full((48, 64, 3), 100, np.uint8)
    cv2.circle(img, (10 + 4 * k, 24), 5, (40, 40, 215), -1)
    return img


def test_raw_and_compressed_channels_and_a_bad_message(tmp_path):
    path = tmp_path / "r.mcap"
    with Recorder(path) as rec:
        for k in range(4):
            rec.write_raw_image("/raw", k / 60, _frame(k))
            rec.write_raw_image("/mono", k / 60, cv2.cvtColor(_frame(k), cv2.COLOR_BGR2GRAY))
            data = cv2.imencode(".jpg", _frame(k))[1].tobytes()
            rec.write_image("/jpeg", k / 60, data[:40] if k == 2 else data)  # frame 2 truncated
    raw = list(McapSource(open_recording(path), "/raw"))
    assert [f.stamp for f in raw] == pytest.approx([0, 1 / 60, 2 / 60, 3 / 60])
    assert all(np.array_equal(f.payload, _frame(k)) for k, f in enumerate(raw))
    mono = list(McapSource(open_recording(path), "/mono"))
    assert mono[0].payload.shape == (48, 64, 3)
    mon = FrameMonitor(64, 48, 60.0, 0.1)
    statuses = [mon.check(f.stamp, f.payload).status for f in McapSource(open_recording(path), "/jpeg")]
    assert statuses == [FrameStatus.OK, FrameStatus.OK, FrameStatus.UNDECODABLE, FrameStatus.DROPPED]


def test_truncated_recording_gives_its_intact_frames(tmp_path):
    path = tmp_path / "cut.mcap"
    with Recorder(path, chunk_size=4096) as rec:
        for k in range(40):
            rec.write_image("/jpeg", k / 60, cv2.imencode(".png", _frame(k % 10))[1].tobytes(), fmt="png")
    data = path.read_bytes()
    cut = tmp_path / "cut2.mcap"
    cut.write_bytes(data[: len(data) // 2])
    src = McapSource(open_recording(cut), "/jpeg")
    got = list(src)
    assert 5 < len(got) < 40
    assert src.error  # says what was lost
    assert np.all(np.diff([f.stamp for f in got]) > 0)


def test_unknown_topic_is_named(tmp_path):
    from go2_safety.errors import RecordingError

    with pytest.raises(RecordingError, match="/nope"):
        McapSource(open_recording(SHIPPED), "/nope")
    with pytest.raises(RecordingError, match="not an image"):
        McapSource(open_recording(SHIPPED), "/robot/pose")


def test_perceive_command_replays_a_recording(tmp_path, capsys):
    """camera.source: mcap through open_source and the CLI (prompts of the recorded scenario)."""
    import json

    import yaml

    from go2_safety.cli import main
    from go2_safety.config import Config
    from go2_safety.scene.operator import configure_for_scenario

    cfg = configure_for_scenario(Config(), ScenarioConfig().sample(0))
    data = cfg.model_dump(mode="json")
    info = next(read_messages(SHIPPED, "/camera/info")).message  # the recorded camera's calibration
    k = info["K"]
    data["camera"].update({"source": "mcap", "uri": str(SHIPPED), "topic": "/camera/image",
                           "homography": info["pixel_to_floor_homography"],
                           "intrinsics": [k[0][0], k[1][1], k[0][2], k[1][2]]})
    path = tmp_path / "replay.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["perceive", "--config", str(path), "--frames", "120", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 120 and summary["status"] == {"ok": 120} and summary["max_obstacles"] == 1
