"""What part of a session's touch error is systematic, and what it costs the pose.

The registration's touch-bias model (``point_to_plane.touch_bias_regressor``)
takes each touch's error along the normal as linear in its log stiffness
plus white noise. This tests that model on one session of
``analysis.registration_generalization``. It probes the session's own
targets again under fresh sensor-noise draws, with the prober of the
quasistatic fidelity. For each probe found in every draw, its residual at
the true pose is averaged over the draws: that mean is the probe's
systematic error, and the spread about it is its noise.

It prints:

- the systematic part's RMS, its correlation with log stiffness, and its
  means over deciles of log stiffness (a linear model is a straight line
  there);
- how far the systematic part alone moves a fit from the true pose, with
  the bias term and without it;
- each draw's registration against the true pose and its predicted floor.

On the shared liver at the paper's noise (seed 0, 6 draws, the logs of
``generalization_seeds0-19``) the stiffest decile read 1.0 mm deep, about
its tumour's burial depth, and the soft touches 0.04-0.10 mm high; the
systematic part correlated -0.97 with log stiffness, and with the bias
fitted it alone still moved the pose 0.72 mm (6.3 mm without the term).

    python -m analysis.touch_bias_reprobe --logs DIR --organ shared_liver \\
        [--noise paper] [--seed 0] [--draws 6]
"""

import argparse
import time

import numpy as np


def systematic_part(draws):
    """Each probe's mean residual over the draws that all found it, and the spread.

    Args:
        draws: [{probe id: residual, m}], one dict per draw.

    Returns:
        (ids, mean (n,), standard deviation (n,)) over the probes present in
        every draw, ids ascending; the standard deviation is the sample one
        (n - 1), NaN with a single draw.
    """
    if not draws:
        raise ValueError("systematic_part needs at least one draw")
    ids = sorted(set.intersection(*[set(d) for d in draws]))
    R = np.array([[d[i] for i in ids] for d in draws], dtype=float).reshape(len(draws), len(ids))
    std = R.std(axis=0, ddof=1) if len(draws) > 1 else np.full(len(ids), np.nan)
    return ids, R.mean(axis=0), std


def decile_means(z, values, bins=10):
    """The means of ``values`` over ``bins`` equal-count bins of ``z``:
    [(mean z, mean value, n)]."""
    order = np.argsort(z)
    return [
        (float(np.mean(z[b])), float(np.mean(values[b])), len(b))
        for b in np.array_split(order, min(bins, len(order)))
        if len(b)
    ]


def reprobe(logs, organ, noise, seed, draws, first_noise_seed=1000):
    """The draws of one session's targets: per draw its records, the touches
    (R), their residuals at the true pose, stiffnesses and touch-bias
    regressor, the registration's transform, RMS and floor."""
    from analysis.registration_generalization import _drawn, log_path
    from diagrams.station import QuasistaticScenarioProber
    from models.cad import cad_model
    from models.scenarios import X_CR
    from systems.estimation import point_to_plane as p2p
    from systems.estimation.metrics import registration_rms
    from systems.estimation.probe_log import read_probe_log
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel

    scenario, mesh = _drawn(organ, noise, seed)
    session = read_probe_log(log_path(logs, organ, noise, seed))
    prober, _, _ = QuasistaticScenarioProber(scenario, mesh)
    X = np.asarray(X_CR(scenario))
    surface = SurfaceModel(cad_model(mesh, scenario.cad, seed))
    out = []
    for d in range(draws):
        t0 = time.perf_counter()
        rng = np.random.default_rng(first_noise_seed + d)
        records = [prober.probe(r.target, r.probe_id, rng) for r in session]
        points = np.vstack([r.positions for r in records if r.n_samples])
        result = register(surface, records, limits=p2p.TrustLimits(bootstrap_draws=0))
        touches, _ = p2p.gate_probes(records)
        A = np.array([t.point for t in touches])
        residuals = p2p.point_to_plane_residuals(surface, A, X)[2]
        out.append(
            {
                "records": records,
                "ids": [t.probe_id for t in touches],
                "touches": A,
                "residuals": residuals,
                "stiffness": np.array([t.stiffness for t in touches]),
                "z": p2p.touch_bias_regressor(touches),
                "transform": result.transform,
                "rms_mm": registration_rms(result.transform, X, points) * 1e3,
                "floor_mm": result.uncertainty.floor_rms_m * 1e3,
                "wall_s": time.perf_counter() - t0,
            }
        )
    return surface, X, out


def pose_shift(surface, X, touches, systematic, z):
    """How far the systematic part alone moves a fit from the true pose, mm:
    (without the bias term, with it). The touches are put on the surface at
    the truth, moved along its normals by ``systematic``, and fitted from X."""
    from systems.estimation import point_to_plane as p2p
    from systems.estimation.constants import DEFAULT_TOUCH_BIAS_PRIOR_M
    from systems.estimation.metrics import registration_rms
    from systems.estimation.pose import transform_points

    Q, n, _ = p2p.point_to_plane_residuals(surface, touches, X)
    on = transform_points(np.linalg.inv(X), surface.closest(Q)[0])
    moved = on + (n @ X[:3, :3]) * np.asarray(systematic)[:, None]
    shifts = []
    for zz in (None, z):
        prior = DEFAULT_TOUCH_BIAS_PRIOR_M if zz is not None else None
        T = p2p.refine_point_to_plane(surface, moved, X, robust=False, z=zz, bias_prior_m=prior)[0]
        shifts.append(registration_rms(T, X, touches) * 1e3)
    return tuple(shifts)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", required=True, help="a benchmark run's session logs")
    parser.add_argument("--organ", required=True)
    parser.add_argument("--noise", default="paper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--draws", type=int, default=6)
    args = parser.parse_args(argv)
    if args.draws < 2:
        parser.error(f"--draws {args.draws}: at least 2 (the systematic part is a mean over them)")
    surface, X, out = reprobe(args.logs, args.organ, args.noise, args.seed, args.draws)
    ids, mean, std = systematic_part(
        [dict(zip(o["ids"], o["residuals"], strict=True)) for o in out]
    )

    def aligned(key):
        # Each draw's values of ``key`` for the probes in ``ids``, in that order.
        rows = []
        for o in out:
            at = {i: k for k, i in enumerate(o["ids"])}
            rows.append(o[key][[at[i] for i in ids]])
        return np.array(rows)

    touches = aligned("touches").mean(axis=0)
    log_k = np.log(aligned("stiffness")).mean(axis=0)
    z = log_k - np.median(log_k)
    plain, with_bias = pose_shift(surface, X, touches, mean, z)
    print(
        f"{args.organ} {args.noise} seed {args.seed}: {args.draws} draws, {len(ids)} probes "
        "in all; "
        f"systematic part RMS {np.sqrt(np.mean(mean**2)) * 1e3:.3f} mm, its noise (median std) "
        f"{np.median(std) * 1e3:.3f} mm, correlation with log stiffness "
        f"{np.corrcoef(mean, z)[0, 1]:+.2f}"
    )
    print("log stiffness less the median, mean residual at the truth (mm), probes:")
    for zm, rm, n in decile_means(z, mean):
        print(f"  {zm:+.2f}  {rm * 1e3:+.3f}  ({n})")
    print(
        f"the systematic part alone moves a fit from the truth {plain:.2f} mm without the "
        f"bias term, {with_bias:.2f} mm with it"
    )
    for d, o in enumerate(out):
        print(
            f"draw {d}: registration {o['rms_mm']:.2f} mm, floor {o['floor_mm']:.2f} mm "
            f"({o['wall_s']:.0f} s)"
        )


if __name__ == "__main__":
    main()
