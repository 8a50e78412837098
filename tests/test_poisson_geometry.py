"""Grid geometry, loaders and footprint buffering against hand-computed references."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from go2_safety.config import ArenaConfig, FootprintConfig
from go2_safety.errors import GridError, InputError
from poisson_h import GridGeometry, buffer_occupancy, footprint_kernel, load_occupancy, max_radius


def test_axis_convention_row0_is_top():
    g = GridGeometry(origin=(1.0, 2.0), resolution=0.5, shape=(4, 6))
    # cell (0, 0): top-left -> x = 1 + 0.25, y = 2 + 4*0.5 - 0.25
    np.testing.assert_allclose(g.cell_to_world([[0, 0]]), [[1.25, 3.75]])
    np.testing.assert_allclose(g.cell_to_world([[3, 5]]), [[3.75, 2.25]])
    np.testing.assert_array_equal(g.world_to_cell([[1.01, 3.99], [3.99, 2.01]]), [[0, 0], [3, 5]])
    x, y = g.cell_centers()
    assert x.shape == y.shape == (4, 6)
    assert y[0, 0] > y[-1, 0] and x[0, -1] > x[0, 0]
    assert g.extent == (1.0, 4.0, 2.0, 4.0)


def test_world_cell_roundtrip_and_from_arena():
    arena = ArenaConfig()
    g = GridGeometry.from_arena(arena)
    assert g.shape == (120, 120) and g.resolution == 0.03
    rng = np.random.default_rng(0)
    cells = rng.integers(0, 120, size=(50, 2))
    np.testing.assert_array_equal(g.world_to_cell(g.cell_to_world(cells)), cells)


@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan")])
def test_bad_resolution(bad):
    with pytest.raises(InputError, match="resolution"):
        GridGeometry(origin=(0, 0), resolution=bad, shape=(10, 10))


def test_load_npy_and_png(tmp_path):
    grid = np.zeros((5, 7), np.uint8)
    grid[1, 2] = 3
    np.save(tmp_path / "g.npy", grid)
    occ = load_occupancy(tmp_path / "g.npy")
    assert occ.dtype == bool and occ.shape == (5, 7) and occ.sum() == 1 and occ[1, 2]
    img = np.full((5, 7), 255, np.uint8)
    img[4, 6] = 0      # black -> occupied
    img[0, 0] = 100    # 100/255 = 0.39 -> occupied at threshold 0.5, free at 0.3
    cv2.imwrite(str(tmp_path / "g.png"), img)
    occ = load_occupancy(tmp_path / "g.png")
    assert occ[4, 6] and occ[0, 0] and occ.sum() == 2
    assert load_occupancy(tmp_path / "g.png", threshold=0.3).sum() == 1


def test_loader_errors(tmp_path):
    with pytest.raises(GridError, match="no such grid file"):
        load_occupancy(tmp_path / "missing.png")
    np.save(tmp_path / "g3.npy", np.zeros((2, 3, 4)))
    with pytest.raises(GridError, match="2-D"):
        load_occupancy(tmp_path / "g3.npy")
    np.save(tmp_path / "nan.npy", np.array([[0.0, np.nan], [1.0, 0.0]]))
    with pytest.raises(GridError, match="NaN"):
        load_occupancy(tmp_path / "nan.npy")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(GridError, match="cannot read"):
        load_occupancy(tmp_path / "junk.png")


def test_max_radius_analytic():
    # p = 2: the ellipse's farthest point is the end of the major axis, a = m L / 2
    fp = FootprintConfig()
    assert max_radius(fp) == pytest.approx(1.35 * 0.74 / 2, rel=1e-6)
    # p = 4, a = b: farthest at 45 deg, |s| = a * 2^(1/2 - 1/4)
    sq = FootprintConfig(length=0.5, width=0.5, margin=1.0, exponent=4.0)
    assert max_radius(sq) == pytest.approx(0.25 * 2 ** 0.25, rel=1e-6)


def test_buffer_single_cell_extents():
    """One occupied cell dilated by the footprint reaches a (+ half a cell) along x and b along y."""
    res = 0.01
    fp = FootprintConfig(length=0.4, width=0.2, margin=1.0, exponent=2.0)  # a = 0.2, b = 0.1
    occ = np.zeros((81, 81), bool)
    occ[40, 40] = True
    out = buffer_occupancy(occ, res, fp, yaw=0.0)
    cols = np.nonzero(out[40])[0]
    rows = np.nonzero(out[:, 40])[0]
    # offset cell d is included when |d| - res/2 <= a: |d| <= 0.205 -> 20 cells each side
    assert cols.min() == 40 - 20 and cols.max() == 40 + 20
    assert rows.min() == 40 - 10 and rows.max() == 40 + 10
    turned = buffer_occupancy(occ, res, fp, yaw=np.pi / 2)
    np.testing.assert_array_equal(turned, out.T)
    disk = buffer_occupancy(occ, res, fp, yaw=None)
    assert (disk >= out).all() and (disk >= turned).all()
    assert np.nonzero(disk[:, 40])[0].min() == 20  # the disk has radius a in every direction


def test_kernel_is_symmetric_and_buffer_none_copies():
    k = footprint_kernel(FootprintConfig(), 0.03, yaw=0.3)
    np.testing.assert_array_equal(k, k[::-1, ::-1])
    occ = np.zeros((10, 10), bool)
    occ[3, 3] = True
    assert (buffer_occupancy(occ, 0.03, None) == occ).all()
    with pytest.raises(InputError, match="dtype bool"):
        buffer_occupancy(occ.astype(np.uint8), 0.03, FootprintConfig())


def test_yaw_stack_lies_inside_the_yaw_conservative_buffer():
    from poisson_h import buffer_yaw_stack

    occ = np.zeros((60, 60), bool)
    occ[28:32, 20:40] = True
    fp = FootprintConfig(yaw_conservative=False, yaw_slices=6)
    stack, yaws = buffer_yaw_stack(occ, 0.03, fp)
    assert stack.shape == (6, 60, 60)
    np.testing.assert_allclose(yaws, np.arange(6) * np.pi / 6)
    np.testing.assert_array_equal(stack[0], buffer_occupancy(occ, 0.03, fp, yaw=0.0))
    disk = buffer_occupancy(occ, 0.03, fp, yaw=None)
    assert (disk >= stack.any(axis=0)).all()
    assert stack[0].sum() != stack[3].sum()  # a long body along the bar vs across it
