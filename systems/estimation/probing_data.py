"""Recorded robot probing data: the ``ProbingData`` MAT files, read into probe logs.

The discrete-probing experiments that Ayvali et al. evaluated on were recorded
by a Cartesian robot with an ATI force sensor as MATLAB v5 files holding one
variable ``RESULTS``: an N x 1 array of ``ProbingData`` class objects (MCOS),
one per probing slot, in mm and N in the robot frame. ``scipy.io`` cannot
decode those objects; the ``mat-io`` package can. This module reads any file
of that format into ``ProbeRecord`` objects in SI units and accounts for
every slot: *kept* (usable, nothing to report), *flagged* (usable, with a
note saying what was repaired or is unusual), or *dropped* (not usable for
stiffness or registration, with the reason; still written to the log with
its status unless the slot is empty).

Conversion rules, in the order they are applied to a slot:

1. An empty slot (``MatlabCanonicalEmpty``) is dropped: no probe was made.
   A slot missing a required field, or whose fields have the wrong shape, is
   dropped with the field named.
2. Rows of ``CurrentPos`` / ``DeformedForce`` that are exactly zero in both
   (the padding after a probe stopped early, e.g. at the force limit) and
   rows with NaN are removed; the probe is flagged with what was removed.
3. The contact normal is ``ContactSurfNorm``, renormalized. A probe without
   one (zero or NaN; the robot's failed probes) is dropped: ``no_contact``
   if the robot set ``Fail``, ``sensor_fault`` otherwise.
4. The probe radius r is the file's median of ``|ContactBallCenter -
   ContactPoint|``. The contact point is ``ContactPoint`` (= ball centre
   minus r n); where it disagrees with that by more than 0.05 mm it is
   recomputed and the probe flagged.
5. The surface point under the probe at each sample is ``CurrentPos - r n``,
   the measured ball centre moved back by the radius, for *every* row.
   ``DeformedPoints`` is not used: it applies that offset only on the rows
   where ``ContactFlags`` is 1 and equals ``CurrentPos`` elsewhere, so one
   probe's rows mix two conventions 3 mm apart (``deformed_points_mixed``
   counts the probes where it does).
6. The stiffness is the slope of the normal force ``DeformedForce . n``
   against depth ``(ContactBallCenter - CurrentPos) . n`` (the paper's line
   fit). A fit that is impossible (fewer than 3 distinct depths, e.g. all
   rows identical) is dropped as ``rejected``. A probe whose force does not
   rise with depth (slope <= 0, or its t statistic below ``min_slope_t`` = 3)
   never pressed on tissue: dropped as ``no_contact``; so is a probe whose
   normal force is at most 0 N at every sample (a rising line below zero is
   a sensor's drift, not tissue). Every other probe is usable, whatever the
   robot's flags said.
7. A usable probe with ``FORCE_LIMIT_FLAG`` gets the status ``force_limit``
   (its samples before the limit are valid; it is kept for the map and the
   registration and flagged). A usable probe the robot marked ``Fail`` is
   kept and flagged.

The probe id is the slot's 1-based index in ``RESULTS``, so every record
points back into the file.
"""

import os
from dataclasses import dataclass, field, replace

import numpy as np

from systems.estimation.constants import MM
from systems.estimation.probe_log import USABLE_STATUSES, ProbeRecord
from systems.estimation.stiffness import fit_probe_stiffness, normal_forces

REQUIRED_FIELDS = (
    "ContactBallCenter",
    "ContactSurfNorm",
    "ContactPoint",
    "CurrentPos",
    "DeformedForce",
)

# A contact point further than this from ball centre - r n is inconsistent.
_CONTACT_TOLERANCE_MM = 0.05


class ProbingDataError(ValueError):
    """A file that is not a readable ProbingData MAT file; says why."""


