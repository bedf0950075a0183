"""How few probes a recorded set needs to map its stiff region, the answer known.

The strategies' target on the recorded sets (issue 16: a stiff-region IoU
of 0.8 within 40 strategy probes) is only worth chasing if the data allow
it. A replay answers each proposal with the nearest unused recorded probe,
and the map is the GP's posterior on those answers. This picks, after the
replay's own 19-probe initial design, each probe greedily: the unused
recorded probe whose answer raises the map's IoU against the ground truth
the most. It is a strategy that knows the answer, and greedy, so it is a
reference for what the data and the GP allow, not the optimum. It prints
the IoU after each checkpoint and the first probe count at the target,
beside the map of every usable probe (the GP's own ceiling on the set).

The oracle knows where the stiff region is; a strategy must find it. So
beside it, the blind search: the stiff probes (above the truth's
threshold) grouped into clusters (linked within 1.5 median probe
spacings), the map's IoU with each cluster's probes left out (a cluster
whose loss drops the ceiling below the target must be found), and the
strategy probes after the design until every cluster that must be found
has had a probe on one of its members, for a blind space-filling order
(each probe the recorded one farthest from every probe so far) and for
uniformly random orders (median, 10-90 % range and the share within the budget, over
seeded orders). Where a cluster's neighbours read little of it (leaving
its probes out drops the map's IoU), a strategy that does not know the
answer maps it only once it has touched it, and these orders say how long
touching every cluster takes with no guidance; a strategy does better
only as far as the neighbours' raised stiffness leads it there.

    python -m analysis.replay_oracle [--datasets NAME ...] [--probes 40]
        [--gp log] [--target 0.8] [--orders 200] [--blind-only]
"""

import argparse
import os
import time

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist

from models.data import robot_data_path
from systems.estimation.constants import gp_model
from systems.estimation.gp import StiffnessGP
from systems.estimation.loop import EstimatorConfig
from systems.estimation.metrics import map_metrics
from systems.estimation.probing_data import load_probing_data
from systems.estimation.replay import RecordedWorld, ground_truth, replay

DATASETS = ("whole_region_model_v2", "pig_liver_20150826_region1")
CHECKPOINTS = (5, 10, 20, 40)


def _gp(output):
    c = EstimatorConfig()
    return StiffnessGP(
        length_scale=c.gp_length_scale_m, sigma_f=c.gp_sigma_f, alpha=c.gp_alpha, output=output
    )


def map_iou(world, chosen, truth, output="log"):
    """The stiff-region IoU of the GP's map of the recorded probes ``chosen``."""
    chosen = list(chosen)
    mean = _gp(output).fit(world.xy[chosen], world.stiffness[chosen]).predict(truth.grid)
    return map_metrics(mean, truth.values, threshold=truth.threshold).iou


def design_indices(dataset, world, truth, gp="log", grid_n=100):
    """The recorded probes (indices into ``world.records``) of the replay's initial design."""
    ids = [r.probe_id for r in world.records]
    design = replay(dataset, "lse", n_probes=0, grid_n=grid_n, truth=truth, gp_hyperparameters=gp)
    return [ids.index(s["slot"]) for s in design.steps]


def greedy_oracle(dataset, n_probes, gp="log", grid_n=100):
    """The greedy, truth-knowing choice of ``n_probes`` after the initial design.

    Args:
        dataset: A ``ProbingDataset``.
        n_probes: Probes to choose after the design.
        gp: The GP model's name (``constants.GP_MODELS``) with fixed
            hyperparameters: "fixed" or "log".
        grid_n: The ground truth's (and the design's) grid points a side.

    Returns:
        (ious, ceiling): the IoU after the design and after each chosen
        probe ((n_probes + 1,)), and that of every usable probe's map.

    Raises:
        ValueError: for a GP whose hyperparameters are fitted, or a budget
            above the usable probes left after the design.
    """
    hyperparameters, output = gp_model(gp)
    if hyperparameters != "fixed":
        raise ValueError(
            f"the oracle refits the GP for every candidate; {gp!r} fits its hyperparameters "
            "as well: use 'fixed' or 'log'"
        )
    truth = ground_truth(dataset, grid_n=grid_n)
    world = RecordedWorld(dataset)
    ids = [r.probe_id for r in world.records]
    chosen = design_indices(dataset, world, truth, gp, grid_n)
    left = sorted(set(range(len(ids))) - set(chosen))
    if n_probes > len(left):
        raise ValueError(
            f"{dataset.name}: {len(left)} usable probes are left after the design, not {n_probes}"
        )
    ious = [map_iou(world, chosen, truth, output)]
    for _ in range(n_probes):
        scores = [map_iou(world, chosen + [j], truth, output) for j in left]
        best = left[int(np.argmax(scores))]
        chosen.append(best)
        left.remove(best)
        ious.append(max(scores))
    ceiling = map_iou(world, range(len(ids)), truth, output)
    return np.array(ious), ceiling


def stiff_clusters(world, threshold, link=1.5):
    """The recorded probes above ``threshold``, grouped: linked when closer than
    ``link`` times the median nearest-neighbour spacing. A list of index arrays
    into ``world.records``, largest first."""
    D = cdist(world.xy, world.xy)
    spacing = np.median(np.sort(D, axis=1)[:, 1])
    stiff = np.flatnonzero(world.stiffness > threshold)
    if stiff.size == 0:
        return []
    _, label = connected_components(D[np.ix_(stiff, stiff)] < link * spacing)
    clusters = [stiff[label == c] for c in np.unique(label)]
    return sorted(clusters, key=len, reverse=True)


