"""The committed dodgeball recording and the record-scenario / recording / bench commands."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from go2_safety.cli import main
from go2_safety.recording import RecordingReader, read_messages
from go2_safety.scene import AnalyticBall, OverheadCamera, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"


def test_shipped_recordings_are_small():
    total = sum(p.stat().st_size for p in (ROOT / "data" / "recordings").glob("*.mcap"))
    assert 0 < total <= 5_000_000


def test_shipped_recording_channels_and_ground_truth():
    reader = RecordingReader(SHIPPED)
    chans = reader.channels()
    assert chans["/camera/image"].schema_name == "foxglove.CompressedImage" and chans["/camera/image"].count == 180
    assert chans["/truth/ground_truth"].schema_name == "go2_safety.GroundTruth"
    assert chans["/robot/pose"].schema_name == "foxglove.PoseInFrame"
    assert chans["/scene"].schema_name == "foxglove.SceneUpdate"
    import mcap.reader

    with open(SHIPPED, "rb") as f:
        meta = {m.name: m.metadata for m in mcap.reader.make_reader(f).iter_metadata()}
    sc = scenario_from_dict(json.loads(meta["go2_safety"]["scenario"]))
    assert sc.robot_start == (1.75, 2.75) and 1.0 <= sc.foot_speed <= 6.0
    ref = AnalyticBall(sc)
    (info,) = [m.message for m in read_messages(SHIPPED, "/camera/info")]
    cam = OverheadCamera(info["width"], info["height"], tuple(np.array(info["K"])[[0, 1, 0, 1], [0, 1, 2, 2]]),
                         tuple(info["camera_centre"]), np.array(info["R_world_to_camera"]))
    truth = {m.log_time_ns: m.message for m in read_messages(SHIPPED, "/truth/ground_truth")}
    checked = 0
    for stamp, img in reader.images("/camera/image", start=0.5, end=1.5):
        gt = truth[int(round(stamp * 1e9))]
        assert np.allclose(gt["ball_position"], ref.position(stamp), atol=1e-6)
        if gt["ball_robot_clearance"] < 0.2:  # the robot holds still in this recording and hides the ball
            continue
        # the ball seen in the JPEG, back-projected onto the plane through its centre
        px = img.astype(int)
        mask = (px[..., 2] > 90) & (px[..., 2] - np.maximum(px[..., 0], px[..., 1]) > 60)
        vv, uu = np.nonzero(mask)
        xy = cam.pixel_to_plane(np.array([[uu.mean(), vv.mean()]]), z=gt["ball_position"][2])[0]
        assert np.linalg.norm(xy - np.array(gt["ball_position"][:2])) < 0.01
        checked += 1
    assert checked >= 20
    masks = [m for m in read_messages(SHIPPED, "/truth/mask", start=1.0, end=1.02)]
    lab = cv2.imdecode(np.frombuffer(masks[0].message.data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(lab)) == {0, 128, 255}


def test_record_scenario_command(tmp_path, capsys):
    out = tmp_path / "s.mcap"
    assert main(["record-scenario", "--seed", "5", "--out", str(out), "--duration", "0.25", "--jpeg-quality", "60"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert RecordingReader(out).channels()["/camera/image"].count == 15
    assert main(["recording", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["channels"]["/camera/image"]["schema"] == "foxglove.CompressedImage" and info["summary"]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    assert main(["recording", "replay", str(cut)]) == 0
    assert "recovered" in capsys.readouterr().out
    assert main(["recording", "replay", str(cut), "--no-recover"]) == 2


def test_bad_scenario_file_is_exit_code_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("foot_speed: 50\n")
    assert main(["record-scenario", "--scenario", str(bad), "--out", str(tmp_path / "x.mcap")]) == 2
    assert "foot_speed" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_recording_prints_one_json_object(capsys):
    assert main(["bench", "recording", "--json", "--frames", "60"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["frames"] == 60 and res["record_fps"] > 0 and res["replay_read_fps"] > 0
