"""Synthetic probing of a CAD mesh with a local linear deformation model.

Not a physics simulation (that is the Drake diagram's job): each probe
touches the surface straight below its target in the tool frame, then
samples points pushed below the surface along the normal by the depth, with
force c * depth, exactly the model the CMU assumes. Used to test the
estimation core against known truth and to demo it without Drake.
"""

import numpy as np

from systems.estimation.pose import invert, transform_points
from systems.estimation.probe_log import ProbeRecord
from systems.estimation.registration import SurfaceModel

PAPER_DEPTHS = np.arange(1, 11) * 0.3e-3
"""The paper's protocol: 10 steps of 0.3 mm to 3 mm."""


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
    R_CR = X_CR[:3, :3]
    # Rays start well above the organ along -z_R.
    height = 0.2
    origins_R = np.column_stack([targets, np.full(len(targets), height)])
    origins_C = transform_points(X_CR, origins_R)
    dirs_C = np.tile(R_CR @ [0.0, 0.0, -1.0], (len(targets), 1))
    hits_C, normals_C, hit = surface.raycast(origins_C, dirs_C)
    depths = np.asarray(depths, dtype=float)
    records = []
    for i, target in enumerate(origins_R):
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
        target_R[2] = transform_points(X_RC, p_C[None])[0, 2]
        c = stiffness(p_C[None])[0] if callable(stiffness) else float(stiffness)
        deformed_C = p_C - depths[:, None] * n_C
        n_R = X_RC[:3, :3] @ n_C
        p_R = transform_points(X_RC, p_C[None])[0]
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
