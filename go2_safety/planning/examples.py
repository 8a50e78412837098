"""The paper's Examples 1 and 2 (Sec. III-D, Fig. 3; Sec. IV, Fig. 4), as runnable setups.

Ex. 1: 2-D single integrator, dt = 0.05 s, alpha = exp(-dt), nominal pi_nom(x) = -x,
h(x) = -b^4 + ||x - r1||^2 ||x - r2||^2, r1,2 = (a, +-c), a = 3, b = 1.05 a. The paper
prints c_2 = 4 and r = (a, +-c_2). With r = (3, +-4) the DCBF-OP has no stable undesired
equilibrium (every one of 221 grid starts reaches the origin); reading c_2 as c^2 (c = 2)
gives the single undesired equilibrium near (5.43, 0) that Fig. 3 shows, so ``EX1_C = 2``.
MPC+DCBF: SQP-RTI, horizon 40, cost ||x||^2 + 0.1 ||u||^2, terminal 100 ||x_N||^2,
|u_i| <= 10 m/s, the first linearisation seeded with a semicircle around the obstacle on
the side given by the sign of y_0 + rho, rho ~ U(-0.01, 0.01).

Ex. 2: 1-D double integrator, dt = 1e-3 s, h = 1 - x, goal x = 2, MPC+DCBF with alpha = 0
and alpha = exp(-dt); constant disturbance [0.1 dt, 0] every step, or an impulse
[10 dt, 0] at k = 500. Thm. 4: with L_h = 1, d = delta_bar / (1 - alpha).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from go2_safety.planning.constraints import HalfSpace, TwoLobe
from go2_safety.planning.dcbf_filter import DCBFFilter, ProportionalNominal
from go2_safety.planning.dynamics import DoubleIntegrator, SingleIntegrator
from go2_safety.planning.mpc_condensed import CondensedPlanner
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.problem import Array, MPCSpec
from go2_safety.planning.simulate import Constant, Impulse, Trajectory, simulate

EX1_DT = 0.05
EX1_C = 2.0
EX1_CENTER = np.array([3.0, 0.0])
EX2_DT = 1e-3
#: Eq. (14) as printed: the input enters the position row with dt/2 (ZOH would be dt^2/2).
EX2_POSITION_GAIN = 0.5 * EX2_DT


def ex1_h() -> TwoLobe:
    return TwoLobe(a=3.0, b=1.05 * 3.0, c2=EX1_C)


def ex1_spec(horizon: int = 40, u_max: float = 10.0) -> MPCSpec:
    return MPCSpec(
        model=SingleIntegrator(EX1_DT), horizon=horizon, alpha=float(np.exp(-EX1_DT)), u_lower=-u_max,
        u_upper=u_max, q_pos=1.0, r=0.1, q_terminal=100.0, slack_penalty=1e3,
    )


def ex1_initial_conditions(count: int = 22) -> Array:
    """Starts behind the obstacle (the side away from the goal): two arcs of radius 4 and 6 m
    around (3, 0) over -75..75 deg, ``count`` in all (rounded to an even number)."""
    k = max(1, count // 2)
    ang = np.radians(np.linspace(-75.0, 75.0, k))
    return np.array([EX1_CENTER + r * np.array([np.cos(a), np.sin(a)]) for r in (4.0, 6.0) for a in ang])


def ex1_semicircle_guess(x0: Array, spec: MPCSpec, rng: np.random.Generator) -> tuple[Array, Array]:
    """Initial plan along the half circle from x0 to the origin, on the side sign(y0 + rho),
    kept outside the obstacle; states (N+1, 2) and inputs (N, 2) clipped to the box."""
    h = ex1_h()
    N, dt = spec.horizon, spec.model.dt
    side = np.sign(x0[1] + rng.uniform(-0.01, 0.01)) or 1.0
    mid, radius = x0 / 2.0, np.linalg.norm(x0) / 2.0
    a0 = np.arctan2(x0[1] - mid[1], x0[0] - mid[0])
    ang = a0 + side * np.linspace(0.0, np.pi, 3 * N + 1)[: N + 1]
    xs = mid + radius * np.c_[np.cos(ang), np.sin(ang)]
    inside = h.value(xs) <= 0
    xs[inside] = EX1_CENTER + (xs[inside] - EX1_CENTER) * 1.6
    xs[0] = x0
    us = np.clip(np.diff(xs, axis=0) / dt, spec.u_lower, spec.u_upper)
    return xs, us


@dataclass
class Ex1Result:
    starts: Array
    mpc: list[Trajectory]
    dcbf_op: list[Trajectory]

    def reached(self, which: str, radius: float = 0.05) -> Array:
        trs = self.mpc if which == "mpc" else self.dcbf_op
        return np.array([np.linalg.norm(t.xs[-1]) <= radius for t in trs])


def run_ex1(count: int = 22, steps: int = 300, seed: int = 0, planner=None) -> Ex1Result:
    """Closed loops of MPC+DCBF (``planner``, default SQP-RTI) and DCBF-OP from each start."""
    spec = ex1_spec()
    h = ex1_h()
    rng = np.random.default_rng(seed)
    mpc = planner if planner is not None else RTIPlanner(spec)
    op = DCBFFilter(spec, ProportionalNominal(1.0))
    starts = ex1_initial_conditions(count)
    goal = np.zeros(2)
    mpc_tr, op_tr = [], []
    for x0 in starts:
        mpc.reset()
        mpc.set_guess(*ex1_semicircle_guess(x0, spec, rng))
        mpc_tr.append(simulate(mpc, x0, h, goal, steps))
        op_tr.append(simulate(op, x0, h, goal, steps))
    return Ex1Result(starts, mpc_tr, op_tr)


def ex2_spec(alpha: float, horizon: int = 20, position_gain: float | None = EX2_POSITION_GAIN) -> MPCSpec:
    """Ex. 2's MPC+DCBF; ``position_gain=None`` uses the exact ZOH model instead of Eq. (14)."""
    return MPCSpec(
        model=DoubleIntegrator(EX2_DT, dim=1, position_gain=position_gain), horizon=horizon, alpha=alpha,
        u_lower=-1e4, u_upper=1e4, q_pos=1.0, q_other=0.1, r=1e-3, q_terminal=10.0, slack_penalty=1e3,
    )


