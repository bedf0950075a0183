"""A palpation session on a named scenario: the station run with its ground truth,
metrics, figures, summary and (optionally) recording - what ``palpate run``
does, callable from analysis scripts."""

import dataclasses
import json
import os
import sys
import time

import numpy as np

# SI inside; the summary speaks the paper's mm and degrees.
from systems.estimation.constants import MM, gp_model

# Where the map is scored in the summary: strategy probes after the initial
# design (the paper's 100 EI probes came after 19).
CHECKPOINTS = (20, 40, 60, 100)
IOU_TARGET = 0.8

# A process's scenarios already made, by name: (scenario, organ mesh, static
# probe, ground truth). All are deterministic and take seconds to make; a
# sweep worker runs many sessions on the same few scenarios.
_WORLDS = {}


def _peak_memory_mb():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def scenario_world(scenario_name, seed=0):
    """(scenario, organ mesh, StaticProbe, ground truth) of a scenario, made once a process.

    ``scenario_name`` is a package scenario's name, FILE.yaml or
    FILE.yaml:NAME (``models.scenarios.load_scenario``). A scenario whose
    true pose is a distribution is drawn for ``seed`` (``realize_pose``):
    each seed has its own world.

    The StaticProbe (posed contact queries, no Meshcat) serves the ground
    truth and the quasistatic fidelity; it keeps no state between queries.

    Raises:
        ScenarioError: for an unknown scenario (naming the valid ones).
    """
    from diagrams.ground_truth import cached_scenario_ground_truth
    from diagrams.static_probe import StaticProbe
    from models.scenarios import load_scenario, organ_mesh, realize_pose, split_scenario_spec
    from models.world import populate_world

    filename, name = split_scenario_spec(scenario_name)
    scenario = load_scenario(scenario_name)
    drawn = not scenario.X_CR.IsDeterministic()
    key = (os.path.abspath(filename), name, int(seed) if drawn else None)
    if key not in _WORLDS:
        scenario = realize_pose(scenario, seed)
        mesh = organ_mesh(scenario)
        probe = StaticProbe(
            lambda plant: populate_world(plant, scenario, mesh), scenario.probe.radius_m
        )
        truth = cached_scenario_ground_truth(scenario, mesh, probe)
        _WORLDS[key] = (scenario, mesh, probe, truth)
    return _WORLDS[key]


