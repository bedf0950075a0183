"""The ``palpate`` command line."""

import argparse
import os
import sys
import time

import numpy as np

from diagrams.session import progress_bar as _progress
from diagrams.session import write_json as _write_json

# SI inside; the command line speaks the paper's mm and degrees.
from systems.estimation.constants import (
    DEFAULT_MAX_MISALIGNMENT_DEG,
    DEFAULT_MAX_MISALIGNMENT_M,
    DEFAULT_POSE_ESTIMATE,
    DEFORMATIONS,
    FIDELITIES,
    GP_MODELS,
    HARDWARE_LEVELS,
    MM,
    POSE_ESTIMATES,
    REGISTRATION_METHODS,
    SERVO_CLOCKS,
    STRATEGY_NAMES,
)

# The exit status of a registration the probes cannot vouch for (written, and
# flagged untrusted in its JSON), for a script to test; 2 is a usage error.
UNTRUSTED_EXIT = 3

# A sweep of more tasks than this runs only with --yes (a typed seed count of
# 100000 would start 200000 sessions).
LARGE_SWEEP_TASKS = 2000


def _int_at_least(minimum, what):
    """An argparse type: an integer of at least ``minimum`` (exit 2 naming it otherwise)."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer ({what})") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is below {minimum} ({what})")
        return value

    return parse


_SEED = _int_at_least(0, "a seed is a non-negative integer")


def _number(what, minimum=None, maximum=None, above=None):
    """An argparse type: a finite number within the bounds (exit 2 naming it otherwise)."""

    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number ({what})") from None
        if not np.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number ({what})")
        if above is not None and value <= above:
            raise argparse.ArgumentTypeError(f"{value:g} must be above {above:g} ({what})")
        if minimum is not None and value < minimum:
            raise argparse.ArgumentTypeError(f"{value:g} is below {minimum:g} ({what})")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"{value:g} is above {maximum:g} ({what})")
        return value

    return parse


# An initial guess further than this from the tool frame's origin is in the
# wrong units (the guess is in mm and degrees).
_MAX_GUESS_MM = 1000.0
_MAX_GUESS_DEG = 360.0


def _initial_guess_problem(values):
    """What is wrong with --initial-guess X Y Z TX TY TZ (None: nothing)."""
    v = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(v)):
        return f"--initial-guess {' '.join(map(str, values))}: every value must be finite"
    if np.linalg.norm(v[:3]) > _MAX_GUESS_MM:
        return (
            f"--initial-guess: the shift {np.linalg.norm(v[:3]):.4g} mm is more than "
            f"{_MAX_GUESS_MM:g} mm: the guess is in mm (x y z) and degrees"
        )
    if np.max(np.abs(v[3:])) > _MAX_GUESS_DEG:
        return (
            f"--initial-guess: an angle of {np.max(np.abs(v[3:])):.4g} degrees is more than "
            f"{_MAX_GUESS_DEG:g}: the angles are in degrees"
        )
    return None


def _register_result_json(result, mesh_path, probes_path):
    from systems.estimation.pose import pose_parameters_mm_deg

    params = pose_parameters_mm_deg(result.transform)
    set_rms = result.set_rms()
    return {
        "mesh": os.fspath(mesh_path) if mesh_path else None,
        "probes": os.fspath(probes_path) if probes_path else None,
        "transform_X_CR": result.transform.tolist(),
        "parameters": dict(
            zip(
                ["x_mm", "y_mm", "z_mm", "theta_x_deg", "theta_y_deg", "theta_z_deg"],
                [float(v) for v in params],
                strict=True,
            )
        ),
        "convention": "X_CR maps tool-frame points into the CAD frame; "
        "R = Rz(theta_z) Ry(theta_y) Rx(theta_x)",
        "residual_rms_mm": result.rms / MM,
        "iterations": result.iterations,
        "converged": result.converged,
        "condition_number": result.condition_number,
        "seed_index": result.seed_index,
        "probes_used": int(sum(len(s.probe_ids) for s in result.sets)),
        "sets": [
            {
                "probe_ids": s.probe_ids,
                "stiffness_N_per_m": s.stiffness,
                "residual_rms_mm": float(r / MM),
            }
            for s, r in zip(result.sets, set_rms, strict=True)
        ],
        "rejected": [{"probe_id": i, "reason": why} for i, why in result.rejected],
        "method": result.method,
        "uncertainty": None if result.uncertainty is None else result.uncertainty.summary(),
    }


def _uncertainty_line(u):
    std = u.std_translation_m / MM
    rot = u.std_rotation_deg
    floor = f"predicted floor {u.floor_rms_m / MM:.3f} mm"
    if u.cad_floor_rms_m or u.ambiguity_rms_m:
        floor = (
            f"predicted floor {u.total_floor_rms_m / MM:.3f} mm (noise {u.floor_rms_m / MM:.3f}, "
            f"CAD error {u.cad_floor_rms_m / MM:.3f}, other minima {u.ambiguity_rms_m / MM:.3f})"
        )
    weights = [] if u.minima_weights is None else list(u.minima_weights)
    if len(weights) > 1:
        which = "the mean" if u.estimate == "mean" else "the best-fitting"
        shown = " ".join(f"{w:.2f}" for w in weights[:4]) + (" ..." if len(weights) > 4 else "")
        floor = f"{which} of {len(weights)} minima (weights {shown}), {floor}"
    line = (
        f"{floor} (1 sigma: xyz {std[0]:.2f} {std[1]:.2f} "
        f"{std[2]:.2f} mm, rotation {rot[0]:.2f} {rot[1]:.2f} {rot[2]:.2f} deg), "
        f"RMS below {u.rms_bound_m / MM:.3f} mm with {u.confidence:.0%} probability"
    )
    if u.trusted:
        return line + ", trusted"
    return line + ", NOT TRUSTED: " + "; ".join(u.reasons)


def _mesh_units_problem(surface, records, units):
    """What is wrong with the mesh's size against the probes' (None: nothing).

    The probed points span millimetres to centimetres of the organ; a mesh
    a hundred times larger or smaller than that is in other units.
    """
    points = [r.positions for r in records if r.n_samples]
    if not points:
        return None
    P = np.vstack(points)
    probed = float(np.max(np.ptp(P, axis=0)))
    size = float(np.max(surface.mesh.extents))
    if probed <= 0 or size <= 0:
        return None
    ratio = size / probed
    other = "mm" if units == "m" else "m"
    if ratio > 300 or ratio < 1 / 300:
        return (
            f"the mesh spans {size:.4g} m and the probes {probed:.4g} m ({ratio:.3g} times): "
            f"is the mesh in {other}? Pass --mesh-units {other}"
        )
    return None


def cmd_register(args):
    from systems.estimation.point_to_plane import CadError
    from systems.estimation.pose import pose_from_parameters
    from systems.estimation.probe_log import read_probe_log
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel

    if args.initial_guess is not None:
        problem = _initial_guess_problem(args.initial_guess)
        if problem:
            print(f"palpate register: error: {problem}", file=sys.stderr)
            return 2
    scale = {"m": 1.0, "mm": MM}[args.mesh_units]
    surface = SurfaceModel.load(args.mesh, scale=scale)
    records = read_probe_log(args.probes)
    problem = _mesh_units_problem(surface, records, args.mesh_units)
    if problem:
        print(f"palpate register: error: {args.mesh}: {problem}", file=sys.stderr)
        return 2
    guess = None
    if args.initial_guess is not None:
        g = np.asarray(args.initial_guess, dtype=float)
        guess = pose_from_parameters(np.concatenate([g[:3] * MM, np.radians(g[3:])]))
    t0 = time.perf_counter()
    noise = None if args.touch_noise_mm is None else args.touch_noise_mm * MM
    max_deg = args.max_misalignment_deg if args.max_misalignment_deg > 0 else None
    max_m = args.max_misalignment_mm * MM if args.max_misalignment_mm > 0 else None
    result = register(
        surface,
        records,
        method=args.method,
        initial_guess=guess,
        deformation=args.deformation,
        noise_m=noise,
        max_misalignment_deg=max_deg,
        max_misalignment_m=max_m,
        cad_error=CadError(args.cad_error_mm * MM) if args.cad_error_mm else None,
        estimate=args.estimate,
    )
    out = _register_result_json(result, args.mesh, args.probes)
    out["wall_time_s"] = time.perf_counter() - t0
    _write_json(args.out, out)
    p = out["parameters"]
    print(
        f"registered {out['probes_used']} probes ({len(result.rejected)} left out) "
        f"in {out['wall_time_s']:.2f} s: "
        f"x {p['x_mm']:.2f} y {p['y_mm']:.2f} z {p['z_mm']:.2f} mm, "
        f"theta {p['theta_x_deg']:.2f} {p['theta_y_deg']:.2f} {p['theta_z_deg']:.2f} deg, "
        f"residual RMS {out['residual_rms_mm']:.3f} mm, "
        f"condition number {result.condition_number:.1f}; " + _uncertainty_line(result.uncertainty)
    )
    print(f"wrote {args.out}")
    u = result.uncertainty
    if u is not None and not u.trusted:
        print(
            f"palpate register: warning: the probes cannot vouch for this pose "
            f"({'; '.join(u.reasons)}): exit status {UNTRUSTED_EXIT}",
            file=sys.stderr,
        )
        return UNTRUSTED_EXIT
    return 0


def cmd_demo(args):
    """BO-guided probing and CMU registration on the generated phantom, no Drake.

    The station's own loop (``PalpationLoop``) chooses the probes and
    learns from them; each probe is answered by a linear local-deformation
    model of the phantom (``systems.estimation.synthetic``).
    """
    from models.organs import phantom_organ
    from systems.estimation.loop import EstimatorConfig, PalpationLoop
    from systems.estimation.metrics import map_metrics, registration_rms
    from systems.estimation.pose import pose_parameters_mm_deg
    from systems.estimation.probe_log import ProbeLogWriter
    from systems.estimation.registration import RegistrationError
    from systems.estimation.surface import SurfaceModel
    from systems.estimation.synthetic import (
        PAPER_NOISE,
        PAPER_X_CR,
        artery_stiffness,
        probe_where_aimed,
        roi_over_apex,
        surface_below,
    )

    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    mesh = phantom_organ()
    mesh_path = os.path.join(args.out, "phantom.obj")
    mesh.export(mesh_path)
    surface = SurfaceModel(mesh)
    # The paper's Examples 1-3 pose of the tool frame in the CAD frame.
    X_CR = PAPER_X_CR
    roi = roi_over_apex(X_CR)
    noise = PAPER_NOISE if args.noise == "paper" else {}
    # The synthetic probe touches straight below its target: aim there.
    loop = PalpationLoop(
        roi, surface=surface, config=EstimatorConfig(strategy=args.strategy), seed=args.seed
    )
    log_path = os.path.join(args.out, "probes.csv")
    if os.path.exists(log_path):
        os.remove(log_path)
    t0 = time.perf_counter()
    with ProbeLogWriter(log_path) as log:
        probe_where_aimed(
            loop, surface, X_CR, args.probes, artery_stiffness, rng, noise, on_record=log.write
        )
    t_probe = time.perf_counter() - t0
    result, error = loop.final_registration()
    if result is None:
        raise RegistrationError(
            error
            or f"{args.probes} probes: the registration starts at the "
            f"{loop.config.register_from}th usable probe; raise --probes"
        )
    out = _register_result_json(result, mesh_path, log_path)
    points = np.vstack([r.positions for r in loop.records if r.n_samples])
    rms = registration_rms(result.transform, X_CR, points)
    # Ground truth in the tool frame: the field at the surface below each cell.
    grid = loop.planner.candidates
    hits, _, hit = surface_below(surface, X_CR, grid)
    truth = artery_stiffness(hits[hit])
    estimate, _ = loop.stiffness_map()
    metrics = map_metrics(estimate[hit], truth)
    out.update(
        {
            "true_parameters": dict(
                zip(
                    out["parameters"],
                    [float(v) for v in pose_parameters_mm_deg(X_CR)],
                    strict=True,
                )
            ),
            "registration_rms_mm": rms / MM,
            "map": {
                "rmse_N_per_m": metrics.rmse,
                "stiff_threshold_N_per_m": metrics.threshold,
                "iou": metrics.iou,
                "f1": metrics.f1,
                "recall": metrics.recall,
            },
            "strategy": args.strategy,
            "seed": args.seed,
            "noise": args.noise,
            "probing_and_gp_wall_time_s": t_probe,
        }
    )
    summary = os.path.join(args.out, "summary.json")
    _write_json(summary, out)
    print(
        f"{args.probes} probes ({args.strategy}, noise {args.noise}) on the generated "
        f"phantom: registration RMS {rms / MM:.3f} mm against the true pose "
        f"(residual {result.rms / MM:.3f} mm, condition number "
        f"{result.condition_number:.1f}); stiffness map RMSE {metrics.rmse:.0f} N/m, "
        f"stiff-region IoU {metrics.iou:.2f}, F1 {metrics.f1:.2f}"
    )
    print(f"results in {args.out}: probes.csv (probe log), phantom.obj, summary.json")
    return 0


def cmd_convert(args):
    """A ProbingData MAT file to a probe log, with the account of every slot."""
    from systems.estimation.probe_log import write_probe_log
    from systems.estimation.probing_data import load_probing_data

    dataset = load_probing_data(args.input)
    print(dataset.report(every_probe=not args.quiet))
    write_probe_log(args.output, dataset.records)  # whole, or not there
    print(f"wrote {len(dataset.records)} probes ({len(dataset.usable)} usable) to {args.output}")
    return 0


def cmd_replay(args):
    """BO-guided probing replayed on recorded data (see systems.estimation.replay)."""
    from systems.estimation.probing_data import load_dataset
    from systems.estimation.replay import ground_truth, replay

    t0 = time.perf_counter()
    dataset = load_dataset(args.data)
    truth = ground_truth(dataset, grid_n=args.grid_n)
    t_load = time.perf_counter() - t0
    os.makedirs(args.out, exist_ok=True)
    log_path = os.path.join(args.out, "probes.csv")
    if os.path.exists(log_path):
        os.remove(log_path)
    total = args.initial + args.probes
    bar = _progress(total, f"replay {args.strategy}")

    def progress(step):
        bar.update(1)
        bar.set_postfix_str(f"RMSE {step['rmse']:.0f} N/m IoU {step['iou']:.2f}", refresh=False)

    try:
        result = replay(
            dataset,
            strategy=args.strategy,
            n_initial=args.initial,
            n_probes=args.probes,
            seed=args.seed,
            grid_n=args.grid_n,
            truth=truth,
            log_path=log_path,
            progress=progress,
            gp_hyperparameters=args.gp,
        )
    finally:
        bar.close()
    summary = _replay_summary(args, dataset, result, t_load)
    _write_json(os.path.join(args.out, "summary.json"), summary)
    np.savetxt(
        os.path.join(args.out, "ground_truth.csv"),
        np.column_stack([truth.grid, truth.values]),
        delimiter=",",
        header="x_m,y_m,stiffness_N_per_m",
        comments="",
    )
    figures = [] if args.no_figures else _replay_figures(args.out, result)
    final = result.steps[-1]
    if truth.stiff_mask().any():
        region = (
            f"stiff-region IoU {final['iou']:.2f}, F1 {final['f1']:.2f} (threshold "
            f"{truth.threshold:.0f} N/m)"
        )
    else:
        region = (
            f"no stiff region: the threshold {truth.threshold:.0f} N/m (twice the median) "
            f"is above the whole field (max {truth.values.max():.0f} N/m), so IoU and F1 "
            "are not defined"
        )
    print(
        f"{dataset.name}: {args.strategy} seed {args.seed}, {args.initial} + {args.probes} "
        f"probes of {len(dataset.usable)} usable: map RMSE {final['rmse']:.0f} N/m, "
        f"{region}; snapping distance median "
        f"{summary['snap_mm']['median']:.2f} mm, max {summary['snap_mm']['max']:.2f} mm; "
        f"{result.wall_time_s:.2f} s"
    )
    print(
        f"results in {args.out}: probes.csv, summary.json, ground_truth.csv"
        + "".join(f", {os.path.basename(f)}" for f in figures)
    )
    return 0


def _replay_summary(args, dataset, result, t_load):
    truth = result.truth
    snaps = np.array([s["snap_m"] for s in result.steps]) / MM
    plan = np.array([s["plan_s"] for s in result.steps])
    checkpoints = {}
    for n in (0, 20, 40, 60, 100, args.probes):
        if n <= args.probes:
            checkpoints[str(n)] = {
                k: result.at(n, k) for k in ("rmse", "iou", "f1", "precision", "recall")
            }
    return {
        "dataset": dataset.name,
        "source": dataset.source,
        "strategy": result.strategy,
        "gp": result.gp,
        "seed": args.seed,
        "initial": args.initial,
        "probes": args.probes,
        "usable_probes": len(dataset.usable),
        "replay_rule": "each proposal is answered by the nearest usable recorded probe "
        "not yet used (x-y distance to its contact point); the strategy chooses among "
        "the candidates whose nearest recorded probe is unused",
        "roi_vertices_mm": (truth.roi.vertices / MM).round(3).tolist(),
        "grid_points": len(truth.grid),
        "ground_truth": {
            "rule": "linear (Delaunay) interpolation of all usable probes' stiffness",
            "probes": truth.n_probes,
            "median_N_per_m": float(np.median(truth.values)),
            "max_N_per_m": float(np.max(truth.values)),
            "stiff_threshold_N_per_m": truth.threshold,
            "stiff_region": bool(truth.stiff_mask().any()),
            "stiff_fraction": float(np.mean(truth.stiff_mask())),
        },
        "metrics_after_strategy_probes": checkpoints,
        "recall_auc": result.recall_auc(),
        "snap_mm": {
            "median": float(np.median(snaps)),
            "max": float(snaps.max()),
            "mean": float(snaps.mean()),
        },
        "timings_s": {
            "load_and_ground_truth": t_load,
            "replay": result.wall_time_s,
            "plan_per_probe_mean": float(plan.mean()),
            "plan_per_probe_max": float(plan.max()),
        },
        "steps": result.steps,
    }


def _replay_figures(out, result):
    from diagrams.figures import save_map

    truth = result.truth
    vmin, vmax = float(np.min(truth.values)), float(np.max(truth.values))
    contacts = np.array([s["contact_xy_m"] for s in result.steps])
    title = f"{result.dataset}: {result.strategy}, seed {result.seed}"
    n = len(result.steps)
    return [
        save_map(
            os.path.join(out, "ground_truth.png"),
            truth.grid,
            truth.values,
            truth.roi,
            f"{result.dataset}: ground truth ({truth.n_probes} probes)",
            vmin,
            vmax,
            truth.threshold,
        ),
        save_map(
            os.path.join(out, "estimate.png"),
            truth.grid,
            result.estimate,
            truth.roi,
            f"{title}: GP estimate after {n} probes",
            vmin,
            vmax,
            truth.threshold,
        ),
        save_map(
            os.path.join(out, "probing_order.png"),
            truth.grid,
            result.estimate,
            truth.roi,
            f"{title}: probing order",
            vmin,
            vmax,
            truth.threshold,
            points=contacts,
            order=True,
        ),
    ]


def cmd_scenarios(args):
    """List the scenarios of the package, or of a scenario file."""
    from models.scenarios import (
        SCENARIOS_FILE,
        load_scenario,
        scenario_specs,
        split_scenario_spec,
    )

    filename = args.file or SCENARIOS_FILE
    # FILE.yaml:NAME, the form palpate run takes: that one scenario (its
    # reader names a wrong NAME). A bare name is left to the file reader.
    path, only = split_scenario_spec(filename)
    if only is not None and only != filename:
        filename, specs = path, [(only, args.file)]
    else:
        specs = scenario_specs(filename)
    for name, spec in specs:
        print(f"{name:18s} {load_scenario(spec).description}")
    print(f"(from {filename})")
    return 0


def _warn_below_design(spec, probes):
    """Say so when a budget is below the scenario's initial design (a bad
    scenario is left for the run to name)."""
    from models.errors import ScenarioError
    from models.scenarios import load_scenario

    try:
        design = load_scenario(spec).n_initial
    except (ScenarioError, OSError):
        return
    if probes < design:
        print(
            f"palpate run: warning: {probes} probes are fewer than the scenario's "
            f"{design}-probe initial design: no probe of the strategy will run, and the map "
            "and the registration rest on part of the design",
            file=sys.stderr,
        )


def cmd_robot_sim(args):
    """Serve a scenario's simulated robot on its LCM bus (``diagrams.robot_sim``)."""
    from diagrams.robot_sim import main_robot_sim

    return main_robot_sim(args)


