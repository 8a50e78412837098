"""Camera geometry: homography fit, reprojection, parallax of raised points, ArUco."""

from __future__ import annotations

import numpy as np
import pytest

from _perception_synth import PinholeCamera, checkerboard, render_floor
from go2_safety.errors import InputError
from perception.geometry import CameraModel, apply_homography, camera_centre_from_homography, fit_homography


@pytest.fixture(params=[0.0, 0.25], ids=["down", "tilted"])
def cam(request):
    return PinholeCamera(tilt_rad=request.param)


def test_four_noisy_points_reproject_within_one_pixel(cam):
    """Issue: a homography from 4 noisy points reprojects within 1 px on the test pattern."""
    _, _, _, corners = checkerboard()
    truth_px = cam.floor_to_pixel(corners)
    # The operator clicks the 4 outer inner-corners with 0.5 px (1 sigma) error.
    idx = [0, 6, 42, 48]
    rng = np.random.default_rng(1)
    clicks = truth_px[idx] + rng.normal(0.0, 0.5, (4, 2))
    fit = fit_homography(clicks, corners[idx])
    reproj = apply_homography(np.linalg.inv(fit.homography), corners)
    err = np.linalg.norm(reproj - truth_px, axis=1)
    assert err.max() <= 1.0, err.max()
    # floor error of the 49 corners, for scale: under 1 px * ~1 cm/px
    floor_err = np.linalg.norm(apply_homography(fit.homography, truth_px) - corners, axis=1)
    assert floor_err.max() < 0.015


def test_detected_checkerboard_corners_calibrate_within_one_pixel(cam):
    """Corners found in a rendered image (cv2 detector) give a homography within 1 px."""
    import cv2

    tex, origin, res, corners = checkerboard()
    img = render_floor(cam, tex, origin, res)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    found, pts = cv2.findChessboardCornersSB(gray, (7, 7))
    assert found
    pts = pts.reshape(-1, 2)
    truth_px = cam.floor_to_pixel(corners)
    # detector order may start at any corner: pair each detection with its nearest truth
    nearest = np.argmin(np.linalg.norm(pts[:, None] - truth_px[None], axis=2), axis=1)
    assert len(set(nearest)) == 49
    fit = fit_homography(pts, corners[nearest])
    assert fit.rms_px < 0.5
    err = np.linalg.norm(apply_homography(np.linalg.inv(fit.homography), corners) - truth_px, axis=1)
    assert err.max() < 1.0


def test_exact_homography_round_trip(cam):
    model = CameraModel(cam.pixel_to_floor_h(), centre=tuple(cam.centre))
    xy = np.array([[0.3, 0.4], [1.8, 1.8], [3.2, 3.0]])
    np.testing.assert_allclose(model.pixel_to_floor(cam.floor_to_pixel(xy)), xy, atol=1e-9)
    np.testing.assert_allclose(model.floor_to_pixel(xy), cam.floor_to_pixel(xy), atol=1e-7)


@pytest.mark.parametrize("z", [0.11, 0.45])
def test_raised_point_parallax(cam, z):
    """A point at height z maps back to its own (x, y), not to where its ray meets the floor."""
    model = CameraModel(cam.pixel_to_floor_h(), centre=tuple(cam.centre))
    xy = np.array([[0.5, 0.7], [2.9, 3.1], [1.8, 1.8]])
    px = cam.floor_to_pixel(xy, z=z)
    np.testing.assert_allclose(model.pixel_to_floor(px, height=z), xy, atol=1e-9)
    np.testing.assert_allclose(model.floor_to_pixel(xy, height=z), px, atol=1e-7)
    # on the floor plane the same pixel lands farther out, by z/(H - z) of the offset
    off = xy - cam.centre[:2]
    np.testing.assert_allclose(model.pixel_to_floor(px) - cam.centre[:2], off * cam.centre[2] / (cam.centre[2] - z),
                               atol=1e-9)


def test_camera_centre_recovered_from_intrinsics(cam):
    c = camera_centre_from_homography(cam.pixel_to_floor_h(), cam.K)
    np.testing.assert_allclose(c, cam.centre, atol=1e-9)


def test_distortion_round_trip():
    cam = PinholeCamera()
    k = cam.K
    model = CameraModel(cam.pixel_to_floor_h(), (k[0, 0], k[1, 1], k[0, 2], k[1, 2]), (-0.2, 0.05, 0.001, -0.001))
    px = np.array([[10.0, 20.0], [320.0, 240.0], [600.0, 450.0]])
    np.testing.assert_allclose(model.distort(model.undistort(px)), px, atol=1e-3)
    np.testing.assert_allclose(model.centre, cam.centre, atol=1e-9)


@pytest.mark.parametrize(
    "pixels, floor, msg",
    [
        (np.zeros((3, 2)), np.zeros((3, 2)), ">= 4"),
        (np.zeros((4, 2)), np.zeros((5, 2)), "pairs"),
        ([[0, 0], [1, 1], [2, 2], [3, 3]], [[0, 0], [1, 1], [2, 2], [3, 3]], "collinear"),
        ([[0, 0], [1, np.nan], [2, 2], [3, 3]], np.zeros((4, 2)), "NaN"),
    ],
)
def test_bad_calibration_input_is_named(pixels, floor, msg):
    with pytest.raises(InputError, match=msg):
        fit_homography(pixels, floor)


