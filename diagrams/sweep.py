"""Sweeps: scenario (or recorded dataset) x strategy x seed grids, run on Dask.

A sweep file names what to run; every combination is one task, a whole
palpation session (``diagrams.session.run_session``) or a replay on recorded
data (``systems.estimation.replay.replay``). Tasks run on a Dask
``distributed`` cluster: by default a ``LocalCluster`` on this machine
(loopback only), or any scheduler by its address. A task crosses the wire as
a small frozen dataclass and a function named by its module; each worker
builds its own Drake diagrams.

As each task finishes its row is appended to ``results.csv`` in the output
folder (flushed to disk at once), and its session's own files are in
``runs/<task id>/``. Started again on the same folder, a sweep skips the
tasks already there, so an interrupted sweep resumes where it stopped and
ends with the same table as an uninterrupted one. A task that fails is
recorded with its error, and the sweep goes on.

A sweep file (YAML)::

    name: strategies                # optional, for the report
    scenarios: [multimodal, silicone_artery]   # ``palpate scenarios``
    datasets: [whole_region_model_v2]          # recorded sets, replayed
    strategies: [ei, ucb, maxvar, uniform, grid]
    seeds: 20                       # 0 .. 19; or a list: [0, 4, 7]
    fidelity: quasistatic           # or dynamic, or a list of both
    probes: 119                     # all probes, design included (default:
                                    # the scenario's; 119 for a dataset)
    checkpoints: [20, 40, 60, 100]  # strategy probes after the design at
                                    # which the map is scored
    iou_target: 0.8                 # count the probes to reach this IoU
    deformation: affine             # the CMU's depth model (or linear)
"""

import csv
import itertools
import math
import numbers
import os
import socket
import sys
import time
from dataclasses import asdict, dataclass, field

from diagrams.session import CHECKPOINTS, IOU_TARGET
from systems.estimation.constants import DEFORMATIONS, FIDELITIES, STRATEGY_NAMES

RESULTS_FILE = "results.csv"
# How long to try to reach a given scheduler before giving up, s.
CONNECT_TIMEOUT_S = 20
DATASET_INITIAL = 19  # the paper's initial design, also on recorded data
DATASET_PROBES = 119
FIELDS = (
    "name",
    "scenarios",
    "datasets",
    "strategies",
    "seeds",
    "fidelity",
    "probes",
    "checkpoints",
    "iou_target",
    "deformation",
)


