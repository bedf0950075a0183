"""The synthetic recorded-like sets, and choosing level-set estimation's beta on them."""

import numpy as np
import pytest

from analysis import lse_tuning
from systems.estimation.replay import ground_truth
from systems.estimation.synthetic import _features_log_contrast, recorded_like_set


def test_a_recorded_like_set_is_a_pure_function_of_its_seed():
    a, fa = recorded_like_set(3)
    b, fb = recorded_like_set(3)
    c, _ = recorded_like_set(4)
    assert fa == fb
    pa, ka = a.stiffness()
    pb, kb = b.stiffness()
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(ka, kb)
    assert len(c.usable) != len(a.usable) or not np.allclose(c.stiffness()[1], ka)


@pytest.mark.parametrize("seed", range(6))
def test_a_recorded_like_set_reads_its_drawn_field(seed):
    """Each probe's line-fit slope is the drawn stiffness there (scattered by 15 %
    in log, and a smooth 15 % baseline variation), so log(slope / baseline)
    follows the features' drawn log contrast."""
    dataset, features = recorded_like_set(seed)
    points, slopes = dataset.stiffness()
    assert 140 <= len(slopes) <= 260 and np.all(slopes > 0)
    expected = _features_log_contrast(points[:, :2], features["blobs"], features["ridge"])
    residual = np.log(slopes / features["baseline_N_per_m"]) - expected
    # The scatter (0.15) and the smooth variation (about 0.15) leave about 0.21.
    assert 0.12 < residual.std() < 0.3, residual.std()
    assert abs(np.median(residual)) < 0.1
    # Probes at a blob's centre read its contrast.
    x, y, _, contrast = features["blobs"][0]
    nearest = np.argmin(np.linalg.norm(points[:, :2] - (x, y), axis=1))
    assert slopes[nearest] > 1.5 * features["baseline_N_per_m"] or contrast < 3.0


@pytest.mark.parametrize("seed", range(6))
def test_a_recorded_like_set_has_a_small_stiff_region(seed):
    dataset, _ = recorded_like_set(seed)
    truth = ground_truth(dataset)
    assert 0.01 < truth.stiff_mask().mean() < 0.3


def test_the_censored_mean_counts_a_miss_at_the_budget_plus_one():
    assert lse_tuning.censored_mean([10, None, 20], budget=60) == pytest.approx(91 / 3)
    assert lse_tuning.censored_mean([None], budget=40) == 41


def test_the_chosen_beta_is_the_lowest_censored_mean_and_the_smaller_on_a_tie():
    rows = {1.0: (30.0, 9, 10, 33.1), 2.0: (25.0, 10, 10, 25.0), 9.0: (20.0, 10, 10, 25.0)}
    assert lse_tuning.choose_beta(rows) == 2.0
    rows[2.0] = (40.0, 10, 10, 40.0)
    assert lse_tuning.choose_beta(rows) == 9.0


def test_the_summary_counts_the_sets_that_reached_the_target():
    results = {("s", 0): {2.0: 10, 9.0: None}, ("s", 1): {2.0: 30, 9.0: 20}}
    rows = lse_tuning.summary(results, [("s", 0), ("s", 1)], [2.0, 9.0], budget=60)
    assert rows[2.0] == (20.0, 2, 2, 20.0)
    assert rows[9.0] == (20.0, 1, 2, 40.5)


def test_tuning_refuses_checking_on_its_own_sets(tmp_path):
    with pytest.raises(SystemExit):
        lse_tuning.main(
            ["--tune-seeds", "0", "3", "--check-seeds", "2", "3", "--out", str(tmp_path / "t.md")]
        )


def test_tuning_writes_its_table_and_chooses_a_beta_it_ran(tmp_path):
    out = tmp_path / "t.md"
    chosen = lse_tuning.main(
        [
            "--tune-seeds", "0", "2", "--check-seeds", "100", "1", "--betas", "2", "9",
            "--probes", "30", "--workers", "1", "--recorded", "--out", str(out),
        ]
    )  # fmt: skip
    assert chosen in (2.0, 9.0)
    text = out.read_text()
    assert f"Chosen: beta = {chosen:g}." in text
    assert "Tuning: synthetic sets 0-1" in text and "held out: synthetic sets 100-100" in text


def test_the_paired_difference_counts_misses_at_the_budget_plus_one():
    results = {("s", 0): {2.0: 10, 9.0: None}, ("s", 1): {2.0: 30, 9.0: 20}}
    m, lo, hi = lse_tuning.paired_difference(results, [("s", 0), ("s", 1)], 2.0, 9.0, budget=60)
    assert m == pytest.approx(((10 - 61) + (30 - 20)) / 2)
    assert lo < m < hi
