"""How well the registration holds on organs and poses nobody tuned it on.

The organs of ``analysis/scenarios/generalization.yaml`` (ellipsoid tops of
15 to 60 mm curvature radius, a bean with a concave side and steep flanks,
the two phantoms, the shared liver), each with its true pose drawn per seed
(about 10 mm and 15 degrees around its nominal pose), probed in full
quasistatic sessions (EI, the scenarios' budget: 19 + 100 probes) without
noise and with the paper's (0.3 mm, 0.1 N).
Every session's log is then registered again, from the paper's guess (the
identity and the default seeds around it), to the exact CAD model and to
CAD models deviating from the organ by a smooth 0.3 mm and 1 mm
(``models.cad``, one draw a seed). Per organ and condition it prints the
median, 90th percentile and maximum registration RMS against the true
pose, the median ratio to the predicted floor, and how many registrations
flagged themselves untrusted; the in-session registration (exact CAD) is
the "session" row. It writes the runs (CSV) and the table (markdown) to
``--out``. Nothing in it was tuned on these organs or poses.

    python -m analysis.registration_generalization [--seeds 20] [--workers 2] \
        [--scenarios NAME ...] [--out analysis/registration]

Too long for one sitting (about 280 sessions and their registrations: some
three hours on two cores), it runs in parts, each a slice of the organs,
noises or seeds with its own ``--out``, and the table is made of them all:
``--table-from PART1/generalization.csv PART2/generalization.csv ...``.
"""

import argparse
import csv
import dataclasses
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

SCENARIOS_FILE = os.path.join(os.path.dirname(__file__), "scenarios", "generalization.yaml")
NOISES = {"none": (0.0, 0.0), "paper": (0.3e-3, 0.1)}
DEVIATIONS_MM = (0.0, 0.3, 1.0)
# The model-error floor's sample of the true surface: a grid this many a
# side over the ROI.
FLOOR_GRID_N = 25


def model_error_floor(name, seed, deviation_mm):
    """What a CAD model's error alone costs a rigid registration, mm.

    The true surface under the ROI (a grid cast down the tool frame's -z onto
    the organ at its true pose, no noise, no probe) registered point-to-plane
    to the seed's deviating CAD model from the true pose; the RMS of that
    pose against the true one over the same points. No registration of
    touches on that part of the organ can be expected to do better: the
    model's error there reads as a pose.
    """
    from systems.estimation.surface import SurfaceModel

    if deviation_mm == 0:
        return 0.0
    scenario, mesh = _drawn(name, "none", seed)
    _, cad = _deviating_cad(mesh, seed, deviation_mm)
    return _cad_error_floor(scenario, mesh, SurfaceModel(cad))


def _deviating_cad(mesh, seed, deviation_mm):
    """The seed's CAD model of ``mesh`` deviating by ``deviation_mm``: (its
    ``CadConfig``, the model's trimesh)."""
    from models.cad import CadConfig, cad_model

    config = CadConfig(deviation_m=deviation_mm * 1e-3)
    return config, cad_model(mesh, config, seed)


def _floor_rng(seed, deviation_mm):
    """The seeded draws of the touches' noise for one organ's floor at one deviation."""
    return np.random.default_rng([seed, round(deviation_mm * 1e3)])


def _true_surface_grid(scenario, mesh, n):
    """The true pose X_CR and the organ's surface under an n x n grid over the
    ROI, cast down the tool frame's -z (the points in R, m; their normals),
    where there is surface."""
    from models.features import top_surface
    from models.scenarios import X_CR, X_WC
    from systems.estimation.domain import RegionOfInterest

    X = np.asarray(X_CR(scenario), dtype=float)
    # The tool frame R is the world W: the organ posed there, cast from above.
    mesh_W = mesh.copy().apply_transform(X_WC(scenario))
    grid = RegionOfInterest(scenario.roi_xy_m).grid(n=n)
    points, normals = top_surface(mesh_W, grid, missing="nan")
    ok = np.all(np.isfinite(points), axis=1)
    return X, points[ok], normals[ok]


