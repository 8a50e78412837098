"""Which change of the simulated loop moved a controller's success rate? (issue 15 diagnosis)

    python scripts/loop_ablation.py VARIANT CONTROLLER TRIALS SEED OUT.json [CONFIG]

Runs ``go2-safety experiment dodgeball``'s paired campaign (same scene draws as the CLI for
SEED) for one controller with the loop changed back, one factor at a time, toward the loop of
commit 6b65ac1 (lock-stepped, no latencies, the ball pushed off a 0.3 m ramp, the planner
unaware of the bridge's v_y clamp, the RTI warm start shifted by one whole planner step,
average-flux forcing, the true pose). VARIANT joins factors with '+':

* ``budgetMS``: charge a fixed MS milliseconds of compute per frame (default 12, the quiet
  machine's p50 under configs/sim.yaml), so that runs do not depend on the machine's load;
* ``cpu``: charge each frame's measured CPU time instead (the shipped ``latency.compute: cpu``);
* ``tickframe``: the bridge's Move ticks at the camera's capture instants only (60 Hz), as the
  loop ticked until 18 Dec (since then at ``bridge.rate_hz``, 100 Hz, as the live guard);
* ``nolat``: no camera latency, no compute charged (as ``--no-latency``);
* ``hidden``: the planner plans with |v| <= controller.v_max on both axes while the bridge still
  clamps v_y to +-1.0 m/s (the old hidden limit);
* ``shift1``: the RTI warm start shifted by one whole planner step per solve, whatever elapsed;
* ``flux``: average-flux forcing instead of the guidance default;
* ``truth``: the true pose instead of the simulated motion capture;
* ``pushV``: the ball pushed onto the ramp at V m/s instead of released at rest;
* ``frameplan``: ``controller.replan: frame`` (the planner once per frame, after its h, as the
  paper preset did until 18 Dec evening) instead of the preset's ``tick``;
* ``projw``: the project's stage weights (q_pos 10, r_vel 1, q_terminal 200) instead of the
  authors' (1, 1, 20; PoissonTRO ``inc/mpc_cbf.h``);
* ``vmaxV``: ``controller.v_max`` = V m/s (the Go2's own limits, ``bridge.body_limits()``, still apply).

``hidden`` and ``shift1`` re-create the old loop's defects by patching the running process
(diagnosis only; nothing in the package can be configured that way).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from go2_safety.config import load_config  # noqa: E402
from go2_safety.experiment import pipeline  # noqa: E402
from go2_safety.experiment.campaign import CampaignSpec, run_campaign  # noqa: E402
from go2_safety.planning import mpc_osqp  # noqa: E402
from go2_safety.scene import load_scenario  # noqa: E402


def main(argv: list[str]) -> int:
    if len(argv) not in (5, 6):
        print(__doc__, file=sys.stderr)
        return 2
    variant, controller, trials, seed, out = argv[0], argv[1], int(argv[2]), int(argv[3]), Path(argv[4])
    cfg = load_config(argv[5] if len(argv) == 6 else ROOT / "configs" / "sim.yaml")
    base = load_scenario(ROOT / "configs" / "scenarios" / "dodgeball.yaml")
    parts = set(variant.split("+"))
    budget = next((float(p[6:]) / 1e3 for p in parts if p.startswith("budget")), 0.012)
    cfg = cfg.replace(latency=cfg.latency.replace(compute="cpu" if "cpu" in parts else "budget",
                                                  compute_budget_s=budget))
    if "tickframe" in parts:
        cfg = cfg.replace(bridge=cfg.bridge.replace(rate_hz=cfg.camera.fps))
    if "nolat" in parts:
        cfg = cfg.replace(latency=cfg.latency.replace(camera_s=0.0, compute="budget", compute_budget_s=0.0))
    if "hidden" in parts:
        v = cfg.controller.v_max
        pipeline.planner_input_box = lambda config, yaw: (np.array([-v, -v]), np.array([v, v]))
    if "shift1" in parts:
        shift = mpc_osqp.RTIPlanner._shift
        mpc_osqp.RTIPlanner._shift = lambda self, xs, us, tau: shift(self, xs, us, 1.0)
    if "flux" in parts:
        cfg = cfg.replace(poisson=cfg.poisson.replace(forcing="average_flux"))
    ctl = cfg.controller
    if "frameplan" in parts:
        ctl = ctl.replace(replan="frame")
    if "projw" in parts:
        ctl = ctl.replace(q_pos=10.0, r_vel=1.0, q_terminal=200.0)
    for p in parts:
        if p.startswith("push"):
            base = base.replace(release_speed=float(p[4:]))
        if p.startswith("vmax"):
            ctl = ctl.replace(v_max=float(p[4:]))
    cfg = cfg.replace(controller=ctl)
    t0 = time.time()
    res = run_campaign(cfg, base, CampaignSpec(controllers=(controller,), trials=trials, seed=seed, record=False,
                                               pose_source="truth" if "truth" in parts else None))
    res.pop("logs")
    res["variant"], res["wall_s"] = variant, time.time() - t0
    out.write_text(json.dumps(res, default=str, indent=1))
    agg = res["controllers"][controller]
    print(f"{variant} {controller} seed {seed}: success {agg['success_rate']:.2f}, failures {agg['failures']}, "
          f"median first avoidance {agg['median_t_first_avoid_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
