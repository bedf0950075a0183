"""Sweeps on Dask: same results as serial runs, resume after a kill, failures
recorded, bad sweep files refused before anything runs."""

import csv
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from diagrams.cli import main
from diagrams.sweep import (
    ResultsFile,
    SweepError,
    SweepTask,
    load_sweep,
    parse_sweep,
    read_results,
    result_columns,
    run_sweep,
)
from diagrams.sweep.report import label_strategies

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# 2 scenarios x 2 strategies x 2 seeds in the fast fidelity, a few probes
# past the initial design (the registration starts at 10 usable probes).
SMALL = {
    "name": "small",
    "scenarios": ["multimodal", "silicone_artery"],
    "strategies": ["ei", "uniform"],
    "seeds": 2,
    "fidelity": "quasistatic",
    "probes": 22,
    "checkpoints": [1, 3],
}
# Columns that depend on where and when a task ran, not on what it computed.
CIRCUMSTANCE = {"wall_s", "worker"}


def write_sweep(path, data):
    with open(path, "w") as f:
        yaml.safe_dump(data, f)
    return str(path)


def same_numbers(a, b, rel=1e-9):
    """Two result rows agree on everything they computed."""
    for key in a:
        if key in CIRCUMSTANCE:
            continue
        x, y = a[key], b[key]
        try:
            fx, fy = float(x), float(y)
        except ValueError:
            if x != y:
                return f"{key}: {x!r} != {y!r}"
            continue
        if abs(fx - fy) > rel * max(abs(fx), abs(fy), 1e-12):
            return f"{key}: {x} != {y}"
    return None