def _cad_error_floor(scenario, mesh, cad):
    """``model_error_floor`` of a drawn scenario, its organ and its CAD ``SurfaceModel``, mm."""
    from systems.estimation.metrics import registration_rms
    from systems.estimation.point_to_plane import refine_point_to_plane

    X, points_R, _ = _true_surface_grid(scenario, mesh, FLOOR_GRID_N)
    T = refine_point_to_plane(cad, points_R, X, robust=False)[0]
    return registration_rms(T, X, points_R) * 1e3


# The dense grid's white noise for its generalized fit, m: a regularizer of
# the stated error's smooth covariance, small beside it.
GLS_FLOOR_NOISE_M = 0.02e-3
# ... and its grid, points a side (225 touches: twice a session's, and a
# multi-start of generalized fits on them takes seconds, not the 625's tens).
GLS_FLOOR_GRID_N = 15


# The noisy floor's draws of the touches' noise (its median is reported).
GLS_FLOOR_DRAWS = 3


def stated_error_floor(name, seed, deviation_mm, touch_noise_m=0.0, draws=GLS_FLOOR_DRAWS, n=None):
    """``_gls_floor`` of a benchmark organ, seed and deviation, mm (0 for an exact model)."""
    from systems.estimation.surface import SurfaceModel

    if deviation_mm == 0:
        return 0.0
    scenario, mesh = _drawn(name, "none", seed)
    config, cad = _deviating_cad(mesh, seed, deviation_mm)
    stated = _stated(mesh, cad, config)
    rng = _floor_rng(seed, deviation_mm)
    return _gls_floor(
        scenario, mesh, SurfaceModel(cad), stated, touch_noise_m, draws, rng, n or GLS_FLOOR_GRID_N
    )


def _stated(mesh, cad, config):
    """What a user would state of a deviating model: its RMS error along the
    normals over the organ, and the wavelengths of that error (``CadError``)."""
    from systems.estimation.point_to_plane import CadError

    d = np.sum((cad.vertices - mesh.vertices) * mesh.vertex_normals, axis=1)
    return CadError(float(np.sqrt(np.mean(d**2))), tuple(config.wavelength_range_m))


def _gls_floor(
    scenario, mesh, cad, stated, touch_noise_m=0.0, draws=1, rng=None, n=GLS_FLOOR_GRID_N
):
    """The best a stated CAD error allows, mm: the same grid of the true
    surface as ``_cad_error_floor``, registered as the robust method
    registers touches with the error stated (generalized least squares,
    every minimum of a multi-start about the true pose polished and the
    lowest chosen), against the true pose.

    With ``touch_noise_m`` 0 the touches are exact and this dense: only the
    model's error is left. A session's touches are never exact (noise-free,
    the probe's own mechanics scatter them by a few hundredths of a
    millimetre), and where a rigid motion and the model's smooth error look
    alike on the probed patch, that little noise decides between them. So
    with ``touch_noise_m`` the grid's touches are moved along their normals
    by white noise of that size (``draws`` draws of ``rng``; the median of
    their RMS): the floor of a session whose touches scatter so, had it
    probed the ROI densely and evenly.
    """
    from systems.estimation.metrics import registration_rms
    from systems.estimation.point_to_plane import Touch, register_touches
    from systems.estimation.registration import default_initial_guesses

    X, points, normals = _true_surface_grid(scenario, mesh, n)
    rng = rng if rng is not None else np.random.default_rng(0)
    errors = []
    for _ in range(draws if touch_noise_m > 0 else 1):
        noisy = points + rng.normal(0.0, touch_noise_m, len(points))[:, None] * normals
        pairs = zip(noisy, normals, strict=True)
        touches = [Touch(i, p, n_, 500.0) for i, (p, n_) in enumerate(pairs)]
        fit = register_touches(
            cad,
            touches,
            default_initial_guesses(X, noisy),
            bias_prior_m=None,
            restarts=3,
            cad_error=stated,
            noise_m=max(touch_noise_m, GLS_FLOOR_NOISE_M),
        )
        errors.append(registration_rms(fit["transform"], X, points) * 1e3)
    return float(np.median(errors))


