"""The CAD surface the registration matches probed points to: exact closest points and normals."""

import atexit
import os
import weakref

import igl
import numpy as np
import trimesh

from systems.estimation.errors import RegistrationError

# libigl's AABB trees held by live SurfaceModels. A model kept alive to the
# end (inside a Drake diagram, say) would make nanobind report "leaked
# instances" at exit: the trees are released before the interpreter stops.
_LIVE_MODELS = weakref.WeakSet()


@atexit.register
def _release_trees():
    for model in list(_LIVE_MODELS):
        model._tree = model._ray_tree = None


class SurfaceModel:
    """A CAD surface mesh with exact closest-point queries and their normals.

    Closest points come from libigl's AABB tree (built once, exact). The
    normal at a closest point is its triangle's normal: inside a triangle the
    closest point of a point below the surface lies straight along that
    normal, so the CMU's target p_C - n_C F / c stays on the line through
    the point, and a point pushed d along the normal is found again at
    depth d exactly. ``smooth_normals=True`` blends the vertex normals
    instead (continuous over edges, but off that line by up to the angle
    between neighbouring faces).

    Args:
        mesh: A ``trimesh.Trimesh`` in m, or anything with ``vertices`` and
            ``faces``. Its faces must be wound so that normals point out of
            the tissue.
        smooth_normals: Blend vertex normals instead of face normals.

    Raises:
        RegistrationError: if ``mesh`` is not a triangle mesh with area.
    """

    def __init__(self, mesh, smooth_normals=False):
        if isinstance(mesh, trimesh.Scene):
            geometries = list(mesh.geometry.values())
            if len(geometries) != 1:
                raise RegistrationError(
                    f"the CAD file holds a scene of {len(geometries)} geometries; "
                    "give a file with one organ surface mesh"
                )
            mesh = geometries[0]
        faces = getattr(mesh, "faces", None)
        vertices = getattr(mesh, "vertices", None)
        if faces is None or vertices is None or len(faces) == 0:
            raise RegistrationError(
                f"the CAD model is a {type(mesh).__name__} with no triangle faces, "
                "not a surface mesh: give an OBJ/STL/PLY triangle mesh"
            )
        if not isinstance(mesh, trimesh.Trimesh):
            mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
        V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        if not np.all(np.isfinite(V)):
            raise RegistrationError("the CAD mesh has NaN or infinite vertices")
        if F.shape[1] != 3:
            raise RegistrationError("the CAD mesh must be made of triangles")
        if mesh.area <= 0:
            raise RegistrationError("the CAD mesh has zero area")
        self.mesh = mesh
        self._V, self._F = V, F
        self.smooth_normals = smooth_normals
        self._vertex_normals = np.asarray(mesh.vertex_normals, dtype=float)
        self._face_normals = np.asarray(mesh.face_normals, dtype=float)
        self._tree = igl.AABB()
        self._tree.init(V, F)
        self._ray_tree = None
        _LIVE_MODELS.add(self)

    def __deepcopy__(self, memo):
        # Immutable once built: a copied estimate (a cloned Drake context)
        # shares the CAD model and its AABB trees.
        return self

    @classmethod
    def load(cls, path, scale=1.0):
        """Load an OBJ/STL/PLY file; ``scale`` converts its units to m."""
        path = os.fspath(path)
        if not os.path.exists(path):
            raise RegistrationError(f"no CAD mesh at {path}")
        if os.path.isdir(path):
            raise RegistrationError(f"{path} is a folder: give the CAD mesh file itself")
        try:
            mesh = trimesh.load(path, force=None, process=True)
        except ImportError as err:
            # trimesh reaches for a text-encoding detector when a text format
            # (OBJ) does not decode: the file is binary or damaged.
            raise RegistrationError(
                f"{path} could not be read as a triangle mesh: it is not valid "
                f"{os.path.splitext(path)[1].lstrip('.').upper() or 'mesh'} text (binary or "
                "damaged?); export the organ again as OBJ, STL or PLY"
            ) from err
        except Exception as err:  # trimesh raises many types for a bad file
            raise RegistrationError(f"{path} could not be read as a triangle mesh: {err}") from err
        if scale != 1.0 and hasattr(mesh, "apply_scale"):
            mesh.apply_scale(scale)
        try:
            return cls(mesh)
        except RegistrationError as err:
            raise RegistrationError(f"{path}: {err}") from None

    def closest(self, points):
        """Closest surface points and their normals.

        Args:
            points: (n, 3) query points in the CAD frame, m.

        Returns:
            (closest (n, 3), normals (n, 3), distances (n,), faces (n,)).
        """
        P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        d2, face, C = self._tree.squared_distance(self._V, self._F, P)
        if self.smooth_normals:
            w = trimesh.triangles.points_to_barycentric(self._V[self._F[face]], C)
            n = np.einsum("ij,ijk->ik", w, self._vertex_normals[self._F[face]])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
        else:
            n = self._face_normals[face]
        return C, n, np.sqrt(d2), face

    def raycast(self, origins, directions):
        """First hit of each ray on the surface.

        Args:
            origins: (n, 3) ray origins, m.
            directions: (n, 3) ray directions (need not be unit).

        Returns:
            (points (n, 3), normals (n, 3), hit (n,) bool); NaN where no hit.
        """
        O = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
        D = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
        # libigl's ray-triangle test has an absolute epsilon that misses
        # triangles of a few square millimetres given in m: cast in mm.
        if self._ray_tree is None:
            self._V_mm = self._V * 1e3
            self._ray_tree = igl.AABB()
            self._ray_tree.init(self._V_mm, self._F)
        face, t, _ = self._ray_tree.intersect_ray_first(self._V_mm, self._F, O * 1e3, D)
        t = t * 1e-3
        hit = face >= 0
        points = np.full(O.shape, np.nan)
        normals = np.full(O.shape, np.nan)
        if hit.any():
            points[hit] = O[hit] + t[hit, None] * D[hit]
            _, normals[hit], _, _ = self.closest(points[hit])
        return points, normals, hit
