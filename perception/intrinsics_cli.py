"""``go2-safety calibrate --intrinsics CLIP --board ...``: write the lens model into a config."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

from go2_safety.config import Config, config_from_dict
from go2_safety.errors import InputError
from perception.intrinsics import calibrate_intrinsics, parse_board, read_clip


def calibrate_lens(args: argparse.Namespace, data: dict, cfg: Config) -> int:
    """Fit intrinsics and distortion to the board clip; write them into ``args.out``.

    A homography fitted before (on pixels that were not undistorted with this lens) no
    longer holds: with floor points in the config it is dropped, so the camera model refits
    it on the undistorted points at load; without them the operator is told to recalibrate.
    """
    board = parse_board(args.board, args.dictionary)
    frames = read_clip(args.intrinsics, args.step)
    h, w = frames[0].shape[:2]
    if (w, h) != (cfg.camera.width, cfg.camera.height):
        raise InputError(f"{args.intrinsics}: frames are {w}x{h} px but camera.width x height in {args.config} is "
                         f"{cfg.camera.width}x{cfg.camera.height}: record the board in the camera mode you run")
    fit = calibrate_intrinsics(frames, board)
    cam = dict(data.get("camera") or {})
    cam["intrinsics"] = [round(v, 4) for v in fit.intrinsics]
    cam["distortion"] = [float(f"{v:.6g}") for v in fit.distortion]
    note = ""
    if cam.get("homography") is not None:
        if cam.get("floor_points"):
            cam.pop("homography")
            note = "dropped camera.homography: it is refitted from camera.floor_points on undistorted pixels"
        else:
            note = ("camera.homography was fitted without this lens model: run `go2-safety calibrate IMAGE --aruco ...` "
                    "again with this config")
    data["camera"] = cam
    config_from_dict(data, "calibrated config")  # must still validate
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(f"# written by go2-safety calibrate --intrinsics {args.intrinsics} --board {args.board}\n"
                   + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    report = {"out": str(out), "frames": fit.frames, "views": fit.views, "rms_px": fit.rms_px,
              "intrinsics": list(fit.intrinsics), "distortion": list(fit.distortion), "note": note}
    if args.json:
        print(json.dumps(report))
    else:
        fx, fy, cx, cy = fit.intrinsics
        print(f"board found in {fit.views} of {fit.frames} frames; reprojection error rms {fit.rms_px:.3f} px")
        print(f"intrinsics fx {fx:.2f} fy {fy:.2f} cx {cx:.2f} cy {cy:.2f} px; distortion "
              + ", ".join(f"{v:+.5f}" for v in fit.distortion))
        if note:
            print(note)
        print(f"wrote {out}")
    return 0
