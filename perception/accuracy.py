"""Accuracy harness of the perception stage on rendered lab variations (``go2-safety bench segmentation``).

Each scene is the dodgeball arena seen by the overhead camera with one variation (floor
texture, lighting, shadows, ball colour, distractors of the ball's hue, exposure drift,
lens distortion, camera tilt, a turtle shell instead of the ball). Its clip is scripted
(:func:`scripted_states`): the obstacle rests for ``rest_s`` (the operator clicks it on the
first frame), is pushed toward the robot, bounces off the robot's front (restitution
``e``) and rolls back, so every clip holds the contact that made the old pipeline coast.

Per scene and segmenter (prompt, background, cnn) it reports: the fraction of frames whose
nearest obstacle estimate lies within 0.10 m of the truth, the median error [m], the mean
false-positive area [m^2] (dynamic-layer cells farther than one cell and a half from the
true footprint), and the Kalman velocity error after the bounce [m/s] (median over frames
3-12 after it, and whether the velocity's sign along the bounce normal is right from the
2nd frame on). The camera the pipeline gets is the renderer's exact one (a calibrated lab
camera: homography, intrinsics, distortion), so the numbers measure segmentation and
tracking, not calibration.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import cv2
import numpy as np

from go2_safety.config import Config
from go2_safety.scene import OverheadCamera, ScenarioConfig, SceneRenderer, tilt_rotation
from go2_safety.scene.world import WorldState, footprint_clearance
from perception.pipeline import PerceptionPipeline
from perception.segmentation.background import BackgroundSegmenter

FPS = 60.0
WITHIN_M = 0.10
SEGMENTERS = ("prompt", "background", "cnn")
RED = (40, 40, 215)

#: name -> (render overrides, camera overrides {"tilt": (roll, pitch, yaw), "distortion": (...)}, clicked distractors)
VARIATIONS: dict[str, dict] = {
    "baseline": {},
    "floor_wood": {"render": {"floor_texture": "wood", "floor_bgr": (95, 125, 165)}},
    "floor_speckle": {"render": {"floor_texture": "speckle", "floor_bgr": (170, 170, 165)}},
    "lighting_dim": {"render": {"brightness": 0.65, "vignetting": 0.5, "light_gradient": 0.3}},
    "shadows": {"render": {"shadows": 0.55}},
    "ball_blue": {"render": {}, "ball_colour": (190, 95, 30)},
    "ball_yellow": {"render": {}, "ball_colour": (40, 200, 230)},
    "distractors": {"render": {"distractors": (
        {"kind": "ball", "centre": (2.75, 1.55), "size": (0.22, 0.22), "colour_bgr": RED},
        {"kind": "mat", "centre": (0.75, 2.2), "size": (0.7, 0.45), "yaw": 0.3, "colour_bgr": (45, 45, 200)},
    )}, "click": (0,)},
    "exposure_drift": {"render": {"exposure_drift": 0.15, "white_balance_drift": 0.08, "drift_period_s": 2.0}},
    "white_balance_drift": {"render": {"exposure_drift": 0.15, "white_balance_drift": 0.25, "drift_period_s": 2.0}},
    "lens_distortion": {"camera": {"distortion": (-0.28, 0.08, 0.0, 0.0, -0.01)}},
    "camera_tilt": {"camera": {"tilt": (0.06, -0.10, 0.05)}},
    "turtle_shell": {"render": {"obstacle_shape": "shell"}, "ball_colour": (50, 140, 70)},
    "lab_mix": {"render": {"floor_texture": "wood", "floor_bgr": (95, 125, 165), "shadows": 0.4,
                           "exposure_drift": 0.12, "drift_period_s": 2.5,
                           "distractors": ({"kind": "ball", "centre": (2.75, 1.55), "colour_bgr": RED},)},
                "camera": {"distortion": (-0.2, 0.05, 0.0, 0.0, 0.0), "tilt": (0.03, -0.05, 0.0)}, "click": (0,)},
}

#: variations the CNN never sees in training (perception.segmentation.train_cnn): it is evaluated on them
CNN_HELD_OUT = ("floor_wood", "camera_tilt", "turtle_shell", "exposure_drift", "white_balance_drift", "lab_mix",
                "ball_blue", "ball_yellow")


@dataclass(frozen=True)
class Scene:
    """A rendered variation: its config for the pipeline, and the frames with their truth."""

    name: str
    config: Config
    scenario: ScenarioConfig
    frames: list  # (stamp [s], JPEG bytes, WorldState, visible: bool)
    empty: np.ndarray  # BGR (H, W, 3) full-resolution empty-arena frame (for background subtraction)
    bounce_t: float  # time of the bounce off the robot [s]
    bounce_normal: np.ndarray  # (2,) unit normal of the robot face it bounced off, pointing away from it


def scripted_states(sc: ScenarioConfig, start=(1.80, 1.05), heading=math.radians(86.0), speed=2.6,
                    rest_s=0.3, seconds=1.45, e=0.7, decel=0.25) -> tuple[list[WorldState], float, np.ndarray]:
    """States of a pushed ball that bounces off the standing robot; (states, bounce time [s], normal (2,))."""
    r = sc.ball.radius
    pose = np.array([*sc.robot_start, sc.robot_yaw])
    L, W, _ = sc.robot_size
    p = np.array(start, float)
    v = np.zeros(2)
    out, t, dt, bounce_t, normal = [], 0.0, 1e-3, float("nan"), np.zeros(2)
    n_frames = int(round(seconds * FPS))
    next_frame = 0
    while next_frame < n_frames:
        if abs(t - next_frame / FPS) < 0.5 * dt:
            clear = footprint_clearance(p, r, pose, L, W)
            out.append(WorldState(t, np.array([p[0], p[1], r]), np.array([v[0], v[1], 0.0]),
                                  "floor" if t >= rest_s else "held", pose.copy(), np.zeros(3), clear))
            next_frame += 1
        if t >= rest_s and not v.any() and math.isnan(bounce_t):
            v = speed * np.array([math.cos(heading), math.sin(heading)])
        sp = float(np.hypot(*v))
        if sp > 0:
            v = v * max(sp - decel * dt, 0.0) / sp
        q = p + v * dt
        if math.isnan(bounce_t) and footprint_clearance(q, r, pose, L, W) <= 0.0:
            c, s = math.cos(pose[2]), math.sin(pose[2])
            local = np.array([c * (q[0] - pose[0]) + s * (q[1] - pose[1]), -s * (q[0] - pose[0]) + c * (q[1] - pose[1])])
            ax = 0 if abs(local[0]) - 0.5 * L > abs(local[1]) - 0.5 * W else 1
            n_local = np.zeros(2)
            n_local[ax] = math.copysign(1.0, local[ax])
            normal = np.array([c * n_local[0] - s * n_local[1], s * n_local[0] + c * n_local[1]])
            v = v - (1.0 + e) * float(v @ normal) * normal
            bounce_t = t
            q = p + v * dt
        p = q
        t += dt
    return out, bounce_t, normal


def build_scene(name: str, spec: dict | None = None, seed: int = 0) -> Scene:
    """Render the clip of one variation (``VARIATIONS[name]`` unless ``spec`` is given)."""
    spec = VARIATIONS[name] if spec is None else spec
    base = ScenarioConfig()
    data = base.model_dump()
    data["render"].update(spec.get("render", {}), seed=seed)
    if "ball_colour" in spec:
        data["ball"]["colour_bgr"] = spec["ball_colour"]
    sc = ScenarioConfig.model_validate(data)
    camspec = spec.get("camera", {})
    cfg0 = Config.model_validate({"camera": {"source": "sim"}})
    cam = OverheadCamera(cfg0.camera.width, cfg0.camera.height, None,
                         (*cfg0.camera.mount_xy, cfg0.camera.mount_height),
                         tilt_rotation(*camspec.get("tilt", (0.0, 0.0, 0.0))), tuple(camspec.get("distortion", ())))
    ren = SceneRenderer(sc, cam, cfg0.camera.jpeg_quality)
    states, bounce_t, normal = scripted_states(sc)
    frames = []
    for st in states:
        fr = ren.render(st)
        frames.append((fr.stamp, fr.jpeg, st, fr.truth.ball_centroid_px is not None))
    far = WorldState(0.0, np.array([30.0, 30.0, 0.11]), np.zeros(3), "stopped", np.array([30.0, 30.0, 0.0]), np.zeros(3), 1.0)
    empty = ren.render(far).bgr
    shell = sc.render.obstacle_shape == "shell"
    size = sc.render.shell_size[:2] if shell else (2 * sc.ball.radius,) * 2
    height = sc.render.shell_size[2] / 3.0 if shell else sc.ball.radius
    start = states[0].ball_position
    negatives = [[1.05, 1.5, 0.0], [2.55, 2.15, 0.0], [sc.robot_start[0], sc.robot_start[1], sc.robot_size[2]],
                 [sc.safe_region[0] - 0.5 * sc.wall_thickness, 1.8, sc.wall_height], [1.75, 0.45, 0.15]]
    dis = sc.render.distractors
    for k in spec.get("click", ()):
        d = dis[k]
        negatives.append([d.centre[0], d.centre[1], d.size[0] if d.kind == "ball" else 0.0])
    pos_px = cam.project(np.array([[start[0], start[1], height if shell else start[2]]]))[0]
    K = cam.K
    camera = {"source": "sim", "intrinsics": (K[0, 0], K[1, 1], K[0, 2], K[1, 2]),
              "distortion": tuple(float(x) for x in cam.dist) if cam.has_distortion else (),
              "homography": cam.pixel_to_plane_homography(0.0).tolist()}
    perception = {"positive_prompts": [pos_px.tolist()], "negative_prompts": cam.project(np.array(negatives)).tolist(),
                  "static_polygons": [sc.ramp.corners()[:, :2].tolist()], "obstacle_size": tuple(size),
                  "obstacle_height": height}
    cfg = Config.model_validate({"camera": camera, "perception": perception})
    return Scene(name, cfg, sc, frames, empty, bounce_t, normal)


def truth_footprint(scene: Scene, st: WorldState, centres: np.ndarray, grow: float) -> np.ndarray:
    """bool (rows, cols) cells within ``grow`` [m] of the obstacle's true floor footprint."""
    d = centres - st.ball_position[:2]
    rc = scene.scenario.render
    if rc.obstacle_shape == "shell":
        v = st.ball_velocity[:2]
        yaw = math.atan2(v[1], v[0]) if np.hypot(*v) > 1e-6 else 0.0
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
        a, b = 0.5 * rc.shell_size[0] + grow, 0.5 * rc.shell_size[1] + grow
        return (lx / a) ** 2 + (ly / b) ** 2 <= 1.0
    return np.hypot(d[..., 0], d[..., 1]) <= scene.scenario.ball.radius + grow


