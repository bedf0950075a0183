"""The two fidelities against each other: dynamic (the controlled robot) and quasistatic
(posed contact queries), on the same tissue and sensor at the same targets.

For each scenario both fidelities probe the same fixed targets (the
scenario's initial design: the ROI's vertices and interior points, on
flanks and tops alike). Per probe: the distance between the two zero-force
contact points, the angle between the normals, the line-fit stiffness of
each and its difference, each fidelity's stiffness against static posed
indentation at its own contact point (the ground truth's method), and the
wall time per probe.

    python -m analysis.fidelity [--scenarios NAME ...] [--out results/fidelity]
"""

import argparse
import json
import os

import numpy as np

from diagrams.station import MakeProbingStation, RunPalpation
from models.scenarios import LoadScenario, organ_mesh, scenario_names
from systems.estimation.constants import MM
from systems.estimation.domain import RegionOfInterest
from systems.estimation.stiffness import fit_probe_stiffness


def design_targets(scenario):
    roi = RegionOfInterest(scenario.roi_xy_m)
    n_interior = max(0, scenario.n_initial - len(roi.vertices))
    return roi.initial_design(n_interior=n_interior)


def stiffness(record):
    if record.status not in ("ok", "force_limit"):
        return np.nan
    fit = fit_probe_stiffness(record.positions, record.forces, record.contact_point, record.normal)
    return fit.slope_N_per_m if fit.valid else np.nan


def probe_both(scenario):
    """The scenario's design targets probed in both fidelities:
    {fidelity: (records, wall time per probe, station)}."""
    mesh = organ_mesh(scenario)
    targets = design_targets(scenario)
    runs = {}
    for fidelity in ("dynamic", "quasistatic"):
        station = MakeProbingStation(scenario, targets, fidelity, organ_C=mesh)
        records, _, _ = RunPalpation(station, len(targets))
        runs[fidelity] = (records, station.extra["advance_s"] / len(targets), station)
    return runs


def compare(name):
    scenario = LoadScenario(name)
    targets = design_targets(scenario)
    runs = probe_both(scenario)
    dyn, qs = runs["dynamic"][0], runs["quasistatic"][0]
    probe = runs["quasistatic"][2].static_probe
    rows = []
    for a, b in zip(dyn, qs, strict=True):
        both = np.all(np.isfinite(a.contact_point)) and np.all(np.isfinite(b.contact_point))
        ka, kb = stiffness(a), stiffness(b)
        truth_a = probe.stiffness(a.contact_point, a.normal) if both else np.nan
        truth_b = probe.stiffness(b.contact_point, b.normal) if both else np.nan
        rows.append(
            {
                "probe": a.probe_id,
                "status": [a.status, b.status],
                "contact_mm": float(np.linalg.norm(a.contact_point - b.contact_point) / MM)
                if both
                else None,
                "normal_deg": float(np.degrees(np.arccos(np.clip(a.normal @ b.normal, -1, 1))))
                if both
                else None,
                "stiffness_N_per_m": [float(ka), float(kb)],
                "dynamic_vs_quasistatic_pct": float(100 * (ka - kb) / kb),
                "vs_static_pct": [
                    float(100 * (ka / truth_a - 1)),
                    float(100 * (kb / truth_b - 1)),
                ],
            }
        )
    return {
        "scenario": name,
        "targets": len(targets),
        "wall_per_probe_s": {f: runs[f][1] for f in runs},
        "probes": rows,
    }


def summarize(result):
    rows = result["probes"]

    def col(key, i=None):
        v = [r[key] if i is None else r[key][i] for r in rows]
        return np.array([x for x in v if x is not None and np.isfinite(x)])

    d, n = col("contact_mm"), col("normal_deg")
    k = col("dynamic_vs_quasistatic_pct")
    sd, sq = col("vs_static_pct", 0), col("vs_static_pct", 1)
    w = result["wall_per_probe_s"]
    same = sum(r["status"][0] == r["status"][1] for r in rows)
    return (
        f"| {result['scenario']} | {result['targets']} ({same} same status) "
        f"| {np.median(d):.3f} / {d.max():.3f} | {np.median(n):.2f} / {n.max():.2f} "
        f"| {k.mean():+.1f} [{k.min():+.1f}, {k.max():+.1f}] "
        f"| {sd.mean():+.1f} / {np.abs(sd).max():.1f} | {sq.mean():+.1f} / {np.abs(sq).max():.1f} "
        f"| {w['dynamic']:.2f} | {w['quasistatic']:.3f} | {w['dynamic'] / w['quasistatic']:.0f}x |"
    )


HEADER = (
    "| scenario | probes | contact apart, mm (median / max) | normals apart, deg (median / max) "
    "| stiffness dyn vs qs, % mean [min, max] | dyn vs static, % mean / max abs "
    "| qs vs static, % mean / max abs | dyn s/probe | qs s/probe | speed-up |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="*", default=scenario_names())
    parser.add_argument("--out", default="results/fidelity")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    results = [compare(name) for name in args.scenarios]
    with open(os.path.join(args.out, "fidelity.json"), "w") as f:
        json.dump(results, f, indent=2)
    print(HEADER)
    for result in results:
        print(summarize(result))
    print(f"(per-probe figures in {os.path.join(args.out, 'fidelity.json')})")


if __name__ == "__main__":
    main()
