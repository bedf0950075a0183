"""Level-set estimation's confidence parameter, chosen away from the report's data.

``LevelSetEstimation`` (Gotovos et al. 2013) scores a candidate by its
ambiguity, sqrt(beta) sigma - |mu - h|: beta sets how much an unprobed
place (large sigma) weighs against one near the boundary (mu near h). The
strategy statistics report it on the two shared recorded sets, so beta
must not be chosen on them: a beta that meets the 40-probe target there
because it was picked there says nothing about the next organ.

This chooses beta on synthetic recorded-like sets
(``synthetic.recorded_like_set``: recorded-like probe grids with one to
five small stiff blobs and sometimes a ridge) and checks the choice on a
second, disjoint draw of them. Each set is replayed as a recorded one
(``replay.replay``: its 19-probe design, then ``--probes`` strategy probes,
each answered by the nearest unused probe) with level-set estimation on
its default GP, at every beta of ``--betas``. It prints, per beta and draw,
the strategy probes to the stiff-region IoU target (mean over the sets that
reached it, and how many did) and the censored mean (a set that never
reached it counted at the budget plus one), and chooses the beta of the
lowest censored mean on the tuning draw. Then, held out, the two shared
recorded sets at every beta: reported, never used for the choice.

Writes the table to ``--out`` (markdown), with the commit and the command.

    python -m analysis.lse_tuning [--tune-seeds 0 30] [--check-seeds 100 30]
        [--betas 1 1.5 2 3 3.84 6 9 16] [--probes 60] [--target 0.8] [--workers 2]
        [--recorded NAME ...]
        [--out analysis/strategies/lse_tuning.md]
"""

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from analysis.provenance import short_commit

RECORDED = ("whole_region_model_v2", "pig_liver_20150826_region1")
BETAS = (1.0, 1.5, 2.0, 3.0, 3.84, 6.0, 9.0, 16.0)


def probes_to_target(result, target):
    """Strategy probes after the design until the replay's IoU reaches ``target``
    (0: the design's map already did; None: never within the budget)."""
    from systems.estimation.metrics import probes_to_reach

    _, iou = result.curve("iou")
    reached = probes_to_reach([None if not np.isfinite(v) else v for v in iou], target)
    return None if reached is None else reached - 1


def _censored(count, budget):
    """A probe count, None (never reached) counted as ``budget + 1``."""
    return budget + 1 if count is None else count


def censored_mean(counts, budget):
    """The mean of ``counts`` with each None (never reached) counted as ``budget + 1``."""
    return float(np.mean([_censored(c, budget) for c in counts]))


def _dataset(source):
    kind, key = source
    if kind == "synthetic":
        from systems.estimation.synthetic import recorded_like_set

        return recorded_like_set(key)[0]
    from models.data import robot_data_path
    from systems.estimation.probing_data import load_probing_data

    return load_probing_data(robot_data_path(key))


def replay_set(source, betas, probes, target):
    """{beta: strategy probes to the target} of one set (one ground truth for all)."""
    from systems.estimation.acquisition import LevelSetEstimation
    from systems.estimation.constants import default_gp_model
    from systems.estimation.replay import ground_truth, replay

    dataset = _dataset(source)
    truth = ground_truth(dataset)
    out = {}
    for beta in betas:
        result = replay(
            dataset,
            LevelSetEstimation(beta=beta),
            n_probes=probes,
            truth=truth,
            gp_hyperparameters=default_gp_model("lse"),
        )
        out[beta] = probes_to_target(result, target)
    return source, out


def run(sources, betas, probes, target, workers):
    """{source: {beta: probes to the target}} over ``sources``."""
    if workers <= 1:
        return dict(replay_set(s, betas, probes, target) for s in sources)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(replay_set, s, betas, probes, target) for s in sources]
        return dict(f.result() for f in futures)


def summary(results, sources, betas, budget):
    """Per beta: (mean over reached, reached, runs, censored mean)."""
    rows = {}
    for beta in betas:
        counts = [results[s][beta] for s in sources]
        reached = [c for c in counts if c is not None]
        rows[beta] = (
            float(np.mean(reached)) if reached else float("nan"),
            len(reached),
            len(counts),
            censored_mean(counts, budget),
        )
    return rows


def paired_difference(results, sources, beta, reference, budget):
    """(mean, low, high) over ``sources`` of the censored probes to the target
    at ``beta`` less those at ``reference`` (negative: ``beta`` is faster),
    with its 95 % Student-t interval."""
    from systems.estimation.statistics import mean_interval

    return mean_interval(
        [
            _censored(results[s][beta], budget) - _censored(results[s][reference], budget)
            for s in sources
        ]
    )


