"""Regenerate the committed recordings in data/recordings/ (deterministic; run from the repo root).

    python data/make_recordings.py

dodgeball_seed0.mcap: the default dodgeball scenario randomised with seed 0, rendered for
3 s at 60 fps (640x480 JPEG quality 70 to stay small), with ground truth channels
(/truth/ground_truth JSON, /truth/mask PNG), robot pose and scene; see
go2_safety/recording/scenario_recording.py for the channel list.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from go2_safety.recording.scenario_recording import record_scenario  # noqa: E402
from go2_safety.scene import ScenarioConfig  # noqa: E402

RECORDINGS = {
    "dodgeball_seed0.mcap": dict(seed=0, duration=3.0, fps=60.0, jpeg_quality=70),
}


def main() -> None:
    out_dir = ROOT / "data" / "recordings"
    for name, spec in RECORDINGS.items():
        sc = ScenarioConfig().sample(spec["seed"])
        counts = record_scenario(sc, out_dir / name, duration=spec["duration"], fps=spec["fps"],
                                 jpeg_quality=spec["jpeg_quality"], seed=spec["seed"])
        print(f"{name}: {(out_dir / name).stat().st_size / 1e6:.2f} MB, foot speed {sc.foot_speed:.2f} m/s, {counts}")


if __name__ == "__main__":
    main()
