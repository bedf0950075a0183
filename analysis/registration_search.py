"""Is a registration's error its search's, or its data's?

A registration above its predicted floor (the Cramer-Rao floor of the
touches' noise at one minimum) is so for one of two reasons: the search
missed a minimum that fits better (its fault), or the touches' likelihood
has several minima that fit about as well, the truth's among them, and the
data alone cannot tell them apart (no estimator choosing by the fit can do
better; the floor of one minimum is then no floor). This tells them apart
on the session logs of ``analysis.registration_generalization``: each log is
registered as the toolkit does (the multi-start from the identity: the
best-fitting minimum, ``estimate="mode"``, and the minima's posterior mean,
the default) and once more from the true pose alone (the minimum about the
truth, no multi-start). Per organ and noise it prints the median and 90th
percentile registration RMS of each against the true pose, the minimum
about the truth's RMS against its own noise floor (the covariance's check
on real sessions), and in how many runs the chosen minimum fits at least
as well as the one about the truth (its robust cost, the one the search
compares, no higher): where it does, the error is the data's.

    python -m analysis.registration_search --logs DIR [--scenarios NAME ...] \\
        [--first-seed 60] [--seeds 10] [--noises paper] [--out analysis/registration]
"""

import argparse
import csv
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from analysis.registration_generalization import NOISES, SCENARIOS_FILE, _drawn, log_path

# Two minima closer than this fraction of the noise floor (RMS over the
# probed points) are one.
SAME_MINIMUM = 0.1


def one_log(task):
    """The rows of one session log: the chosen minimum, the mean, the truth's minimum."""
    from models.scenarios import X_CR
    from systems.estimation import point_to_plane as p2p
    from systems.estimation.metrics import registration_rms
    from systems.estimation.probe_log import read_probe_log
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel

    name, noise, seed, logs = task
    scenario, mesh = _drawn(name, noise, seed)
    records = read_probe_log(log_path(logs, name, noise, seed))
    X = X_CR(scenario)
    surface = SurfaceModel(mesh)
    points = np.vstack([r.positions for r in records if r.n_samples])
    t0 = time.perf_counter()
    mode = register(surface, records, estimate="mode")
    mean = register(surface, records, estimate="mean")
    truth = register(surface, records, initial_guesses=[X], initial_guess=X, estimate="mode")
    touches, _ = p2p.gate_probes(records)
    A = np.array([t.point for t in touches])
    # The residuals less the touch bias where the registration models one.
    z = p2p.bias_regressor_used(touches)
    z = np.zeros(len(A)) if z is None else z
    residuals = [
        p2p.point_to_plane_residuals(surface, A, r.transform)[2] - r.uncertainty.beta_m * z
        for r in (mode, truth)
    ]
    # One scale for both costs, as the search compares its seeds.
    scale = min(p2p._robust_scale(r, 1e-5) for r in residuals)
    cost_mode, cost_truth = (p2p.robust_cost(r, scale) for r in residuals)
    return {
        "organ": name,
        "noise": noise,
        "seed": seed,
        "rms_mode_mm": registration_rms(mode.transform, X, points) * 1e3,
        "rms_mean_mm": registration_rms(mean.transform, X, points) * 1e3,
        "rms_truth_minimum_mm": registration_rms(truth.transform, X, points) * 1e3,
        "floor_mm": mode.uncertainty.floor_rms_m * 1e3,
        "truth_minimum_floor_mm": truth.uncertainty.floor_rms_m * 1e3,
        "minima": len(mean.uncertainty.minima_weights),
        "chosen_is_truths_minimum": bool(
            registration_rms(mode.transform, truth.transform, points)
            < SAME_MINIMUM * truth.uncertainty.floor_rms_m
        ),
        "chosen_fits_as_well": bool(cost_mode <= cost_truth),
        "cost_mode_minus_truth": float(cost_mode - cost_truth),
        "trusted_mode": mode.uncertainty.trusted,
        "trusted_mean": mean.uncertainty.trusted,
        "wall_s": time.perf_counter() - t0,
    }


