"""The builder's compiled set-up kernels against the OpenCV / per-grid code they replaced."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from go2_safety.config import FootprintConfig
from go2_safety.errors import GridError
from poisson_h.builder import _or_shifted
from poisson_h.footprint import PAPER_FOOTPRINT, dilate, footprint_kernel, yaw_bin_kernel
from poisson_h.forcing import check_grid_for_poisson, check_grids_for_poisson, dirichlet_mask

KERNELS = {
    "go2_disk": footprint_kernel(FootprintConfig(), 0.03, None),
    "paper_disk": footprint_kernel(PAPER_FOOTPRINT, 0.0294, None),
    **{f"paper_yaw_bin_{b}": yaw_bin_kernel(PAPER_FOOTPRINT, 0.0294, b) for b in (0, 17, 45, 90, 133)},
    "box_3x3": np.ones((3, 3), np.uint8),
    "single": np.ones((1, 1), np.uint8),
    "cross": np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8),
    "x_not_row_convex": np.array([[1, 0, 1], [0, 1, 0], [1, 0, 1]], np.uint8),  # OpenCV path
}


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_dilate_equals_opencv(name):
    kernel = KERNELS[name]
    rng = np.random.default_rng(len(name))
    for trial in range(8):
        shape = tuple(int(v) for v in rng.integers(3, 90, 2))
        occ = rng.random(shape) < [0.0, 0.002, 0.02, 0.2][trial % 4]
        if trial == 5:
            occ[0, :] = occ[:, -1] = True  # on the border
        ref = cv2.dilate(occ.view(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0).view(bool)
        np.testing.assert_array_equal(dilate(occ, kernel), ref)


def test_batched_dirichlet_masks_and_checks_equal_per_grid():
    rng = np.random.default_rng(5)
    for shape in ((4, 3, 3), (11, 120, 120), (3, 37, 53), (2, 2, 9)):
        for p in (0.005, 0.1, 0.6):
            occ = rng.random(shape) < p
            try:
                ref = np.stack([check_grid_for_poisson(o) for o in occ])
            except GridError as err:
                with pytest.raises(GridError, match=str(err)[:40]):
                    check_grids_for_poisson(occ)
            else:
                np.testing.assert_array_equal(check_grids_for_poisson(occ), ref)
                np.testing.assert_array_equal(ref, np.stack([dirichlet_mask(o) for o in occ]))
    empty = np.zeros((3, 20, 20), bool)
    empty[0, 5:9, 5:9] = True
    with pytest.raises(GridError, match="no occupied cell"):
        check_grids_for_poisson(empty)  # the second grid is empty


def test_builder_slices_equal_the_per_slice_shifts():
    """buffered_slices paints every slice in one compiled call: the same cells as _or_shifted per slice."""
    from go2_safety.config import PoissonConfig
    from poisson_h import GridGeometry, SafetyFieldBuilder

    geo = GridGeometry(origin=(0.0, 0.0), resolution=0.03, shape=(70, 90))
    builder = SafetyFieldBuilder(geo, None, PoissonConfig(slices=7))
    rng = np.random.default_rng(2)
    static = np.zeros(geo.shape, bool)
    static[:, :2] = True
    for trial in range(10):
        layers = [rng.random(geo.shape) < 0.002 for _ in range(3)]
        layers[0][0, 10:14] = True  # touching the border
        vel = rng.normal(0.0, 2.0, (3, 2))
        if trial == 0:
            vel = np.array([[0.3, 0.0], [0.0, -0.6], [0.0, 0.0]])  # whole-cell shifts per slice
        got = builder.buffered_slices(static, layers, vel)
        cells = 0.1 / 0.03
        for k in range(7):
            ref = static.copy()
            for layer, v in zip(layers, vel):
                _or_shifted(ref, layer, 0, 0, -v[1] * k * cells, v[0] * k * cells)
            np.testing.assert_array_equal(got[k], ref)


def test_identical_slices_are_solved_once_and_match_the_direct_solve():
    """A ball that leaves the grid within the horizon: its later slices equal the static-only
    slice, so one solve serves them all; each slice still equals its own direct solve."""
    from go2_safety.config import PoissonConfig
    from poisson_h import GridGeometry, SafetyFieldBuilder, solve_direct
    from poisson_h.guidance import guidance_forcing

    geo = GridGeometry(origin=(0.0, 0.0), resolution=0.03, shape=(48, 48))
    x, y = geo.cell_centers()
    static = np.zeros(geo.shape, bool)
    static[20:28, 4:8] = True
    cfg = PoissonConfig(slices=6, tol=1e-4, guidance_tol=1e-5)
    builder = SafetyFieldBuilder(geo, None, cfg)
    ball = np.hypot(x - 1.2, y - 0.7) <= 0.12
    field = builder.step(static, [ball], [[3.0, 0.0]], t0=0.0)  # 0.3 m per slice: off the grid from slice 2
    occ = builder.buffered_slices(static, [ball], [[3.0, 0.0]])
    assert (occ[2:] == static).all() and not (occ[1] == static).all()
    assert builder.last_diagnostics.solved_slices == 3
    for k in range(6):
        d = dirichlet_mask(occ[k])
        h_ref = solve_direct(guidance_forcing(occ[k], 0.03), d, 0.03)
        assert np.abs(field.slices[k] - h_ref).max() <= 2e-3 * np.abs(h_ref).max(), k
    # no moving obstacle: every slice is the same grid, solved once
    field = builder.step(static, [], np.zeros((0, 2)), t0=1.0 / 60)
    assert builder.last_diagnostics.solved_slices == 0  # slices 2.. were already the static grid: kept
    assert all(np.array_equal(field.slices[k], field.slices[2]) for k in range(6))
    builder.reset()
    field = builder.step(static, [], np.zeros((0, 2)), t0=2.0 / 60)
    assert builder.last_diagnostics.solved_slices == 1
    assert all(np.array_equal(field.slices[k], field.slices[0]) for k in range(6))
