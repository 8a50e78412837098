"""Perception: overhead camera frames -> obstacle masks, occupancy grid, obstacle velocity.

Entry point: :class:`PerceptionPipeline` (``step(stamp, image, robot_pose)``) returning a
:class:`PerceptionResult`. Frame sources are in :mod:`perception.sources`, camera
geometry and calibration in :mod:`perception.geometry`, segmenters in
:mod:`perception.segmentation`.
"""

from perception.pipeline import PerceptionPipeline, PerceptionResult

__all__ = ["PerceptionPipeline", "PerceptionResult"]
