"""Acquisition functions and probing strategies that pick the next probe."""

import hashlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.special import erfcx, log_ndtr, ndtr

_LOG_SQRT_2PI = 0.5 * np.log(2 * np.pi)


def _improvement_z(mean, std, best_f, maximize):
    mean = np.asarray(mean, dtype=float)
    std = np.asarray(std, dtype=float)
    u = mean - best_f if maximize else best_f - mean
    positive = std > 0
    z = np.where(positive, u / np.where(positive, std, 1.0), 0.0)
    return u, std, z, positive


def expected_improvement(mean, std, best_f, maximize=True):
    """Expected improvement over the incumbent, Ayvali et al. eqs. (4)-(5).

    EI = (mu - Y+) Phi(Z) + sigma phi(Z), Z = (mu - Y+) / sigma, and EI = 0
    where sigma = 0 (Jones et al. 1998). Computed as exp(log EI) so that it
    is never negative and does not lose precision where it underflows.

    Parameters
    ----------
    mean, std : array-like of shape (n,)
        Posterior mean and standard deviation.
    best_f : float
        The incumbent Y+: the best observed value.
    maximize : bool, default=True
        Improvement is above ``best_f`` (stiff features are maxima).

    Returns
    -------
    ei : ndarray of shape (n,), >= 0
    """
    return np.exp(log_expected_improvement(mean, std, best_f, maximize))


def log_expected_improvement(mean, std, best_f, maximize=True):
    """log EI, stable where EI underflows; -inf where sigma = 0.

    Uses EI = sigma h(z), h(z) = phi(z) + z Phi(z). For z < -6 the direct
    sum cancels; there h(z) = phi(z) (1 - |z| M(|z|)) with Mills' ratio
    M(x) = sqrt(pi / 2) erfcx(x / sqrt(2)), and for z < -1e3 the asymptotic
    h(z) = phi(z) / z^2 (1 - 3 / z^2 + 15 / z^4) (as BoTorch's ``log_ei``
    does with its own expansion).
    """
    u, std, z, positive = _improvement_z(mean, std, best_f, maximize)
    log_h = np.full(z.shape, -np.inf)
    log_phi = -0.5 * z**2 - _LOG_SQRT_2PI
    direct = positive & (z > -6.0)
    zd = z[direct]
    log_h[direct] = np.log(np.exp(log_phi[direct]) + zd * ndtr(zd))
    mills = positive & (z <= -6.0) & (z > -1e3)
    x = -z[mills]
    log_h[mills] = log_phi[mills] + np.log1p(-x * np.sqrt(np.pi / 2) * erfcx(x / np.sqrt(2)))
    tail = positive & (z <= -1e3)
    zi2 = 1.0 / z[tail] ** 2
    log_h[tail] = log_phi[tail] + np.log(zi2) + np.log1p(-3.0 * zi2 + 15.0 * zi2**2)
    out = np.full(z.shape, -np.inf)
    out[positive] = np.log(std[positive]) + log_h[positive]
    return out


def probability_of_improvement_log(mean, std, best_f, maximize=True):
    """log Phi(Z), for completeness and for diagnostics."""
    _, _, z, positive = _improvement_z(mean, std, best_f, maximize)
    return np.where(positive, log_ndtr(z), -np.inf)


def upper_confidence_bound(mean, std, beta=2.0, maximize=True):
    """UCB = mu + sqrt(beta) sigma (Srinivas et al. 2010); LCB if not maximize."""
    mean = np.asarray(mean, dtype=float)
    std = np.asarray(std, dtype=float)
    return mean + np.sqrt(beta) * std if maximize else -(mean - np.sqrt(beta) * std)