def cmd_run(args):
    """Simulate the palpation station on a scenario (a name or a file)."""
    from diagrams.session import resume_session, run_session

    if args.resume is not None:
        return _cmd_resume(args, resume_session)
    robot_flags = [
        flag
        for flag, value in (
            ("--lcm-url", args.lcm_url),
            ("--level", args.level),
            ("--clock", args.clock),
        )
        if value is not None
    ]
    if robot_flags and not args.hardware:
        print(
            f"palpate run: error: {', '.join(robot_flags)} only go with --hardware (probing "
            "through a robot): add --hardware, or leave them out to simulate",
            file=sys.stderr,
        )
        return 2
    if args.probes is not None:
        _warn_below_design(args.scenario, args.probes)
    return _run_and_print(
        args,
        lambda: run_session(
            args.scenario,
            probes=args.probes,
            fidelity="hardware" if args.hardware else args.fidelity,
            strategy=args.strategy,
            seed=args.seed,
            out=args.out,
            meshcat_html=args.meshcat_html,
            deformation=args.deformation,
            registration=args.registration,
            gp_hyperparameters=args.gp,
            meshcat_host=args.meshcat_host,
            overwrite=args.overwrite,
            lcm_url=args.lcm_url,
            hardware_level=args.level,
            hardware_clock=args.clock,
        ),
    )


