"""DCBF-OP as the authors ran it on the Go2: a closed-form single-constraint CBF filter.

For a velocity-input (single-integrator) model, position p (d,) [m], the nominal command
``v = kp (goal - p)`` [m/s] is corrected so that the continuous-time CBF condition

    a(v) = grad h(p, t) . v + dh/dt(p, t) + gamma h(p, t) - |grad h|^2 / epsilon  >=  0

holds: if ``a(v) <= 0`` then ``v <- v - a(v) grad h / |grad h|^2`` (the minimum-norm
correction, the explicit solution of the one-constraint QP
``argmin |u - v|^2 s.t. a(u) >= 0``). ``gamma`` [1/s] is the CBF gain, the last term is
the ISSf-CBF term of the paper's footnote 13 (``epsilon`` [s/m]; off with ``issf=False``).
dh/dt is read from the safety function, so a moving obstacle is seen before h falls.

The command is then clipped to the input box (the robot's velocity limits), which can undo
part of the correction: that is the robot's real saturation, reported as status 'slack'
with the remaining violation of the condition as ``slack`` [m/s]. With |grad h| ~ 0 no
correction is possible either; the nominal command goes out with status 'slack'.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike

from go2_safety.errors import InputError
from go2_safety.planning.constraints import as_list, query, query_rate
from go2_safety.planning.problem import MPCSpec, Planner, PlanResult, check_time

_GRAD_EPS = 1e-9  #: [1/m^2 of |grad h|^2] below this h is flat: no correction direction


class ClosedFormCBF(Planner):
    """The authors' DCBF-OP filter. ``spec`` gives the model (velocity inputs), box, slack tolerance.

    Args:
        kp: nominal proportional gain [1/s].
        gamma: CBF gain [1/s].
        issf: whether to add the ISSf term ``-|grad h|^2 / epsilon``.
        epsilon: ISSf constant [s/m] (authors: 100).
    With several h's (``spec.num_h > 1``) the one with the smallest value at p is filtered.
    """

    def __init__(self, spec: MPCSpec, kp: float = 0.5, gamma: float = 0.8, issf: bool = True,
                 epsilon: float = 100.0) -> None:
        mdl = spec.model
        if mdl.m != mdl.d or mdl.n != mdl.d:
            raise InputError(
                f"the closed-form CBF filter needs a single integrator (velocity inputs); {type(mdl).__name__} "
                f"has n={mdl.n}, m={mdl.m}: use dcbf_op_form 'discrete'"
            )
        for name, v in (("kp", kp), ("gamma", gamma), ("epsilon", epsilon)):
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"closed-form CBF filter: {name} must be > 0, got {v!r}")
        self.spec = spec
        self.kp, self.gamma, self.issf, self.epsilon = float(kp), float(gamma), bool(issf), float(epsilon)

    def reset(self) -> None:
        """The filter keeps no state."""

    def condition(self, h: float, grad: np.ndarray, dhdt: float, v: np.ndarray) -> float:
        """a(v) of the module docstring [m/s]."""
        a = float(grad @ v) + dhdt + self.gamma * h
        if self.issf:
            a -= float(grad @ grad) / self.epsilon
        return a

    def step(self, x: ArrayLike, t: float, h, goal: ArrayLike) -> PlanResult:
        """Filtered velocity at position x (d,) [m], time t [s], toward goal (d,) [m]."""
        t0 = time.perf_counter()
        s, mdl = self.spec, self.spec.model
        p = mdl.check_state(x)
        hs = as_list(h, s.num_h)
        g = s.goal_state(goal)
        t = check_time(t)
        vals = []
        for f in hs:
            val, grad = query(f, p[None], t)
            hdot = query_rate(f, p[None], t)
            vals.append((float(val[0]), grad[0], float(hdot[0])))
        hv, gv, dv = min(vals, key=lambda e: e[0])
        v = self.kp * (g - p)
        a = self.condition(hv, gv, dv, v)
        g2 = float(gv @ gv)
        if a <= 0.0 and g2 > _GRAD_EPS:
            v = v - a * gv / g2
        u = np.clip(v, s.u_lower, s.u_upper)
        left = max(0.0, -self.condition(hv, gv, dv, u))
        return PlanResult(
            u=u, status="slack" if left > s.slack_tol else "solved", plan=np.vstack([p, mdl.step(p, u)]),
            h_value=hv, slack=left, solve_time_s=time.perf_counter() - t0, iterations=1, inputs=u[None],
        )
