"""Reproduce Ayvali et al. (2016): Table II and the figures, side by side with the paper.

Runs the four examples as the paper did (19 initial probes - the ROI's
vertices and interior points - then 100 EI probes for Examples 1-3 and 60
for Example 4, an exploration probe after every 5, the identity as the
initial guess) through the palpation station, and prints the paper's
Table II beside this toolkit's. Writes the figures that correspond to the
paper's and a markdown report with the table and the figures:

- Fig. 1: expected improvement on a 1-D example;
- Fig. 2: EI against uniform sampling at 100 probes, on the artery and on
  the multi-feature map (quasistatic fidelity);
- Figs. 5-6, 9-10: registration (before/after) and stiffness maps (ground
  truth, estimate) of each example;
- Fig. 8: force against depth at three locations on the liver.

    python -m analysis.reproduce_paper [--fidelity dynamic] [--out analysis/paper]
                                       [--scenarios NAME ...]
"""

import argparse
import json
import os
import shutil
import time

import numpy as np

from diagrams.figures import plt
from diagrams.session import run_session
from systems.estimation.acquisition import expected_improvement
from systems.estimation.constants import MM
from systems.estimation.gp import StiffnessGP
from systems.estimation.probe_log import read_probe_log
from systems.estimation.stiffness import fit_probe_stiffness, normal_forces, probe_depths

EXAMPLES = {
    "multimodal": 1,
    "multimodal_noisy": 2,
    "silicone_artery": 3,
    "liver_inclusion": 4,
}
NAMES = ["x_mm", "y_mm", "z_mm", "theta_x_deg", "theta_y_deg", "theta_z_deg"]

# The paper's Table II (x, y, z mm; theta_x, theta_y, theta_z deg; RMS mm).
PAPER_ACTUAL = {
    1: (5, 10, -15, 11.46, -11.46, 5.73),
    2: (5, 10, -15, 11.46, -11.46, 5.73),
    3: (5, 10, -15, 11.46, -11.46, 5.73),
    4: (5, 7, -13, 11.45, -5.72, 8.59),
}
PAPER_CMU = {
    1: (4.51, 9.56, -15.03, 12.57, -11.42, 5.53, 0.91),
    2: (4.31, 9.55, -14.97, 12.53, -11.42, 5.53, 1.04),
    3: (4.56, 9.24, -14.97, 12.58, -11.27, 5.69, 1.14),
    4: (5.78, 6.4, -13.04, 11.84, -5.50, 8.66, 0.74),
}
RMS_TARGET_MM = 0.5
# The stiff region found (IoU >= 0.8) within this many probes after the design.
PROBES_TARGET = 60
# Issue 16's target: the best strategy finds it within this many strategy
# probes on the mean, in at least this share of the runs.
BEST_PROBES_TARGET = 40
BEST_RUNS_TARGET = 0.9
# The strategy statistics: a sweep's table (analysis/sweep_report.py) here.
STRATEGIES_DIR = "strategies"
STRATEGIES_COMMAND = (
    "palpate sweep analysis/sweeps/strategies.yaml --out results/sweeps/strategies && "
    "cp results/sweeps/strategies/results.csv analysis/paper/strategies/ && "
    "python -m analysis.sweep_report analysis/paper/strategies/results.csv"
)


# The same probes registered again, from the identity: the table's label, the
# method and the CMU's depth model.
SAME_PROBES = (
    ("CMU (affine d), same probes", "cmu", "affine"),
    ("CMU, same probes, paper's d = F/c", "cmu", "linear"),
)


def same_probes_registration(name, log_path, method="cmu", deformation="linear"):
    """A session's probes registered again from the identity: (params, RMS mm)."""
    from models.scenarios import X_CR, LoadScenario, organ_mesh
    from systems.estimation.metrics import registration_rms
    from systems.estimation.pose import pose_parameters_mm_deg
    from systems.estimation.registration import register
    from systems.estimation.surface import SurfaceModel

    scenario = LoadScenario(name)
    records = read_probe_log(log_path)
    surface = SurfaceModel(organ_mesh(scenario))
    result = register(surface, records, method=method, deformation=deformation)
    points = np.vstack([r.positions for r in records if r.n_samples])
    rms = registration_rms(result.transform, X_CR(scenario), points) / MM
    return dict(zip(NAMES, map(float, pose_parameters_mm_deg(result.transform)), strict=True)), rms


