"""A user's own scenario file: one scenario or named ones, mesh paths relative
to the file, run and listed from the command line."""

import json
import os

import pytest

from diagrams.cli import main
from models.data import data_dir
from models.errors import ScenarioError
from models.organs import phantom_organ
from models.scenarios import load_scenario, organ_mesh, scenario_names

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ONE = """\
description: "my phantom"
probe: { radius_m: 0.009, resolution_hint_m: 0.002 }
organ:
  generator: ""
  mesh_file: meshes/phantom_mm.obj
  mesh_scale: 0.001
  base_modulus_Pa: 1.5e5
X_CR:
  translation: [0.005, 0.010, -0.015]
  rotation: !Rpy { deg: [11.46, -11.46, 5.73] }
roi_xy_m: [[-0.023, -0.026], [0.017, -0.026], [0.017, 0.014], [-0.023, 0.014]]
estimator: { strategy: uniform }
"""


@pytest.fixture
def user_files(tmp_path):
    """A folder as a user would make it: an organ mesh in mm beside scenario files."""
    (tmp_path / "meshes").mkdir()
    mesh = phantom_organ()
    mesh.apply_scale(1e3)
    mesh.export(tmp_path / "meshes" / "phantom_mm.obj")
    (tmp_path / "one.yaml").write_text(ONE)
    indented = "".join("  " + line + "\n" for line in ONE.splitlines())
    (tmp_path / "two.yaml").write_text(f"first:\n{indented}second:\n{indented}")
    return tmp_path


def test_a_file_of_one_scenario_resolves_its_mesh_against_the_file(user_files, monkeypatch):
    monkeypatch.chdir(REPO)  # not the file's folder
    s = load_scenario(str(user_files / "one.yaml"))
    assert s.organ.mesh_file == str(user_files / "meshes" / "phantom_mm.obj")
    assert s.estimator.strategy == "uniform"
    mesh = organ_mesh(s)
    assert mesh.extents.max() == pytest.approx(phantom_organ().extents.max(), rel=1e-6)
    assert scenario_names(str(user_files / "one.yaml")) == ["one"]


def test_named_scenarios_in_a_file_are_chosen_by_name(user_files):
    two = str(user_files / "two.yaml")
    assert scenario_names(two) == ["first", "second"]
    assert load_scenario(f"{two}:second").description == "my phantom"
    with pytest.raises(ScenarioError, match="2 scenarios .*first, second.*:NAME"):
        load_scenario(two)
    with pytest.raises(ScenarioError, match="unknown scenario 'third'.*first, second"):
        load_scenario(f"{two}:third")
    with pytest.raises(ScenarioError, match="holds one scenario"):
        load_scenario(f"{user_files / 'one.yaml'}:first")
    with pytest.raises(ScenarioError, match="no scenario file"):
        load_scenario(str(user_files / "absent.yaml"))


def test_palpate_scenarios_lists_one_scenario_of_a_file_by_name(user_files, capsys):
    from diagrams.cli import main

    two = str(user_files / "two.yaml")
    assert main(["scenarios", f"{two}:second"]) == 0
    out = capsys.readouterr().out
    assert "second" in out and "my phantom" in out and "first" not in out
    assert main(["scenarios", f"{two}:third"]) == 2
    assert "unknown scenario 'third'" in capsys.readouterr().err


def test_a_bad_field_in_a_users_file_is_named(user_files):
    bad = user_files / "bad.yaml"
    bad.write_text(ONE.replace("strategy: uniform", "strategy: thompson"))
    with pytest.raises(ScenarioError, match="estimator.strategy: 'thompson'"):
        load_scenario(str(bad))
    missing = user_files / "missing.yaml"
    missing.write_text(ONE.replace("meshes/phantom_mm.obj", "meshes/liver.obj"))
    with pytest.raises(ScenarioError, match="organ.mesh_file: .*liver.obj does not exist"):
        load_scenario(str(missing))