def _run_and_print(args, session):
    """Run ``session()`` (a new or a resumed one) and print its summary line;
    the exit status (2, naming the problem, for a session's ValueError)."""
    from systems.lcm_messages import RobotLinkError

    try:
        summary, outputs = session()
    except (ValueError, RobotLinkError) as err:
        print(f"palpate run: error: {err}", file=sys.stderr)
        return 2
    if summary["resumed"] is not None:
        args.scenario, args.fidelity, args.seed, args.out = (
            summary["scenario"],
            summary["fidelity"],
            summary["seed"],
            args.resume,
        )
        print(f"resumed after probe {summary['resumed']['after_probes']} of {summary['probes']}")
    _print_run(args, summary, outputs)
    return 0


def _add_gp(parser, default):
    parser.add_argument(
        "--gp",
        default=None,
        choices=list(GP_MODELS),
        help="the GP: the paper's fixed hyperparameters on the stiffness (fixed), maximum "
        "likelihood refitted every 10 observations (ml), or either on log stiffness (log, "
        f"log_ml); default: {default}",
    )


# palpate run's settings that a resumed session takes from its session.json.
_SESSION_FLAGS = (
    "scenario",
    "--strategy",
    "--seed",
    "--fidelity",
    "--out",
    "--deformation",
    "--registration",
    "--gp",
    "--hardware",
    "--lcm-url",
    "--level",
    "--clock",
    "--overwrite",
)


