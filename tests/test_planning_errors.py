"""Bad inputs give clear InputErrors; an infeasible start reports slack and commands the
least-violating input; the factory builds every kind from the shipped config schema."""

from __future__ import annotations

import numpy as np
import pytest

from go2_safety.config import ControllerConfig, load_config
from go2_safety.errors import InputError
from go2_safety.planning import make_planner
from go2_safety.planning.cbf_closed_form import ClosedFormCBF
from go2_safety.planning.constraints import HalfSpace, MovingDisk
from go2_safety.planning.dcbf_filter import DCBFFilter
from go2_safety.planning.dynamics import DoubleIntegrator, SingleIntegrator, Unicycle
from go2_safety.planning.mpc_osqp import RTIPlanner
from go2_safety.planning.problem import MPCSpec

SI = SingleIntegrator(0.05)


def _spec(**kw):
    base = dict(model=SI, horizon=10, alpha=0.8, u_lower=-1.5, u_upper=1.5)
    base.update(kw)
    return MPCSpec(**base)


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(alpha=1.0), "alpha must lie in [0, 1)"),
        (dict(alpha=-0.1), "alpha must lie in [0, 1)"),
        (dict(horizon=0), "horizon must be an integer >= 1"),
        (dict(u_lower=1.0, u_upper=-1.0), "exceeds upper bound"),
        (dict(u_lower=[0.0, -1.0], u_upper=[0.0, -0.5]), "must contain 0"),
        (dict(u_lower=[-1.0, 0.5], u_upper=[1.0, 0.2]), "exceeds upper bound"),
    ],
)
def test_bad_spec_is_named(kw, words):
    with pytest.raises(InputError, match=words.replace("[", r"\[").replace(")", r"\)")):
        _spec(**kw)


class WrongShape:
    def value(self, p, t=0.0):
        return np.zeros((len(p), 1))

    def gradient(self, p, t=0.0):
        return np.zeros((len(p), 2))

    def time_derivative(self, p, t=0.0):
        return np.zeros(len(p))


@pytest.mark.parametrize("planner_cls", [RTIPlanner, DCBFFilter])
def test_bad_step_inputs_are_named(planner_cls):
    pl = planner_cls(_spec())
    h = MovingDisk([3.0, 3.0], [0.0, 0.0], 0.3)
    with pytest.raises(InputError, match="NaN"):
        pl.step(np.array([np.nan, 0.0]), 0.0, h, np.zeros(2))
    with pytest.raises(InputError, match=r"shape \(2,\)"):
        pl.step(np.zeros(3), 0.0, h, np.zeros(2))
    with pytest.raises(InputError, match="must return \\(M,\\)"):
        pl.step(np.zeros(2), 0.0, WrongShape(), np.zeros(2))
    with pytest.raises(InputError, match="not a SafetyFunction"):
        pl.step(np.zeros(2), 0.0, object(), np.zeros(2))
    with pytest.raises(InputError, match="goal"):
        pl.step(np.zeros(2), 0.0, h, np.zeros(3))


class NaNRate(HalfSpace):
    """A half-plane whose dh/dt is NaN: a broken field the filters must refuse, not command from."""

    def time_derivative(self, p, t=0.0):
        return np.full(len(p), np.nan)


@pytest.mark.parametrize("planner_cls", [DCBFFilter, ClosedFormCBF])
def test_the_filters_name_a_bad_time_or_rate(planner_cls):
    pl = planner_cls(_spec())
    with pytest.raises(InputError, match="time t must be finite"):
        pl.step(np.zeros(2), float("inf"), HalfSpace([1.0, 0.0], 1.0), np.zeros(2))
    with pytest.raises(InputError, match="NaNRate.time_derivative must return a finite"):
        pl.step(np.zeros(2), 0.0, NaNRate([1.0, 0.0], 1.0), np.zeros(2))


def test_infeasible_start_reports_slack_and_the_least_violating_input():
    """Start 0.5 m inside the half-plane x <= 0: with |u| <= 1 m/s and dt = 0.05 s, h can rise by
    at most 0.05 per step, less than the DCBF needs (0.2 * 0.5 = 0.1). The least-violating
    first input is full speed back toward the safe side: u = (-1, 0)."""
    spec = _spec(u_lower=-1.0, u_upper=1.0, horizon=5)
    h = HalfSpace([1.0, 0.0], 0.0)  # h = -x
    x = np.array([0.5, 0.0])
    for pl in (RTIPlanner(spec), DCBFFilter(spec)):
        res = pl.step(x, 0.0, h, np.array([1.0, 0.0]))
        assert res.status == "slack"
        assert res.slack > 0.04
        np.testing.assert_allclose(res.u, [-1.0, 0.0], atol=2e-3)


def test_factory_builds_every_kind():
    cfg = load_config("configs/sim.yaml").controller
    h = MovingDisk([3.0, 3.0], [0.0, 0.0], 0.3)
    for kind in ("mpc-dcbf", "mpc", "dcbf-op"):
        pl = make_planner(cfg.replace(kind=kind))
        res = pl.step(np.array([1.0, 1.0]), 0.0, h, np.array([1.75, 2.75]))
        assert res.status == "solved" and res.u.shape == (2,)
        assert np.all(np.abs(res.u) <= cfg.v_max + 1e-9)
    assert make_planner(cfg.replace(kind="mpc")).spec.alpha == 0.0
    with pytest.raises(InputError, match="dt"):
        make_planner(ControllerConfig(dt=0.05), model=SingleIntegrator(0.1))


def test_models_match_finite_difference_jacobians():
    rng = np.random.default_rng(0)
    for mdl in (SingleIntegrator(0.05), DoubleIntegrator(0.1, dim=3), Unicycle(0.05)):
        x, u = rng.normal(size=(4, mdl.n)), rng.normal(size=(4, mdl.m))
        A, B = mdl.jacobians(x, u)
        eps = 1e-6
        An = np.stack([(mdl.step(x + eps * e, u) - mdl.step(x - eps * e, u)) / (2 * eps) for e in np.eye(mdl.n)], -1)
        Bn = np.stack([(mdl.step(x, u + eps * e) - mdl.step(x, u - eps * e)) / (2 * eps) for e in np.eye(mdl.m)], -1)
        np.testing.assert_allclose(A, An, atol=1e-7)
        np.testing.assert_allclose(B, Bn, atol=1e-7)
    di = DoubleIntegrator(0.1, dim=1)  # ZOH: p+ = p + dt v + dt^2/2 a
    np.testing.assert_allclose(di.step(np.array([1.0, 2.0]), np.array([3.0])), [1.0 + 0.2 + 0.015, 2.3])
