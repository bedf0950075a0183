"""Means with Student-t confidence intervals, for tables and curve bands."""

import numpy as np
from scipy import stats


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
    half = stats.t.ppf(0.5 + confidence / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size)
    return (m, m - half, m + half)


def curve_band(curves, confidence=0.95):
    """(mean, half-width) per column of (runs, points) curves, NaN-aware."""
    curves = np.asarray(curves, dtype=float)
    n = np.sum(np.isfinite(curves), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.nanmean(curves, axis=0)
        sd = np.nanstd(curves, axis=0, ddof=1) if curves.shape[0] > 1 else np.zeros_like(m)
        t = stats.t.ppf(0.5 + confidence / 2, np.maximum(n - 1, 1))
        half = np.where(n > 1, t * sd / np.sqrt(np.maximum(n, 1)), 0.0)
    return m, np.nan_to_num(half)


def format_interval(m, lo, hi, digits):
    """ "m [lo, hi]" to ``digits`` decimals; "m" alone for a zero-width interval."""
    if not np.isfinite(m):
        return "n/a"
    text = f"{m:.{digits}f}"
    return text if lo == hi else f"{text} [{lo:.{digits}f}, {hi:.{digits}f}]"
