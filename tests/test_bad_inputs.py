"""Bad inputs to every subcommand (issue 17): each exits 2 with one line that
names the input and what to do (a file's bad rows listed below it), before
any work, and leaves what was there.

Each case is run through ``palpate``'s ``main`` as a user would type it and
classified: a *clear error* (the expected exit status, one line naming
what is wrong, nothing already recorded changed), a *traceback* (an
exception out of ``main``, "Traceback" in the output, or exit 1, the
internal-error status, for a user's mistake), a *silent wrong result*
(exit 0 where the input is wrong and nothing said so) or *unclear* (the
status is right but the message does not name the problem). Every case
must be a clear error; the counts are printed at the end of the test run
(``conftest.pytest_terminal_summary``).

The numbered items of issue 17 have cases named ``item_N_...``.
"""

import json
import os
import shutil

import numpy as np
import pytest
import trimesh

from diagrams.cli import main
from systems.estimation.probe_log import read_probe_log, write_probe_log

# (name, argv, expected exit status, text the message must hold). In argv,
# {kit} is the folder of valid inputs, {tmp} the case's own folder; the kit
# holds: log.csv (a 25-probe log of the phantom, m), phantom.obj (its mesh,
# m), phantom_mm.obj, scenario.yaml (one scenario), sweep.yaml, a binary
# file, an empty file, a text file, and a folder.
CASES = []


def case(name, argv, message, status=2):
    CASES.append(pytest.param(argv, status, message, id=name))


# -- files given where an input is expected: missing, a folder, empty, binary,
#    text of another kind ------------------------------------------------------

INPUTS = {
    "register_mesh": [
        "register",
        "--mesh",
        "{X}",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/r.json",
    ],
    "register_probes": [
        "register",
        "--mesh",
        "{kit}/phantom.obj",
        "--probes",
        "{X}",
        "--out",
        "{tmp}/r.json",
    ],
    "replay": ["replay", "{X}", "--out", "{tmp}/out"],
    "convert": ["convert", "{X}", "{tmp}/out.csv"],
    "scenarios": ["scenarios", "{X}"],
    "run_file": ["run", "{X}", "--fidelity", "quasistatic", "--out", "{tmp}/out"],
    "sweep": ["sweep", "{X}", "--workers", "0", "--out", "{tmp}/out"],
}
# What the message must say for each kind of file (the command's own wording
# may add to it).
KINDS = {
    "missing": ("{tmp}/nothing_here.dat", "nothing_here.dat"),
    "folder": ("{kit}/folder", "folder"),
    "empty": ("{kit}/empty.dat", "empty.dat"),
    "binary": ("{kit}/binary.dat", "binary.dat"),
    "text": ("{kit}/notes.txt", "notes.txt"),
}
for command, argv in INPUTS.items():
    for kind, (path, says) in KINDS.items():
        # Scenario files and sweeps need a .yaml name to be taken as files.
        if command in ("run_file", "scenarios", "sweep"):
            path = path.rsplit(".", 1)[0] + ".yaml" if "." in path[-5:] else path
            says = says.rsplit(".", 1)[0] + ".yaml" if "." in says else says
        case(
            f"{command}_input_{kind}",
            [path if a == "{X}" else a for a in argv],
            says,
        )

# -- outputs that cannot be written --------------------------------------------

OUTPUTS = {
    "register_out": (
        ["register", "--mesh", "{kit}/phantom.obj", "--probes", "{kit}/log.csv", "--out", "{O}"],
        "file",
    ),
    "convert_out": (["convert", "{kit}/binary.mat", "{O}"], "file"),
    "demo_out": (["demo", "--probes", "12", "--out", "{O}"], "folder"),
    "replay_out": (["replay", "{kit}/log.csv", "--out", "{O}"], "folder"),
    "run_out": (["run", "silicone_artery", "--out", "{O}"], "folder"),
    "run_html": (
        ["run", "silicone_artery", "--out", "{tmp}/out", "--meshcat-html", "{O}"],
        "file",
    ),
    "sweep_out": (["sweep", "{kit}/sweep.yaml", "--workers", "0", "--out", "{O}"], "folder"),
}
for command, (argv, want) in OUTPUTS.items():
    wrong = {
        "under_a_file": ("{kit}/notes.txt/below", "is a file, not a folder"),
        # A folder where a file is wanted, a file where a folder is.
        "wrong_kind": (
            ("{kit}/folder", "folder") if want == "file" else ("{kit}/notes.txt", "is a file")
        ),
    }
    for kind, (path, says) in wrong.items():
        case(f"{command}_{kind}", [path if a == "{O}" else a for a in argv], says)

