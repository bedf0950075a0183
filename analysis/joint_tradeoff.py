"""The joint strategy's trade-off, on synthetic probing of the phantom (no Drake).

Each variant runs the palpation loop (``PalpationLoop``) for 19 + 60 probes
on the phantom at the paper's Table II pose, probed by the linear
local-deformation model with Example 2's noise
(``systems.estimation.synthetic``), over seeds: the level set alone (lse),
the joint strategy with a share of the probes for the registration
(``JointStrategy(pose_fraction=...)``, 0.25 is the default), and every probe
for the registration (fraction 1). Printed per variant: the registration
RMS at the end over a fixed set of points (the surface under a 20 x 20
grid of the ROI, so that the variants are scored on the same points, not
on the ones each probed) and the stiff-region IoU, mean over the seeds.

    python -m analysis.joint_tradeoff [--seeds 14] [--probes 79]
        [--fractions 0 0.25 0.5 1] [--out analysis/strategies]
"""

import argparse
import functools
import os
import time

import numpy as np


@functools.cache
def _phantom():
    """The phantom's CAD surface, made once for all the runs."""
    from models.organs import phantom_organ
    from systems.estimation.surface import SurfaceModel

    return SurfaceModel(phantom_organ())


def run(fraction, seed, n_probes):
    from systems.estimation.acquisition import JointStrategy
    from systems.estimation.loop import EstimatorConfig, PalpationLoop
    from systems.estimation.metrics import map_metrics, registration_rms
    from systems.estimation.pose import invert, transform_points
    from systems.estimation.synthetic import (
        PAPER_NOISE,
        PAPER_X_CR,
        artery_stiffness,
        probe_where_aimed,
        roi_over_apex,
        surface_below,
    )

    surface = _phantom()
    roi = roi_over_apex(PAPER_X_CR)
    config = EstimatorConfig(strategy="joint")
    loop = PalpationLoop(
        roi,
        surface=surface,
        config=config,
        seed=seed,
        strategy=JointStrategy(pose_fraction=fraction),
    )
    rng = np.random.default_rng(seed)
    probe_where_aimed(loop, surface, PAPER_X_CR, n_probes, artery_stiffness, rng, PAPER_NOISE)
    hits, _, hit = surface_below(surface, PAPER_X_CR, roi.grid(n=20))
    common = transform_points(invert(PAPER_X_CR), hits[hit])
    rms = registration_rms(loop.final_registration()[0].transform, PAPER_X_CR, common)
    grid = loop.planner.candidates
    on, _, over = surface_below(surface, PAPER_X_CR, grid)
    iou = map_metrics(loop.stiffness_map()[0][over], artery_stiffness(on[over])).iou
    return rms, iou


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=14)
    parser.add_argument("--probes", type=int, default=79)
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.25, 0.5, 1.0])
    parser.add_argument("--out", default="analysis/strategies")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    lines = [
        f"Synthetic probing of the phantom, Example 2's noise, {args.probes} probes, seeds "
        f"0-{args.seeds - 1}; registration RMS over the surface under the ROI (the same "
        "points for every variant).",
        "",
        "| share of probes for the registration | mean RMS (mm) | median RMS | mean IoU |",
        "|---|---|---|---|",
    ]
    for fraction in args.fractions:
        rms, iou = np.array([run(fraction, s, args.probes) for s in range(args.seeds)]).T
        lines.append(
            f"| {fraction:g}{' (lse)' if fraction == 0 else ''} | {rms.mean() * 1e3:.3f} "
            f"| {np.median(rms) * 1e3:.3f} | {iou.mean():.2f} |"
        )
        print(lines[-1], flush=True)
    text = "\n".join(lines) + f"\n\n{time.perf_counter() - t0:.0f} s.\n"
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "joint_tradeoff.md")
    with open(path, "w") as f:
        f.write(text)
    print(text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
