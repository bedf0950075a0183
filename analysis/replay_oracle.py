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

    python -m analysis.replay_oracle [--datasets NAME ...] [--probes 40]
        [--gp log] [--target 0.8]
"""

import argparse
import os
import time

import numpy as np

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
    design = replay(dataset, "lse", n_probes=0, grid_n=grid_n, truth=truth, gp_hyperparameters=gp)
    chosen = [ids.index(s["slot"]) for s in design.steps]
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


def first_at(ious, target):
    """The first probe count (after the design) whose IoU reaches ``target``, or None."""
    hit = np.flatnonzero(np.asarray(ious) >= target)
    return int(hit[0]) if hit.size else None


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS))
    parser.add_argument("--probes", type=int, default=40)
    parser.add_argument("--gp", default="log", choices=("fixed", "log"))
    parser.add_argument("--target", type=float, default=0.8)
    args = parser.parse_args(argv)
    for name in args.datasets:
        path = name if os.path.exists(name) else robot_data_path(name)
        if not os.path.exists(path):
            parser.error(f"{path} is absent; set PALPATION_DATA or pass a path")
        dataset = load_probing_data(path)
        t0 = time.perf_counter()
        ious, ceiling = greedy_oracle(dataset, args.probes, gp=args.gp)
        at = "  ".join(f"IoU@{k} {ious[k]:.2f}" for k in CHECKPOINTS if k < len(ious))
        hit = first_at(ious, args.target)
        print(
            f"{dataset.name} ({len(dataset.usable)} usable probes, GP {args.gp}): greedy oracle "
            f"IoU@0 {ious[0]:.2f}  {at}; reaches {args.target:g} at "
            f"{hit if hit is not None else f'more than {args.probes}'} probes; every usable "
            f"probe's map {ceiling:.2f} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