def one_session(task):
    """One session and its re-registrations: a list of result rows (one
    row with the error if the session failed)."""
    try:
        return _one_session(task)
    except Exception as err:  # a benchmark reports a failed run and goes on
        name, noise, seed = task[:3]
        return [
            {
                "organ": name,
                "noise": noise,
                "seed": seed,
                "registration": "session",
                "cad_deviation_mm": 0.0,
                "rms_mm": None,
                "error": f"{type(err).__name__}: {err}",
            }
        ]


def _drawn(name, noise, seed):
    """The seed's scenario (pose drawn, the noise set) and its organ mesh."""
    from models.scenarios import load_scenario, organ_mesh, realize_pose

    scenario = realize_pose(load_scenario(f"{SCENARIOS_FILE}:{name}"), seed)
    position, force = NOISES[noise]
    sensor = dataclasses.replace(scenario.sensor, position_noise_m=position, force_noise_N=force)
    scenario = dataclasses.replace(scenario, sensor=sensor)
    return scenario, organ_mesh(scenario, base_dir=os.path.dirname(SCENARIOS_FILE))


def log_path(logs, name, noise, seed):
    return os.path.join(logs, f"{name}__{noise}__s{seed}.csv")


def _one_session(task):
    name, noise, seed, logs, stated_floor = task
    from diagrams.station import MakePalpationStation, RunPalpation
    from models.scenarios import X_CR

    scenario, mesh = _drawn(name, noise, seed)
    n = scenario.n_initial + scenario.n_probes
    t0 = time.perf_counter()
    # The session's own log (written as it is made), for re-registering later
    # without simulating again (--from-logs).
    path = None if logs is None else log_path(logs, name, noise, seed)
    # The paper's EI, whatever the toolkit's default strategy: the benchmark
    # measures the registration of the paper's probing.
    station = MakePalpationStation(
        scenario, fidelity="quasistatic", strategy="ei", seed=seed, organ_C=mesh, log_path=path
    )
    records, estimate, _ = RunPalpation(station, n)
    wall = time.perf_counter() - t0
    session = _row(name, noise, seed, records, X_CR(scenario), "session", 0.0)
    session = session(estimate["registration"], estimate["registration_error"])
    session["wall_s"] = wall
    rows = reregister(name, noise, seed, records, scenario, mesh, stated_floor)
    return [session, *rows]


def _row(name, noise, seed, records, X_true, kind, deviation):
    """A function of (result or None, error) that makes the run's row."""
    from systems.estimation.metrics import registration_rms

    points = np.vstack([r.positions for r in records if r.n_samples] or [np.zeros((0, 3))])
    base = {"organ": name, "noise": noise, "seed": seed, "probes": len(records)}
    base["usable"] = sum(r.status in ("ok", "force_limit") for r in records)

    def row(result, error=None):
        out = dict(base, registration=kind, cad_deviation_mm=deviation)
        if result is None:
            out.update(rms_mm=None, floor_mm=None, trusted=None, rejected=None, error=error)
        else:
            u = result.uncertainty
            out.update(
                rms_mm=registration_rms(result.transform, X_true, points) * 1e3,
                floor_mm=u.floor_rms_m * 1e3,
                cad_floor_mm=u.cad_floor_rms_m * 1e3,
                total_floor_mm=u.total_floor_rms_m * 1e3,
                bound_mm=u.rms_bound_m * 1e3,
                linear_bound_mm=u.linear_rms_bound_m * 1e3,
                calibration=u.calibration,
                bootstrap_mm=u.bootstrap_rms_m * 1e3,
                offset_mm=u.offset_from_minimum_m * 1e3,
                stiff_disagreement_mm=u.stiff_disagreement_m * 1e3,
                stiff_disagreement_limit_mm=u.stiff_disagreement_limit_m * 1e3,
                stiff_shift_mm=u.stiff_shift_m * 1e3,
                residual_mm=u.residual_rms_m * 1e3,
                condition=u.condition_number,
                trusted=u.trusted,
                reasons="; ".join(u.reasons),
                rejected=len(result.rejected),
                error=None,
            )
        return out

    return row