def choose_beta(rows):
    """The beta of the lowest censored mean (the smaller beta on a tie)."""
    return min(rows, key=lambda beta: (rows[beta][3], beta))


def _table(title, rows, chosen, target):
    lines = [
        f"**{title}**",
        "",
        f"| beta | probes to IoU {target:g}, mean of reached | reached | censored mean |",
        "|---|---|---|---|",
    ]
    for beta, (mean, n_reached, n, censored) in rows.items():
        mark = " (chosen)" if beta == chosen else ""
        lines.append(f"| {beta:g}{mark} | {mean:.1f} | {n_reached}/{n} | {censored:.1f} |")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tune-seeds", nargs=2, type=int, default=(0, 30), metavar=("FIRST", "N"))
    parser.add_argument(
        "--check-seeds", nargs=2, type=int, default=(100, 30), metavar=("FIRST", "N")
    )
    parser.add_argument("--betas", nargs="+", type=float, default=list(BETAS))
    parser.add_argument("--probes", type=int, default=60)
    parser.add_argument("--target", type=float, default=0.8)
    parser.add_argument(
        "--reference",
        type=float,
        default=9.0,
        help="the beta the choice is compared with, paired (9: Gotovos et al.'s)",
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--recorded", nargs="*", default=list(RECORDED), help="the held-out recorded sets"
    )
    parser.add_argument("--out", default=os.path.join("analysis", "strategies", "lse_tuning.md"))
    args = parser.parse_args(argv)
    (t0, nt), (c0, nc) = args.tune_seeds, args.check_seeds
    tune = [("synthetic", s) for s in range(t0, t0 + nt)]
    check = [("synthetic", s) for s in range(c0, c0 + nc)]
    if set(tune) & set(check):
        parser.error("the tuning and the checking seeds overlap: the check would be in-sample")
    recorded = [("recorded", name) for name in args.recorded]
    betas = sorted(set(args.betas) | {args.reference})
    if not all(b > 0 for b in betas):
        parser.error(f"every beta must be positive, not {betas}")
    started = time.perf_counter()
    results = run(tune + check + recorded, betas, args.probes, args.target, args.workers)
    elapsed = time.perf_counter() - started
    tuned = summary(results, tune, betas, args.probes)
    chosen = choose_beta(tuned)
    checked = summary(results, check, betas, args.probes)
    command = "python -m analysis.lse_tuning " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    lines = [
        f"Made at {short_commit()} by `{command.strip()}` ({elapsed:.0f} s on {args.workers} "
        "workers). Level-set estimation on its default GP, each set replayed with its "
        f"19-probe design and {args.probes} strategy probes; a set that never reached "
        f"IoU {args.target:g} counts {args.probes + 1} in the censored mean. beta is chosen "
        f"on the tuning draw (synthetic sets {t0}-{t0 + nt - 1}) alone; the check (synthetic "
        f"sets {c0}-{c0 + nc - 1}) and the recorded sets are held out.",
        "",
        *_table(f"Tuning: synthetic sets {t0}-{t0 + nt - 1}", tuned, chosen, args.target),
        "",
        *_table(
            f"Check, held out: synthetic sets {c0}-{c0 + nc - 1}", checked, chosen, args.target
        ),
        "",
        "**Held out: the shared recorded sets** (strategy probes to IoU "
        f"{args.target:g}; 'never' within {args.probes})",
        "",
        "| beta | " + " | ".join(args.recorded) + " |",
        "|---|" + "---|" * len(args.recorded),
    ]
    for beta in betas:
        cells = [results[r][beta] for r in recorded]
        mark = " (chosen)" if beta == chosen else ""
        lines.append(
            f"| {beta:g}{mark} | "
            + " | ".join("never" if c is None else str(c) for c in cells)
            + " |"
        )
    lines += ["", f"Chosen: beta = {chosen:g}."]
    for title, sources in (("tuning", tune), ("check, held out", check)):
        m, lo, hi = paired_difference(results, sources, chosen, args.reference, args.probes)
        lines.append(
            f"Against beta = {args.reference:g}, paired over the {title} sets: {m:+.1f} "
            f"[{lo:+.1f}, {hi:+.1f}] probes (censored; 95 % interval)."
        )
    text = "\n".join(lines) + "\n"
    print(text)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        f.write(text)
    print(f"wrote {args.out}")
    return chosen


if __name__ == "__main__":
    main()
