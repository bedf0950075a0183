"""The toolkit's speed in one command, each figure beside its reference, as a table and JSON.

- Probe cycle, per scenario: wall time and realtime factor of the dynamic
  fidelity (the controlled robot), wall time of the quasistatic one, at the
  same targets; the reference is the real robot's recorded time per probe
  (the shared silicone data's ``CompletionTime``, when the data are there).
- The estimator's per-probe latency at 119 probes (GP update, EI over a
  100 x 100 grid, one CMU step), beside scikit-learn's GP refitted each time.
- A whole 119-probe session of ``silicone_artery`` in each fidelity (build,
  ground truth, probing and estimation), beside the 3-minute target and the
  robot's 119 probes.
- Peak memory of this process.

    python -m analysis.benchmarks [--targets 5] [--no-sessions] [--json results/benchmarks.json]
"""

import argparse
import json
import os
import platform
import resource
import time

import numpy as np

from analysis.bench_estimator import make_probes, ours, reference
from analysis.bench_probe_cycle import targets_for
from diagrams.station import MakeProbingStation, RunPalpation
from models.scenarios import LoadScenario, organ_mesh, scenario_names

TARGET_CYCLE_S = 1.5
TARGET_SESSION_S = 180.0


def robot_cycle_s():
    """The real robot's median time per probe in the shared silicone data, or None."""
    from models.data import robot_data_path

    try:
        from systems.estimation.probing_data import load_probing_data

        path = robot_data_path("whole_region_model_v2")
        times = list(load_probing_data(path).completion_time_s.values())
    except (FileNotFoundError, OSError, ValueError):
        return None
    times = [t for t in times if np.isfinite(t) and t > 0]
    return float(np.median(times)) if times else None


def probe_cycles(n_targets):
    rows = []
    for name in scenario_names():
        scenario = LoadScenario(name)
        mesh = organ_mesh(scenario)
        targets = targets_for(scenario, n_targets)
        row = {"scenario": name}
        for fidelity in ("dynamic", "quasistatic"):
            station = MakeProbingStation(scenario, targets, fidelity, organ_C=mesh)
            _, _, simulator = RunPalpation(station, len(targets))
            wall = station.extra["advance_s"] / len(targets)
            row[f"{fidelity}_s"] = wall
            if fidelity == "dynamic":
                row["realtime_factor"] = simulator.get_context().get_time() / (wall * len(targets))
        rows.append(row)
        print(
            f"  {name:18s} dynamic {row['dynamic_s']:.2f} s (RTF {row['realtime_factor']:.2f}), "
            f"quasistatic {row['quasistatic_s']:.3f} s",
            flush=True,
        )
    return rows


def estimator_latency(n=119, repeats=10):
    from models.organs import phantom_organ
    from systems.estimation.surface import SurfaceModel
    from systems.estimation.synthetic import PAPER_X_CR, roi_over_apex

    surface = SurfaceModel(phantom_organ())
    roi = roi_over_apex(PAPER_X_CR)
    data = make_probes(surface, PAPER_X_CR, roi, n, np.random.default_rng(0))
    grid = roi.grid(n=100)
    t_ours = ours(surface, grid, *data, n, repeats)
    t_ref = reference(surface, grid, *data, n, 3)
    return {"probes": n, "ours_ms": 1e3 * t_ours, "sklearn_ms": 1e3 * t_ref}


def sessions(out):
    from diagrams.session import run_session

    rows = []
    for fidelity in ("dynamic", "quasistatic"):
        t0 = time.perf_counter()
        summary, _ = run_session(
            "silicone_artery",
            119,
            fidelity,
            "ei",
            0,
            os.path.join(out, fidelity),
            progress=False,
            overwrite=True,
        )
        t = summary["timings_s"]
        rows.append(
            {
                "fidelity": fidelity,
                "total_s": time.perf_counter() - t0,
                "per_probe_s": t["per_probe"],
                "estimator_median_ms": 1e3 * t["estimator_per_probe_median"],
                "estimator_max_s": t["estimator_per_probe_max"],
                "registration_rms_mm": summary["registration_rms_mm"],
                "iou": summary["map"]["iou"],
            }
        )
        print(f"  {fidelity}: {rows[-1]['total_s']:.0f} s in all", flush=True)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=int, default=5, help="probe-cycle targets per scenario")
    parser.add_argument("--no-sessions", action="store_true", help="skip the 119-probe sessions")
    parser.add_argument("--json", default="results/benchmarks.json")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    robot = robot_cycle_s()
    print("probe cycles:")
    cycles = probe_cycles(args.targets)
    print("estimator latency at 119 probes:")
    latency = estimator_latency()
    runs = [] if args.no_sessions else (print("119-probe sessions:") or sessions("results/bench"))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    ref = f"robot {robot:.1f} s" if robot else "robot: no data here"

    print(f"\nmachine: {platform.machine()}, {os.cpu_count()} cores; reference {ref} a probe")
    print("| measure | this toolkit | reference | ratio |")
    print("|---|---|---|---|")
    for r in cycles:
        for fidelity in ("dynamic", "quasistatic"):
            v = r[f"{fidelity}_s"]
            ratio = f"{robot / v:.0f}x faster than the robot" if robot else ""
            print(
                f"| probe cycle, {r['scenario']}, {fidelity} | {v:.3f} s"
                + (f" (RTF {r['realtime_factor']:.2f})" if fidelity == "dynamic" else "")
                + f" | target {TARGET_CYCLE_S} s; {ref} | {ratio} |"
            )
    print(
        f"| estimator per probe, 119 probes | {latency['ours_ms']:.2f} ms "
        f"| scikit-learn GP refit {latency['sklearn_ms']:.2f} ms "
        f"| {latency['sklearn_ms'] / latency['ours_ms']:.1f}x faster |"
    )
    for r in runs:
        robot_total = f"; robot {119 * robot:.0f} s" if robot else ""
        print(
            f"| 119-probe session, silicone_artery, {r['fidelity']} | {r['total_s']:.0f} s "
            f"({r['per_probe_s']:.2f} s a probe, estimator median "
            f"{r['estimator_median_ms']:.0f} ms, "
            f"max {r['estimator_max_s']:.1f} s) | target {TARGET_SESSION_S:.0f} s{robot_total} "
            f"| {TARGET_SESSION_S / r['total_s']:.2f} of the target's rate |"
        )
    print(f"| peak memory | {peak:.0f} MB | | |")
    result = {
        "machine": {"arch": platform.machine(), "cores": os.cpu_count()},
        "robot_cycle_s": robot,
        "probe_cycles": cycles,
        "estimator_latency": latency,
        "sessions": runs,
        "peak_memory_mb": peak,
        "wall_s": time.perf_counter() - t0,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, "w") as f:
        json.dump(result, f, indent=2)
    print(f"(saved {args.json}; {result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
