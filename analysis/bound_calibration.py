"""Calibrating the registration's 90 % bound on sessions, and checking it on others.

The bound (``PoseUncertainty.rms_bound_m``) comes from a model of the
touches: white Gaussian noise along the normals, a touch bias linear in log
stiffness, a stated CAD error's stationary field. A session's touches are not
quite that, and on held-out session logs the bound covered fewer runs than it
claims. This takes the runs of ``analysis.registration_generalization``
(their CSVs) and

1. from the calibration runs, the split-conformal factor (Vovk, Gammerman
   and Shafer 2005; Angelopoulos and Bates 2023): the score of a run is its
   true RMS over the model's bound, and the factor is the
   ``conformal_quantile`` of the scores at the bound's confidence, one for
   registrations to the exact CAD model (``TrustLimits.calibration``) and
   one with a CAD error stated (``calibration_stated``);
2. on the check runs (other seeds), per condition, how many the model's
   bound covers and how many the calibrated one does, and how many runs
   each vouches for above the trust limit.

The calibrated bound of a run is the factor times the model's (the bound
in the CSV over the factor it was made with, its ``calibration`` column, 1
when absent). A run is flagged by its bound when that exceeds the trust
limit, and by nothing else the factor touches, so the check's counts are
what the registration reports with the factor, not an estimate of it.

    python -m analysis.bound_calibration --calibrate CSV [CSV ...] \\
        [--check CSV ...] [--noise paper] [--out FILE.md]
"""

import argparse
import sys

import numpy as np

from analysis.provenance import emit, short_commit

# The rows calibrated, and the factor each sets: the robust registration to
# the exact model, and to a deviating one with its error stated.
EXACT, STATED = "calibration", "calibration_stated"


def kind(row):
    """Which factor a registration row takes (None: neither; the paper's CMU,
    the in-session row that repeats the exact one, a deviating model whose
    error was not stated)."""
    if row["registration"] != "robust" or row.get("rms_mm") is None:
        return None
    if row.get("bound_mm") is None:
        return None
    return STATED if row["cad_deviation_mm"] else EXACT


def model_bound(row):
    """The model's own bound of a row, mm: its bound over the factor it was made with."""
    return row["bound_mm"] / (row.get("calibration") or 1.0)


def scores(rows, noise=None):
    """{factor name: the runs' true RMS over their model's bound}."""
    out = {EXACT: [], STATED: []}
    for r in rows:
        k = kind(r)
        if k is not None and (noise is None or r["noise"] == noise):
            out[k].append(r["rms_mm"] / model_bound(r))
    return {k: np.array(v) for k, v in out.items()}


def factors(rows, confidence, noise=None):
    """{factor name: (its split-conformal value, at least 1; the runs it took)}.

    Raises:
        ValueError: no calibration run of a kind.
    """
    from systems.estimation.statistics import conformal_quantile

    out = {}
    for k, s in scores(rows, noise).items():
        if not s.size:
            raise ValueError(
                f"no calibration run for {k} (robust registrations "
                + (
                    "to a deviating CAD model with its error stated"
                    if k == STATED
                    else "to the exact CAD model"
                )
                + (f" at noise {noise!r}" if noise else "")
                + "): give the CSVs of runs that hold them"
            )
        out[k] = (max(conformal_quantile(s, confidence), 1.0), int(s.size))
    return out


def check(rows, chosen, max_rms_mm):
    """Per condition (noise, CAD deviation) of the check runs: (runs, covered by
    the model's bound, by the calibrated one, vouched for above the limit by
    each (the model's None when a run was made with a factor), median model
    bound mm, median calibrated bound mm).

    Raises:
        ValueError: a run made with a wider factor than the one checked.
    """
    table = {}
    for r in rows:
        k = kind(r)
        if k is None:
            continue
        bound = model_bound(r)
        c = chosen[k]
        made_with = r.get("calibration") or 1.0
        if c < made_with:
            # A run flagged by its wider bound alone could be trusted at c:
            # the CSV cannot say.
            raise ValueError(
                f"{r['organ']} {r['noise']} seed {r['seed']} was registered with a factor "
                f"{made_with:g}, above the {c:g} checked: its flag at {c:g} is not in the CSV. "
                "Check runs made with the model's bound (TrustLimits(calibration=1.0, "
                "calibration_stated=1.0)) or a factor no larger"
            )
        # A wider bound only flags more: a run flagged stays flagged, and one
        # trusted stays so while its widened bound is within the limit. The
        # model's own flag is known only for runs made with it.
        trusted_model = r["trusted"] if made_with == 1.0 else None
        trusted_calibrated = bool(r["trusted"]) and c * bound <= max_rms_mm
        key = (r["noise"], r["cad_deviation_mm"])
        t = table.setdefault(
            key,
            dict(
                runs=0,
                model=0,
                calibrated=0,
                vouched_model=0,
                vouched_calibrated=0,
                bounds=[],
                organs={},
            ),
        )
        t["runs"] += 1
        t["model"] += r["rms_mm"] <= bound
        t["calibrated"] += r["rms_mm"] <= c * bound
        above = r["rms_mm"] > max_rms_mm
        if trusted_model is None or t["vouched_model"] is None:
            t["vouched_model"] = None
        else:
            t["vouched_model"] += trusted_model and above
        t["vouched_calibrated"] += trusted_calibrated and above
        t["bounds"].append(bound)
        per = t["organs"].setdefault(r["organ"], [0, 0, 0])
        per[0] += 1
        per[1] += r["rms_mm"] <= bound
        per[2] += r["rms_mm"] <= c * bound
    return table


