"""Synthetic probing of a CAD mesh with a local linear deformation model.

Not a physics simulation (that is the Drake diagram's job): each probe
touches the surface straight below its target in the tool frame, then
samples points pushed below the surface along the normal by the depth, with
force c * depth, exactly the model the CMU assumes. Used to test the
estimation core against known truth and to demo it without Drake.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from systems.estimation.domain import RegionOfInterest
from systems.estimation.pose import invert, pose_from_parameters, transform_points
from systems.estimation.probe_log import ProbeRecord
from systems.estimation.surface import SurfaceModel

PAPER_DEPTHS = np.arange(1, 11) * 0.3e-3
"""The paper's protocol: 10 steps of 0.3 mm to 3 mm."""

PAPER_X_CR = pose_from_parameters([5e-3, 10e-3, -15e-3, 0.2, -0.2, 0.1])
"""Table II, Examples 1-3: (5, 10, -15) mm, (11.46, -11.46, 5.73) deg."""

PAPER_NOISE = dict(position_noise=0.3e-3, force_noise=0.1, normal_noise=0.02)
"""Example 2's noise: 0.3 mm on positions, 0.1 N on forces. The normal comes
from the 0.5 N hold force averaged over about 100 samples:
0.1 / 0.5 / sqrt(100) = 0.02 rad (our assumption; the paper does not say)."""


_TWENTY_DEGREES = np.radians(20.0)


def random_pose(rng, max_angle=_TWENTY_DEGREES, max_shift=0.02):
    """A random X_CR: a turn of up to ``max_angle`` (rad) about a random axis
    and a shift of up to ``max_shift`` (m) in a random direction."""
    axis = rng.normal(size=3)
    angle = rng.uniform(0, max_angle)
    shift = rng.normal(size=3)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    T[:3, 3] = shift / np.linalg.norm(shift) * rng.uniform(0, max_shift)
    return T


def roi_over_apex(X_CR, half_width=0.02):
    """A square ROI in the tool frame R centred over the CAD frame's origin.

    On ``models.organs.phantom_organ`` that origin is above the organ's top.

    Args:
        X_CR: 4x4 pose of R in the CAD frame C.
        half_width: Half the square's side, m.
    """
    c = transform_points(invert(X_CR), np.zeros((1, 3)))[0]
    return RegionOfInterest.rectangle(
        c[0] - half_width, c[0] + half_width, c[1] - half_width, c[1] + half_width
    )


def design_then_uniform(roi, n_total, rng):
    """The ROI's initial design, then uniform random targets: ``n_total`` in all.

    Args:
        roi: ``RegionOfInterest``.
        n_total: Number of targets (the paper's 119: 19 + 100).
        rng: ``numpy.random.Generator`` for the uniform part.

    Returns:
        (n_total, 2) targets, m.
    """
    design = roi.initial_design()
    lo, hi = roi.bounds
    return np.vstack([design, rng.uniform(lo, hi, size=(n_total - len(design), 2))])


def surface_below(surface, X_CR, targets, height=0.2):
    """Where the surface lies straight below targets in the tool frame's x-y plane.

    Args:
        surface: ``SurfaceModel`` of the organ in its CAD frame C.
        X_CR: 4x4 pose of the tool frame R in C.
        targets: (n, 2) positions in R's x-y plane, m.
        height: z in R the rays start from, above the organ, m.

    Returns:
        (points (n, 3) in C, normals (n, 3) in C, hit (n,) bool); NaN where
        the ray along -z_R misses the organ.
    """
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    origins_C = transform_points(X_CR, np.column_stack([targets, np.full(len(targets), height)]))
    down_C = np.tile(X_CR[:3, :3] @ [0.0, 0.0, -1.0], (len(targets), 1))
    return surface.raycast(origins_C, down_C)