@dataclass
class ProbeAccount:
    """What the reader did with one slot of ``RESULTS``.

    Attributes:
        slot: 1-based index of the slot in ``RESULTS`` (the probe id).
        outcome: ``kept``, ``flagged`` or ``dropped``.
        status: The record's status in the probe log, or None if no record
            was written (an empty or unreadable slot).
        reasons: What was wrong or repaired, in words.
        n_samples: Depth samples in the record.
        stiffness_N_per_m: The fitted slope of a usable probe, else NaN.
    """

    slot: int
    outcome: str
    status: str | None
    reasons: list = field(default_factory=list)
    n_samples: int = 0
    stiffness_N_per_m: float = float("nan")

    def line(self):
        k = f"{self.stiffness_N_per_m:8.1f} N/m" if np.isfinite(self.stiffness_N_per_m) else ""
        status = self.status or "-"
        text = f"slot {self.slot:4d}  {self.outcome:7s}  {status:12s} {k:>12s}"
        return text + (f"  {'; '.join(self.reasons)}" if self.reasons else "")


@dataclass
class ProbingDataset:
    """A recorded probing set in SI units, with the account of every slot.

    Attributes:
        name: The file's stem.
        source: Where it was read from.
        records: One ``ProbeRecord`` per non-empty, readable slot, in slot
            order (``probe_id`` = slot).
        accounts: One ``ProbeAccount`` per slot.
        fits: The stiffness fit of every record, by probe id.
        probe_radius_m: The probe ball's radius.
        depth_step_m: Median depth step between samples of usable probes.
        completion_time_s: The robot's time per probe, by probe id, where
            the file records it.
        deformed_points_mixed: Probes whose ``DeformedPoints`` rows mix the
            offset and non-offset conventions.
    """

    name: str
    source: str
    records: list
    accounts: list
    fits: dict
    probe_radius_m: float
    depth_step_m: float
    completion_time_s: dict
    deformed_points_mixed: int

    @property
    def usable(self):
        """Records usable for the stiffness map and the registration."""
        return [r for r in self.records if r.status in USABLE_STATUSES]

    def stiffness(self):
        """(contact points (k, 3) m, stiffness (k,) N/m) of the usable probes."""
        usable = self.usable
        points = np.array([r.contact_point for r in usable]).reshape(-1, 3)
        values = np.array([self.fits[r.probe_id].slope_N_per_m for r in usable])
        return points, values

    def counts(self):
        """Slots per outcome: {'slots', 'kept', 'flagged', 'dropped'}."""
        out = {"slots": len(self.accounts), "kept": 0, "flagged": 0, "dropped": 0}
        for a in self.accounts:
            out[a.outcome] += 1
        return out

    def report(self, every_probe=True):
        """The account as text: one line per slot, then the totals."""
        lines = [a.line() for a in self.accounts] if every_probe else []
        c = self.counts()
        reasons = {}
        for a in self.accounts:
            if a.outcome == "dropped":
                key = (a.status or "no record", a.reasons[0] if a.reasons else "")
                key = (key[0], key[1].split(":")[0])
                reasons[key] = reasons.get(key, 0) + 1
        lines.append(
            f"{self.name}: {c['slots']} slots: {c['kept']} kept, {c['flagged']} flagged, "
            f"{c['dropped']} dropped; probe radius {self.probe_radius_m / MM:.2f} mm, "
            f"depth step {self.depth_step_m / MM:.3f} mm; DeformedPoints mixes its "
            f"ball-radius offset in {self.deformed_points_mixed} probes (not used)"
        )
        for (status, why), n in sorted(reasons.items(), key=lambda kv: -kv[1]):
            lines.append(f"  dropped {n:4d} x {status}: {why}")
        return "\n".join(lines)


