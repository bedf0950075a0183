"""Running a sweep: each task on a Dask worker (or in this process), its row
appended to the results file as it finishes."""

import csv
import math
import os
import socket
import sys
import time
from dataclasses import asdict, dataclass, field

from diagrams.session import CHECKPOINTS, IOU_TARGET
from diagrams.sweep.results import RESULTS_FILE, ResultsFile
from diagrams.sweep.spec import DATASET_INITIAL, SweepError

# How long to try to reach a given scheduler before giving up, s.
CONNECT_TIMEOUT_S = 20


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
        gp_hyperparameters=task.gp,
        overwrite=True,  # the task's own folder: a task run again starts anew
    )
    curve = _read_curve(os.path.join(out, "curve.csv"))
    n0 = summary["map"]["initial_design"]
    m = summary["map"]
    row = {
        "probes": summary["probes"],
        "probes_ok": summary["statuses"].get("ok", 0),
        "registration_rms_mm": summary["registration_rms_mm"],
        "registration_residual_mm": summary["registration_residual_mm"],
        "registration_floor_mm": (summary["registration_uncertainty"] or {}).get("floor_rms_mm"),
        "registration_total_floor_mm": (summary["registration_uncertainty"] or {}).get(
            "total_floor_rms_mm"
        ),
        "registration_trusted": (summary["registration_uncertainty"] or {}).get("trusted"),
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
        gp_hyperparameters=task.gp,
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
        "registration_floor_mm": None,
        "registration_trusted": None,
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
    """Store the sweep's identity with its results; refuse another sweep's folder."""
    import json

    from diagrams.session import write_json

    spec = json.loads(json.dumps(asdict(sweep)))
    spec["tasks"] = len(sweep.tasks())
    path = os.path.join(out, "sweep.json")
    if os.path.exists(path):
        try:
            with open(path) as f:
                before = json.load(f)
        except (OSError, ValueError):
            before = None
        if not isinstance(before, dict):
            raise SweepError(
                f"{path} is not a sweep's record: this folder holds something else; "
                "give another --out"
            )
        differ = sorted(k for k in set(spec) | set(before) if spec.get(k) != before.get(k))
        if differ:
            raise SweepError(
                f"{out} holds the results of another sweep ({before.get('name')!r}; it "
                f"differs in {', '.join(differ)}): give this one another --out, or run "
                "that sweep's own file to resume it"
            )
    write_json(path, spec)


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
