"""The sweep table from a results file alone: means, intervals, failures, curves."""

import json
import os

import pytest
from scipy import stats

from analysis.reproduce_paper import strategy_section
from diagrams.sweep import ResultsFile, SweepTask, result_columns
from diagrams.sweep import report as sweep_report


def write_results(path):
    results = ResultsFile(str(path), result_columns([20], 0.8))
    rows = [(0.5, 10, "0.5 0.7 0.9"), (0.6, 14, "0.4 0.6 0.8"), (0.7, None, "0.3 0.5 0.7")]
    for seed, (iou, reached, curve) in enumerate(rows):
        task = SweepTask("scenario", "multimodal", "ei", seed, "quasistatic", 119)
        results.append(
            {
                "task_id": task.task_id,
                "target": "multimodal",
                "fidelity": "quasistatic",
                "strategy": "ei",
                "status": "ok",
                "registration_rms_mm": 0.2 + 0.1 * seed,
                "iou_at_20": iou,
                "rmse_at_20": 300.0,
                "f1_at_20": 0.7,
                "probes_to_iou_0.8": reached,
                "iou_curve": curve,
                "rmse_curve": "500 400 300",
            }
        )
    task = SweepTask("scenario", "multimodal", "ei", 9, "quasistatic", 119)
    results.append(
        {
            "task_id": task.task_id,
            "target": "multimodal",
            "fidelity": "quasistatic",
            "strategy": "ei",
            "status": "failed",
            "error": "RuntimeError: boom",
        }
    )
    return path


def test_table_means_intervals_and_failures(tmp_path):
    path = write_results(tmp_path / "results.csv")
    assert sweep_report.main([str(path), "--out", str(tmp_path / "report")]) == 0
    with open(tmp_path / "report" / "table.json") as f:
        (group,) = json.load(f)
    assert (group["runs"], group["failed"], group["ok"]) == (4, 1, 3)
    assert group["errors"] == ["RuntimeError: boom"]
    half = stats.t.ppf(0.975, 2) * 0.1 / 3**0.5
    assert group["iou_at_20"] == pytest.approx([0.6, 0.6 - half, 0.6 + half])
    assert group["rmse_at_20"] == [300.0, 300.0, 300.0]  # all equal: no interval
    # The probes to IoU 0.8 over the two runs that reached it.
    assert group["reached"] == 2 and group["probes_to_iou_0.8"][0] == pytest.approx(12.0)
    with open(tmp_path / "report" / "table.md") as f:
        text = f.read()
    assert f"0.60 [{0.6 - half:.2f}, {0.6 + half:.2f}]" in text and "(2/3)" in text
    assert "4 (1)" in text
    assert os.path.getsize(tmp_path / "report" / "curves.png") > 10_000
    lines = strategy_section(str(tmp_path / "report"))
    assert any("multimodal: 12.0 probes" in line and "2/3 runs" in line for line in lines)
    assert any("missed" in line for line in lines)  # a run never reached it
    assert any(line.startswith("Made by `palpate sweep") for line in lines)
    # A sweep run in parts says how, in the folder's made.md, in its place.
    (tmp_path / "report" / "made.md").write_text("Seeds 0-9 of the scenarios, at abc1234.\n")
    lines = strategy_section(str(tmp_path / "report"))
    assert "Seeds 0-9 of the scenarios, at abc1234." in lines
    assert not any(line.startswith("Made by") for line in lines)


def test_a_missing_or_empty_results_file_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        sweep_report.main([str(tmp_path / "absent.csv")])
    assert "no results file" in capsys.readouterr().err
    ResultsFile(str(tmp_path / "empty.csv"), result_columns([20], 0.8))
    with pytest.raises(SystemExit):
        sweep_report.main([str(tmp_path / "empty.csv")])
    assert "no finished task" in capsys.readouterr().err
    assert strategy_section(str(tmp_path / "nothing"))[-1].startswith("Not yet run here")


def test_a_sweep_run_in_parts_is_tabled_whole_and_a_task_in_two_parts_refused(tmp_path, capsys):
    whole = write_results(tmp_path / "whole.csv")
    with open(whole) as f:
        header, *lines = f.read().splitlines(keepends=True)
    (tmp_path / "a.csv").write_text(header + "".join(lines[:2]))
    (tmp_path / "b.csv").write_text(header + "".join(lines[2:]))
    assert sweep_report.main([str(whole), "--out", str(tmp_path / "one")]) == 0
    parts = [str(tmp_path / "a.csv"), str(tmp_path / "b.csv")]
    assert sweep_report.main([*parts, "--out", str(tmp_path / "two")]) == 0
    assert "4 runs from" in capsys.readouterr().out
    with open(tmp_path / "one" / "table.json") as f, open(tmp_path / "two" / "table.json") as g:
        assert json.load(f) == json.load(g)
    with pytest.raises(SystemExit):
        sweep_report.main(parts)  # several files: where the table goes is asked
    assert "say where with --out" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sweep_report.main([str(whole), parts[0], "--out", str(tmp_path / "three")])
    err = capsys.readouterr().err
    assert "is in both" in err and "each task in one of them" in err
