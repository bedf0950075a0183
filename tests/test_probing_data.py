"""The ProbingData reader: conversion rules on synthetic slots, then on the real files."""

import os

import numpy as np
import pytest
from conftest import RADIUS_MM, make_slot

from models.data import robot_data_path
from systems.estimation.probe_log import read_probe_log, write_probe_log
from systems.estimation.probing_data import (
    ProbingDataError,
    dataset_from_log,
    dataset_from_slots,
    load_probing_data,
)


def account(dataset, slot):
    return dataset.accounts[slot - 1]


def test_clean_probes_keep_their_stiffness_in_si_units():
    slots = [make_slot(stiffness=k, seed=i) for i, k in enumerate([150.0, 300.0, 900.0])]
    ds = dataset_from_slots(slots)
    assert ds.counts() == {"slots": 3, "kept": 3, "flagged": 0, "dropped": 0}
    _, k = ds.stiffness()
    np.testing.assert_allclose(k, [150.0, 300.0, 900.0], rtol=1e-9)
    assert ds.probe_radius_m == pytest.approx(RADIUS_MM * 1e-3)
    assert ds.depth_step_m == pytest.approx(0.2e-3)
    r = ds.records[0]
    # SI: positions in m, and the surface point is the ball centre minus r n
    # on every row, whatever DeformedPoints did (it jumps 3.16 mm at row 4).
    depths = (r.contact_point - r.positions) @ r.normal
    np.testing.assert_allclose(np.diff(depths), 0.2e-3, atol=1e-12)
    assert ds.deformed_points_mixed == 3
    assert ds.completion_time_s == {1: 10.0, 2: 10.0, 3: 10.0}


def test_every_fault_gets_a_reason_and_good_probes_survive():
    slots = [make_slot(seed=i) for i in range(9)]
    slots[1] = None  # an empty slot
    slots[2]["CurrentPos"][3:5] = np.nan  # two NaN rows: repaired
    s = slots[3]  # a force-limit hit: the last 3 rows are zero padding
    s["FORCE_LIMIT_FLAG"] = np.ones((1, 1))
    s["CurrentPos"][7:] = 0.0
    s["DeformedForce"][7:] = 0.0
    s = slots[4]  # a failed probe: no normal, the ball never moved
    s["Fail"] = np.ones((1, 1))
    s["ContactSurfNorm"] = np.zeros((3, 1))
    s["CurrentPos"][:] = s["CurrentPos"][0]
    slots[5]["DeformedForce"] = slots[5]["DeformedForce"][::-1].copy()  # force falls
    slots[6]["CurrentPos"][:] = slots[6]["CurrentPos"][0]  # identical depth rows
    slots[7]["CurrentPos"] = slots[7]["CurrentPos"][:, :2]  # corrupted shape
    del slots[8]["DeformedForce"]  # a missing field
    ds = dataset_from_slots(slots)

    assert account(ds, 1).outcome == "kept"
    assert account(ds, 2).outcome == "dropped" and "empty slot" in account(ds, 2).reasons[0]
    a = account(ds, 3)
    assert a.outcome == "flagged" and a.status == "ok" and a.n_samples == 8
    assert "NaN sample rows (3-4)" in a.reasons[0]
    assert a.stiffness_N_per_m == pytest.approx(300.0)
    a = account(ds, 4)
    assert a.outcome == "flagged" and a.status == "force_limit" and a.n_samples == 7
    assert "padding" in "; ".join(a.reasons)
    a = account(ds, 5)
    assert (a.outcome, a.status) == ("dropped", "no_contact") and "Fail" in a.reasons[0]
    a = account(ds, 6)
    assert (a.outcome, a.status) == ("dropped", "no_contact")
    assert "did not rise" in a.reasons[0]
    a = account(ds, 7)
    assert (a.outcome, a.status) == ("dropped", "rejected")
    assert "distinct depths" in a.reasons[0]
    assert "CurrentPos has shape (10, 2)" in account(ds, 8).reasons[0]
    assert "DeformedForce" in account(ds, 9).reasons[0]
    # The usable ones (kept, flagged) are the ones the map and the CMU see.
    assert sorted(r.probe_id for r in ds.usable) == [1, 3, 4]
    assert {r.probe_id for r in ds.records} == {1, 3, 4, 5, 6, 7}


def test_a_fail_flag_does_not_drop_a_probe_whose_force_rises():
    slot = make_slot(stiffness=200.0)
    slot["Fail"] = np.ones((1, 1))
    ds = dataset_from_slots([slot])
    a = ds.accounts[0]
    assert (a.outcome, a.status) == ("flagged", "ok")
    assert "marked it Fail" in a.reasons[0]


def test_noise_alone_is_no_contact_and_a_weak_rise_is_contact():
    flat = make_slot(stiffness=0.0, noise_N=0.01, seed=3)
    weak = make_slot(stiffness=30.0, noise_N=0.005, seed=4)  # 0.054 N over 1.8 mm
    ds = dataset_from_slots([flat, weak])
    assert ds.accounts[0].status == "no_contact"
    assert ds.accounts[1].outcome == "kept"
    assert ds.accounts[1].stiffness_N_per_m == pytest.approx(30.0, rel=0.15)


def test_the_converted_log_round_trips(tmp_path):
    slots = [make_slot(seed=i, centre=(2.0 * i, 0.0, -50.0)) for i in range(4)]
    slots[2]["FORCE_LIMIT_FLAG"] = np.ones((1, 1))
    ds = dataset_from_slots(slots)
    path = tmp_path / "log.csv"
    write_probe_log(path, ds.records)
    back = read_probe_log(path)
    assert [r.status for r in back] == ["ok", "ok", "force_limit", "ok"]
    again = dataset_from_log(path)
    np.testing.assert_allclose(again.stiffness()[1], ds.stiffness()[1], rtol=1e-9)


