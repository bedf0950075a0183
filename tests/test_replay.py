"""Replay of BO-guided probing on recorded data, and the ground truth it is scored on."""

import json
import os

import numpy as np
import pytest
from conftest import make_slot
from scipy import ndimage

from diagrams.cli import main
from diagrams.figures import grid_image
from models.data import robot_data_path
from systems.estimation.probe_log import read_probe_log
from systems.estimation.probing_data import dataset_from_slots, load_probing_data
from systems.estimation.replay import ReplayError, ground_truth, replay


def lattice_dataset(spacing_mm=2.0, n=15, blob=1000.0):
    """A recorded grid of probes over a 28 mm square with one stiff blob."""
    slots, i = [], 0
    for x in np.arange(n) * spacing_mm:
        for y in np.arange(n) * spacing_mm:
            k = 200.0 + blob * np.exp(-((x - 20) ** 2 + (y - 10) ** 2) / (2 * 3.0**2))
            slots.append(
                make_slot(
                    stiffness=k, centre=(x, y, -50.0), normal=(0, 0, 1), noise_N=0.002, seed=i
                )
            )
            i += 1
    return dataset_from_slots(slots, name="lattice")


@pytest.fixture(scope="module")
def lattice():
    return lattice_dataset()


def test_ground_truth_interpolates_the_probes(lattice):
    truth = ground_truth(lattice, grid_n=57)  # 0.5 mm: the probes are grid points
    points, k = lattice.stiffness()
    # The ROI is the probes' hull: the lattice's square.
    lo, hi = truth.roi.bounds
    np.testing.assert_allclose(lo, points[:, :2].min(axis=0), atol=1e-9)
    np.testing.assert_allclose(hi, points[:, :2].max(axis=0), atol=1e-9)
    # Linear interpolation: at a probe, the map is that probe's stiffness.
    i = np.argmax(k)
    at = np.argmin(np.linalg.norm(truth.grid - points[i, :2], axis=1))
    assert np.linalg.norm(truth.grid[at] - points[i, :2]) < 1e-9
    assert truth.values[at] == pytest.approx(k[i], rel=1e-6)
    assert k.min() - 1e-9 <= truth.values.min() and truth.values.max() <= k.max() + 1e-9
    assert truth.threshold == pytest.approx(2 * np.median(truth.values))


def test_replay_follows_its_rule_and_is_deterministic(lattice):
    a = replay(lattice, "ei", n_initial=19, n_probes=40, seed=5, grid_n=60)
    b = replay(lattice, "ei", n_initial=19, n_probes=40, seed=5, grid_n=60)
    c = replay(lattice, "ei", n_initial=19, n_probes=40, seed=6, grid_n=60)
    slots = [s["slot"] for s in a.steps]
    assert slots == [s["slot"] for s in b.steps]
    assert [s["rmse"] for s in a.steps] == [s["rmse"] for s in b.steps]
    assert slots != [s["slot"] for s in c.steps]  # EI's exploration draws differ
    assert len(set(slots)) == len(slots) == 59  # no recorded probe is used twice
    points = np.array([r.contact_point[:2] for r in lattice.usable])
    for s in a.steps:
        proposed, contact = np.array(s["proposed_xy_m"]), np.array(s["contact_xy_m"])
        assert s["snap_m"] == pytest.approx(np.linalg.norm(proposed - contact))
        if s["phase"] == "strategy":
            # A strategy's pick lies in an unused probe's cell: the answer is the
            # nearest recorded probe of all, at most half a diagonal away.
            nearest = np.min(np.linalg.norm(points - proposed, axis=1))
            assert s["snap_m"] == pytest.approx(nearest)
            assert s["snap_m"] <= np.sqrt(2) * 1e-3 + 1e-9
    # EI finds the blob: the stiffest probe is among those it chose.
    stiffest = lattice.usable[int(np.argmax(lattice.stiffness()[1]))].probe_id
    assert stiffest in slots and a.steps[-1]["iou"] > 0.5


def test_replay_says_what_to_change(lattice):
    with pytest.raises(ReplayError, match="lower --probes"):
        replay(lattice, "uniform", n_initial=19, n_probes=400, grid_n=40)
    with pytest.raises(ReplayError, match="vertices"):
        replay(lattice, "uniform", n_initial=3, n_probes=5, grid_n=40)


def test_a_set_without_a_stiff_region_says_so_and_scores_nothing():
    # A blob 75% over its tissue: below the stiff region's "twice the
    # baseline", as on the recorded meat0904_region4 (max 241, median 127 N/m).
    weak = lattice_dataset(blob=150.0)
    result = replay(weak, "ei", n_initial=19, n_probes=10, seed=0, grid_n=40)
    assert not result.truth.stiff_mask().any()
    assert result.truth.threshold > result.truth.values.max()
    for step in result.steps:
        assert np.isnan(step["iou"]) and np.isnan(step["f1"])
        assert np.isfinite(step["rmse"])


def test_silicone_ground_truth_has_two_stiff_features():
    path = robot_data_path("whole_region_model_v2")
    if not os.path.exists(path):
        pytest.skip(f"{path} is absent: the shared robot data is not on this machine")
    truth = ground_truth(load_probing_data(path))
    image, extent = grid_image(truth.grid, truth.stiff_mask().astype(float))
    labels, count = ndimage.label(np.nan_to_num(image) > 0.5)
    assert count == 2, f"{count} connected stiff regions above {truth.threshold:.0f} N/m"
    centres = np.array(ndimage.center_of_mass(labels > 0, labels, [1, 2]))
    cell_mm = (extent[3] - extent[2]) / image.shape[0]
    assert np.linalg.norm(centres[0] - centres[1]) * cell_mm > 20  # well apart
    sizes = np.bincount(labels.ravel())[1:]
    assert sizes.min() > 0.02 * image.size  # each a real feature, not one probe


def test_cli_convert_and_replay_agree(tmp_path, capsys):
    path = robot_data_path("pig_liver_20150826_region1")
    if not os.path.exists(path):
        pytest.skip(f"{path} is absent: the shared robot data is not on this machine")
    log = tmp_path / "liver.csv"
    assert main(["convert", path, str(log)]) == 0
    out = capsys.readouterr().out
    assert "221 slots: 220 kept, 0 flagged, 1 dropped" in out
    assert "slot   88  dropped  no_contact" in out
    assert len(read_probe_log(log)) == 221
    runs = {}
    for name, data in (("mat", path), ("csv", str(log))):
        out_dir = tmp_path / name
        assert (
            main(
                [
                    "replay",
                    data,
                    "--strategy",
                    "ei",
                    "--probes",
                    "30",
                    "--seed",
                    "2",
                    "--out",
                    str(out_dir),
                ]
                + (["--no-figures"] if name == "csv" else [])
            )
            == 0
        )
        runs[name] = json.loads((out_dir / "summary.json").read_text())
    assert [s["slot"] for s in runs["mat"]["steps"]] == [s["slot"] for s in runs["csv"]["steps"]]
    summary = runs["mat"]
    assert len(summary["steps"]) == 49 and summary["strategy"] == "ei"
    assert summary["metrics_after_strategy_probes"]["20"]["iou"] == pytest.approx(
        summary["steps"][19 + 20 - 1]["iou"]
    )
    for figure in ("ground_truth.png", "estimate.png", "probing_order.png"):
        assert (tmp_path / "mat" / figure).stat().st_size > 10_000
    assert len(read_probe_log(tmp_path / "mat" / "probes.csv")) == 49


def test_cli_replay_errors_exit_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.mat"), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
