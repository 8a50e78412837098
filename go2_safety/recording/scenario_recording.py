"""Render a dodgeball scenario and record it: camera, ground truth, masks, robot pose, scene.

Channels (all stamps in simulation seconds, frame k at k / fps, mid-exposure):

=====================  ===========================  ==========================================
topic                  schema                       content
=====================  ===========================  ==========================================
/camera/image          foxglove.CompressedImage     rendered JPEG frame
/camera/info           go2_safety.Json (JSON)       intrinsics K, world->camera R, centre C,
                                                    pixel->floor homography, size (once, t=0)
/truth/ground_truth    go2_safety.GroundTruth       ball/robot state, ball pixel centre
/truth/mask            foxglove.CompressedImage     PNG labels: 255 ball (coverage >= 0.5),
                                                    128 robot, 0 else
/robot/pose            foxglove.PoseInFrame         robot body pose in ``world``
/scene                 foxglove.SceneUpdate         ball sphere, robot box, ramp and walls
=====================  ===========================  ==========================================

The robot holds its start pose unless ``robot_poses`` gives one per frame.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from go2_safety.config.camera import CameraConfig
from go2_safety.errors import InputError
from go2_safety.recording.messages import Box, Polyline, Sphere
from go2_safety.recording.writer import Recorder
from go2_safety.scene import OverheadCamera, ScenarioConfig, SceneRenderer, World
from go2_safety.scene.renderer import FrameTruth

CAMERA_TOPIC = "/camera/image"
TRUTH_TOPIC = "/truth/ground_truth"


def truth_json(t: FrameTruth, clearance: float) -> dict:
    """The go2_safety.GroundTruth record of one frame."""
    return {
        "stamp": t.stamp,
        "ball_position": t.ball_position.tolist(),
        "ball_velocity": t.ball_velocity.tolist(),
        "ball_phase": t.ball_phase,
        "ball_center_px": t.ball_center_px.tolist(),
        "ball_centroid_px": None if t.ball_centroid_px is None else t.ball_centroid_px.tolist(),
        "robot_pose": t.robot_pose.tolist(),
        "robot_velocity": t.robot_velocity.tolist(),
        "ball_robot_clearance": clearance,
    }


def camera_info(cam: OverheadCamera, renderer: SceneRenderer) -> dict:
    return {
        "width": cam.width, "height": cam.height, "K": cam.K.tolist(), "R_world_to_camera": cam.R.tolist(),
        "camera_centre": cam.C.tolist(), "distortion": cam.dist.tolist(),
        "pixel_to_floor_homography": renderer.floor_homography.tolist(),
    }


def _static_scene(sc: ScenarioConfig) -> list:
    xmin, ymin, xmax, ymax = sc.safe_region
    walls = np.array([[xmin, ymin, sc.wall_height], [xmax, ymin, sc.wall_height], [xmax, ymax, sc.wall_height],
                      [xmin, ymax, sc.wall_height], [xmin, ymin, sc.wall_height]])
    ramp = sc.ramp.corners()
    return [Polyline("walls", walls, (0.9, 0.9, 0.9, 1.0), 0.05),
            Polyline("ramp", np.vstack([ramp, ramp[:1]]), (0.7, 0.6, 0.45, 1.0), 0.02)]


def record_scenario(scenario: ScenarioConfig, out: str | Path, camera: CameraConfig | None = None,
                    duration: float = 3.0, fps: float = 60.0, jpeg_quality: int | None = None,
                    chunk_size: int = 256 * 1024, seed: int | None = None,
                    robot_poses: Callable[[float], tuple[float, float, float]] | None = None) -> dict[str, int]:
    """Render ``duration`` seconds at ``fps`` into ``out``; returns the message count per topic."""
    if not (duration > 0 and fps > 0):
        raise InputError(f"duration and fps must be > 0, got {duration} s, {fps} 1/s")
    cam_cfg = camera or CameraConfig()
    cam = OverheadCamera.from_config(cam_cfg)
    renderer = SceneRenderer(scenario, cam, jpeg_quality or cam_cfg.jpeg_quality)
    world = World(scenario)
    meta = {"scenario": scenario.model_dump_json(), "seed": "" if seed is None else str(seed), "fps": str(fps)}
    static = _static_scene(scenario)
    L, W, Ht = scenario.robot_size
    with Recorder(out, chunk_size=chunk_size, metadata=meta) as rec:
        rec.write_json("/camera/info", 0.0, camera_info(cam, renderer))
        n = int(round(duration * fps))
        for k in range(n):
            t = k / fps
            if k:
                if robot_poses is not None:
                    world.set_robot_pose(robot_poses(t))
                state = world.step(t - world.t)
            else:
                state = world.state()
            frame = renderer.render(state)
            tr = frame.truth
            rec.write_image(CAMERA_TOPIC, t, frame.jpeg)
            rec.write_json(TRUTH_TOPIC, t, truth_json(tr, state.ball_robot_clearance), schema="go2_safety.GroundTruth")
            labels = np.where(tr.ball_mask, 255, np.where(tr.robot_mask, 128, 0)).astype(np.uint8)
            rec.write_image("/truth/mask", t, cv2.imencode(".png", labels)[1].tobytes(), fmt="png")
            x, y, yaw = tr.robot_pose
            rec.write_pose("/robot/pose", t, x, y, yaw)
            rec.write_scene("/scene", t, [
                Sphere("ball", tuple(tr.ball_position), scenario.ball.radius),
                Box("robot", (x, y, Ht / 2), (L, W, Ht), yaw),
                *(static if k == 0 else []),
            ])
        return rec.message_counts