# -- numbers ---------------------------------------------------------------------

NUMBERS = [
    ("demo", "--probes", ["0", "-3", "many", "2.5"]),
    ("demo", "--seed", ["-1", "1.5", "x"]),
    ("run", "--probes", ["0", "-1", "ten"]),
    ("run", "--seed", ["-1", "0x"]),
    ("replay", "--initial", ["2", "-1", "x"]),
    ("replay", "--probes", ["-1", "x"]),
    ("replay", "--seed", ["-1"]),
    ("replay", "--grid-n", ["0", "1", "x"]),
    ("register", "--touch-noise-mm", ["-0.1", "0", "nan", "inf", "x"]),
    ("register", "--cad-error-mm", ["-1", "nan", "inf", "x"]),
    ("register", "--max-misalignment-deg", ["-5", "nan", "inf"]),
    ("register", "--max-misalignment-mm", ["-5", "nan", "inf"]),
    ("sweep", "--workers", ["-1", "x"]),
]
BASE = {
    "demo": ["demo", "--out", "{tmp}/out"],
    "run": ["run", "silicone_artery", "--out", "{tmp}/out"],
    "replay": ["replay", "{kit}/log.csv", "--out", "{tmp}/out"],
    "register": [
        "register",
        "--mesh",
        "{kit}/phantom.obj",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/r.json",
    ],
    "sweep": ["sweep", "{kit}/sweep.yaml", "--out", "{tmp}/out"],
}
for command, flag, values in NUMBERS:
    for value in values:
        case(f"{command}_{flag.strip('-')}_{value}", [*BASE[command], flag, value], flag)

for values, says in [
    (["nan", "0", "0", "0", "0", "0"], "--initial-guess"),
    (["0", "0", "inf", "0", "0", "0"], "--initial-guess"),
    (["0", "0", "0", "0", "0", "1e9"], "--initial-guess"),
    (["0", "0", "5000", "0", "0", "0"], "--initial-guess"),
]:
    case(
        f"register_initial_guess_{'_'.join(values)}",
        [*BASE["register"], "--initial-guess", *values],
        says,
    )
case(
    "register_initial_guess_too_few",
    [*BASE["register"], "--initial-guess", "0", "0"],
    "--initial-guess",
)

# -- choices, flags and commands -------------------------------------------------

for command, flag in [
    ("demo", "--strategy"),
    ("run", "--strategy"),
    ("replay", "--strategy"),
    ("run", "--fidelity"),
    ("run", "--deformation"),
    ("run", "--registration"),
    ("register", "--method"),
    ("register", "--deformation"),
    ("register", "--mesh-units"),
    ("register", "--estimate"),
    ("replay", "--gp"),
    ("demo", "--noise"),
]:
    case(f"{command}_{flag.strip('-')}_unknown", [*BASE[command], flag, "bogus"], "invalid choice")
case(
    "item_5_a_mat_file_as_the_probe_log",
    [*BASE["register"][:4], "{kit}/binary.mat", "--out", "{tmp}/r.json"],
    "binary.mat is not a text file",
)
case("unknown_command", ["palpitate"], "invalid choice")
case("no_command", [], "required")
case("unknown_flag", ["run", "silicone_artery", "--fast"], "unrecognized arguments")
case(
    "register_without_mesh",
    ["register", "--probes", "{kit}/log.csv", "--out", "{tmp}/r.json"],
    "--mesh",
)
case("run_unknown_scenario", ["run", "no_such_organ", "--out", "{tmp}/out"], "no_such_organ")
case(
    "run_unknown_scenario_in_file",
    ["run", "{kit}/scenario.yaml:nobody", "--out", "{tmp}/out"],
    "nobody",
)
case("run_without_scenario", ["run", "--out", "{tmp}/out"], "name the scenario")
case("run_resume_not_a_session", ["run", "--resume", "{kit}/folder"], "holds no session.json")
case(
    "run_resume_with_settings",
    ["run", "--resume", "{kit}/folder", "--strategy", "lse"],
    "leave out --strategy",
)
case("scenarios_unknown_name_in_file", ["scenarios", "{kit}/scenario.yaml:nobody"], "nobody")
for flag, value in (("--lcm-url", "udpm://239.255.76.67:7667?ttl=0"), ("--level", "servo")):
    case(
        f"run_{flag.strip('-').replace('-', '_')}_without_hardware",
        ["run", "silicone_artery", flag, value, "--out", "{tmp}/out"],
        "only go with --hardware",
    )
