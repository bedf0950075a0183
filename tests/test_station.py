"""The palpation station: the estimator choosing targets for the controlled probe."""

import json

import numpy as np
import pytest

from diagrams.cli import main
from diagrams.station import MakePalpationStation, RunPalpation
from models.scenarios import LoadScenario, scenario_names
from systems.estimation.probe_log import read_probe_log


@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_smoke_runs_through_the_station(name, tmp_path):
    s = LoadScenario(name)
    log = tmp_path / "probes.csv"
    station = MakePalpationStation(s, seed=1, log_path=str(log))
    seen = []
    records, estimate, _ = RunPalpation(station, 3, on_record=lambda r, c: seen.append(r))
    assert [r.probe_id for r in records] == [0, 1, 2] and len(seen) == 3
    assert all(r.status in ("ok", "force_limit") for r in records), [r.note for r in records]
    # The estimator took every probe in, and the targets were its initial design.
    assert len(estimate["records"]) == 3
    design = estimate["planner"].initial[:3]
    np.testing.assert_allclose([r.target[:2] for r in records], design, atol=1e-12)
    assert [r.probe_id for r in read_probe_log(log)] == [0, 1, 2]  # written as it went


def test_palpate_run_writes_its_outputs_and_names_bad_scenarios(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "silicone_artery", "--probes", "3", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["probes"] == 3 and summary["statuses"] == {"ok": 3}
    assert summary["true_parameters"]["x_mm"] == pytest.approx(5.0)
    assert len(read_probe_log(out / "probes.csv")) == 3
    for figure in ("ground_truth.png", "estimate.png"):
        assert (out / figure).stat().st_size > 10_000
    capsys.readouterr()
    assert main(["run", "no_such_organ", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'no_such_organ'" in err and "silicone_artery" in err
    assert main(["scenarios"]) == 0
    assert "liver_inclusion" in capsys.readouterr().out
