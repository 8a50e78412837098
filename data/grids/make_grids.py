"""Make the small hand-made occupancy grids used by the tests and the README.

Run ``python data/grids/make_grids.py [OUT_DIR]`` (default: this folder). Deterministic.
Images: white (255) = free, black (0) = occupied; ``.npy``: bool, True = occupied. Rows
run top to bottom (row 0 = largest y), as in ``poisson_h.geometry``. The grids are the
*buffered* occupancy (the safe region as given), meant for ``--footprint none`` at 0.03 m.

* ``corridor``: 40 x 120, walls 5 cells thick along the top and bottom (mirror-symmetric
  top/bottom and left/right).
* ``l_room``: 100 x 100, an L-shaped free room, symmetric under transpose.
* ``two_boxes``: 120 x 120 (3.6 m at 0.03 m), a walled room with two square boxes placed
  mirror-symmetrically about the vertical centre line.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np


def corridor() -> np.ndarray:
    occ = np.zeros((40, 120), bool)
    occ[:5] = True
    occ[-5:] = True
    return occ


def l_room() -> np.ndarray:
    occ = np.ones((100, 100), bool)
    occ[10:90, 10:40] = False
    occ[10:40, 10:90] = False
    return occ


def two_boxes() -> np.ndarray:
    occ = np.zeros((120, 120), bool)
    occ[:3] = occ[-3:] = True
    occ[:, :3] = occ[:, -3:] = True
    occ[50:70, 25:45] = True
    occ[50:70, 75:95] = True
    return occ


def write(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, grid in (("corridor", corridor()), ("l_room", l_room()), ("two_boxes", two_boxes())):
        png = out / f"{name}.png"
        cv2.imwrite(str(png), np.where(grid, 0, 255).astype(np.uint8))
        written.append(png)
    npy = out / "corridor.npy"
    np.save(npy, corridor())
    written.append(npy)
    return written


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent
    for p in write(target):
        print(p)