class SweepError(ValueError):
    """A sweep file or results folder that cannot be used; says what to fix."""


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep.

    Attributes:
        kind: "scenario" (a simulated session) or "dataset" (a replay).
        target: The scenario's name, or the dataset's name or path.
        strategy, seed: The strategy and its seed.
        fidelity: "dynamic" or "quasistatic"; "replay" for a dataset.
        probes: All probes, the initial design included (None: the
            scenario's own budget).
        deformation: The CMU's depth model.
    """

    kind: str
    target: str
    strategy: str
    seed: int
    fidelity: str
    probes: int | None
    deformation: str = "affine"

    @property
    def task_id(self):
        """A name unique in the sweep, also its run folder's."""
        target = os.path.splitext(os.path.basename(self.target))[0] or self.target
        budget = "default" if self.probes is None else str(self.probes)
        return (
            f"{target}__{self.fidelity}__{self.strategy}__p{budget}__{self.deformation}"
            f"__s{self.seed}"
        )


@dataclass
class Sweep:
    """A parsed sweep file (see the module's docstring)."""

    strategies: list
    seeds: list
    scenarios: list = field(default_factory=list)
    datasets: list = field(default_factory=list)
    fidelities: list = field(default_factory=lambda: ["quasistatic"])
    probes: list = field(default_factory=lambda: [None])
    checkpoints: list = field(default_factory=lambda: list(CHECKPOINTS))
    iou_target: float = IOU_TARGET
    deformation: str = "affine"
    name: str = "sweep"

    def tasks(self):
        """Every combination, in a fixed order (the table's)."""
        grid = list(itertools.product(self.probes, self.strategies, self.seeds))
        tasks = [
            SweepTask("scenario", target, strategy, seed, fidelity, probes, self.deformation)
            for target, fidelity in itertools.product(self.scenarios, self.fidelities)
            for probes, strategy, seed in itertools.product(
                self.probes, self.strategies, self.seeds
            )
        ]
        tasks += [
            SweepTask(
                "dataset",
                target,
                strategy,
                seed,
                "replay",
                DATASET_PROBES if probes is None else probes,
                self.deformation,
            )
            for target in self.datasets
            for probes, strategy, seed in grid
        ]
        return tasks

    def columns(self):
        """The results file's columns."""
        return result_columns(self.checkpoints, self.iou_target)


def result_columns(checkpoints, iou_target):
    at = [f"{m}_at_{c}" for c in checkpoints for m in ("rmse", "iou", "f1")]
    return (
        ["task_id", "kind", "target", "fidelity", "strategy", "seed", "probes", "deformation"]
        + ["status", "error", "probes_ok", "registration_rms_mm", "registration_residual_mm"]
        + ["map_rmse_N_per_m", "map_iou", "map_f1"]
        + at
        + [f"probes_to_iou_{iou_target:g}", "iou_curve", "rmse_curve"]
        + ["wall_s", "worker", "out_dir"]
    )


# -- the sweep file ------------------------------------------------------


def load_sweep(path):
    """Read and check a sweep file.

    Raises:
        SweepError: naming the file and the field that is wrong, before
            anything runs.
    """
    import yaml

    if not os.path.exists(path):
        raise SweepError(f"no sweep file at {path}")
    try:
        with open(path) as f:
            data = yaml.safe_load(f)
    except yaml.YAMLError as err:
        raise SweepError(f"{path} is not valid YAML: {err}") from err
    return parse_sweep(data, source=path)


def parse_sweep(data, source="sweep"):
    """A ``Sweep`` from the sweep file's mapping (see ``load_sweep``)."""

    def fail(name, why):
        raise SweepError(f"{source}: field '{name}': {why}")

    if not isinstance(data, dict):
        raise SweepError(
            f"{source}: a sweep file is a mapping of fields ({', '.join(FIELDS)}), "
            f"not {type(data).__name__}"
        )
    unknown = sorted(set(data) - set(FIELDS))
    if unknown:
        fail(unknown[0], f"not a sweep field; the fields are {', '.join(FIELDS)}")

    def names(key, choices=None, required=False):
        value = data.get(key)
        if value is None:
            if required:
                fail(key, "missing: give a list")
            return []
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            fail(key, f"must be a list of names, not {value!r}")
        if len(set(value)) != len(value):
            fail(key, f"names a value twice: {value}")
        for v in value:
            if choices is not None and v not in choices:
                fail(key, f"{v!r} is not one of {', '.join(choices)}")
        return value

    def integers(key, value, minimum):
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            fail(key, f"{value!r} is not an integer of at least {minimum}")
        return value

    scenarios = names("scenarios")
    datasets = names("datasets")
    if not scenarios and not datasets:
        fail("scenarios", "the sweep names no scenario and no dataset: give one or both")
    strategies = names("strategies", STRATEGY_NAMES, required=True)
    fidelities = names("fidelity", FIDELITIES) or ["quasistatic"]

    seeds = data.get("seeds")
    if seeds is None:
        fail("seeds", "missing: give a count (20 means 0..19) or a list of seeds")
    if isinstance(seeds, list):
        seeds = [integers("seeds", s, 0) for s in seeds]
        if not seeds or len(set(seeds)) != len(seeds):
            fail("seeds", f"must be distinct and at least one: {seeds}")
    else:
        seeds = list(range(integers("seeds", seeds, 1)))

    probes = data.get("probes")
    if probes is None:
        probes = [None]
    elif isinstance(probes, list):
        probes = [integers("probes", p, 1) for p in probes]
    else:
        probes = [integers("probes", probes, 1)]
    if datasets and any(p is not None and p <= DATASET_INITIAL for p in probes):
        fail("probes", f"a replay needs more than the {DATASET_INITIAL}-probe design: {probes}")

    checkpoints = data.get("checkpoints", list(CHECKPOINTS))
    if not isinstance(checkpoints, list) or not checkpoints:
        fail("checkpoints", f"must be a list of probe counts, not {checkpoints!r}")
    checkpoints = [integers("checkpoints", c, 1) for c in checkpoints]
    if sorted(set(checkpoints)) != checkpoints:
        fail("checkpoints", f"must rise with no repeat: {checkpoints}")

    iou_target = data.get("iou_target", IOU_TARGET)
    if isinstance(iou_target, bool) or not isinstance(iou_target, int | float):
        fail("iou_target", f"must be a number in (0, 1], not {iou_target!r}")
    if not 0 < iou_target <= 1:
        fail("iou_target", f"must be in (0, 1], not {iou_target}")

    deformation = data.get("deformation", "affine")
    if deformation not in DEFORMATIONS:
        fail("deformation", f"{deformation!r} is not one of {', '.join(DEFORMATIONS)}")
    name = data.get("name", os.path.splitext(os.path.basename(str(source)))[0])
    if not isinstance(name, str) or not name:
        fail("name", f"must be a non-empty string, not {name!r}")
    return Sweep(
        strategies=strategies,
        seeds=seeds,
        scenarios=scenarios,
        datasets=datasets,
        fidelities=fidelities,
        probes=probes,
        checkpoints=checkpoints,
        iou_target=float(iou_target),
        deformation=deformation,
        name=name,
    )


# -- one task, on a worker -----------------------------------------------


def run_task(task, out_root, checkpoints=CHECKPOINTS, iou_target=IOU_TARGET):
    """Run one task and return its results row (a dict of plain values).

    Never raises for the task's own failure: the row's status is "failed"
    and its error says what happened.
    """
    t0 = time.perf_counter()
    out = os.path.join(out_root, "runs", task.task_id)
    row = {k: v for k, v in asdict(task).items()}
    row.update(task_id=task.task_id, out_dir=os.path.relpath(out, out_root))
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    try:
        if task.kind == "scenario":
            metrics = _run_scenario(task, out, checkpoints, iou_target)
        elif task.kind == "dataset":
            metrics = _run_dataset(task, out, checkpoints, iou_target)
        else:
            raise SweepError(f"unknown task kind {task.kind!r}")
        row.update(metrics, status="ok", error="")
    except Exception as err:  # a task's failure is recorded, not raised
        row.update(status="failed", error=f"{type(err).__name__}: {err}".replace("\n", " "))
    row["wall_s"] = time.perf_counter() - t0
    return row


def _run_scenario(task, out, checkpoints, iou_target):
    from diagrams.session import run_session

    summary, _ = run_session(
        task.target,
        probes=task.probes,
        fidelity=task.fidelity,
        strategy=task.strategy,
        seed=task.seed,
        out=out,
        progress=False,
        deformation=task.deformation,
        figures=False,
    )
    curve = _read_curve(os.path.join(out, "curve.csv"))
    n0 = summary["map"]["initial_design"]
    m = summary["map"]
    row = {
        "probes": summary["probes"],
        "probes_ok": summary["statuses"].get("ok", 0),
        "registration_rms_mm": summary["registration_rms_mm"],
        "registration_residual_mm": summary["registration_residual_mm"],
        "map_rmse_N_per_m": m["rmse_N_per_m"],
        "map_iou": m["iou"],
        "map_f1": m["f1"],
    }
    row.update(_curve_columns(curve, n0, checkpoints, iou_target))
    return row


def _run_dataset(task, out, checkpoints, iou_target):
    from diagrams.session import write_curve, write_json
    from models.data import robot_data_path
    from systems.estimation.metrics import MapMetrics
    from systems.estimation.probing_data import load_dataset
    from systems.estimation.replay import replay

    path = task.target
    if not os.path.exists(path):
        path = robot_data_path(task.target)
        if not os.path.exists(path):
            raise SweepError(
                f"no recorded dataset {task.target!r}: give a path to a .mat or probe-log "
                f".csv, or the name of a set in {os.path.dirname(path)}"
            )
    os.makedirs(out, exist_ok=True)
    log_path = os.path.join(out, "probes.csv")
    if os.path.exists(log_path):
        os.remove(log_path)
    dataset = load_dataset(path)
    result = replay(
        dataset,
        task.strategy,
        n_initial=DATASET_INITIAL,
        n_probes=task.probes - DATASET_INITIAL,
        seed=task.seed,
        log_path=log_path,
    )
    curve = [
        MapMetrics(
            rmse=s["rmse"],
            threshold=math.nan,
            iou=s["iou"],
            precision=s["precision"],
            recall=s["recall"],
            f1=s["f1"],
        )
        for s in result.steps
    ]
    write_curve(os.path.join(out, "curve.csv"), curve, list(range(1, len(curve) + 1)))
    final = result.steps[-1]
    write_json(
        os.path.join(out, "summary.json"),
        {
            "dataset": dataset.name,
            "strategy": task.strategy,
            "seed": task.seed,
            "probes": len(result.steps),
            "map": {k: final[k] for k in ("rmse", "iou", "f1", "precision", "recall")},
            "wall_time_s": result.wall_time_s,
        },
    )
    row = {
        "probes": len(result.steps),
        "probes_ok": len(result.steps),
        "registration_rms_mm": None,  # recorded data: no true pose to score against
        "registration_residual_mm": None,
        "map_rmse_N_per_m": final["rmse"],
        "map_iou": final["iou"],
        "map_f1": final["f1"],
    }
    row.update(_curve_columns(curve, DATASET_INITIAL, checkpoints, iou_target))
    return row


def _read_curve(path):
    """curve.csv as a list of MapMetrics (None before the first sample)."""
    from systems.estimation.metrics import MapMetrics

    curve = []
    with open(path) as f:
        for r in csv.DictReader(f):
            if r["iou"] == "":
                curve.append(None)
                continue
            values = {k: float(r[k]) for k in ("rmse", "iou", "f1", "precision", "recall")}
            curve.append(MapMetrics(threshold=math.nan, **values))
    return curve


def _curve_columns(curve, n0, checkpoints, iou_target):
    """The row's checkpoint, target and curve columns from a per-probe MapMetrics curve."""
    from systems.estimation.metrics import probes_to_reach

    row = {}
    for c in checkpoints:
        m = curve[n0 + c - 1] if n0 + c <= len(curve) else None
        for k in ("rmse", "iou", "f1"):
            row[f"{k}_at_{c}"] = None if m is None else getattr(m, k)
    # From the end of the design on: element 0 is the map after the design.
    tail = curve[n0 - 1 :] if n0 >= 1 else curve
    reached = probes_to_reach([None if m is None else m.iou for m in tail], iou_target)
    row[f"probes_to_iou_{iou_target:g}"] = None if reached is None else reached - 1
    row["iou_curve"] = " ".join("" if m is None else f"{m.iou:.4f}" for m in tail)
    row["rmse_curve"] = " ".join("" if m is None else f"{m.rmse:.1f}" for m in tail)
    return row


# -- the results file ----------------------------------------------------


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


# -- running -------------------------------------------------------------


@dataclass
class SweepOutcome:
    """What a sweep did: tasks run now, skipped as finished, failed; its times.

    ``wall_s`` is the whole call; ``run_s`` from the first task's submission
    to the last result (the cluster's start and stop left out).
    """

    tasks: int
    ran: int
    skipped: int
    failed: int
    wall_s: float
    run_s: float
    results: str
    scheduler: str
    extra: dict = field(default_factory=dict)


def run_sweep(
    sweep,
    out,
    scheduler=None,
    workers=None,
    progress=True,
    retry_failed=False,
    runner=run_task,
):
    """Run a sweep's unfinished tasks on Dask and append their rows as they finish.

    Args:
        sweep: A ``Sweep``.
        out: The output folder (its results file is resumed if present).
        scheduler: A Dask scheduler's address; None starts a LocalCluster.
        workers: LocalCluster workers (default: the machine's cores); 0
            runs the tasks one after another in this process, without Dask.
        progress: Show a progress bar over the tasks.
        retry_failed: Run again the tasks whose recorded status is "failed".
        runner: The task function, ``runner(task, out, checkpoints,
            iou_target) -> row`` (importable by name on the workers).

    Returns:
        SweepOutcome.
    """
    t0 = time.perf_counter()
    out = os.path.abspath(out)
    os.makedirs(out, exist_ok=True)
    results = ResultsFile(os.path.join(out, RESULTS_FILE), sweep.columns())
    _write_spec(sweep, out)
    tasks = sweep.tasks()
    done = {
        task_id
        for task_id, row in results.rows.items()
        if not (retry_failed and row["status"] == "failed")
    }
    todo = [t for t in tasks if t.task_id not in done]
    failed = sum(results.rows[t.task_id]["status"] == "failed" for t in tasks if t.task_id in done)
    bar = _task_bar(len(tasks), len(tasks) - len(todo), sweep.name, not progress)
    bar.set_postfix_str(f"failed {failed}")
    args = (out, list(sweep.checkpoints), sweep.iou_target)

    def finish(row):
        nonlocal failed
        results.append(row)
        failed += row["status"] != "ok"
        bar.update(1)
        bar.set_postfix_str(f"failed {failed}")

    address = "this process"
    clock = {}
    try:
        if workers == 0 and scheduler is None:
            clock["start"] = time.perf_counter()
            for task in todo:
                finish(runner(task, *args))
            clock["end"] = time.perf_counter()
        elif todo:
            address = _run_distributed(todo, args, scheduler, workers, runner, finish, clock)
    finally:
        bar.close()
    return SweepOutcome(
        tasks=len(tasks),
        ran=len(todo),
        skipped=len(tasks) - len(todo),
        failed=failed,
        wall_s=time.perf_counter() - t0,
        run_s=clock.get("end", 0.0) - clock.get("start", 0.0),
        results=results.path,
        scheduler=address,
    )


def _run_distributed(todo, args, scheduler, workers, runner, finish, clock):
    from distributed import Client, as_completed

    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as err:
            raise SweepError(
                f"could not reach a Dask scheduler at {scheduler!r} within "
                f"{CONNECT_TIMEOUT_S} s ({type(err).__name__}: {err}): start one with "
                "`dask scheduler` and workers with `dask worker ADDRESS`, or leave out "
                "--scheduler to run on this machine"
            ) from err
    address = client.scheduler.address
    try:
        clock["start"] = time.perf_counter()
        futures = {}
        for task in todo:
            future = client.submit(runner, task, *args, key=f"palpate-{task.task_id}", pure=False)
            futures[future] = task
        for future in as_completed(futures):
            task = futures[future]
            try:
                row = future.result()
            except Exception as err:  # the worker itself died, or could not run the task
                row = {**asdict(task), "task_id": task.task_id, "status": "failed"}
                row["error"] = f"{type(err).__name__}: {err}".replace("\n", " ")
            finish(row)
            future.release()
        clock["end"] = time.perf_counter()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return address


def local_cluster(workers=None):
    """A LocalCluster on this machine's loopback: ``workers`` single-threaded
    processes (default: one a core), the HTTP server on a free port."""
    from distributed import LocalCluster

    # One thread a worker: a session is CPU-bound Python and numpy, so
    # numpy's own threads would only fight the other workers.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    return LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    )


def _write_spec(sweep, out):
    from diagrams.session import write_json

    spec = asdict(sweep)
    spec["tasks"] = len(sweep.tasks())
    write_json(os.path.join(out, "sweep.json"), spec)


def _task_bar(total, initial, desc, disable):
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        unit="task",
        file=sys.stderr,
        mininterval=0.5,
        disable=disable,
    )