def test_palpate_runs_and_lists_a_users_scenario_file(user_files, tmp_path, capsys):
    out = tmp_path / "run"
    spec = f"{user_files / 'two.yaml'}:first"
    args = ["run", spec, "--fidelity", "quasistatic", "--probes", "12", "--out", str(out)]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == spec and summary["probes"] == 12
    assert summary["statuses"] == {"ok": 12}
    # The file's own estimator settings hold unless the command line says otherwise.
    assert summary["strategy"] == "uniform"
    assert summary["registration_rms_mm"] < 1.0, "the paper's pose, 12 noise-free probes"
    capsys.readouterr()
    assert main(["scenarios", str(user_files / "two.yaml")]) == 0
    text = capsys.readouterr().out
    assert "first" in text and "second" in text and "my phantom" in text


def test_the_readmes_liver_scenario_loads_the_shared_mesh():
    path = os.path.join(REPO, "analysis", "scenarios", "shared_liver.yaml")
    if not os.path.exists(os.path.join(data_dir(), "organs", "liver-smooth.obj")):
        pytest.skip("the shared data (../shared/data/organs/liver-smooth.obj) is absent")
    s = load_scenario(path)
    mesh = organ_mesh(s)
    assert 0.15 < mesh.extents.max() < 0.25  # a 200 mm liver
    # The organ frame's origin is the surface point in the middle of the ROI.
    assert abs(mesh.vertices[:, 2].max() - 0.0) < 0.01


def test_a_folder_or_a_binary_file_is_refused_with_what_to_give(tmp_path):
    from diagrams.sweep import SweepError, load_sweep

    folder = tmp_path / "folder.yaml"
    folder.mkdir()
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ScenarioError, match="is a folder: give the scenario file"):
        load_scenario(str(folder))
    with pytest.raises(ScenarioError, match="not a text file: give a scenario file"):
        load_scenario(str(binary))
    with pytest.raises(SweepError, match="not a text file: give a sweep file"):
        load_sweep(str(binary))


DRAWN = ONE.replace(
    """X_CR:
  translation: [0.005, 0.010, -0.015]
  rotation: !Rpy { deg: [11.46, -11.46, 5.73] }""",
    """X_CR:
  translation: !UniformVector { min: [0.0, 0.005, -0.02], max: [0.01, 0.015, -0.01] }
  rotation: !Rpy
    deg: !UniformVector { min: [1.46, -21.46, -4.27], max: [21.46, -1.46, 15.73] }""",
)


def test_a_true_pose_given_as_a_distribution_is_drawn_per_seed(tmp_path):
    import numpy as np

    from models.scenarios import X_CR, realize_pose
    from systems.estimation.pose import pose_parameters_mm_deg

    (tmp_path / "meshes").mkdir()
    phantom_organ().apply_scale(1e3).export(tmp_path / "meshes" / "phantom_mm.obj")
    (tmp_path / "drawn.yaml").write_text(DRAWN)
    scenario = load_scenario(str(tmp_path / "drawn.yaml"))
    with pytest.raises(ScenarioError, match="realize_pose"):
        X_CR(scenario)
    poses = [X_CR(realize_pose(scenario, seed)) for seed in range(6)]
    np.testing.assert_array_equal(poses[2], X_CR(realize_pose(scenario, 2)))
    params = np.array([pose_parameters_mm_deg(T) for T in poses])
    assert len({tuple(p.round(6)) for p in params}) == 6
    lo = np.array([0.0, 5.0, -20.0, 1.46, -21.46, -4.27])
    hi = np.array([10.0, 15.0, -10.0, 21.46, -1.46, 15.73])
    assert np.all((params >= lo - 1e-9) & (params <= hi + 1e-9))
    # A fixed pose is its own draw.
    fixed = realize_pose(scenario, 0)
    assert realize_pose(fixed, 5) is fixed


def test_a_session_on_a_drawn_pose_scores_against_its_own_draw(tmp_path, capsys):
    (tmp_path / "meshes").mkdir()
    phantom_organ().apply_scale(1e3).export(tmp_path / "meshes" / "phantom_mm.obj")
    (tmp_path / "drawn.yaml").write_text(DRAWN)
    truths = []
    for seed in (0, 1):
        out = tmp_path / f"run{seed}"
        spec = str(tmp_path / "drawn.yaml")
        args = ["run", spec, "--fidelity", "quasistatic", "--probes", "14"]
        assert main([*args, "--seed", str(seed), "--out", str(out)]) == 0
        summary = json.loads((out / "summary.json").read_text())
        truths.append(summary["true_parameters"])
        assert summary["registration_rms_mm"] < 2.0, summary["registration_rms_mm"]
    assert truths[0] != truths[1]
