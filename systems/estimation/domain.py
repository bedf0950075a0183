"""The region of interest: a polygon in the tool frame's x-y plane."""

import numpy as np
from scipy.cluster.vq import kmeans2


class RegionOfInterest:
    """A simple polygon in the x-y plane of the tool frame R, in m.

    Args:
        vertices: (k, 2) polygon vertices in order (either orientation),
            k >= 3, m.

    Raises:
        ValueError: if the polygon has fewer than 3 vertices, NaNs, or no area.
    """

    def __init__(self, vertices):
        v = np.asarray(vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
            raise ValueError(f"an ROI needs at least 3 (x, y) vertices; got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("the ROI's vertices contain NaN or infinity")
        if np.allclose(v[0], v[-1]):
            v = v[:-1]
        self.vertices = v
        if self.area < 1e-12:
            raise ValueError(
                f"the ROI has no area ({self.area:.3g} m^2): are its vertices in "
                "m and not all on a line?"
            )

    @classmethod
    def rectangle(cls, x_min, x_max, y_min, y_max):
        """An axis-aligned rectangle, m."""
        return cls([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max]])

    @classmethod
    def hull(cls, points, area_tolerance=0.01):
        """The convex hull of (x, y) points, with its sliver vertices removed.

        Vertices are removed one at a time, the one spanning the smallest
        triangle with its neighbours first (Visvalingam-Whyatt), while that
        triangle is below ``area_tolerance`` of the hull's area. Removing a
        vertex of a convex polygon only shrinks it, so the region stays inside
        the hull of the points: every point of it is surrounded by data.

        Args:
            points: (k, 2) positions, m, k >= 3 and not all on a line.
            area_tolerance: Largest area lost per removed vertex, as a
                fraction of the hull's area.

        Returns:
            RegionOfInterest, counter-clockwise.
        """
        from scipy.spatial import ConvexHull, QhullError

        p = np.asarray(points, dtype=float).reshape(-1, 2)
        p = p[np.all(np.isfinite(p), axis=1)]
        try:
            hull = ConvexHull(p)
        except (QhullError, ValueError) as err:
            raise ValueError(
                f"no region spans these {len(p)} points (are they all on a line?): {err}"
            ) from None
        v = p[hull.vertices]
        total = hull.volume  # the area, in 2-D
        while len(v) > 3:
            prev, nxt = np.roll(v, 1, axis=0), np.roll(v, -1, axis=0)
            a, b = v - prev, nxt - prev
            tri = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
            i = int(np.argmin(tri))
            if tri[i] >= area_tolerance * total:
                break
            v = np.delete(v, i, axis=0)
        return cls(v)

    @property
    def area(self):
        x, y = self.vertices.T
        return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

    @property
    def bounds(self):
        """(x_min, y_min), (x_max, y_max)."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def is_rectangle(self):
        if len(self.vertices) != 4:
            return False
        lo, hi = self.bounds
        return np.isclose(self.area, np.prod(hi - lo), rtol=1e-9)

    def contains(self, points, tol=1e-9):
        """Whether each (x, y) lies inside or on the boundary (even-odd rule)."""
        p = np.atleast_2d(np.asarray(points, dtype=float))
        x, y = p[:, 0:1], p[:, 1:2]
        a = self.vertices
        b = np.roll(a, -1, axis=0)
        ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
        crosses = (ay > y) != (by > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = ax + (y - ay) * (bx - ax) / (by - ay)
        inside = np.count_nonzero(crosses & (x < x_cross), axis=1) % 2 == 1
        return inside | (self.distance_to_boundary(p) <= tol)

    def distance_to_boundary(self, points):
        """Distance of each point to the polygon's edges, m."""
        p = np.atleast_2d(np.asarray(points, dtype=float))[:, None, :]
        a = self.vertices[None]
        ab = np.roll(self.vertices, -1, axis=0)[None] - a
        t = np.clip(np.sum((p - a) * ab, axis=2) / np.sum(ab * ab, axis=2), 0.0, 1.0)
        closest = a + t[..., None] * ab
        return np.min(np.linalg.norm(p - closest, axis=2), axis=1)

    def grid(self, n=100, spacing=None):
        """Candidates: a regular grid over the bounding box, kept inside.

        Args:
            n: Grid points along each side of the bounding box (ignored if
                ``spacing`` is given).
            spacing: Grid spacing, m.

        Returns:
            (m, 2) candidate positions, m.
        """
        lo, hi = self.bounds
        if spacing is None:
            xs, ys = np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n)
        else:
            xs = np.arange(lo[0], hi[0] + 0.5 * spacing, spacing)
            ys = np.arange(lo[1], hi[1] + 0.5 * spacing, spacing)
        X, Y = np.meshgrid(xs, ys)
        pts = np.column_stack([X.ravel(), Y.ravel()])
        return pts[self.contains(pts)]

    def initial_design(self, n_interior=None, seed=0):
        """The paper's initial design: the boundary, then interior points.

        For a rectangle: its 4 corners and 15 uniformly spaced interior points
        (a 5 x 3 lattice at the centres of equal cells, the long side getting
        5) - the paper's 19-probe design of Examples 1-3. For any other
        polygon: its vertices (the paper's Example 4: 7) and ``n_interior``
        points uniformly distributed inside, as a centroidal Voronoi
        tessellation of the region (k-means on a dense grid, seeded; 12 in
        Example 4).

        Args:
            n_interior: Interior points; default 15 for a rectangle and 12
                otherwise.
            seed: Seed of the k-means initialization for general polygons.

        Returns:
            (k + n_interior, 2) positions, boundary first, m.
        """
        boundary = self.vertices.copy()
        if n_interior is not None and n_interior < 0:
            raise ValueError(f"n_interior must be at least 0, not {n_interior}")
        if n_interior == 0:
            return boundary
        if self.is_rectangle():
            n_interior = 15 if n_interior is None else n_interior
            interior = self._lattice(n_interior)
        else:
            n_interior = 12 if n_interior is None else n_interior
            interior = self._centroidal(n_interior, seed)
        return np.vstack([boundary, interior])

    def _lattice(self, count):
        lo, hi = self.bounds
        span = hi - lo
        # rows x cols = count with cols / rows closest to the aspect ratio.
        best = None
        for rows in range(1, count + 1):
            if count % rows:
                continue
            cols = count // rows
            err = abs(np.log((cols / rows) / (span[0] / span[1])))
            if best is None or err < best[0]:
                best = (err, rows, cols)
        _, rows, cols = best
        xs = lo[0] + (np.arange(cols) + 0.5) * span[0] / cols
        ys = lo[1] + (np.arange(rows) + 0.5) * span[1] / rows
        X, Y = np.meshgrid(xs, ys)
        return np.column_stack([X.ravel(), Y.ravel()])

    def _centroidal(self, count, seed):
        dense = self.grid(n=120)
        lo, hi = self.bounds
        scale = np.max(hi - lo)
        rng = np.random.default_rng(seed)
        centres, _ = kmeans2((dense - lo) / scale, count, iter=50, minit="++", seed=rng)
        centres = centres * scale + lo
        # A centroid of a non-convex cell can fall outside: snap it back.
        outside = np.flatnonzero(~self.contains(centres))
        for i in outside:
            centres[i] = dense[np.argmin(np.linalg.norm(dense - centres[i], axis=1))]
        return centres
