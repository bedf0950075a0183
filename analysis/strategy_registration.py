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


# The touch noise the design floor is stated at, m: the floor is linear in
# it, so it sets the scale only; strategies compare by their ratio.
FLOOR_NOISE_M = 0.1e-3


def _prefix(target, seed, log, n):
    """(scenario posed at the seed, CAD surface, usable records) of a run's
    first ``n`` probes."""
    from models.cad import cad_model
    from models.scenarios import load_scenario, realize_pose
    from systems.estimation.loop import distinct, is_usable
    from systems.estimation.probe_log import read_probe_log
    from systems.estimation.surface import SurfaceModel

    scenario = realize_pose(load_scenario(target), seed)
    records = distinct([r for r in read_probe_log(log)[:n] if is_usable(r)])
    # The CAD model the session's estimator had (diagrams.station).
    return scenario, SurfaceModel(cad_model(_organ(target), scenario.cad, seed)), records


def design_floor_mm(surface, X_CR, records, sigma=FLOOR_NOISE_M):
    """What the probes' placement leaves to the noise: the predicted RMS over
    their points of a least-squares registration at the true pose X_CR, with
    white touch noise ``sigma`` along the normals (the 6x6 point-to-plane
    information of the touches, ``PoseInformation.rms_floor``), mm. The joint
    strategy's pose probes lower this; a bias the touches share (over stiff
    tissue, from the contact model) is not in it."""
    from systems.estimation.information import pose_information
    from systems.estimation.pose import transform_points

    touches = np.array([r.contact_point for r in records])
    points = np.vstack([r.positions for r in records])
    info = pose_information(surface, X_CR, touches)
    return info.rms_floor(sigma, transform_points(np.asarray(X_CR, dtype=float), points)) * 1e3


def register_prefix(task):
    """(row key, RMS mm or None, error, design floor mm) of one run's first
    ``n`` probes; with ``register`` False the RMS is not computed (None),
    the floor is."""
    key, target, seed, log, n, register_it = task
    from models.scenarios import X_CR
    from systems.estimation.errors import RegistrationError
    from systems.estimation.metrics import registration_rms
    from systems.estimation.registration import register

    scenario, surface, records = _prefix(target, seed, log, n)
    X = X_CR(scenario)
    floor = design_floor_mm(surface, X, records)
    if not register_it:
        return key, None, None, floor
    try:
        result = register(surface, records)
    except RegistrationError as err:
        return key, None, str(err), floor
    points = np.vstack([r.positions for r in records])
    return key, registration_rms(result.transform, X, points) * 1e3, None, floor


RUN_COLUMNS = ("task_id", "target", "strategy", "seed", "rms_mm", "error", "floor_mm")


def read_known(paths):
    """{task_id: (rms mm or None, error, design floor mm or None)} of earlier
    per-run files (files written before the floor was kept have none)."""
    known = {}
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                rms = float(row["rms_mm"]) if row["rms_mm"] else None
                floor = float(row["floor_mm"]) if row.get("floor_mm") else None
                known[row["task_id"]] = (rms, row["error"] or None, floor)
    return known


def registration_table(rows, found, at, initial, source):
    """The table's lines: per scenario and strategy, the registration of the
    first ``initial + at`` probes against the best strategy's there, and the
    IoU at the same checkpoint.

    Args:
        rows: The finished simulated runs (``read_results``, labelled).
        found: {task_id: (rms mm or None, error, design floor mm or None)} for
            every row.
    """
    groups = {}
    for r in rows:
        rms, _, floor = found[r["task_id"]]
        iou = r.get(f"iou_at_{at}", "")
        g = groups.setdefault(
            (r["target"], r["strategy"]), {"rms": [], "iou": [], "floor": [], "failed": 0}
        )
        if rms is None:
            g["failed"] += 1
        else:
            g["rms"].append(rms)
        if iou != "":
            g["iou"].append(float(iou))
        if floor is not None:
            g["floor"].append(floor)
    seeds = sorted({int(r["seed"]) for r in rows})
    lines = [
        f"Registration (robust, from the paper's guess) on the first {initial} + "
        f"{at} probes of each run, against the true pose; IoU at the same "
        f"checkpoint. Seeds {_seed_ranges(seeds)}. From {source}.",
        "",
        "The design floor is what the probes' placement leaves to touch noise "
        f"alone: the predicted RMS of least squares at the true pose with "
        f"{FLOOR_NOISE_M * 1e3:g} mm of white noise along each touch's normal "
        "(`design_floor_mm`; linear in the noise, so its ratio is the design's). "
        "Where the RMS is far above what the noise gives, the error is a bias "
        "that placement for the noise does not remove.",
        "",
        "| scenario | strategy | runs | mean RMS (mm) | median | x best strategy's mean "
        f"| IoU@{at} | IoU - best | failed | design floor (mm) | x best floor |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for target in dict.fromkeys(t for t, _ in groups):
        mine = {s: g for (t, s), g in groups.items() if t == target}
        best_rms = min(np.mean(g["rms"]) for g in mine.values() if g["rms"])
        best_iou = max(np.mean(g["iou"]) for g in mine.values() if g["iou"])
        best_floor = min((np.mean(g["floor"]) for g in mine.values() if g["floor"]), default=0)
        for strategy, g in mine.items():
            rms = np.mean(g["rms"]) if g["rms"] else np.nan
            iou = np.mean(g["iou"]) if g["iou"] else np.nan
            floor = np.mean(g["floor"]) if g["floor"] else None
            lines.append(
                f"| {target} | {strategy} | {len(g['rms'])} | {rms:.3f} "
                f"| {np.median(g['rms']) if g['rms'] else np.nan:.3f} | {rms / best_rms:.2f} "
                f"| {iou:.2f} | {iou - best_iou:+.2f} | {g['failed']} "
                + ("| - | - |" if floor is None else f"| {floor:.3f} | {floor / best_floor:.2f} |")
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
        root = os.path.dirname(os.path.abspath(results))
        log = os.path.join(root, r["out_dir"], "probes.csv")
        have = known.get(r["task_id"])
        if have is None and not os.path.exists(log):
            parser.error(
                f"{r['task_id']}: no probe log at {log} and no --known row: give "
                "the per-run file of the run that registered it"
            )
        if have is None or (have[2] is None and os.path.exists(log)):
            # A known row without its floor, its log still there: the floor
            # alone (geometry, no registration).
            tasks.append((r["task_id"], r["target"], int(r["seed"]), log, n, have is None))
    if not rows:
        parser.error(f"{', '.join(args.results)} hold no finished simulated run")
    with ProcessPoolExecutor(args.workers) as pool:
        done = {
            key: (rms, err, floor) for key, rms, err, floor in pool.map(register_prefix, tasks)
        }
    found = dict(known)
    for key, (rms, err, floor) in done.items():
        found[key] = (rms, err, floor) if key not in known else (*known[key][:2], floor)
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
            rms, err, floor = found[r["task_id"]]
            w.writerow(
                [
                    r["task_id"],
                    r["target"],
                    r["strategy"],
                    r["seed"],
                    "" if rms is None else f"{rms:.6f}",
                    err or "",
                    "" if floor is None else f"{floor:.6f}",
                ]
            )
    print(f"wrote {path} and its per-run file")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
