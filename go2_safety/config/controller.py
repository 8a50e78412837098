"""Planner settings (MPC+DCBF and the paper's baselines)."""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import Field, model_validator

from go2_safety.config._base import NonNegFloat, PositiveFloat, Section


ControllerKind = Literal["mpc-dcbf", "mpc", "dcbf-op"]
#: The control laws, in the order the CLI lists them (the one list: ``kind``'s type).
CONTROLLER_KINDS: tuple[str, ...] = get_args(ControllerKind)


class ControllerConfig(Section):
    kind: ControllerKind = Field("mpc-dcbf", description="control law")
    horizon: int = Field(20, ge=1, le=200, description="MPC horizon N [steps]")
    dt: float = Field(0.05, gt=0.0, le=1.0, description="planner step [s]")
    alpha: float = Field(
        0.8, ge=0.0, lt=1.0, description="DCBF decay h(x_{k+1}) >= alpha h(x_k) [-]; mpc uses 0"
    )
    v_max: float = Field(1.5, gt=0.0, le=5.0, description="input box |v_x|, |v_y| <= v_max [m/s]")
    q_pos: PositiveFloat = Field(10.0, description="stage weight on position error [1/m^2]")
    r_vel: PositiveFloat = Field(1.0, description="stage weight on velocity [s^2/m^2]")
    q_terminal: PositiveFloat = Field(50.0, description="terminal weight on position error [1/m^2]")
    q_vel: float = Field(0.0, ge=0.0, description="stage weight on the non-position states (velocity) [s^2/m^2]")
    r_rate: float = Field(0.0, ge=0.0, description="weight on input changes (soft input-rate limit; 0 = off) [s^2/m^2]")
    kp: PositiveFloat = Field(2.0, description="proportional gain of the DCBF-OP nominal controller [1/s]")
    kd: PositiveFloat = Field(2.0, description="derivative gain of the PD nominal (double integrator) [1/s]")
    nominal: Literal["p", "pd"] = Field("p", description="DCBF-OP nominal controller: proportional or PD")
    dcbf_op_form: Literal["discrete", "closed-form"] = Field(
        "discrete",
        description="DCBF-OP: the paper's discrete QP h(F(x,u)) >= alpha h(x) (Sec. II-C), or the authors' "
        "closed-form single-constraint CBF filter grad h.v + dh/dt + cbf_gain h [- |grad h|^2/issf_epsilon] >= 0",
    )
    cbf_gain: PositiveFloat = Field(0.8, description="closed-form DCBF-OP: CBF gain gamma (class-K slope) [1/s]")
    issf: bool = Field(True, description="closed-form DCBF-OP: add the ISSf term -|grad h|^2 / issf_epsilon")
    issf_epsilon: PositiveFloat = Field(
        100.0, description="closed-form DCBF-OP: ISSf term -|grad h|^2 / issf_epsilon (paper footnote 13) [s/m]"
    )
    warm_start: Literal["shift", "blend"] = Field(
        "shift",
        description="MPC warm start: the previous plan shifted by the elapsed time, or (authors' code) "
        "warm_start_blend * that + (1 - warm_start_blend) * the straight line to the goal + a random offset",
    )
    warm_start_blend: float = Field(0.5, ge=0.0, le=1.0, description="blend warm start: weight of the previous plan [-]")
    warm_start_noise: NonNegFloat = Field(
        0.05, description="blend warm start: uniform random offset of each planned position, up to this [m]"
    )
    seed: int = Field(0, ge=0, description="seed of the warm start's random offset (reset with the planner) [-]")
    sqp_iters: int = Field(1, ge=1, le=50, description="SQP iterations per step (1 = real-time iteration)")
    rti_extra_iter_tol: float | None = Field(
        0.05, gt=0.0, description="RTI: one more QP when the plan moved more than this (None = pure RTI) [m]"
    )
    slack_penalty: PositiveFloat = Field(1e3, description="exact-penalty weight on DCBF slack [1/m]")
    slack_quadratic: float = Field(
        1e4, ge=0.0, description="quadratic weight on DCBF slack, keeps ADMM converging when slack is active [1/m^2]"
    )
    slack_tol: PositiveFloat = Field(1e-4, description="slack above this reports status 'slack' [m]")
    terminal_margin: float | None = Field(
        None, ge=0.0, description="mpc only: terminal set h(xi_N) >= margin (None = no terminal set) [m]"
    )
    osqp_eps: PositiveFloat = Field(1e-4, description="OSQP absolute and relative tolerance [-]")
    osqp_max_iter: int = Field(1000, ge=10, le=1_000_000, description="OSQP iteration cap; beyond it the step may fail -> stop [-]")
    backend: Literal["osqp", "ipopt"] = Field("osqp", description="QP/NLP backend")
    replan: Literal["frame", "tick"] = Field(
        "frame",
        description="when the closed loop plans: once per camera frame, after its h ('frame'), or at every "
        "command tick of the bridge (bridge.rate_hz) from the newest pose on the newest h ('tick', as the "
        "authors' Go2 code re-solves on a 4 ms timer between frames); replays plan per frame",
    )

    @model_validator(mode="after")
    def _check(self) -> "ControllerConfig":
        if self.horizon * self.dt > 10.0:
            raise ValueError("horizon * dt exceeds 10 s: the h slices do not reach that far")
        return self
