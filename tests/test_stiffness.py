import numpy as np
import pytest

from systems.estimation.stiffness import fit_probe_stiffness, fit_stiffness

DEPTHS = np.arange(1, 11) * 0.3e-3


@pytest.mark.parametrize("slope", [20.0, 40.0, 554.0, 5000.0])
def test_exact_line_is_recovered(slope):
    fit = fit_stiffness(DEPTHS, slope * DEPTHS + 0.05)
    assert fit.valid
    assert fit.slope_N_per_m == pytest.approx(slope, rel=1e-10)
    assert fit.intercept_N == pytest.approx(0.05, abs=1e-12)
    assert fit.r_squared == pytest.approx(1.0)
    assert fit.rms_residual_N < 1e-12


def test_noisy_slope_error_matches_least_squares_theory():
    rng = np.random.default_rng(3)
    sigma = 0.1
    slopes = [
        fit_stiffness(DEPTHS, 500 * DEPTHS + rng.normal(0, sigma, 10)).slope_N_per_m
        for _ in range(2000)
    ]
    expected_std = sigma / np.sqrt(np.sum((DEPTHS - DEPTHS.mean()) ** 2))
    assert np.mean(slopes) == pytest.approx(500, abs=3 * expected_std / np.sqrt(2000))
    assert np.std(slopes) == pytest.approx(expected_std, rel=0.1)


def test_sphere_in_linear_field_gives_negative_intercept():
    # F = pi g R d^2 (DRAKE_NOTES): the line through it has a negative intercept.
    fit = fit_stiffness(DEPTHS, np.pi * 1e5 / 0.03 * 9e-3 * DEPTHS**2)
    assert fit.valid and fit.slope_N_per_m > 0 and fit.intercept_N < 0
    # A parabola is not a line: R^2 reports the nonlinearity, it is not 1.
    assert 0.9 < fit.r_squared < 0.99


@pytest.mark.parametrize(
    "depths, forces, reason",
    [
        (np.array([1e-3, 1e-3, 2e-3]), np.array([0.1, 0.1, 0.2]), "distinct depths"),
        (np.full(10, 1e-3), np.linspace(0, 1, 10), "distinct depths"),
        (DEPTHS, np.where(np.arange(10) == 4, np.nan, DEPTHS), "NaN"),
        (DEPTHS[:2], DEPTHS[:2], "distinct depths"),
        (DEPTHS, DEPTHS[:5], "5 forces"),
        (np.empty(0), np.empty(0), "no samples"),
    ],
)
def test_degenerate_probe_is_rejected_with_a_reason(depths, forces, reason):
    fit = fit_stiffness(depths, forces)
    assert not fit.valid
    assert reason in fit.reason
    assert np.isnan(fit.slope_N_per_m)


def test_probe_fit_projects_force_vectors_on_the_normal():
    n = np.array([0.0, 0.6, 0.8])
    contact = np.array([0.01, 0.02, 0.0])
    points = contact - DEPTHS[:, None] * n
    tangential = np.array([0.0, 0.8, -0.6]) * 0.3  # friction-like, ignored
    forces = (300 * DEPTHS)[:, None] * n + tangential
    fit = fit_probe_stiffness(points, forces, contact, n)
    assert fit.slope_N_per_m == pytest.approx(300, rel=1e-9)
    assert not fit_probe_stiffness(points, forces, [np.nan] * 3, n).valid
