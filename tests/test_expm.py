"""The matrix exponential that discretises the plants, against 40-digit mpmath and scipy."""

import mpmath
import numpy as np
import pytest
import scipy.linalg

from workbench.expm import expm
from workbench.plants.kernels import foh_second_order


def _foh_matrix(omega, zeta, dt):
    a = np.zeros((4, 4))
    a[:2, :2] = [[0.0, 1.0], [-omega**2, -2 * zeta * omega]]
    a[1, 2] = omega**2
    a[2, 3] = 1.0 / dt
    return a * dt


def _exact(m):
    with mpmath.workdps(40):
        return np.array(mpmath.expm(mpmath.matrix(m.tolist())).tolist(), dtype=float)


def _worst_relative(value, exact):
    big = np.abs(exact) > 1e-12 * np.abs(exact).max()
    return float((np.abs(value - exact) / np.abs(exact))[big].max())


@pytest.mark.parametrize("f_hz, zeta, rate_hz", [(2_500.0, 0.05, 10_000.0),
                                                 (34_000.0, 0.02, 40_000.0),
                                                 (1_800.0, 0.3, 1_000.0), (50.0, 0.7, 1e6)])
def test_expm_is_exact_to_rounding_on_the_plants_discretisation(f_hz, zeta, rate_hz):
    # measured when written: ≤ 1.8e-14 entry by entry (scipy: up to 1.0e-12); without the
    # balancing 1.1e-10
    m = _foh_matrix(2 * np.pi * f_hz, zeta, 1.0 / rate_hz)
    exact = _exact(m)
    assert _worst_relative(expm(m), exact) < 1e-13
    phi, gamma, ramp = foh_second_order(2 * np.pi * f_hz, zeta, 1.0 / rate_hz)
    assert _worst_relative(np.column_stack([phi, gamma, ramp]), exact[:2, :]) < 1e-13


def test_expm_matches_scipy_on_random_matrices():
    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 30.0):
        m = rng.normal(size=(5, 5)) * scale
        ref = scipy.linalg.expm(m)
        assert np.abs(expm(m) - ref).max() < 1e-13 * np.abs(ref).max(), scale
    assert np.array_equal(expm(np.zeros((3, 3))), np.eye(3))


def test_expm_refuses_a_non_finite_matrix():
    with pytest.raises(ValueError, match="non-finite"):
        expm(np.array([[np.nan, 0.0], [0.0, 1.0]]))