@dataclass(frozen=True)
class ProposalContext:
    """What a strategy may know beyond the posterior at its candidates.

    Attributes:
        observed_mean: (n_observed,) the GP's posterior mean at the probes
            observed so far, N/m (the incumbent of noise-aware EI).
        grid_mean: (n_grid,) the posterior mean on the whole candidate grid,
            tried points included, N/m (the tissue's baseline for a level
            set).
        pose_gain: A function of (k, 2) candidate positions (m) giving what
            a probe there would add to the registration, (k,) >= 0 (the loop
            gives ``information.probe_information_gain``: the fraction of
            the predicted mean-square error it removes); None before there
            is a registration to predict it from.
        to_latent, from_latent: Stiffness (N/m) to the values the posterior
            is in, and back (``StiffnessGP.to_latent``: the log for a GP on
            log stiffness); None: the posterior is in N/m. The means above
            and the posterior a strategy is given are in those values.
    """

    observed_mean: np.ndarray | None = None
    grid_mean: np.ndarray | None = None
    pose_gain: Callable[[np.ndarray], np.ndarray] | None = None
    to_latent: Callable[[np.ndarray], np.ndarray] | None = None
    from_latent: Callable[[np.ndarray], np.ndarray] | None = None


class ProbingStrategy:
    """Picks the next probe among candidates from the GP posterior.

    A strategy is stateless: everything it needs (the posterior, how many
    probes the strategy has placed, a random generator) is passed in, so the
    estimator system can keep it in a Drake Context and replay it.

    Subclasses implement ``propose``; ``name`` is how the command line and
    the logs refer to it.
    """

    name = ""
    # True for a plan fixed in advance (a raster): it sees every candidate.
    fixed_plan = False

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        """Index of the next probe in ``candidates``.

        Parameters
        ----------
        mean, std : ndarray of shape (n_candidates,)
            GP posterior at the candidates.
        candidates : ndarray of shape (n_candidates, 2)
            Candidate positions, m.
        y_observed : ndarray of shape (n_observed,)
            Stiffness observed so far (the incumbent is its maximum).
        n_placed : int
            Probes this strategy has placed so far (after the initial design).
        rng : numpy.random.Generator
        context : ProposalContext, optional
            What else the planner knows (strategies that need it say so).

        Returns
        -------
        index : int
        """
        raise NotImplementedError


class ExpectedImprovement(ProbingStrategy):
    """EI with the paper's pure-exploration probe every few samples.

    Ayvali et al.: "we do pure exploration after every 5 samples and select a
    random point that has 90% uncertainty". Our reading: after each run of
    ``explore_every`` EI probes, the next probe is drawn uniformly at random
    among the candidates whose posterior std is at least
    ``explore_fraction`` (0.9) of the current maximum std. So with the
    defaults, probes 6, 12, 18, ... after the initial design are explorations.
    ``explore_every=0`` disables exploration.
    """

    name = "ei"

    def __init__(self, explore_every=5, explore_fraction=0.9):
        self.explore_every = explore_every
        self.explore_fraction = explore_fraction

    def is_exploration(self, n_placed):
        k = self.explore_every
        return k > 0 and (n_placed + 1) % (k + 1) == 0

    def incumbent(self, mean, y_observed, context):
        """The value to improve on: the largest stiffness observed (the paper's Y+)."""
        return np.max(y_observed) if len(y_observed) else np.max(mean)

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        if self.is_exploration(n_placed):
            return _random_uncertain(std, self.explore_fraction, rng)
        best_f = self.incumbent(mean, y_observed, context)
        score = log_expected_improvement(mean, std, best_f)
        if not np.isfinite(score).any():
            return int(np.argmax(std))
        return int(np.argmax(score))


class PlugInExpectedImprovement(ExpectedImprovement):
    """EI whose incumbent is the best posterior mean at the probes observed.

    The paper's incumbent Y+ is the largest stiffness observed. Under
    measurement noise that is the luckiest draw, not the stiffest tissue:
    a single high reading sets a bar the posterior cannot reach anywhere
    else, and EI then chases the outlier's neighbourhood. The plug-in
    incumbent max_i mu(x_i) over the observed x_i (Picheny, Wagner &
    Ginsbourger 2013, "A benchmark of kriging-based infill criteria for
    noisy optimization", their "plug-in" EI; Vazquez et al. 2008) is what
    the GP believes the best probed spot to be, so it moves with the
    evidence rather than with one reading. Exploration every
    ``explore_every`` probes as the paper's EI.

    Needs ``context.observed_mean``; without it, falls back to the paper's
    incumbent.
    """

    name = "ei_plugin"

    def incumbent(self, mean, y_observed, context):
        observed = None if context is None else context.observed_mean
        if observed is not None and len(observed):
            return float(np.max(observed))
        return super().incumbent(mean, y_observed, context)


