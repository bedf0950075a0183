"""The probe record and its tidy CSV log: one row per depth sample, SI units.

Columns (the unit is in the name; frames: R is the robot/tool frame):

======================  ==================================================
``probe_id``            integer, unique per probe, in probing order
``status``              ``ok``, ``no_contact``, ``force_limit``,
                        ``sensor_fault``, ``timeout`` or ``rejected``
``sample``              0-based index of the depth sample; -1 on the single
                        row of a probe that recorded no sample
``time_s``              time of the sample
``target_{x,y,z}_m``    commanded probe target p_RT
``contact_{x,y,z}_m``   zero-force surface contact point p_RC
                        (ball centre minus radius times normal)
``normal_{x,y,z}``      outward unit surface normal n_R, from f / |f|
``probe_radius_m``      radius of the probe ball
``position_{x,y,z}_m``  measured surface point under the probe at the
                        sample (ball centre minus radius times normal)
``force_{x,y,z}_N``     measured force of the tissue on the probe
``note``                free text (why a probe was flagged)
======================  ==================================================

Per-probe columns repeat on every row of the probe. The writer appends and
flushes after every probe, so a crash loses nothing already recorded.
"""

import csv
import io
import math
import os
from dataclasses import dataclass, field

import numpy as np

from systems.estimation.stiffness import fit_probe_stiffness, stiffness_units_problem
from systems.estimation.textfile import read_text_file

STATUSES = ("ok", "no_contact", "force_limit", "sensor_fault", "timeout", "rejected")

# Statuses whose samples are valid measurements: a probe stopped by the force
# limit recorded good samples up to the limit (over the stiffest tissue, which
# a map must not lose).
USABLE_STATUSES = ("ok", "force_limit")

COLUMNS = (
    ["probe_id", "status", "sample", "time_s"]
    + [f"target_{a}_m" for a in "xyz"]
    + [f"contact_{a}_m" for a in "xyz"]
    + [f"normal_{a}" for a in "xyz"]
    + ["probe_radius_m"]
    + [f"position_{a}_m" for a in "xyz"]
    + [f"force_{a}_N" for a in "xyz"]
    + ["note"]
)

_PER_PROBE = (
    ["status"]
    + [f"target_{a}_m" for a in "xyz"]
    + [f"contact_{a}_m" for a in "xyz"]
    + [f"normal_{a}" for a in "xyz"]
    + ["probe_radius_m"]
)


class ProbeLogError(ValueError):
    """A probe log that does not follow the schema; says where and why."""


@dataclass
class ProbeRecord:
    """One probe: where it was aimed, where it touched, what it measured.

    Attributes:
        probe_id: Unique id, in probing order.
        status: One of ``STATUSES``.
        target: (3,) commanded target p_RT, m.
        contact_point: (3,) zero-force contact point p_RC, m (NaN if none).
        normal: (3,) outward unit normal n_R (NaN if none).
        positions: (k, 3) measured surface points under the probe, m.
        forces: (k, 3) measured force of the tissue on the probe, N.
        times: (k,) sample times, s.
        probe_radius: Radius of the probe ball, m.
        note: Why the probe was flagged, if it was.
    """

    probe_id: int
    status: str
    target: np.ndarray
    contact_point: np.ndarray
    normal: np.ndarray
    positions: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    forces: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    times: np.ndarray = field(default_factory=lambda: np.empty(0))
    probe_radius: float = float("nan")
    note: str = ""

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(
                f"probe {self.probe_id}: status {self.status!r} is not one of {STATUSES}"
            )
        self.target = np.asarray(self.target, dtype=float).reshape(3)
        self.contact_point = np.asarray(self.contact_point, dtype=float).reshape(3)
        self.normal = np.asarray(self.normal, dtype=float).reshape(3)
        self.positions = np.asarray(self.positions, dtype=float).reshape(-1, 3)
        self.forces = np.asarray(self.forces, dtype=float).reshape(-1, 3)
        k = len(self.positions)
        if len(self.forces) != k:
            raise ValueError(f"probe {self.probe_id}: {k} positions but {len(self.forces)} forces")
        times = np.asarray(self.times, dtype=float).reshape(-1)
        self.times = times if len(times) == k else np.full(k, np.nan)

    @property
    def n_samples(self):
        return len(self.positions)


