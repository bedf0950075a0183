"""Aiming a ball probe so that it touches the surface where the planner chose.

The GP maps stiffness over the contact points, and the planner chooses the
next contact point. A ball of radius r that descends vertically onto a
surface tilted by theta touches it r sin(theta) to the side of its axis, at
the point c whose normal n points at the ball's centre: centre = c + r n.
So to touch at c the ball is aimed at (x, y) = c_xy + r n_xy(c) (9 mm x
sin 20 deg = 3 mm on the phantom's flanks, as much as the GP's
length-scale). Without this, EI keeps proposing a spot on a slope that
every probe aimed at it misses by the same 3 mm, and probes it again.

The normal n(c) comes from the registered CAD model when there is a
registration (a vertical ray onto the mesh placed by X_CR^-1), else from the
measured normal of a probe within ``near`` of c, else it is taken vertical
(aim = c).
"""

import numpy as np
import trimesh

from systems.estimation.pose import invert, transform_points
from systems.estimation.probe_log import USABLE_STATUSES

_DOWN = np.array([0.0, 0.0, -1.0])


def surface_normal_at(xy, surface=None, X_CR=None, records=(), near=5e-3):
    """The outward normal (robot frame) of the surface under (x, y), and its source.

    Args:
        xy: (2,) point in the robot frame's x-y plane, m.
        surface: The CAD ``SurfaceModel`` (frame C), or None.
        X_CR: 4x4 registration (robot frame R into C), or None.
        records: ProbeRecords so far (their measured normals).
        near: How far a probe's normal may be used from, m (the organ
            turns by tens of degrees over the initial design's spacing).

    Returns:
        (n (3,), source) with source "cad", "probe" or "vertical".
    """
    xy = np.asarray(xy, dtype=float)[:2]
    if surface is not None and X_CR is not None:
        X_CR = np.asarray(X_CR, dtype=float)
        # Above the whole mesh: the highest of its box's 8 corners in R.
        corners = trimesh.bounds.corners(surface.mesh.bounds)
        top = transform_points(invert(X_CR), corners).max(axis=0)[2]
        origin_C = transform_points(X_CR, np.r_[xy, top + 0.01][None, :])
        _, n_C, hit = surface.raycast(origin_C, (X_CR[:3, :3] @ _DOWN)[None, :])
        if hit[0]:
            n = X_CR[:3, :3].T @ n_C[0]
            return n / np.linalg.norm(n), "cad"
    usable = [
        r
        for r in records
        if r.status in USABLE_STATUSES
        and np.all(np.isfinite(r.normal))
        and np.all(np.isfinite(r.contact_point))
    ]
    if usable:
        d = [np.linalg.norm(r.contact_point[:2] - xy) for r in usable]
        if min(d) <= near:
            return usable[int(np.argmin(d))].normal, "probe"
    return np.array([0.0, 0.0, 1.0]), "vertical"


def aim_for_contact(xy, probe_radius, surface=None, X_CR=None, records=()):
    """Where to aim a vertically descending ball to touch at contact (x, y).

    Returns:
        (aim (2,), n (3,), source): the ball's (x, y), the normal used and
        where it came from (see ``surface_normal_at``).
    """
    n, source = surface_normal_at(xy, surface, X_CR, records)
    if n[2] <= 0:  # an overhang: no vertical descent touches there first
        n, source = np.array([0.0, 0.0, 1.0]), "vertical"
    return np.asarray(xy, dtype=float)[:2] + probe_radius * n[:2], n, source
