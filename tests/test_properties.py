"""Property-based tests (hypothesis): whatever bytes or wrongly typed values the
readers are given, they raise only the project's own errors, which the
command line turns into one line and exit 2 (issue 17)."""

import os
import tempfile

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from diagrams.sweep import SweepError, load_sweep, parse_sweep  # noqa: E402
from models.errors import ScenarioError  # noqa: E402
from models.scenarios import load_scenario  # noqa: E402
from systems.estimation.probe_log import COLUMNS, ProbeLogError, read_probe_log  # noqa: E402
from systems.estimation.probing_data import ProbingDataError, load_probing_data  # noqa: E402

# Derandomized: the same examples on every run and machine (the project's
# randomness is seeded), and no example database left in the checkout.
SETTINGS = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def _file(suffix, content):
    fd, path = tempfile.mkstemp(suffix=suffix)
    with os.fdopen(fd, "wb" if isinstance(content, bytes) else "w") as f:
        f.write(content)
    return path


def _only(errors, call, path):
    try:
        call(path)
    except errors:
        pass
    finally:
        os.remove(path)


@SETTINGS
@given(st.binary(max_size=2000))
def test_the_probe_log_reader_on_random_bytes(data):
    _only(ProbeLogError, read_probe_log, _file(".csv", data))


_cell = st.one_of(
    st.text(max_size=8),
    st.integers(-(10**6), 10**6).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "nan", "inf", "-1", "ok", "1e400", "0x10"]),
)


@SETTINGS
@given(st.lists(st.lists(_cell, min_size=len(COLUMNS), max_size=len(COLUMNS)), max_size=6))
def test_the_probe_log_reader_on_wrong_but_typed_rows(rows):
    lines = [",".join(COLUMNS)] + [
        ",".join(c.replace(",", ";").replace("\n", " ") for c in r) for r in rows
    ]
    _only(ProbeLogError, read_probe_log, _file(".csv", "\n".join(lines) + "\n"))


@SETTINGS
@given(st.binary(max_size=2000))
def test_the_mat_reader_on_random_bytes(data):
    _only(ProbingDataError, load_probing_data, _file(".mat", data))


@SETTINGS
@given(st.one_of(st.binary(max_size=1000), st.text(max_size=400)))
def test_the_scenario_loader_on_random_files(data):
    _only(ScenarioError, load_scenario, _file(".yaml", data))


_value = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(10**12), 10**12),
        st.floats(allow_nan=True),
        st.text(max_size=12),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=8,
)
_fields = st.sampled_from(
    [
        "name",
        "scenarios",
        "datasets",
        "strategies",
        "gp",
        "seeds",
        "fidelity",
        "probes",
        "checkpoints",
        "iou_target",
        "deformation",
        "extra",
    ]
)


@SETTINGS
@given(st.dictionaries(_fields, _value, max_size=8))
def test_the_sweep_file_on_wrong_but_typed_values(data):
    try:
        sweep = parse_sweep(data)
    except SweepError:
        return
    assert len(sweep.tasks()) >= 1  # what it accepts, it can run


@SETTINGS
@given(st.one_of(st.binary(max_size=1000), st.text(max_size=400)))
def test_the_sweep_loader_on_random_files(data):
    _only(SweepError, load_sweep, _file(".yaml", data))