class ProbeLogWriter:
    """Appends probe records to a CSV log, flushing each probe to disk.

    Args:
        path: The log file. Created with a header if it does not exist;
            appended to if it does (its header must match the schema).
        append: If False, an existing non-empty log is an error (a new
            session must not mix its probe ids into an old log, nor
            overwrite it).

    Use as a context manager, or call ``close``.
    """

    def __init__(self, path, append=True):
        self.path = os.fspath(path)
        exists = os.path.exists(self.path) and os.path.getsize(self.path) > 0
        if exists and not append:
            raise ProbeLogError(
                f"{self.path} already holds a probe log: move it away or write to a new file"
            )
        if exists:
            with open(self.path, newline="") as f:
                header = next(csv.reader(f), [])
            if header != COLUMNS:
                raise ProbeLogError(
                    f"{self.path}: cannot append, its header is not the probe-log "
                    "schema; write to a new file"
                )
        self._file = open(self.path, "a", newline="")
        self._csv = csv.writer(self._file)
        if not exists:
            self._csv.writerow(COLUMNS)
            self._flush()

    def write(self, record):
        """Write all rows of one probe and flush them to disk."""
        per_probe = (
            [record.status]
            + list(record.target)
            + list(record.contact_point)
            + list(record.normal)
            + [record.probe_radius]
        )
        if record.n_samples == 0:
            rows = [[record.probe_id, -1, math.nan] + [math.nan] * 6]
        else:
            rows = [
                [record.probe_id, i, record.times[i]]
                + list(record.positions[i])
                + list(record.forces[i])
                for i in range(record.n_samples)
            ]
        for pid, i, t, *meas in rows:
            row = [pid, per_probe[0], i, t] + per_probe[1:] + meas + [record.note]
            self._csv.writerow([_format(v) for v in row])
        self._flush()

    def _flush(self):
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self):
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def copy_problem(records):
    """What two records with identical samples say, or None.

    Real repeats of a probe never agree to the bit (the sensors are noisy):
    such a pair is a record copied, e.g. a log appended to itself under new
    ids, and would count twice in the map and the registration.
    """
    seen = {}
    for r in records:
        if r.n_samples == 0:
            continue
        key = (r.positions.tobytes(), r.forces.tobytes())
        if key in seen:
            return (
                f"probes {seen[key]} and {r.probe_id} have identical measurements: a "
                "copied record, not a repeat probe (real repeats never agree to the "
                "bit), which would count twice; remove the copy"
            )
        seen[key] = r.probe_id
    return None


