"""Where a contact began, from a guarded approach's noisy force samples.

The paper's step 3 re-approaches along the normal "to the zero-force
contact". With a noiseless sensor the first force above a tiny threshold
marks it. Under noise the touch must stand out (4 sigma of a 3-sample mean:
0.23 N at the paper's 0.1 N), and by then a ball on soft tissue is about
0.9 mm in (measured on Example 2). Every depth counted from that touch is
short by as much, and the registration takes that for a pose error of
about 1 mm.

``touch_onset`` fits the whole approach instead: free space, where the force
is the sensor's offset, then the rise, f = f0 + a max(0, s - s0)^p, by least
squares over the onset s0 (f0 and a >= 0 in closed form for each s0). The
exponent is the contact law near the touch: 2 for Drake's hydroelastic ball
(its pressure is linear in depth, the contact area too), 1.5 for Hertz's
elastic sphere.

The law is not always the one configured. Over a stiff inclusion buried
under a soft layer, the force creeps up through the layer, within the noise,
and then rises steeply where the inclusion engages. A fit of the configured
law alone puts its onset at that knee: on the shared liver at the paper's
noise (a tumour 1 mm deep) the tumour's touches read about 0.9 mm deep, and
the registration follows them. So the onset is averaged over a family of
laws (``ALTERNATIVE_POWERS``, up to the steep p = 8 that mimics a knee), each
fitted as above and weighted by its likelihood, exp(-SSE_p / 2 s^2) with s^2
the best law's residual variance, times a prior that favours the configured
law (``prior_log_odds`` against each alternative): Bayesian model averaging
(Hoeting, Madigan, Raftery and Volinsky, Statistical Science 14(4), 1999).
Where the configured law fits, its weight dominates and the onset is its
own; where a steeper one fits much better, that one's onset counts.
Measured on the prober's approaches at 144 targets over the ROI, seed 60,
the paper's noise, against the true force's 0.5 mN point (the prior was
chosen on these, so they are in-sample): on the shared liver the tumour's
touches (1 N or more at 2 mm, 8 of them) read +0.30 mm deep on average
instead of +0.97, the others spread 0.18 mm instead of 0.28; on the
homogeneous 30 mm ellipsoid and the bean the spread stayed 0.11 mm. A
thinner layer (0.5 mm) gives the rise too little to tell, and its touches
stay about as deep as before (tests/test_touch.py).
"""

import numpy as np

# Candidate onsets per fit: a coarse grid over the samples' range, then a
# fine one about its best (then a parabola through the best three).
_COARSE = 100
_FINE = 41
# The laws the onset is averaged over besides the configured one: from a
# linear rise to the steep p = 8 of a soft layer over a stiff inclusion.
ALTERNATIVE_POWERS = (1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
# The configured law's prior log odds against each alternative.
DEFAULT_PRIOR_LOG_ODDS = 4.0


def touch_onset(
    advance,
    force,
    power=2.0,
    alternative_powers=ALTERNATIVE_POWERS,
    prior_log_odds=DEFAULT_PRIOR_LOG_ODDS,
):
    """The advance at which the contact force began to rise.

    Args:
        advance: (k,) how far the probe had advanced along the approach at
            each sample (increasing into the tissue), m.
        force: (k,) the measured force along the approach, N.
        power: Exponent of the force law expected near the touch, f ~
            depth^power.
        alternative_powers: The other laws' exponents the onset is averaged
            over (empty: the expected law alone).
        prior_log_odds: The expected law's prior log odds against each
            alternative (inf: the expected law alone).

    Returns:
        The onset advance s0, m (within the samples' range).

    Raises:
        ValueError: with fewer than 5 samples, mismatched lengths, a
            non-positive power or negative prior log odds.
    """
    s = np.asarray(advance, dtype=float).reshape(-1)
    f = np.asarray(force, dtype=float).reshape(-1)
    if s.shape != f.shape or s.size < 5:
        raise ValueError(
            f"touch_onset needs at least 5 samples of advance and force of one length; "
            f"got {s.size} and {f.size}"
        )
    powers = [float(power)] + [float(p) for p in alternative_powers if p != power]
    if not all(p > 0 for p in powers):
        raise ValueError(f"the force law's powers must be positive, not {powers}")
    if not prior_log_odds >= 0:
        raise ValueError(
            f"prior_log_odds is {prior_log_odds}: the expected law's log odds against each "
            "alternative must be 0 or more (inf: the expected law alone)"
        )
    if np.isinf(prior_log_odds):
        powers = powers[:1]
    fits = np.array([_law_fit(s, f, p) for p in powers])
    sse, onsets = fits[:, 0], fits[:, 1]
    if len(powers) == 1:
        return float(onsets[0])
    variance = sse.min() / (s.size - 4)
    if not variance > 0:
        # A law fits exactly (noiseless data): its onset.
        return float(onsets[int(np.argmin(sse))])
    log_w = -(sse - sse.min()) / (2 * variance)
    log_w[0] += prior_log_odds
    w = np.exp(log_w - log_w.max())
    return float(w @ onsets / w.sum())


def _law_fit(s, f, power):
    """One law's least-squares fit: (its residual sum of squares, its onset)."""
    lo, hi = float(s.min()), float(s.max())
    coarse = np.linspace(lo, hi, _COARSE)
    i = int(np.argmin(_sse(s, f, coarse, power)))
    step = coarse[1] - coarse[0]
    candidates = np.linspace(max(lo, coarse[i] - step), min(hi, coarse[i] + step), _FINE)
    sse = _sse(s, f, candidates, power)
    i = int(np.argmin(sse))
    onset = candidates[i]
    if 0 < i < len(candidates) - 1:
        # The parabola through the best candidate and its neighbours.
        y0, y1, y2 = sse[i - 1 : i + 2]
        den = y0 - 2 * y1 + y2
        if den > 0:
            onset = candidates[i] + 0.5 * (candidates[1] - candidates[0]) * (y0 - y2) / den
    return float(sse[i]), float(onset)


def _sse(s, f, candidates, power):
    """Residual sum of squares of the best (f0, a >= 0) for each onset candidate."""
    H = np.maximum(0.0, s[None, :] - candidates[:, None]) ** power
    k = s.size
    sh, shh, sf, shf = H.sum(axis=1), (H * H).sum(axis=1), f.sum(), H @ f
    det = k * shh - sh**2
    ok = det > 1e-300
    a = np.where(ok, (k * shf - sh * sf) / np.where(ok, det, 1.0), 0.0)
    a = np.maximum(a, 0.0)  # a force that falls with depth is no contact
    f0 = (sf - a * sh) / k
    return np.sum((f[None, :] - f0[:, None] - a[:, None] * H) ** 2, axis=1)
