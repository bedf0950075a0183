"""The results file of a sweep: one row per finished task, appended and
flushed as it comes, resumable after a kill."""

import csv
import math
import numbers
import os

from diagrams.sweep.spec import SweepError

RESULTS_FILE = "results.csv"


def result_columns(checkpoints, iou_target):
    at = [f"{m}_at_{c}" for c in checkpoints for m in ("rmse", "iou", "f1")]
    return (
        ["task_id", "kind", "target", "fidelity", "strategy", "gp", "seed", "probes"]
        + ["deformation"]
        + ["status", "error", "probes_ok", "registration_rms_mm", "registration_residual_mm"]
        + ["registration_floor_mm", "registration_total_floor_mm", "registration_trusted"]
        + ["map_rmse_N_per_m", "map_iou", "map_f1"]
        + at
        + [f"probes_to_iou_{iou_target:g}", "iou_curve", "rmse_curve"]
        + ["wall_s", "worker", "out_dir"]
    )


def _format(value):
    """A cell: empty for None or NaN, numbers (numpy's too) in full precision."""
    if value is None:
        return ""
    if isinstance(value, bool | str):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        value = float(value)
        return "" if math.isnan(value) else repr(value)
    return str(value)


class ResultsFile:
    """``results.csv``: one row per finished task, appended and flushed as it comes.

    Opening an existing file checks its columns against the sweep's (the
    same checkpoints and IoU target) and drops a last line cut short by a
    kill. ``rows`` are the file's rows, the last for each task id.
    """

    def __init__(self, path, columns):
        self.path = path
        self.columns = list(columns)
        self.rows = {}
        if os.path.exists(path) and os.path.getsize(path):
            self._load()
        else:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow(self.columns)

    def _load(self):
        header, self.rows, cut = _read_rows(self.path)
        if header != self.columns:
            raise SweepError(
                f"{self.path} was written by a sweep with other columns (other checkpoints "
                "or IoU target): use another --out, or the same sweep file"
            )
        if cut:
            # Rewritten without the cut line, so that appends start clean.
            with open(self.path, "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(self.columns)
                for r in self.rows.values():
                    w.writerow([r[c] for c in self.columns])

    def append(self, row):
        values = [_format(row.get(c)) for c in self.columns]
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow(values)
            f.flush()
            os.fsync(f.fileno())
        self.rows[row["task_id"]] = dict(zip(self.columns, values, strict=True))


def _read_rows(path):
    """(header, {task id: row dict, the last of each}, whether a line was cut short).

    A line with the wrong number of fields, or a last line without its
    newline, was cut by a kill: it is left out, and its task reruns.
    """
    with open(path, newline="") as f:
        text = f.read()
    lines = text.splitlines()
    header = next(csv.reader(lines[:1]), [])
    cut = bool(text) and not text.endswith("\n")
    rows = {}
    for fields in csv.reader(lines[1:]):
        if len(fields) != len(header):
            cut = True
            continue
        rows[fields[0]] = dict(zip(header, fields, strict=True))
    return header, rows, cut


def read_results(path):
    """The rows of a results file as dicts of strings, the last row per task id."""
    return list(_read_rows(path)[1].values())


def read_parts(paths):
    """[(path, row)] of the results files of one sweep's parts, joined.

    Raises:
        ValueError: for a task found in two of them (the parts of one sweep
            hold each task once).
    """
    seen, joined = {}, []
    for path in paths:
        for row in read_results(path):
            if row["task_id"] in seen:
                raise ValueError(
                    f"task {row['task_id']} is in both {seen[row['task_id']]} and {path}: "
                    "join the parts of one sweep, each task in one of them"
                )
            seen[row["task_id"]] = path
            joined.append((path, row))
    return joined