case(
    "run_clock_at_the_probe_level",
    ["run", "silicone_artery", "--hardware", "--level", "probe", "--clock", "wall"]
    + ["--out", "{tmp}/out"],
    "the servo level's",
)
case("run_level_unknown", ["run", "silicone_artery", "--hardware", "--level", "joint"], "--level")
case("robot_sim_clock_unknown", ["robot-sim", "silicone_artery", "--clock", "now"], "--clock")

# -- probe logs that parse but are wrong ----------------------------------------


def _log_case(name, message, edit, command="register", status=2):
    """A case on a copy of the kit's log changed by ``edit(records)``
    (returns the records to write, or text)."""
    argv = {
        "register": [
            "register",
            "--mesh",
            "{kit}/phantom.obj",
            "--probes",
            "{tmp}/log.csv",
            "--out",
            "{tmp}/r.json",
        ],
        "replay": ["replay", "{tmp}/log.csv", "--out", "{tmp}/out"],
    }[command]
    EDITS[name] = edit
    case(name, argv, message, status)


EDITS = {}


def _scaled(records, positions=1.0, forces=1.0):
    for r in records:
        r.positions = r.positions * positions
        r.contact_point = r.contact_point * positions
        r.target = r.target * positions
        r.forces = r.forces * forces
    return records


def _renumbered_copy(records):
    copies = [type(r)(**{**r.__dict__, "probe_id": r.probe_id + len(records)}) for r in records]
    return records + copies


for command in ("register", "replay"):
    _log_case(
        f"item_3_{command}_log_in_mm_labelled_m",
        "mm",
        lambda rs: _scaled(rs, positions=1e3),
        command,
    )
    _log_case(f"item_3_{command}_forces_in_mN", "mN", lambda rs: _scaled(rs, forces=1e3), command)
    _log_case(
        f"item_3_{command}_probes_duplicated_under_new_ids", "repeat", _renumbered_copy, command
    )
    _log_case(f"{command}_log_header_only", "0 usable probes", lambda rs: [], command)
    _log_case(
        f"{command}_log_with_a_column_missing",
        "force_z_N",
        lambda rs: "\n".join(",".join(line.split(",")[:-2]) for line in _text(rs).splitlines()),
        command,
    )
    _log_case(
        f"{command}_log_with_a_word_for_a_number",
        "position_x_m",
        lambda rs: _text(rs).replace(repr(float(rs[3].positions[2, 0])), "abc", 1),
        command,
    )
    _log_case(
        f"{command}_log_with_an_unknown_status",
        "status",
        lambda rs: _text(rs).replace(",ok,", ",fine,", 1),
        command,
    )
for command in ("register", "replay"):
    argv = {
        "register": [*BASE["register"][:4], "{kit}/LOG", "--out", "{tmp}/r.json"],
        "replay": ["replay", "{kit}/LOG", "--out", "{tmp}/out"],
    }[command]
    for log, says in (("soft_in_mN.csv", "forces in mN"), ("small_in_mm.csv", "positions in mm")):
        case(
            f"item_3_{command}_{log[:-4]}_by_its_stiffness",
            [a.replace("LOG", log) for a in argv],
            says,
        )
_log_case("item_8_register_on_3_probes", "3 usable probes", lambda rs: rs[:3])
_log_case(
    "register_on_no_usable_probe",
    "usable",
    lambda rs: [type(r)(**{**r.__dict__, "status": "no_contact"}) for r in rs],
)