def by_id(rows):
    return {r["task_id"]: r for r in rows}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The small sweep run serially in this process, without Dask."""
    out = tmp_path_factory.mktemp("serial")
    sweep = parse_sweep(SMALL)
    outcome = run_sweep(sweep, out, workers=0, progress=False)
    assert outcome.ran == 8 and outcome.failed == 0
    return by_id(read_results(outcome.results))


def test_small_sweep_on_two_workers_equals_serial_and_records_a_failing_task(tmp_path, serial):
    data = dict(SMALL, scenarios=[*SMALL["scenarios"], "no_such_organ"])
    sweep = load_sweep(write_sweep(tmp_path / "sweep.yaml", data))
    outcome = run_sweep(sweep, tmp_path / "out", workers=2, progress=False)
    assert outcome.scheduler.startswith("tcp://127.0.0.1:")
    assert (outcome.tasks, outcome.ran, outcome.failed) == (12, 12, 4)
    rows = by_id(read_results(outcome.results))
    assert len(rows) == 12
    failed = [r for r in rows.values() if r["status"] == "failed"]
    assert {r["target"] for r in failed} == {"no_such_organ"}
    for r in failed:
        assert "ScenarioError" in r["error"] and "no_such_organ" in r["error"]
        assert "multimodal" in r["error"]  # the error lists the valid names
    # The others ran on both workers and computed what the serial runs did.
    assert len({r["worker"] for r in rows.values() if r["status"] == "ok"}) == 2
    for task_id, expected in serial.items():
        assert rows[task_id]["status"] == "ok"
        assert same_numbers(rows[task_id], expected) is None, task_id
        assert os.path.exists(tmp_path / "out" / rows[task_id]["out_dir"] / "summary.json")
    # The uniform strategy's seeds differ (the seed is used, not ignored).
    a, b = (serial[f"multimodal__quasistatic__uniform__p22__affine__s{k}"] for k in (0, 1))
    assert a["map_rmse_N_per_m"] != b["map_rmse_N_per_m"]


def test_killed_sweep_resumes_without_repeating_finished_tasks(tmp_path, serial):
    path = write_sweep(tmp_path / "sweep.yaml", SMALL)
    out = tmp_path / "out"
    results = out / "results.csv"
    command = [sys.executable, "-m", "diagrams.cli", "sweep", path, "--workers", "2"]
    command += ["--out", str(out)]
    env = dict(os.environ, PYTHONPATH=REPO)
    proc = subprocess.Popen(
        command, cwd=REPO, env=env, start_new_session=True, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline:
            rows = read_results(results) if results.exists() else []
            if len(rows) >= 2:
                break
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.2)
        else:
            pytest.fail("no task finished within 300 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client, the cluster and its workers
        proc.wait()
    before = by_id(read_results(results))
    assert 2 <= len(before) < 8, "kill midway: some tasks done, some not"
    stamps = {
        task_id: os.path.getmtime(out / r["out_dir"] / "summary.json")
        for task_id, r in before.items()
    }
    done = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{8 - len(before)} run now" in done.stdout and f"{len(before)} already" in done.stdout
    # The final table and figure, made from the results file.
    assert "| multimodal | quasistatic | ei | 2 (0) |" in done.stdout
    assert (out / "table.md").exists() and (out / "curves.png").exists()
    after = by_id(read_results(results))
    assert sorted(after) == sorted(serial)
    with open(results) as f:
        assert len(list(csv.reader(f))) == 1 + 8  # each task once: none repeated
    for task_id, r in before.items():
        assert after[task_id] == r  # the same row, worker and wall time included
        assert os.path.getmtime(out / r["out_dir"] / "summary.json") == stamps[task_id]
    for task_id, expected in serial.items():
        assert same_numbers(after[task_id], expected) is None, task_id


@pytest.mark.parametrize(
    "change, field",
    [
        ({"strategies": ["ei", "thompson"]}, "strategies"),
        ({"strategies": None}, "strategies"),
        ({"seeds": -1}, "seeds"),
        ({"seeds": [0, 0]}, "seeds"),
        ({"fidelity": "fast"}, "fidelity"),
        ({"probes": "many"}, "probes"),
        ({"checkpoints": [40, 20]}, "checkpoints"),
        ({"iou_target": 1.5}, "iou_target"),
        ({"deformation": "cubic"}, "deformation"),
        ({"gp": ["fixed", "bayes"]}, "gp"),
        ({"scenarios": None}, "scenarios"),
        ({"seed": 3}, "seed"),
    ],
)
def test_invalid_sweep_file_fails_before_any_task_naming_the_field(tmp_path, change, field):
    data = {k: v for k, v in {**SMALL, **change}.items() if v is not None}
    path = write_sweep(tmp_path / "bad.yaml", data)
    with pytest.raises(SweepError, match=f"field '{field}'"):
        load_sweep(path)
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "diagrams.cli", "sweep", path, "--out", str(out)],
        cwd=REPO,
        env=dict(os.environ, PYTHONPATH=REPO),
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert f"field '{field}'" in done.stderr
    assert not out.exists()  # nothing started, nothing written


def test_not_a_mapping_and_missing_file_are_refused(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- ei\n- ucb\n")
    with pytest.raises(SweepError, match="mapping of fields"):
        load_sweep(str(path))
    with pytest.raises(SweepError, match="no sweep file"):
        load_sweep(str(tmp_path / "absent.yaml"))


def test_tasks_are_every_combination_with_unique_ids():
    datasets = ["whole_region_model_v2", "pig_liver_20150826_region1"]
    sweep = parse_sweep(dict(SMALL, datasets=datasets, fidelity=["quasistatic", "dynamic"]))
    tasks = sweep.tasks()
    assert len(tasks) == 2 * 2 * 2 * 2 + 2 * 2 * 2
    assert len({t.task_id for t in tasks}) == len(tasks)
    replay = [t for t in tasks if t.kind == "dataset"]
    assert {t.fidelity for t in replay} == {"replay"}
    assert parse_sweep(dict(SMALL, seeds=[3, 7])).seeds == [3, 7]
    # The GP's hyperparameters are an axis; the paper's fixed ones keep the
    # ids a results file from before the axis has.
    both = parse_sweep(dict(SMALL, gp=["fixed", "ml"])).tasks()
    assert len(both) == 2 * len(parse_sweep(SMALL).tasks())
    ids = {t.task_id for t in both}
    assert {t.task_id for t in parse_sweep(SMALL).tasks()} < ids
    assert sum("__gpml__" in i for i in ids) == len(both) // 2
    # The GP on log stiffness is a value of the same axis.
    logs = parse_sweep(dict(SMALL, gp=["log", "log_ml"])).tasks()
    assert {t.task_id.split("__")[3] for t in logs} == {"gplog", "gplog_ml"}
    with pytest.raises(SweepError, match="'ln' is not one of fixed, ml, log, log_ml, default"):
        parse_sweep(dict(SMALL, gp=["ln"]))


def test_a_sweep_runs_each_strategy_with_its_own_gp_unless_told():
    # What palpate run does for lse (the log GP) is what a sweep measures by
    # default; the paper's fixed GP for lse is a named variant beside it.
    own = {t.strategy: t for t in parse_sweep(dict(SMALL, strategies=["ei", "lse"])).tasks()}
    assert own["ei"].gp == "fixed" and own["lse"].gp == "log"
    assert "__gp" not in own["lse"].task_id
    fixed = [t for t in parse_sweep(dict(SMALL, strategies=["lse"], gp=["fixed"])).tasks()]
    assert {t.gp for t in fixed} == {"fixed"}
    assert all("__gpfixed__" in t.task_id for t in fixed)
    rows = [
        {"strategy": "lse", "gp": "log"},
        {"strategy": "lse", "gp": "fixed"},
        {"strategy": "ei", "gp": "fixed"},
        {"strategy": "joint", "gp": "log"},
        {"strategy": "ei"},  # a results file from before the gp column
    ]
    labels = [r["strategy"] for r in label_strategies(rows)]
    assert labels == ["lse", "lse+fixed", "ei", "joint", "ei"]


def test_the_strategy_sweeps_parts_run_each_of_its_tasks_once():
    # The strategy sweep is run in parts that fit a session; joined, their
    # results must resume the whole file with nothing run twice, and nothing
    # left over but the repeats the parts say they leave out: seeds 15-19 of
    # the strategies without random choices on the noise-free scenarios,
    # which give the same run at every seed.
    tasks = load_sweep(os.path.join(REPO, "analysis/sweeps/strategies.yaml")).tasks()
    whole = {t.task_id for t in tasks}
    repeats = {
        t.task_id
        for t in tasks
        if t.target in ("multimodal", "silicone_artery", "liver_inclusion")
        and t.strategy in ("lse", "joint", "ucb", "maxvar", "grid")
        and t.seed >= 15
    }
    assert len(repeats) == 3 * 5 * 5
    folder = os.path.join(REPO, "analysis/sweeps/parts")
    parts = [load_sweep(os.path.join(folder, f)).tasks() for f in sorted(os.listdir(folder))]
    ids = [t.task_id for tasks in parts for t in tasks]
    assert len(ids) == len(set(ids)), "a task is in two parts"
    assert set(ids) <= whole, f"not in the whole file: {sorted(set(ids) - whole)[:3]}"
    left = whole - set(ids)
    assert left == repeats, f"not in any part: {sorted(left - repeats)[:3]}"


def test_results_file_drops_a_line_cut_by_a_kill_and_refuses_other_columns(tmp_path):
    columns = result_columns([20, 40], 0.8)
    path = tmp_path / "results.csv"
    results = ResultsFile(str(path), columns)
    task = SweepTask("scenario", "multimodal", "ei", 0, "quasistatic", 22)
    results.append({"task_id": task.task_id, "status": "ok", "map_iou": 0.5})
    with open(path, "a") as f:
        f.write("cut_task,scenario,multi")  # the kill came mid-line
    reopened = ResultsFile(str(path), columns)
    assert list(reopened.rows) == [task.task_id]
    assert reopened.rows[task.task_id]["map_iou"] == "0.5"
    with open(path) as f:
        assert "cut_task" not in f.read()  # appends start on a clean line
    with pytest.raises(SweepError, match="other columns"):
        ResultsFile(str(path), result_columns([20, 60], 0.8))


def test_a_given_scheduler_runs_the_tasks_and_an_unreachable_one_is_named(tmp_path, monkeypatch):
    from distributed import LocalCluster

    from analysis.bench_sweep import noop_task
    from diagrams.sweep import runner as sweep_module

    sweep = parse_sweep(dict(SMALL, scenarios=["noop"], seeds=6))
    with LocalCluster(
        n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster:
        outcome = run_sweep(
            sweep,
            tmp_path / "out",
            scheduler=cluster.scheduler_address,
            progress=False,
            runner=noop_task,
        )
    assert outcome.scheduler == cluster.scheduler_address
    assert (outcome.ran, outcome.failed) == (12, 0)
    assert len(read_results(outcome.results)) == 12
    monkeypatch.setattr(sweep_module, "CONNECT_TIMEOUT_S", 2)
    with pytest.raises(
        SweepError, match="could not reach a Dask scheduler at 'tcp://127.0.0.1:9'"
    ):
        run_sweep(sweep, tmp_path / "other", scheduler="tcp://127.0.0.1:9", progress=False)


def test_another_sweep_into_the_same_folder_is_refused(tmp_path):
    # Issue 17, item 7: a different sweep file was appended to an existing folder.
    from diagrams.sweep.runner import _write_spec

    out = tmp_path / "out"
    out.mkdir()
    _write_spec(parse_sweep(SMALL), str(out))
    _write_spec(parse_sweep(SMALL), str(out))  # the same sweep resumes
    with pytest.raises(SweepError, match=r"another sweep \('small'; it differs in seeds, tasks\)"):
        _write_spec(parse_sweep(dict(SMALL, seeds=3)), str(out))
    (out / "sweep.json").write_text("[1, 2]")
    with pytest.raises(SweepError, match="not a sweep's record"):
        _write_spec(parse_sweep(SMALL), str(out))


def test_failed_tasks_give_a_nonzero_exit_and_a_huge_grid_needs_yes(tmp_path, capsys):
    data = dict(SMALL, scenarios=["no_such_organ"], strategies=["ei"], seeds=2)
    path = write_sweep(tmp_path / "fail.yaml", data)
    assert main(["sweep", path, "--workers", "0", "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "2 of 2 tasks failed" in err and "no_such_organ__quasistatic__ei" in err
    assert "--retry-failed" in err
    huge = write_sweep(tmp_path / "huge.yaml", dict(SMALL, seeds=5000))
    assert main(["sweep", huge, "--out", str(tmp_path / "huge")]) == 2
    assert "expands to 20000 tasks" in capsys.readouterr().err
    assert not (tmp_path / "huge").exists()
