"""How accurately the CMU registers, and what limits it: curvature, stiffness, pose.

Prints, on the generated phantom with a 40 mm square ROI over its top and the
paper's 119 probes (19-probe design, then uniform):

1. the condition number of the registration's 6x6 normal matrix and the RMS
   at the paper's Table II pose, noise-free and with the paper's Example 2
   noise, for the phantom and for gentler versions of it (lower lobes);
2. the RMS as the tissue's stiffness falls toward the real silicone's 40 N/m
   (0.1 N force noise against a 3 mm probe's c * 3 mm of signal);
3. the success rate from the identity guess over random poses up to 20
   degrees and 20 mm.

    python -m analysis.registration_accuracy [--trials 40] [--seeds 8]
"""

import argparse
import time

import numpy as np

from models.organs import phantom_organ
from systems.estimation.metrics import registration_rms
from systems.estimation.registration import RegistrationError, cmu_register
from systems.estimation.surface import SurfaceModel
from systems.estimation.synthetic import (
    PAPER_NOISE,
    PAPER_X_CR,
    design_then_uniform,
    random_pose,
    roi_over_apex,
    simulate_probes,
)


def run(surface, X_CR, stiffness, noise, seed, n=119):
    rng = np.random.default_rng(seed)
    targets = design_then_uniform(roi_over_apex(X_CR), n, rng)
    records = simulate_probes(
        surface, X_CR, targets, stiffness, rng=rng, **(PAPER_NOISE if noise else {})
    )
    points = np.vstack([r.positions for r in records if r.status == "ok"])
    try:
        result = cmu_register(surface, records)
    except RegistrationError:
        return np.inf, np.nan
    return registration_rms(result.transform, X_CR, points), result.condition_number


def summary(values):
    v = np.asarray(values) * 1e3
    return f"mean {np.mean(v):.3f}  max {np.max(v):.3f}"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8, help="noise seeds per setting")
    parser.add_argument("--trials", type=int, default=40, help="random poses")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    phantom = SurfaceModel(phantom_organ())

    print("1. Curvature: RMS (mm) at the paper's pose, 500 N/m, identity guess")
    print(f"{'lobes':>7} {'cond':>7}  {'noise-free':<26} {'paper noise':<26}")
    for scale in (1.0, 0.6, 0.3, 0.0):
        surface = phantom if scale == 1.0 else SurfaceModel(phantom_organ(lobe_scale=scale))
        clean = [run(surface, PAPER_X_CR, 500.0, False, s) for s in range(args.seeds)]
        noisy = [run(surface, PAPER_X_CR, 500.0, True, s) for s in range(args.seeds)]
        cond = np.nanmean([c for _, c in noisy])
        print(
            f"{scale:>7.1f} {cond:>7.1f}  {summary([r for r, _ in clean]):<26} "
            f"{summary([r for r, _ in noisy]):<26}"
        )

    print("\n2. Stiffness: RMS (mm) at the paper's pose with the paper's noise")
    for c in (1000.0, 500.0, 300.0, 150.0, 80.0, 40.0):
        noisy = [run(phantom, PAPER_X_CR, c, True, s)[0] for s in range(args.seeds)]
        print(
            f"  {c:>6.0f} N/m  {summary(noisy)}  "
            f"(signal of a 3 mm probe {c * 3e-3:.2f} N against 0.1 N noise)"
        )

    print(f"\n3. Random poses up to 20 deg / 20 mm, identity guess, {args.trials} trials")
    rng = np.random.default_rng(2016)
    poses = [random_pose(rng) for _ in range(args.trials)]
    for noise in (False, True):
        rms = np.array([run(phantom, T, 500.0, noise, k)[0] for k, T in enumerate(poses)])
        label = "paper noise" if noise else "noise-free "
        print(
            f"  {label}: RMS <= 0.5 mm in {np.mean(rms <= 0.5e-3):.0%}, "
            f"<= 1 mm in {np.mean(rms <= 1e-3):.0%} "
            f"(median {np.median(rms) * 1e3:.3f} mm, worst {np.max(rms) * 1e3:.2f} mm)"
        )
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