MARKERS = {0: (0.6, 0.4), 3: (3.0, 0.4), 7: (2.8, 2.5), 12: (0.8, 2.5), 20: (1.8, 1.2)}


def _write_base(tmp_path, cam):
    import yaml

    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump({"name": "t", "camera": {"source": "opencv", "uri": "0", "width": cam.size[0],
                                                            "height": cam.size[1]}}))
    return base


def test_calibrate_cli_with_aruco_markers(cam, tmp_path, capsys):
    import json

    import cv2

    from go2_safety.cli import main
    from go2_safety.config import load_config
    from _perception_synth import aruco_floor

    tex, origin, res = aruco_floor(MARKERS)
    img = render_floor(cam, tex, origin, res)
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), img)
    out = tmp_path / "calibrated.yaml"
    args = ["calibrate", str(image), "--aruco", *[f"{k}:{x},{y}" for k, (x, y) in MARKERS.items()],
            "--config", str(_write_base(tmp_path, cam)), "--out", str(out), "--json"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["points"] == 5 and report["rms_px"] < 0.5
    cfg = load_config(out)  # the written config validates
    h = np.asarray(cfg.camera.homography)
    grid = np.array([[x, y] for x in np.linspace(0.6, 3.0, 8) for y in np.linspace(0.4, 2.5, 8)])
    err = np.linalg.norm(apply_homography(np.linalg.inv(h), grid) - cam.floor_to_pixel(grid), axis=1)
    assert err.max() < 1.0, err.max()
    assert len(cfg.camera.floor_points) == 5
    model = CameraModel.from_config(cfg.camera)
    np.testing.assert_allclose(model.homography, h / h[2, 2], atol=1e-12)


def test_calibrate_cli_with_points_and_its_errors(cam, tmp_path, capsys):
    import cv2

    from go2_safety.cli import main

    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), np.zeros((cam.size[1], cam.size[0], 3), np.uint8))
    base = _write_base(tmp_path, cam)
    fl = np.array([[0.5, 0.5], [3.1, 0.5], [3.1, 3.1], [0.5, 3.1], [1.7, 2.2]])
    px = cam.floor_to_pixel(fl)
    pts = [f"{u},{v},{x},{y}" for (u, v), (x, y) in zip(px, fl)]
    assert main(["calibrate", str(image), "--points", *pts, "--config", str(base), "--out", str(tmp_path / "c.yaml")]) == 0
    out = capsys.readouterr().out
    assert "reprojection error: rms" in out and "leave-one-out error: rms" in out
    # 4 points fit exactly and prove nothing: refused, accepted with --force (and said so)
    assert main(["calibrate", str(image), "--points", *pts[:4], "--config", str(base), "--out", str(tmp_path / "c.yaml")]) == 2
    assert ">= 5" in capsys.readouterr().err
    assert main(["calibrate", str(image), "--points", *pts[:4], "--config", str(base), "--out", str(tmp_path / "c.yaml"),
                 "--force"]) == 0
    assert "leave-one-out error cannot be measured" in capsys.readouterr().out
    # missing markers, bad point syntax, too few points: exit code 2 with the problem named
    assert main(["calibrate", str(image), "--aruco", "5:1,1", "--config", str(base), "--out", str(tmp_path / "d.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["calibrate", str(image), "--points", "1,2,3", "--config", str(base)]) == 2
    assert "U,V,X,Y" in capsys.readouterr().err
    assert main(["calibrate", str(image), "--points", *pts[:3], "--config", str(base), "--force"]) == 2
    assert ">= 5" in capsys.readouterr().err


def test_a_simulated_camera_reaches_perception_as_an_ordinary_calibrated_one():
    """Perception has no simulator branch: an uncalibrated ``source: sim`` camera is refused with the fix,
    and the calibration the simulator hands over maps its own projections back onto the floor."""
    from go2_safety.config import Config
    from go2_safety.errors import ConfigError
    from go2_safety.scene import OverheadCamera, calibrated_camera_config

    cam_cfg = Config.model_validate({"camera": {"source": "sim", "mount_xy": (1.6, 2.0), "mount_height": 3.0}}).camera
    with pytest.raises(ConfigError, match="calibrated_camera_config"):
        CameraModel.from_config(cam_cfg)
    calibrated = calibrated_camera_config(cam_cfg)
    assert calibrated.homography is not None and calibrated.intrinsics is not None and calibrated.source == "sim"
    assert calibrated_camera_config(calibrated) is calibrated  # already calibrated: unchanged
    model = CameraModel.from_config(calibrated)
    sim = OverheadCamera.from_config(cam_cfg)
    floor = np.array([[x, y, 0.0] for x in np.linspace(0.2, 3.4, 5) for y in np.linspace(0.2, 3.4, 5)])
    np.testing.assert_allclose(model.pixel_to_floor(sim.project(floor)), floor[:, :2], atol=1e-9)
    ball = floor + np.array([0.0, 0.0, 0.11])  # a raised point: the centre came out of the homography too
    np.testing.assert_allclose(model.pixel_to_floor(sim.project(ball), height=0.11), ball[:, :2], atol=1e-6)
    np.testing.assert_allclose(model.centre, (1.6, 2.0, 3.0), atol=1e-9)