def _cmd_resume(args, resume_session):
    def dest(flag):
        return flag.lstrip("-").replace("-", "_")

    given = [
        flag
        for flag in _SESSION_FLAGS
        if getattr(args, dest(flag)) != args.run_parser.get_default(dest(flag))
    ]
    if given:
        print(
            f"palpate run: error: --resume takes the session's settings from "
            f"{args.resume}/session.json; leave out {', '.join(given)} (only --probes, "
            "--meshcat-html and --meshcat-host go with --resume)",
            file=sys.stderr,
        )
        return 2
    return _run_and_print(
        args,
        lambda: resume_session(
            args.resume,
            probes=args.probes,
            meshcat_html=args.meshcat_html,
            meshcat_host=args.meshcat_host,
        ),
    )


def _fidelity_label(summary):
    """The run's fidelity as its line says it: a hardware session's level too."""
    hardware = summary.get("hardware")
    if hardware is None:
        return summary["fidelity"]
    return f"hardware, {hardware['level']} level"


def _print_run(args, summary, outputs):
    rms = summary["registration_rms_mm"]
    m = summary["map"]
    t = summary["timings_s"]
    print(
        f"{args.scenario} ({_fidelity_label(summary)}): {summary['probes']} probes "
        f"({summary['strategy']}, "
        f"seed {args.seed}) in {t['simulate']:.1f} s ({t['per_probe']:.2f} s a probe): "
        "registration RMS "
        + (f"{rms:.3f} mm" if rms is not None else "n/a")
        + f"; map RMSE {m['rmse_N_per_m']:.0f} N/m, stiff-region IoU {m['iou']:.2f}, "
        f"F1 {m['f1']:.2f}; peak memory {summary['peak_memory_mb']:.0f} MB"
    )
    print(f"results in {args.out}: " + ", ".join(outputs))