def write_probe_log(path, records):
    """Write records to a new log at ``path``, replacing it whole: written
    beside it, then renamed over it, so a kill leaves the old file or the
    new one, never half of one."""
    path = os.fspath(path)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with ProbeLogWriter(tmp, append=False) as writer:
            for record in records:
                writer.write(record)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_probe_log(path):
    """Read and validate a probe log.

    Args:
        path: A CSV file in the probe-log schema.

    Returns:
        list of ProbeRecord, in the order of their first row.

    Raises:
        ProbeLogError: naming the file, every bad line (up to 20) and what is
            wrong with it.
    """
    path = os.fspath(path)
    errors = []
    probes = {}
    hint = (
        "; a ProbingData .mat file becomes one with `palpate convert IN.mat OUT.csv`"
        if path.lower().endswith(".mat")
        else ""
    )
    text = read_text_file(path, "probe log", ProbeLogError, "a CSV file", hint, newline="")
    reader = csv.reader(io.StringIO(text, newline=""))
    header = next(reader, None)
    if header is None:
        raise ProbeLogError(f"{path}: empty file, expected a probe-log header")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ProbeLogError(
            f"{path}: line 1: missing columns {missing}; a probe log has {COLUMNS}"
        )
    index = {c: header.index(c) for c in COLUMNS}
    for line, row in enumerate(reader, start=2):
        if not row:
            continue
        if len(row) != len(header):
            errors.append(f"line {line}: {len(row)} fields, expected {len(header)}")
            continue
        try:
            values = _parse_row(row, index)
        except ValueError as err:
            errors.append(f"line {line}: {err}")
            continue
        pid = values["probe_id"]
        probe = probes.setdefault(pid, {"first": values, "lines": [], "rows": []})
        mismatch = [c for c in _PER_PROBE if not _same(values[c], probe["first"][c])]
        if mismatch:
            errors.append(
                f"line {line}: probe {pid} changes its per-probe columns "
                f"{mismatch} from its first row"
            )
            continue
        probe["lines"].append(line)
        probe["rows"].append(values)
    records = []
    for pid, probe in probes.items():
        rows = [r for r in probe["rows"] if r["sample"] >= 0]
        samples = [r["sample"] for r in rows]
        if samples != list(range(len(samples))):
            errors.append(
                f"lines {probe['lines'][0]}-{probe['lines'][-1]}: probe {pid} has "
                f"samples {samples}, expected 0, 1, 2, ... in order"
            )
            continue
        first = probe["first"]
        records.append(
            ProbeRecord(
                probe_id=pid,
                status=first["status"],
                target=[first[f"target_{a}_m"] for a in "xyz"],
                contact_point=[first[f"contact_{a}_m"] for a in "xyz"],
                normal=[first[f"normal_{a}"] for a in "xyz"],
                positions=[[r[f"position_{a}_m"] for a in "xyz"] for r in rows],
                forces=[[r[f"force_{a}_N"] for a in "xyz"] for r in rows],
                times=[r["time_s"] for r in rows],
                probe_radius=first["probe_radius_m"],
                note=first["note"],
            )
        )
    if errors:
        shown = "\n  ".join(errors[:20])
        more = f"\n  ... and {len(errors) - 20} more" if len(errors) > 20 else ""
        raise ProbeLogError(f"{path}: {len(errors)} bad rows:\n  {shown}{more}")
    _check_units(path, records)
    return records


# Beyond these a probe log's numbers are not metres and newtons: no robot
# that palpates reaches 5 m from its base, and no palpation presses 500 N.
MAX_PLAUSIBLE_POSITION_M = 5.0
MAX_PLAUSIBLE_FORCE_N = 500.0


def _check_units(path, records):
    """Raise ProbeLogError naming the likely unit mistake of a log in mm or mN:
    positions, forces or the probes' median stiffness out of physical range."""

    def largest(values):
        v = [np.nanmax(np.abs(x)) for x in values if np.size(x) and np.isfinite(x).any()]
        return max(v) if v else 0.0

    p = largest([r.positions for r in records] + [r.contact_point for r in records])
    if p > MAX_PLAUSIBLE_POSITION_M:
        raise ProbeLogError(
            f"{path}: positions reach {p:.4g} m from the robot's origin, more than "
            f"{MAX_PLAUSIBLE_POSITION_M:g} m: is the log in mm? A probe log is in m "
            "(divide by 1000, or convert the robot's file with palpate convert)"
        )
    f = largest([r.forces for r in records])
    if f > MAX_PLAUSIBLE_FORCE_N:
        raise ProbeLogError(
            f"{path}: forces reach {f:.4g} N, more than {MAX_PLAUSIBLE_FORCE_N:g} N: is "
            "the log in mN? A probe log is in N (divide by 1000)"
        )
    # Small numbers pass those bounds in any unit: their ratio, the stiffness, does not.
    problem = stiffness_units_problem(
        [
            fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal).slope_N_per_m
            for r in records
            if r.status in USABLE_STATUSES and r.n_samples
        ]
    )
    if problem:
        raise ProbeLogError(f"{path}: {problem}")


def _parse_row(row, index):
    out = {}
    for c, i in index.items():
        text = row[i].strip()
        if c in ("status", "note"):
            out[c] = text
        elif c in ("probe_id", "sample"):
            try:
                out[c] = int(text)
            except ValueError:
                raise ValueError(f"{c} {text!r} is not an integer") from None
        else:
            try:
                out[c] = float(text) if text else math.nan
            except ValueError:
                raise ValueError(f"{c} {text!r} is not a number") from None
    if out["status"] not in STATUSES:
        raise ValueError(f"status {out['status']!r} is not one of {STATUSES}")
    return out


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return a == b


def _format(value):
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else repr(float(value))
    return str(value)
