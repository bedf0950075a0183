"""The two tetrahedralizers against each other: fTetWild (MPL-2.0, the default)
and TetGen (AGPL-3.0 core, opt-in), on the four scenarios and the shared liver.

Per scenario and mesher, with an empty mesh cache: the organ's meshing time
and tetrahedra; how far the collision surface (the tetrahedral mesh's
boundary) is from the organ mesh over the ROI, both ways (organ surface
points under the ROI to the boundary, and boundary vertices whose nearest
organ point is under the ROI to the organ); and the ground-truth stiffness
map (the paper's protocol posed on a grid over the ROI) of each mesher, with
their difference point by point. The criterion for the default: within 0.1
mm over the ROI, and the tissue tests pass.

    python -m analysis.bench_tetmesh [--scenarios NAME ...] [--spacing 0.004]
"""

import argparse
import dataclasses
import json
import os
import tempfile
import time

import numpy as np
import trimesh

from diagrams.ground_truth import scenario_ground_truth
from models.data import data_dir
from models.features import top_surface
from models.scenarios import X_WC, LoadScenario, load_scenario, organ_mesh, scenario_names
from models.tetmesh import MESHERS, tetrahedralize
from systems.estimation.constants import MM
from systems.estimation.domain import RegionOfInterest

SHARED_LIVER = os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "scenarios", "shared_liver.yaml"
)


def boundary(vertices, tets):
    """The boundary surface of a tetrahedral mesh: faces of one tetrahedron only."""
    faces = np.vstack(
        [tets[:, [0, 1, 2]], tets[:, [0, 1, 3]], tets[:, [0, 2, 3]], tets[:, [1, 2, 3]]]
    )
    _, inverse, counts = np.unique(
        np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    return trimesh.Trimesh(vertices, faces[counts[inverse.ravel()] == 1], process=False)


def roi_deviation(scenario, mesh_C, vertices, tets, spacing=1e-3):
    """(organ -> boundary max, boundary -> organ max), m, over the ROI."""
    X = X_WC(scenario)
    mesh_W = mesh_C.copy().apply_transform(X)
    surface_W = boundary(vertices, tets).apply_transform(X)
    roi = RegionOfInterest(scenario.roi_xy_m)
    points, _ = top_surface(mesh_W, roi.grid(spacing=spacing), "roi_xy_m")
    _, to_boundary, _ = trimesh.proximity.closest_point(surface_W, points)
    used = surface_W.vertices[np.unique(surface_W.faces)]
    near, to_organ, _ = trimesh.proximity.closest_point(mesh_W, used)
    lo, hi = roi.bounds
    top = mesh_W.bounds[1, 2]
    under = np.all((near[:, :2] >= lo) & (near[:, :2] <= hi), axis=1) & roi.contains(near[:, :2])
    under &= near[:, 2] > top - 0.03  # the probed top, not the bottom under it
    return float(to_boundary.max()), float(to_organ[under].max()) if under.any() else np.nan


def compare(label, scenario, spacing):
    mesh = organ_mesh(scenario)
    row = {"scenario": label}
    truths = {}
    for mesher in MESHERS:
        s = dataclasses.replace(scenario, organ=dataclasses.replace(scenario.organ, mesher=mesher))
        t0 = time.perf_counter()
        vertices, tets = tetrahedralize(mesh, s.organ.max_tet_volume_m3, mesher=mesher)
        t_mesh = time.perf_counter() - t0
        dev = roi_deviation(s, mesh, vertices, tets)
        truth = scenario_ground_truth(s, spacing=spacing, organ_C=mesh)
        truths[mesher] = truth.stiffness
        row[mesher] = {
            "mesh_s": t_mesh,
            "tetrahedra": int(len(tets)),
            "organ_to_boundary_mm": dev[0] / MM,
            "boundary_to_organ_mm": dev[1] / MM,
            "truth_median_N_per_m": float(np.nanmedian(truth.stiffness)),
        }
    ratio = truths["ftetwild"] / truths["tetgen"] - 1
    row["stiffness_ftetwild_vs_tetgen_pct"] = {
        "median": float(100 * np.nanmedian(ratio)),
        "median_abs": float(100 * np.nanmedian(np.abs(ratio))),
        "max_abs": float(100 * np.nanmax(np.abs(ratio))),
        "points": int(np.isfinite(ratio).sum()),
    }
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="*", default=scenario_names())
    parser.add_argument("--spacing", type=float, default=4e-3, help="ground-truth grid, m")
    parser.add_argument("--out", default="results/bench_tetmesh")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    # Mesh afresh: the cache would time the lookup, not the meshing.
    os.environ["PALPATION_CACHE"] = tempfile.mkdtemp(prefix="palpation-bench-tetmesh-")
    cases = [(name, LoadScenario(name)) for name in args.scenarios]
    if os.path.exists(os.path.join(data_dir(), "organs", "liver-smooth.obj")):
        cases.append(("shared_liver", load_scenario(SHARED_LIVER)))
    else:
        print("(the shared liver is absent: ../shared/data/organs/liver-smooth.obj)")
    rows = []
    print(
        "| scenario | mesher | mesh s | tetrahedra | organ->boundary mm | boundary->organ mm "
        "| truth median N/m |\n|---|---|---|---|---|---|---|"
    )
    for label, scenario in cases:
        row = compare(label, scenario, args.spacing)
        rows.append(row)
        for mesher in MESHERS:
            m = row[mesher]
            print(
                f"| {label} | {mesher} | {m['mesh_s']:.1f} | {m['tetrahedra']} "
                f"| {m['organ_to_boundary_mm']:.3f} | {m['boundary_to_organ_mm']:.3f} "
                f"| {m['truth_median_N_per_m']:.0f} |",
                flush=True,
            )
    print(
        "\n| scenario | points | stiffness ftetwild vs tetgen, % median / median abs / max abs |"
    )
    print("|---|---|---|")
    for row in rows:
        k = row["stiffness_ftetwild_vs_tetgen_pct"]
        print(
            f"| {row['scenario']} | {k['points']} | {k['median']:+.1f} / {k['median_abs']:.1f} "
            f"/ {k['max_abs']:.1f} |"
        )
    with open(os.path.join(args.out, "bench_tetmesh.json"), "w") as f:
        json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