def cmd_sweep(args):
    """Run a sweep file's tasks on Dask, appending each result as it comes."""
    from diagrams.sweep import load_sweep, run_sweep
    from models.errors import ScenarioError
    from models.scenarios import load_scenario

    sweep = load_sweep(args.sweep)
    if args.workers is not None and args.workers < 0:
        print("palpate sweep: error: --workers must be 0 (no Dask) or more", file=sys.stderr)
        return 2
    for spec in sweep.scenarios:
        try:
            load_scenario(spec)
        except ScenarioError as err:
            print(
                f"palpate sweep: warning: {err}: its tasks will fail and be recorded",
                file=sys.stderr,
            )
    tasks = sweep.tasks()
    n_tasks = len(tasks)
    if n_tasks > LARGE_SWEEP_TASKS and not args.yes:
        print(
            f"palpate sweep: error: {args.sweep} expands to {n_tasks} tasks (more than "
            f"{LARGE_SWEEP_TASKS}): check its seeds and lists, and pass --yes to run them",
            file=sys.stderr,
        )
        return 2
    out = args.out or os.path.join("results", "sweeps", sweep.name)
    outcome = run_sweep(
        sweep,
        out,
        scheduler=args.scheduler,
        workers=args.workers,
        retry_failed=args.retry_failed,
    )
    print(
        f"{sweep.name}: {outcome.tasks} tasks, {outcome.ran} run now on {outcome.scheduler} "
        f"and {outcome.skipped} already done, {outcome.failed} failed, in "
        f"{outcome.wall_s:.1f} s; results in {outcome.results}"
    )
    from diagrams.sweep import report as sweep_report

    # The table and curves, as `python -m diagrams.sweep.report` makes them
    # from the results file (also for a sweep run elsewhere).
    status = sweep_report.main([outcome.results])
    from diagrams.sweep import read_results

    ids = {t.task_id for t in tasks}
    failed = [
        r for r in read_results(outcome.results) if r["task_id"] in ids and r["status"] != "ok"
    ]
    if failed:
        print(f"palpate sweep: {len(failed)} of {n_tasks} tasks failed:", file=sys.stderr)
        for r in failed[:20]:
            print(f"  {r['task_id']}: {r['error']}", file=sys.stderr)
        if len(failed) > 20:
            print(f"  ... and {len(failed) - 20} more in {outcome.results}", file=sys.stderr)
        print("  fix what they say, then rerun with --retry-failed", file=sys.stderr)
        return 1
    return status


def _add_seed_and_overwrite(parser):
    """--seed and --overwrite, as demo, run and replay share them."""
    parser.add_argument("--seed", type=_SEED, default=0)
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the probe log an earlier run left in --out (kept otherwise)",
    )


