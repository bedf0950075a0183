"""Build times and ground-truth maps of the named scenarios.

For each scenario: the time to build its world (robot, tissue and features
in a plant and scene graph) with an empty mesh cache (tetrahedralization
included) and again from the cache, the tetrahedra it holds, the time of its
exhaustive-grid ground truth (static posed indentation at every grid point
of the ROI, 10 depths each), and the map's baseline and feature contrast.
Writes each ground truth as CSV and PNG.

    python -m analysis.bench_world [--out results/ground_truth] [--spacing 0.002]
"""

import argparse
import os
import tempfile
import time

import numpy as np

from diagrams.figures import save_map
from diagrams.ground_truth import scenario_ground_truth
from diagrams.static_probe import StaticProbe
from models.scenarios import LoadScenario, organ_mesh, scenario_names
from models.world import populate_world


def build_time(scenario, mesh):
    t0 = time.perf_counter()
    probe = StaticProbe(
        lambda plant: populate_world(plant, scenario, mesh), scenario.probe.radius_m
    )
    return probe, time.perf_counter() - t0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/ground_truth")
    parser.add_argument(
        "--spacing",
        type=float,
        default=None,
        help="ground-truth grid spacing, m (default: the scenario's)",
    )
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    rows = []
    cache = os.environ.get("PALPATION_CACHE")
    for name in scenario_names():
        scenario = LoadScenario(name)
        mesh = organ_mesh(scenario)
        with tempfile.TemporaryDirectory() as cold:
            os.environ["PALPATION_CACHE"] = cold
            _, t_cold = build_time(scenario, mesh)
        if cache is None:
            os.environ.pop("PALPATION_CACHE")
        else:
            os.environ["PALPATION_CACHE"] = cache
        build_time(scenario, mesh)  # fill the real cache
        probe, t_cached = build_time(scenario, mesh)
        tets = sum(f["tetrahedra"] for f in probe.tissue.files.values())
        truth = scenario_ground_truth(scenario, spacing=args.spacing, probe=probe, organ_C=mesh)
        k = truth.stiffness
        base = float(np.median(k))
        truth.to_csv(os.path.join(args.out, f"{name}.csv"))
        save_map(
            os.path.join(args.out, f"{name}.png"),
            truth.grid,
            k,
            truth.roi,
            f"{name}: ground truth, {len(k)} posed probes",
            threshold=2 * base,
        )
        rows.append(
            (name, t_cold, t_cached, tets, len(k), truth.wall_time_s, base, float(k.max() / base))
        )
        print(f"  {name} done", flush=True)
    print()
    print(
        f"{'scenario':18s} {'build cold s':>12s} {'cached s':>9s} {'tets':>7s} "
        f"{'grid pts':>8s} {'truth s':>8s} {'ms/pt':>6s} {'baseline N/m':>12s} "
        f"{'peak/base':>9s}"
    )
    for name, tc, th, tets, n, tt, base, contrast in rows:
        print(
            f"{name:18s} {tc:12.1f} {th:9.1f} {tets:7d} {n:8d} {tt:8.1f} "
            f"{1e3 * tt / n:6.1f} {base:12.0f} {contrast:9.1f}"
        )
    print(f"\nwrote the ground truths (CSV, PNG) to {args.out}")


if __name__ == "__main__":
    main()
