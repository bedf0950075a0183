import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import ndtr
from scipy.stats import norm

from systems.estimation.acquisition import (
    STRATEGIES,
    ExpectedImprovement,
    JointStrategy,
    LevelSetEstimation,
    MaximumVariance,
    PlugInExpectedImprovement,
    ProposalContext,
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


def _two_features(X):
    """An analytic field: 100 N/m tissue with a 500 and a 400 N/m disc."""
    d1 = np.hypot(X[:, 0] - 0.012, X[:, 1] - 0.010)
    d2 = np.hypot(X[:, 0] - 0.030, X[:, 1] - 0.020)
    return (
        100 + 400 / (1 + np.exp((d1 - 0.005) / 0.0007)) + 300 / (1 + np.exp((d2 - 0.004) / 0.0007))
    )


def test_level_set_classification_rule():
    lse = LevelSetEstimation(contrast=2.0, beta=9.0, accuracy=0.05)
    mean = np.array([300.0, 100.0, 210.0, 195.0, 150.0])
    std = np.array([10.0, 10.0, 10.0, 1.0, 30.0])
    h = 200.0
    # 300 - 30 + 10 > 200: stiff; 100 + 30 - 10 <= 200: not; 210 +- 30 straddles;
    # 195 +- 3 is within eps = 10 of h on the low side; 150 + 90 - 10 > 200: open.
    assert lse.classify(mean, std, h).tolist() == [1, -1, 0, -1, 0]
    a = lse.ambiguity(mean, std, h)
    assert a[2] == pytest.approx(30 - 10) and a[4] == pytest.approx(90 - 50)
    # The threshold is twice the baseline: the median of the whole grid's mean.
    grid = np.r_[np.full(80, 100.0), np.full(20, 600.0)]
    assert lse.threshold(mean, ProposalContext(grid_mean=grid)) == pytest.approx(200.0)
    assert LevelSetEstimation(threshold_N_per_m=350.0).threshold(mean) == 350.0
    # The next probe is the most ambiguous unclassified candidate.
    assert (
        lse.propose(mean, std, np.zeros((5, 2)), mean, 0, None, ProposalContext(grid_mean=grid))
        == 4
    )
    with pytest.raises(ValueError, match="contrast"):
        LevelSetEstimation(contrast=0)


@pytest.mark.parametrize("output", ["stiffness", "log"])
@pytest.mark.parametrize("seed", range(3))
def test_level_set_finds_an_analytic_stiff_region(seed, output):
    from systems.estimation.gp import StiffnessGP
    from systems.estimation.metrics import map_metrics
    from systems.estimation.planner import ProbePlanner

    roi = RegionOfInterest.rectangle(0, 0.04, 0, 0.03)
    gp = StiffnessGP(output=output)
    planner = ProbePlanner(roi, strategy="lse", gp=gp, grid_n=60, seed=seed)
    truth = _two_features(planner.candidates)
    rng = np.random.default_rng(seed)
    iou = []
    for k in range(19 + 40):
        xy = planner.next_target()
        planner.observe(xy, _two_features(xy[None])[0] * (1 + 0.05 * rng.normal()))
        planner.mark_tried(xy, 1e-3)
        if k >= 19:
            iou.append(map_metrics(planner.gp.predict_grid(), truth).iou)
    # Measured on seeds 0-4 (on stiffness): IoU 0.8 after 22-28 strategy
    # probes (EI 29-47).
    assert max(iou) >= 0.8


def test_level_set_on_a_log_gp_states_its_threshold_in_n_per_m():
    """The same candidates in N/m and on a log scale: the threshold is twice
    the baseline either way, and each is classified alike (eps: 5 % of h)."""
    lse = LevelSetEstimation(contrast=2.0, beta=9.0, accuracy=0.05)
    grid = np.r_[np.full(80, 100.0), np.full(20, 600.0)]
    log = ProposalContext(grid_mean=np.log(grid), to_latent=np.log, from_latent=np.exp)
    assert lse.threshold(np.log(grid), log) == pytest.approx(200.0)
    h, eps = lse.latent_threshold(np.log(grid), log)
    assert h == pytest.approx(np.log(200.0)) and eps == pytest.approx(np.log(1.05))
    # Intervals of +-3 sigma on the log scale: 600 N/m at sigma 0.1 is stiff,
    # 100 N/m not, 200 N/m (the threshold) open.
    mean, std = np.log([600.0, 100.0, 200.0]), np.array([0.1, 0.1, 0.1])
    assert lse.classify(mean, std, h, eps).tolist() == [1, -1, 0]
    assert lse.propose(mean, std, np.zeros((3, 2)), mean, 0, None, log) == 2


def test_plug_in_ei_does_not_chase_an_outlier():
    # One noisy reading far above the posterior mean sets the paper's
    # incumbent out of reach: its EI is then highest wherever the std is,
    # not where the mean is high. The plug-in incumbent is the best mean.
    mean = np.array([300.0, 290.0, 100.0])
    std = np.array([5.0, 5.0, 40.0])
    y_observed = np.array([100.0, 600.0])  # 600: an outlier the GP smooths to 300
    context = ProposalContext(observed_mean=np.array([100.0, 300.0]))
    paper = ExpectedImprovement(explore_every=0)
    plugin = PlugInExpectedImprovement(explore_every=0)
    assert paper.incumbent(mean, y_observed, context) == 600.0
    assert plugin.incumbent(mean, y_observed, context) == 300.0
    assert paper.propose(mean, std, np.zeros((3, 2)), y_observed, 0, None, context) == 2
    assert plugin.propose(mean, std, np.zeros((3, 2)), y_observed, 0, None, context) == 0
    # Without the posterior at the observations it is the paper's EI.
    assert plugin.incumbent(mean, y_observed, None) == 600.0


def test_joint_strategy_gives_the_pose_its_share_of_the_probes():
    mean = np.full(6, 200.0)
    std = np.array([10.0, 9.9, 9.8, 5.0, 1.0, 1.0])  # the map's choice: 0
    candidates = np.arange(12.0).reshape(6, 2)
    gain = np.array([0.0, 0.0, 0.1, 0.3, 0.2, 0.0])  # the pose's: 3
    context = ProposalContext(
        grid_mean=np.full(100, 100.0), pose_gain=lambda xy: gain[xy[:, 0].astype(int) // 2]
    )
    lse = LevelSetEstimation(threshold_N_per_m=200.0)
    half = JointStrategy(lse, pose_fraction=0.5)
    picks = [half.propose(mean, std, candidates, mean, n, None, context) for n in range(6)]
    assert picks == [0, 3, 0, 3, 0, 3]
    third = JointStrategy(lse, pose_fraction=1 / 3)
    assert sum(third.is_pose_probe(n) for n in range(30)) == 10
    assert not any(JointStrategy(lse, pose_fraction=0).is_pose_probe(n) for n in range(30))
    # No registration yet: every probe is the map's.
    assert half.propose(mean, std, candidates, mean, 1, None, ProposalContext()) == 0
    with pytest.raises(ValueError, match="pose_fraction"):
        JointStrategy(pose_fraction=1.5)
