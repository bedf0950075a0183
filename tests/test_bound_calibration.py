"""The split-conformal calibration of the registration's bound: its quantile
covers as it claims, and the calibration script counts the runs right."""

import numpy as np
import pytest

from analysis import bound_calibration as bc
from systems.estimation.statistics import conformal_quantile


@pytest.mark.parametrize("n", [9, 19, 70])
def test_the_conformal_quantile_covers_a_new_score_at_least_as_often_as_claimed(n):
    """Exchangeable scores (any law: a skewed one here): a new score is within
    the quantile of n others with probability in [q, q + 1 / (n + 1))."""
    rng = np.random.default_rng(n)
    q, reps = 0.9, 4000
    hits = 0
    for _ in range(reps):
        s = rng.lognormal(0.0, 0.7, n + 1)
        hits += s[-1] <= conformal_quantile(s[:-1], q)
    share = hits / reps
    # 4000 repetitions: the share's standard error is about 0.005.
    assert q - 0.015 <= share < q + 1 / (n + 1) + 0.015


def test_the_conformal_quantile_is_an_order_statistic_and_says_when_too_few():
    s = [5.0, 1.0, 4.0, 2.0, 3.0, 9.0, 8.0, 7.0, 6.0, 10.0, 0.5]
    # n = 11: the ceil(12 * 0.9) = 11th smallest.
    assert conformal_quantile(s, 0.9) == 10.0
    # (n + 1) q a whole number (19 scores, q 0.9: the 18th), not one past it.
    assert conformal_quantile(np.arange(1.0, 20.0), 0.9) == 18.0
    # Fewer than q / (1 - q) scores: no finite order statistic holds q.
    assert conformal_quantile([1.0, 2.0, 3.0], 0.9) == np.inf
    with pytest.raises(ValueError, match="within"):
        conformal_quantile(s, 1.0)
    with pytest.raises(ValueError, match="finite.*leave it out"):
        conformal_quantile([1.0, np.nan], 0.5)


def row(organ, seed, rms, bound, deviation=0.0, trusted=True, registration="robust", **kw):
    base = dict(
        organ=organ,
        noise="paper",
        seed=seed,
        registration=registration,
        cad_deviation_mm=deviation,
        rms_mm=rms,
        bound_mm=bound,
        trusted=trusted,
    )
    return {**base, **kw}


def test_the_factors_are_the_scores_conformal_quantiles_per_kind():
    # Exact model: scores 0.1, 0.2, ..., 1.9 (19 runs): the 18th, 1.8.
    rows = [row("a", s, 0.1 * (s + 1), 1.0) for s in range(19)]
    # Stated error, made with a factor 2 already: the model's bound is half
    # the CSV's; scores 0.5 ... 0.5 + 0.05 * 18 (19 runs): the 18th, 1.35.
    rows += [row("a", s, 0.5 + 0.05 * s, 2.0, deviation=0.3, calibration=2.0) for s in range(19)]
    # Neither kind: the CMU, the in-session repeat, an unstated deviation.
    rows += [row("a", 0, 50.0, 1.0, registration=k) for k in ("cmu", "session")]
    rows += [row("a", 0, 50.0, 1.0, deviation=0.3, registration="robust_unstated")]
    rows += [row("a", 1, None, None)]  # a failed run
    f = bc.factors(rows, 0.9)
    assert f[bc.EXACT] == (pytest.approx(1.8), 19)
    assert f[bc.STATED] == (pytest.approx(1.35), 19)
    # Never below 1: a bound that already covers is not narrowed.
    f = bc.factors([row("a", s, 0.01, 1.0, deviation=d) for s in range(19) for d in (0, 1)], 0.9)
    assert f[bc.EXACT][0] == 1.0 and f[bc.STATED][0] == 1.0
    with pytest.raises(ValueError, match="no calibration run for calibration_stated"):
        bc.factors(rows[:19], 0.9)


def test_the_check_counts_coverage_and_the_runs_vouched_for_above_the_limit():
    rows = [
        row("a", 80, 0.5, 0.6),  # covered either way, trusted
        row("a", 81, 0.85, 0.6),  # covered only widened 1.5x (0.9 mm)
        row("b", 82, 1.1, 0.8),  # vouched for above 1 mm; widened (1.2) flagged, covered
        row("b", 83, 1.2, 0.5),  # stays vouched for: 0.75 mm widened, not covered
        row("b", 84, 2.0, 1.5, trusted=False),  # covered widened (2.25 mm)
    ]
    t = bc.check(rows, {bc.EXACT: 1.5, bc.STATED: 2.0}, 1.0)[("paper", 0.0)]
    assert t["runs"] == 5
    assert t["model"] == 1 and t["calibrated"] == 4
    assert t["vouched_model"] == 2 and t["vouched_calibrated"] == 1
    assert t["organs"] == {"a": [2, 1, 2], "b": [3, 0, 2]}


def test_the_script_refuses_a_check_on_the_seeds_it_calibrated_on(tmp_path, capsys):
    import csv

    path = tmp_path / "runs.csv"
    rows = [row("a", s, 0.5, 1.0) for s in range(10)]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    assert bc.main(["--calibrate", str(path), "--check", str(path)]) == 2
    assert "in both the calibration and the check runs" in capsys.readouterr().err


def test_the_default_factors_are_the_committed_calibrations():
    """``TrustLimits``' defaults are what the calibration script makes of the
    committed calibration runs (so neither changes without the other)."""
    import os

    from analysis.registration_generalization import join_parts
    from systems.estimation.point_to_plane import TrustLimits

    path = os.path.join(
        os.path.dirname(bc.__file__), "registration", "generalization_paper_seeds60-69.csv"
    )
    limits = TrustLimits()
    f = bc.factors(join_parts([path]), limits.confidence, "paper")
    assert f[bc.EXACT] == (pytest.approx(limits.calibration, abs=5e-4), 70)
    assert f[bc.STATED] == (pytest.approx(limits.calibration_stated, abs=5e-4), 140)


def test_the_check_does_not_guess_the_flag_of_runs_made_with_a_wider_factor():
    """A run made with a factor above the one checked may have been flagged
    by that wider bound alone: the CSV cannot say, and the check refuses. A
    run made with a smaller factor has no model flag to report."""
    wide = [row("a", 80, 0.5, 2.0, calibration=2.0)]
    with pytest.raises(ValueError, match="factor 2, above the 1.5 checked"):
        bc.check(wide, {bc.EXACT: 1.5, bc.STATED: 2.0}, 1.0)
    made = [row("a", 80, 1.2, 0.6, calibration=1.2), row("a", 81, 1.2, 0.5)]
    t = bc.check(made, {bc.EXACT: 1.5, bc.STATED: 2.0}, 1.0)[("paper", 0.0)]
    assert t["vouched_model"] is None
    # Model bounds 0.5 and 0.5 mm, widened 0.75: both still vouched for.
    assert t["vouched_calibrated"] == 2
