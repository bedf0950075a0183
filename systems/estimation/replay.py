"""BO-guided probing replayed on recorded data, as Ayvali et al. evaluated it.

"To evaluate Bayesian optimization guided probing, we simulated experiments
using the experimentally collected data": a dense grid of real probes is the
world, and the strategy chooses which of them to look at.

The replay rule: the planner proposes a point of the region of interest (an
initial-design point, then the strategy's pick on its candidate grid); the
world answers with the *nearest usable recorded probe not yet used*, by
distance in the x-y plane of the robot frame between the proposal and the
probe's contact point. The strategy picks only among the candidates whose
nearest recorded probe is still unused (the Voronoi cells of the unused
probes: a robot does not probe one spot twice), so its proposal is answered
by the probe of the cell it falls in. Without that restriction EI keeps
proposing the same spot near the maximum and is answered by ever further
probes (we measured median snapping distances of 6 to 16 mm). The initial
design and the raster are fixed plans: they may fall in a used cell and
snap further. The distance from the proposal to the probe that answered it
(the snapping distance) is reported for every probe: it says how far the
replay is from a robot that could probe anywhere. The GP learns the
answering probe's stiffness at the probe's own contact point, not at the
proposal. Dropped probes (no contact, no fit) are not part of the world.
What a record does to the estimate is the station's own rule: the replay
runs the same ``PalpationLoop`` (``systems.estimation.loop``), without a
CAD model (no registration) and aiming at the chosen point.

The ground truth is the paper's: the stiffness of all usable probes
interpolated linearly (Delaunay) onto a dense grid over the region of
interest, the convex hull of the usable contact points with its sliver
vertices removed (so every grid point is surrounded by data).
"""

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

from systems.estimation.acquisition import make_strategy
from systems.estimation.constants import gp_model, gp_model_name
from systems.estimation.domain import RegionOfInterest
from systems.estimation.loop import EstimatorConfig, PalpationLoop
from systems.estimation.metrics import map_metrics, recall_curve_auc, stiff_threshold
from systems.estimation.probe_log import ProbeLogWriter


class ReplayError(ValueError):
    """A replay that cannot run as asked; says what to change."""


@dataclass
class GroundTruth:
    """A dataset's stiffness map on a dense grid over its region of interest.

    Attributes:
        roi: The region of interest, m.
        grid: (m, 2) grid points inside it, m.
        values: (m,) stiffness at the grid points, N/m.
        threshold: Stiffness above which the map counts as stiff, N/m.
        n_probes: Usable probes it was built from.
    """

    roi: RegionOfInterest
    grid: np.ndarray
    values: np.ndarray
    threshold: float
    n_probes: int

    def stiff_mask(self):
        return self.values > self.threshold


def dataset_roi(dataset, area_tolerance=0.01):
    """The region of interest of a recorded dataset: its usable contacts' hull."""
    points, _ = dataset.stiffness()
    if len(points) < 3:
        where = dataset.source or dataset.name
        raise ReplayError(
            f"{where}: {len(points)} usable probes of {len(dataset.records)}; a region of "
            "interest needs 3 (a replay needs the whole recorded set)"
        )
    return RegionOfInterest.hull(points[:, :2], area_tolerance=area_tolerance)


def ground_truth(dataset, roi=None, grid_n=100):
    """The exhaustive-grid ground truth of a dataset (see the module docstring).

    Args:
        dataset: A ``ProbingDataset``.
        roi: Region of interest (default ``dataset_roi(dataset)``).
        grid_n: Grid points along each side of the ROI's bounding box.

    Returns:
        GroundTruth.
    """
    roi = dataset_roi(dataset) if roi is None else roi
    points, values = dataset.stiffness()
    xy, values = _merge_repeats(points[:, :2], values)
    grid = roi.grid(n=grid_n)
    truth = LinearNDInterpolator(xy, values)(grid)
    outside = ~np.isfinite(truth)
    if outside.any():  # only where the ROI leaves the hull (a user's ROI)
        truth[outside] = NearestNDInterpolator(xy, values)(grid[outside])
    return GroundTruth(roi, grid, truth, stiff_threshold(truth), len(values))


