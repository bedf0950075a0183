"""The strategy sweep's registration column, tabled from a sweep run in parts."""

import csv

import numpy as np
import pytest

from analysis.strategy_registration import FLOOR_NOISE_M, design_floor_mm, main, read_known
from diagrams.sweep import ResultsFile, SweepTask, result_columns


def _part(path, seeds, strategies=("lse", "grid"), iou=0.5):
    results = ResultsFile(str(path), result_columns([60], 0.8))
    for strategy in strategies:
        for seed in seeds:
            task = SweepTask("scenario", "multimodal", strategy, seed, "quasistatic", 79)
            results.append(
                {
                    "task_id": task.task_id,
                    "kind": "scenario",
                    "target": "multimodal",
                    "strategy": strategy,
                    "gp": task.gp,
                    "seed": seed,
                    "status": "ok",
                    "iou_at_60": iou + (0.1 if strategy == "lse" else 0.0),
                    "out_dir": f"runs/{task.task_id}",
                }
            )
    return [r for r in csv.DictReader(open(path))]


def _known(path, rows, rms):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task_id", "target", "strategy", "seed", "rms_mm", "error"])
        for r in rows:
            w.writerow(
                [r["task_id"], r["target"], r["strategy"], r["seed"], rms[r["strategy"]], ""]
            )


def test_a_sweep_in_two_parts_is_tabled_whole_from_each_parts_registrations(tmp_path, capsys):
    # Two parts of one sweep (seeds 0-1 and 2-3), their run folders gone:
    # each part's per-run registrations stand in for the logs.
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    rows_a = _part(a / "results.csv", [0, 1])
    rows_b = _part(b / "results.csv", [2, 3])
    _known(a / "known.csv", rows_a, {"lse": 0.2, "grid": 0.1})
    _known(b / "known.csv", rows_b, {"lse": 0.4, "grid": 0.1})
    out = tmp_path / "out"
    args = [str(a / "results.csv"), str(b / "results.csv"), "--workers", "1", "--out", str(out)]
    assert main([*args, "--known", str(a / "known.csv"), str(b / "known.csv")]) == 0
    table = (out / "registration_at_60.md").read_text()
    assert "Seeds 0-3." in table
    # lse: mean of 0.2, 0.2, 0.4, 0.4 = 0.3, three times grid's 0.1.
    # No log and no floor in the earlier files: the design floor is not known.
    assert "| multimodal | lse | 4 | 0.300 | 0.300 | 3.00 | 0.60 | +0.00 | 0 | - | - |" in table
    assert "| multimodal | grid | 4 | 0.100 | 0.100 | 1.00 | 0.50 | -0.10 | 0 | - | - |" in table
    # The joined per-run file holds every run once and can be given again.
    again = read_known([out / "registration_at_60.csv"])
    assert len(again) == 8 and again[rows_b[0]["task_id"]] == (0.4, None, None)


def test_a_run_without_its_log_or_a_known_row_is_named(tmp_path, capsys):
    rows = _part(tmp_path / "results.csv", [0])
    with pytest.raises(SystemExit):
        main([str(tmp_path / "results.csv"), "--workers", "1"])
    err = capsys.readouterr().err
    assert rows[0]["task_id"] in err and "no probe log" in err


def _records(surface, X_CR, half_width, n=5):
    from systems.estimation.pose import invert, transform_points
    from systems.estimation.probe_log import ProbeRecord
    from systems.estimation.synthetic import roi_over_apex, surface_below

    roi = roi_over_apex(X_CR, half_width=half_width)
    hits, _, hit = surface_below(surface, X_CR, roi.grid(n=n))
    touches = transform_points(invert(X_CR), hits[hit])
    return [
        ProbeRecord(
            i,
            "ok",
            p,
            p,
            [0, 0, 1],
            positions=np.repeat(p[None], 10, axis=0),
            forces=np.zeros((10, 3)),
        )
        for i, p in enumerate(touches)
    ]


def test_the_design_floor_falls_as_the_probes_spread_and_scales_with_the_noise(phantom):
    # The same 25 probes over a 4 mm patch of the phantom's top and over
    # 20 mm: the patch leaves the tilts and the sideways shifts to the
    # noise, so its floor is several times the spread grid's.
    from systems.estimation.synthetic import PAPER_X_CR

    patch = design_floor_mm(phantom, PAPER_X_CR, _records(phantom, PAPER_X_CR, 0.002))
    spread = design_floor_mm(phantom, PAPER_X_CR, _records(phantom, PAPER_X_CR, 0.010))
    assert spread > 0 and patch > 3 * spread
    twice = design_floor_mm(
        phantom, PAPER_X_CR, _records(phantom, PAPER_X_CR, 0.010), sigma=2 * FLOOR_NOISE_M
    )
    assert twice == pytest.approx(2 * spread)
