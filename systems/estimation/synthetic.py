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
    p = np.atleast_2d(points_C)[:, :2]
    a, b = np.asarray(start, float), np.asarray(end, float)
    t = np.clip((p - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    d = np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)
    return base * (1.0 + (contrast - 1.0) * np.exp(-0.5 * (d / width) ** 2))