def _merge_repeats(xy, values, tol=1e-5):
    """Average probes whose contacts coincide within ``tol`` (Delaunay needs it)."""
    keys = np.round(xy / tol).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, np.column_stack([xy, values]))
    means = sums / counts[:, None]
    return means[:, :2], means[:, 2]


class RecordedWorld:
    """The usable probes of a dataset, answering proposals by the replay rule."""

    def __init__(self, dataset):
        self.records = dataset.usable
        self.stiffness = np.array([dataset.fits[r.probe_id].slope_N_per_m for r in self.records])
        self.xy = np.array([r.contact_point[:2] for r in self.records]).reshape(-1, 2)
        self.used = np.zeros(len(self.records), dtype=bool)

    @property
    def n_left(self):
        return int(np.count_nonzero(~self.used))

    def cells(self, points):
        """Index of the recorded probe nearest to each point (its Voronoi cell)."""
        from scipy.spatial import cKDTree

        return cKDTree(self.xy).query(np.asarray(points, dtype=float)[:, :2])[1]

    def answer(self, xy):
        """(index, snapping distance in m) of the nearest unused probe."""
        if self.n_left == 0:
            raise RuntimeError("every recorded probe has been used")
        d = np.linalg.norm(self.xy - np.asarray(xy, dtype=float)[:2], axis=1)
        d[self.used] = np.inf
        i = int(np.argmin(d))
        self.used[i] = True
        return i, float(d[i])


@dataclass
class ReplayResult:
    """One replay: the probes in order and the map's quality after each.

    Attributes:
        dataset, strategy, seed: What was replayed.
        n_initial: Probes of the initial design.
        steps: One dict per probe, in order: ``probe`` (1-based count),
            ``phase`` (initial / strategy), ``slot`` (the recorded probe),
            ``proposed_xy_m``, ``contact_xy_m``, ``snap_m``,
            ``stiffness_N_per_m``, the map metrics after it (``rmse``,
            ``iou``, ``f1``, ``precision``, ``recall``) and ``plan_s`` (the
            planner's time to propose it and learn from it).
        truth: The GroundTruth the maps were scored against.
        estimate, std: Final posterior mean and std on the truth's grid.
        wall_time_s: Time of the whole replay.
        gp: The GP model it ran (``constants.GP_MODELS``' name).
    """

    dataset: str
    strategy: str
    seed: int
    n_initial: int
    steps: list
    truth: GroundTruth
    estimate: np.ndarray
    std: np.ndarray
    wall_time_s: float = 0.0
    extra: dict = field(default_factory=dict)
    gp: str = "fixed"

    def curve(self, key):
        """(probes after the initial design, metric) from the end of the design on."""
        n = np.array([s["probe"] for s in self.steps]) - self.n_initial
        v = np.array([s[key] for s in self.steps], dtype=float)
        keep = n >= 0
        return n[keep], v[keep]

    def at(self, n_after_initial, key):
        """A metric after ``n_after_initial`` strategy probes (NaN if not reached)."""
        k = self.n_initial + n_after_initial
        return float(self.steps[k - 1][key]) if 0 < k <= len(self.steps) else float("nan")

    def recall_auc(self):
        n, r = self.curve("recall")
        return recall_curve_auc(n, r) if len(n) >= 2 else float("nan")