def make_parser():
    parser = argparse.ArgumentParser(
        prog="palpate",
        description="Autonomous robotic palpation: BO-guided probing, stiffness "
        "mapping and CAD registration.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    reg = sub.add_parser(
        "register", help="registration of a probe log to a CAD mesh, with its uncertainty"
    )
    reg.add_argument("--mesh", required=True, help="organ surface mesh (OBJ/STL/PLY)")
    reg.add_argument(
        "--mesh-units",
        choices=["m", "mm"],
        default="m",
        help="length unit of the mesh file (default m)",
    )
    reg.add_argument("--probes", required=True, help="probe log CSV (see README)")
    reg.add_argument("--out", required=True, help="result JSON to write")
    reg.add_argument(
        "--overwrite", action="store_true", help="replace an existing result JSON at --out"
    )
    reg.add_argument(
        "--initial-guess",
        nargs=6,
        type=float,
        metavar="V",
        help="x y z (mm) theta_x theta_y theta_z (deg); default identity",
    )
    reg.add_argument(
        "--method",
        choices=REGISTRATION_METHODS,
        default="robust",
        help="robust (default): each probe's zero-force touch, gated and registered "
        "point-to-plane with a robust multi-start; cmu: the paper's Complementary Model Update",
    )
    reg.add_argument(
        "--estimate",
        choices=POSE_ESTIMATES,
        default=DEFAULT_POSE_ESTIMATE,
        help="robust method, when several minima fit about as well: mean, their posterior "
        "mean (the least expected error); mode, the best-fitting one (default %(default)s)",
    )
    reg.add_argument(
        "--touch-noise-mm",
        type=_number("the touches' noise, mm", above=0.0),
        help="the touches' noise along the normal, mm, for the pose's uncertainty "
        "(default: estimated from the residuals)",
    )
    reg.add_argument(
        "--cad-error-mm",
        type=_number("the CAD model's RMS error, mm", minimum=0.0),
        default=0.0,
        help="the CAD model's RMS error along its normals, mm, as you know it (e.g. from "
        "the segmentation's validation): its part of the pose's uncertainty is reported "
        "and counted in the trust flag (default 0: taken as exact)",
    )
    reg.add_argument(
        "--max-misalignment-deg",
        type=_number("a rotation bound in degrees, 0 for none", minimum=0.0, maximum=180.0),
        default=DEFAULT_MAX_MISALIGNMENT_DEG,
        help="robust method: answer only with a pose within this rotation of the initial "
        "guess (default %(default)g; 0: no bound)",
    )
    reg.add_argument(
        "--max-misalignment-mm",
        type=_number("a shift bound in mm, 0 for none", minimum=0.0),
        default=DEFAULT_MAX_MISALIGNMENT_M * 1e3,
        help="... and within this shift of the probes' centroid, mm (default %(default)g; "
        "0: no bound)",
    )
    reg.add_argument(
        "--deformation",
        choices=DEFORMATIONS,
        default="affine",
        help="depth of each sample from its set's line fit F = c d + b: (F - b) / c "
        "(affine, default) or the paper's F / c (linear)",
    )
    reg.set_defaults(func=cmd_register)

    demo = sub.add_parser(
        "demo",
        help="BO-guided probing and registration on the generated phantom "
        "(the estimation core alone, no Drake)",
    )
    demo.add_argument("--out", default="results/demo", help="output folder")
    demo.add_argument(
        "--probes",
        type=_int_at_least(1, "the probe budget"),
        default=119,
        help="probe budget (default 119)",
    )
    demo.add_argument(
        "--strategy",
        default="lse",
        choices=sorted(STRATEGY_NAMES),
        help="default lse (level-set estimation; ei is the paper's)",
    )
    _add_seed_and_overwrite(demo)
    demo.add_argument(
        "--noise",
        choices=["paper", "none"],
        default="paper",
        help="the paper's Example 2 noise (0.3 mm, 0.1 N) or none",
    )
    demo.set_defaults(func=cmd_demo)

    conv = sub.add_parser(
        "convert",
        help="a recorded ProbingData MAT file to a probe log, with an account of every probe",
    )
    conv.add_argument("input", help="ProbingData .mat file (mm, N)")
    conv.add_argument("output", help="probe log CSV to write (SI units)")
    conv.add_argument("--quiet", action="store_true", help="print the totals only")
    conv.add_argument(
        "--overwrite", action="store_true", help="replace an existing file at OUTPUT"
    )
    conv.set_defaults(func=cmd_convert)

    rep = sub.add_parser(
        "replay",
        help="BO-guided probing replayed on recorded data (a .mat file or a probe log)",
    )
    rep.add_argument("data", help="ProbingData .mat file or probe-log CSV")
    rep.add_argument(
        "--strategy",
        default="lse",
        choices=sorted(STRATEGY_NAMES),
        help="default lse (level-set estimation; ei is the paper's)",
    )
    rep.add_argument(
        "--initial",
        type=_int_at_least(3, "the initial design needs the ROI's vertices, at least 3"),
        default=19,
        help="initial-design probes: the ROI's vertices, then interior points",
    )
    rep.add_argument(
        "--probes",
        type=_int_at_least(0, "probes chosen by the strategy"),
        default=100,
        help="probes chosen by the strategy after the initial design",
    )
    _add_seed_and_overwrite(rep)
    _add_gp(
        rep,
        "the paper's fixed hyperparameters, on log stiffness for lse and on the "
        "stiffness for every other strategy",
    )
    rep.add_argument(
        "--grid-n",
        type=_int_at_least(2, "grid points per side of the ROI's box"),
        default=100,
        help="candidate and ground-truth grid points per side of the ROI's box",
    )
    rep.add_argument("--out", default="results/replay", help="output folder")
    rep.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rep.set_defaults(func=cmd_replay)

    scn = sub.add_parser(
        "scenarios", help="list the package's simulated scenarios, or those of a file"
    )
    scn.add_argument(
        "file", nargs="?", help="a scenario file (YAML) to list instead of the package's"
    )
    scn.set_defaults(func=cmd_scenarios)

    run = sub.add_parser("run", help="simulate the palpation station on a scenario")
    run.add_argument(
        "scenario",
        nargs="?",
        help="a scenario name (see palpate scenarios), a scenario file FILE.yaml "
        "(one scenario), or FILE.yaml:NAME",
    )
    run.add_argument(
        "--resume",
        metavar="DIR",
        help="continue the killed session in DIR from its probe log (its settings are "
        "read from DIR/session.json; --probes may raise its budget)",
    )
    run.add_argument(
        "--probes",
        type=_int_at_least(1, "the probe budget"),
        default=None,
        help="probe budget (default: the scenario's, 19 + 100 or 19 + 60)",
    )
    run.add_argument(
        "--strategy",
        choices=STRATEGY_NAMES,
        help="default: the scenario's estimator.strategy (the package's: lse, level-set "
        "estimation; ei is the paper's)",
    )
    _add_seed_and_overwrite(run)
    run.add_argument(
        "--fidelity",
        choices=FIDELITIES,
        default="dynamic",
        help="dynamic: the controlled robot simulated (the reference); quasistatic: "
        "each probe answered by posed contact queries (fast sweeps)",
    )
    run.add_argument(
        "--hardware",
        action="store_true",
        help="probe through a robot on the scenario's LCM bus (its hardware.lcm) at "
        "its hardware.level: a real robot's bridge, or palpate robot-sim (README: The "
        "hardware interface)",
    )
    run.add_argument(
        "--lcm-url",
        metavar="URL",
        help="with --hardware: the robot's LCM bus instead of the scenario's",
    )
    run.add_argument(
        "--level",
        choices=HARDWARE_LEVELS,
        help="with --hardware: the interface level instead of the scenario's "
        "(hardware.level): probe, the robot carries out each probe; servo, the station's "
        "sequencer and force controller drive it by Cartesian setpoints",
    )
    run.add_argument(
        "--clock",
        choices=SERVO_CLOCKS,
        help="with --hardware at the servo level: wall (a real robot streaming in wall "
        "time) or lockstep (palpate robot-sim --level servo: each setpoint answered by one "
        "step); default: the scenario's hardware.clock, wall",
    )
    run.add_argument("--out", default="results/run", help="output folder")
    run.add_argument(
        "--deformation",
        choices=DEFORMATIONS,
        help="the CMU's depth model (see palpate register; default: the scenario's, affine)",
    )
    _add_gp(
        run,
        "the scenario's estimator (the package's: fixed hyperparameters, on log "
        "stiffness for lse and on the stiffness for every other strategy)",
    )
    run.add_argument(
        "--registration",
        choices=REGISTRATION_METHODS,
        help="robust (point-to-plane on the touches, gated, with the pose's uncertainty) "
        "or the paper's cmu (default: the scenario's, robust)",
    )
    run.add_argument(
        "--meshcat-html",
        metavar="FILE",
        help="write a self-contained meshcat recording of the session to FILE",
    )
    run.add_argument(
        "--meshcat-host",
        default="127.0.0.1",
        metavar="HOST",
        help="the interface Meshcat listens on while it records (default 127.0.0.1, "
        "this machine only; '*' for every interface)",
    )
    # The parser goes with the arguments: --resume refuses what differs from its defaults.
    run.set_defaults(func=cmd_run, run_parser=run)

    sim = sub.add_parser(
        "robot-sim",
        help="serve a scenario's simulated robot on its LCM bus (the hardware interface's "
        "other end)",
        description="The simulated robot as its own process. At the probe level each "
        "probe target on PALPATION_PROBE_TARGET is probed on the scenario's Drake tissue "
        "(the quasistatic fidelity's prober, the scenario's seeded noise) and answered on "
        "PALPATION_PROBE_RECORD. At the servo level the dynamic fidelity's plant runs in "
        "wall time: setpoints on PALPATION_SERVO_CP drive its joint servo, and the "
        "measured pose and wrench go out on PALPATION_MEASURED_CP and PALPATION_MEASURED_CF "
        "every control period. Start it, then palpate run SCENARIO --hardware --level "
        "LEVEL with the same --seed.",
    )
    sim.add_argument("scenario", help="a scenario name, FILE.yaml or FILE.yaml:NAME")
    sim.add_argument(
        "--level",
        choices=HARDWARE_LEVELS,
        default="probe",
        help="the interface level: probe (the robot carries out the paper's four steps) "
        "or servo (the station's sequencer and force controller drive it by setpoints)",
    )
    sim.add_argument(
        "--clock",
        choices=SERVO_CLOCKS,
        default="lockstep",
        help="servo level: lockstep (one plant step per station command; run the station "
        "with --clock lockstep) or wall (the plant held to the wall clock, as a real "
        "robot; Drake's plant may not keep up on a small machine)",
    )
    sim.add_argument("--seed", type=int, default=0, help="the session's seed (pose and noise)")
    sim.add_argument("--lcm-url", metavar="URL", help="the LCM bus (default: the scenario's)")
    sim.add_argument(
        "--max-probes",
        type=_int_at_least(1, "probes to answer"),
        help="probe level: stop after answering this many probes",
    )
    sim.add_argument(
        "--idle-timeout",
        type=_number("seconds without a target", above=0.0),
        help="stop after this many seconds without a target (servo level: a setpoint)",
    )
    sim.set_defaults(func=cmd_robot_sim)

    swp = sub.add_parser(
        "sweep",
        help="run a scenario/dataset x strategy x seed grid on Dask, resumable",
        description="Each combination of a sweep file is one task: a palpation session "
        "or a replay on recorded data. Without --scheduler, a Dask LocalCluster on this "
        "machine runs them; with it, the cluster at that address. Rows are appended to "
        "OUT/results.csv as tasks finish; run again to resume.",
    )
    swp.add_argument("sweep", help="the sweep file (YAML; see the README or diagrams.sweep)")
    swp.add_argument(
        "--scheduler", metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://10.0.0.5:8786"
    )
    swp.add_argument(
        "--workers",
        type=int,
        help="LocalCluster worker processes (default: the cores); 0 runs in this process",
    )
    swp.add_argument("--out", help="output folder (default results/sweeps/NAME)")
    swp.add_argument(
        "--retry-failed", action="store_true", help="run again the tasks recorded as failed"
    )
    swp.add_argument(
        "--yes",
        action="store_true",
        help=f"run a sweep of more than {LARGE_SWEEP_TASKS} tasks (refused without it)",
    )
    swp.set_defaults(func=cmd_sweep)
    return parser


