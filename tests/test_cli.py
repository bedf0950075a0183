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
    # One minimum: the mean (the default) and the mode are the same pose.
    assert result["uncertainty"]["minima_weights"] == [1.0]
    assert result["uncertainty"]["estimate"] == "mode"  # one minimum: itself
    args = ["register", "--mesh", str(mesh), "--mesh-units", "mm", "--probes"]
    args += [str(tmp_path / "log.csv"), "--estimate", "mode", "--overwrite", "--out", str(out)]
    assert main(args) == 0
    mode = json.loads(out.read_text())
    np.testing.assert_allclose(mode["transform_X_CR"], result["transform_X_CR"])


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


@pytest.mark.parametrize(
    "args, message",
    [
        (["demo", "--seed", "-1"], "--seed: -1 is below 0"),
        (["demo", "--probes", "0"], "--probes: 0 is below 1"),
        (["run", "silicone_artery", "--seed", "-1"], "--seed: -1 is below 0"),
        (["run", "silicone_artery", "--probes", "many"], "--probes: 'many' is not an integer"),
        (["replay", "x.mat", "--seed", "-1"], "--seed: -1 is below 0"),
        (["replay", "x.mat", "--grid-n", "1"], "--grid-n: 1 is below 2"),
        (["replay", "x.mat", "--initial", "2"], "--initial: 2 is below 3"),
    ],
)
def test_a_bad_number_exits_2_before_anything_is_touched(tmp_path, capsys, args, message):
    # Issue 17, item 1: a rerun with a bad flag deleted the last run's probe log.
    out = tmp_path / "run"
    out.mkdir()
    log = out / "probes.csv"
    log.write_text("the last run's log\n")
    with pytest.raises(SystemExit) as exit_:
        main([*args, "--out", str(out)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert log.read_text() == "the last run's log\n"
    assert sorted(p.name for p in out.iterdir()) == ["probes.csv"]


def test_convert_refuses_to_write_over_its_input(tmp_path, capsys):
    # Issue 17, item 2: convert X.mat X.mat overwrote its input and exited 0.
    mat = tmp_path / "data.mat"
    mat.write_bytes(b"MATLAB 5.0 MAT-file: not really, and never read")
    assert main(["convert", str(mat), str(mat)]) == 2
    assert "is the input itself" in capsys.readouterr().err
    assert mat.read_bytes().startswith(b"MATLAB 5.0")


def test_an_earlier_probe_log_is_kept_unless_overwrite_says_otherwise(tmp_path, capsys):
    # Issue 17, items 1 and 10: a rerun into a run's folder deleted its log.
    out = tmp_path / "demo"
    out.mkdir()
    (out / "probes.csv").write_text("an earlier run's log\n")
    args = ["demo", "--probes", "12", "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "holds an earlier run's probe log: pass --overwrite" in err
    assert (out / "probes.csv").read_text() == "an earlier run's log\n"
    assert main([*args, "--overwrite"]) == 0
    assert (out / "probes.csv").read_text().startswith("probe_id")


@pytest.mark.parametrize("where", ["out_is_a_file", "out_under_a_file", "html_under_a_file"])
def test_an_output_that_cannot_be_written_is_named_before_the_run(tmp_path, capsys, where):
    # Issue 17, item 4: such paths failed after the whole simulation.
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    out, html = tmp_path / "run", None
    if where == "out_is_a_file":
        out = blocker
    elif where == "out_under_a_file":
        out = blocker / "run"
    else:
        html = blocker / "recording.html"
    args = ["run", "silicone_artery", "--out", str(out)]
    if html is not None:
        args += ["--meshcat-html", str(html)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "is a file, not a folder" in err
    assert not (tmp_path / "run").exists()


def test_json_results_are_replaced_whole_and_nan_is_null(tmp_path, monkeypatch):
    from diagrams import session

    path = tmp_path / "summary.json"
    session.write_json(str(path), {"iou": float("nan"), "n": [1, float("nan")]})
    assert json.loads(path.read_text()) == {"iou": None, "n": [1, None]}

    # A failure while writing leaves the last complete file and no stray one.
    def killed(src, dst):
        raise KeyboardInterrupt  # as if killed between the write and the rename

    monkeypatch.setattr(session.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        session.write_json(str(path), {"other": 1})
    assert json.loads(path.read_text()) == {"iou": None, "n": [1, None]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_a_registration_the_probes_cannot_fix_exits_3_and_says_why(tmp_path, phantom, capsys):
    # Issue 17, item 8: register on a handful of probes succeeded without a word.
    mesh = tmp_path / "organ.obj"
    phantom_organ().export(mesh)
    targets = roi_over_apex(PAPER_X_CR, half_width=0.0015).initial_design()[:8]
    records = simulate_probes(phantom, PAPER_X_CR, targets, 500.0)
    write_probe_log(tmp_path / "log.csv", records)
    out = tmp_path / "result.json"
    args = ["register", "--mesh", str(mesh), "--probes", str(tmp_path / "log.csv")]
    code = main([*args, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "cannot vouch for this pose" in err
    assert json.loads(out.read_text())["uncertainty"]["trusted"] is False


def test_a_binary_mesh_and_a_mesh_in_mm_are_named(tmp_path, phantom, capsys):
    # Issue 17, item 6: "No module named 'charset_normalizer'", and a mesh in
    # mm blamed on the registration.
    records = simulate_probes(
        phantom, PAPER_X_CR, paper_targets(roi_over_apex(PAPER_X_CR), 30), 500.0
    )
    write_probe_log(tmp_path / "log.csv", records)
    binary = tmp_path / "organ.obj"
    binary.write_bytes(bytes(range(256)) * 8)
    mm = tmp_path / "organ_mm.obj"
    phantom_organ().apply_scale(1e3).export(mm)
    base = ["register", "--probes", str(tmp_path / "log.csv"), "--out", str(tmp_path / "r.json")]
    assert main([*base, "--mesh", str(binary)]) == 2
    assert "not valid OBJ text" in capsys.readouterr().err
    assert main([*base, "--mesh", str(mm)]) == 2
    assert "is the mesh in mm? Pass --mesh-units mm" in capsys.readouterr().err
    assert main([*base, "--mesh", str(mm), "--mesh-units", "mm"]) == 0


def test_an_internal_error_is_one_line_and_its_details_are_kept(tmp_path, capsys, monkeypatch):
    from diagrams import cli

    def broken(args):
        raise RuntimeError("an invariant broke\nsecond line")

    monkeypatch.setattr(cli, "cmd_scenarios", broken)
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    assert cli.main(["scenarios"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "internal error: RuntimeError: an invariant broke; the details are in" in err
    (log,) = tmp_path.glob("palpate-scenarios-*.log")
    assert "Traceback" in log.read_text() and "second line" in log.read_text()


def test_the_report_line_says_which_of_several_minima_it_answers_with(phantom):
    import dataclasses

    from diagrams.cli import _uncertainty_line
    from systems.estimation.registration import register

    records = simulate_probes(
        phantom, PAPER_X_CR, paper_targets(roi_over_apex(PAPER_X_CR), 30), 500.0
    )
    u = register(phantom, records).uncertainty
    assert "minima" not in _uncertainty_line(u)
    two = dataclasses.replace(u, minima_weights=np.array([0.6, 0.4]), estimate="mean")
    assert "the mean of 2 minima (weights 0.60 0.40)" in _uncertainty_line(two)
    mode = dataclasses.replace(two, estimate="mode")
    assert "the best-fitting of 2 minima" in _uncertainty_line(mode)
