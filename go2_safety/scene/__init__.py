"""The simulated Go2 dodgeball experiment: scenario, deterministic world physics, overhead camera renderer."""

from go2_safety.scene.analytic import AnalyticBall
from go2_safety.scene.camera import OverheadCamera, default_intrinsics, tilt_rotation
from go2_safety.scene.renderer import FrameTruth, RenderedFrame, SceneRenderer
from go2_safety.scene.scenario import ScenarioConfig, load_scenario, scenario_from_dict
from go2_safety.scene.world import World, WorldState

__all__ = [
    "AnalyticBall", "FrameTruth", "OverheadCamera", "RenderedFrame", "ScenarioConfig", "SceneRenderer",
    "World", "WorldState", "default_intrinsics", "load_scenario", "scenario_from_dict", "tilt_rotation",
]