class LevelSetEstimation(ProbingStrategy):
    """Level-set estimation: probe where it is least sure which side of the threshold it is.

    The stiff region is the super-level set {x : f(x) > h} of the stiffness
    field. Following Gotovos, Casati, Hitz & Krause (IJCAI 2013, "Active
    learning for level set estimation", LSE), each candidate's confidence
    interval [mu - sqrt(beta) sigma, mu + sqrt(beta) sigma] classifies it as
    stiff (lower end above h - eps), not stiff (upper end at most h + eps) or
    unclassified, and the next probe is the unclassified candidate of
    largest ambiguity min(upper - h, h - lower) = sqrt(beta) sigma - |mu - h|,
    which is Bryan et al.'s straddle score (NIPS 2005) for sqrt(beta) = 1.96.
    When every candidate is classified, the most ambiguous of all.

    One simplification against Gotovos et al.: the confidence region is the
    current posterior's interval, not its intersection over past steps
    (the strategy is stateless; see ``ProbingStrategy``).

    The threshold is stated as a user thinks of it: ``contrast`` times the
    tissue's baseline, the median of the posterior mean over the whole
    candidate grid (the ground truth's stiff region is defined the same
    way, ``metrics.stiff_threshold``), or a stiffness in N/m.

    Args:
        contrast: h as a multiple of the baseline (default 2: a feature at
            least twice as stiff as its surroundings).
        threshold_N_per_m: h in N/m; overrides ``contrast``.
        beta: Confidence parameter, sqrt(beta) standard deviations. 1.5
            (sqrt(beta) = 1.22), chosen by ``analysis.lse_tuning`` on
            synthetic recorded-like sets with small stiff blobs, away from
            the sets the strategy statistics report on
            (``analysis/strategies/lse_tuning.md``: on a held-out draw of
            such sets 3.9 [1.4, 6.5] probes fewer to a stiff-region IoU of
            0.8 than Gotovos et al.'s sqrt(beta) = 3, beta = 9, which
            spends probes on unprobed soft tissue).
        accuracy: eps as a fraction of h (the classification's tolerance).
    """

    name = "lse"

    def __init__(self, contrast=2.0, threshold_N_per_m=None, beta=1.5, accuracy=0.05):
        if threshold_N_per_m is None and not contrast > 0:
            raise ValueError(f"contrast {contrast} must be positive")
        if threshold_N_per_m is not None and not threshold_N_per_m > 0:
            raise ValueError(f"threshold {threshold_N_per_m} N/m must be positive")
        if not beta > 0 or not accuracy >= 0:
            raise ValueError(f"beta ({beta}) must be positive and accuracy ({accuracy}) >= 0")
        self.contrast = contrast
        self.threshold_N_per_m = threshold_N_per_m
        self.beta = beta
        self.accuracy = accuracy

    def threshold(self, mean, context=None):
        """h, N/m: the stated stiffness, or ``contrast`` times the map's median."""
        if self.threshold_N_per_m is not None:
            return float(self.threshold_N_per_m)
        grid = None if context is None else context.grid_mean
        median = np.median(mean if grid is None else grid)
        # The median of the latent values is that of the stiffness (a
        # monotone map): the baseline in N/m either way.
        if context is not None and context.from_latent is not None:
            median = context.from_latent(median)
        return float(self.contrast * median)

    def latent_threshold(self, mean, context=None):
        """(h, eps) in the posterior's values: the threshold and the tolerance
        ``accuracy`` h mapped through ``context.to_latent`` (in N/m: h and
        accuracy h; for a log GP: log h and log(1 + accuracy))."""
        h = self.threshold(mean, context)
        if context is None or context.to_latent is None:
            return h, self.accuracy * abs(h)
        h_latent = float(context.to_latent(h))
        return h_latent, float(context.to_latent(h * (1 + self.accuracy))) - h_latent

    def classify(self, mean, std, h, eps=None):
        """+1 stiff, -1 not stiff, 0 unclassified, per candidate (eps:
        the tolerance, default ``accuracy`` |h|)."""
        half = np.sqrt(self.beta) * np.asarray(std, dtype=float)
        mean = np.asarray(mean, dtype=float)
        eps = self.accuracy * abs(h) if eps is None else eps
        label = np.zeros(mean.shape, dtype=int)
        label[mean - half + eps > h] = 1
        label[mean + half - eps <= h] = -1
        return label

    def ambiguity(self, mean, std, h):
        """min(upper - h, h - lower) of each candidate's interval."""
        return np.sqrt(self.beta) * np.asarray(std, dtype=float) - np.abs(
            np.asarray(mean, dtype=float) - h
        )

    def score(self, mean, std, context=None):
        """The ambiguity, with classified candidates below every unclassified one."""
        h, eps = self.latent_threshold(mean, context)
        a = self.ambiguity(mean, std, h)
        unclassified = self.classify(mean, std, h, eps) == 0
        if unclassified.any():
            a = np.where(unclassified, a, -np.inf)
        return a

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        return int(np.argmax(self.score(mean, std, context)))


