import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import paper_targets

from diagrams.cli import main
from models.organs import phantom_organ
from systems.estimation.pose import pose_parameters_mm_deg
from systems.estimation.probe_log import write_probe_log
from systems.estimation.synthetic import PAPER_X_CR, roi_over_apex, simulate_probes


def test_register_writes_the_pose_in_table_units(tmp_path, phantom, capsys):
    mesh = tmp_path / "organ.obj"
    # The mesh in mm, as CAD files usually are: converted at the edge.
    phantom_organ().apply_scale(1e3).export(mesh)
    records = simulate_probes(
        phantom, PAPER_X_CR, paper_targets(roi_over_apex(PAPER_X_CR), 40), 500.0
    )
    write_probe_log(tmp_path / "log.csv", records)
    out = tmp_path / "result.json"
    code = main(
        [
            "register",
            "--mesh",
            str(mesh),
            "--mesh-units",
            "mm",
            "--probes",
            str(tmp_path / "log.csv"),
            "--out",
            str(out),
        ]
    )
    assert code == 0
    result = json.loads(out.read_text())
    got = [
        result["parameters"][k]
        for k in ("x_mm", "y_mm", "z_mm", "theta_x_deg", "theta_y_deg", "theta_z_deg")
    ]
    np.testing.assert_allclose(got, pose_parameters_mm_deg(PAPER_X_CR), atol=0.1)
    assert result["residual_rms_mm"] < 0.05
    assert "residual RMS" in capsys.readouterr().out


def test_register_reports_bad_input_without_a_traceback(tmp_path, capsys):
    (tmp_path / "log.csv").write_text("not,a,probe,log\n")
    code = main(
        [
            "register",
            "--mesh",
            str(tmp_path / "none.obj"),
            "--probes",
            str(tmp_path / "log.csv"),
            "--out",
            str(tmp_path / "r.json"),
        ]
    )
    assert code == 2
    assert "no CAD mesh" in capsys.readouterr().err


def test_estimation_core_never_imports_pydrake():
    code = (
        "import sys, importlib, pkgutil, systems.estimation as e\n"
        "for m in pkgutil.iter_modules(e.__path__):\n"
        "    importlib.import_module('systems.estimation.' + m.name)\n"
        "import diagrams.cli, models.organs\n"
        "assert 'pydrake' not in sys.modules, 'pydrake was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("strategy", ["ei", "grid"])
def test_demo_runs_end_to_end(tmp_path, strategy):
    code = main(
        [
            "demo",
            "--out",
            str(tmp_path),
            "--probes",
            "30",
            "--strategy",
            strategy,
            "--noise",
            "none",
        ]
    )
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["registration_rms_mm"] < 0.1
    assert (tmp_path / "probes.csv").exists()