def reregister(name, noise, seed, records, scenario=None, mesh=None, stated_floor=False):
    """A session log registered again, from the paper's guess, to the exact
    and the deviating CAD models: the rows (robust and CMU on the exact one)."""
    from models.scenarios import X_CR
    from systems.estimation.errors import RegistrationError
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel

    if scenario is None:
        scenario, mesh = _drawn(name, noise, seed)
    X_true = X_CR(scenario)
    rows = []
    exact = None  # the robust registration to the exact model, once made
    for deviation in DEVIATIONS_MM:
        config, cad = _deviating_cad(mesh, seed, deviation)
        surface = SurfaceModel(cad)
        # The deviating model's own floor, here where the organ and the
        # model are already made (and in the workers).
        floor = _cad_error_floor(scenario, mesh, surface) if deviation else None
        stated = gls_floor = noisy_floor = None
        if deviation:
            stated = _stated(mesh, cad, config)
            # The organ, pose and model are the noise's twins': one floor
            # of exact touches for both, made with the noise-free log
            # (``_share_gls_floors``).
            if stated_floor and noise == "none":
                gls_floor = _gls_floor(scenario, mesh, surface, stated)
            # ... and one of as many touches as this session's, at their own
            # scatter (the residual of its registration to the exact model).
            scatter = exact.get("residual_mm") if exact else None
            if stated_floor and scatter:
                side = max(4, round(np.sqrt(exact["usable"])))
                noisy_floor = _gls_floor(
                    scenario,
                    mesh,
                    surface,
                    stated,
                    scatter * 1e-3,
                    GLS_FLOOR_DRAWS,
                    _floor_rng(seed, deviation),
                    side,
                )
        # The deviating model registered twice: its error stated, and not (what
        # the trust flag can see in the touches alone).
        kinds = [("robust", "robust", stated), ("cmu", "cmu", None)]
        if deviation:
            kinds = [("robust", "robust", stated), ("robust_unstated", "robust", None)]
        for kind, method, cad_error in kinds:
            row = _row(name, noise, seed, records, X_true, kind, deviation)
            try:
                rows.append(row(register(surface, records, method=method, cad_error=cad_error)))
            except RegistrationError as err:
                rows.append(row(None, str(err)))
            rows[-1]["model_floor_mm"] = floor
            rows[-1]["gls_floor_mm"] = gls_floor
            rows[-1]["gls_noisy_floor_mm"] = noisy_floor
            if kind == "robust" and not deviation:
                exact = rows[-1]
    return rows


def reregister_log(task):
    """``reregister`` of a log written by an earlier run (--from-logs)."""
    from systems.estimation.probe_log import read_probe_log

    name, noise, seed, logs, stated_floor = task
    records = read_probe_log(log_path(logs, name, noise, seed))
    return reregister(name, noise, seed, records, stated_floor=stated_floor)


def summarize(rows):
    """The table: one line per organ, noise, registration and CAD deviation."""
    keys = list(
        dict.fromkeys(
            (r["organ"], r["noise"], r["registration"], r["cad_deviation_mm"]) for r in rows
        )
    )
    from systems.estimation.point_to_plane import TrustLimits

    limits = TrustLimits()
    limit = limits.max_rms_m * 1e3
    lines = [
        "| organ | noise | registration | CAD dev. (mm) | runs | median RMS (mm) | 90th pct "
        "| max | median RMS/floor | 90th pct RMS/floor | median RMS/noise floor | untrusted "
        f"| trusted above {limit:g} mm | within its {limits.confidence:.0%} bound | failed "
        "| CAD-error floor, median (mm) | stated-error floor, median (mm) "
        "| stated-error floor, the session's touches, median (mm) "
        "| predicted CAD floor, median (mm) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in keys:
        rs = [
            r
            for r in rows
            if (r["organ"], r["noise"], r["registration"], r["cad_deviation_mm"]) == key
        ]
        ok = [r for r in rs if r["rms_mm"] is not None]
        if not ok:
            lines.append(
                f"| {' | '.join(map(str, key))} | {len(rs)} | - | - | - | - | - | - | - | - | - "
                f"| {len(rs)} | - | - | - | - |"
            )
            continue
        rms = np.array([r["rms_mm"] for r in ok])
        ratio = rms / np.array([r.get("total_floor_mm") or r["floor_mm"] for r in ok])
        noise_ratio = rms / np.array([r["floor_mm"] for r in ok])
        vouched = sum(bool(r["trusted"]) and r["rms_mm"] > limit for r in ok)
        covered = sum(r["rms_mm"] <= r["bound_mm"] for r in ok if r.get("bound_mm") is not None)
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {key[3]:g} | {len(rs)} | {np.median(rms):.2f} "
            f"| {np.percentile(rms, 90):.2f} | {rms.max():.2f} | {np.median(ratio):.2f} "
            f"| {np.percentile(ratio, 90):.2f} | {np.median(noise_ratio):.2f} "
            f"| {sum(not r['trusted'] for r in ok)} | {vouched} | {covered}/{len(ok)} "
            f"| {len(rs) - len(ok)} | {_model_floor(ok)} | {_model_floor(ok, 'gls_floor_mm')} "
            f"| {_model_floor(ok, 'gls_noisy_floor_mm')} | {_model_floor(ok, 'cad_floor_mm')} |"
        )
    return "\n".join(lines)


