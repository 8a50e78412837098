"""Perception commands: ``go2-safety calibrate``, ``go2-safety perceive`` and ``go2-safety bench perception``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import yaml

from go2_safety.cli_args import count, prepare_out_file, real, seed
from go2_safety.config import config_from_dict, load_config
from go2_safety.config._base import read_yaml
from go2_safety.errors import ConfigError, InputError
from go2_safety.recording import open_camera_recording
from go2_safety.scene import calibrated_camera_config
from perception.accuracy import SEGMENTERS, VARIATIONS, run_segmentation_bench
from perception.bench import run_bench
from perception.calibrate import calibrate_checked, detect_markers, parse_marker, parse_point
from perception.geometry import CameraModel
from perception.intrinsics_cli import calibrate_lens
from perception.pipeline import PerceptionPipeline
from perception.sources import open_source


def _calibrate(args: argparse.Namespace) -> int:
    base_path = Path(args.config)
    if not base_path.is_file():
        raise ConfigError(f"{base_path}: no such config file (give --config BASE.yaml)")
    data = read_yaml(base_path, "config") or {}
    cfg = config_from_dict(data, str(base_path))
    out = prepare_out_file(args.out, (".yaml", ".yml"))
    if args.intrinsics:
        return calibrate_lens(args, data, cfg)
    if not args.image:
        raise InputError("calibrate: give a camera frame IMAGE with --points/--aruco, or --intrinsics CLIP --board ...")
    if not (args.points or args.aruco):
        raise InputError("calibrate IMAGE: give the floor points (--points U,V,X,Y ...) or ArUco markers (--aruco ID:X,Y ...)")
    image = cv2.imread(args.image, cv2.IMREAD_COLOR) if Path(args.image).is_file() else None
    if image is None:
        raise InputError(f"{args.image}: cannot read the image (missing or not an image file)")
    h, w = image.shape[:2]
    if (w, h) != (cfg.camera.width, cfg.camera.height):
        raise InputError(f"{args.image} is {w}x{h} px but camera.width x height in {base_path} is "
                         f"{cfg.camera.width}x{cfg.camera.height}: calibrate on a frame of the camera mode you run")
    if args.aruco:
        markers = dict(parse_marker(t) for t in args.aruco)
        points = detect_markers(image, markers, args.dictionary)
    else:
        points = [parse_point(t) for t in args.points]
    lens = CameraModel(np.eye(3), cfg.camera.intrinsics, cfg.camera.distortion) if cfg.camera.intrinsics else None
    cal = calibrate_checked(points, lens, ransac_px=args.ransac_px, image_size=(w, h), force=args.force)
    fit = cal.fit
    cam = dict(data.get("camera") or {})
    cam["homography"] = [[float(v) for v in row] for row in fit.homography]
    cam["floor_points"] = [{"pixel": [round(p.pixel[0], 3), round(p.pixel[1], 3)], "floor": list(p.floor)}
                           for p, ok in zip(points, fit.inliers) if ok]
    data["camera"] = cam
    config_from_dict(data, "calibrated config")  # must still validate
    out.write_text(f"# written by go2-safety calibrate {args.image}\n" + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    report = {
        "out": str(out), "points": len(points), "inliers": int(fit.inliers.sum()),
        "rms_px": fit.rms_px, "max_px": fit.max_px,
        "residuals_px": {p.label: float(r) for p, r in zip(points, fit.residuals_px)},
        "loo_rms_px": cal.loo_rms_px, "loo_max_px": cal.loo_max_px,
        "loo_px": {p.label: (None if not np.isfinite(r) else float(r)) for p, r in zip(points, cal.loo_px)},
        "orientation": cal.orientation, "problems": list(cal.problems),
    }
    if args.json:
        print(json.dumps(report))
    else:
        for p, r, lo, ok in zip(points, fit.residuals_px, cal.loo_px, fit.inliers):
            loo = f", left out {lo:.2f} px" if np.isfinite(lo) else ""
            print(f"  {p.label:>24}: pixel ({p.pixel[0]:.1f}, {p.pixel[1]:.1f}) -> floor ({p.floor[0]:.3f}, "
                  f"{p.floor[1]:.3f}) m, reprojection {r:.2f} px{loo}{'' if ok else '  (outlier, dropped)'}")
        print(f"reprojection error: rms {fit.rms_px:.3f} px, max {fit.max_px:.3f} px over {int(fit.inliers.sum())} points")
        if cal.loo_rms_px is not None:
            print(f"leave-one-out error: rms {cal.loo_rms_px:.3f} px, max {cal.loo_max_px:.3f} px "
                  "(each point predicted from the others: the error to expect away from the points)")
        for problem in cal.problems:
            print(f"WARNING (--force): {problem}")
        print(f"wrote {out}")
    return 0


def _perceive(args: argparse.Namespace) -> int:
    from collections import Counter

    cfg = load_config(args.config)
    if args.uri:
        cfg = cfg.replace(camera=cfg.camera.replace(uri=args.uri))
    pipe = PerceptionPipeline(cfg, camera=CameraModel.from_config(calibrated_camera_config(cfg.camera)))
    src = open_source(cfg, open_camera_recording(cfg.camera))
    statuses: Counter[str] = Counter()
    totals, obstacles, last = [], 0, None
    try:
        for k, raw in enumerate(src):
            if args.frames and k >= args.frames:
                break
            res = pipe.step(raw.stamp, raw.payload, None, raw.received)
            statuses[res.status] += 1
            totals.append(res.timings_ms["total"])
            obstacles = max(obstacles, len(res.dynamic_layers))
            last = res
            if not args.json and res.dynamic_layers and k % 30 == 0:
                c, v = res.centroids[0], res.velocities_kf[0]
                print(f"t={res.stamp:8.3f} s  {len(res.dynamic_layers)} obstacle(s), first at ({c[0]:.3f}, {c[1]:.3f}) m "
                      f"moving ({v[0]:+.2f}, {v[1]:+.2f}) m/s")
    finally:
        src.close()
    summary = {"frames": sum(statuses.values()), "status": dict(statuses), "max_obstacles": obstacles,
               "median_ms": float(np.median(totals)) if totals else None,
               "last_stamp": None if last is None else last.stamp}
    print(json.dumps(summary))
    return 0


def _bench(args: argparse.Namespace) -> int:
    result = run_bench(args.frames, args.segmenter, args.recording)
    if not args.json:
        print(f"perception: median {result['median_ms']:.2f} ms, p99 {result['p99_ms']:.2f} ms per frame "
              f"({result['frames']} frames {result['width']}x{result['height']}, segmenter {result['segmenter']})")
        for k, v in result["stages"].items():
            print(f"  {k:>8}: {v:.3f} ms")
    print(json.dumps(result))
    return 0


def _bench_segmentation(args: argparse.Namespace) -> int:
    unknown = [v for v in args.variations if v not in VARIATIONS]
    if unknown:
        raise InputError(f"--variations: unknown {unknown}; choose from {', '.join(VARIATIONS)}")
    bad = [s for s in args.segmenters if s not in SEGMENTERS]
    if bad:
        raise InputError(f"--segmenters: unknown {bad}; choose from {', '.join(SEGMENTERS)}")
    result = run_segmentation_bench(args.variations or None, args.segmenters or None, args.seed)
    if not args.json:
        print(f"{'scene':>16} {'segmenter':>10} {'<=0.10 m':>9} {'median m':>9} {'FP m^2':>8} {'v err m/s':>9} sign")
        for r in result["rows"]:
            v = r["velocity_error_after_bounce_mps"]
            print(f"{r['scene']:>16} {r['segmenter']:>10} {r['within_0.10m']:9.3f} {r['median_error_m']:9.4f} "
                  f"{r['false_positive_m2']:8.4f} {'-' if v is None else f'{v:9.3f}':>9} "
                  f"{'ok' if r['velocity_sign_right_from_2nd_frame'] else 'WRONG'}")
    print(json.dumps(result))
    return 0


def register(reg) -> None:
    p = reg.command("calibrate", "fit the pixel -> floor homography from floor points or ArUco markers", _calibrate)
    p.add_argument("image", nargs="?", default="", help="a camera frame (same size as camera.width x height)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--points", nargs="+", metavar="U,V,X,Y", help="pixel (u, v) [px] and floor (x, y) [m] of >= 5 points")
    g.add_argument("--aruco", nargs="+", metavar="ID:X,Y", help="ArUco marker ids and their centres on the floor [m]")
    g.add_argument("--intrinsics", metavar="CLIP", default="",
                   help="lens calibration instead: a video, folder or glob of frames of a calibration board")
    p.add_argument("--board", default="chessboard:9x6:0.1",
                   help="with --intrinsics: chessboard:COLSxROWS:SQUARE_M (inner corners) or charuco:COLSxROWS:SQUARE_M[:MARKER_M]")
    p.add_argument("--step", type=count(1, 100_000), default=1, help="with --intrinsics: use every STEP-th frame of the clip")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ArUco dictionary (default DICT_4X4_50)")
    p.add_argument("--config", default="configs/lab.yaml", help="config to start from (its camera intrinsics are used)")
    p.add_argument("--out", default="configs/calibrated.yaml", help="config file to write")
    p.add_argument("--ransac-px", type=real(0.0, 100.0, lo_open=True, unit="px"), default=3.0, help="RANSAC inlier threshold with > 4 points [px]")
    p.add_argument("--force", action="store_true",
                   help="accept fewer than 5 points or a mirrored/folded mapping (reported, not refused)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    q = reg.command("perceive", "run the perception stage on the configured camera source and summarise it", _perceive)
    q.add_argument("--config", default="configs/lab.yaml", help="config (camera.source: mcap, opencv or zenoh)")
    q.add_argument("--uri", default="", help="override camera.uri (file, device index, URL or key expression)")
    q.add_argument("--frames", type=count(0, 10**8), default=0, help="stop after this many frames (0: until the source ends)")
    q.add_argument("--json", action="store_true", help="print only the summary JSON")
    b = reg.bench("perception", "per-frame cost of decode + segment + grid + flow on 640x480 JPEG frames", _bench)
    b.add_argument("--frames", type=count(1, 100_000), default=600, help="frames to time, 1-100000")
    b.add_argument("--segmenter", choices=["prompt", "background", "cnn"], default="prompt")
    b.add_argument("--recording", default="", help="MCAP recording to replay (default: data/recordings/dodgeball_seed0.mcap)")
    s = reg.bench("segmentation", "accuracy of each segmenter on rendered lab variations (floors, light, shadows, "
                  "colours, distractors, drift, lens, tilt, a turtle shell)", _bench_segmentation)
    s.add_argument("--variations", nargs="*", default=[], help="scenes to run (default: all)")
    s.add_argument("--segmenters", nargs="*", default=[], help="prompt, background, cnn (default: all)")
    s.add_argument("--seed", type=seed, default=0, help="floor texture and noise seed of the scenes")