def _synthetic_log(path, stiffness, position_scale=1.0, force_scale=1.0):
    """A log of nine probes on a flat tissue of ``stiffness`` (N/m) about the
    origin, written with its positions and forces multiplied by the scales
    (a log in mm or mN whose numbers pass the size checks)."""
    from systems.estimation.probe_log import ProbeRecord

    n = np.array([0.0, 0.0, 1.0])
    depths = 0.3e-3 * np.arange(1, 11)
    records = []
    for i, (x, y) in enumerate(np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1])).reshape(2, -1).T):
        contact = np.array([x, y, 0.0]) * 1e-3
        positions = contact - depths[:, None] * n
        forces = (stiffness * depths + 0.01 * np.sin(7 * depths / 1e-3 + i))[:, None] * n
        records.append(
            ProbeRecord(
                i,
                "ok",
                contact * position_scale,
                contact * position_scale,
                n,
                positions * position_scale,
                forces * force_scale,
                times=0.1 * np.arange(10) + i,
                probe_radius=0.009 * position_scale,
            )
        )
    write_probe_log(path, records)


def _text(records):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "log.csv")
        write_probe_log(path, records)
        with open(path) as f:
            return f.read()


# -- meshes ----------------------------------------------------------------------

case(
    "item_6_mesh_in_mm_without_mesh_units",
    [
        "register",
        "--mesh",
        "{kit}/phantom_mm.obj",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/r.json",
    ],
    "--mesh-units mm",
)
case(
    "item_6_mesh_in_m_said_to_be_mm",
    [
        *BASE["register"][:1],
        "--mesh",
        "{kit}/phantom.obj",
        "--mesh-units",
        "mm",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/r.json",
    ],
    "--mesh-units m",
)
case(
    "item_6_binary_mesh",
    [
        "register",
        "--mesh",
        "{kit}/binary.stl",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/r.json",
    ],
    "binary.stl",
)
case(
    "mesh_of_points_only",
    [
        "register",
        "--mesh",
        "{kit}/points.ply",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/r.json",
    ],
    "points.ply",
)
case(
    "mesh_unknown_format",
    [
        "register",
        "--mesh",
        "{kit}/notes.txt",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/r.json",
    ],
    "notes.txt",
)

# -- scenario files --------------------------------------------------------------

SCENARIO_EDITS = {
    "unknown_field": ("colour: red\n", "colour"),
    "radius_a_word": ("probe: { radius_m: big }\n", "radius_m"),
    "radius_negative": ("probe: { radius_m: -0.009 }\n", "radius_m"),
    "roi_of_two_points": ("roi_xy_m: [[0, 0], [0.01, 0]]\n", "roi_xy_m"),
    "roi_in_mm": ("roi_xy_m: [[-15, -15], [15, -15], [15, 15], [-15, 15]]\n", "roi_xy_m"),
    "unknown_generator": ("organ: { generator: kidney }\n", "kidney"),
    "missing_mesh_file": ('organ: { generator: "", mesh_file: nowhere.obj }\n', "nowhere.obj"),
    "negative_modulus": ("organ: { base_modulus_Pa: -1.0e5 }\n", "modulus"),
    "unknown_strategy": ("estimator: { strategy: bogus }\n", "bogus"),
    "negative_noise": ("sensor: { position_noise_m: -0.001 }\n", "noise"),
}
for name, (_line, says) in SCENARIO_EDITS.items():
    case(
        f"scenario_{name}",
        [
            "run",
            f"{{kit}}/scenario_{name}.yaml",
            "--fidelity",
            "quasistatic",
            "--out",
            "{tmp}/out",
        ],
        says,
    )
case("scenario_yaml_syntax", ["scenarios", "{kit}/broken.yaml"], "broken.yaml")
case("scenario_control_character", ["scenarios", "{kit}/control.yaml"], "control.yaml")

# -- sweep files -----------------------------------------------------------------

SWEEP_EDITS = {
    "unknown_key": ("colour: red\n", "colour"),
    "seeds_zero": ("seeds: 0\n", "seeds"),
    "seeds_negative": ("seeds: -3\n", "seeds"),
    "seeds_a_word": ("seeds: many\n", "seeds"),
    "item_7_seeds_a_billion": ("seeds: 1000000000\n", "seeds"),
    "item_7_seeds_a_hundred_thousand": ("seeds: 100000\n", "seeds"),
    "item_7_more_tasks_than_2000": ("seeds: 3000\n", "--yes"),
    "item_7_name_leaves_the_folder": ("name: ../../x\n", "name"),
    "unknown_strategy": ("strategies: [bogus]\n", "bogus"),
    "unknown_fidelity": ("fidelity: fast\n", "fast"),
    "probes_zero": ("probes: 0\n", "probes"),
    "checkpoint_negative": ("checkpoints: [-5]\n", "checkpoints"),
    "iou_target_above_one": ("iou_target: 1.5\n", "iou_target"),
    "nothing_to_run": ("scenarios: []\n", "scenarios"),
}
for name, (_line, says) in SWEEP_EDITS.items():
    case(
        name if name.startswith("item") else f"sweep_{name}",
        ["sweep", f"{{kit}}/sweep_{name}.yaml", "--workers", "0", "--out", "{tmp}/out"],
        says,
    )