def replay(
    dataset,
    strategy="ei",
    n_initial=19,
    n_probes=100,
    seed=0,
    grid_n=100,
    truth=None,
    log_path=None,
    progress=None,
    gp_hyperparameters=None,
):
    """Replay BO-guided probing on a recorded dataset.

    Args:
        dataset: A ``ProbingDataset``.
        strategy: A strategy name (one of ``acquisition.STRATEGIES``) or a
            ``ProbingStrategy``.
        n_initial: Probes of the initial design: the ROI's vertices and
            ``n_initial - vertices`` interior points (the paper: 19).
        n_probes: Probes chosen by the strategy after the initial design.
        seed: Seed of the strategy's random choices.
        grid_n: Candidate (and ground-truth) grid points per side.
        truth: A precomputed ``ground_truth(dataset, grid_n=grid_n)``.
        log_path: If given, the probe log written as the replay goes (each
            record's ``note`` names the slot it replays).
        progress: Called with each step's dict as it is made.
        gp_hyperparameters: The GP model (``constants.GP_MODELS``): "fixed"
            (the paper's), "ml" (maximum likelihood on ``EstimatorConfig``'s
            schedule), "log" or "log_ml" (the same on log stiffness); None:
            the paper's fixed hyperparameters on what the strategy models
            by default (``constants.STRATEGY_GP_OUTPUT``: log for lse).

    Returns:
        ReplayResult.

    Raises:
        ReplayError: if the design does not fit the ROI or the dataset has
            fewer usable probes than the replay needs.
    """
    t_start = time.perf_counter()
    if n_probes < 0 or n_initial < 3:
        raise ReplayError(
            f"--initial {n_initial} --probes {n_probes}: need at least 3 initial probes "
            "and no negative budget"
        )
    truth = ground_truth(dataset, grid_n=grid_n) if truth is None else truth
    world = RecordedWorld(dataset)
    total = n_initial + n_probes
    if total > len(world.records):
        raise ReplayError(
            f"{dataset.name} has {len(world.records)} usable probes; the replay asks "
            f"for {n_initial} + {n_probes} = {total}: lower --probes"
        )
    n_vertices = len(truth.roi.vertices)
    if n_initial < n_vertices:
        raise ReplayError(
            f"the initial design needs the ROI's {n_vertices} vertices; --initial "
            f"{n_initial} is fewer"
        )
    if isinstance(strategy, str):
        kwargs = {"budget": n_probes} if strategy == "grid" else {}
        strategy = make_strategy(strategy, **kwargs)
    gp_hyperparameters, gp_output = (
        ("fixed", None) if gp_hyperparameters is None else gp_model(gp_hyperparameters)
    )
    config = EstimatorConfig(
        strategy=strategy.name,
        grid_n=grid_n,
        gp_hyperparameters=gp_hyperparameters,
        gp_output=gp_output,
    )
    loop = PalpationLoop(
        truth.roi, config=config, seed=seed, n_initial=n_initial, strategy=strategy
    )
    planner = loop.planner
    if len(planner.candidates) != len(truth.grid) or not np.allclose(
        planner.candidates, truth.grid
    ):
        raise ReplayError("the ground truth was built on another grid: pass the same grid_n")
    cell = world.cells(planner.candidates)
    steps = []
    writer = ProbeLogWriter(log_path) if log_path is not None else None
    try:
        for k in range(1, total + 1):
            t0 = time.perf_counter()
            target = loop.next_target(available=~world.used[cell])
            i, snap = world.answer(target)
            record = world.records[i]
            loop.observe(record)
            plan_s = time.perf_counter() - t0
            mean, _ = planner.gp.predict_grid(return_std=True)
            m = map_metrics(mean, truth.values, threshold=truth.threshold)
            step = {
                "probe": k,
                "phase": "initial" if k <= n_initial else "strategy",
                "slot": int(record.probe_id),
                "proposed_xy_m": [float(v) for v in target],
                "contact_xy_m": [float(v) for v in record.contact_point[:2]],
                "snap_m": snap,
                "stiffness_N_per_m": float(world.stiffness[i]),
                "rmse": m.rmse,
                "iou": m.iou,
                "f1": m.f1,
                "precision": m.precision,
                "recall": m.recall,
                "plan_s": plan_s,
            }
            steps.append(step)
            if writer is not None:
                note = f"replay of slot {record.probe_id} of {dataset.name}"
                target3 = np.array([target[0], target[1], record.target[2]])
                writer.write(
                    replace(
                        record,
                        probe_id=k,
                        target=target3,
                        note=note + (f"; {record.note}" if record.note else ""),
                    )
                )
            if progress is not None:
                progress(step)
    finally:
        if writer is not None:
            writer.close()
    mean, std = planner.gp.predict_grid(return_std=True)
    return ReplayResult(
        dataset=dataset.name,
        strategy=strategy.name,
        seed=seed,
        n_initial=n_initial,
        steps=steps,
        truth=truth,
        estimate=mean,
        std=std,
        wall_time_s=time.perf_counter() - t_start,
        gp=gp_model_name(gp_hyperparameters, loop.planner.gp.output),
    )
