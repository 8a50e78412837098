"""``go2-safety rehearse --trials N``: real-time trials of the unchanged ``run`` against ``sim-lab``.

Each trial draws a scene from the scenario (as ``experiment dodgeball`` does, seed * 1000 + i),
writes the live configuration for it (:func:`go2_safety.experiment.simlab.live_config`: the
simulated camera's calibration and the scene's prompts), starts ``sim-lab`` and then
``run`` as separate processes on loopback, and collects: the sim-lab verdict from the
ground truth (success, clearance, wall margin), the live loop's frame -> command latency
(``timings_ms.total`` in run's MCAP), frames published vs processed (missed frames), and
the guard/planner events of the recording (stops, faults, re-arms). A fault flag makes
every trial inject it; the trial then passes when the robot stopped.
"""

from __future__ import annotations

import json
import logging
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from go2_safety.config import Config
from go2_safety.errors import InputError
from go2_safety.experiment.simlab import live_config
from go2_safety.recording import read_messages
from go2_safety.scene.scenario import ScenarioConfig

log = logging.getLogger(__name__)

__all__ = ["rehearse"]


def _run_stats(mcap_dir: Path) -> dict:
    files = sorted(mcap_dir.glob("run_*.mcap"))
    if not files:
        return {"recording": None}
    lat, frames, events = [], 0, {}
    for m in read_messages(files[-1], ["/planner/diagnostics", "/camera/image", "/events"]):
        if m.topic == "/planner/diagnostics" and isinstance(m.message, dict):
            t = m.message.get("timings_ms", {}).get("total")
            # loop iterations without a new frame are logged as 'stale' and carry no frame -> command time
            if t is not None and m.message.get("status") != "stale":
                lat.append(float(t))
        elif m.topic == "/camera/image":
            frames += 1
        elif m.topic == "/events" and isinstance(m.message, dict):
            kind = str(m.message.get("kind", m.message.get("event", "event")))
            events[kind] = events.get(kind, 0) + 1
    return {"recording": str(files[-1]), "frames_processed": frames, "events": events,
            "latency_ms_p50": float(np.percentile(lat, 50)) if lat else None,
            "latency_ms_p99": float(np.percentile(lat, 99)) if lat else None}


def rehearse(cfg: Config, scenario: ScenarioConfig, trials: int, seed: int, out_dir: str | Path,
             controller: str = "mpc-dcbf", release_after_s: float = 1.0, after_release_s: float = 3.0,
             fault: str | None = None, progress=None) -> dict:
    """Run the trials (module docstring); returns the JSON summary."""
    if not 1 <= trials <= 1000:
        raise InputError(f"--trials must lie in [1, 1000], got {trials}")
    if fault not in (None, "camera", "state"):
        raise InputError(f"--fault must be camera or state, got {fault!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    exe = [sys.executable, "-m", "go2_safety", "-q"]
    for i in range(trials):
        sc = scenario.sample(seed * 1000 + i)
        d = out / f"trial{i:03d}"
        d.mkdir(parents=True, exist_ok=True)
        live = live_config(cfg, sc)
        live = live.replace(recording=live.recording.replace(out_dir=str(d), enabled=True))
        data = json.loads(live.model_dump_json())
        (d / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        (d / "scenario.yaml").write_text(yaml.safe_dump(json.loads(sc.model_dump_json()), sort_keys=False),
                                         encoding="utf-8")
        sim_cmd = [*exe, "sim-lab", "--config", str(d / "config.yaml"), "--scenario", str(d / "scenario.yaml"),
                   "--release-after", str(release_after_s), "--after-release", str(after_release_s),
                   "--timeout", str(60.0 + release_after_s + after_release_s), "--truth-out", str(d / "truth.mcap"),
                   "--json"]
        if fault == "camera":
            sim_cmd += ["--drop-camera-after", "0.5"]
        elif fault == "state":
            sim_cmd += ["--drop-state-after", "0.5"]
        t0 = time.monotonic()
        sim = subprocess.Popen(sim_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            run = subprocess.run([*exe, "run", "--config", str(d / "config.yaml"), "--yes", "--controller", controller,
                                  "--duration", str(30.0 + release_after_s + after_release_s)],
                                 stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                 timeout=120.0 + release_after_s + after_release_s)
        except subprocess.TimeoutExpired:
            run = None
        sim_out, sim_err = sim.communicate(timeout=120.0)
        try:
            verdict = json.loads(sim_out.strip().splitlines()[-1])
        except (ValueError, IndexError):
            verdict = {"success": False, "error": sim_err.strip().splitlines()[-1:] or ["no output"]}
        stats = _run_stats(d)
        frames_pub = verdict.get("frames")
        row = {"trial": i, "release_height_m": sc.release_height, "verdict": verdict, "run_rc": None if run is None else run.returncode,
               "run": stats, "wall_s": round(time.monotonic() - t0, 2),
               "missed_frames": None if frames_pub is None or stats.get("frames_processed") is None
               else int(frames_pub) - int(stats["frames_processed"])}
        if fault is not None:
            row["success"] = verdict.get("stopped_after_fault_s") is not None
        else:
            row["success"] = bool(verdict.get("success"))
        rows.append(row)
        if progress is not None:
            progress()
    lat50 = [r["run"]["latency_ms_p50"] for r in rows if r["run"].get("latency_ms_p50") is not None]
    lat99 = [r["run"]["latency_ms_p99"] for r in rows if r["run"].get("latency_ms_p99") is not None]
    return {
        "trials": trials, "seed": seed, "controller": controller, "fault": fault,
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "latency_ms_p50_median": float(np.median(lat50)) if lat50 else None,
        "latency_ms_p99_max": float(max(lat99)) if lat99 else None,
        "missed_frames_total": int(sum(r["missed_frames"] or 0 for r in rows)),
        "rows": rows,
    }