def load_probing_data(path, variable="RESULTS", min_slope_t=3.0):
    """Read a ProbingData MAT file.

    Args:
        path: A MATLAB file holding ``variable``, an array of ProbingData
            objects (any file of the format, not only the shared ones).
        variable: The variable's name.
        min_slope_t: Smallest t statistic of the force-depth slope for a
            probe to count as in contact.

    Returns:
        ProbingDataset.

    Raises:
        ProbingDataError: if the file cannot be read (missing, truncated,
            not a MAT file) or holds no ``variable`` of ProbingData objects.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ProbingDataError(f"{path}: no such file")
    if os.path.isdir(path):
        raise ProbingDataError(
            f"{path} is a folder: give the recorded data file itself (.mat, or a probe-log CSV)"
        )
    try:
        import matio
    except ImportError as err:  # pragma: no cover - a dependency of the project
        raise ProbingDataError(
            "reading ProbingData files needs the mat-io package: pip install mat-io"
        ) from err
    try:
        contents = matio.load_from_mat(path)
    except Exception as err:  # mat-io raises many types on a damaged file
        raise ProbingDataError(
            f"{path}: not a readable MATLAB file ({type(err).__name__}: {err}); "
            "is it truncated or damaged? Re-copy it from its source"
        ) from err
    if variable not in contents:
        found = sorted(k for k in contents if not k.startswith("__"))
        raise ProbingDataError(
            f"{path}: no variable {variable!r} (found {found}); pass variable= to read another"
        )
    slots = np.asarray(contents[variable], dtype=object).ravel()
    props = [getattr(s, "properties", None) for s in slots]
    if (
        slots.size
        and all(p is None for p in props)
        and not all(type(s).__name__ == "MatlabCanonicalEmpty" for s in slots)
    ):
        raise ProbingDataError(
            f"{path}: {variable!r} holds {type(slots[0]).__name__}, not ProbingData objects"
        )
    name = os.path.splitext(os.path.basename(path))[0]
    return dataset_from_slots(props, name=name, source=path, min_slope_t=min_slope_t)


def dataset_from_slots(slots, name="probing-data", source="", min_slope_t=3.0):
    """Apply the conversion rules to ProbingData property dicts.

    Args:
        slots: Sequence with one entry per slot: a dict of the object's
            properties (MATLAB names, mm and N), or None for an empty slot.
        name, source: For the dataset's report.
        min_slope_t: See ``load_probing_data``.

    Returns:
        ProbingDataset.
    """
    radius_mm = _median_radius_mm(slots)
    records, accounts, fits, times = [], [], {}, {}
    mixed = 0
    for i, props in enumerate(slots):
        slot = i + 1
        record, account, fit = _convert_slot(slot, props, radius_mm, min_slope_t)
        accounts.append(account)
        if record is None:
            continue
        records.append(record)
        fits[slot] = fit
        mixed += _deformed_points_mixed(props)
        t = _scalar(props.get("CompletionTime"))
        if np.isfinite(t):
            times[slot] = t
    return ProbingDataset(
        name=name,
        source=source,
        records=records,
        accounts=accounts,
        fits=fits,
        probe_radius_m=radius_mm * MM,
        depth_step_m=_median_depth_step(records),
        completion_time_s=times,
        deformed_points_mixed=mixed,
    )


def dataset_from_log(path, min_slope_t=3.0):
    """A probe log (e.g. written by ``palpate convert`` or a user's robot) as a dataset.

    Records whose status is usable but whose force does not fit a rising line
    (rule 6) are marked ``rejected`` or ``no_contact`` in the dataset (the file
    is not changed).

    Args:
        path: A probe-log CSV.
        min_slope_t: See ``load_probing_data``.

    Returns:
        ProbingDataset; its ``accounts`` have one entry per record.
    """
    from systems.estimation.probe_log import copy_problem, read_probe_log

    logged = read_probe_log(path)
    problem = copy_problem(logged)
    if problem:
        raise ProbingDataError(f"{path}: {problem}")
    records, accounts, fits = [], [], {}
    for r in logged:
        fit = fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal)
        reasons = [r.note] if r.note else []
        outcome = "flagged" if reasons else "kept"
        if r.status not in USABLE_STATUSES:
            outcome = "dropped"
        elif not fit.valid:
            r = replace(r, status="rejected")
            reasons.insert(0, f"no stiffness fit: {fit.reason}")
            outcome = "dropped"
        elif _never_pressed(r.forces, r.normal):
            r = replace(r, status="no_contact")
            reasons.insert(0, _NEVER_PRESSED)
            outcome = "dropped"
        elif not (fit.slope_N_per_m > 0 and fit.slope_t >= min_slope_t):
            r = replace(r, status="no_contact")
            reasons.insert(0, f"force did not rise with depth (t = {fit.slope_t:.1f})")
            outcome = "dropped"
        records.append(r)
        fits[r.probe_id] = fit
        k = fit.slope_N_per_m if outcome != "dropped" else float("nan")
        accounts.append(ProbeAccount(r.probe_id, outcome, r.status, reasons, r.n_samples, k))
    radii = [r.probe_radius for r in records if np.isfinite(r.probe_radius)]
    return ProbingDataset(
        name=os.path.splitext(os.path.basename(os.fspath(path)))[0],
        source=os.fspath(path),
        records=records,
        accounts=accounts,
        fits=fits,
        probe_radius_m=float(np.median(radii)) if radii else float("nan"),
        depth_step_m=_median_depth_step(records),
        completion_time_s={},
        deformed_points_mixed=0,
    )


def load_dataset(path, min_slope_t=3.0):
    """A ProbingData MAT file or a probe-log CSV, by its extension."""
    if os.fspath(path).lower().endswith(".csv"):
        return dataset_from_log(path, min_slope_t=min_slope_t)
    return load_probing_data(path, min_slope_t=min_slope_t)


def _convert_slot(slot, props, radius_mm, min_slope_t):
    """(record or None, account, fit or None) for one slot."""
    if props is None:
        return None, ProbeAccount(slot, "dropped", None, ["empty slot: no probe recorded"]), None
    missing = [f for f in REQUIRED_FIELDS if f not in props]
    if missing:
        return (
            None,
            ProbeAccount(
                slot, "dropped", None, [f"missing field(s) {', '.join(missing)}: not a probe"]
            ),
            None,
        )
    try:
        ball = _vector(props, "ContactBallCenter")
        normal = _vector(props, "ContactSurfNorm")
        contact = _vector(props, "ContactPoint")
        positions = _rows(props, "CurrentPos")
        forces = _rows(props, "DeformedForce")
    except ValueError as err:
        return None, ProbeAccount(slot, "dropped", None, [str(err)]), None
    target = _vector(props, "RefPoint", required=False)
    notes = []
    if len(positions) != len(forces):
        return (
            None,
            ProbeAccount(
                slot,
                "dropped",
                None,
                [f"CurrentPos has {len(positions)} rows but DeformedForce {len(forces)}"],
            ),
            None,
        )
    failed = _flag(props.get("Fail"))
    force_limit = _flag(props.get("FORCE_LIMIT_FLAG"))

    padding = np.all(positions == 0, axis=1) & np.all(forces == 0, axis=1)
    if padding.any():
        notes.append(
            f"removed {padding.sum()} all-zero padding rows (samples "
            f"{_ranges(np.flatnonzero(padding))}): the probe stopped early"
        )
    nan_rows = ~(np.all(np.isfinite(positions), axis=1) & np.all(np.isfinite(forces), axis=1))
    if nan_rows.any():
        notes.append(
            f"removed {nan_rows.sum()} NaN sample rows ({_ranges(np.flatnonzero(nan_rows))})"
        )
    keep = ~(padding | nan_rows)
    positions, forces = positions[keep], forces[keep]

    n_norm = np.linalg.norm(normal) if np.all(np.isfinite(normal)) else np.nan
    if not n_norm > 0.5:
        status = "no_contact" if failed else "sensor_fault"
        why = "the robot marked it Fail; " if failed else ""
        why += f"no contact normal (ContactSurfNorm {np.round(normal, 3).tolist()})"
        if np.ptp(positions, axis=0).max(initial=0.0) < 1e-9:
            why += ", the ball never moved"
        record = ProbeRecord(
            slot,
            status,
            target * MM,
            [np.nan] * 3,
            [np.nan] * 3,
            probe_radius=radius_mm * MM,
            note=why,
        )
        return record, ProbeAccount(slot, "dropped", status, [why]), None
    if abs(n_norm - 1.0) > 0.02:
        notes.append(f"normal renormalized from length {n_norm:.3f}")
    normal = normal / n_norm

    expected = ball - radius_mm * normal
    if not (
        np.all(np.isfinite(contact))
        and np.linalg.norm(contact - expected) <= _CONTACT_TOLERANCE_MM
    ):
        notes.append(
            "ContactPoint is not ball centre - r n; recomputed "
            f"(was {np.round(contact, 3).tolist()} mm)"
        )
        contact = expected
    surface = positions - radius_mm * normal
    fit = fit_probe_stiffness(surface * MM, forces, contact * MM, normal)

    def record(status, note):
        return ProbeRecord(
            slot,
            status,
            target * MM,
            contact * MM,
            normal,
            positions=surface * MM,
            forces=forces,
            probe_radius=radius_mm * MM,
            note=note,
        )

    def dropped(status, why):
        reasons = [why] + notes
        if failed:
            reasons.insert(0, "the robot marked it Fail")
        return (
            record(status, "; ".join(reasons)),
            ProbeAccount(slot, "dropped", status, reasons, len(surface)),
            fit,
        )

    if not fit.valid:
        return dropped("rejected", f"no stiffness fit: {fit.reason}")
    t = fit.slope_t
    if _never_pressed(forces, normal):
        return dropped("no_contact", _NEVER_PRESSED)
    if not (fit.slope_N_per_m > 0 and t >= min_slope_t):
        return dropped(
            "no_contact",
            f"force did not rise with depth: slope {fit.slope_N_per_m:.1f} N/m, "
            f"t = {t:.1f} < {min_slope_t:g}; the probe did not press on tissue",
        )
    status = "ok"
    if force_limit:
        status = "force_limit"
        notes.insert(0, f"force limit hit: fitted on the {len(surface)} samples before it")
    if failed:
        notes.insert(0, f"the robot marked it Fail, but its force rises with depth (t = {t:.0f})")
    note = "; ".join(notes)
    return (
        record(status, note),
        ProbeAccount(
            slot, "flagged" if notes else "kept", status, notes, len(surface), fit.slope_N_per_m
        ),
        fit,
    )


def _median_radius_mm(slots):
    radii = []
    for props in slots:
        if props is None:
            continue
        try:
            r = np.linalg.norm(
                _vector(props, "ContactBallCenter") - _vector(props, "ContactPoint")
            )
        except (ValueError, KeyError):
            continue
        if np.isfinite(r) and r > 0:
            radii.append(r)
    return float(np.median(radii)) if radii else float("nan")


def _vector(props, name, required=True):
    value = props.get(name)
    if value is None:
        if required:
            raise ValueError(f"missing field {name}")
        return np.full(3, np.nan)
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} is not numeric") from None
    if v.size != 3:
        if required:
            raise ValueError(f"{name} has {v.size} values, expected 3 (x, y, z)")
        return np.full(3, np.nan)
    return v


def _rows(props, name):
    try:
        v = np.asarray(props[name], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} is not numeric") from None
    if v.size == 0:
        return np.empty((0, 3))
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"{name} has shape {v.shape}, expected (samples, 3)")
    return v


_NEVER_PRESSED = (
    "the normal force is at most 0 N at every sample: the ball never pressed on "
    "tissue (or the force sensor's sign or zero is off)"
)


def _never_pressed(forces, normal):
    """Whether no sample's normal force is above 0 N (a rising line below zero
    is a drifting sensor, not tissue)."""
    fn = normal_forces(forces, normal)
    return fn.size > 0 and not np.nanmax(fn) > 0


def _flag(value):
    if value is None:
        return False
    v = np.asarray(value)
    return bool(v.size and np.any(v.astype(float) != 0))


def _scalar(value):
    if value is None:
        return float("nan")
    v = np.asarray(value, dtype=float).reshape(-1)
    return float(v[0]) if v.size else float("nan")


def _depths(record):
    return (record.contact_point - record.positions) @ record.normal


def _median_depth_step(records):
    steps = [
        np.diff(np.sort(_depths(r)))
        for r in records
        if r.status in USABLE_STATUSES and r.n_samples > 1
    ]
    return float(np.median(np.concatenate(steps))) if steps else float("nan")


def _deformed_points_mixed(props):
    try:
        deformed = _rows(props, "DeformedPoints")
        current = _rows(props, "CurrentPos")
    except (KeyError, ValueError):
        return 0
    if deformed.shape != current.shape or not len(deformed):
        return 0
    same = np.all(np.abs(deformed - current) < 1e-9, axis=1)
    moved = np.all(current != 0, axis=1)
    return int(same[moved].any() and (~same[moved]).any())


def _ranges(indices):
    """'0-3, 7' for [0, 1, 2, 3, 7]."""
    parts, start = [], None
    for k, i in enumerate(indices):
        if start is None:
            start = i
        if k + 1 == len(indices) or indices[k + 1] != i + 1:
            parts.append(f"{start}" if start == i else f"{start}-{i}")
            start = None
    return ", ".join(parts)


__all__ = [
    "ProbeAccount",
    "ProbingDataError",
    "ProbingDataset",
    "dataset_from_log",
    "dataset_from_slots",
    "load_dataset",
    "load_probing_data",
]