def report(calibration_rows, check_rows, confidence, max_rms_mm, noise, sources):
    """The markdown lines: the factors, then the check's table."""
    chosen = factors(calibration_rows, confidence, noise)
    seeds = sorted({int(r["seed"]) for r in calibration_rows})
    lines = [
        f"Made at {short_commit()}: python -m analysis.bound_calibration "
        f"--calibrate {' '.join(sources['calibrate'])}"
        + (f" --check {' '.join(sources['check'])}" if sources["check"] else "")
        + (f" --noise {noise}" if noise else ""),
        "",
        f"Calibration runs: seeds {seeds[0]}-{seeds[-1]}, "
        f"{len({r['organ'] for r in calibration_rows})} organs"
        + (f", noise {noise}" if noise else "")
        + f". Split-conformal factors at {confidence:.0%} (the ceil((n + 1) q)-th smallest "
        "true RMS over the model's bound, at least 1):",
        "",
        "| factor | runs | value |",
        "|---|---|---|",
    ]
    for k, (value, n) in chosen.items():
        lines.append(f"| {k} | {n} | {value:.3f} |")
    if check_rows:
        seeds = sorted({int(r["seed"]) for r in check_rows})
        c = {k: v[0] for k, v in chosen.items()}
        lines += [
            "",
            f"Check runs: seeds {seeds[0]}-{seeds[-1]} (none of them calibrated on), "
            f"{len({r['organ'] for r in check_rows})} organs. Within the bound: the share of "
            f"runs whose true RMS is at most it ({confidence:.0%} claimed); vouched above "
            f"{max_rms_mm:g} mm: trusted runs whose true RMS is above the trust limit.",
            "",
            "| noise | CAD dev. (mm) | runs | within the model's bound | within the calibrated "
            f"bound | vouched above {max_rms_mm:g} mm, model | ..., calibrated | median model "
            "bound (mm) | median calibrated bound (mm) | within, per organ: model / calibrated |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        table = check(check_rows, c, max_rms_mm)
        for (noise_name, dev), t in sorted(table.items()):
            factor = c[STATED if dev else EXACT]
            per = ", ".join(f"{o} {a[1]}/{a[2]} of {a[0]}" for o, a in t["organs"].items())
            lines.append(
                f"| {noise_name} | {dev:g} | {t['runs']} | {t['model']}/{t['runs']} "
                f"({t['model'] / t['runs']:.2f}) | {t['calibrated']}/{t['runs']} "
                f"({t['calibrated'] / t['runs']:.2f}) "
                f"| {'-' if t['vouched_model'] is None else t['vouched_model']} "
                f"| {t['vouched_calibrated']} | {np.median(t['bounds']):.2f} "
                f"| {factor * np.median(t['bounds']):.2f} | {per} |"
            )
    return lines


def main(argv=None):
    from analysis.registration_generalization import join_parts
    from systems.estimation.point_to_plane import TrustLimits

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calibrate", nargs="+", required=True, metavar="CSV")
    parser.add_argument("--check", nargs="*", default=[], metavar="CSV")
    parser.add_argument(
        "--noise",
        help="calibrate on the runs at this noise only (e.g. paper); default: all",
    )
    parser.add_argument("--out", help="also write the table here (markdown)")
    args = parser.parse_args(argv)
    limits = TrustLimits()
    try:
        calibration_rows = join_parts(args.calibrate)
        check_rows = join_parts(args.check) if args.check else []
        calibration_seeds = {int(r["seed"]) for r in calibration_rows}
        shared = calibration_seeds & {int(r["seed"]) for r in check_rows}
        if shared:
            raise ValueError(
                f"seeds {sorted(shared)} are in both the calibration and the check runs: a "
                "check on the runs calibrated on says nothing; give the check other seeds"
            )
        lines = report(
            calibration_rows,
            check_rows,
            limits.confidence,
            limits.max_rms_m * 1e3,
            args.noise,
            {"calibrate": args.calibrate, "check": args.check},
        )
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    emit(lines, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
