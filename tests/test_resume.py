"""A killed session resumes from its probe log (issue 17).

The quasistatic fidelity is deterministic given the seed, so a resumed
session must end exactly as the uninterrupted one: the same probe log, byte
for byte, and the same summary, timings aside. The scenario is noisy, so
the sensor noise's state (the checkpoint) matters as well as the strategy's
(replayed with the log), and the budget reaches past the 19-probe design,
so the strategy's own choices come after the kill.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from diagrams.cli import main
from diagrams.session import (
    CHECKPOINTS_FILE,
    SESSION_FILE,
    SessionError,
    resume_session,
    run_session,
)
from systems.estimation.probe_log import read_probe_log, write_probe_log

SCENARIO = "multimodal_noisy"
BUDGET = 26
KILL_AFTER = 10  # probes logged before the kill (within the design)
# What a resumed summary may differ in: how long things took, and that it was resumed.
UNCOMPARED = ("timings_s", "peak_memory_mb", "resumed")


ARGS = ["run", SCENARIO, "--fidelity", "quasistatic", "--probes", str(BUDGET)]


def _comparable(summary):
    return {k: v for k, v in summary.items() if k not in UNCOMPARED}


def _resume_as_uninterrupted(out, uninterrupted):
    """Resume the session in ``out``: its summary must be the uninterrupted
    one's, timings aside, and its log the same bytes. Returns its summary."""
    reference, summary = uninterrupted
    assert main(["run", "--resume", str(out)]) == 0
    resumed = json.loads((out / "summary.json").read_text())
    assert _comparable(resumed) == _comparable(summary)
    assert (out / "probes.csv").read_bytes() == (reference / "probes.csv").read_bytes()
    return resumed


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The session run through, and its summary as written."""
    out = tmp_path_factory.mktemp("uninterrupted") / "run"
    assert main([*ARGS, "--out", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text())


def _logged(path):
    try:
        return len(read_probe_log(path))
    except Exception:  # missing, or being written
        return 0


def test_a_session_killed_with_sigkill_resumes_to_the_uninterrupted_result(
    uninterrupted, tmp_path
):
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "diagrams.cli", *ARGS, "--out", str(out)]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    process = subprocess.Popen(
        command, cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 600
        while _logged(out / "probes.csv") < KILL_AFTER:
            assert process.poll() is None, "the session ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(signal.SIGKILL)
    finally:
        process.wait()
    assert process.returncode == -signal.SIGKILL
    killed_at = len(read_probe_log(out / "probes.csv"))
    assert KILL_AFTER <= killed_at < BUDGET
    assert not (out / "summary.json").exists()

    resumed = _resume_as_uninterrupted(out, uninterrupted)
    assert resumed["resumed"]["after_probes"] == killed_at
    assert resumed["resumed"]["noise_state_restored"]


def test_a_kill_between_the_checkpoint_and_the_log_loses_nothing(uninterrupted, tmp_path):
    # The checkpoint is written just before its probe is logged: a kill in
    # between leaves one checkpoint more than the log has probes (and may
    # leave that line half written).
    reference, _ = uninterrupted
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    os.remove(out / "summary.json")
    records = read_probe_log(reference / "probes.csv")
    write_probe_log(out / "probes.csv", records[:12])
    lines = (reference / CHECKPOINTS_FILE).read_text().splitlines()
    (out / CHECKPOINTS_FILE).write_text("\n".join(lines[:13]) + "\n" + lines[13][:20])
    resumed = _resume_as_uninterrupted(out, uninterrupted)
    assert resumed["resumed"]["after_probes"] == 12


@pytest.mark.parametrize("torn", ["between rows", "inside a row"])
def test_a_kill_inside_a_probes_rows_sets_them_aside_and_probes_it_again(
    uninterrupted, tmp_path, torn, capsys
):
    reference, _ = uninterrupted
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    os.remove(out / "summary.json")
    lines = (reference / "probes.csv").read_bytes().decode().splitlines(keepends=True)
    rows_12 = [i for i, line in enumerate(lines) if line.startswith("12,")]
    assert len(rows_12) > 5
    kept = lines[: rows_12[0] + 4]
    if torn == "inside a row":
        kept.append(lines[rows_12[4]][:25])
    (out / "probes.csv").write_bytes("".join(kept).encode())
    checkpoints = (reference / CHECKPOINTS_FILE).read_text().splitlines()
    (out / CHECKPOINTS_FILE).write_text("\n".join(checkpoints[:13]) + "\n")
    resumed = _resume_as_uninterrupted(out, uninterrupted)
    assert resumed["resumed"]["after_probes"] == 12
    # What was cut off is kept beside the log, and the user is told.
    set_aside = (out / "probes.csv.torn").read_text().splitlines()
    assert len(set_aside) == (5 if torn == "inside a row" else 4)
    assert all(line.startswith("12,") for line in set_aside)
    assert "probes.csv.torn" in capsys.readouterr().err


def test_a_finished_session_resumed_with_a_larger_budget_goes_on(uninterrupted, tmp_path):
    reference, _ = uninterrupted
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    assert main(["run", "--resume", str(out), "--probes", str(BUDGET + 2)]) == 0
    resumed = json.loads((out / "summary.json").read_text())
    assert resumed["probes"] == BUDGET + 2 and resumed["resumed"]["after_probes"] == BUDGET
    assert [r.probe_id for r in read_probe_log(out / "probes.csv")] == list(range(BUDGET + 2))


def test_what_cannot_be_resumed_is_refused_with_the_reason(uninterrupted, tmp_path, capsys):
    reference, _ = uninterrupted

    def refused(args, expected):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert expected in err and "Traceback" not in err, err

    empty = tmp_path / "empty"
    empty.mkdir()
    refused(["run", "--resume", str(empty)], "holds no session.json")
    refused(["run", "--resume", str(tmp_path / "nowhere")], "is not a folder")
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    refused(["run", "--resume", str(out), "--seed", "3"], "leave out --seed")
    refused(["run", "--resume", str(out), "--probes", "20"], f"holds {BUDGET} probes")
    session = json.loads((out / SESSION_FILE).read_text())
    session["scenario_file_sha256"] = "0" * 64
    (out / SESSION_FILE).write_text(json.dumps(session))
    refused(["run", "--resume", str(out)], "changed since the session")
    (out / SESSION_FILE).write_text("{not json")
    refused(["run", "--resume", str(out)], "cannot be read")
    refused(["run"], "name the scenario to run")
    # Nothing of the session was touched by the refusals.
    assert (out / "probes.csv").read_bytes() == (reference / "probes.csv").read_bytes()


def test_run_session_keeps_an_earlier_log_unless_told(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "probes.csv").write_text("an earlier session's log\n")
    with pytest.raises(SessionError, match="pass overwrite=True"):
        run_session(SCENARIO, 1, "quasistatic", out=str(out), progress=False, figures=False)
    assert (out / "probes.csv").read_text() == "an earlier session's log\n"


def test_a_dynamic_session_resumes_after_its_last_logged_probe(tmp_path):
    # The dynamic fidelity goes on from the log too (the robot from its safe
    # height, the sensors with new noise): the logged probes stay as they
    # were, the rest is probed, and the estimator saw every probe once.
    out = tmp_path / "run"
    run_session("silicone_artery", 2, "dynamic", out=str(out), progress=False, figures=False)
    before = (out / "probes.csv").read_bytes()
    summary, _ = resume_session(str(out), probes=4, progress=False)
    records = read_probe_log(out / "probes.csv")
    assert [r.probe_id for r in records] == [0, 1, 2, 3]
    assert (out / "probes.csv").read_bytes().startswith(before)
    assert all(r.status == "ok" for r in records), [r.note for r in records]
    assert summary["resumed"]["after_probes"] == 2 and summary["statuses"] == {"ok": 4}
    # The resumed probes came later in simulated time than the logged ones.
    assert records[2].times[0] > records[1].times[-1]
