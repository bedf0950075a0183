"""What leaving the stiff touches out buys when the touch-bias model's test rejects it.

``registration.register`` tests its touch-bias model (the fit without the
touches stiffer than e times the median against the fit of all; Hausman
1978) and, when the test rejects, reports the fit without them
(``drop_stiff_on_disagreement``). This registers the session logs of
``analysis.registration_generalization`` again from the paper's guess, with
the drop and without it, against the seed's true pose, and prints per run
the RMS, the predicted floor, their ratio, the trust flag and the 90 %
bound, then per setting the median, 90th percentile and maximum RMS, the
ratio's median and 90th percentile (issue 15's targets: 1.5x and 2.5x at
the paper's noise), how many runs are vouched for, how many of those are
above 1 mm, and how many the bound covers.

``--compare normals`` compares, the same way, the CAD surface's triangle
normals (the registration's) against vertex normals blended over the
triangle (``SurfaceModel(smooth_normals=True)``), both with the drop: on a
coarse CAD mesh (the shared liver's edges are 6.6 mm at the median) the
point-to-plane cost of face normals turns at the edges, and this measures
whether that is what moves the pose.

    python -m analysis.touch_bias_drop --logs DIR [--organ shared_liver]
        [--noise paper] [--compare drop|normals] [--out FILE.md]
"""

import argparse
import glob
import os
import re

import numpy as np

from analysis.provenance import emit, short_commit

# The settings each comparison registers every log with, by name:
# (drop_stiff_on_disagreement, the CAD surface's smooth_normals).
COMPARISONS = {
    "drop": (("without the drop", (False, False)), ("with the drop", (True, False))),
    "normals": (("face normals", (True, False)), ("blended vertex normals", (True, True))),
}
SETTINGS = COMPARISONS["drop"]


def register_log(path, organ, noise, seed, settings=SETTINGS):
    """[(rms mm, floor mm, trusted, bound mm)], one per setting of ``settings``."""
    from analysis.registration_generalization import _drawn
    from models.cad import cad_model
    from models.scenarios import X_CR
    from systems.estimation.loop import distinct, is_usable
    from systems.estimation.metrics import registration_rms
    from systems.estimation.probe_log import read_probe_log
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel

    scenario, mesh = _drawn(organ, noise, seed)
    records = distinct([r for r in read_probe_log(path) if is_usable(r)])
    X = np.asarray(X_CR(scenario))
    points = np.vstack([r.positions for r in records])
    cad = cad_model(mesh, scenario.cad, seed)
    surfaces = {}
    out = []
    for _, (drop, smooth) in settings:
        if smooth not in surfaces:
            surfaces[smooth] = SurfaceModel(cad, smooth_normals=smooth)
        result = register(surfaces[smooth], records, drop_stiff_on_disagreement=drop)
        u = result.uncertainty
        out.append(
            (
                registration_rms(result.transform, X, points) * 1e3,
                float(np.hypot(u.floor_rms_m, u.cad_floor_rms_m)) * 1e3,
                bool(u.trusted),
                u.rms_bound_m * 1e3,
            )
        )
    return out


def summary(runs, limit_mm=1.0):
    """One setting's figures over its runs [(rms, floor, trusted, bound)] (mm)."""
    rms = np.array([r[0] for r in runs])
    ratio = rms / np.array([r[1] for r in runs])
    trusted = np.array([r[2] for r in runs])
    bound = np.array([r[3] for r in runs])
    return {
        "runs": len(runs),
        "median_mm": float(np.median(rms)),
        "p90_mm": float(np.percentile(rms, 90)),
        "max_mm": float(rms.max()),
        "ratio_median": float(np.median(ratio)),
        "ratio_p90": float(np.percentile(ratio, 90)),
        "trusted": int(trusted.sum()),
        "trusted_above": int((trusted & (rms > limit_mm)).sum()),
        "covered": int((rms <= bound).sum()),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", required=True, help="a benchmark run's session logs")
    parser.add_argument("--organ", default="shared_liver")
    parser.add_argument("--noise", default="paper")
    parser.add_argument("--compare", choices=sorted(COMPARISONS), default="drop")
    parser.add_argument("--out", help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    settings = COMPARISONS[args.compare]
    pattern = os.path.join(args.logs, f"{args.organ}__{args.noise}__s*.csv")
    paths = sorted(glob.glob(pattern), key=lambda p: int(re.search(r"__s(\d+)\.csv$", p)[1]))
    if not paths:
        parser.error(f"no session log matches {pattern}")
    lines = [
        f"At {short_commit()}: `python -m analysis.touch_bias_drop --logs DIR --organ "
        f"{args.organ} --noise {args.noise} --compare {args.compare}` on {len(paths)} "
        "session logs (each registered again from the paper's guess, against the seed's "
        "true pose).",
        "",
        "| seed | "
        + " | ".join(f"{name}: RMS mm, RMS/floor, trusted, 90 % bound mm" for name, _ in settings)
        + " |",
        "|---|---|---|",
    ]
    runs = {name: [] for name, _ in settings}
    for path in paths:
        seed = int(re.search(r"__s(\d+)\.csv$", path)[1])
        cells = []
        for (name, _), r in zip(
            settings, register_log(path, args.organ, args.noise, seed, settings), strict=True
        ):
            runs[name].append(r)
            cells.append(f"{r[0]:.2f}, {r[0] / r[1]:.2f}, {'yes' if r[2] else 'no'}, {r[3]:.2f}")
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    lines += [
        "",
        "| setting | runs | median RMS mm | 90th pct | max | median RMS/floor | 90th pct "
        "RMS/floor | trusted | trusted above 1 mm | within the 90 % bound |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, _ in settings:
        s = summary(runs[name])
        lines.append(
            f"| {name} | {s['runs']} | {s['median_mm']:.2f} | {s['p90_mm']:.2f} | "
            f"{s['max_mm']:.2f} | {s['ratio_median']:.2f} | {s['ratio_p90']:.2f} | "
            f"{s['trusted']} | {s['trusted_above']} | {s['covered']}/{s['runs']} |"
        )
    emit(lines, args.out)


if __name__ == "__main__":
    main()
