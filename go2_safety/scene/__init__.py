"""The simulated Go2 dodgeball experiment: scenario, deterministic world physics, overhead camera renderer,
and the simulated operator (camera calibration, prompts: :mod:`go2_safety.scene.operator`)."""

from go2_safety.scene.analytic import AnalyticBall
from go2_safety.scene.camera import OverheadCamera, calibrated_camera_config, default_intrinsics, tilt_rotation
from go2_safety.scene.operator import configure_for_scenario
from go2_safety.scene.renderer import FrameTruth, RenderedFrame, SceneRenderer
from go2_safety.scene.scenario import ScenarioConfig, load_scenario, scenario_from_dict
from go2_safety.scene.world import World, WorldState

__all__ = [
    "AnalyticBall", "FrameTruth", "OverheadCamera", "RenderedFrame", "ScenarioConfig", "SceneRenderer",
    "World", "WorldState", "calibrated_camera_config", "configure_for_scenario", "default_intrinsics", "load_scenario", "scenario_from_dict", "tilt_rotation",
]
