"""Stiff features buried under an organ's surface, as closed surfaces in the organ frame.

Each feature follows the organ: it is placed relative to the top surface
above it (found by casting a ray down the organ frame's -z), with its top
``burial_depth`` below the surface along the surface normal. In Drake each
becomes its own compliant hydroelastic geometry, overlapping the organ's;
anchored geometries do not collide with each other and the probe's forces
from all of them add, so a feature stiffens the tissue only where the probe
reaches it.

Shapes:
- ``blob``: an ellipsoid (a tumour), semi-axes (a, b, c) with c along the
  surface normal and a along the organ frame's x projected on the tangent
  plane.
- ``tube``: a tube of radius r along a polyline (an artery), its centre line
  at depth ``burial_depth + r`` under the surface.
- ``prism``: a polygon extruded ``thickness`` deep under the surface (the
  paper's triangular inclusion), its top following the surface.
"""

import numpy as np
import trimesh


class FeatureError(ValueError):
    """A feature that cannot be built where it was asked for; names the field."""


def top_surface(mesh, xy, what="feature", missing="raise"):
    """Top surface points and outward normals above (x, y) in the mesh's frame.

    Rays are cast down the mesh frame's -z: in the organ frame C for a
    feature, in the world for a posed organ (the ROI, the ground truth).

    Args:
        mesh: The organ, trimesh.Trimesh, m.
        xy: (k, 2) positions, m.
        what: Named in the error.
        missing: "raise" for an error at a position with no surface below,
            "nan" to return NaN there.

    Returns:
        (points (k, 3), normals (k, 3)).

    Raises:
        FeatureError: if a position is not above the organ (missing="raise").
    """
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    top = mesh.bounds[1][2] + 0.01
    origins = np.column_stack([xy, np.full(len(xy), top)])
    directions = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    locations, index_ray, index_tri = mesh.ray.intersects_location(
        origins, directions, multiple_hits=True
    )
    points = np.full((len(xy), 3), np.nan)
    faces = np.full(len(xy), -1)
    for loc, ray, tri in zip(locations, index_ray, index_tri, strict=True):
        if np.isnan(points[ray, 2]) or loc[2] > points[ray, 2]:
            points[ray] = loc
            faces[ray] = tri
    miss = faces < 0
    if miss.any() and missing == "raise":
        bad = xy[np.flatnonzero(miss)[0]] * 1e3
        raise FeatureError(
            f"{what}: ({bad[0]:.1f}, {bad[1]:.1f}) mm is not above the organ (no surface "
            "below it in the organ frame); move it onto the organ"
        )
    normals = np.full((len(xy), 3), np.nan)
    if (~miss).any():
        normals[~miss] = smooth_normals(mesh, points[~miss], faces[~miss])
    return points, normals


def closest_surface(mesh, points):
    """The surface points nearest to ``points`` and the smooth normals there."""
    p, _, faces = trimesh.proximity.closest_point(mesh, np.atleast_2d(points))
    return p, smooth_normals(mesh, p, faces)


