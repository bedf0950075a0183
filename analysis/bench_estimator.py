"""Per-probe latency of the estimation core, beside scikit-learn's GP refit.

One update after a new probe: GP add, EI over a 100 x 100 candidate grid (its
argmax is the next target), and one CMU step (correspondence + Arun) over all
probed points. The reference does the same with scikit-learn's
GaussianProcessRegressor refitted on all probes (fixed kernel, optimizer=None)
and its predict(return_std=True) on the grid.

Then each strategy's whole update in the palpation loop (``PalpationLoop``'s
``next_target`` and ``observe``, the GP's maximum-likelihood refits on their
schedule included, 100 x 100 candidates), per probe of a 119-probe
synthetic session on the phantom: median, 90th percentile and maximum over
the strategy's 100 probes. The registration is left out of these times
(its multi-start runs every 20 probes and is timed by the session
benchmarks): it is made once, at the 10th probe, and kept. Run:

    python -m analysis.bench_estimator [--sizes 20 119 500 2000] [--repeats 15]
        [--strategies ei lse joint ei_plugin lse+ml]
"""

import argparse
import json
import platform
import time

import numpy as np

from models.organs import phantom_organ
from systems.estimation.acquisition import log_expected_improvement
from systems.estimation.gp import StiffnessGP
from systems.estimation.registration import cmu_step, collect_compatible_sets
from systems.estimation.surface import SurfaceModel
from systems.estimation.synthetic import (
    PAPER_NOISE,
    PAPER_X_CR,
    artery_stiffness,
    roi_over_apex,
    simulate_probes,
)


def make_probes(surface, X_CR, roi, n, rng):
    lo, hi = roi.bounds
    targets = rng.uniform(lo, hi, size=(n, 2))
    records = simulate_probes(surface, X_CR, targets, artery_stiffness, rng=rng, **PAPER_NOISE)
    # One set per probe (no merging of nearby repeats) so that n probes are n
    # GP points.
    sets, _ = collect_compatible_sets(records, radius=0.0)
    X = np.array([s.contact_point[:2] for s in sets])
    y = np.array([s.stiffness for s in sets])
    P = np.vstack([s.points for s in sets])
    F = np.concatenate([s.forces for s in sets])
    c = np.concatenate([np.full(len(s.forces), s.stiffness) for s in sets])
    return X, y, P, F, c


def ours(surface, grid, X, y, P, F, c, n, repeats):
    """Median seconds of one update, for the probes n - repeats + 1 ... n."""
    gp = StiffnessGP().fit(X[: n - repeats], y[: n - repeats])
    gp.set_prediction_grid(grid)
    T = np.eye(4)
    times = []
    for k in range(n - repeats, n):
        m = (k + 1) * 10
        t0 = time.perf_counter()
        gp.add(X[k], y[k])
        mean, std = gp.predict_grid(return_std=True)
        int(np.argmax(log_expected_improvement(mean, std, gp.y_train_.max())))
        T, _ = cmu_step(surface, P[:m], F[:m], c[:m], T)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def reference(surface, grid, X, y, P, F, c, n, repeats):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    kernel = ConstantKernel(1.0, "fixed") * RBF(3e-3, "fixed")
    times = []
    T = np.eye(4)
    for k in range(n - repeats, n):
        m = (k + 1) * 10
        t0 = time.perf_counter()
        gp = GaussianProcessRegressor(kernel, alpha=1e-2, optimizer=None, normalize_y=True)
        gp.fit(X[: k + 1], y[: k + 1])
        mean, std = gp.predict(grid, return_std=True)
        int(np.argmax(log_expected_improvement(mean, std, y[: k + 1].max())))
        T, _ = cmu_step(surface, P[:m], F[:m], c[:m], T)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def loop_update_times(surface, X_CR, roi, strategy, gp, n=119, seed=0):
    """Seconds of next_target + observe for each strategy probe of an n-probe session."""
    from systems.estimation.loop import EstimatorConfig, PalpationLoop

    config = EstimatorConfig(strategy=strategy, grid_n=100, gp_hyperparameters=gp)
    loop = PalpationLoop(roi, surface=surface, config=config, seed=seed)
    rng = np.random.default_rng(seed)
    times = []
    for k in range(n):
        if loop.registration is not None:
            # Kept from its first fit (see the docstring): no more registrations.
            loop._register = lambda: None
        t0 = time.perf_counter()
        target = loop.next_target()
        t1 = time.perf_counter()
        (record,) = simulate_probes(
            surface, X_CR, target[None], artery_stiffness, rng=rng, first_id=k, **PAPER_NOISE
        )
        t2 = time.perf_counter()
        loop.observe(record)
        t3 = time.perf_counter()
        if k >= 19:
            times.append((t1 - t0) + (t3 - t2))
    return np.array(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 119, 500, 2000])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--reference-repeats", type=int, default=3)
    parser.add_argument("--json", help="also write the table here")
    parser.add_argument(
        "--strategies",
        nargs="*",
        default=["ei", "ei_plugin", "lse", "joint", "ei_plugin+ml", "lse+ml"],
        help="loop updates to time: a strategy, +ml for maximum-likelihood hyperparameters",
    )
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    surface = SurfaceModel(phantom_organ())
    X_CR = PAPER_X_CR
    roi = roi_over_apex(X_CR)
    grid = roi.grid(n=100)
    data = make_probes(surface, X_CR, roi, max(args.sizes), rng)

    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"candidate grid {len(grid)} points, 10 samples per probe"
    )
    print(f"{'probes':>7} {'ours ms':>9} {'sklearn ms':>11} {'ratio':>7}  target")
    rows = []
    for n in args.sizes:
        repeats = min(args.repeats, n - 1)
        t_ours = ours(surface, grid, *data, n, repeats)
        t_ref = reference(surface, grid, *data, n, min(args.reference_repeats, repeats))
        target = {119: 10.0, 2000: 100.0}.get(n)
        mark = (
            ""
            if target is None
            else (f"<= {target:.0f} ms: {'met' if t_ours * 1e3 <= target else 'MISSED'}")
        )
        print(f"{n:>7} {t_ours * 1e3:>9.2f} {t_ref * 1e3:>11.2f} {t_ref / t_ours:>6.1f}x  {mark}")
        rows.append(
            {
                "probes": n,
                "ours_ms": t_ours * 1e3,
                "sklearn_ms": t_ref * 1e3,
                "speedup": t_ref / t_ours,
            }
        )
    if args.strategies:
        print(f"\nloop update per strategy probe, 19 + 100 probes ({len(grid)} candidates):")
        print(f"{'strategy':>14} {'median ms':>10} {'p90 ms':>8} {'max ms':>8}  target")
    for name in args.strategies:
        strategy, _, gp = name.partition("+")
        t = loop_update_times(surface, X_CR, roi, strategy, gp or "fixed") * 1e3
        med = float(np.median(t))
        print(
            f"{name:>14} {med:>10.2f} {np.percentile(t, 90):>8.2f} {t.max():>8.1f}  "
            f"median <= 10 ms: {'met' if med <= 10 else 'MISSED'}"
        )
        rows.append(
            {
                "loop_strategy": name,
                "median_ms": med,
                "p90_ms": float(np.percentile(t, 90)),
                "max_ms": float(t.max()),
            }
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
