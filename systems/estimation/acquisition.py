"""Acquisition functions and probing strategies that pick the next probe."""

import hashlib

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

    def propose(self, mean, std, candidates, y_observed, n_placed, rng):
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

    def propose(self, mean, std, candidates, y_observed, n_placed, rng):
        if self.is_exploration(n_placed):
            return _random_uncertain(std, self.explore_fraction, rng)
        best_f = np.max(y_observed) if len(y_observed) else np.max(mean)
        score = log_expected_improvement(mean, std, best_f)
        if not np.isfinite(score).any():
            return int(np.argmax(std))
        return int(np.argmax(score))


class UpperConfidenceBound(ProbingStrategy):
    """Maximize mu + sqrt(beta) sigma."""

    name = "ucb"

    def __init__(self, beta=4.0):
        self.beta = beta

    def propose(self, mean, std, candidates, y_observed, n_placed, rng):
        return int(np.argmax(upper_confidence_bound(mean, std, self.beta)))


class MaximumVariance(ProbingStrategy):
    """Pure exploration: the most uncertain candidate."""

    name = "maxvar"

    def propose(self, mean, std, candidates, y_observed, n_placed, rng):
        return int(np.argmax(std))


class UniformRandom(ProbingStrategy):
    """A candidate drawn uniformly at random (the paper's uniform sampling)."""

    name = "uniform"

    def propose(self, mean, std, candidates, y_observed, n_placed, rng):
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

    def propose(self, mean, std, candidates, y_observed, n_placed, rng):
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
