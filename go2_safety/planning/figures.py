"""Figures 3 and 4 of the paper from the Ex. 1 / Ex. 2 runs (matplotlib Agg, no GUI), and
the numbers behind them as plain dicts (JSON-ready)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from go2_safety.planning.examples import (
    EX2_ALPHAS, EX2_DISTURBANCES, EX2_DT, Ex1Result, ex1_h, ex2_issf_bound, run_ex1, run_ex2,
)


def _save(fig: Figure, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig).print_png(str(path))


def fig3(out_dir: str | Path, count: int = 22, steps: int = 300) -> dict:
    """Fig. 3: closed loops of MPC+DCBF (blue) and DCBF-OP (red) for Ex. 1."""
    res: Ex1Result = run_ex1(count=count, steps=steps)
    h = ex1_h()
    fig = Figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(1, 1, 1)
    gx, gy = np.meshgrid(np.linspace(-2.0, 11.0, 300), np.linspace(-7.0, 7.0, 300))
    hv = h.value(np.c_[gx.ravel(), gy.ravel()]).reshape(gx.shape)
    ax.contourf(gx, gy, hv, levels=[hv.min(), 0.0], colors=["0.75"])
    ax.contour(gx, gy, hv, levels=[0.0], colors="k", linewidths=1.0)
    for tr in res.dcbf_op:
        ax.plot(tr.xs[:, 0], tr.xs[:, 1], color="tab:red", lw=1.0)
    for tr in res.mpc:
        ax.plot(tr.xs[:, 0], tr.xs[:, 1], color="tab:blue", lw=1.0)
    ax.plot(res.starts[:, 0], res.starts[:, 1], "k.", ms=6)
    ax.plot([0.0], [0.0], marker="*", color="gold", ms=16, mec="k")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Ex. 1: MPC+DCBF (blue) vs DCBF-OP (red)")
    _save(fig, Path(out_dir) / "fig3.png")
    mpc_ok, op_ok = res.reached("mpc"), res.reached("dcbf-op")
    stuck = [tr.xs[-1].tolist() for tr, ok in zip(res.dcbf_op, op_ok) if not ok]
    return {
        "figure": "fig3",
        "starts": len(res.starts),
        "mpc_dcbf_reached_fraction": float(mpc_ok.mean()),
        "dcbf_op_reached_fraction": float(op_ok.mean()),
        "dcbf_op_undesired_equilibrium_fraction": float(1.0 - op_ok.mean()),
        "dcbf_op_stuck_points": stuck,
        "mpc_dcbf_min_h": float(min(t.h.min() for t in res.mpc)),
        "dcbf_op_min_h": float(min(t.h.min() for t in res.dcbf_op)),
        "mpc_dcbf_final_distance_max": float(max(np.linalg.norm(t.xs[-1]) for t in res.mpc)),
        "mpc_dcbf_median_step_ms": float(np.median(np.concatenate([t.solve_time_s for t in res.mpc])) * 1e3),
        "png": str(Path(out_dir) / "fig3.png"),
    }


def fig4(out_dir: str | Path, steps: int = 1500) -> dict:
    """Fig. 4: Ex. 2 states (top) and inputs for alpha = exp(-dt) (middle) and 0 (bottom)."""
    runs = run_ex2(steps=steps)
    fig = Figure(figsize=(10.0, 7.5))
    axes = fig.subplots(3, 2, sharex=True)
    numbers: dict = {"figure": "fig4", "dt": EX2_DT}
    colors = {"alpha=0": "tab:green", "alpha=exp(-dt)": "tab:blue"}
    for col, (dname, (_, delta_bar)) in enumerate(EX2_DISTURBANCES.items()):
        t = np.arange(steps + 1) * EX2_DT
        ax = axes[0, col]
        d = ex2_issf_bound(EX2_ALPHAS["alpha=exp(-dt)"], delta_bar)
        for aname, tr in runs[dname].items():
            ax.plot(t, tr.xs[:, 0], color=colors[aname], label=f"x, {aname}")
            ax.plot(t, tr.xs[:, 1], color=colors[aname], ls=":", label=f"v, {aname}")
        ax.axhline(1.0, color="0.5", ls="--", lw=1.0, label="h = 0")
        if d < 1.0:
            ax.axhline(1.0 + d, color="tab:blue", ls="--", lw=1.0, label="boundary of C_d")
        ax.set_title(f"{dname} disturbance")
        ax.legend(fontsize=7)
        for row, aname in ((1, "alpha=exp(-dt)"), (2, "alpha=0")):
            tr = runs[dname][aname]
            axes[row, col].plot(t[:-1], tr.us[:, 0], color=colors[aname])
            axes[row, col].set_ylabel(f"a [m/s^2], {aname}")
        axes[2, col].set_xlabel("t [s]")
        onset = 0 if dname == "constant" else 500
        p0 = float(np.abs(runs[dname]["alpha=0"].us[onset:]).max())
        p1 = float(np.abs(runs[dname]["alpha=exp(-dt)"].us[onset:]).max())
        numbers[dname] = {
            "peak_abs_a_alpha0": p0,
            "peak_abs_a_alpha_exp": p1,
            "peak_ratio": p0 / p1,
            "min_h_alpha0": float(runs[dname]["alpha=0"].h.min()),
            "min_h_alpha_exp": float(runs[dname]["alpha=exp(-dt)"].h.min()),
            "issf_d": d,
            "alpha_exp_inside_C_d": bool(runs[dname]["alpha=exp(-dt)"].h.min() >= -d),
        }
    _save(fig, Path(out_dir) / "fig4.png")
    numbers["png"] = str(Path(out_dir) / "fig4.png")
    return numbers