case(
    "item_7_another_sweep_into_a_sweeps_folder",
    ["sweep", "{kit}/sweep_other.yaml", "--workers", "0", "--out", "{tmp}/done"],
    "another sweep",
)
case(
    "item_7_a_sweep_whose_tasks_all_fail",
    ["sweep", "{kit}/sweep_failing.yaml", "--workers", "0", "--out", "{tmp}/out"],
    "failed",
    status=1,
)

# -- what was already there -------------------------------------------------------

case(
    "item_1_run_with_a_bad_flag_keeps_the_log",
    ["run", "silicone_artery", "--seed", "-1", "--out", "{tmp}/done"],
    "--seed",
)
case(
    "item_1_replay_with_a_bad_flag_keeps_the_log",
    ["replay", "{kit}/log.csv", "--seed", "-1", "--out", "{tmp}/done"],
    "--seed",
)
case(
    "item_10_run_into_an_earlier_session",
    ["run", "silicone_artery", "--out", "{tmp}/done"],
    "--overwrite",
)
case("demo_into_an_earlier_run", ["demo", "--out", "{tmp}/done"], "--overwrite")
case(
    "replay_into_an_earlier_run", ["replay", "{kit}/log.csv", "--out", "{tmp}/done"], "--overwrite"
)
case(
    "item_2_convert_onto_its_input",
    ["convert", "{tmp}/done/probes.csv", "{tmp}/done/probes.csv"],
    "input itself",
)
case(
    "convert_onto_an_earlier_log",
    ["convert", "{kit}/binary.mat", "{tmp}/done/probes.csv"],
    "--overwrite",
)
case(
    "register_onto_an_earlier_result",
    [
        "register",
        "--mesh",
        "{kit}/phantom.obj",
        "--probes",
        "{kit}/log.csv",
        "--out",
        "{tmp}/done/summary.json",
    ],
    "--overwrite",
)
case(
    "item_9_meshcat_host_bogus",
    [
        "run",
        "silicone_artery",
        "--out",
        "{tmp}/out",
        "--meshcat-html",
        "{tmp}/r.html",
        "--meshcat-host",
        "no such host!",
    ],
    "--meshcat-host",
)


# -- the kit ------------------------------------------------------------------------

SCENARIO = """\
test_slab:
  description: "a slab, for the bad-input cases"
  probe: { radius_m: 0.009, resolution_hint_m: 0.002 }
  organ: { generator: ellipsoid_r30, base_modulus_Pa: 1.5e5 }
  roi_xy_m: [[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]]
"""
SWEEP = """\
name: tiny
scenarios: [silicone_artery]
strategies: [ei]
seeds: 1
fidelity: quasistatic
probes: 3
"""


def _merge(base, line, inner=None):
    """A YAML mapping (or its entry ``inner``) with one key replaced or added
    (a mapping's keys merged into the one there)."""
    import yaml

    data = yaml.safe_load(base)
    edit = yaml.safe_load(line)
    target = data[inner] if inner else data
    for k, v in edit.items():
        if isinstance(v, dict) and isinstance(target.get(k), dict):
            target[k] = {**target[k], **v}
        else:
            target[k] = v
    return yaml.safe_dump(data)