def touches_every_cluster(order, design, clusters):
    """Probes of ``order`` (after ``design``) until each cluster has had one of
    its members probed: 0 if the design already did, None if never."""
    left = [set(c.tolist()) for c in clusters if not set(c.tolist()) & set(design)]
    if not left:
        return 0
    for k, i in enumerate(order, 1):
        left = [c for c in left if i not in c]
        if not left:
            return k
    return None


def farthest_point_order(xy, start):
    """Every index of ``xy`` not in ``start``, each the farthest from all before it."""
    seen = list(start)
    left = np.array(sorted(set(range(len(xy))) - set(seen)))
    nearest = cdist(xy[left], xy[seen]).min(axis=1)
    order = []
    while left.size:
        j = int(np.argmax(nearest))
        order.append(int(left[j]))
        d = np.linalg.norm(xy[left] - xy[left[j]], axis=1)
        nearest = np.delete(np.minimum(nearest, d), j)
        left = np.delete(left, j)
    return order


def blind_search(dataset, gp="log", grid_n=100, n_orders=200, seed=0, target=0.8):
    """What finding the stiff region asks of a strategy that does not know it.

    Returns:
        dict: ``clusters`` (their sizes), ``without`` (the IoU of every usable
        probe's map with each cluster left out), ``needed`` (whether that
        IoU is below ``target``: the cluster must be found), ``ceiling``
        (with none left out), ``farthest`` (probes of the space-filling
        order until every needed cluster is touched) and ``uniform`` (the
        same for ``n_orders`` random orders, seeded).
    """
    truth = ground_truth(dataset, grid_n=grid_n)
    world = RecordedWorld(dataset)
    _, output = gp_model(gp)
    design = design_indices(dataset, world, truth, gp, grid_n)
    clusters = stiff_clusters(world, truth.threshold)
    every = np.arange(len(world.records))
    without = [map_iou(world, np.setdiff1d(every, c), truth, output) for c in clusters]
    must = [iou < target for iou in without]
    needed = [c for c, m in zip(clusters, must, strict=True) if m]
    rest = np.setdiff1d(every, design)
    rng = np.random.default_rng(seed)
    uniform = [
        touches_every_cluster(rng.permutation(rest), design, needed) for _ in range(n_orders)
    ]
    return {
        "clusters": [len(c) for c in clusters],
        "without": without,
        "needed": must,
        "ceiling": map_iou(world, every, truth, output),
        "farthest": touches_every_cluster(farthest_point_order(world.xy, design), design, needed),
        "uniform": np.array(uniform, dtype=float),
    }


def first_at(ious, target):
    """The first probe count (after the design) whose IoU reaches ``target``, or None."""
    hit = np.flatnonzero(np.asarray(ious) >= target)
    return int(hit[0]) if hit.size else None


def print_oracle(dataset, args):
    t0 = time.perf_counter()
    ious, ceiling = greedy_oracle(dataset, args.probes, gp=args.gp)
    at = "  ".join(f"IoU@{k} {ious[k]:.2f}" for k in CHECKPOINTS if k < len(ious))
    hit = first_at(ious, args.target)
    print(
        f"  greedy oracle: IoU@0 {ious[0]:.2f}  {at}; reaches {args.target:g} at "
        f"{hit if hit is not None else f'more than {args.probes}'} probes; every usable "
        f"probe's map {ceiling:.2f} ({time.perf_counter() - t0:.0f} s)",
        flush=True,
    )


def print_blind_search(dataset, args):
    blind = blind_search(dataset, gp=args.gp, n_orders=args.orders, target=args.target)
    if not blind["clusters"]:
        print("  blind search: no recorded probe is above the threshold", flush=True)
        return
    u = blind["uniform"]
    reached = u[np.isfinite(u)]
    print(
        f"  blind search: {len(blind['clusters'])} stiff clusters of "
        f"{', '.join(map(str, blind['clusters']))} probes; the map of every probe but one "
        f"cluster's: IoU {', '.join(f'{v:.3f}' for v in blind['without'])} "
        f"({sum(blind['needed'])} below {args.target:g}: must be found); each of those "
        f"touched after {blind['farthest']} probes in the farthest-point order, in random "
        f"orders median {np.median(reached):.0f} (10-90 %: {np.percentile(reached, 10):.0f}-"
        f"{np.percentile(reached, 90):.0f}), within {args.probes} in "
        f"{np.mean(u <= args.probes):.0%} of {len(u)}",
        flush=True,
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS))
    parser.add_argument("--probes", type=int, default=40)
    parser.add_argument("--gp", default="log", choices=("fixed", "log"))
    parser.add_argument("--target", type=float, default=0.8)
    parser.add_argument(
        "--orders", type=int, default=200, help="random orders of the blind search"
    )
    parser.add_argument(
        "--blind-only",
        action="store_true",
        help="only the blind search (the greedy oracle takes minutes on a large set)",
    )
    args = parser.parse_args(argv)
    for name in args.datasets:
        path = name if os.path.exists(name) else robot_data_path(name)
        if not os.path.exists(path):
            parser.error(f"{path} is absent; set PALPATION_DATA or pass a path")
        dataset = load_probing_data(path)
        print(f"{dataset.name} ({len(dataset.usable)} usable probes, GP {args.gp}):", flush=True)
        if not args.blind_only:
            print_oracle(dataset, args)
        print_blind_search(dataset, args)


if __name__ == "__main__":
    main()
