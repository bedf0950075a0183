"""Does a registration's stated 90 % bound hold on organs and poses nobody tuned it on?

The trust flag rests on a bound on the registration RMS (``PoseUncertainty``:
the larger of the linearized covariance's 90 % quantile and the parametric
bootstrap's). Its parts were built and checked on the phantom
(``tests/test_point_to_plane.py``: 20 touches of a 16 mm patch). Here the
same check runs on every organ of ``analysis/scenarios/generalization.yaml``,
each with its true pose drawn per seed, at few touches:

- touches by the local-deformation probe model (``simulate_probes``, no
  Drake: exact contact points on the organ at the drawn pose), the paper's
  initial design then uniform targets, over the full ROI or over its central
  half (a patch: the pose's valley is most curved there);
- each draw moves every touch along its normal by white noise (the
  paper's 0.3 mm, and 0.1 mm), and registers from the paper's guess (the identity and
  the default multi-start), as a user's session does;
- with the noise stated (``noise_m``) and estimated from the residuals.

Per organ and condition it prints how often the true error lies within the
linearized bound and within the reported one (the coverage, 0.9 if they are
what they claim), the share the flag trusts, and the trusted runs above the
flag's 1 mm limit. It writes the runs (CSV) and the table (markdown).

    python -m analysis.registration_coverage [--seeds 20] [--first-seed 100] \
        [--workers 2] [--out analysis/registration]
"""

import argparse
import csv
import dataclasses
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from analysis.registration_generalization import SCENARIOS_FILE, _drawn

# (label, the ROI's side as a share of the scenario's, touches in all): few
# touches, where a bound's approximations are most strained (the benchmark's
# 119-probe sessions show the many-touch case).
CONDITIONS = (("full ROI", 1.0, 20), ("central half", 0.5, 20))
# White noise along each normal, m: the paper's position noise, and a third of it
# (where a pose at 20 touches is close enough to be trusted).
NOISES_M = (0.1e-3, 0.3e-3)
STIFFNESS_N_PER_M = 500.0


def _roi(scenario, share):
    """The scenario's ROI, or the square of ``share`` of its side about its centre."""
    from systems.estimation.domain import RegionOfInterest

    roi = RegionOfInterest(scenario.roi_xy_m)
    if share == 1.0:
        return roi
    (x0, y0), (x1, y1) = roi.bounds
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, share * (x1 - x0) / 2, share * (y1 - y0) / 2
    return RegionOfInterest.rectangle(cx - hx, cx + hx, cy - hy, cy + hy)


def one_draw(task):
    """One organ, pose seed and condition: a row per noise statement."""
    from models.scenarios import X_CR
    from systems.estimation.errors import RegistrationError
    from systems.estimation.metrics import registration_rms
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel
    from systems.estimation.synthetic import design_then_uniform, simulate_probes

    name, seed, (label, share, n), noise_m = task
    scenario, mesh = _drawn(name, "none", seed)
    surface = SurfaceModel(mesh)
    X = np.asarray(X_CR(scenario), dtype=float)
    rng = np.random.default_rng([seed, n, round(share * 100), round(noise_m * 1e6)])
    targets = design_then_uniform(_roi(scenario, share), n, rng)
    clean = [
        r for r in simulate_probes(surface, X, targets, STIFFNESS_N_PER_M) if r.status == "ok"
    ]
    noisy = [
        dataclasses.replace(r, contact_point=r.contact_point + rng.normal(0, noise_m) * r.normal)
        for r in clean
    ]
    points = np.vstack([r.positions for r in clean])
    rows = []
    for stated in (True, False):
        row = {
            "organ": name,
            "seed": seed,
            "condition": label,
            "touches": n,
            "usable": len(noisy),
            "noise_mm": noise_m * 1e3,
            "noise": "stated" if stated else "estimated",
        }
        t0 = time.perf_counter()
        try:
            result = register(surface, noisy, noise_m=noise_m if stated else None)
        except RegistrationError as err:
            rows.append({**row, "error": str(err)})
            continue
        u = result.uncertainty
        rows.append(
            {
                **row,
                "rms_mm": registration_rms(result.transform, X, points) * 1e3,
                "floor_mm": u.total_floor_rms_m * 1e3,
                "linear_bound_mm": u.linear_rms_bound_m * 1e3,
                "bound_mm": u.rms_bound_m * 1e3,
                "trusted": bool(u.trusted),
                "wall_s": time.perf_counter() - t0,
            }
        )
    return rows


