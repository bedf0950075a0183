"""How a sweep scales with Dask workers, and what scheduling costs a task.

1. A CPU-bound sweep (quasistatic sessions on one scenario) run serially in
   this process and then on a LocalCluster of 1 and 2 workers, each with its
   scenario made beforehand (a worker makes a scenario's ground truth once,
   in seconds, and keeps it; that one-off cost is printed apart). Printed:
   each one's wall time from the first submission to the last result and
   its ratio to the serial time (target: 2 workers at most 0.6x).
2. Scheduling overhead: a sweep of no-op tasks through the same machinery
   (submit, run, return the row, append it to results.csv with fsync) on 2
   workers, per task (target: under 50 ms).

    python -m analysis.bench_sweep [--scenario silicone_artery] [--tasks 8]
        [--probes 40] [--noop 200] [--out results/bench_sweep]
"""

import argparse
import json
import os
import shutil
import sys
import time

from diagrams.session import scenario_world, write_json
from diagrams.sweep import local_cluster, parse_sweep, run_sweep


def noop_task(task, out_root, checkpoints, iou_target):
    """A task that does nothing but return its row: the scheduling's own cost."""
    return {"task_id": task.task_id, "kind": task.kind, "target": task.target, "status": "ok"}


def _warm(scenario):
    scenario_world(scenario)
    return os.getpid()


def _timed_sweep(sweep, out, workers, warm_scenario=None, runner=None):
    """run_sweep's run_s, with the workers' scenario made before the clock starts."""
    shutil.rmtree(out, ignore_errors=True)
    if workers == 0:
        if warm_scenario:
            scenario_world(warm_scenario)
        return run_sweep(sweep, out, workers=0, progress=False, **_runner(runner))
    from distributed import Client

    t0 = time.perf_counter()
    with local_cluster(workers) as cluster, Client(cluster) as client:
        startup = time.perf_counter() - t0
        t1 = time.perf_counter()
        if warm_scenario:
            client.run(_warm, scenario=warm_scenario)
        warm = time.perf_counter() - t1
        outcome = run_sweep(
            sweep, out, scheduler=cluster.scheduler_address, progress=False, **_runner(runner)
        )
    outcome.extra.update(cluster_start_s=startup, warm_s=warm)
    return outcome


def _runner(runner):
    return {} if runner is None else {"runner": runner}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="silicone_artery")
    parser.add_argument("--tasks", type=int, default=8, help="sessions in the CPU-bound sweep")
    parser.add_argument("--probes", type=int, default=40, help="probes per session")
    parser.add_argument("--noop", type=int, default=200, help="no-op tasks for the overhead")
    parser.add_argument("--out", default="results/bench_sweep")
    args = parser.parse_args(argv)
    sweep = parse_sweep(
        {
            "name": "bench",
            "scenarios": [args.scenario],
            "strategies": ["uniform"],
            "seeds": args.tasks,
            "fidelity": "quasistatic",
            "probes": args.probes,
        }
    )
    print(
        f"CPU-bound sweep: {args.tasks} quasistatic sessions of {args.probes} probes on "
        f"{args.scenario} (uniform strategy, seeds 0..{args.tasks - 1}); {os.cpu_count()} cores"
    )
    t0 = time.perf_counter()
    scenario_world(args.scenario)
    made = time.perf_counter() - t0
    print(f"  making the scenario (ground truth, static probe) once a process: {made:.1f} s")
    results = {"scenario_made_s": made, "cores": os.cpu_count()}
    serial = _timed_sweep(sweep, os.path.join(args.out, "serial"), 0, args.scenario)
    print(f"  {'serial, this process':26s} {serial.run_s:7.1f} s   1.00x")
    results["serial_s"] = serial.run_s
    for workers in (1, 2):
        o = _timed_sweep(sweep, os.path.join(args.out, f"w{workers}"), workers, args.scenario)
        ratio = o.run_s / serial.run_s
        note = "  (target <= 0.6x)" if workers == 2 else ""
        print(
            f"  {f'LocalCluster, {workers} worker(s)':26s} {o.run_s:7.1f} s   {ratio:.2f}x{note}"
            f"   [cluster start {o.extra['cluster_start_s']:.1f} s, scenario made on the "
            f"workers {o.extra['warm_s']:.1f} s, not timed]"
        )
        assert o.failed == 0, f"{o.failed} tasks failed: see {o.results}"
        results[f"workers_{workers}_s"] = o.run_s
        results[f"workers_{workers}_ratio"] = ratio
    noop = parse_sweep(
        {
            "name": "noop",
            "scenarios": ["noop"],
            "strategies": ["uniform"],
            "seeds": args.noop,
            "fidelity": "quasistatic",
        }
    )
    o = _timed_sweep(noop, os.path.join(args.out, "noop"), 2, runner=noop_task)
    per_task = o.run_s / args.noop
    print(
        f"scheduling overhead: {args.noop} no-op tasks on 2 workers in {o.run_s:.2f} s, "
        f"{per_task * 1e3:.1f} ms a task (target < 50 ms; submit, run, return, append + fsync)"
    )
    results["noop_tasks"] = args.noop
    results["overhead_per_task_ms"] = per_task * 1e3
    write_json(os.path.join(args.out, "bench_sweep.json"), results)
    print(f"wrote {os.path.join(args.out, 'bench_sweep.json')}")
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
