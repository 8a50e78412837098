"""``go2-safety bench perception``: per-frame cost of the perception stage.

Frames: the shipped recording ``data/recordings/dodgeball_seed0.mcap`` (640x480 JPEG at
60 fps, the dodgeball scenario sampled with seed 0; ``--recording`` for another), looped
to the requested count, with the robot pose of each frame from ``/robot/pose``. Each
frame goes through :meth:`PerceptionPipeline.step` (decode + segment + grid + flow); the
JSON reports the median and 99th percentile of the whole step and each stage's median
[ms], and the 1-minute load average: on a shared machine, other processes preempting
this one show up as a bimodal timing (compare ``p10_ms``). ``cpu_median_ms`` is the median
CPU time of the process per step (all its threads), which a busy machine inflates less.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import cv2
import numpy as np

from go2_safety.config import Config
from go2_safety.errors import ConfigError
from go2_safety.recording import open_recording, pose_to_xyyaw, read_messages
from go2_safety.scene import OverheadCamera, ScenarioConfig, SceneRenderer, configure_for_scenario
from perception.pipeline import STAGES, PerceptionPipeline
from perception.segmentation.background import BackgroundSegmenter
from perception.sources.mcap import McapSource

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "recordings" / "dodgeball_seed0.mcap"
SHIPPED_SEED = 0  # data/make_recordings.py: ScenarioConfig().sample(0)


def load_frames(path: Path) -> list[tuple[float, bytes, tuple[float, float, float] | None]]:
    """(stamp [s], JPEG bytes, robot pose or None) of every camera frame of a recording."""
    if not path.is_file():
        raise ConfigError(f"{path}: no such recording (regenerate the shipped ones with `python data/make_recordings.py`)")
    poses = {round(m.stamp, 6): pose_to_xyyaw(m.message) for m in read_messages(path, "/robot/pose")}
    src = McapSource(open_recording(path))
    try:
        return [(f.stamp, bytes(f.payload), poses.get(round(f.stamp, 6))) for f in src]
    finally:
        src.close()


def make_pipeline(segmenter: str, scenario: ScenarioConfig) -> PerceptionPipeline:
    """The pipeline for the dodgeball scene with the named segmenter (background: the empty arena)."""
    cfg = configure_for_scenario(Config.model_validate({"camera": {"source": "sim"}}), scenario, segmenter=segmenter)
    if segmenter != "background":
        return PerceptionPipeline(cfg)

    s = cfg.perception.decode_scale
    empty = SceneRenderer(scenario, OverheadCamera.from_config(cfg.camera)).background
    empty = cv2.resize(empty, (cfg.camera.width // s, cfg.camera.height // s), interpolation=cv2.INTER_AREA)
    return PerceptionPipeline(cfg, segmenter=BackgroundSegmenter(empty, cfg.perception.background_threshold))


def run_bench(n_frames: int = 600, segmenter: str = "prompt", recording: str = "") -> dict:
    """Time ``n_frames`` pipeline steps; returns the JSON-ready result."""
    path = Path(recording) if recording else SHIPPED
    frames = load_frames(path)
    if not frames:
        raise ConfigError(f"{path}: the recording has no camera frames")
    pipe = make_pipeline(segmenter, ScenarioConfig().sample(SHIPPED_SEED))
    period = frames[-1][0] - frames[0][0] + 1.0 / pipe.config.camera.fps
    totals, cpu, stages, with_obstacle = [], [], {k: [] for k in STAGES}, 0
    for k in range(n_frames):
        stamp, jpeg, pose = frames[k % len(frames)]
        c0 = time.process_time()
        res = pipe.step(stamp + (k // len(frames)) * period, jpeg, pose)  # looped: stamps keep increasing
        cpu.append((time.process_time() - c0) * 1e3)
        totals.append(res.timings_ms["total"])
        for s in STAGES:
            stages[s].append(res.timings_ms.get(s, 0.0))
        with_obstacle += bool(res.dynamic_layers)
    t = np.array(totals)
    cam = pipe.config.camera
    return {
        "median_ms": float(np.median(t)),
        "p99_ms": float(np.percentile(t, 99)),
        "p10_ms": float(np.percentile(t, 10)),
        "cpu_median_ms": float(np.median(cpu)),
        "stages": {s: float(np.median(v)) for s, v in stages.items()},
        "frames": n_frames,
        "frames_with_obstacle": with_obstacle,
        "width": cam.width,
        "height": cam.height,
        "decode_scale": pipe.config.perception.decode_scale,
        "segmenter": segmenter,
        "source": str(path),
        "cpus": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "target_median_ms": 5.0,
    }
