"""Wall time per probe cycle, realtime factor, and the stiffness the dynamic probe reads.

Runs the controlled probing diagram (plant, sensors, hybrid force
controller, probe sequencer) on a few targets per scenario and reports, per
cycle: wall time, simulated time, realtime factor, and the line-fit
stiffness against static posed indentation (the ground truth's method, with
the reference 1 mm probe tessellation) at the same contact point. Then the
levers on one scenario: the time step, the probe's tessellation, and the
cycle's dwell times and speeds, each with the accuracy it costs.

    python -m analysis.bench_probe_cycle [--targets 5] [--levers-only]
"""

import argparse
import copy
from dataclasses import replace

import numpy as np

from diagrams.probing import MakeProbingDiagram, run_probes
from diagrams.static_probe import StaticProbe
from models.features import closest_surface
from models.scenarios import X_WC, LoadScenario, organ_mesh, scenario_names
from models.world import populate_world
from systems.estimation.domain import RegionOfInterest
from systems.estimation.stiffness import fit_probe_stiffness
from systems.procedure import ProbingConfig

TARGET_WALL_S = 1.5

# The first prototype's dwell times and speeds, for comparison.
SLOW = ProbingConfig(settle_s=0.04, hold_s=0.1, descent_speed_m_per_s=0.02, retreat_m=1e-3)


def targets_for(scenario, n, seed=0):
    rng = np.random.default_rng(seed)
    roi = RegionOfInterest(scenario.roi_xy_m)
    grid = roi.grid(n=30)
    return grid[rng.choice(len(grid), n, replace=False)]


def with_levers(scenario, time_step=None, hint=None):
    s = scenario
    if time_step is not None:
        pc = copy.copy(s.plant_config)
        pc.time_step = time_step
        s = replace(s, plant_config=pc)
    if hint is not None:
        s = replace(s, probe=replace(s.probe, resolution_hint_m=hint))
    return s


def measure(scenario, targets, config, reference, mesh):
    probing = MakeProbingDiagram(scenario, targets, config, organ_C=mesh)
    records, simulator = run_probes(probing, len(targets))
    wall = probing.extra["advance_s"]
    sim = simulator.get_context().get_time()
    mesh_W = mesh.copy().apply_transform(X_WC(scenario))
    errors = []
    for r in records:
        if r.status not in ("ok", "force_limit") or r.n_samples < 3:
            continue
        p, n = closest_surface(mesh_W, [r.contact_point])
        n = n[0]
        dynamic = fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal)
        static = reference.stiffness(p[0], n)
        errors.append(dynamic.slope_N_per_m / static - 1)
    errors = np.array(errors)
    statuses = {st: sum(r.status == st for r in records) for st in {r.status for r in records}}
    return {
        "wall_per_cycle": wall / len(targets),
        "setup": probing.extra["setup_s"],
        "sim_per_cycle": sim / len(targets),
        "rtf": sim / wall,
        "error_mean": float(np.mean(errors)) if errors.size else np.nan,
        "error_max": float(np.max(np.abs(errors))) if errors.size else np.nan,
        "statuses": statuses,
    }


def row(label, m):
    return (
        f"{label:34s} {m['wall_per_cycle']:7.2f} {m['sim_per_cycle']:7.2f} {m['rtf']:5.2f} "
        f"{100 * m['error_mean']:+8.1f} {100 * m['error_max']:7.1f} {m['setup']:6.2f}  "
        f"{m['statuses']}"
    )


HEADER = (
    f"{'':34s} {'wall s':>7s} {'sim s':>7s} {'RTF':>5s} {'k err %':>8s} {'|max| %':>7s}"
    f" {'setup':>6s}  statuses\n"
    + " " * 34
    + " (per cycle)     (dynamic vs static stiffness) (s, once)"
)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=5)
    parser.add_argument("--levers-only", action="store_true")
    args = parser.parse_args(argv)

    def reference(s, mesh):
        return StaticProbe(lambda plant: populate_world(plant, s, mesh), s.probe.radius_m)

    if not args.levers_only:
        print(
            "Per scenario, the scenario's settings (h = 2 ms, 1 mm probe tessellation), "
            "noise-free sensing:"
        )
        print(HEADER)
        for name in scenario_names():
            s = LoadScenario(name)
            s = replace(s, sensor=replace(s.sensor, force_noise_N=0.0, position_noise_m=0.0))
            mesh = organ_mesh(s)
            ref = reference(s, mesh)
            m = measure(s, targets_for(s, args.targets), ProbingConfig(), ref, mesh)
            print(row(name, m), flush=True)
    print("\nLevers, on silicone_artery, against static indentation with a 1 mm probe:")
    print(HEADER)
    base = LoadScenario("silicone_artery")
    mesh = organ_mesh(base)
    ref = reference(with_levers(base, hint=1e-3), mesh)
    targets = targets_for(base, args.targets)
    levers = [
        ("h 1 ms, hint 1 mm, slow dwell", {"time_step": 1e-3, "hint": 1e-3}, SLOW),
        ("h 1 ms, hint 1 mm", {"time_step": 1e-3, "hint": 1e-3}, ProbingConfig()),
        ("h 2 ms, hint 1 mm (scenario)", {"hint": 1e-3}, ProbingConfig()),
        ("h 2 ms, hint 1 mm, slow dwell", {"hint": 1e-3}, SLOW),
        # A 2 mm hint is 30 % faster but its facets read touches up to 0.06 mm
        # late, by direction, which a curved organ's registration cannot fit.
        ("h 1 ms, hint 2 mm", {"time_step": 1e-3, "hint": 2e-3}, ProbingConfig()),
        ("h 2 ms, hint 2 mm", {"hint": 2e-3}, ProbingConfig()),
    ]
    results = []
    for label, kw, config in levers:
        m = measure(with_levers(base, **kw), targets, config, ref, mesh)
        results.append((label, m))
        print(row(label, m), flush=True)
    best = min(results, key=lambda lm: lm[1]["wall_per_cycle"])
    verdict = "met" if best[1]["wall_per_cycle"] <= TARGET_WALL_S else "MISSED"
    print(
        f"\nfastest: {best[0]}: {best[1]['wall_per_cycle']:.2f} s per cycle against the "
        f"{TARGET_WALL_S} s target ({verdict}); a real robot takes about 10 s per probe"
    )


if __name__ == "__main__":
    main()
