"""The planner's compiled SafetyField query equals ``SafetyField.value`` / ``.gradient``."""

from __future__ import annotations

import numpy as np
import pytest

from go2_safety.planning.constraints import HalfSpace, query
from go2_safety.planning.field_query import field_value_gradient

poisson_h = pytest.importorskip("poisson_h")


def _field(slices: int) -> "poisson_h.SafetyField":
    geometry = poisson_h.GridGeometry(origin=(0.2, -0.1), resolution=0.05, shape=(30, 40))
    rng = np.random.default_rng(3)
    return poisson_h.SafetyField(rng.normal(size=(slices, 30, 40)), geometry, t0=1.0, dt=0.1)


@pytest.mark.parametrize("slices", [1, 11])
def test_compiled_query_is_the_fields_own_interpolant(slices):
    f = _field(slices)
    rng = np.random.default_rng(4)
    # on the grid, in the half-cell border band, off every side and corner; before, inside and after the slices
    p = np.vstack([rng.uniform([-0.5, -0.6], [2.8, 1.9], size=(4000, 2)), [[0.2, -0.1], [2.2, 1.4], [0.21, 1.39]]])
    t = np.concatenate([rng.uniform(0.7, 2.4, size=4000), [1.0, 2.0, 1.05]])
    val, grad = field_value_gradient(f, p, t)
    np.testing.assert_array_equal(val, f.value(p, t))
    np.testing.assert_array_equal(grad, f.gradient(p, t))
    v1, g1 = field_value_gradient(f, p[:5], 1.5)  # a scalar time
    np.testing.assert_array_equal(v1, f.value(p[:5], 1.5))
    np.testing.assert_array_equal(g1, f.gradient(p[:5], 1.5))
    v2, g2 = query(f, p[:7], t[:7])  # the planners' checked query takes this path
    np.testing.assert_array_equal(v2, f.value(p[:7], t[:7]))
    np.testing.assert_array_equal(g2, f.gradient(p[:7], t[:7]))


def test_other_safety_functions_and_subclasses_use_their_own_methods():
    assert field_value_gradient(HalfSpace([1.0, 0.0], 1.0), np.zeros((2, 2)), 0.0) is None

    class Shifted(poisson_h.SafetyField):
        def value(self, points, t=0.0):
            return super().value(points, t) + 1.0

    base = _field(3)
    sub = Shifted(base.slices, base.geometry, base.t0, base.dt)
    p = np.array([[1.0, 0.5]])
    assert field_value_gradient(sub, p, 1.1) is None
    np.testing.assert_allclose(query(sub, p, 1.1)[0], base.value(p, 1.1) + 1.0)


def test_non_finite_points_are_an_input_error():
    from go2_safety.errors import InputError

    with pytest.raises(InputError, match="NaN"):
        field_value_gradient(_field(2), np.array([[np.nan, 0.3]]), 1.0)