def table_ii(summaries, same_probes=None):
    """The paper's Table II and this toolkit's rows, as markdown.

    Args:
        summaries: {example: the session's summary.json}.
        same_probes: {row label: {example: (params, RMS mm)}}, the same
            probes registered again (``same_probes_registration``).
    """
    head = (
        "| | Example | x (mm) | y (mm) | z (mm) | theta_x (deg) | theta_y (deg) "
        "| theta_z (deg) | RMS (mm) |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]

    def fmt(values):
        return " | ".join(f"{v:.2f}" for v in values)

    for group in ((1, 2, 3), (4,)):
        present = [e for e in group if e in summaries]
        if not present:
            continue
        label = "1-3" if group == (1, 2, 3) else "4"
        actual = summaries[present[0]]["true_parameters"]
        lines.append(f"| Actual | {label} | {fmt([actual[k] for k in NAMES])} | -- |")
        lines.append(f"| Guess | {label} | {fmt([0.0] * 6)} | -- |")
        for e in present:
            lines.append(f"| CMU, paper | {e} | {fmt(PAPER_CMU[e][:6])} | {PAPER_CMU[e][6]:.2f} |")
        for e in present:
            s = summaries[e]
            est = s["estimated_parameters"]
            method = s.get("registration_method", "cmu")
            label = "CMU, this toolkit" if method == "cmu" else f"{method}, this toolkit"
            if est is None:
                lines.append(f"| {label} | {e} | no registration | -- |")
                continue
            lines.append(
                f"| {label} | {e} | {fmt([est[k] for k in NAMES])} "
                f"| {s['registration_rms_mm']:.2f} |"
            )
        for row_label, rows in (same_probes or {}).items():
            for e in present:
                if e in rows:
                    params, rms = rows[e]
                    lines.append(
                        f"| {row_label} | {e} | {fmt([params[k] for k in NAMES])} | {rms:.2f} |"
                    )
    return "\n".join(lines)


def figure_1(path):
    """Expected improvement on a 1-D function: the posterior and where EI picks."""
    rng = np.random.default_rng(0)
    x = np.linspace(0, 0.04, 400)[:, None]

    def f(t):
        return (
            500
            + 1500 * np.exp(-((t - 0.012) ** 2) / 2e-5)
            + 900 * np.exp(-((t - 0.03) ** 2) / 1e-5)
        )

    X = np.sort(rng.uniform(0, 0.04, 5))[:, None]
    gp = StiffnessGP()
    gp.fit(X, f(X[:, 0]))
    mean, std = gp.predict(x, return_std=True)
    ei = expected_improvement(mean, std, gp.y_train_.max())
    fig, (a, b) = plt.subplots(2, 1, figsize=(6, 5), dpi=120, sharex=True)
    a.plot(x / MM, f(x[:, 0]), "k--", lw=1, label="true stiffness")
    a.plot(x / MM, mean, "tab:blue", label="GP mean")
    a.fill_between(x[:, 0] / MM, mean - 2 * std, mean + 2 * std, alpha=0.2, label="2 std")
    a.plot(X / MM, f(X[:, 0]), "ko", label="probes")
    a.set_ylabel("stiffness (N/m)")
    a.legend(fontsize=7)
    b.plot(x / MM, ei, "tab:red")
    k = int(np.argmax(ei))
    b.axvline(
        x[k, 0] / MM, color="tab:red", ls=":", label=f"next probe, x = {x[k, 0] / MM:.1f} mm"
    )
    b.set_xlabel("x (mm)")
    b.set_ylabel("expected improvement")
    b.legend(fontsize=7)
    a.set_title("Fig. 1: expected improvement on a 1-D example (l = 3 mm)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def figure_2(path, work, reuse=False, fidelity="quasistatic"):
    """EI against uniform sampling at 100 probes after the initial design."""
    fig, axes = plt.subplots(2, 3, figsize=(13, 8), dpi=110)
    rows = []
    for i, name in enumerate(("silicone_artery", "multimodal")):
        truth = None
        for j, strategy in enumerate(("ei", "uniform")):
            out = os.path.join(work, f"fig2_{name}_{strategy}")
            if reuse and os.path.exists(os.path.join(out, "summary.json")):
                with open(os.path.join(out, "summary.json")) as f:
                    summary = json.load(f)
            else:
                summary, _ = run_session(
                    name, 119, fidelity, strategy, 0, out, progress=False, overwrite=True
                )
            rows.append((name, strategy, summary["map"]))
            grid = np.loadtxt(os.path.join(out, "ground_truth.csv"), delimiter=",", skiprows=1)
            truth = grid
            records = read_probe_log(os.path.join(out, "probes.csv"))
            image = plt.imread(os.path.join(out, "estimate.png"))
            axes[i, j + 1].imshow(image)
            axes[i, j + 1].axis("off")
            axes[i, j + 1].set_title(
                f"{name}, {strategy}: IoU {summary['map']['iou']:.2f}, "
                f"RMSE {summary['map']['rmse_N_per_m']:.0f} N/m ({len(records)} probes)",
                fontsize=8,
            )
        image = plt.imread(os.path.join(work, f"fig2_{name}_ei", "ground_truth.png"))
        axes[i, 0].imshow(image)
        axes[i, 0].axis("off")
        axes[i, 0].set_title(f"{name}: ground truth ({len(truth)} posed probes)", fontsize=8)
    fig.suptitle("Fig. 2: EI against uniform sampling, 19 + 100 probes", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return rows


def figure_8(path, log_path):
    """Force against depth at three locations: the softest, a median and the stiffest probe."""
    records = [r for r in read_probe_log(log_path) if r.status == "ok" and r.n_samples >= 3]
    fits = [fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal) for r in records]
    order = np.argsort([f.slope_N_per_m for f in fits])
    picks = [order[0], order[len(order) // 2], order[-1]]
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=120)
    for k, marker in zip(picks, ("s", "*", "o"), strict=True):
        r, fit = records[k], fits[k]
        d = probe_depths(r.positions, r.contact_point, r.normal)
        force = normal_forces(r.forces, r.normal)
        ax.plot(
            d / MM,
            force,
            marker,
            ls="none",
            label=f"probe {r.probe_id}: {fit.slope_N_per_m:.0f} N/m",
        )
        ax.plot(d / MM, fit.slope_N_per_m * d + fit.intercept_N, "k-", lw=0.6)
    ax.set_xlabel("depth (mm)")
    ax.set_ylabel("normal force (N)")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 8: force against depth at three locations (liver), line fits", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def strategy_section(folder):
    """The report's strategy statistics, from the sweep table in ``folder`` (if
    there), beside the maximum-likelihood sweep's (``folder``_ml) and the
    registration at a checkpoint (``registration_at_*.md``) where they are."""
    table_md = os.path.join(folder, "table.md")
    table_json = os.path.join(folder, "table.json")
    lines = ["", "## Strategy statistics over seeds", ""]
    if not (os.path.exists(table_md) and os.path.exists(table_json)):
        return lines + [f"Not yet run here: `{STRATEGIES_COMMAND}`."]
    with open(table_md) as f:
        table = f.read().strip()
    with open(table_json) as f:
        groups = json.load(f)
    runs = sum(g["runs"] for g in groups)
    failed = sum(g["failed"] for g in groups)
    strategies = list(dict.fromkeys(g["strategy"] for g in groups))
    targets = list(dict.fromkeys(g["target"] for g in groups))
    lines += [
        f"{runs} runs ({failed} failed) of `analysis/sweeps/strategies.yaml`: "
        f"{len(strategies)} strategies ({', '.join(strategies)}) on {len(targets)} "
        "scenarios and recorded sets (the scenarios in the quasistatic fidelity, the sets",
        "replayed), 19 + 100 probes. Mean [95% Student-t interval] over the seeds; @N is after",
        "N strategy probes past the 19-probe design. The seed drives the strategy's random",
        "choices and the sensor noise (Example 2's); a deterministic strategy on a noise-free",
        "scenario or a replay gives one run for every seed (no interval). The recorded sets",
        "have no true pose: no registration RMS.",
        *_made_by(folder),
        "",
        table,
        "",
        f"Against the target (the best strategy reaches IoU 0.8 within {BEST_PROBES_TARGET} "
        f"strategy probes on the mean, in at least {BEST_RUNS_TARGET:.0%} of the runs; the",
        f"paper's EI beside it, against the reproduction's {PROBES_TARGET}):",
        "",
    ]
    key = next(k for k in groups[0] if k.startswith("probes_to_iou_"))
    for target in targets:
        mine = [g for g in groups if g["target"] == target]
        lines.append(_best_strategy_line(target, mine, key))
    for extra in sorted(os.listdir(folder)):
        if extra.startswith("registration_at_") and extra.endswith(".md"):
            with open(os.path.join(folder, extra)) as f:
                lines += ["", f.read().strip()]
    ml = folder.rstrip(os.sep) + "_ml"
    if os.path.exists(os.path.join(ml, "table.md")):
        with open(os.path.join(ml, "table.md")) as f:
            lines += [
                "",
                "The same with the GP's hyperparameters by maximum likelihood "
                f"(`analysis/sweeps/strategies_ml.yaml`, `{os.path.basename(ml)}/`):",
                "",
                f.read().strip(),
            ]
    return lines


def _made_by(folder):
    """How the strategy table was made: the folder's ``made.md`` (a sweep run in
    parts says which parts and commands), else the whole sweep's command."""
    path = os.path.join(folder, "made.md")
    if os.path.exists(path):
        with open(path) as f:
            return f.read().strip().splitlines()
    return [f"Made by `{STRATEGIES_COMMAND}`; the curves are `{STRATEGIES_DIR}/curves.png`."]


def _best_strategy_line(target, groups, key):
    def reached(g):
        return g["ok"] and g["reached"] >= BEST_RUNS_TARGET * g["ok"]

    if not any(g.get("stiff_region", True) for g in groups):
        return f"- {target}: no stiff region in its ground truth: nothing to find."
    # The best: the fewest probes on the mean among the strategies that reach
    # the IoU often enough, else the one that reaches it most often.
    often = [g for g in groups if reached(g)]
    if often:
        best = min(often, key=lambda g: g[key][0])
    else:
        best = max(groups, key=lambda g: (g["reached"], -np.nan_to_num(g[key][0], nan=1e9)))
    m, lo, hi = best[key]
    runs = f"{best['reached']}/{best['ok']} runs reached it"
    if best["reached"] == 0:
        line = f"- {target}: no strategy reached it within 100 probes ({runs}): missed"
    else:
        if not reached(best):
            verdict = f"missed: only {best['reached']} of {best['ok']} runs reached it"
        elif m > BEST_PROBES_TARGET:
            verdict = f"missed by {m - BEST_PROBES_TARGET:.1f} probes on the mean"
        else:
            verdict = "met"
        line = (
            f"- {target}: {m:.1f} probes [{lo:.1f}, {hi:.1f}] with {best['strategy']}, "
            f"{runs}: {verdict}"
        )
    ei = next((g for g in groups if g["strategy"] == "ei"), None)
    if ei is not None and ei is not best:
        em = ei[key][0]
        line += (
            f"; the paper's EI {em:.1f} probes ({ei['reached']}/{ei['ok']})"
            if ei["reached"]
            else f"; the paper's EI never ({ei['reached']}/{ei['ok']})"
        )
    return line + "."


def _example2_tail(summaries):
    """Where Table II's Example 2 session fell, in the report's words."""
    s = summaries.get(2)
    if not s or s.get("registration_rms_mm") is None:
        return []
    est, true = s["estimated_parameters"], s["true_parameters"]
    d = {k: est[k] - true[k] for k in NAMES}
    return [
        f"  Table II's session (seed 0) came out at {s['registration_rms_mm']:.2f} mm: x off by",
        f"  {d['x_mm']:+.2f} mm and y by {d['y_mm']:+.2f} mm against {d['theta_x_deg']:+.2f} and",
        f"  {d['theta_y_deg']:+.2f} degrees of tilt, at a residual of "
        f"{s['registration_residual_mm']:.2f} mm (condition number",
        f"  {s['registration_condition_number']:.0f}).",
    ]


def report_facts(work, summaries, strategies_dir):
    """The figures the report's prose quotes, from this run and the code.

    - ``baselines``: per example, the median of its ground-truth stiffness map
      (this run's ``ground_truth.csv``), N/m;
    - ``shortfall_mm``: over this run's usable probes, the 10th and 90th
      percentiles of how far the paper's d = F / c reads short of the line's
      d = (F - b) / c, -b / c, mm;
    - ``sweep``: the strategy sweep's Example 2 registration (EI, uniform)
      and the noise-free examples' range, mm;
    - constants of the code: the aiming offset of a 9 mm ball at 20 degrees,
      the multi-start's seed count, the ground-truth spacing, the touch
      threshold under Example 2's noise.
    """
    from models.scenarios import LoadScenario
    from systems.estimation.registration import default_initial_guesses
    from systems.procedure import ProbingConfig, touch_threshold

    facts = {"baselines": {}, "shortfall_mm": None, "sweep": None}
    shortfalls = []
    for name, e in EXAMPLES.items():
        truth = os.path.join(work, name, "ground_truth.csv")
        if e in summaries and os.path.exists(truth):
            values = np.loadtxt(truth, delimiter=",", skiprows=1)[:, -1]
            facts["baselines"][e] = float(np.median(values))
        log = os.path.join(work, name, "probes.csv")
        if e in summaries and os.path.exists(log):
            for r in read_probe_log(log):
                if r.status not in ("ok", "force_limit") or r.n_samples < 3:
                    continue
                fit = fit_probe_stiffness(r.positions, r.forces, r.contact_point, r.normal)
                if fit.valid and fit.slope_N_per_m > 0:
                    shortfalls.append(-fit.intercept_N / fit.slope_N_per_m / MM)
    if shortfalls:
        facts["shortfall_mm"] = tuple(float(v) for v in np.percentile(shortfalls, [10, 90]))
    table_json = os.path.join(strategies_dir, "table.json")
    if os.path.exists(table_json):
        with open(table_json) as f:
            groups = json.load(f)
        reg = {(g["target"], g["strategy"]): g["registration_rms_mm"][0] for g in groups}
        clean = [
            v
            for (target, strategy), v in reg.items()
            if target in ("multimodal", "silicone_artery", "liver_inclusion")
            and strategy in ("ei", "uniform")
            and v is not None
        ]
        facts["sweep"] = {
            "ei": reg.get(("multimodal_noisy", "ei")),
            "uniform": reg.get(("multimodal_noisy", "uniform")),
            "clean": (min(clean), max(clean)) if clean else None,
        }
    scenario = LoadScenario("multimodal_noisy")
    noisy = ProbingConfig(force_noise_N=scenario.sensor.force_noise_N)
    facts.update(
        aim_offset_mm=9.0 * np.sin(np.radians(20.0)),
        n_seeds=len(default_initial_guesses(np.eye(4), np.zeros((3, 3)))),
        truth_spacing_mm=scenario.ground_truth_spacing_m / MM,
        touch_threshold_N=touch_threshold(noisy),
    )
    return facts


def _baseline_lines(facts):
    b = facts["baselines"]
    if not b:
        return []
    text = ", ".join(f"{v:.0f} N/m (Example {e})" for e, v in sorted(b.items()))
    return [
        f"- The tissue is stiffer than the real data's: ground-truth medians of {text}",
        "  (this run), against recorded line-fit slopes of about 170 N/m (silicone) and",
        "  100 N/m (liver) (`models/scenarios.yaml`), so that the 0.5 N contact and Example",
        "  2's 0.1 N noise leave a usable signal in a 3 mm probe.",
    ]


def _depth_model_lines(facts):
    s = facts["shortfall_mm"]
    span = "" if s is None else f" {s[0]:.2f} to {s[1]:.2f} mm (10th to 90th percentile, this run)"
    return [
        "- A ball on this tissue stiffens as it presses (F ~ d^2): the paper's depth model",
        f"  d = F / c reads the depth short by -b / c,{span}. The toolkit's CMU",
        "  uses the whole line fit, d = (F - b) / c; the table's last rows re-register the",
        "  same probes with the paper's model to show what that costs.",
    ]


def _example2_lines(summaries, facts):
    s = summaries.get(2)
    sweep = facts["sweep"]
    lines = []
    if s and s.get("registration_residual_mm") is not None:
        lines += [
            "- Why Example 2 misses: what is left is the noise itself. Its residual,",
            f"  {s['registration_residual_mm']:.2f} mm (this run), is the 0.3 mm position noise "
            "in three axes; the ROI's",
            f"  condition number, {s['registration_condition_number']:.0f} (this run), lets "
            "in-plane translation trade",
            "  against tilt along a flat valley of the CMU's cost, and each probe's errors (its",
            "  normal from the hold, its line fit) are shared by its 10 samples.",
        ]
    if sweep and sweep["ei"] is not None:
        clean = sweep["clean"]
        lines += [
            f"  Over 20 seeds EI's registration RMS is {sweep['ei']:.2f} mm and uniform "
            f"sampling's {sweep['uniform']:.2f} mm",
            f"  (strategy sweep), against {clean[0]:.2f} to {clean[1]:.2f} mm on the "
            "noise-free examples.",
        ]
    return lines


def _example4_lines(summaries):
    s = summaries.get(4)
    if not s or s.get("registration_condition_number") is None:
        return []
    return [
        "- Example 4's ROI on the liver lobe is gently curved and EI gathers its probes",
        "  over the inclusion, so in-plane rotation and translation are weakly fixed",
        f"  (condition number {s['registration_condition_number']:.0f}, this run); the "
        "multi-starts after the first",
        "  are seeded around the running estimate as well as the identity.",
    ]


def write_report(path, table, summaries, fig2, fidelity, facts):
    """The markdown report: the table, the figures, the differences from the paper.

    ``facts`` holds the figures the prose quotes (``report_facts``)."""
    lines = [
        "# Reproducing Ayvali et al. (2016) with this toolkit",
        "",
        "Written by `python -m analysis.reproduce_paper` (fidelity: "
        f"{fidelity}); every number in its tables is from that run, and the prose says",
        "where each of its own numbers comes from.",
        "",
        "## Table II: registration",
        "",
        "Registration from the identity guess after the paper's budget (19 + 100 probes,",
        "Example 4: 19 + 60). RMS: over all probed points, |X_est p - X_true p| (the",
        "paper's 'RMS error between the estimated location of all the probed points and",
        "their true positions'). Angles: R = Rz(theta_z) Ry(theta_y) Rx(theta_x).",
        "",
        table,
        "",
        "## The sessions",
        "",
        "| Example | scenario | probes | statuses | map RMSE (N/m) | stiff-region IoU | F1 "
        "| s a probe | session (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for e, s in sorted(summaries.items()):
        t, m = s["timings_s"], s["map"]
        lines.append(
            f"| {e} | {s['scenario']} | {s['probes']} | {s['statuses']} | {m['rmse_N_per_m']:.0f} "
            f"| {m['iou']:.2f} | {m['f1']:.2f} | {t['per_probe']:.2f} "
            f"| {t['build'] + t['ground_truth'] + t['simulate']:.0f} |"
        )
    lines += [
        "",
        f"## Against the target (registration RMS at most {RMS_TARGET_MM} mm)",
        "",
        "| Example | RMS (mm) | met | residual (mm) | condition number | z error (mm) "
        "| largest angle error (deg) |",
        "|---|---|---|---|---|---|---|",
    ]
    for e, s in sorted(summaries.items()):
        est, true = s["estimated_parameters"], s["true_parameters"]
        rms = s["registration_rms_mm"]
        angle = max(abs(est[k] - true[k]) for k in NAMES[3:])
        lines.append(
            f"| {e} | {rms:.2f} | {'yes' if rms <= RMS_TARGET_MM else 'no'} "
            f"| {s['registration_residual_mm']:.2f} | {s['registration_condition_number']:.0f} "
            f"| {est['z_mm'] - true['z_mm']:+.2f} | {angle:.2f} |"
        )
    lines += [
        "",
        "A large condition number means the probed surface leaves a pose direction weakly",
        "fixed (a gently curved patch, probes concentrated on a feature); a z error that",
        "dominates means the depth model puts the points too shallow or too deep.",
    ]
    lines += ["", "## Figures", ""]
    lines += [
        "- Fig. 1, expected improvement in 1-D: `fig1_expected_improvement.png`",
        "- Fig. 2, EI against uniform sampling at 100 probes: `fig2_ei_vs_uniform.png`",
    ]
    for e in sorted(summaries):
        lines.append(
            f"- Example {e}: registration before/after (the paper's Figs. 5a, 6a, 9a, 10a) "
            f"`example{e}_registration.png`, ground truth `example{e}_ground_truth.png`, "
            f"estimate with the probing order `example{e}_estimate.png`"
        )
    lines.append("- Fig. 8, force against depth at three locations: `fig8_force_depth.png`")
    if fig2:
        lines += ["", "Fig. 2's runs (quasistatic, seed 0):", ""]
        lines += [
            f"- {name}, {strategy}: IoU {m['iou']:.2f}, map RMSE {m['rmse_N_per_m']:.0f} N/m"
            for name, strategy, m in fig2
        ]
    lines += strategy_section(os.path.join(os.path.dirname(path), STRATEGIES_DIR))
    lines += [
        "",
        "## Differences from the paper, and why",
        "",
        "Numbers in this section come from this run's sessions (marked: this run), from",
        "the strategy sweep's committed results file (marked: strategy sweep), or from the",
        "code's own constants; explanations measured elsewhere name the test that checks them.",
        "",
        "- The organs are simulated: Drake hydroelastic tissue on organ meshes generated by",
        "  this project (a silicone-like phantom, a liver-like lobe) with stiff features",
        "  (blobs, a tube, a prism) placed in them. Examples 3 and 4 are stand-ins for the",
        "  paper's silicone phantom and ex vivo liver, not those organs; the recorded data",
        "  of such experiments are replayed separately (`palpate replay`).",
        *_baseline_lines(facts),
        *_depth_model_lines(facts),
        "- Targets are aimed so that the ball touches where EI chose (a ball of radius r on",
        "  a flank tilted by theta touches r sin(theta) beside its axis: "
        f"{facts['aim_offset_mm']:.1f} mm for the",
        "  9 mm ball at 20 degrees), and a point already tried is not proposed again. The",
        "  paper does not say how it handled either.",
        f"- The paper's 'several initial guesses' are {facts['n_seeds']} here: the identity, "
        "turned about each",
        "  axis and shifted in the ROI's plane (`registration.default_initial_guesses`).",
        "- Ground truth: the probe posed at the paper's 10 depths along the true normal at",
        f"  every grid point (a {facts['truth_spacing_mm']:g} mm grid), where the paper probed "
        "a grid with the robot.",
        "- Example 2's touch: under 0.1 N noise a touch must stand out of the noise (4 sigma",
        f"  of a 3-sample mean, {facts['touch_threshold_N']:.2f} N), and a ball on this tissue "
        "is then well inside",
        "  it. The touch is the onset of a fit to the whole re-approach, f = f0 + a max(0, s -",
        "  s0)^2 (`systems.estimation.touch`), checked at the surface in",
        "  `tests/test_probing.py` and `tests/test_quasistatic.py`.",
        *_example2_lines(summaries, facts),
        *_example2_tail(summaries),
        *_example4_lines(summaries),
        "- The paper's Fig. 8 shows force proportional to depth on the liver; here the",
        "  soft tissue is close to linear over 3 mm, but over the inclusion the thin stiff",
        "  prism's own pressure field adds steeply (`fig8_force_depth.png`).",
    ]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fidelity", default="dynamic", choices=["dynamic", "quasistatic"])
    parser.add_argument("--scenarios", nargs="*", default=list(EXAMPLES))
    parser.add_argument("--out", default="analysis/paper", help="report and figures")
    parser.add_argument("--work", default="results/paper", help="the sessions' full outputs")
    parser.add_argument("--skip-fig2", action="store_true")
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="take the sessions already in --work (their summary.json) instead of running them",
    )
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    summaries = {}
    for name in args.scenarios:
        work = os.path.join(args.work, name)
        done = os.path.join(work, "summary.json")
        if args.reuse and os.path.exists(done):
            with open(done) as f:
                summary = json.load(f)
        else:
            summary, _ = run_session(
                name, None, args.fidelity, "ei", 0, work, progress=False, overwrite=True
            )
        summaries[EXAMPLES[name]] = summary
        e = EXAMPLES[name]
        for figure in ("registration", "ground_truth", "estimate"):
            src = os.path.join(work, f"{figure}.png")
            if os.path.exists(src):
                shutil.copy(src, os.path.join(args.out, f"example{e}_{figure}.png"))
        t = summary["timings_s"]
        print(
            f"Example {e} ({name}, {args.fidelity}): {summary['probes']} probes, "
            f"{summary['statuses']}, registration RMS {summary['registration_rms_mm']:.3f} mm, "
            f"map IoU {summary['map']['iou']:.2f}, {t['per_probe']:.2f} s a probe, "
            f"session {t['build'] + t['ground_truth'] + t['simulate']:.0f} s",
            flush=True,
        )
    same_probes = {label: {} for label, _, _ in SAME_PROBES}
    for name in args.scenarios:
        log = os.path.join(args.work, name, "probes.csv")
        for label, method, deformation in SAME_PROBES:
            same_probes[label][EXAMPLES[name]] = same_probes_registration(
                name, log, method, deformation
            )
    table = table_ii(summaries, same_probes)
    print()
    print(table)
    figure_1(os.path.join(args.out, "fig1_expected_improvement.png"))
    if 4 in summaries:
        figure_8(
            os.path.join(args.out, "fig8_force_depth.png"),
            os.path.join(args.work, "liver_inclusion", "probes.csv"),
        )
    fig2 = None
    if not args.skip_fig2:
        fig2 = figure_2(os.path.join(args.out, "fig2_ei_vs_uniform.png"), args.work, args.reuse)
        print()
        for name, strategy, m in fig2:
            print(
                f"Fig. 2 {name} {strategy}: IoU {m['iou']:.2f}, RMSE {m['rmse_N_per_m']:.0f} N/m"
            )
    with open(os.path.join(args.out, "table_ii.json"), "w") as f:
        json.dump({str(k): v for k, v in summaries.items()}, f, indent=2)
    with open(os.path.join(args.out, "table_ii.md"), "w") as f:
        f.write(table + "\n")
    facts = report_facts(args.work, summaries, os.path.join(args.out, STRATEGIES_DIR))
    write_report(os.path.join(args.out, "REPORT.md"), table, summaries, fig2, args.fidelity, facts)
    missed = [
        e for e, s in summaries.items() if (s["registration_rms_mm"] or np.inf) > RMS_TARGET_MM
    ]
    print(
        f"\nregistration RMS target {RMS_TARGET_MM} mm: "
        + ("met on all examples" if not missed else f"missed on examples {missed}")
        + f"; total {time.perf_counter() - t0:.0f} s; outputs in {args.out}"
    )


if __name__ == "__main__":
    main()