def _model_floor(rows, key="model_floor_mm"):
    values = [r[key] for r in rows if r.get(key)]
    return f"{np.median(values):.2f}" if values else "-"


def _read_rows(path):
    """The runs of an earlier benchmark's CSV, numbers as numbers."""
    counts = {"seed", "probes", "usable", "rejected"}
    numeric = {"cad_deviation_mm", "rms_mm", "floor_mm", "residual_mm", "condition", "wall_s"}
    numeric |= {"model_floor_mm", "gls_floor_mm", "gls_noisy_floor_mm"}
    numeric |= {"cad_floor_mm", "total_floor_mm"}
    numeric |= {"bound_mm", "linear_bound_mm", "bootstrap_mm", "offset_mm", "calibration"}
    numeric |= {"stiff_disagreement_mm", "stiff_disagreement_limit_mm", "stiff_shift_mm"}
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            for key in (numeric | counts) & set(row):
                if row[key] in ("", "None"):
                    row[key] = None
                else:
                    row[key] = int(row[key]) if key in counts else float(row[key])
            if "trusted" in row:
                row["trusted"] = row["trusted"] == "True"
            rows.append(row)
    return rows


def run_key(r):
    """What names one run of the benchmark: (organ, noise, seed, registration,
    CAD deviation)."""
    return (r["organ"], r["noise"], int(r["seed"]), r["registration"], r["cad_deviation_mm"])


def join_parts(paths):
    """The runs of several earlier CSVs (a benchmark's parts), in order.

    Raises:
        ValueError: a run (organ, noise, seed, registration, CAD deviation)
            in two of them, or a file with no runs.
    """
    rows, seen = [], {}
    for path in paths:
        part = _read_rows(path)
        if not part:
            raise ValueError(f"{path} holds no runs")
        for r in part:
            key = run_key(r)
            if key in seen:
                raise ValueError(
                    f"{r['organ']} {r['noise']} seed {r['seed']} {r['registration']} at "
                    f"{r['cad_deviation_mm']} mm is in both {seen[key]} and {path}: give each "
                    "run's part once"
                )
            seen[key] = path
        rows.extend(part)
    return rows


