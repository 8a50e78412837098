"""The simulated operator: perception settings for a scenario of the simulated dodgeball scene.

An operator calibrates the camera, clicks the prompts and draws the ramp polygon once per
lab setup; for the simulated scene they follow from the scenario: the camera's exact
calibration (:func:`~go2_safety.scene.camera.calibrated_camera_config`), the ball held on
the ramp at t = 0 as the positive prompt; floor, ramp, a wall and the robot as negatives;
the ramp's footprint as a static polygon.
"""

from __future__ import annotations

import numpy as np

from go2_safety.config import Config
from go2_safety.scene.camera import OverheadCamera, calibrated_camera_config
from go2_safety.scene.scenario import ScenarioConfig
from go2_safety.scene.world import World


def configure_for_scenario(cfg: Config, scenario: ScenarioConfig, **perception) -> Config:
    """``cfg`` with prompts and the ramp polygon of ``scenario`` seen by ``cfg.camera``, and (for
    ``camera.source: sim``) the simulated camera's calibration (:func:`calibrated_camera_config`).

    Extra keyword arguments override perception fields (e.g. ``segmenter="background"``).
    """
    cam = OverheadCamera.from_config(cfg.camera)
    st = World(scenario).state()
    rx, ry, _ = st.robot_pose
    xmin, ymin, xmax, ymax = scenario.safe_region
    ramp = scenario.ramp.corners()
    mid_ramp = ramp.mean(axis=0)
    side = ramp[1] + (ramp[2] - ramp[1]) * 0.5  # the ramp's right edge, away from the ball's lane
    off_ball = np.array([(xmin + xmax) / 2 - 0.7, (ymin + ymax) / 2 - 0.3, 0.0])
    negatives = np.array([off_ball, [rx, ry, scenario.robot_size[2]], [side[0], side[1], side[2]],
                          [xmin - 0.5 * scenario.wall_thickness, (ymin + ymax) / 2, scenario.wall_height],
                          [xmax - 0.9, ymax - 1.3, 0.0], [mid_ramp[0], mid_ramp[1] + 0.0, mid_ramp[2]]])
    # drop the ramp-centre negative when the held ball sits there
    if np.linalg.norm(mid_ramp[:2] - st.ball_position[:2]) < 2 * scenario.ball.radius:
        negatives = negatives[:-1]
    update = {
        "positive_prompts": [cam.project(st.ball_position[None])[0].tolist()],
        "negative_prompts": cam.project(negatives).tolist(),
        "static_polygons": [ramp[:, :2].tolist()],
    }
    update.update(perception)
    return cfg.replace(camera=calibrated_camera_config(cfg.camera), perception=cfg.perception.replace(**update))