def _check_outputs(args):
    """What is wrong with where a run would write, before it runs (None: nothing).

    A run's folder must be a folder it can write in, and an earlier run's
    probe log there is kept unless ``--overwrite`` says otherwise.
    """
    out = getattr(args, "out", None)
    if args.command in ("register", "convert"):
        return _file_output_problem(args, "--out" if args.command == "register" else "OUTPUT")
    if args.command == "sweep":
        if out is None:
            return None
        if os.path.exists(out) and not os.path.isdir(out):
            return f"--out {out} is a file, not a folder: give a folder for the sweep"
        return _folder_problem("--out", out, out)
    if args.command == "run" and args.scenario is None and args.resume is None:
        return (
            "name the scenario to run (palpate scenarios lists them), or --resume DIR to "
            "continue a session"
        )
    if getattr(args, "resume", None) is not None:
        if not os.path.isdir(args.resume):
            return f"--resume {args.resume} is not a folder: give the folder of the session"
        return _folder_problem("--resume", args.resume, args.resume)
    if out is None or args.command not in ("demo", "run", "replay"):
        return None
    if os.path.exists(out) and not os.path.isdir(out):
        return f"--out {out} is a file, not a folder: give a folder for the results"
    log = os.path.join(out, "probes.csv")
    if os.path.exists(log) and not args.overwrite:
        return (
            f"{log} holds an earlier run's probe log: pass --overwrite to replace it, "
            "or give another --out"
        )
    if os.path.isdir(log):
        return f"{log} is a folder, where the probe log would be written: remove it"
    problem = _folder_problem("--out", out, out)
    if problem:
        return problem
    html = getattr(args, "meshcat_html", None)
    if html:
        if os.path.isdir(html):
            return f"--meshcat-html {html} is a folder: name the HTML file to write"
        return _folder_problem("--meshcat-html", html, os.path.dirname(os.path.abspath(html)))
    return None