def run_session(
    scenario_name,
    probes=None,
    fidelity="dynamic",
    strategy=None,
    seed=0,
    out="results/run",
    meshcat_html=None,
    progress=True,
    deformation=None,
    registration=None,
    figures=True,
    gp_hyperparameters=None,
    meshcat_host=None,
    overwrite=False,
    resume=False,
    lcm_url=None,
    hardware_level=None,
    hardware_clock=None,
):
    """One palpation session on a named scenario, with all its outputs.

    The session is resumable: beside its probe log (written as it goes) it
    writes ``session.json`` (what it is: the arguments below, resolved) at
    the start and ``checkpoints.jsonl`` (a line before each probe is
    logged: the simulated time, the quasistatic prober's noise state), and
    ``resume_session(out)`` continues it after a kill.

    Args:
        scenario_name: A scenario's name (``palpate scenarios``), or a
            scenario file, FILE.yaml or FILE.yaml:NAME.
        probes: The probe budget (default: the scenario's, the paper's).
        fidelity: "dynamic" or "quasistatic", or "hardware": the station's
            hardware build, probing through the robot on the scenario's LCM
            bus (``hardware``; a real robot's bridge, or ``palpate
            robot-sim``); the scenario's truth scores it as in simulation.
        strategy: The strategy's name (None: the scenario's, ``estimator.strategy``).
        seed: The strategy's seed.
        out: The output folder (its probe log is replaced).
        meshcat_html: Where to write the meshcat recording, or None.
        progress: Show a progress bar with the live estimates.
        deformation: The CMU's depth model ("affine", or the paper's
            "linear"; None: the scenario's).
        registration: "robust" or the paper's "cmu" (None: the scenario's).
        figures: Write the maps and the registration view (PNG) and the
            ground truth (CSV); a sweep's runs go without.
        gp_hyperparameters: The GP model (``constants.GP_MODELS``): "fixed"
            (the paper's), "ml" (maximum likelihood), "log" or "log_ml"
            (the same on log stiffness); None: the scenario's
            (``estimator.gp_hyperparameters`` and ``gp_output``).
        meshcat_host: The interface the recording's Meshcat listens on
            (None: 127.0.0.1, this machine only; "*": every interface).
        overwrite: Replace an earlier session's probe log in ``out``
            (refused otherwise).
        lcm_url: The robot's LCM bus URL for the hardware fidelity (None:
            the scenario's ``hardware.lcm``).
        hardware_level: The hardware interface's level, "probe" or "servo"
            (None: the scenario's ``hardware.level``).
        hardware_clock: The servo level's clock, "wall" or "lockstep" (None:
            the scenario's ``hardware.clock``).
        resume: Continue the session whose probe log, ``session.json`` and
            ``checkpoints.jsonl`` are in ``out`` (use ``resume_session``,
            which reads the arguments from there).

    Returns:
        (summary dict, as written to summary.json; list of what was written).

    Raises:
        ScenarioError: for an unknown scenario (naming the valid ones).
        SessionError: for an earlier probe log in ``out`` without
            ``overwrite``, or a session that cannot be resumed (saying why).
        ValueError: for a budget below 1.
    """
    from diagrams.station import MakePalpationStation, RunPalpation
    from models.scenarios import X_CR, load_scenario, realize_pose
    from systems.estimation.metrics import (
        map_curve,
        map_metrics,
        probes_to_reach,
        registration_rms,
    )
    from systems.estimation.pose import pose_parameters_mm_deg
    from systems.estimation.registration import registration_note

    scenario = realize_pose(load_scenario(scenario_name), seed)
    overrides = {"level": hardware_level, "clock": hardware_clock}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if overrides or lcm_url is not None:
        hardware = dataclasses.replace(scenario.hardware, **overrides)
        if lcm_url is not None:
            hardware = hardware.with_lcm_url(lcm_url)
        scenario = dataclasses.replace(scenario, hardware=hardware.validate())
    if hardware_clock is not None and scenario.hardware.level != "servo":
        raise ValueError(
            f"a clock ({hardware_clock}) is the servo level's: the level is "
            f"{scenario.hardware.level!r}; add --level servo, or leave the clock out"
        )
    if gp_hyperparameters is not None:
        hyperparameters, output = gp_model(gp_hyperparameters)
        scenario = dataclasses.replace(
            scenario,
            estimator=dataclasses.replace(
                scenario.estimator, gp_hyperparameters=hyperparameters, gp_output=output
            ).validate(),
        )
    strategy = strategy or scenario.estimator.strategy
    deformation = deformation or scenario.estimator.deformation
    n = probes if probes is not None else scenario.n_initial + scenario.n_probes
    if n < 1:
        raise ValueError(f"the probe budget must be at least 1, not {n}")
    arguments = {
        "scenario": scenario_name,
        "scenario_file_sha256": _scenario_digest(scenario_name),
        "probes": n,
        "fidelity": fidelity,
        "strategy": strategy,
        "seed": int(seed),
        "deformation": deformation,
        "registration": registration,
        "gp_hyperparameters": gp_hyperparameters,
        "figures": bool(figures),
        "lcm_url": lcm_url,
        "hardware_level": hardware_level,
        "hardware_clock": hardware_clock,
    }
    meshcat = None
    if meshcat_html:  # first: a host it cannot listen on stops the run before it writes
        from diagrams.recording import DEFAULT_MESHCAT_HOST, look_at_organ, make_meshcat
        from models.scenarios import X_WC

        meshcat = make_meshcat(meshcat_host or DEFAULT_MESHCAT_HOST)
        look_at_organ(meshcat, X_WC(scenario)[:3, 3])
    log_path = os.path.join(out, "probes.csv")
    checkpoints_path = os.path.join(out, CHECKPOINTS_FILE)
    resumed = None
    if resume:
        resumed = _resumable(out, arguments)
    elif os.path.exists(log_path):
        if not overwrite:
            raise SessionError(
                f"{log_path} holds an earlier session's probe log: pass overwrite=True "
                "(--overwrite) to replace it, resume it (--resume), or use another folder"
            )
        os.remove(log_path)
    os.makedirs(out, exist_ok=True)
    if resumed is None:
        write_json(os.path.join(out, SESSION_FILE), {"format": SESSION_FORMAT, **arguments})
        with open(checkpoints_path, "w"):
            pass  # a new session's checkpoints start empty
    t0 = time.perf_counter()
    _, mesh, probe, truth = scenario_world(scenario_name, seed)
    t_truth = time.perf_counter() - t0
    station = MakePalpationStation(
        scenario,
        fidelity=fidelity,
        strategy=strategy,
        seed=seed,
        log_path=log_path,
        meshcat=meshcat,
        organ_C=mesh,
        deformation=deformation,
        registration=registration,
        # A recording draws the posed probe: that one is the session's own.
        static_probe=probe if meshcat is None else None,
    )
    t_build = time.perf_counter() - t0 - t_truth
    X_true = X_CR(scenario)
    estimator = station.estimator
    bar = progress_bar(n, f"{scenario_name} {fidelity} {strategy}", disable=not progress)
    if resumed is not None:
        bar.update(len(resumed[0]))

    def on_record(record, context):
        # The estimate as it stands when the record is logged (it takes the
        # record in at its next update, a few ms of simulated time later).
        estimate = estimator.GetOutputPort("estimate").Eval(
            estimator.GetMyContextFromRoot(context)
        )
        text = f"probe {record.probe_id} {record.status}"
        reg = estimate["registration"]
        if reg is not None:
            pts = [r.contact_point for r in estimate["records"] if r.n_samples]
            err = registration_rms(reg.transform, X_true, np.array(pts)) / MM
            text += f" | reg {err:.2f} mm ({registration_note(reg)})"
        if estimate["planner"].gp.n_samples_:
            m = map_metrics(estimate["planner"].gp.predict(truth.grid), truth.stiffness)
            text += f" | map RMSE {m.rmse:.0f} N/m IoU {m.iou:.2f}"
        bar.update(1)
        bar.set_postfix_str(text, refresh=False)

    if meshcat is not None:
        meshcat.StartRecording(frames_per_second=10.0, set_visualizations_while_recording=False)
    try:
        with open(checkpoints_path, "a") as checkpoints:

            def on_checkpoint(checkpoint):
                checkpoints.write(json.dumps(checkpoint.to_dict()) + "\n")
                checkpoints.flush()
                os.fsync(checkpoints.fileno())

            records, estimate, simulator = RunPalpation(
                station,
                n,
                on_record=on_record if progress else None,
                on_checkpoint=on_checkpoint,
                resume=resumed,
            )
    finally:
        bar.close()
    t_run = time.perf_counter() - t0 - t_build - t_truth
    gp = estimate["planner"].gp
    mean = gp.predict(truth.grid)
    metrics = map_metrics(mean, truth.stiffness)
    curve = map_curve(gp, estimate["gp_samples"], truth.grid, truth.stiffness, metrics.threshold)
    write_curve(os.path.join(out, "curve.csv"), curve, estimate["gp_samples"])
    n0 = min(scenario.n_initial, n)
    reached = probes_to_reach([None if m is None else m.iou for m in curve[n0 - 1 :]], IOU_TARGET)
    reg = estimate["registration"]
    points = np.vstack([r.positions for r in records if r.n_samples] or [np.zeros((0, 3))])
    contacts = np.array(
        [r.contact_point for r in records if np.all(np.isfinite(r.contact_point))]
    ).reshape(-1, 3)
    names = ["x_mm", "y_mm", "z_mm", "theta_x_deg", "theta_y_deg", "theta_z_deg"]
    latency = np.array(estimate["latency_s"])
    aimed = np.array(estimate["desired"][: len(records)])
    missed = [
        float(np.linalg.norm(r.contact_point[:2] - d)) / MM
        for r, d in zip(records, aimed, strict=True)
        if np.all(np.isfinite(r.contact_point))
    ]
    summary = {
        "scenario": scenario_name,
        "fidelity": fidelity,
        "strategy": strategy,
        "seed": seed,
        "deformation": deformation,
        "probes": n,
        "statuses": {
            st: sum(r.status == st for r in records) for st in sorted({r.status for r in records})
        },
        "true_parameters": dict(
            zip(names, map(float, pose_parameters_mm_deg(X_true)), strict=True)
        ),
        "initial_guess_parameters": dict.fromkeys(names, 0.0),
        "estimated_parameters": None
        if reg is None
        else dict(zip(names, map(float, pose_parameters_mm_deg(reg.transform)), strict=True)),
        "registration_rms_mm": None
        if reg is None
        else registration_rms(reg.transform, X_true, points) / MM,
        "registration_residual_mm": None if reg is None else reg.rms / MM,
        "registration_condition_number": None if reg is None else reg.condition_number,
        "registration_method": estimate["loop"].config.registration,
        "registration_uncertainty": None
        if reg is None or reg.uncertainty is None
        else reg.uncertainty.summary(),
        "registration_rejected": None
        if reg is None
        else [{"probe_id": i, "reason": why} for i, why in reg.rejected],
        "registration_error": estimate["registration_error"],
        "registration_rms_definition": "RMS over all probed points of |X_est p - X_true p|",
        "map": {
            "rmse_N_per_m": metrics.rmse,
            "iou": metrics.iou,
            "f1": metrics.f1,
            "stiff_threshold_N_per_m": metrics.threshold,
            "stiff_region": metrics.stiff_region,
            "ground_truth_points": len(truth.grid),
            # Read from the ground-truth cache (``cached_scenario_ground_truth``).
            "ground_truth_cached": truth.cached,
            # The GP's hyperparameters at the end (fixed, or the last
            # maximum-likelihood refit; the curve's maps use these).
            "gp": {
                "hyperparameters": scenario.estimator.gp_hyperparameters,
                "output": gp.output,
                "length_scale_mm": gp.length_scale / MM,
                "sigma_f": gp.sigma_f,
                "alpha": gp.alpha,
            },
            # After c probes of the strategy past the initial design.
            "initial_design": n0,
            "after_design": {
                str(c): None
                if n0 + c > len(curve) or curve[n0 + c - 1] is None
                else {k: getattr(curve[n0 + c - 1], k) for k in ("rmse", "iou", "f1")}
                for c in CHECKPOINTS
            },
            # Strategy probes past the design until IoU first reached the
            # target (0: at the design's end; None: not within the budget).
            f"probes_to_iou_{IOU_TARGET}": None if reached is None else reached - 1,
            "strategy_probes": len(curve) - n0,
        },
        "aiming_miss_mm": {
            "median": float(np.median(missed)) if missed else None,
            "max": float(np.max(missed)) if missed else None,
        },
        "timings_s": {
            "build": t_build,
            # The scenario's mesh, static probe and ground truth (0 when this
            # process had made them already; the truth's read when cached).
            "ground_truth": t_truth,
            "simulate": t_run,
            "simulated": simulator.get_context().get_time(),
            "per_probe": t_run / n,
            # Simulated over wall time (the quasistatic fidelity's simulated
            # time is a bookkeeping 0.05 s a probe: no factor).
            "realtime_factor": simulator.get_context().get_time() / t_run
            if fidelity == "dynamic"
            else None,
            "estimator_per_probe_median": float(np.median(latency)) if len(latency) else None,
            "estimator_per_probe_max": float(np.max(latency)) if len(latency) else None,
        },
        "peak_memory_mb": _peak_memory_mb(),
        # A resumed session: the probes it found in its log (its summary is
        # otherwise the uninterrupted session's, timings aside).
        "resumed": None
        if resumed is None
        else {
            "after_probes": len(resumed[0]),
            "noise_state_restored": resumed[1] is not None and resumed[1].noise_state is not None,
            "replay_s": station.extra.get("replay_s"),
        },
        # The tissue's tetrahedral meshes (from the mesh cache; the default
        # mesher is not deterministic, so a fresh cache may mesh anew).
        "tissue_meshes": {
            name: {
                "mesher": scenario.organ.mesher,
                "tetrahedra": f["tetrahedra"],
                "digest": f["digest"],
                "file": f["vtk"],
            }
            for name, f in probe.tissue.files.items()
        },
    }
    if fidelity == "hardware":
        summary["hardware"] = _hardware_summary(scenario, station)
    outputs = ["probes.csv (written as it went)", "summary.json", "curve.csv"]
    if not figures:
        write_json(os.path.join(out, "summary.json"), summary)
        return summary, outputs
    truth.to_csv(os.path.join(out, "ground_truth.csv"))
    from diagrams.figures import save_map, save_registration_view

    lo, hi = float(truth.stiffness.min()), float(truth.stiffness.max())
    save_map(
        os.path.join(out, "ground_truth.png"),
        truth.grid,
        truth.stiffness,
        truth.roi,
        f"{scenario_name}: ground truth",
        lo,
        hi,
        metrics.threshold,
    )
    save_map(
        os.path.join(out, "estimate.png"),
        truth.grid,
        mean,
        truth.roi,
        f"{scenario_name}: GP estimate after {n} probes, probing order",
        lo,
        hi,
        metrics.threshold,
        points=contacts,
        order=True,
    )
    outputs += ["ground_truth.csv", "ground_truth.png", "estimate.png"]
    if reg is not None and len(contacts):
        save_registration_view(
            os.path.join(out, "registration.png"),
            mesh,
            contacts,
            np.eye(4),
            reg.transform,
            f"{scenario_name}: contact points before (identity) and after registration",
        )
        outputs.append("registration.png")
    if meshcat is not None:
        from diagrams.recording import (
            draw_probes,
            draw_stiffness_map,
            finish_recording,
            organ_map_mesh,
        )

        X_map = reg.transform if reg is not None else np.eye(4)
        V, F, colours = organ_map_mesh(mesh, X_map, truth.roi, gp.predict, lo, hi)
        draw_stiffness_map(meshcat, V, F, colours)
        values = gp.predict(contacts[:, :2]) if len(contacts) else np.zeros(0)
        draw_probes(meshcat, contacts, values, lo, hi)
        t_end = simulator.get_context().get_time()
        summary["recording_bytes"] = finish_recording(meshcat, meshcat_html, t_end)
        outputs.append(f"the recording {meshcat_html}")
    write_json(os.path.join(out, "summary.json"), summary)
    return summary, outputs


