"""``go2-safety bench perception``: per-frame cost of the perception stage.

Frames: 640x480 JPEGs at 60 fps, from a recording (``--recording`` or the shipped
``data/recordings/perception_bench.mcap`` when present), else rendered in memory by
``go2_safety.scene`` before the clock starts (the ``source`` key says which). Each frame
goes through :meth:`PerceptionPipeline.step` (decode + segment + grid + flow); the JSON
reports the median and 99th percentile of the whole step and each stage's median [ms].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from go2_safety.config import Config
from go2_safety.scene import OverheadCamera, ScenarioConfig, SceneRenderer, World
from perception.pipeline import STAGES, PerceptionPipeline
from perception.simscene import configure_for_scenario

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "recordings" / "perception_bench.mcap"


def _rendered(n: int, scenario: ScenarioConfig, cfg: Config) -> list[tuple[float, bytes, tuple[float, float, float]]]:
    cam = OverheadCamera.from_config(cfg.camera)
    ren, world = SceneRenderer(scenario, cam, cfg.camera.jpeg_quality), World(scenario)
    dt = 1.0 / cfg.camera.fps
    out = []
    for _ in range(n):
        st = world.step(dt)
        out.append((st.t, ren.render(st).jpeg, tuple(float(v) for v in st.robot_pose)))
    return out


def _recorded(path: Path, n: int) -> list[tuple[float, bytes, tuple[float, float, float] | None]]:
    from perception.sources.mcap import McapSource

    src = McapSource(str(path))
    frames = []
    try:
        for raw in src:
            frames.append((raw.stamp, bytes(raw.payload), None))
            if len(frames) >= n:
                break
    finally:
        src.close()
    return frames


def run_bench(n_frames: int = 600, segmenter: str = "prompt", recording: str = "") -> dict:
    """Time ``n_frames`` pipeline steps; returns the JSON-ready result."""
    scenario = ScenarioConfig().sample(1)
    cfg = configure_for_scenario(Config.model_validate({"camera": {"source": "sim"}}), scenario, segmenter=segmenter)
    path = Path(recording) if recording else SHIPPED
    if recording or SHIPPED.is_file():
        frames, source = _recorded(path, n_frames), str(path)
    else:
        frames, source = _rendered(n_frames, scenario, cfg), "rendered (go2_safety.scene, dodgeball sample(1))"
    if segmenter == "background":
        import cv2

        from perception.segmentation.background import BackgroundSegmenter

        ren = SceneRenderer(scenario, OverheadCamera.from_config(cfg.camera))
        seg = BackgroundSegmenter(cv2.resize(ren.background, (320, 240), interpolation=cv2.INTER_AREA),
                                  cfg.perception.background_threshold)
        pipe = PerceptionPipeline(cfg, segmenter=seg)
    else:
        pipe = PerceptionPipeline(cfg)
    # loop the frames if the recording is shorter than asked (stamps kept increasing)
    period = frames[-1][0] - frames[0][0] + 1.0 / cfg.camera.fps
    totals, stages, with_obstacle = [], {k: [] for k in STAGES}, 0
    for k in range(n_frames):
        stamp, jpeg, pose = frames[k % len(frames)]
        res = pipe.step(stamp + (k // len(frames)) * period, jpeg, pose)
        totals.append(res.timings_ms["total"])
        for s in STAGES:
            stages[s].append(res.timings_ms.get(s, 0.0))
        with_obstacle += bool(res.dynamic_layers)
    t = np.array(totals)
    return {
        "median_ms": float(np.median(t)),
        "p99_ms": float(np.percentile(t, 99)),
        "stages": {s: float(np.median(v)) for s, v in stages.items()},
        "frames": n_frames,
        "frames_with_obstacle": with_obstacle,
        "width": cfg.camera.width,
        "height": cfg.camera.height,
        "decode_scale": cfg.perception.decode_scale,
        "segmenter": segmenter,
        "source": source,
        "target_median_ms": 5.0,
    }