def smooth_normals(mesh, points, faces):
    """Vertex-normal interpolation inside each face (a smooth organ's normal)."""
    tri = mesh.triangles[faces]
    bary = trimesh.triangles.points_to_barycentric(tri, points)
    vn = mesh.vertex_normals[mesh.faces[faces]]
    n = np.einsum("ij,ijk->ik", bary, vn)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _tangent_frame(normal, x_hint=(1.0, 0.0, 0.0)):
    """Rotation whose columns are (t1, t2, n): t1 is x_hint projected on the tangent plane."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    t1 = np.asarray(x_hint, float) - np.dot(x_hint, n) * n
    if np.linalg.norm(t1) < 1e-6:
        t1 = np.array([0.0, 1.0, 0.0]) - n[1] * n
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(n, t1), n])


def blob_mesh(organ, center_xy, semi_axes, burial_depth, subdivisions=2):
    """An ellipsoid under the surface above ``center_xy`` (organ frame, m)."""
    a, b, c = (float(v) for v in semi_axes)
    p, n = top_surface(organ, [center_xy], "blob center_xy_m")
    R = _tangent_frame(n[0])
    center = p[0] - n[0] * (burial_depth + c)
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    vertices = (sphere.vertices * [a, b, c]) @ R.T + center
    return _outward(trimesh.Trimesh(vertices, sphere.faces, process=True))


def _resample(path, step):
    path = np.asarray(path, dtype=float)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s[-1] / step)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, path[:, j]) for j in range(path.shape[1])])


def tube_mesh(organ, path_xy, radius, burial_depth, step=1.5e-3, sides=12):
    """A closed tube of ``radius`` along a surface polyline (organ frame, m)."""
    path_xy = np.asarray(path_xy, dtype=float)
    if path_xy.ndim != 2 or len(path_xy) < 2:
        raise FeatureError("tube path_xy_m: give at least two (x, y) points")
    xy = _resample(path_xy, step)
    p, n = top_surface(organ, xy, "tube path_xy_m")
    centre = p - n * (burial_depth + radius)
    # Smooth the centre line's frame: tangent along the line, u toward the surface.
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    u = n - np.sum(n * tangent, axis=1, keepdims=True) * tangent
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(tangent, u)
    angle = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.cos(angle)[None, :, None] * u[:, None] + np.sin(angle)[None, :, None] * w[:, None]
    rings = centre[:, None] + radius * ring  # (m, sides, 3)
    m = len(centre)
    vertices = np.vstack([rings.reshape(-1, 3), centre[0], centre[-1]])
    faces = _ring_strips(m, sides)
    start, end = m * sides, m * sides + 1
    for j in range(sides):
        faces.append([start, j, (j + 1) % sides])
        faces.append([end, (m - 1) * sides + (j + 1) % sides, (m - 1) * sides + j])
    return _outward(trimesh.Trimesh(vertices, np.array(faces), process=True))


def prism_mesh(organ, polygon_xy, thickness, burial_depth, step=2e-3):
    """A polygon extruded under the surface, its top following the surface (m)."""
    poly = np.asarray(polygon_xy, dtype=float)
    if poly.ndim != 2 or len(poly) < 3:
        raise FeatureError("prism polygon_xy_m: give at least three (x, y) vertices")
    if np.allclose(poly[0], poly[-1]):
        poly = poly[:-1]
    # Boundary points along the edges, about one per step.
    boundary = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        boundary += [a + (b - a) * t for t in np.arange(k) / k]
    boundary = np.array(boundary)
    # The top: rings from the boundary in to the centroid, so that it follows
    # the surface inside too. Needs a polygon star-shaped about its centroid.
    centroid = poly.mean(axis=0)
    e = np.roll(poly, -1, axis=0) - poly
    r = poly - centroid
    if np.any(r[:, 0] * e[:, 1] - r[:, 1] * e[:, 0] <= 0) and np.any(
        r[:, 0] * e[:, 1] - r[:, 1] * e[:, 0] >= 0
    ):
        raise FeatureError(
            "prism polygon_xy_m: the polygon must be star-shaped about its vertices' "
            "centroid (every edge visible from it), e.g. convex"
        )
    nb = len(boundary)
    radius = np.max(np.linalg.norm(boundary - centroid, axis=1))
    n_rings = max(1, int(np.ceil(radius / step)))
    fractions = np.arange(n_rings, 0, -1) / n_rings  # 1 (the boundary) ... 1/n
    xy = np.vstack([centroid + f * (boundary - centroid) for f in fractions] + [centroid])
    tri = _ring_strips(n_rings, nb)
    last, centre = (n_rings - 1) * nb, n_rings * nb
    tri += [[last + j, last + (j + 1) % nb, centre] for j in range(nb)]
    tri = np.array(tri)
    e1, e2 = xy[tri[:, 1]] - xy[tri[:, 0]], xy[tri[:, 2]] - xy[tri[:, 0]]
    clockwise = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri[clockwise] = tri[clockwise][:, ::-1]  # all counter-clockwise seen from above
    p, n = top_surface(organ, xy, "prism polygon_xy_m")
    top = p - n * burial_depth
    bottom = top - n * thickness
    k = len(xy)
    faces = [t for t in tri] + [t[::-1] + k for t in tri]
    # Side walls on the top triangulation's free edges (the boundary ring).
    edges = np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    for a, b in edges[counts[inverse.reshape(-1)] == 1]:
        faces += [[b, a, a + k], [b, a + k, b + k]]
    return _outward(trimesh.Trimesh(np.vstack([top, bottom]), np.array(faces), process=True))


def _ring_strips(n_rings, size):
    """Triangles joining consecutive rings of ``size`` vertices (ring i: i*size ...)."""
    faces = []
    for i in range(n_rings - 1):
        for j in range(size):
            a, b = i * size + j, i * size + (j + 1) % size
            c, d = a + size, b + size
            faces += [[a, c, b], [b, c, d]]
    return faces


def _outward(mesh):
    """The closed surface with its normals pointing out (positive volume)."""
    if not (mesh.is_watertight and mesh.is_winding_consistent):
        raise FeatureError("the feature's surface did not close; report this as a bug")
    if mesh.volume < 0:
        mesh.invert()
    return mesh
