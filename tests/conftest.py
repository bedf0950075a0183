import numpy as np
import pytest

from models.organs import phantom_organ
from systems.estimation.surface import SurfaceModel
from systems.estimation.synthetic import design_then_uniform


@pytest.fixture(scope="session")
def phantom():
    return SurfaceModel(phantom_organ())


def paper_targets(roi, n_total=119, seed=0):
    """The 19-probe initial design then uniform targets, 119 in all."""
    return design_then_uniform(roi, n_total, np.random.default_rng(seed))


RADIUS_MM = 3.16


def make_slot(
    stiffness=300.0,
    normal=(0.2, -0.1, 1.0),
    step_mm=0.2,
    n=10,
    noise_N=0.0,
    seed=0,
    centre=(10.0, 20.0, -50.0),
    offset_rows=4,
):
    """A ProbingData probe as the robot recorded it (mm, N), force linear in depth.

    ``DeformedPoints`` mimics the real files' fault: the ball-radius offset is
    applied only on the rows where ContactFlags is 1 (from ``offset_rows`` on).
    """
    rng = np.random.default_rng(seed)
    nrm = np.asarray(normal, float) / np.linalg.norm(normal)
    ball = np.asarray(centre, float)
    depth = np.arange(n) * step_mm
    current = ball - depth[:, None] * nrm
    force_n = 0.07 + stiffness * 1e-3 * depth + rng.normal(0, noise_N, n)
    flags = (np.arange(n) >= offset_rows).astype(float)
    deformed = current - flags[:, None] * RADIUS_MM * nrm
    return {
        "RefPoint": (ball + 8 * nrm)[:, None],
        "ContactBallCenter": ball[:, None],
        "ContactSurfNorm": nrm[:, None],
        "ContactPoint": (ball - RADIUS_MM * nrm)[:, None],
        "ContactForce": (0.07 * nrm)[:, None],
        "DesiredPos": current.copy(),
        "CurrentPos": current,
        "DeformedPoints": deformed,
        "DeformedForce": force_n[:, None] * nrm,
        "ContactFlags": flags[:, None],
        "Fail": np.empty((0, 0)),
        "FORCE_LIMIT_FLAG": np.zeros((1, 1)),
        "NumPointsInDepth": np.array([[float(n)]]),
        "CompletionTime": np.array([[10.0]]),
    }


# The bad-input suite's outcome per case (tests/test_bad_inputs.py), each
# test's ``user_properties`` entry of this name, counted at the end of the
# run: from the reports, which reach the controlling process under
# pytest-xdist too (the workers' own state does not).
BAD_INPUT_OUTCOME = "bad_input_outcome"
_bad_input_outcomes = {}


def pytest_runtest_logreport(report):
    if report.when != "call":
        return
    for key, value in report.user_properties:
        if key == BAD_INPUT_OUTCOME:
            _bad_input_outcomes[report.nodeid] = value


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not _bad_input_outcomes:
        return
    values = list(_bad_input_outcomes.values())
    count = {k: values.count(k) for k in ("clear", "traceback", "silent", "unclear", "destroyed")}
    terminalreporter.write_line(
        f"bad inputs: {len(values)} cases, {count['clear']} clear errors, "
        f"{count['traceback']} tracebacks, {count['silent']} silent wrong results, "
        f"{count['unclear']} unclear messages, {count['destroyed']} with earlier results changed"
    )
