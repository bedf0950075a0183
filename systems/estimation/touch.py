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
"""

import numpy as np

# Candidate onsets per fit (then refined by a parabola through the best three).
_CANDIDATES = 400


def touch_onset(advance, force, power=2.0):
    """The advance at which the contact force began to rise.

    Args:
        advance: (k,) how far the probe had advanced along the approach at
            each sample (increasing into the tissue), m.
        force: (k,) the measured force along the approach, N.
        power: Exponent of the force law near the touch, f ~ depth^power.

    Returns:
        The onset advance s0, m (within the samples' range).

    Raises:
        ValueError: with fewer than 4 samples, mismatched lengths or a
            non-positive power.
    """
    s = np.asarray(advance, dtype=float).reshape(-1)
    f = np.asarray(force, dtype=float).reshape(-1)
    if s.shape != f.shape or s.size < 4:
        raise ValueError(
            f"touch_onset needs at least 4 samples of advance and force of one length; "
            f"got {s.size} and {f.size}"
        )
    if not power > 0:
        raise ValueError(f"the force law's power must be positive, not {power}")
    lo, hi = float(s.min()), float(s.max())
    candidates = np.linspace(lo, hi, _CANDIDATES)
    sse = _sse(s, f, candidates, power)
    i = int(np.argmin(sse))
    if 0 < i < len(candidates) - 1:
        # The parabola through the best candidate and its neighbours.
        y0, y1, y2 = sse[i - 1 : i + 2]
        den = y0 - 2 * y1 + y2
        if den > 0:
            step = candidates[1] - candidates[0]
            return float(candidates[i] + 0.5 * step * (y0 - y2) / den)
    return float(candidates[i])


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