EX2_ALPHAS = {"alpha=0": 0.0, "alpha=exp(-dt)": float(np.exp(-EX2_DT))}
EX2_DISTURBANCES = {
    "constant": (Constant((0.1 * EX2_DT, 0.0)), 0.1 * EX2_DT),
    "impulse": (Impulse((10 * EX2_DT, 0.0), at=500), 10 * EX2_DT),
}


def run_ex2(
    steps: int = 1500, x0=(0.99, 0.0), position_gain: float | None = EX2_POSITION_GAIN
) -> dict[str, dict[str, Trajectory]]:
    """{disturbance: {alpha label: trajectory}} for Ex. 2 (condensed exact QP per step)."""
    h = HalfSpace([1.0], 1.0)
    out: dict[str, dict[str, Trajectory]] = {}
    for dname, (dist, _) in EX2_DISTURBANCES.items():
        out[dname] = {}
        for aname, alpha in EX2_ALPHAS.items():
            pl = CondensedPlanner(ex2_spec(alpha, position_gain=position_gain))
            out[dname][aname] = simulate(pl, np.asarray(x0, dtype=float), h, np.array([2.0]), steps, disturbance=dist)
    return out


def ex2_issf_bound(alpha: float, delta_bar: float, lipschitz: float = 1.0) -> float:
    """Thm. 4: d = L_h * delta_bar * T_f(alpha), T_f = 1 / (1 - alpha)."""
    return lipschitz * delta_bar / (1.0 - alpha)
