"""shift_layer: shifts beyond the grid (fast obstacles, far slices) leave an empty layer."""

import numpy as np
import pytest

from poisson_h.builder import shift_layer


@pytest.mark.parametrize("shift", [(6.0, 0.0), (0.0, -6.0), (3.6, 3.6), (-3.61, 0.0)])
def test_integer_shift_off_the_grid_is_empty(shift):
    layer = np.zeros((120, 120), bool)
    layer[50:60, 50:60] = True
    out = shift_layer(layer, shift, 0.03)
    assert out.shape == layer.shape and not out.any()


def test_integer_shift_moves_by_whole_cells():
    layer = np.zeros((10, 10), bool)
    layer[4, 4] = True
    out = shift_layer(layer, (0.06, 0.03), 0.03)  # +2 columns (x), -1 row (y up)
    assert np.argwhere(out).tolist() == [[3, 6]]