class JointStrategy(ProbingStrategy):
    """Probes shared between the map and the registration, at a stated ratio.

    A fraction ``pose_fraction`` of the strategy's probes go to the
    registration, spread evenly (0.25: every fourth); the rest to the map
    (``map_strategy``, level-set estimation by default). A registration
    probe goes where a touch would lower the predicted registration error
    the most: the fraction of the mean-square error over the touches so far
    that a touch at the candidate's predicted point and normal on the
    registered CAD model removes (``information.PoseInformation.
    rms_reduction``, I-optimal design). Before there is a registration
    (``context.pose_gain`` None) every probe is the map's.

    The share is the trade-off, stated in probes. What each share costs the
    map and buys the registration, on synthetic probing of the phantom at
    the paper's noise: ``python -m analysis.joint_tradeoff``
    (``analysis/strategies/joint_tradeoff.md``); in the simulated sessions:
    the strategy sweep (``analysis/sweeps/strategies.yaml``).

    Args:
        map_strategy: The map's strategy (default ``LevelSetEstimation()``).
        pose_fraction: The share of the probes for the registration, in [0, 1]
            (0.25: in ``analysis.joint_tradeoff`` a quarter lowered the
            registration error as much as half did, at less cost to the map;
            in an earlier strategy sweep, before lse ran on log stiffness,
            half cost the multimodal scenario's map 0.11 of IoU at 60
            probes against the level set's).
        max_pose_candidates: The pose's gain, smooth over the organ, is
            evaluated on at most this many candidates (every k-th of the
            pool; each is a ray cast on the CAD model).
    """

    name = "joint"

    def __init__(self, map_strategy=None, pose_fraction=0.25, max_pose_candidates=1000):
        if not 0 <= pose_fraction <= 1:
            raise ValueError(f"pose_fraction {pose_fraction} must be in [0, 1]")
        if max_pose_candidates < 1:
            raise ValueError(f"max_pose_candidates {max_pose_candidates} must be at least 1")
        self.map_strategy = map_strategy if map_strategy is not None else LevelSetEstimation()
        self.pose_fraction = float(pose_fraction)
        self.max_pose_candidates = int(max_pose_candidates)

    def is_pose_probe(self, n_placed):
        """Whether the strategy's probe number ``n_placed`` (from 0) is the pose's."""
        f = self.pose_fraction
        return np.floor((n_placed + 1) * f + 1e-9) > np.floor(n_placed * f + 1e-9)

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        if context is not None and context.pose_gain is not None and self.is_pose_probe(n_placed):
            candidates = np.asarray(candidates)
            step = -(-len(candidates) // self.max_pose_candidates)  # ceil
            subset = np.arange(0, len(candidates), step)
            gain = np.asarray(context.pose_gain(candidates[subset]), dtype=float)
            if np.any(gain > 0):
                return int(subset[np.argmax(np.where(np.isfinite(gain), gain, -np.inf))])
        return self.map_strategy.propose(
            mean, std, candidates, y_observed, n_placed, rng, context=context
        )


class UpperConfidenceBound(ProbingStrategy):
    """Maximize mu + sqrt(beta) sigma."""

    name = "ucb"

    def __init__(self, beta=4.0):
        self.beta = beta

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        return int(np.argmax(upper_confidence_bound(mean, std, self.beta)))


class MaximumVariance(ProbingStrategy):
    """Pure exploration: the most uncertain candidate."""

    name = "maxvar"

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        return int(np.argmax(std))


class UniformRandom(ProbingStrategy):
    """A candidate drawn uniformly at random (the paper's uniform sampling)."""

    name = "uniform"

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        return int(rng.integers(len(candidates)))


class RasterGrid(ProbingStrategy):
    """The exhaustive baseline: a regular lattice visited in boustrophedon order.

    The lattice spacing is chosen so that about ``budget`` lattice points fall
    among the candidates; each lattice point snaps to its nearest candidate.
    Past the end of the lattice it falls back to maximum variance.
    """

    name = "grid"
    fixed_plan = True

    def __init__(self, budget=100):
        self.budget = budget
        self._cache = (None, None)

    def raster(self, candidates):
        """Indices of the candidates visited, in order (cached per grid)."""
        c = np.asarray(candidates, dtype=float)
        key = (c.shape, hashlib.sha1(np.ascontiguousarray(c).tobytes()).hexdigest())
        if self._cache[0] != key:
            self._cache = (key, self._raster(c))
        return self._cache[1]

    def _raster(self, c):
        lo, hi = c.min(axis=0), c.max(axis=0)
        # The candidates are a regular grid: the region's area is their count
        # times the grid's cell area.
        cell = [_grid_step(c[:, j]) for j in range(2)]
        spacing = np.sqrt(len(c) * cell[0] * cell[1] / max(self.budget, 1))
        order = []
        rows = np.arange(lo[1] + spacing / 2, hi[1], spacing)
        cols = np.arange(lo[0] + spacing / 2, hi[0], spacing)
        tol = 0.5 * spacing
        for r, y in enumerate(rows):
            xs = cols if r % 2 == 0 else cols[::-1]
            for x in xs:
                d = np.hypot(c[:, 0] - x, c[:, 1] - y)
                i = int(np.argmin(d))
                if d[i] <= tol and i not in order:
                    order.append(i)
        return order

    def propose(self, mean, std, candidates, y_observed, n_placed, rng, context=None):
        order = self.raster(candidates)
        if n_placed < len(order):
            return order[n_placed]
        return int(np.argmax(std))


def _grid_step(values):
    steps = np.diff(np.unique(np.round(values, 12)))
    return steps.min() if steps.size else 1.0


def _random_uncertain(std, fraction, rng):
    std = np.asarray(std, dtype=float)
    pool = np.flatnonzero(std >= fraction * std.max())
    return int(rng.choice(pool))


STRATEGIES = {
    cls.name: cls
    for cls in (
        ExpectedImprovement,
        PlugInExpectedImprovement,
        LevelSetEstimation,
        JointStrategy,
        UpperConfidenceBound,
        MaximumVariance,
        UniformRandom,
        RasterGrid,
    )
}


def make_strategy(name, **kwargs):
    """The strategy named ``name`` (one of ``STRATEGIES``)."""
    try:
        cls = STRATEGIES[name]
    except KeyError:
        raise ValueError(
            f"unknown strategy {name!r}: choose one of {sorted(STRATEGIES)}"
        ) from None
    return cls(**kwargs)