def summarize(rows):
    """The table: one line per organ and noise."""
    keys = list(dict.fromkeys((r["organ"], r["noise"]) for r in rows))
    lines = [
        "| organ | noise | runs | mode: median RMS (mm) | 90th pct | RMS over runs "
        "| mean: median RMS (mm) | 90th pct | RMS over runs "
        "| truth's minimum: median RMS (mm) | its median RMS/noise floor "
        "| runs above 1.5x floor | of them: the truth's minimum | another that fits as well "
        "| another that fits worse | trusted above 1 mm: mode | mean |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for organ, noise in keys:
        rs = [r for r in rows if (r["organ"], r["noise"]) == (organ, noise)]
        mode = np.array([r["rms_mode_mm"] for r in rs])
        mean = np.array([r["rms_mean_mm"] for r in rs])
        truth = np.array([r["rms_truth_minimum_mm"] for r in rs])
        floor = np.array([r["floor_mm"] for r in rs])
        ratio = truth / np.array([r["truth_minimum_floor_mm"] for r in rs])
        above = mode > 1.5 * floor
        of_them = [r for r, a in zip(rs, above, strict=True) if a]
        same = sum(bool(r["chosen_is_truths_minimum"]) for r in of_them)
        as_well = sum(
            bool(r["chosen_fits_as_well"]) and not r["chosen_is_truths_minimum"] for r in of_them
        )
        worse = len(of_them) - same - as_well
        trusted_mode = sum(bool(r["trusted_mode"]) and r["rms_mode_mm"] > 1 for r in rs)
        trusted_mean = sum(bool(r["trusted_mean"]) and r["rms_mean_mm"] > 1 for r in rs)
        lines.append(
            f"| {organ} | {noise} | {len(rs)} | {np.median(mode):.2f} "
            f"| {np.percentile(mode, 90):.2f} | {np.sqrt(np.mean(mode**2)):.2f} "
            f"| {np.median(mean):.2f} | {np.percentile(mean, 90):.2f} "
            f"| {np.sqrt(np.mean(mean**2)):.2f} | {np.median(truth):.2f} | {np.median(ratio):.2f} "
            f"| {int(above.sum())} | {same} | {as_well} | {worse} | {trusted_mode} "
            f"| {trusted_mean} |"
        )
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", required=True, help="registration_generalization's logs")
    parser.add_argument("--scenarios", nargs="+")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--noises", nargs="+", default=["paper"], choices=list(NOISES))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="analysis/registration")
    args = parser.parse_args(argv)
    from models.scenarios import scenario_names

    names = args.scenarios or scenario_names(SCENARIOS_FILE)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    tasks = [(n, noise, s, args.logs) for n in names for noise in args.noises for s in seeds]
    missing = [t for t in tasks if not os.path.exists(log_path(args.logs, *t[:3]))]
    if missing:
        raise SystemExit(
            f"registration_search: {len(missing)} of {len(tasks)} logs are missing (the "
            f"first: {log_path(args.logs, *missing[0][:3])}); run "
            "python -m analysis.registration_generalization --logs DIR first"
        )
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for k, row in enumerate(pool.map(one_log, tasks), 1):
            rows.append(row)
            print(
                f"[{k}/{len(tasks)} {time.perf_counter() - t0:.0f} s] {row['organ']} "
                f"{row['noise']} seed {row['seed']}: mode {row['rms_mode_mm']:.2f} mean "
                f"{row['rms_mean_mm']:.2f} truth's minimum {row['rms_truth_minimum_mm']:.2f} mm",
                flush=True,
            )
    table = summarize(rows)
    header = (
        f"The registration's search against its data: {len(names)} organs, seeds "
        f"{seeds.start}-{seeds.stop - 1}, noise {', '.join(args.noises)}, the logs of "
        f"{args.logs}, in {time.perf_counter() - t0:.0f} s on {args.workers} workers.\n\n"
        "mode: the multi-start's best-fitting minimum; mean: the minima's posterior mean "
        "(the default); RMS over runs: the root mean square of the runs' RMS (what the mean "
        "minimizes in expectation). Truth's minimum: refined from the true pose alone. Runs "
        "above 1.5x floor: the mode's RMS above 1.5 times its noise floor; of them, the "
        "chosen minimum is the truth's (within a tenth of the floor: the excess is that "
        "minimum's own, a bias or the valley's shape), another that fits at least as well "
        "(its robust cost no higher: the data's, no fit could tell), or another that fits "
        "worse (the search's)."
    )
    print(header + "\n\n" + table)
    os.makedirs(args.out, exist_ok=True)
    stem = f"search_seeds{seeds.start}-{seeds.stop - 1}"
    with open(os.path.join(args.out, stem + ".md"), "w") as f:
        f.write(header + "\n\n" + table + "\n")
    with open(os.path.join(args.out, stem + ".csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {os.path.join(args.out, stem)}.md, .csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