def simulate_probes(
    surface,
    X_CR,
    targets,
    stiffness,
    depths=PAPER_DEPTHS,
    position_noise=0.0,
    force_noise=0.0,
    normal_noise=0.0,
    probe_radius=9e-3,
    rng=None,
    first_id=0,
):
    """Probe a CAD surface, seen from the tool frame R.

    Args:
        surface: ``SurfaceModel`` (or trimesh) of the organ in its CAD frame C.
        X_CR: 4x4 true pose of the tool frame R in C.
        targets: (n, 2) probe targets in R's x-y plane, m.
        stiffness: Callable (k, 3) points in C -> (k,) stiffness, N/m; or a
            float for a uniform tissue.
        depths: (k,) probing depths, m.
        position_noise: Std of Gaussian noise on each measured position
            coordinate (the paper's Example 2: 0.3e-3 m).
        force_noise: Std of Gaussian noise on each force component, N
            (Example 2: 0.1).
        normal_noise: Std of the normal estimate's angular error per axis,
            rad (the normal is measured from the averaged 0.5 N hold force).
        probe_radius: Recorded radius of the probe ball, m.
        rng: ``numpy.random.Generator`` (required if there is noise).
        first_id: Id of the first probe.

    Returns:
        list of ProbeRecord in R; a target whose ray misses the organ gives a
        ``no_contact`` record.
    """
    if not isinstance(surface, SurfaceModel):
        surface = SurfaceModel(surface)
    if rng is None:
        if position_noise or force_noise or normal_noise:
            raise ValueError("noise needs a seeded rng: pass rng=np.random.default_rng(seed)")
        rng = np.random.default_rng(0)
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    X_RC = invert(X_CR)
    hits_C, normals_C, hit = surface_below(surface, X_CR, targets)
    depths = np.asarray(depths, dtype=float)
    records = []
    for i, target in enumerate(targets):
        pid = first_id + i
        target_R = np.array([target[0], target[1], np.nan])
        if not hit[i]:
            records.append(
                ProbeRecord(
                    pid,
                    "no_contact",
                    target_R,
                    [np.nan] * 3,
                    [np.nan] * 3,
                    probe_radius=probe_radius,
                    note="target misses the organ",
                )
            )
            continue
        n_C = normals_C[i]
        p_C = hits_C[i]
        c = stiffness(p_C[None])[0] if callable(stiffness) else float(stiffness)
        deformed_C = p_C - depths[:, None] * n_C
        n_R = X_RC[:3, :3] @ n_C
        p_R = transform_points(X_RC, p_C[None])[0]
        target_R[2] = p_R[2]
        points_R = transform_points(X_RC, deformed_C)
        forces_R = (c * depths)[:, None] * n_R
        n_meas = n_R + rng.normal(scale=normal_noise, size=3) if normal_noise else n_R
        records.append(
            ProbeRecord(
                probe_id=pid,
                status="ok",
                target=target_R,
                contact_point=p_R + rng.normal(scale=position_noise, size=3)
                if position_noise
                else p_R,
                normal=n_meas / np.linalg.norm(n_meas),
                positions=points_R + rng.normal(scale=position_noise, size=points_R.shape),
                forces=forces_R + rng.normal(scale=force_noise, size=forces_R.shape),
                times=np.arange(len(depths), dtype=float),
                probe_radius=probe_radius,
            )
        )
    return records


def probe_where_aimed(loop, surface, X_CR, n, stiffness, rng=None, noise=None, on_record=None):
    """Run a palpation loop for ``n`` probes, each answered by ``simulate_probes``.

    Args:
        loop: A ``PalpationLoop`` (its ``next_target`` and ``observe``).
        surface, X_CR, stiffness, rng: As ``simulate_probes``'s.
        noise: ``simulate_probes``'s noise keywords (e.g. ``PAPER_NOISE``).
        on_record: Called with each record before the loop sees it (a
            probe log written as it goes).

    Returns:
        The records, in order.
    """
    records = []
    for k in range(n):
        target = loop.next_target()
        (record,) = simulate_probes(
            surface, X_CR, target[None], stiffness, rng=rng, first_id=k, **(noise or {})
        )
        if on_record is not None:
            on_record(record)
        loop.observe(record)
        records.append(record)
    return records


def artery_stiffness(
    points_C, base=500.0, contrast=5.0, width=3e-3, start=(-0.03, -0.015), end=(0.03, 0.015)
):
    """A stiff tube under the phantom's top: the paper's mock artery.

    Stiffness ``base`` (N/m, a line-fit slope of several hundred N/m as in the
    simulated scenarios) rising to ``contrast`` times it along a straight
    artery between ``start`` and ``end`` (x, y in the CAD frame, m), with a
    Gaussian profile of std ``width`` across it.

    Args:
        points_C: (k, 3) surface points in the CAD frame, m.

    Returns:
        (k,) stiffness, N/m.
    """
    d = _segment_distance(np.atleast_2d(points_C)[:, :2], start, end)
    return base * (1.0 + (contrast - 1.0) * np.exp(-0.5 * (d / width) ** 2))