def _file_output_problem(args, flag):
    """What stops register or convert writing its one output file (None: nothing)."""
    path = args.out if args.command == "register" else args.output
    source = args.probes if args.command == "register" else args.input
    if os.path.isdir(path):
        return f"{flag} {path} is a folder: name the file to write"
    if os.path.exists(path):
        if os.path.exists(source) and os.path.samefile(source, path):
            return f"{path} is the input itself: name another file to write"
        if not args.overwrite:
            return (
                f"{path} exists (an earlier result): pass --overwrite to replace it, "
                "or name another file"
            )
    return _folder_problem(flag, path, os.path.dirname(os.path.abspath(path)))


def _folder_problem(flag, path, folder):
    """What stops ``folder`` (for ``flag path``) being made and written in, or None.

    Its nearest existing ancestor must be a folder this process can write in.
    """
    folder = os.path.abspath(folder)
    while not os.path.exists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        return f"{flag} {path}: {folder} is a file, not a folder"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{flag} {path}: cannot write in {folder}: choose a writable folder"
    return None


def main(argv=None):
    from diagrams.sweep import SweepError
    from models.errors import ScenarioError
    from systems.estimation.probe_log import ProbeLogError
    from systems.estimation.probing_data import ProbingDataError
    from systems.estimation.registration import RegistrationError
    from systems.estimation.replay import ReplayError

    args = make_parser().parse_args(argv)
    problem = _check_outputs(args)
    if problem:
        print(f"palpate {args.command}: error: {problem}", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except (
        ProbeLogError,
        ProbingDataError,
        RegistrationError,
        ReplayError,
        ScenarioError,
        SweepError,
        FileNotFoundError,
    ) as err:
        print(f"palpate {args.command}: error: {err}", file=sys.stderr)
        return 2
    except Exception as err:  # not the user's input: one line, the details in a file
        details = _write_details(args.command)
        print(
            f"palpate {args.command}: internal error: {type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else ''}; the details are in {details} "
            "(please attach it to a bug report)",
            file=sys.stderr,
        )
        return 1


def _write_details(command):
    """The current exception's traceback in a file of its own; its path."""
    import tempfile
    import traceback

    fd, path = tempfile.mkstemp(prefix=f"palpate-{command}-", suffix=".log")
    with os.fdopen(fd, "w") as f:
        f.write(f"palpate {command}, {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        f.write(f"argv: {sys.argv}\n\n")
        f.write(traceback.format_exc())
    return path


if __name__ == "__main__":
    sys.exit(main())
