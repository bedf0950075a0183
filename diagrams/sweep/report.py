"""The table and curves of a sweep, from its results file alone.

Reads a ``palpate sweep`` results file (wherever the sweep ran) and prints,
per (scenario or dataset, fidelity, strategy), the mean and 95% Student-t
interval over seeds of: the registration RMS; map RMSE, stiff-region IoU and
F1 at each checkpoint (strategy probes after the initial design); and the
strategy probes needed to reach the IoU target (over the runs that reached
it, with how many did). Failed runs are counted and left out. Writes the
table (markdown), its numbers (JSON) and a figure of the IoU and RMSE curves
(mean and 95% band).

An interval of zero width means every seed gave the same number: a
deterministic strategy (maximum variance, UCB, grid) on a noise-free
scenario does not depend on the seed, nor does a strategy without random
choices on a recorded set (the replay's design and data are the seed's too).

    python -m diagrams.sweep.report results/sweeps/NAME/results.csv [--out DIR]
    python -m diagrams.sweep.report PART1.csv PART2.csv ... --out DIR

A sweep run in parts (each part a sweep file of some of its tasks) is
tabled whole from its parts' results files, each task in one of them.
"""

import argparse
import json
import os
import re
import sys

import numpy as np

from diagrams.sweep.results import read_parts
from systems.estimation.constants import default_gp_model
from systems.estimation.statistics import curve_band, format_interval, mean_interval


def _float(text):
    return float(text) if text not in ("", None) else np.nan


def _curve(text):
    return np.array([_float(v) for v in text.split(" ")]) if text else np.zeros(0)


def label_strategies(rows):
    """Each row's strategy as the table names it: the name alone for the GP
    the strategy runs with by default (``constants.default_gp_model``: log
    for lse and joint, fixed for the others), ``lse+fixed`` or ``ei+ml`` for
    another (a results file from before the ``gp`` column has the paper's
    fixed one)."""
    for r in rows:
        gp = r.get("gp") or "fixed"
        if gp != default_gp_model(r["strategy"]):
            r["strategy"] = f"{r['strategy']}+{gp}"
    return rows


def checkpoints_of(rows):
    """The checkpoints and IoU target the results file's columns were made for."""
    keys = rows[0].keys()
    checkpoints = sorted(int(m.group(1)) for k in keys if (m := re.fullmatch(r"iou_at_(\d+)", k)))
    target = next(k for k in keys if k.startswith("probes_to_iou_"))
    return checkpoints, target


def summarize(rows):
    """One dict per (target, fidelity, strategy), in the file's first-seen order."""
    checkpoints, target_key = checkpoints_of(rows)
    groups = {}
    for r in rows:
        groups.setdefault((r["target"], r["fidelity"], r["strategy"]), []).append(r)
    out = []
    for (target, fidelity, strategy), sel in groups.items():
        ok = [r for r in sel if r["status"] == "ok"]
        g = {
            "target": target,
            "fidelity": fidelity,
            "strategy": strategy,
            "runs": len(sel),
            "failed": len(sel) - len(ok),
            "errors": sorted({r["error"] for r in sel if r["status"] != "ok"}),
            "registration_rms_mm": mean_interval([_float(r["registration_rms_mm"]) for r in ok]),
        }
        for c in checkpoints:
            for k in ("rmse", "iou", "f1"):
                g[f"{k}_at_{c}"] = mean_interval([_float(r[f"{k}_at_{c}"]) for r in ok])
        reached = [_float(r[target_key]) for r in ok if r[target_key] != ""]
        g[target_key] = mean_interval(reached)
        g["reached"] = len(reached)
        g["ok"] = len(ok)
        # A ground truth without a stiff region scores no IoU at all.
        g["stiff_region"] = not ok or any(
            np.isfinite(_float(r.get(k)))
            for r in ok
            for k in ["map_iou", *(f"iou_at_{c}" for c in checkpoints)]
        )
        out.append(g)
    return out, checkpoints, target_key