def add_model_floors(rows):
    """Each deviating-CAD row's ``model_error_floor``, computed anew (once a draw)."""
    cache = {}
    for r in rows:
        if r["registration"] == "session" or not r.get("cad_deviation_mm"):
            continue
        key = (r["organ"], int(r["seed"]), float(r["cad_deviation_mm"]))
        if key not in cache:
            cache[key] = model_error_floor(*key)
        r["model_floor_mm"] = cache[key]
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scenarios", nargs="+")
    parser.add_argument("--noises", nargs="+", default=list(NOISES), choices=list(NOISES))
    parser.add_argument("--out", default="analysis/registration")
    parser.add_argument(
        "--logs",
        metavar="DIR",
        help="write each session's probe log here (default: OUT/logs)",
    )
    parser.add_argument(
        "--from-logs",
        metavar="DIR",
        help="no sessions: register the logs of an earlier run again (its session rows "
        "from DIR/sessions.csv)",
    )
    parser.add_argument(
        "--stated-floor",
        action="store_true",
        help="also the stated-error floors of each deviating CAD model (a generalized "
        "multi-start on a dense grid of the true surface, its touches exact and at the "
        "session's own scatter: about 2 min an organ, noise and seed)",
    )
    parser.add_argument(
        "--floors-from",
        metavar="CSV",
        help="the stated-error floors of an earlier run's CSV (of the same sessions) where "
        "this run computes none: they depend on the organ, the deviating model and the "
        "session's scatter, not on the registration's uncertainty",
    )
    parser.add_argument(
        "--table-from",
        metavar="CSV",
        nargs="+",
        help="no sessions: the table of earlier runs' CSVs, with the CAD-error floors added "
        "(several: the parts of one benchmark run a slice at a time, each with --scenarios, "
        "--noises or --first-seed and its own --out)",
    )
    args = parser.parse_args(argv)
    if args.table_from:
        try:
            rows = join_parts(args.table_from)
        except ValueError as err:
            parser.error(str(err))
        rows = add_model_floors(rows)
        seeds = sorted({int(r["seed"]) for r in rows})
        names = list(dict.fromkeys(r["organ"] for r in rows))
        header = (
            f"Registration on {len(names)} organs, poses drawn per seed (seeds {seeds[0]}-"
            f"{seeds[-1]}), quasistatic EI sessions (table from {', '.join(args.table_from)})."
        )
        return _write(args.out, rows, header)
    from models.scenarios import scenario_names

    names = args.scenarios or scenario_names(SCENARIOS_FILE)
    problems = _unloadable(names)
    if problems:
        # Before any session: a missing mesh would otherwise fail each of
        # that organ's sessions, minutes in, as a "failed" row.
        print(
            "error: " + "; ".join(problems) + ". Leave those organs out (--scenarios with the "
            "others), or put the data where the scenario's mesh_file says",
            file=sys.stderr,
        )
        return 2
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    logs = args.from_logs or args.logs or os.path.join(args.out, "logs")
    os.makedirs(logs, exist_ok=True)
    tasks = [
        (n, noise, seed, logs, args.stated_floor)
        for n in names
        for noise in args.noises
        for seed in seeds
    ]
    t0 = time.perf_counter()
    rows = []
    sessions = []
    if args.from_logs:
        sessions = [
            r
            for r in _read_rows(os.path.join(logs, "sessions.csv"))
            if (r["organ"], r["noise"], int(r["seed"])) in {t[:3] for t in tasks}
        ]
    work = reregister_log if args.from_logs else one_session
    with ProcessPoolExecutor(args.workers) as pool:
        for k, result in enumerate(pool.map(work, tasks), 1):
            rows.extend(result)
            r = result[0]
            if not args.from_logs:
                sessions.append(r)
            rms = "failed" if r["rms_mm"] is None else f"{r['rms_mm']:.2f} mm"
            print(
                f"[{k}/{len(tasks)} {time.perf_counter() - t0:.0f} s] {r['organ']} "
                f"{r['noise']} seed {r['seed']}: {r['registration']} {rms}",
                flush=True,
            )
    if args.from_logs:
        rows = sessions + rows
        header = (
            f"Registration on {len(names)} organs, poses drawn per seed (seeds "
            f"{seeds.start}-{seeds.stop - 1}), the quasistatic EI sessions' logs of {logs} "
            f"registered again in {time.perf_counter() - t0:.0f} s on {args.workers} workers."
        )
    else:
        _write_csv(os.path.join(logs, "sessions.csv"), sessions)
        header = (
            f"Registration on {len(names)} organs, poses drawn per seed (seeds {seeds.start}-"
            f"{seeds.stop - 1}), quasistatic EI sessions; {len(tasks)} sessions in "
            f"{time.perf_counter() - t0:.0f} s on {args.workers} workers."
        )
    if args.floors_from:
        taken = take_floors(rows, _read_rows(args.floors_from))
        header += f" The stated-error floors of {taken} runs from {args.floors_from}."
    return _write(args.out, rows, header)