# -- the shared recorded files -------------------------------------------------

SHARED = {
    # name: (slots, kept, flagged, dropped), as measured; the causes in brackets
    # are independent facts of the files (their README and their flags).
    "whole_region_model_v2": (590, 583, 6, 1),  # 6 FORCE_LIMIT_FLAG, 1 Fail
    "pig_liver_20150826_region1": (221, 220, 0, 1),  # 1 probe that never pressed
    "pig_liver_20150826_region4": (275, 47, 0, 228),  # 210 empty slots, 7 Fail
    # 1 Fail; 4 whose normal force stays below 0 N (2 of them falling with depth)
    "meat20150903_region1": (118, 113, 0, 5),
    "meat0904_region4": (102, 101, 0, 1),  # 1 Fail
}


def shared(name):
    path = robot_data_path(name)
    if not os.path.exists(path):
        pytest.skip(f"{path} is absent: the shared robot data is not on this machine")
    return path


@pytest.mark.parametrize("name", sorted(SHARED))
def test_counts_of_each_shared_file(name):
    ds = load_probing_data(shared(name))
    slots, kept, flagged, dropped = SHARED[name]
    assert ds.counts() == {"slots": slots, "kept": kept, "flagged": flagged, "dropped": dropped}
    # Every usable probe pressed on tissue and its depth rows are the robot's
    # ~0.2-0.33 mm steps: no 3 mm jump from DeformedPoints' mixed offsets.
    for r in ds.usable:
        steps = np.diff((r.contact_point - r.positions) @ r.normal)
        assert np.all(steps < 0.5e-3), f"{name} slot {r.probe_id}: depth steps {steps}"
        assert ds.fits[r.probe_id].slope_N_per_m > 0


def test_shared_file_faults_are_the_documented_ones():
    ds = load_probing_data(shared("whole_region_model_v2"))
    limited = [a for a in ds.accounts if a.status == "force_limit"]
    assert len(limited) == 6 and all(a.outcome == "flagged" for a in limited)
    # The force-limited probes are over the stiffest feature: dropping them
    # would erase its peak.
    _, k = ds.stiffness()
    assert min(a.stiffness_N_per_m for a in limited) > np.percentile(k, 98)
    assert 100 < np.median(k) < 250  # the silicone's baseline, N/m
    assert ds.probe_radius_m == pytest.approx(3.16e-3, abs=0.02e-3)
    assert 0.2e-3 < ds.depth_step_m < 0.23e-3
    region4 = load_probing_data(shared("pig_liver_20150826_region4"))
    empty = [a for a in region4.accounts if a.status is None]
    assert len(empty) == 210


def test_fault_injected_copies_of_a_real_file(tmp_path):
    import matio

    path = shared("meat0904_region4")
    contents = matio.load_from_mat(path)
    results = contents["RESULTS"]
    results[3, 0].properties["CurrentPos"][2:4, :] = np.nan  # a corrupted probe
    results[5, 0].properties["DeformedForce"] = np.zeros((10, 2))  # a broken field
    broken = tmp_path / "broken.mat"
    matio.save_to_mat(str(broken), {"RESULTS": results})
    ds = load_probing_data(broken)
    assert ds.accounts[3].outcome == "flagged" and "NaN" in ds.accounts[3].reasons[0]
    assert ds.accounts[5].outcome == "dropped"
    assert "DeformedForce has shape (10, 2)" in ds.accounts[5].reasons[0]
    original = load_probing_data(path)
    assert ds.counts()["kept"] == original.counts()["kept"] - 2

    raw = open(path, "rb").read()
    truncated = tmp_path / "truncated.mat"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ProbingDataError, match="truncated or damaged"):
        load_probing_data(truncated)


def test_files_that_are_not_probing_data(tmp_path):
    from scipy.io import savemat

    with pytest.raises(ProbingDataError, match="no such file"):
        load_probing_data(tmp_path / "missing.mat")
    text = tmp_path / "notes.mat"
    text.write_text("not a MATLAB file\n")
    with pytest.raises(ProbingDataError, match="not a readable MATLAB file"):
        load_probing_data(text)
    other = tmp_path / "other.mat"
    savemat(other, {"forces": np.ones(3)})
    with pytest.raises(ProbingDataError, match=r"no variable 'RESULTS' \(found \['forces'\]\)"):
        load_probing_data(other)


def test_a_probe_whose_normal_force_never_rises_above_zero_is_no_contact(tmp_path):
    # Issue 17, item 11: such probes were kept as ok (a rising line, all below 0 N).
    slot = make_slot(stiffness=300.0)
    slot["DeformedForce"] = slot["DeformedForce"] - 2.0 * slot["ContactSurfNorm"].T
    ds = dataset_from_slots([slot, make_slot(stiffness=300.0, seed=1)])
    assert [r.status for r in ds.records] == ["no_contact", "ok"]
    assert "at most 0 N at every sample" in ds.accounts[0].reasons[0]
    # The same rule on a probe log.
    from systems.estimation.probe_log import write_probe_log
    from systems.estimation.probing_data import dataset_from_log

    write_probe_log(tmp_path / "log.csv", ds.records[:1] + ds.records[1:])
    again = dataset_from_log(tmp_path / "log.csv")
    assert [r.status for r in again.records] == ["no_contact", "ok"]