def _hardware_summary(scenario, station):
    """What a hardware session's summary says of its robot and link."""
    hw = scenario.hardware
    out = {
        "level": hw.level,
        "clock": hw.clock if hw.level == "servo" else None,
        "lcm_url": hw.lcm.lcm_url,
        "lcm_channel_suffix": hw.lcm.channel_suffix,
        # The scores above are against the scenario's simulated truth: right
        # for palpate robot-sim; a real robot's organ has none to score by.
        "scored_against": "the scenario's simulated truth (palpate robot-sim); with a "
        "real robot the registration and map scores above are not measurements",
    }
    link = station.extra.get("link")
    if link is not None:
        out["link"] = link.stats()
        out["link_lost"] = station.extra.get("link_lost") or None
    return out


def resume_session(out, probes=None, progress=True, meshcat_html=None, meshcat_host=None):
    """Continue a killed ``run_session`` from what it left in ``out``.

    The session's arguments come from its ``session.json``; its estimator
    is rebuilt from its probe log, and the simulation goes on after the
    last logged probe (``diagrams.station.RunPalpation``). In the
    quasistatic fidelity the resumed session ends with the summary and the
    probe log the uninterrupted one would have (timings aside): the
    strategy's random choices replay with the log, and the sensor noise
    goes on from the last probe's checkpoint. In the dynamic fidelity the
    robot starts the next probe from its safe height and the sensors draw
    their noise afresh.

    Args:
        out: The session's folder.
        probes: A new probe budget (None: the session's), at least the
            probes already logged.
        progress, meshcat_html, meshcat_host: As for ``run_session`` (a
            recording shows the resumed part).

    Raises:
        SessionError: for a folder that holds no resumable session, a
            scenario file changed since, or a budget below what is logged.
    """
    arguments = _read_session(out)
    if probes is not None:
        arguments["probes"] = int(probes)
    arguments.pop("scenario_file_sha256")
    return run_session(
        arguments.pop("scenario"),
        out=out,
        progress=progress,
        meshcat_html=meshcat_html,
        meshcat_host=meshcat_host,
        resume=True,
        **arguments,
    )