def make_pipeline(scene: Scene, segmenter: str) -> PerceptionPipeline:
    cfg = scene.config
    cfg = cfg.replace(perception=cfg.perception.replace(segmenter=segmenter))
    if segmenter != "background":
        return PerceptionPipeline(cfg)

    s = cfg.perception.decode_scale
    empty = cv2.resize(scene.empty, (cfg.camera.width // s, cfg.camera.height // s), interpolation=cv2.INTER_AREA)
    return PerceptionPipeline(cfg, segmenter=BackgroundSegmenter(empty, cfg.perception.background_threshold))


def evaluate(scene: Scene, segmenter: str) -> dict:
    """Metrics of one segmenter on one scene (see the module docstring)."""
    pipe = make_pipeline(scene, segmenter)
    centres = np.stack(pipe.grid.cell_centers(), axis=-1)
    cell2 = pipe.grid.resolution**2
    errs, fps, vel_err, sign_ok, ms = [], [], [], [], []
    for k, (stamp, jpeg, st, visible) in enumerate(scene.frames):
        res = pipe.step(stamp, jpeg, tuple(st.robot_pose))
        ms.append(res.timings_ms["total"])
        if k == 0:
            continue  # the prompt frame
        truth = st.ball_position[:2]
        occ = np.zeros(pipe.grid.shape, bool)
        for layer in res.dynamic_layers:
            occ |= layer
        fps.append(float((occ & ~truth_footprint(scene, st, centres, 1.5 * pipe.grid.resolution)).sum()) * cell2)
        if not visible:
            continue
        if len(res.centroids) == 0:
            errs.append(math.inf)
            continue
        d = np.linalg.norm(res.centroids - truth, axis=1)
        j = int(np.argmin(d))
        errs.append(float(d[j]))
        after = round((st.t - scene.bounce_t) * FPS)
        if 1 <= after <= 12 and d[j] < 0.25:
            v_est = res.velocities_kf[j]
            if after >= 2:
                sign_ok.append(bool(v_est @ scene.bounce_normal > 0))
            if after >= 3:
                vel_err.append(float(np.linalg.norm(v_est - st.ball_velocity[:2])))
    errs_a = np.array(errs)
    return {
        "frames": len(errs),
        "within_0.10m": float(np.mean(errs_a <= WITHIN_M)) if len(errs) else 0.0,
        "median_error_m": float(np.median(errs_a)) if len(errs) else math.inf,
        "false_positive_m2": float(np.mean(fps)) if fps else 0.0,
        "false_positive_max_m2": float(np.max(fps)) if fps else 0.0,
        "velocity_error_after_bounce_mps": float(np.median(vel_err)) if vel_err else None,
        "velocity_sign_right_from_2nd_frame": bool(sign_ok and all(sign_ok)),
        "median_ms": float(np.median(ms)),
    }


def run_segmentation_bench(variations: list[str] | None = None, segmenters: list[str] | None = None,
                           seed: int = 0) -> dict:
    """Every variation x segmenter; the JSON-ready result with the issue's acceptance targets."""
    names = list(variations or VARIATIONS)
    segs = list(segmenters or SEGMENTERS)
    t0 = time.perf_counter()
    scenes, rows = {}, []
    for name in names:
        scene = build_scene(name, seed=seed)
        for seg in segs:
            m = evaluate(scene, seg)
            m.update(scene=name, segmenter=seg, cnn_held_out=(seg == "cnn" and name in CNN_HELD_OUT))
            rows.append(m)
        scenes[name] = len(scene.frames)
    prompt = [r for r in rows if r["segmenter"] == "prompt"]
    return {
        "rows": rows,
        "targets": {"prompt_within_0.10m_min": 0.95, "prompt_false_positive_m2_max": 0.005},
        "prompt_meets_targets": (all(r["within_0.10m"] >= 0.95 and r["false_positive_m2"] <= 0.005 for r in prompt)
                                 if prompt else None),
        "frames_per_scene": scenes,
        "fps": FPS,
        "seconds": time.perf_counter() - t0,
        "cpus": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
    }