def _segment_distance(xy, start, end):
    """Distance of (k, 2) points from the segment start-end (x, y), m."""
    a, b = np.asarray(start, float), np.asarray(end, float)
    t = np.clip((xy - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return np.linalg.norm(xy - (a + t[:, None] * (b - a)), axis=1)


def recorded_like_set(seed, n_probes=None, name=None):
    """A probing set laid out as the recorded ones, with small stiff features.

    For choosing a strategy's parameters somewhere else than on the recorded
    sets they are reported on. What it imitates of ``../shared/data``'s
    sets (``pig_liver_20150826_region1``, ``whole_region_model_v2``): a
    jittered grid of 150 to 250 probes over a 40 to 60 mm region, a
    baseline of 60 to 300 N/m varying smoothly by about 15 %, each probe's
    slope scattered by 15 % (tissue and fit), and stiff features that are
    what the strategies must find: one to five round ones of 1.5 to 4 mm
    (standard deviation of their Gaussian profile, in log stiffness) and 2.5
    to 8 times the baseline at their centre, and in a third of the sets an
    artery-like ridge of 20 to 40 mm across the region. The draws are
    kept where the stiff region (above twice the probes' median) holds 3 to
    25 % of the probes, as the recorded sets' 5 to 15 %.

    Each probe presses 10 steps of 0.3 mm straight down (+z is the outward
    normal) with force ``c * depth`` plus 0.02 N of noise, so its line-fit
    slope is its stiffness.

    Args:
        seed: Seed of every draw (a set is a pure function of it).
        n_probes: Probes of the grid (default: drawn from 150 to 250).
        name: The set's name (default ``synthetic_<seed>``).

    Returns:
        (``ProbingDataset``, features): the set, and a dict of what was
        drawn (``baseline_N_per_m``, ``blobs`` as (x, y, sigma, contrast) in
        m, ``ridge`` as (x0, y0, x1, y1, sigma, contrast) or None).
    """
    from systems.estimation.probing_data import ProbingDataset
    from systems.estimation.stiffness import fit_probe_stiffness

    rng = np.random.default_rng(seed)
    width, height = rng.uniform(40e-3, 60e-3, size=2)
    n = int(rng.integers(150, 251)) if n_probes is None else int(n_probes)
    nx = max(2, round(np.sqrt(n * width / height)))
    ny = max(2, round(n / nx))
    xs = (np.arange(nx) + 0.5) * width / nx
    ys = (np.arange(ny) + 0.5) * height / ny
    xy = np.array([(x, y) for y in ys for x in xs])
    xy = xy + rng.uniform(-0.25, 0.25, size=xy.shape) * (width / nx, height / ny)
    baseline = float(np.exp(rng.uniform(np.log(60.0), np.log(300.0))))
    # The baseline's smooth variation: three plane waves of 20-60 mm.
    waves = []
    for _ in range(3):
        k = rng.normal(size=2)
        waves.append(
            (
                2 * np.pi * k / np.linalg.norm(k) / rng.uniform(20e-3, 60e-3),
                rng.uniform(0, 2 * np.pi),
            )
        )
    smooth = sum(np.cos(xy @ k + phase) for k, phase in waves) * 0.15 / np.sqrt(1.5)
    for _ in range(100):
        blobs = [
            (
                rng.uniform(0.05, 0.95) * width,
                rng.uniform(0.05, 0.95) * height,
                rng.uniform(1.5e-3, 4e-3),
                rng.uniform(2.5, 8.0),
            )
            for _ in range(int(rng.integers(1, 6)))
        ]
        ridge = None
        if rng.uniform() < 1 / 3:
            a = np.array([rng.uniform(0, width), rng.uniform(0, height)])
            turn = rng.uniform(0, 2 * np.pi)
            b = a + rng.uniform(20e-3, 40e-3) * np.array([np.cos(turn), np.sin(turn)])
            ridge = (*a, *b, rng.uniform(1.5e-3, 3e-3), rng.uniform(2.5, 6.0))
        log_c = smooth + _features_log_contrast(xy, blobs, ridge)
        log_c = log_c + rng.normal(scale=0.15, size=len(xy))
        c = baseline * np.exp(log_c)
        stiff = np.mean(c > 2 * np.median(c))
        if 0.03 <= stiff <= 0.25:
            break
    else:
        raise RuntimeError(f"recorded_like_set({seed}): no draw with a 3-25 % stiff region")
    depths = PAPER_DEPTHS
    normal = np.array([0.0, 0.0, 1.0])
    records, fits = [], {}
    for i, (p, ci) in enumerate(zip(xy, c, strict=True)):
        contact = np.array([p[0], p[1], 0.0])
        positions = contact - depths[:, None] * normal
        forces = (ci * depths)[:, None] * normal + rng.normal(scale=0.02, size=(len(depths), 3))
        record = ProbeRecord(
            probe_id=i,
            status="ok",
            target=contact,
            contact_point=contact,
            normal=normal,
            positions=positions,
            forces=forces,
            times=np.arange(len(depths), dtype=float),
            probe_radius=4e-3,
        )
        records.append(record)
        fits[i] = fit_probe_stiffness(positions, forces, contact, normal)
    features = {"baseline_N_per_m": baseline, "blobs": blobs, "ridge": ridge}
    dataset = ProbingDataset(
        name=name or f"synthetic_{seed}",
        source=f"systems.estimation.synthetic.recorded_like_set({seed})",
        records=records,
        accounts=[],
        fits=fits,
        probe_radius_m=4e-3,
        depth_step_m=float(depths[1] - depths[0]),
        completion_time_s={},
        deformed_points_mixed=0,
    )
    return dataset, features


def _features_log_contrast(xy, blobs, ridge):
    """The stiff features' log stiffness over the baseline at (k, 2) points."""
    out = np.zeros(len(xy))
    for x, y, sigma, contrast in blobs:
        d2 = np.sum((xy - (x, y)) ** 2, axis=1)
        out = np.maximum(out, np.log(contrast) * np.exp(-0.5 * d2 / sigma**2))
    if ridge is not None:
        x0, y0, x1, y1, sigma, contrast = ridge
        d = _segment_distance(xy, (x0, y0), (x1, y1))
        out = np.maximum(out, np.log(contrast) * np.exp(-0.5 * (d / sigma) ** 2))
    return out
