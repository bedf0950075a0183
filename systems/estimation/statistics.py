"""Means with Student-t confidence intervals, for tables and curve bands, and
the split-conformal quantile a calibration of a bound takes."""

import numpy as np

# scipy.stats is imported where a Student t is needed, not here: the
# registration takes its order statistic from this module, and the import
# (about 0.6 s) would come with every registration's start-up.


def mean_interval(values, confidence=0.95):
    """(mean, low, high): the mean of the finite values and its Student-t interval.

    One value, or values all equal, give an interval of zero width (the
    result is exact, not a sample); no finite value gives NaNs.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (np.nan, np.nan, np.nan)
    m = float(v.mean())
    if v.size < 2 or np.all(v == v[0]):
        return (m, m, m)
    from scipy import stats

    half = stats.t.ppf(0.5 + confidence / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size)
    return (m, m - half, m + half)


def curve_band(curves, confidence=0.95):
    """(mean, half-width) per column of (runs, points) curves, NaN-aware."""
    from scipy import stats

    curves = np.asarray(curves, dtype=float)
    n = np.sum(np.isfinite(curves), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.nanmean(curves, axis=0)
        sd = np.nanstd(curves, axis=0, ddof=1) if curves.shape[0] > 1 else np.zeros_like(m)
        t = stats.t.ppf(0.5 + confidence / 2, np.maximum(n - 1, 1))
        half = np.where(n > 1, t * sd / np.sqrt(np.maximum(n, 1)), 0.0)
    return m, np.nan_to_num(half)


def order_statistic_rank(n, q):
    """ceil((n + 1) q): the rank (from 1) of the smallest of n exchangeable
    draws that lies above a new one with probability at least q (the n
    draws cut the line into n + 1 parts of equal chance). Above n when n is
    too few for q."""
    return int(np.ceil(q * (n + 1)))


def conformal_quantile(scores, q):
    """The split-conformal q quantile of n calibration scores: their
    ceil((n + 1) q)-th smallest.

    If a new score is exchangeable with the n (drawn the same way), it is at
    most this with probability at least q, and less than q + 1 / (n + 1)
    for scores without ties (Vovk, Gammerman and Shafer 2005; Angelopoulos
    and Bates 2023, sec. 1 and appendix D). Infinite when n is too few for
    q (fewer than q / (1 - q)): no finite order statistic holds it.

    Raises:
        ValueError: q outside (0, 1), or a score that is not finite.
    """
    if not 0 < q < 1:
        raise ValueError(f"conformal_quantile: q = {q} must be within (0, 1)")
    x = np.sort(np.asarray(scores, dtype=float).reshape(-1))
    if not np.all(np.isfinite(x)):
        raise ValueError(
            "conformal_quantile: every score must be finite (a failed run has none: leave it out)"
        )
    k = order_statistic_rank(x.size, q)
    return float(x[k - 1]) if k <= x.size else float("inf")


def format_interval(m, lo, hi, digits):
    """ "m [lo, hi]" to ``digits`` decimals; "m" alone for a zero-width interval."""
    if not np.isfinite(m):
        return "n/a"
    text = f"{m:.{digits}f}"
    return text if lo == hi else f"{text} [{lo:.{digits}f}, {hi:.{digits}f}]"
