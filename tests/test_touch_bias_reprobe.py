"""The re-probe study's arithmetic: the systematic part of the touches'
error, its deciles, and what it alone does to a fit."""

import numpy as np
import pytest

from analysis.touch_bias_reprobe import decile_means, pose_shift, systematic_part
from systems.estimation.pose import transform_points
from systems.estimation.synthetic import PAPER_X_CR, roi_over_apex, simulate_probes


def test_the_systematic_part_is_the_mean_over_the_draws_that_all_found_a_probe():
    draws = [{1: 0.1, 2: 0.3, 3: 9.0}, {1: 0.3, 2: 0.1}, {1: 0.2, 2: 0.2, 4: 5.0}]
    ids, mean, std = systematic_part(draws)
    assert ids == [1, 2]
    np.testing.assert_allclose(mean, [0.2, 0.2])
    np.testing.assert_allclose(std, [0.1, 0.1])
    assert np.isnan(systematic_part(draws[:1])[2]).all()
    with pytest.raises(ValueError, match="at least one draw"):
        systematic_part([])


def test_decile_means_follow_a_straight_line_where_the_values_do():
    z = np.linspace(-1.0, 3.0, 100)
    rows = decile_means(z, -0.3 * z + 0.1)
    assert len(rows) == 10 and sum(n for _, _, n in rows) == 100
    for zm, vm, _ in rows:
        assert vm == pytest.approx(-0.3 * zm + 0.1)


def test_a_systematic_error_linear_in_log_stiffness_moves_the_fit_only_without_the_bias_term(
    phantom,
):
    """Touches over a stiff patch reading 0.5 mm deep, as the bias model has
    it: with the term, a fit from the truth stays there; without it, it moves."""
    from conftest import paper_targets

    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.018), 60, 0)
    records = [r for r in simulate_probes(phantom, PAPER_X_CR, targets, 500.0) if r.status == "ok"]
    A = np.array([r.contact_point for r in records])
    C = transform_points(PAPER_X_CR, A)
    z = np.where(np.linalg.norm(C[:, :2] - [0.006, 0.004], axis=1) < 0.007, np.log(6.0), 0.0)
    assert 5 <= np.count_nonzero(z) <= len(z) - 20
    plain, with_bias = pose_shift(phantom, PAPER_X_CR, A, -0.5e-3 / np.log(6.0) * z, z)
    assert plain > 0.05
    assert with_bias < 0.01


def test_the_drop_summary_counts_what_it_says():
    from analysis.touch_bias_drop import summary

    runs = [(0.5, 0.5, True, 0.8), (1.2, 0.4, True, 1.0), (2.0, 1.0, False, 3.0)]
    s = summary(runs)
    assert s["runs"] == 3 and s["median_mm"] == 1.2 and s["max_mm"] == 2.0
    assert s["ratio_median"] == 2.0
    assert s["trusted"] == 2 and s["trusted_above"] == 1
    assert s["covered"] == 2


def test_gaussian_touches_fall_anywhere_in_their_own_gaussian_tail(phantom):
    """The bound diagnosis's null: when the touches' errors are white and
    Gaussian, the share of Gaussian draws at or above the bare fit's error
    is spread over (0, 1), not stuck near 0 as the prober's were."""
    from conftest import paper_targets

    from analysis.bound_diagnosis import gaussian_tail

    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.018), 60, 0)
    shares = []
    for trial in range(12):
        rng = np.random.default_rng(trial)
        records = simulate_probes(
            phantom, PAPER_X_CR, targets, 500.0, position_noise=0.3e-3, rng=rng
        )
        records = [r for r in records if r.status == "ok"]
        A = np.array([r.contact_point for r in records])
        points = np.vstack([r.positions for r in records])
        error, sigma, p90, share = gaussian_tail(
            phantom, PAPER_X_CR, A, np.zeros(len(A)), points, 16, rng
        )
        assert 0.2e-3 < sigma < 0.4e-3  # the 0.3 mm along the normal, estimated
        assert p90 > 0
        shares.append(share)
    assert 0.25 < np.mean(shares) < 0.75, shares
    assert sum(s <= 0.05 for s in shares) <= 3, shares
