"""MPC+DCBF planning and the paper's baselines.

``make_planner(cfg)`` builds a :class:`Planner`; ``Planner.step(x, t, h, goal)`` returns a
:class:`PlanResult`. Submodules: ``dynamics`` (F(x, u) with Jacobians), ``constraints``
(analytic h's), ``problem`` (the FTOCP+DCBF), ``mpc_osqp`` (SQP-RTI), ``mpc_ipopt``
(reference NLP solve), ``dcbf_filter`` (DCBF-OP), ``simulate`` (closed loop), ``examples``
(paper Ex. 1 and 2). Importing this package starts nothing.
"""

from go2_safety.planning.factory import make_planner, spec_from_config
from go2_safety.planning.problem import MPCSpec, Planner, PlanResult

__all__ = ["MPCSpec", "PlanResult", "Planner", "make_planner", "spec_from_config"]