def summarize(rows, limit_mm):
    """The table: one line per organ, condition and noise statement, then one
    per condition and statement over all the organs."""

    def key_of(r):
        return (r["organ"], r["noise_mm"], r["condition"], r["touches"], r["noise"])

    if len({r["organ"] for r in rows}) > 1:
        rows = rows + [{**r, "organ": "all organs"} for r in rows]
    keys = list(dict.fromkeys(key_of(r) for r in rows))
    lines = [
        "| organ | noise (mm) | touches | noise | runs | median RMS (mm) | median RMS/floor "
        "| within the linearized 90 % bound | within the reported 90 % bound | trusted "
        f"| trusted above {limit_mm:g} mm | failed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in keys:
        rs = [r for r in rows if key_of(r) == key]
        ok = [r for r in rs if r.get("rms_mm") is not None]
        if not ok:
            lines.append(
                f"| {key[0]} | {key[1]:g} | {key[3]}, {key[2]} | {key[4]} | {len(rs)} | - | - | - "
                f"| - | - | - | {len(rs)} |"
            )
            continue
        rms = np.array([r["rms_mm"] for r in ok])
        floor = np.array([r["floor_mm"] for r in ok])
        linear = np.mean(rms <= np.array([r["linear_bound_mm"] for r in ok]))
        reported = np.mean(rms <= np.array([r["bound_mm"] for r in ok]))
        trusted = [r for r in ok if r["trusted"]]
        above = sum(r["rms_mm"] > limit_mm for r in trusted)
        lines.append(
            f"| {key[0]} | {key[1]:g} | {key[3]}, {key[2]} | {key[4]} | {len(rs)} "
            f"| {np.median(rms):.2f} | {np.median(rms / floor):.2f} | {linear:.2f} "
            f"| {reported:.2f} | {len(trusted)}/{len(ok)} | {above} | {len(rs) - len(ok)} |"
        )
    return "\n".join(lines)


FIELDS = (
    "organ", "seed", "condition", "touches", "usable", "noise_mm", "noise", "rms_mm", "floor_mm",
    "linear_bound_mm", "bound_mm", "trusted", "wall_s", "error",
)  # fmt: skip


def main(argv=None):
    from scipy.stats import binom

    from models.scenarios import scenario_names
    from systems.estimation.point_to_plane import TrustLimits

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scenarios", nargs="+")
    parser.add_argument("--out", default="analysis/registration")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.workers < 1:
        parser.error("--seeds and --workers must be at least 1")
    known = scenario_names(SCENARIOS_FILE)
    names = args.scenarios or known
    unknown = sorted(set(names) - set(known))
    if unknown:
        parser.error(f"no such organs in {SCENARIOS_FILE}: {unknown}; known: {known}")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    tasks = [(n, s, c, e) for n in names for e in NOISES_M for c in CONDITIONS for s in seeds]
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for i, result in enumerate(pool.map(one_draw, tasks, chunksize=2), 1):
            rows.extend(result)
            if i % 20 == 0 or i == len(tasks):
                print(f"[{i}/{len(tasks)} {time.perf_counter() - t0:.0f} s]", flush=True)
    wall = time.perf_counter() - t0
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.join(args.out, f"coverage_seeds{seeds[0]}-{seeds[-1]}")
    with open(stem + ".csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, restval="")
        writer.writeheader()
        writer.writerows(rows)
    lo, hi = (x / args.seeds for x in binom.interval(0.95, args.seeds, 0.9))
    header = (
        f"Coverage of the registration's 90 % bound: {len(names)} organs of "
        f"generalization.yaml, poses of seeds {seeds[0]}-{seeds[-1]}, touches by the "
        "local-deformation model moved by white noise along their normals, registered "
        "from the paper's guess; the noise stated or estimated from the "
        f"residuals. python -m analysis.registration_coverage, {wall:.0f} s on "
        f"{args.workers} workers. Coverage is the share of runs whose true RMS is within "
        f"the bound: 0.90 if the bound is what it claims, and then {lo:.2f}-{hi:.2f} in "
        f"95 % of tables of {args.seeds} runs (binomial). None of these poses was used to "
        "build the bound; the phantom's patch was."
    )
    text = f"{header}\n\n{summarize(rows, TrustLimits().max_rms_m * 1e3)}\n"
    with open(stem + ".md", "w") as f:
        f.write(text)
    print(text)
    print(f"wrote {stem}.csv and {stem}.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
