import numpy as np
import pytest

from systems.estimation.probe_log import (
    COLUMNS,
    ProbeLogError,
    ProbeLogWriter,
    ProbeRecord,
    read_probe_log,
    write_probe_log,
)


def make_record(pid, k=10, status="ok"):
    rng = np.random.default_rng(pid)
    return ProbeRecord(
        probe_id=pid,
        status=status,
        target=[0.01 * pid, 0.02, 0.0],
        contact_point=rng.normal(size=3) * 1e-2,
        normal=[0.0, 0.0, 1.0],
        positions=rng.normal(size=(k, 3)) * 1e-2,
        forces=rng.normal(size=(k, 3)),
        times=np.arange(k) * 0.1,
        probe_radius=9e-3,
        note="" if status == "ok" else "flagged, with a comma",
    )


def assert_same(a, b):
    assert a.probe_id == b.probe_id and a.status == b.status and a.note == b.note
    for name in ("target", "contact_point", "normal", "positions", "forces", "times"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.probe_radius == b.probe_radius


def test_round_trip_is_exact(tmp_path):
    records = [make_record(0), make_record(1, k=4), make_record(2, k=0, status="no_contact")]
    path = tmp_path / "log.csv"
    write_probe_log(path, records)
    back = read_probe_log(path)
    assert len(back) == 3
    for a, b in zip(records, back, strict=True):
        assert_same(a, b)
    header = path.read_text().splitlines()[0].split(",")
    assert header == COLUMNS
    assert all(
        c in ("probe_id", "status", "sample", "note")
        or c.startswith("normal_")
        or c.endswith(("_m", "_N", "_s"))
        for c in header
    ), "units in every name"


def test_every_probe_is_on_disk_before_the_next(tmp_path):
    path = tmp_path / "log.csv"
    writer = ProbeLogWriter(path)
    for pid in range(3):
        writer.write(make_record(pid))
        # Another process reading now (the writer still open) sees this probe.
        assert [r.probe_id for r in read_probe_log(path)] == list(range(pid + 1))
    writer.close()
    with ProbeLogWriter(path) as again:  # appending keeps what was there
        again.write(make_record(3))
    assert len(read_probe_log(path)) == 4


def test_bad_rows_are_reported_by_line_number(tmp_path):
    path = tmp_path / "log.csv"
    write_probe_log(path, [make_record(0), make_record(1)])
    lines = path.read_text().splitlines()
    fields = lines[3].split(",")
    fields[COLUMNS.index("force_x_N")] = "abc"
    lines[3] = ",".join(fields)
    fields = lines[14].split(",")
    fields[COLUMNS.index("status")] = "exploded"
    lines[14] = ",".join(fields)
    lines[17] = lines[17] + ",extra"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ProbeLogError) as err:
        read_probe_log(path)
    text = str(err.value)
    assert "line 4: force_x_N 'abc' is not a number" in text
    assert "line 15: status 'exploded'" in text
    assert "line 18:" in text


def test_schema_and_sample_order_are_checked(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("probe_id,status\n1,ok\n")
    with pytest.raises(ProbeLogError, match="missing columns"):
        read_probe_log(path)
    with pytest.raises(ProbeLogError, match="cannot append"):
        ProbeLogWriter(path)
    write_probe_log(path, [make_record(0, k=3)])
    lines = path.read_text().splitlines()
    lines[2], lines[3] = lines[3], lines[2]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ProbeLogError, match=r"samples \[0, 2, 1\]"):
        read_probe_log(path)


def test_record_validates_its_fields():
    with pytest.raises(ValueError, match="status"):
        make_record(0, status="great")
    with pytest.raises(ValueError, match="positions but"):
        ProbeRecord(0, "ok", [0, 0, 0], [0, 0, 0], [0, 0, 1], np.zeros((3, 3)), np.zeros((2, 3)))


@pytest.mark.parametrize(
    "name, make, message",
    [
        ("log.csv", lambda p: p.write_bytes(bytes(range(256)) * 4), "is not a text file"),
        ("data.mat", lambda p: p.write_bytes(b"\x00\xff" * 300), "palpate convert IN.mat"),
        ("folder", lambda p: p.mkdir(), "is a folder: give the probe log"),
    ],
)
def test_what_is_not_a_probe_log_is_named(tmp_path, name, make, message):
    # Issue 17, item 5: these gave UnicodeDecodeError and IsADirectoryError tracebacks.
    path = tmp_path / name
    make(path)
    with pytest.raises(ProbeLogError, match=message):
        read_probe_log(path)


@pytest.mark.parametrize(
    "scale_positions, scale_forces, message",
    [(1e3, 1.0, "is the log in mm"), (1.0, 1e3, "is the log in mN")],
)
def test_a_log_in_the_wrong_units_is_named(tmp_path, scale_positions, scale_forces, message):
    # Issue 17, item 3: a log in mm labelled m registered to z = -10800 mm, exit 0.
    from dataclasses import replace

    from models.organs import phantom_organ
    from systems.estimation.surface import SurfaceModel
    from systems.estimation.synthetic import PAPER_X_CR, roi_over_apex, simulate_probes

    surface = SurfaceModel(phantom_organ())
    targets = roi_over_apex(PAPER_X_CR).initial_design()[:5]
    records = simulate_probes(surface, PAPER_X_CR, targets, 500.0)
    write_probe_log(tmp_path / "ok.csv", records)
    assert len(read_probe_log(tmp_path / "ok.csv")) == 5
    wrong = [
        replace(
            r,
            positions=r.positions * scale_positions,
            contact_point=r.contact_point * scale_positions,
            target=r.target * scale_positions,
            forces=r.forces * scale_forces,
        )
        for r in records
    ]
    write_probe_log(tmp_path / "wrong.csv", wrong)
    with pytest.raises(ProbeLogError, match=message):
        read_probe_log(tmp_path / "wrong.csv")
