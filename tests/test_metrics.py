import numpy as np
import pytest

from systems.estimation.metrics import (
    map_metrics,
    pose_errors,
    recall_curve_auc,
    registration_rms,
    stiff_threshold,
)
from systems.estimation.pose import (
    invert,
    pose_from_parameters,
    pose_parameters,
    pose_parameters_mm_deg,
)


@pytest.mark.parametrize("seed", range(4))
def test_pose_parameters_round_trip(seed):
    p = np.random.default_rng(seed).uniform(-0.5, 0.5, 6)
    np.testing.assert_allclose(pose_parameters(pose_from_parameters(p)), p, atol=1e-12)
    T = pose_from_parameters(p)
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)


def test_paper_pose_in_table_units():
    T = pose_from_parameters([5e-3, 10e-3, -15e-3, 0.2, -0.2, 0.1])
    np.testing.assert_allclose(
        pose_parameters_mm_deg(T), [5, 10, -15, 11.459, -11.459, 5.730], atol=1e-3
    )


def test_registration_rms_and_pose_errors():
    points = np.random.default_rng(0).normal(size=(50, 3))
    T = pose_from_parameters([0.1, 0.2, 0.3, 0.1, 0.2, 0.3])
    shifted = T.copy()
    shifted[:3, 3] += [0.003, 0.0, -0.004]
    assert registration_rms(T, T, points) == 0.0
    assert registration_rms(shifted, T, points) == pytest.approx(0.005)
    errors = pose_errors(shifted, T)
    assert errors["translation_mm"] == pytest.approx(5.0)
    assert errors["rotation_deg"] == pytest.approx(0.0, abs=1e-6)
    turned = T @ pose_from_parameters([0, 0, 0, 0, 0, np.radians(3)])
    assert pose_errors(turned, T)["rotation_deg"] == pytest.approx(3.0)


def test_map_metrics_on_known_regions():
    truth = np.full(100, 100.0)
    truth[:20] = 500.0  # a stiff feature on 20% of the grid
    assert stiff_threshold(truth) == pytest.approx(200.0)  # twice the baseline
    outlier = truth.copy()
    outlier[0] = 1e5  # one probe at the force limit does not move it
    assert stiff_threshold(outlier) == pytest.approx(200.0)
    perfect = map_metrics(truth, truth)
    assert perfect.rmse == 0 and perfect.iou == 1 and perfect.f1 == 1
    shifted = np.full(100, 100.0)
    shifted[10:30] = 500.0  # half overlaps
    m = map_metrics(shifted, truth)
    assert m.iou == pytest.approx(10 / 30)
    assert m.precision == pytest.approx(0.5) and m.recall == pytest.approx(0.5)
    assert m.f1 == pytest.approx(0.5)
    assert m.rmse == pytest.approx(np.sqrt(20 * 400**2 / 100))
    with pytest.raises(ValueError, match="same grid"):
        map_metrics(truth[:50], truth)
    with pytest.raises(ValueError, match="NaN"):
        map_metrics(np.full(100, np.nan), truth)


def test_recall_curve_area():
    assert recall_curve_auc([0, 10], [1, 1]) == pytest.approx(1.0)
    assert recall_curve_auc([0, 10, 20], [0, 1, 1]) == pytest.approx(0.75)
    with pytest.raises(ValueError, match="increase"):
        recall_curve_auc([0, 0], [0, 1])


def test_map_curve_is_the_gp_after_each_probe():
    from systems.estimation.gp import StiffnessGP
    from systems.estimation.metrics import map_curve, probes_to_reach

    rng = np.random.default_rng(4)
    grid = rng.uniform(0, 0.02, size=(200, 2))
    truth = np.where(grid[:, 0] > 0.015, 2000.0, 500.0)
    X = rng.uniform(0, 0.02, size=(12, 2))
    y = np.where(X[:, 0] > 0.015, 2000.0, 500.0)
    gp = StiffnessGP()
    for x, v in zip(X, y, strict=True):
        gp.add(x, v)
    # Probe 3 failed (no sample): the map after it is the map after probe 2.
    counts = [0, 1, 2, 2, *range(3, 13)]
    curve = map_curve(gp, counts, grid, truth)
    assert curve[0] is None
    assert curve[3] == curve[2]
    final = map_metrics(gp.predict(grid), truth)
    assert curve[-1].rmse == pytest.approx(final.rmse, rel=1e-9)
    assert curve[-1].iou == pytest.approx(final.iou)
    # More probes of a two-level map: the last map is better than the first.
    assert curve[-1].rmse < curve[1].rmse
    iou = [None if m is None else m.iou for m in curve]
    k = probes_to_reach(iou, 0.5)
    assert k is not None and iou[k - 1] >= 0.5 and all(v is None or v < 0.5 for v in iou[: k - 1])
    assert probes_to_reach(iou, 1.01) is None
    with pytest.raises(ValueError, match="sample counts must rise"):
        map_curve(gp, [0, 2, 1], grid, truth)
    with pytest.raises(ValueError, match="sample counts must rise"):
        map_curve(gp, [13], grid, truth)


def test_a_field_without_a_stiff_region_reports_that_not_a_perfect_score():
    # Ex vivo tissue that varies by less than twice its baseline: the
    # threshold lies above the whole field, and there is nothing to find.
    truth = np.linspace(100.0, 180.0, 100)
    m = map_metrics(truth, truth)
    assert not m.stiff_region
    assert m.threshold > truth.max()
    assert all(np.isnan(v) for v in (m.iou, m.precision, m.recall, m.f1))
    assert m.rmse == 0
    # An empty estimate of a real region: nothing found, precision 0 (not 1).
    stiff = np.r_[np.full(80, 100.0), np.full(20, 500.0)]
    empty = map_metrics(np.full(100, 100.0), stiff)
    assert empty.stiff_region and empty.iou == 0 and empty.precision == 0 and empty.recall == 0
