"""The touch onset of a noisy guarded approach: unbiased where a threshold is not."""

import numpy as np
import pytest

from systems.estimation.touch import touch_onset

SINGLE_LAW = dict(prior_log_odds=np.inf)


def layered(s, s0, a, layer, stiffer):
    """A soft layer's f = a d^2 over an inclusion ``stiffer`` times as stiff
    from ``layer`` deep, adding its own law from there: a knee."""
    d = np.maximum(0.0, s - s0)
    return a * d**2 + (stiffer - 1) * a * np.maximum(0.0, d - layer) ** 2


def approach(
    rng,
    s0,
    a=3e5,
    power=2.0,
    noise=0.1,
    bias=0.02,
    step=8e-6,
    threshold=0.23,
    law=None,
    start=-1.5e-3,
):
    """A re-approach from ``start`` (1.5 mm outside the surface) to a 3-sample
    mean past ``threshold``; ``law(s)`` in place of a max(0, s - s0)^power."""
    s = np.arange(start, 8e-3, step)
    rise = a * np.maximum(0.0, s - s0) ** power if law is None else law(s)
    true = bias + rise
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
    assert touch_onset(s, f, power=1.5, **SINGLE_LAW) == pytest.approx(0.3e-3, abs=2e-6)
    # Averaged over laws, the law that fits exactly has all the weight,
    # though the one expected is another.
    assert touch_onset(s, f, power=2.0) == pytest.approx(0.3e-3, abs=2e-6)


# The prober's re-approach: from 0.5 mm out at 4 um a sample (2 mm/s, 2 ms),
# on soft tissue (0.065 N at 1 mm, as on the shared liver), pressed to twice
# the paper's raised threshold.
PROBER = dict(step=4e-6, start=-0.5e-3, threshold=2 * 0.23)
SOFT = 0.065 / 1e-6


def test_a_buried_inclusion_reads_deep_under_the_expected_law_alone():
    """Soft tissue 1 mm over an inclusion 40 times as stiff (the shared
    liver's tumour is buried 1 mm), the paper's 0.1 N of noise: the expected
    law alone puts the onset near the knee, about 0.8 mm in; averaged over
    laws it is read about half as deep (not at the surface: the layer's rise
    is within the noise), and the touches' RMS error falls by a quarter or
    more."""
    rng = np.random.default_rng(3)
    single, averaged = [], []
    for _ in range(100):
        s, f = approach(rng, 0.0, law=lambda s: layered(s, 0.0, SOFT, 1e-3, 40.0), **PROBER)
        single.append(touch_onset(s, f, **SINGLE_LAW))
        averaged.append(touch_onset(s, f))
    single, averaged = np.array(single), np.array(averaged)
    assert single.mean() > 0.6e-3
    assert averaged.mean() < 0.55e-3
    assert np.sqrt(np.mean(averaged**2)) < 0.75 * np.sqrt(np.mean(single**2))


def test_averaging_over_laws_costs_little_where_the_expected_law_holds():
    """A homogeneous rise of the expected law on the same soft tissue: the
    averaged onset stays unbiased, and its spread is within 1.15 times the
    expected law's own fit."""
    rng = np.random.default_rng(3)
    single, averaged = [], []
    for _ in range(100):
        s, f = approach(rng, 0.0, a=SOFT, **PROBER)
        single.append(touch_onset(s, f, **SINGLE_LAW))
        averaged.append(touch_onset(s, f))
    single, averaged = np.array(single), np.array(averaged)
    assert abs(averaged.mean()) < 0.05e-3
    assert averaged.std() < 1.15 * single.std()


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="at least 5 samples"):
        touch_onset([0, 1, 2, 3], [0, 0, 1, 2])
    with pytest.raises(ValueError, match="at least 5 samples"):
        touch_onset(np.arange(5), np.arange(4))
    with pytest.raises(ValueError, match="powers must be positive"):
        touch_onset(np.arange(5), np.arange(5), power=0)
    with pytest.raises(ValueError, match="prior_log_odds is -1"):
        touch_onset(np.arange(5), np.arange(5), prior_log_odds=-1)