@pytest.fixture(scope="module")
def kit(tmp_path_factory):
    from systems.estimation.surface import SurfaceModel  # noqa: F401 (the mesh loader)

    kit = tmp_path_factory.mktemp("kit")
    demo = kit / "demo"
    assert main(["demo", "--probes", "25", "--noise", "none", "--out", str(demo)]) == 0
    shutil.copy(demo / "probes.csv", kit / "log.csv")
    shutil.copy(demo / "phantom.obj", kit / "phantom.obj")
    mesh = trimesh.load(kit / "phantom.obj", force="mesh")
    mesh.copy().apply_scale(1e3).export(kit / "phantom_mm.obj")
    trimesh.PointCloud(mesh.vertices).export(kit / "points.ply")
    (kit / "folder").mkdir()
    for name in ("empty.dat", "empty.yaml"):
        (kit / name).write_bytes(b"")
    rng = np.random.default_rng(0)
    for name in ("binary.dat", "binary.yaml", "binary.mat", "binary.stl"):
        (kit / name).write_bytes(bytes(rng.integers(0, 256, 4000, dtype=np.uint8)))
    for name in ("notes.txt", "notes.yaml"):
        (kit / name).write_text("These are my notes, not data.\n")
    _synthetic_log(kit / "soft_in_mN.csv", 150.0, force_scale=1e3)
    _synthetic_log(kit / "small_in_mm.csv", 500.0, position_scale=1e3)
    (kit / "scenario.yaml").write_text(SCENARIO)
    for name, (line, _) in SCENARIO_EDITS.items():
        (kit / f"scenario_{name}.yaml").write_text(_merge(SCENARIO, line, "test_slab"))
    (kit / "broken.yaml").write_text("test_slab:\n  probe: { radius_m: [0.009\n")
    (kit / "control.yaml").write_text('test_slab:\n  description: "a\x07b"\n')
    (kit / "sweep.yaml").write_text(SWEEP)
    for name, (line, _) in SWEEP_EDITS.items():
        (kit / f"sweep_{name}.yaml").write_text(_merge(SWEEP, line))
    (kit / "sweep_other.yaml").write_text(SWEEP.replace("seeds: 1", "seeds: 2"))
    (kit / "sweep_failing.yaml").write_text(SWEEP.replace("silicone_artery", "nobody_here"))
    return kit


@pytest.fixture
def outcome_of(request):
    """Records the case's outcome for the run's count (conftest.py)."""
    import conftest

    def record(outcome):
        request.node.user_properties.append((conftest.BAD_INPUT_OUTCOME, outcome))

    return record


def _prepare(name, kit, tmp):
    """The case's folder: an earlier run's outputs in done/, its edited log."""
    done = tmp / "done"
    done.mkdir()
    shutil.copy(kit / "log.csv", done / "probes.csv")
    (done / "summary.json").write_text(json.dumps({"an earlier": "result"}))
    if name in EDITS:
        edited = EDITS[name](read_probe_log(kit / "log.csv"))
        if isinstance(edited, str):
            (tmp / "log.csv").write_text(edited)
        else:
            write_probe_log(tmp / "log.csv", edited)
    if "another_sweep" in name:
        assert main(["sweep", str(kit / "sweep.yaml"), "--workers", "0", "--out", str(done)]) == 0
    return {p: p.read_bytes() for p in sorted(done.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("argv, status, message", CASES)
def test_a_bad_input_is_a_clear_error(
    kit, tmp_path, capsys, outcome_of, request, argv, status, message
):
    name = request.node.callspec.id
    before = _prepare(name, kit, tmp_path)
    capsys.readouterr()
    args = [a.replace("{kit}", str(kit)).replace("{tmp}", str(tmp_path)) for a in argv]
    message = message.replace("{kit}", str(kit)).replace("{tmp}", str(tmp_path))
    try:
        try:
            code = main(args)
        except SystemExit as exit_:  # argparse's usage errors
            code = exit_.code
    except Exception as err:  # noqa: BLE001 (what is measured here)
        outcome_of("traceback")
        pytest.fail(f"{type(err).__name__} out of main: {err}")
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("palpate")]
    if code == 1 and status != 1 or "Traceback" in err or "internal error" in err:
        outcome = "traceback"
    elif code == 0:
        outcome = "silent"
    elif code != status or not lines or message not in err:
        outcome = "unclear"
    else:
        outcome = "clear"
    after = {p: p.read_bytes() for p in sorted((tmp_path / "done").rglob("*")) if p.is_file()}
    if outcome == "clear" and after != before:
        outcome = "destroyed"
    outcome_of(outcome)
    assert outcome == "clear", f"{outcome}: exit {code}, stderr:\n{err}"
