"""Registration over many seeds of one scenario: its error, and the floor it predicts.

Each seed is a full quasistatic session (its own probes, its own noise
draw) with the registration method named; the table is what the session
reported at its end. Per method: mean, median, 90th percentile and maximum
of the registration RMS over the probed points against the true pose, the
mean predicted floor (``PoseUncertainty.floor_rms_m``), the median ratio of
the two, and how many sessions flagged themselves untrusted (and how many
of those were in fact above 2x their floor, or below).

    python -m analysis.registration_seeds multimodal_noisy --seeds 20 \
        [--methods robust cmu] [--first-seed 0] [--out analysis/registration]
"""

import argparse
import csv
import json
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def one_session(args):
    scenario, method, seed = args
    from diagrams.session import run_session

    with tempfile.TemporaryDirectory() as out:
        summary, _ = run_session(
            scenario,
            fidelity="quasistatic",
            strategy="ei",  # the paper's, whatever the toolkit's default
            seed=seed,
            out=out,
            progress=False,
            registration=method,
            figures=False,
        )
    u = summary["registration_uncertainty"] or {}
    return {
        "scenario": scenario,
        "method": method,
        "seed": seed,
        "registration_rms_mm": summary["registration_rms_mm"],
        "floor_rms_mm": u.get("floor_rms_mm"),
        "total_floor_rms_mm": u.get("total_floor_rms_mm"),
        "residual_rms_mm": u.get("residual_rms_mm"),
        "condition_number": summary["registration_condition_number"],
        "trusted": u.get("trusted"),
        "rejected": len(summary["registration_rejected"] or []),
        "wall_s": summary["timings_s"]["simulate"],
    }


def table(rows):
    lines = [
        "| method | runs | mean RMS (mm) | median | 90th pct | max | mean floor (mm) "
        "| median RMS/floor | mean total floor (mm) | median RMS/total floor "
        "| untrusted | wall s/session |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for method in dict.fromkeys(r["method"] for r in rows):
        rs = [r for r in rows if r["method"] == method and r["registration_rms_mm"] is not None]
        rms = np.array([r["registration_rms_mm"] for r in rs])
        floor = np.array([r["floor_rms_mm"] for r in rs])
        total = np.array([r["total_floor_rms_mm"] for r in rs])
        untrusted = sum(not r["trusted"] for r in rs)
        lines.append(
            f"| {method} | {len(rs)} | {rms.mean():.2f} | {np.median(rms):.2f} "
            f"| {np.percentile(rms, 90):.2f} | {rms.max():.2f} | {floor.mean():.2f} "
            f"| {np.median(rms / floor):.2f} | {total.mean():.2f} "
            f"| {np.median(rms / total):.2f} | {untrusted} "
            f"| {np.mean([r['wall_s'] for r in rs]):.1f} |"
        )
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", default=["robust", "cmu"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default="analysis/registration")
    args = parser.parse_args(argv)
    tasks = [
        (args.scenario, m, s)
        for m in args.methods
        for s in range(args.first_seed, args.first_seed + args.seeds)
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(one_session, tasks))
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.join(
        args.out,
        f"{os.path.basename(args.scenario).replace(':', '_')}_seeds"
        f"{args.first_seed}-{args.first_seed + args.seeds - 1}",
    )
    with open(stem + ".csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = (
        f"{args.scenario}, quasistatic, EI, seeds {args.first_seed}-"
        f"{args.first_seed + args.seeds - 1}:\n\n{table(rows)}\n"
    )
    with open(stem + ".md", "w") as f:
        f.write(text)
    with open(stem + ".json", "w") as f:
        json.dump(rows, f, indent=1)
    print(text)
    print(f"wrote {stem}.csv, .md, .json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
