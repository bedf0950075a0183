"""Does the prober's noise move the pose as Gaussian touches of the same spread do?

The registration's 90 % bound covers 32 of 40 shared-liver sessions at the
paper's noise where it states 36
(``analysis/registration/touch_bias_drop_shared_liver_paper_seeds*.md``).
This probes one session's targets again under fresh noise draws with the
quasistatic fidelity's own prober. For each draw it prints:

- the full registration's RMS against the true pose;
- a bare least-squares fit from the true pose on the same gated touches,
  with the linear touch bias and no gates or multi-start;
- the touches' residual spread at the true pose after a + beta z;
- the 90th percentile of the same bare fit over Gaussian draws of that
  spread, placed at those touches' closest points with their fitted bias;
- how many of those Gaussian draws reach the bare fit's error.

If the touch errors were the white noise the bound assumes, the last figure
would be spread over (0, 1). Values near 0 say the prober's errors carry
something that Gaussian residuals of the same spread at the same places
do not.

    python -m analysis.bound_diagnosis --logs DIR [--organ shared_liver]
        [--noise paper] [--seed 29] [--draws 6] [--gaussian 24]
"""

import argparse

import numpy as np


def gaussian_tail(surface, X, A, z, points, draws, rng, bias_prior_m=None):
    """Where a bare fit's error falls among Gaussian touches of the same spread.

    Args:
        surface: The CAD ``SurfaceModel``.
        X: 4x4 the true X_CR.
        A: (k, 3) the touches in R, m.
        z: (k,) their touch-bias regressor (``touch_bias_regressor``).
        points: (n, 3) the probed points in R, for the RMS, m.
        draws: How many Gaussian sets of touches.
        rng: A numpy Generator.
        bias_prior_m: The bias term's prior (default the registration's).

    Returns:
        (the bare fit's RMS, the remainder's std, the draws' 90th
        percentile, the share of draws at or above the bare fit's RMS), m.
        The bare fit is least squares from X with the linear touch bias; the
        remainder is the touches' residuals at X less a least-squares
        a + beta z; each draw puts the touches at their closest points on
        the surface, moved along its normals by that a + beta z and white
        noise of the remainder's std, and fits them the same way.
    """
    from systems.estimation import point_to_plane as p2p
    from systems.estimation.metrics import registration_rms
    from systems.estimation.pose import transform_points

    prior = p2p.DEFAULT_TOUCH_BIAS_PRIOR_M if bias_prior_m is None else bias_prior_m
    X_inv = np.linalg.inv(X)

    def bare(touches):
        T = p2p.refine_point_to_plane(
            surface, touches, X, scale=1e-3, robust=False, z=z, bias_prior_m=prior
        )[0]
        return registration_rms(T, X, points)

    error = bare(A)
    Q, n, r = p2p.point_to_plane_residuals(surface, A, X)
    M = np.c_[np.ones_like(z), z]
    fitted = M @ np.linalg.lstsq(M, r, rcond=None)[0]
    sigma = float(np.std(r - fitted))
    C = surface.closest(Q)[0]
    mc = np.array(
        [
            bare(
                transform_points(
                    X_inv, C + n * (fitted + sigma * rng.standard_normal(len(A)))[:, None]
                )
            )
            for _ in range(draws)
        ]
    )
    return error, sigma, float(np.percentile(mc, 90)), float(np.mean(mc >= error))


def diagnose(logs, organ, noise, seed, draws, gaussian, first_noise_seed=1000):
    """One row per draw: (full RMS mm, bare RMS mm, remainder std mm, Gaussian p90 mm, P(>=))."""
    from analysis.touch_bias_reprobe import reprobe
    from systems.estimation.loop import distinct, is_usable
    from systems.estimation.metrics import registration_rms

    surface, X, out = reprobe(logs, organ, noise, seed, draws, first_noise_seed)
    rows = []
    for d, draw in enumerate(out):
        # The RMS over the usable records' points, as the registration benchmark's.
        records = distinct([r for r in draw["records"] if is_usable(r)])
        points = np.vstack([r.positions for r in records])
        error, sigma, p90, share = gaussian_tail(
            surface,
            X,
            draw["touches"],
            draw["z"],
            points,
            gaussian,
            np.random.default_rng([seed, d]),
        )
        rows.append(
            (
                registration_rms(draw["transform"], X, points) * 1e3,
                error * 1e3,
                sigma * 1e3,
                p90 * 1e3,
                share,
            )
        )
        print(
            f"draw {d}: full {rows[-1][0]:.2f} mm, bare {rows[-1][1]:.2f} mm, remainder "
            f"{rows[-1][2]:.3f} mm, Gaussian p90 {rows[-1][3]:.2f} mm, P(>=) {rows[-1][4]:.2f}",
            flush=True,
        )
    return rows


def main(argv=None):
    from analysis.provenance import emit, short_commit

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", required=True, help="a benchmark run's session logs")
    parser.add_argument("--organ", default="shared_liver")
    parser.add_argument("--noise", default="paper")
    parser.add_argument("--seed", type=int, default=29)
    parser.add_argument("--draws", type=int, default=6)
    parser.add_argument("--gaussian", type=int, default=24)
    parser.add_argument("--out", help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    rows = diagnose(args.logs, args.organ, args.noise, args.seed, args.draws, args.gaussian)
    lines = [
        f"At {short_commit()}: `python -m analysis.bound_diagnosis --organ {args.organ} "
        f"--noise {args.noise} --seed {args.seed} --draws {args.draws} --gaussian "
        f"{args.gaussian}` (the session's targets probed again under fresh noise).",
        "",
        "| draw | full registration RMS mm | bare fit from the truth mm | remainder std mm | "
        "Gaussian p90 mm | P(Gaussian >= bare) |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {d} | {a:.2f} | {b:.2f} | {c:.3f} | {p:.2f} | {q:.2f} |"
        for d, (a, b, c, p, q) in enumerate(rows)
    ]
    emit(lines, args.out)


if __name__ == "__main__":
    main()
