import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import ndtr
from scipy.stats import norm

from systems.estimation.acquisition import (
    STRATEGIES,
    ExpectedImprovement,
    MaximumVariance,
    RasterGrid,
    expected_improvement,
    log_expected_improvement,
    make_strategy,
)
from systems.estimation.domain import RegionOfInterest


def test_ei_is_never_negative_and_zero_without_uncertainty():
    rng = np.random.default_rng(0)
    mean = rng.normal(0, 10, 10000)
    std = np.abs(rng.normal(0, 1, 10000)) * rng.integers(0, 2, 10000)
    ei = expected_improvement(mean, std, best_f=3.0)
    assert np.all(ei >= 0)
    assert np.all(ei[std == 0] == 0)


@pytest.mark.parametrize("mu, sigma, best", [(0.0, 1.0, 0.0), (1.0, 0.5, 2.0), (5, 2, 1)])
def test_ei_matches_the_paper_formula_and_monte_carlo(mu, sigma, best):
    z = (mu - best) / sigma
    closed = (mu - best) * norm.cdf(z) + sigma * norm.pdf(z)  # eqs. (4)-(5)
    ei = expected_improvement([mu], [sigma], best)[0]
    assert ei == pytest.approx(closed, rel=1e-12)
    samples = np.random.default_rng(1).normal(mu, sigma, 2_000_000)
    mc = np.maximum(samples - best, 0).mean()
    assert ei == pytest.approx(mc, rel=5e-3)


@pytest.mark.parametrize("z", [-1.0, -5.9, -6.0, -6.1, -10.0, -20.0, -30.0])
def test_log_ei_is_accurate_where_ei_underflows(z):
    # h(z) = int_{-inf}^{z} Phi(t) dt, integrated without cancellation.
    h, _ = quad(lambda s: ndtr(z - s), 0, np.inf, epsabs=0, epsrel=1e-11, limit=200)
    log_ei = log_expected_improvement([z], [1.0], 0.0)[0]
    assert np.isfinite(log_ei)
    assert log_ei == pytest.approx(np.log(h), rel=1e-9)


def test_log_ei_is_finite_far_past_double_underflow():
    log_ei = log_expected_improvement([-100.0, -1e4], [1.0, 1.0], 0.0)
    assert np.all(np.isfinite(log_ei)) and np.all(log_ei < -5000)
    assert log_ei[1] == pytest.approx(
        -0.5e8 - 0.5 * np.log(2 * np.pi) - 2 * np.log(1e4), rel=1e-12
    )
    assert expected_improvement([-100.0], [1.0], 0.0)[0] == 0.0


def test_ei_prefers_high_mean_and_high_uncertainty():
    ei = expected_improvement([1.0, 2.0, 1.0], [1.0, 1.0, 2.0], best_f=2.0)
    assert ei[1] > ei[0] and ei[2] > ei[0]


def test_exploration_every_five_samples_picks_an_uncertain_point():
    strategy = ExpectedImprovement(explore_every=5, explore_fraction=0.9)
    assert [n for n in range(20) if strategy.is_exploration(n)] == [5, 11, 17]
    rng = np.random.default_rng(0)
    std = np.linspace(0, 1, 101)
    mean = np.zeros(101)
    picks = {
        strategy.propose(mean, std, np.zeros((101, 2)), np.array([0.0]), 5, rng)
        for _ in range(200)
    }
    assert min(std[list(picks)]) >= 0.9
    assert len(picks) > 5  # random among the pool, not always the maximum


@pytest.fixture
def candidates():
    return RegionOfInterest.rectangle(0, 0.04, 0, 0.03).grid(n=60)


@pytest.mark.parametrize("name", sorted(STRATEGIES))
def test_every_strategy_proposes_a_candidate(name, candidates):
    rng = np.random.default_rng(0)
    mean = rng.normal(300, 50, len(candidates))
    std = rng.uniform(1, 10, len(candidates))
    strategy = make_strategy(name)
    for n_placed in range(12):
        i = strategy.propose(mean, std, candidates, mean[:5], n_placed, rng)
        assert 0 <= i < len(candidates)


def test_max_variance_and_grid(candidates):
    std = np.zeros(len(candidates))
    std[17] = 1.0
    assert MaximumVariance().propose(None, std, candidates, [], 0, None) == 17
    order = RasterGrid(budget=100).raster(candidates)
    assert len(order) == len(set(order))
    assert 80 <= len(order) <= 120


def test_unknown_strategy_lists_the_valid_ones():
    with pytest.raises(ValueError, match="choose one of"):
        make_strategy("thompson")


def test_log_ei_is_continuous_where_its_formula_changes():
    for z in (-6.0, -1e3):
        below, above = log_expected_improvement([z - 1e-9, z + 1e-9], [1.0, 1.0], 0.0)
        assert below == pytest.approx(above, rel=1e-9)


@pytest.mark.parametrize("name", ["ei", "ucb", "maxvar", "uniform"])
def test_planner_chooses_among_available_candidates_only(name):
    from systems.estimation.planner import ProbePlanner

    roi = RegionOfInterest.rectangle(0, 0.03, 0, 0.02)
    planner = ProbePlanner(roi, strategy=name, grid_n=30, seed=1)
    for _ in range(len(planner.initial)):
        xy = planner.next_target()
        planner.observe(xy, 500.0 + 2e4 * xy[0])
    available = planner.candidates[:, 0] < 0.01  # the softest third only
    for _ in range(10):
        xy = planner.next_target(available=available)
        assert xy[0] < 0.01
        planner.observe(xy + 1e-5, 500.0 + 2e4 * xy[0])


def test_the_strategy_names_are_defined_once_and_match_the_strategies():
    from systems.estimation.acquisition import STRATEGIES
    from systems.estimation.constants import STRATEGY_NAMES

    assert tuple(sorted(STRATEGIES)) == STRATEGY_NAMES
