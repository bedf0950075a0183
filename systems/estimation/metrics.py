"""Accuracy of a registration and of a stiffness map against known truth."""

from dataclasses import dataclass

import numpy as np

from systems.estimation.pose import rotation_angle, transform_points


def registration_rms(T_estimated, T_true, points):
    """RMS distance between estimated and true positions of the probed points.

    The paper's Table II RMS: every probed point p_R mapped by the estimated
    and by the true X_CR, m.

    Args:
        T_estimated, T_true: 4x4 X_CR.
        points: (n, 3) probed points in the tool frame R, m.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0:
        raise ValueError("no probed points to measure the registration on")
    d = transform_points(T_estimated, points) - transform_points(T_true, points)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def pose_errors(T_estimated, T_true):
    """Rotation error (deg) and translation error (mm) of an estimated pose."""
    Te = np.asarray(T_estimated, dtype=float)
    Tt = np.asarray(T_true, dtype=float)
    return {
        "rotation_deg": float(np.degrees(rotation_angle(Te[:3, :3].T @ Tt[:3, :3]))),
        "translation_mm": float(np.linalg.norm(Te[:3, 3] - Tt[:3, 3]) * 1e3),
    }


def stiff_threshold(truth, contrast=2.0):
    """Stiffness above which the ground truth counts as a stiff feature.

    ``contrast`` times the tissue's baseline, the median of the ground truth
    over the ROI (features cover a minority of it). The features this field
    looks for are 2x to 10x stiffer than their surroundings (tumours, arteries,
    the real data's 3x to 25x), so "at least twice the baseline" is stiff. A
    threshold relative to the map's peak (e.g. halfway to the maximum) fails
    on real maps: the silicone set's two features peak at 7.8x and 25x its
    baseline, and halfway to the higher peak leaves the weaker feature out.

    Args:
        truth: (m,) ground-truth stiffness on the grid, N/m.
        contrast: Ratio to the baseline above which a point is stiff.
    """
    truth = np.asarray(truth, dtype=float)
    return float(contrast * np.median(truth))


@dataclass(frozen=True)
class MapMetrics:
    """Stiffness map against a ground-truth field on the same grid.

    Attributes:
        rmse: Root mean square error of the map, N/m.
        threshold: Stiffness that separates the stiff region, N/m.
        iou: Intersection over union of estimated and true stiff regions.
        precision, recall, f1: Of the estimated stiff region as a detector
            of the true one (per grid point).
        stiff_region: Whether the ground truth has a stiff region at all
            (some value above the threshold). Without one, IoU, precision,
            recall and F1 are NaN: there is nothing to find, and finding
            nothing is not a perfect score.
    """

    rmse: float
    threshold: float
    iou: float
    precision: float
    recall: float
    f1: float
    stiff_region: bool = True


def map_metrics(estimate, truth, threshold=None):
    """Compare an estimated stiffness map with the ground truth.

    Args:
        estimate, truth: (m,) stiffness at the same grid points, N/m.
        threshold: Stiff-region threshold; default ``stiff_threshold(truth)``.
            The same threshold is applied to both maps.

    Returns:
        MapMetrics. Where the true stiff region is empty (the threshold at
        or above the whole field: seen on recorded ex vivo sets) its IoU,
        precision, recall and F1 are NaN and ``stiff_region`` is False;
        where only the estimated region is empty, precision is 0.
    """
    estimate = np.asarray(estimate, dtype=float).reshape(-1)
    truth = np.asarray(truth, dtype=float).reshape(-1)
    if estimate.shape != truth.shape:
        raise ValueError(
            f"estimate has {estimate.size} grid values, truth {truth.size}: "
            "evaluate both on the same grid"
        )
    if not (np.all(np.isfinite(estimate)) and np.all(np.isfinite(truth))):
        raise ValueError("the maps contain NaN: evaluate them inside the ROI only")
    thr = stiff_threshold(truth) if threshold is None else float(threshold)
    est_stiff = estimate > thr
    true_stiff = truth > thr
    rmse = float(np.sqrt(np.mean((estimate - truth) ** 2)))
    if not true_stiff.any():
        nan = float("nan")
        return MapMetrics(rmse, thr, nan, nan, nan, nan, stiff_region=False)
    tp = np.count_nonzero(est_stiff & true_stiff)
    fp = np.count_nonzero(est_stiff & ~true_stiff)
    fn = np.count_nonzero(~est_stiff & true_stiff)

    def ratio(num, den):
        return num / den if den else 0.0

    precision = ratio(tp, tp + fp)
    recall = ratio(tp, tp + fn)
    f1 = ratio(2 * tp, 2 * tp + fp + fn)
    return MapMetrics(
        rmse=rmse,
        threshold=thr,
        iou=float(ratio(tp, tp + fp + fn)),
        precision=float(precision),
        recall=float(recall),
        f1=float(f1),
    )


def recall_curve_auc(n_probes, recall):
    """Normalized area under recall against probe count, in [0, 1].

    Trapezoidal area divided by the probe range: 1 means the stiff region
    was fully recalled from the first probe on.

    Args:
        n_probes: (k,) increasing probe counts.
        recall: (k,) recall after each count.
    """
    n = np.asarray(n_probes, dtype=float)
    r = np.asarray(recall, dtype=float)
    if n.size < 2 or n.shape != r.shape:
        raise ValueError("need at least two (probes, recall) points of equal length")
    if np.any(np.diff(n) <= 0):
        raise ValueError("probe counts must increase")
    area = np.sum(0.5 * (r[1:] + r[:-1]) * np.diff(n))
    return float(area / (n[-1] - n[0]))


def map_curve(gp, sample_counts, grid, truth, threshold=None):
    """The map's quality after each probe of a session, from its final GP.

    The GP after probe k is the final GP's hyperparameters conditioned on
    its first ``sample_counts[k]`` observations (probes are added in order;
    a failed probe adds none), so the curve is what the estimator held,
    without keeping a map per probe.

    Args:
        gp: The session's final ``StiffnessGP``.
        sample_counts: (k,) the GP's sample count after each probe.
        grid: (m, 2) points the truth is known at, m.
        truth: (m,) true stiffness there, N/m.
        threshold: Stiff-region threshold (default ``stiff_threshold(truth)``).

    Returns:
        A list of k ``MapMetrics``, None where the GP had no sample yet.

    Raises:
        ValueError: if a count is not in 0 .. the GP's samples, or decreases.
    """
    from systems.estimation.gp import StiffnessGP

    counts = np.asarray(sample_counts, dtype=int).reshape(-1)
    if counts.size and (
        counts.min() < 0 or counts.max() > gp.n_samples_ or np.any(np.diff(counts) < 0)
    ):
        raise ValueError(
            f"sample counts must rise from 0 to at most the GP's {gp.n_samples_} samples; "
            f"got {counts.min()} .. {counts.max()}"
        )
    thr = stiff_threshold(truth) if threshold is None else float(threshold)
    X, y = gp.X_train_, gp.y_train_
    by_count = {}
    curve = []
    for n in counts:
        if n == 0:
            curve.append(None)
            continue
        if n not in by_count:
            prefix = StiffnessGP(gp.length_scale, gp.sigma_f, gp.alpha, gp.normalize_y, gp.output)
            by_count[n] = map_metrics(prefix.fit(X[:n], y[:n]).predict(grid), truth, thr)
        curve.append(by_count[n])
    return curve


def probes_to_reach(values, target):
    """The 1-based count of the first value at or above ``target`` (None if never)."""
    for k, v in enumerate(values, start=1):
        if v is not None and v >= target:
            return k
    return None
