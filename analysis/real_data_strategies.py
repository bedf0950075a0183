"""Probing strategies compared on real robot data, by replay.

Each strategy (EI with the paper's exploration probe after every 5, plug-in EI,
level-set estimation, UCB,
maximum variance, uniform random, the raster grid) is replayed on the
recorded probing sets (``palpate replay``'s rule: each proposal answered by
the nearest unused recorded probe) for many seeds, after the paper's
19-probe initial design. Printed: map RMSE and stiff-region IoU and F1 after
20, 40, 60 and 100 strategy probes, as the mean over seeds with its 95%
confidence interval (Student t), and the normalized area under the recall
curve over the 100 probes. Written: the table (markdown), every run's
numbers (JSON) and one figure of the curves.

The seed drives the strategies' random choices only (EI's exploration
probes, uniform sampling); the initial design is the paper's fixed one, so
maximum variance, UCB and the raster give the same run for every seed (an
interval of zero width: their result on this dataset is exact, not a
sample).

    python -m analysis.real_data_strategies [--seeds 20] [--probes 100]
        [--data DIR] [--out results/real_data_strategies]
"""

import argparse
import json
import os
import time

import numpy as np

from models.data import data_dir
from systems.estimation.probing_data import load_probing_data
from systems.estimation.replay import ground_truth, replay
from systems.estimation.statistics import curve_band, format_interval, mean_interval

DATASETS = ("whole_region_model_v2", "pig_liver_20150826_region1")
STRATEGIES = ("ei", "ei_plugin", "lse", "ucb", "maxvar", "uniform", "grid")
CHECKPOINTS = (20, 40, 60, 100)
METRICS = ("rmse", "iou", "f1")


def run_all(folder, seeds, n_probes, n_initial=19):
    runs = []
    for name in DATASETS:
        dataset = load_probing_data(os.path.join(folder, name + ".mat"))
        truth = ground_truth(dataset)
        for strategy in STRATEGIES:
            t0 = time.perf_counter()
            for seed in range(seeds):
                r = replay(
                    dataset,
                    strategy,
                    n_initial=n_initial,
                    n_probes=n_probes,
                    seed=seed,
                    truth=truth,
                )
                n, recall = r.curve("recall")
                runs.append(
                    {
                        "dataset": name,
                        "strategy": strategy,
                        "seed": seed,
                        "at": {
                            str(c): {k: r.at(c, k) for k in METRICS + ("recall",)}
                            for c in CHECKPOINTS
                            if c <= n_probes
                        },
                        "recall_auc": r.recall_auc(),
                        "curves": {k: r.curve(k)[1].tolist() for k in METRICS + ("recall",)},
                        "snap_mm_median": float(np.median([s["snap_m"] for s in r.steps]) * 1e3),
                        "wall_s": r.wall_time_s,
                    }
                )
            dt = time.perf_counter() - t0
            print(f"  {name} {strategy}: {seeds} replays in {dt:.1f} s", flush=True)
    return runs


def table(runs, n_probes):
    checkpoints = [c for c in CHECKPOINTS if c <= n_probes]
    head = ["dataset", "strategy"] + [f"{k}@{c}" for c in checkpoints for k in METRICS]
    head += ["recall AUC"]
    rows = []
    for name in DATASETS:
        for strategy in STRATEGIES:
            sel = [r for r in runs if r["dataset"] == name and r["strategy"] == strategy]
            row = [name, strategy]
            for c in checkpoints:
                for k in METRICS:
                    m, lo, hi = mean_interval([r["at"][str(c)][k] for r in sel])
                    row.append(_fmt(k, m, lo, hi))
            m, lo, hi = mean_interval([r["recall_auc"] for r in sel])
            row.append(_fmt("auc", m, lo, hi))
            rows.append(row)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _fmt(key, m, lo, hi):
    return format_interval(m, lo, hi, 0 if key == "rmse" else 2)


def figure(runs, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(DATASETS), figsize=(11, 7), dpi=120, sharex=True)
    colors = dict(zip(STRATEGIES, plt.cm.tab10.colors, strict=False))
    for j, name in enumerate(DATASETS):
        for i, key in enumerate(("rmse", "iou")):
            ax = axes[i, j]
            for strategy in STRATEGIES:
                curves = np.array(
                    [
                        r["curves"][key]
                        for r in runs
                        if r["dataset"] == name and r["strategy"] == strategy
                    ]
                )
                n = np.arange(curves.shape[1])
                m, half = curve_band(curves)
                ax.plot(n, m, color=colors[strategy], label=strategy, lw=1.3)
                ax.fill_between(n, m - half, m + half, color=colors[strategy], alpha=0.2, lw=0)
            ax.set_title(f"{name}", fontsize=9)
            ax.set_ylabel({"rmse": "map RMSE (N/m)", "iou": "stiff-region IoU"}[key])
            ax.grid(alpha=0.3)
            if i == 1:
                ax.set_xlabel("probes after the 19-probe initial design")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(
        "Strategies replayed on real probing data (mean and 95% CI over seeds)", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--probes", type=int, default=100)
    parser.add_argument(
        "--data",
        default=os.path.join(data_dir(), "robot-palpation-data"),
        help="folder with the ProbingData .mat files",
    )
    parser.add_argument("--out", default="results/real_data_strategies")
    args = parser.parse_args(argv)
    missing = [d for d in DATASETS if not os.path.exists(os.path.join(args.data, d + ".mat"))]
    if missing:
        parser.error(f"{args.data}: missing {', '.join(d + '.mat' for d in missing)}; pass --data")
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    print(
        f"replaying {len(STRATEGIES)} strategies x {args.seeds} seeds on {len(DATASETS)} datasets",
        flush=True,
    )
    runs = run_all(args.data, args.seeds, args.probes)
    text = table(runs, args.probes)
    print()
    print(
        f"Map RMSE (N/m), stiff-region IoU and F1 after 20/40/60/100 strategy probes, and "
        f"the recall AUC: mean [95% CI] over {args.seeds} seeds"
    )
    print(text)
    with open(os.path.join(args.out, "table.md"), "w") as f:
        f.write(text + "\n")
    with open(os.path.join(args.out, "runs.json"), "w") as f:
        json.dump(runs, f)
    figure(runs, os.path.join(args.out, "curves.png"))
    print(
        f"\nwrote table.md, runs.json, curves.png to {args.out} ({time.perf_counter() - t0:.0f} s)"
    )


if __name__ == "__main__":
    main()
