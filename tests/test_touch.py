"""The touch onset of a noisy guarded approach: unbiased where a threshold is not."""

import numpy as np
import pytest

from systems.estimation.touch import touch_onset


def approach(rng, s0, a=3e5, power=2.0, noise=0.1, bias=0.02, step=8e-6, threshold=0.23):
    """A re-approach from 1.5 mm outside the surface to a 3-sample mean past ``threshold``."""
    s = np.arange(-1.5e-3, 5e-3, step)
    true = bias + a * np.maximum(0.0, s - s0) ** power
    f = true + noise * rng.standard_normal(s.size)
    mean = np.convolve(f, np.ones(3) / 3, mode="full")[: s.size]
    stop = int(np.argmax((mean > threshold) & (np.arange(s.size) >= 2)))
    return s[: stop + 1], f[: stop + 1]


def test_onset_is_unbiased_where_the_threshold_reads_deep():
    rng = np.random.default_rng(7)
    errors, threshold_errors = [], []
    for _ in range(200):
        s, f = approach(rng, s0=0.0, threshold=2 * 0.23)
        errors.append(touch_onset(s, f))
        threshold_errors.append(s[-1])
    errors, threshold_errors = np.array(errors), np.array(threshold_errors)
    # The threshold's touch is far in (about 1 mm at a = 3e5 N/m^2 and 0.46 N)...
    assert threshold_errors.mean() > 0.8e-3
    # ...the fit's onset is within 0.05 mm on average and 0.25 mm per approach.
    assert abs(errors.mean()) < 0.05e-3
    assert errors.std() < 0.25e-3


def test_noiseless_onset_is_exact_to_the_grid():
    s = np.linspace(-1e-3, 1e-3, 300)
    f = 0.01 + 4e5 * np.maximum(0.0, s - 0.3e-3) ** 1.5
    assert touch_onset(s, f, power=1.5) == pytest.approx(0.3e-3, abs=2e-6)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="at least 4 samples"):
        touch_onset([0, 1, 2], [0, 0, 1])
    with pytest.raises(ValueError, match="at least 4 samples"):
        touch_onset(np.arange(5), np.arange(4))
    with pytest.raises(ValueError, match="power must be positive"):
        touch_onset(np.arange(5), np.arange(5), power=0)