def _unloadable(names):
    """What is wrong with each benchmark scenario that does not load (its
    organ's mesh file missing, a field out of range), as ``ScenarioError`` says."""
    from models.errors import ScenarioError
    from models.scenarios import load_scenario

    problems = []
    for name in names:
        try:
            load_scenario(f"{SCENARIOS_FILE}:{name}")
        except ScenarioError as err:
            problems.append(str(err))
    return problems


def _write_csv(path, rows):
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def take_floors(rows, earlier):
    """Each run's stated-error floors from the same run of ``earlier`` rows
    (organ, noise, seed, registration, CAD deviation), where it has none.

    Returns:
        How many runs took them.
    """
    keys = ("gls_floor_mm", "gls_noisy_floor_mm")
    floors = {run_key(r): r for r in earlier if any(r.get(k) is not None for k in keys)}
    taken = 0
    for r in rows:
        source = floors.get(run_key(r))
        if source is None or any(r.get(k) is not None for k in keys):
            continue
        for k in keys:
            r[k] = source.get(k)
        taken += 1
    return taken


def _share_gls_floors(rows):
    """Each noisy run's stated-error floor from its noise-free twin (the same
    organ, seed and deviation: the same pose and CAD model)."""
    floors = {
        (r["organ"], int(r["seed"]), r["cad_deviation_mm"]): r.get("gls_floor_mm")
        for r in rows
        if r["noise"] == "none" and r.get("gls_floor_mm") is not None
    }
    for r in rows:
        if r.get("cad_deviation_mm") and r.get("gls_floor_mm") is None:
            r["gls_floor_mm"] = floors.get((r["organ"], int(r["seed"]), r["cad_deviation_mm"]))
    return rows


def _write(out, rows, header):
    _share_gls_floors(rows)
    os.makedirs(out, exist_ok=True)
    stem = os.path.join(out, "generalization")
    _write_csv(stem + ".csv", rows)
    text = f"{header}\n\n{FLOOR_NOTE}\n\n{summarize(rows)}\n"
    with open(stem + ".md", "w") as f:
        f.write(text)
    print(text)
    print(f"wrote {stem}.csv and {stem}.md")
    return 0


FLOOR_NOTE = (
    "RMS/floor: against the predicted floor, of the touches' noise and, with a deviating CAD "
    "model, of its stated error (each such registration is told the model's RMS error along "
    "its normals over the organ and the wavelengths of the deviation: CadError). CAD-error "
    "floor: the true surface under the ROI (no noise, no probe) registered to the deviating "
    "CAD model from the true pose (model_error_floor): what the model's error alone costs a "
    "rigid registration there by ordinary least squares. Stated-error floor: the same grid "
    "registered as the robust method does with the error stated (generalized least squares, "
    f"a multi-start about the true pose), {GLS_FLOOR_GRID_N} x {GLS_FLOOR_GRID_N} touches "
    "and exact: what the best use of "
    "the statement leaves when the touches are many and nothing else is wrong. Stated-error "
    "floor, the session's touches: the same on a grid of about as many touches as the "
    "session's usable probes, each moved along its normal by white noise of the session's "
    f"own scatter (its residual against the exact model; the median of {GLS_FLOOR_DRAWS} "
    "draws): the floor a "
    "session's probes can be held to, had they covered the ROI evenly. Predicted CAD floor: "
    "what the stated error "
    "predicts, before "
    "any registration knows the deviation. robust_unstated: the deviating model registered "
    "without the statement, as a user who takes the model as exact would. RMS/noise floor: "
    "against the touches' noise alone (the Cramer-Rao floor of one minimum). Untrusted: the "
    "registration's own flag (TrustLimits: among its reasons, a 90 % bound on the RMS above "
    "1 mm); trusted above 1 mm: runs the flag vouched for whose RMS against the true pose is "
    "above that limit."
)


if __name__ == "__main__":
    raise SystemExit(main())