class SessionError(ValueError):
    """A session folder that cannot be written or resumed; says why and what to do."""


SESSION_FILE = "session.json"
SESSION_FORMAT = "palpate-session/1"
CHECKPOINTS_FILE = "checkpoints.jsonl"


def _scenario_digest(scenario_name):
    """The SHA-256 of the scenario's file (a resumed session must run the same one)."""
    import hashlib

    from models.scenarios import split_scenario_spec

    filename, _ = split_scenario_spec(scenario_name)
    with open(filename, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _read_session(out):
    path = os.path.join(out, SESSION_FILE)
    if not os.path.isfile(path):
        raise SessionError(
            f"{out} holds no {SESSION_FILE}: it is not a session folder that palpate run "
            "wrote (or it was written before sessions could be resumed); start a new run"
        )
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SessionError(f"{path} cannot be read ({err}): start a new run") from None
    if not isinstance(data, dict) or data.get("format") != SESSION_FORMAT:
        raise SessionError(f"{path} is not a {SESSION_FORMAT} session file: start a new run")
    keys = (
        "scenario",
        "scenario_file_sha256",
        "probes",
        "fidelity",
        "strategy",
        "seed",
        "deformation",
        "registration",
        "gp_hyperparameters",
        "figures",
    )
    missing = [k for k in keys if k not in data]
    if missing:
        raise SessionError(f"{path} lacks {', '.join(missing)}: start a new run")
    # Written since the hardware fidelity came: None in an older session's.
    return {
        **{k: data[k] for k in keys},
        "lcm_url": data.get("lcm_url"),
        "hardware_level": data.get("hardware_level"),
        "hardware_clock": data.get("hardware_clock"),
    }


def _resumable(out, arguments):
    """(records, the Checkpoint after the last) of the session in ``out``.

    Raises:
        SessionError: when the folder's session is not this one, its
            scenario file changed, or its log holds more than the budget.
    """
    from systems.estimation.probe_log import read_probe_log

    stored = _read_session(out)
    if stored["scenario_file_sha256"] != arguments["scenario_file_sha256"]:
        raise SessionError(
            f"the scenario file of {arguments['scenario']!r} changed since the session in "
            f"{out} began: its probes would not continue the same session; start a new run"
        )
    for key, value in arguments.items():
        if key != "probes" and stored[key] != value:
            raise SessionError(
                f"the session in {out} has {key} {stored[key]!r}, not {value!r}: resume it "
                "as it was (palpate run --resume reads its settings)"
            )
    log_path = os.path.join(out, "probes.csv")
    path = os.path.join(out, CHECKPOINTS_FILE)
    checkpoints = _read_checkpoints(path)
    if os.path.exists(log_path):
        _set_aside_torn_probe(log_path, checkpoints[-1] if checkpoints else None)
    records = read_probe_log(log_path) if os.path.exists(log_path) else []
    if len(records) > arguments["probes"]:
        raise SessionError(
            f"{log_path} holds {len(records)} probes, more than the budget of "
            f"{arguments['probes']}: give --probes {len(records)} or more"
        )
    checkpoint = None
    for entry in checkpoints:
        if records and entry.probe_id == records[-1].probe_id:
            checkpoint = entry
    if records and checkpoint is None:
        print(
            f"warning: {path} has no checkpoint after probe {records[-1].probe_id}: the "
            "session resumes with its sensor noise drawn afresh",
            file=sys.stderr,
        )
    return records, checkpoint


def _read_checkpoints(path):
    """The checkpoints in ``path`` (a half-written last line left out)."""
    from diagrams.station import Checkpoint

    lines = []
    if os.path.exists(path):
        with open(path) as f:
            lines = f.read().splitlines()
    checkpoints = []
    for i, line in enumerate(lines):
        try:
            checkpoints.append(Checkpoint.from_dict(json.loads(line)))
        except (ValueError, KeyError, TypeError):
            if i == len(lines) - 1:
                break  # the line being written when the session was killed
            raise SessionError(
                f"{path}, line {i + 1}, is not a checkpoint: start a new run"
            ) from None
    return checkpoints


def _set_aside_torn_probe(log_path, last):
    """Cut off the probe a kill left half written at the end of ``log_path``.

    The last checkpoint names the probe being logged and how many rows it
    takes (``Checkpoint.rows``): when the log ends inside that probe's rows
    (fewer rows, or a line without its end), those rows are moved to
    ``probes.csv.torn`` beside it and the log is rewritten without them.
    The probe is then probed again; nothing complete is dropped. Without a
    row count (an older checkpoint) only a line without its end is cut.
    """
    with open(log_path, newline="") as f:
        text = f.read()
    lines = text.splitlines(keepends=True)
    if not lines:
        return
    torn_line = not lines[-1].endswith(("\n", "\r"))
    cut = len(lines) - 1 if torn_line else len(lines)
    if last is not None and last.rows is not None:
        prefix = f"{last.probe_id},"
        first = next((i for i in range(1, cut) if lines[i].startswith(prefix)), None)
        if first is not None and (torn_line or cut - first < last.rows):
            cut = first
        elif first is None and torn_line and lines[-1].startswith(prefix):
            cut = len(lines) - 1
    if cut == len(lines):
        return
    with open(log_path + ".torn", "a", newline="") as f:
        f.write("".join(lines[cut:]) + ("" if lines[-1].endswith("\n") else "\n"))
    write_text(log_path, "".join(lines[:cut]))
    print(
        f"warning: {log_path} ended inside a probe's rows (the session was killed while "
        f"logging it): {len(lines) - cut} line(s) moved to {log_path}.torn; that probe is "
        "probed again",
        file=sys.stderr,
    )


def write_curve(path, curve, gp_samples):
    """The map's quality after each probe, as CSV (empty cells before the first sample)."""
    keys = ("rmse", "iou", "f1", "precision", "recall")
    lines = ["probe,gp_samples," + ",".join(keys)]
    for k, (m, count) in enumerate(zip(curve, gp_samples, strict=True), start=1):
        values = ["" if m is None else f"{getattr(m, key):.6g}" for key in keys]
        lines.append(f"{k},{count}," + ",".join(values))
    write_text(path, "\n".join(lines) + "\n")


def write_json(path, data):
    """Write ``data`` as indented JSON, making the folder, atomically; NaN is
    written null (a metric that is not defined, e.g. IoU without a stiff
    region)."""
    write_text(path, json.dumps(_nan_to_none(data), indent=2, allow_nan=False) + "\n")


def write_text(path, text):
    """Write ``text`` to ``path``, making the folder, atomically: written
    beside it, then renamed over it, so a kill mid-write leaves the last
    complete file, never half of one."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _nan_to_none(value):
    if isinstance(value, float) and value != value:
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_nan_to_none(v) for v in value]
    return value


def progress_bar(total, desc, disable=False):
    """A tqdm bar counting probes."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=desc,
        unit="probe",
        file=sys.stderr,
        leave=False,
        mininterval=0.2,
        disable=disable,
    )