def table(groups, checkpoints, target_key):
    target = target_key.removeprefix("probes_to_iou_")
    head = ["scenario", "fidelity", "strategy", "runs (failed)", "reg. RMS mm"]
    for c in checkpoints:
        head += [f"RMSE@{c}", f"IoU@{c}", f"F1@{c}"]
    head += [f"probes to IoU {target} (reached)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        row = [g["target"], g["fidelity"], g["strategy"], f"{g['runs']} ({g['failed']})"]
        row.append(format_interval(*g["registration_rms_mm"], 2))
        for c in checkpoints:
            row.append(format_interval(*g[f"rmse_at_{c}"], 0))
            row.append(format_interval(*g[f"iou_at_{c}"], 2))
            row.append(format_interval(*g[f"f1_at_{c}"], 2))
        if g["stiff_region"]:
            row.append(f"{format_interval(*g[target_key], 1)} ({g['reached']}/{g['ok']})")
        else:
            row.append("no stiff region")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def figure(rows, path, target_value):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = list(dict.fromkeys((r["target"], r["fidelity"]) for r in rows))
    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    colors = dict(zip(strategies, plt.cm.tab10.colors, strict=False))
    # Three panels a row; each panel an IoU plot above an RMSE plot.
    ncols = min(3, len(panels))
    nrows = 2 * int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(3.8 * ncols, 3.1 * nrows), dpi=110, squeeze=False
    )
    for j in range(len(panels), ncols * nrows // 2):  # the last row's unused places
        row, col = 2 * (j // ncols), j % ncols
        axes[row, col].set_visible(False)
        axes[row + 1, col].set_visible(False)
    for j, (target, fidelity) in enumerate(panels):
        row, col = 2 * (j // ncols), j % ncols
        for i, key in enumerate(("iou_curve", "rmse_curve")):
            ax = axes[row + i, col]
            for strategy in strategies:
                curves = [
                    _curve(r[key])
                    for r in rows
                    if (r["target"], r["fidelity"], r["strategy"]) == (target, fidelity, strategy)
                    and r["status"] == "ok"
                ]
                if not curves:
                    continue
                width = max(len(c) for c in curves)
                stack = np.full((len(curves), width), np.nan)
                for k, c in enumerate(curves):
                    stack[k, : len(c)] = c
                m, half = curve_band(stack)
                n = np.arange(width)
                ax.plot(n, m, color=colors[strategy], lw=1.2, label=strategy)
                ax.fill_between(n, m - half, m + half, color=colors[strategy], alpha=0.2, lw=0)
            if key == "iou_curve":
                ax.axhline(target_value, color="k", lw=0.6, ls="--")
                ax.set_title(f"{target} ({fidelity})", fontsize=9)
                ax.set_ylim(0, 1)
            ax.set_ylabel("stiff-region IoU" if key == "iou_curve" else "map RMSE (N/m)")
            ax.set_xlabel("probes after the initial design")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Strategies: mean and 95% band over seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "results",
        nargs="+",
        help="a sweep's results.csv, or the results of the parts of one sweep (joined)",
    )
    parser.add_argument(
        "--out", help="where to write (default: beside the results; needed for several)"
    )
    args = parser.parse_args(argv)
    for path in args.results:
        if not os.path.exists(path):
            parser.error(f"no results file at {path}")
    if len(args.results) > 1 and not args.out:
        parser.error(f"{len(args.results)} results files are joined: say where with --out")
    try:
        rows = [row for _, row in read_parts(args.results)]
    except ValueError as err:
        parser.error(str(err))
    rows = label_strategies(rows)
    source = " + ".join(args.results)
    if not rows:
        parser.error(f"{source} holds no finished task yet")
    out = args.out or os.path.dirname(os.path.abspath(args.results[0]))
    os.makedirs(out, exist_ok=True)
    groups, checkpoints, target_key = summarize(rows)
    text = table(groups, checkpoints, target_key)
    print(
        f"{len(rows)} runs from {source}: mean [95% CI] over seeds; checkpoints are "
        "strategy probes after the initial design"
    )
    print(text)
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(text + "\n")
    with open(os.path.join(out, "table.json"), "w") as f:
        json.dump(groups, f, indent=1, default=float)
    figure(rows, os.path.join(out, "curves.png"), float(target_key.removeprefix("probes_to_iou_")))
    print(f"wrote table.md, table.json and curves.png to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
