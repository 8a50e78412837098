"""go2-safety: MPC+DCBF safety for a Unitree Go2 quadruped around moving obstacles.

Pipeline (see README): overhead camera -> ``perception`` (masks, occupancy grid, obstacle
velocity) -> ``poisson_h`` (Poisson safety function h(x, t)) -> ``go2_safety.planning``
(MPC+DCBF velocity planner) -> ``bridge`` (Go2 sport API over Zenoh).

Importing this package has no side effects (no logging setup, no sessions, no threads).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
