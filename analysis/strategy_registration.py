"""The registration each strategy's probes allow at a checkpoint, from a sweep's logs.

For every simulated run of a strategy sweep (``palpate sweep``; its run
folders keep each session's probe log), the first 19 + N probes are
registered again with the robust method from the paper's guess, as the
session's estimator does at its full multi-starts, and scored against the
seed's true pose over those probes' points (the paper's Table II RMS). Per
scenario and strategy: the mean RMS, its ratio to the best strategy's
there, and the IoU at the same checkpoint from the results file. This is
the joint strategy's test (issue 16): its registration within 1.2x of the
best strategy's and its IoU within 0.05 of the best map strategy's.

    python -m analysis.strategy_registration results/sweeps/strategies/results.csv \\
        [--at 60] [--workers 2] [--out analysis/paper/strategies] [--known CSV ...]

Beside the table it writes each run's registration (registration_at_N.csv:
task_id, target, strategy, seed, rms_mm, error). ``--known`` takes such
files of earlier runs: their rows are not registered again. A sweep run in
parts (its run folders, which hold the logs, are not kept with the results)
is so tabled whole: the results files joined, and each part's per-run file.
"""

import argparse
import csv
import functools
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from diagrams.sweep.report import label_strategies
from diagrams.sweep.results import read_parts


@functools.cache
def _organ(target):
    """The scenario's organ mesh, made once per worker (the drawn pose moves the
    organ, not its shape)."""
    from models.scenarios import load_scenario, organ_mesh

    return organ_mesh(load_scenario(target))


def register_prefix(task):
    """(row key, RMS mm or None, error) of one run's first ``n`` probes."""
    key, target, seed, log, n = task
    from models.cad import cad_model
    from models.scenarios import X_CR, load_scenario, realize_pose
    from systems.estimation.errors import RegistrationError
    from systems.estimation.loop import distinct, is_usable
    from systems.estimation.metrics import registration_rms
    from systems.estimation.probe_log import read_probe_log
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel

    scenario = realize_pose(load_scenario(target), seed)
    records = distinct([r for r in read_probe_log(log)[:n] if is_usable(r)])
    # The CAD model the session's estimator had (diagrams.station).
    surface = SurfaceModel(cad_model(_organ(target), scenario.cad, seed))
    try:
        result = register(surface, records)
    except RegistrationError as err:
        return key, None, str(err)
    points = np.vstack([r.positions for r in records])
    return key, registration_rms(result.transform, X_CR(scenario), points) * 1e3, None


RUN_COLUMNS = ("task_id", "target", "strategy", "seed", "rms_mm", "error")


def read_known(paths):
    """{task_id: (rms mm or None, error)} of earlier per-run files."""
    known = {}
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                rms = float(row["rms_mm"]) if row["rms_mm"] else None
                known[row["task_id"]] = (rms, row["error"] or None)
    return known


def registration_table(rows, found, at, initial, source):
    """The table's lines: per scenario and strategy, the registration of the
    first ``initial + at`` probes against the best strategy's there, and the
    IoU at the same checkpoint.

    Args:
        rows: The finished simulated runs (``read_results``, labelled).
        found: {task_id: (rms mm or None, error)} for every row.
    """
    groups = {}
    for r in rows:
        rms, _ = found[r["task_id"]]
        iou = r.get(f"iou_at_{at}", "")
        g = groups.setdefault((r["target"], r["strategy"]), {"rms": [], "iou": [], "failed": 0})
        if rms is None:
            g["failed"] += 1
        else:
            g["rms"].append(rms)
        if iou != "":
            g["iou"].append(float(iou))
    seeds = sorted({int(r["seed"]) for r in rows})
    lines = [
        f"Registration (robust, from the paper's guess) on the first {initial} + "
        f"{at} probes of each run, against the true pose; IoU at the same "
        f"checkpoint. Seeds {_seed_ranges(seeds)}. From {source}.",
        "",
        "| scenario | strategy | runs | mean RMS (mm) | median | x best strategy's mean "
        f"| IoU@{at} | IoU - best | failed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for target in dict.fromkeys(t for t, _ in groups):
        mine = {s: g for (t, s), g in groups.items() if t == target}
        best_rms = min(np.mean(g["rms"]) for g in mine.values() if g["rms"])
        best_iou = max(np.mean(g["iou"]) for g in mine.values() if g["iou"])
        for strategy, g in mine.items():
            rms = np.mean(g["rms"]) if g["rms"] else np.nan
            iou = np.mean(g["iou"]) if g["iou"] else np.nan
            lines.append(
                f"| {target} | {strategy} | {len(g['rms'])} | {rms:.3f} "
                f"| {np.median(g['rms']) if g['rms'] else np.nan:.3f} | {rms / best_rms:.2f} "
                f"| {iou:.2f} | {iou - best_iou:+.2f} | {g['failed']} |"
            )
    return lines


def _seed_ranges(seeds):
    """'0-9, 12' of sorted integers."""
    parts, start = [], None
    for i, s in enumerate(seeds):
        if start is None:
            start = s
        if i + 1 == len(seeds) or seeds[i + 1] != s + 1:
            parts.append(str(start) if start == s else f"{start}-{s}")
            start = None
    return ", ".join(parts)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "results", nargs="+", help="a strategy sweep's results.csv (or its parts')"
    )
    parser.add_argument("--at", type=int, default=60, help="strategy probes after the design")
    parser.add_argument("--initial", type=int, default=19)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", help="where to write registration_at_N.md (default: beside)")
    parser.add_argument(
        "--known",
        nargs="+",
        default=[],
        metavar="CSV",
        help="per-run registrations of earlier runs (registration_at_N.csv): not registered again",
    )
    args = parser.parse_args(argv)
    known = read_known(args.known)
    rows, tasks = [], []
    n = args.initial + args.at
    try:
        joined = read_parts(args.results)
    except ValueError as err:
        parser.error(str(err))
    labelled = label_strategies([r for _, r in joined])
    for (results, _), r in zip(joined, labelled, strict=True):
        if r["kind"] != "scenario" or r["status"] != "ok":
            continue
        rows.append(r)
        if r["task_id"] not in known:
            root = os.path.dirname(os.path.abspath(results))
            log = os.path.join(root, r["out_dir"], "probes.csv")
            if not os.path.exists(log):
                parser.error(
                    f"{r['task_id']}: no probe log at {log} and no --known row: give "
                    "the per-run file of the run that registered it"
                )
            tasks.append((r["task_id"], r["target"], int(r["seed"]), log, n))
    if not rows:
        parser.error(f"{', '.join(args.results)} hold no finished simulated run")
    with ProcessPoolExecutor(args.workers) as pool:
        found = {key: (rms, err) for key, rms, err in pool.map(register_prefix, tasks)}
    found.update({k: v for k, v in known.items() if k not in found})
    source = ", ".join(args.results)
    text = "\n".join(registration_table(rows, found, args.at, args.initial, source))
    print(text)
    out = args.out or os.path.dirname(os.path.abspath(args.results[0]))
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, f"registration_at_{args.at}.md")
    with open(path, "w") as f:
        f.write(text + "\n")
    with open(os.path.join(out, f"registration_at_{args.at}.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(RUN_COLUMNS)
        for r in rows:
            rms, err = found[r["task_id"]]
            w.writerow(
                [
                    r["task_id"],
                    r["target"],
                    r["strategy"],
                    r["seed"],
                    "" if rms is None else f"{rms:.6f}",
                    err or "",
                ]
            )
    print(f"wrote {path} and its per-run file")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
