"""The box-constrained search that fits the robot's noise (calibration.solvers._minimize_in_box) finds the
minimum of likelihoods shaped like the robot-noise one: as low as scipy's L-BFGS-B (which it replaced) and
at the same place, on the bound where the minimum lies beyond it, and a variable with lo == hi stays put."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from calibration.solvers import _minimize_in_box


def _marginal_nll(seed: int, scale_true: np.ndarray):
    """A Gaussian marginal likelihood in two log-scales as the robot-noise fit has it: per image a variance
    a + b exp(2 x0) + c exp(2 x1) (corner noise plus rotation and translation noise seen in the image) and a
    squared residual drawn with the variance at ``scale_true``."""
    rng = np.random.default_rng(seed)
    a, b, c = rng.uniform(0.5, 2.0, 40), rng.uniform(0.01, 1.0, 40), rng.uniform(0.01, 1.0, 40)
    var_true = a + b * np.exp(2 * scale_true[0]) + c * np.exp(2 * scale_true[1])
    r2 = var_true * rng.chisquare(2, 40)

    def nll(x: np.ndarray) -> float:
        var = a + b * np.exp(2 * x[0]) + c * np.exp(2 * x[1])
        return float(0.5 * np.sum(2 * np.log(var) + r2 / var))
    return nll


@pytest.mark.parametrize("seed", range(6))
def test_as_low_as_lbfgsb_and_at_the_same_place(seed: int) -> None:
    f = _marginal_nll(seed, np.array([1.0, 0.5]))
    lo, hi = np.zeros(2), np.full(2, 4.0)
    x = _minimize_in_box(f, lo, hi)
    ref = minimize(f, lo.copy(), method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True))).x
    assert np.all(x >= lo) and np.all(x <= hi)
    assert f(x) <= f(ref) + 1e-9, (f(x), f(ref))
    # Measured: within 1e-4 of L-BFGS-B's, always lower (it stops at its own tolerance, a little above the minimum).
    assert np.abs(x - ref).max() < 1e-3, (x, ref)
    # No point of a fine grid around it is lower.
    grid = [x + np.array([u, v]) for u in np.linspace(-0.05, 0.05, 21) for v in np.linspace(-0.05, 0.05, 21)]
    assert f(x) <= min(f(np.clip(g, lo, hi)) for g in grid) + 1e-12


def test_minimum_beyond_the_box_lands_on_its_bound() -> None:
    # Without bounds the minimum is at (-1, 2.5): x0 goes to its lower bound 0, x1 to the coupled optimum.
    def f(x: np.ndarray) -> float:
        d = x - np.array([-1.0, 2.5])
        return float(d[0] ** 2 + 0.5 * d[0] * d[1] + 2.0 * d[1] ** 2)
    x = _minimize_in_box(f, np.zeros(2), np.full(2, 5.0))
    assert x[0] == 0.0
    # With x0 = 0: d0 = 1, df/dd1 = 0.5 + 4 d1 = 0, so x1 = 2.5 - 0.125.
    assert abs(x[1] - 2.375) < 1e-7, x


def test_a_variable_with_equal_bounds_stays_put() -> None:
    f = _marginal_nll(3, np.array([1.0, 0.5]))
    x = _minimize_in_box(f, np.zeros(2), np.array([0.0, 4.0]))
    assert x[0] == 0.0 and 0.0 < x[1] <= 4.0
