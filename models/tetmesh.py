"""Tetrahedral meshes for compliant hydroelastic geometry, made from closed surfaces.

Drake replaces a compliant ``.obj`` by its convex hull, so a non-convex organ
needs a tetrahedral ``.vtk``. This module tetrahedralizes a closed triangle
surface with one of two meshers:

- ``ftetwild`` (the default; fTetWild through the ``wildmeshing`` package,
  MPL-2.0): the boundary stays within an envelope of the input surface
  (``FTETWILD_EPSILON`` of the box diagonal; measured within 0.1 mm over
  the scenarios' ROIs by ``analysis/bench_tetmesh.py``), robust to
  self-intersecting input. It is not deterministic: the same surface
  meshed twice gives slightly different tetrahedra (and a probe reads
  a little differently). A mesh is made once per cache and reused, each
  file's ``digest`` says which one a run used, and copying the cache
  (``$PALPATION_CACHE``) reproduces a run on another machine. The package's
  four scenarios ship their tetrahedra (``models/meshes/``): every machine
  simulates the same tissue for them;
- ``tetgen`` (opt-in, ``pip install -e .[tetgen]``; TetGen's core is
  AGPL-3.0, and a toolkit shipped with it inherits that licence):
  boundary-preserving, the mesh's boundary is the input surface,
  subdivided only on its own facets; deterministic.

It orients every tetrahedron the way Drake's ``VolumeMesh`` expects,
removes the tetrahedra whose four vertices all lie on the boundary (Drake
gives them zero pressure: holes in the field) with
``RefineVolumeMeshIntoVtkFileContents``, and caches the result by content,
so the same surface and settings are meshed once.

Drake's pressure field on such a mesh is p = E * dist(v, boundary) / H at
each vertex v, linear inside each tetrahedron, with H the largest such
distance in the mesh: the pressure gradient at the surface, and so the
tissue's stiffness, is E / H and depends on the whole shape.
"""

import contextlib
import hashlib
import os
import sys
import tempfile
import warnings

import numpy as np
import trimesh

# Bump when the meshing changes, so cached files of an older version are not used.
_VERSION = "tet-3"

MESHERS = ("ftetwild", "tetgen")
# Tetrahedra shipped with the package (the four scenarios' organs and
# features), by the cache's file names: a cache without a surface's mesh
# takes the shipped one before it meshes anew.
SHIPPED_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "meshes")
DEFAULT_MESHER = "ftetwild"
# fTetWild's envelope: the boundary stays within this fraction of the
# surface's bounding-box diagonal of the input (0.07 mm on the 138 mm phantom).
FTETWILD_EPSILON = 5e-4
# ... and its ideal edge length, as a fraction of the same diagonal; the
# tetrahedra are made no larger than ``max_volume`` allows either, nor than
# FTETWILD_THIN of the surface's thinnest extent (a 4 mm artery is resolved
# by 1 mm tetrahedra, not spanned by one).
FTETWILD_EDGE = 0.05
FTETWILD_THIN = 0.25


class TetMeshError(ValueError):
    """A surface that cannot be tetrahedralized; says what is wrong with it."""


def cache_dir(kind="meshes"):
    """Where generated files of a ``kind`` are kept: under ``$PALPATION_CACHE``
    or ~/.cache/palpation (meshes; ground_truth, ``diagrams.ground_truth``)."""
    root = os.environ.get("PALPATION_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "palpation"
    )
    path = os.path.join(root, kind)
    os.makedirs(path, exist_ok=True)
    return path


def check_closed(mesh, name="mesh"):
    """Raise TetMeshError unless ``mesh`` is a closed, consistently oriented surface."""
    if len(mesh.faces) < 4:
        raise TetMeshError(f"{name}: {len(mesh.faces)} faces; a closed surface needs 4 or more")
    if not mesh.is_watertight:
        raise TetMeshError(
            f"{name} is not closed (watertight): it has open edges or holes; repair it "
            "(e.g. trimesh.repair.fill_holes, or pymeshfix) before using it as tissue"
        )
    if not mesh.is_winding_consistent:
        raise TetMeshError(f"{name}: its faces are not consistently oriented")
    if mesh.volume <= 0:
        raise TetMeshError(f"{name}: its normals point inward (negative volume); invert it")


def repair_self_intersections(mesh):
    """The outer hull of a self-intersecting closed surface (exact, CGAL via libigl).

    Where faces cross, the surface is cut along the crossing and the parts
    inside the organ are discarded; everywhere else it is unchanged.

    Returns:
        (trimesh.Trimesh, number of intersecting face pairs).
    """
    import igl.copyleft.cgal as cgal

    V = np.asarray(mesh.vertices, dtype=float)
    F = np.asarray(mesh.faces, dtype=np.int64)
    pairs = len(cgal.remesh_self_intersections(V, F)[2])
    HV, HF = cgal.outer_hull(V, F)[:2]
    fixed = trimesh.Trimesh(HV, HF, process=True)
    check_closed(fixed, "the repaired surface")
    return fixed, pairs


def tetrahedralize(mesh, max_volume, min_ratio=2.0, repaired=False, mesher=DEFAULT_MESHER):
    """Tetrahedralize a closed surface with ``mesher`` (see the module docstring).

    Args:
        mesh: Closed trimesh.Trimesh, m.
        max_volume: Largest tetrahedron volume, m^3.
        min_ratio: TetGen's radius-edge quality bound (the ``q`` switch).
        repaired: Internal: the surface is already a repaired outer hull.
        mesher: "ftetwild" or "tetgen".

    Returns:
        (vertices (n, 3) m, tetrahedra (k, 4) int), oriented for Drake.
    """
    if mesher == "ftetwild":
        check_closed(mesh)
        return _ftetwild(mesh, max_volume)
    if mesher != "tetgen":
        raise TetMeshError(f"unknown mesher {mesher!r}: use one of {', '.join(MESHERS)}")
    return _tetgen(mesh, max_volume, min_ratio, repaired)


def _ftetwild(mesh, max_volume):
    """fTetWild (wildmeshing): the boundary within the envelope of the surface."""
    try:
        import wildmeshing
    except ImportError as err:
        raise TetMeshError(
            f"the ftetwild mesher needs the wildmeshing package ({err}): pip install wildmeshing"
        ) from None
    scale = 1e3  # in mm, as for TetGen
    diagonal = float(np.linalg.norm(mesh.extents))
    # A regular tetrahedron of volume V has edges (6 sqrt(2) V)^(1/3).
    thin = FTETWILD_THIN * float(np.min(_principal_extents(mesh)))
    edge = min(FTETWILD_EDGE * diagonal, (6 * np.sqrt(2) * max_volume) ** (1 / 3), thin) / diagonal
    # It prints its thread count whatever the log level, and writes
    # __tracked_surface.stl into the working directory: both kept out of sight.
    with _in_scratch():
        tetra = wildmeshing.Tetrahedralizer(
            epsilon=FTETWILD_EPSILON, edge_length_r=edge, coarsen=False, max_threads=0
        )
        tetra.set_log_level(6)
        tetra.set_mesh(
            np.asarray(mesh.vertices, dtype=float) * scale,
            np.asarray(mesh.faces, dtype=np.int32),
        )
        tetra.tetrahedralize()
        vertices, tets = tetra.get_tet_mesh()[:2]
    vertices = np.asarray(vertices, dtype=float) / scale
    tets = np.asarray(tets, dtype=np.int64)
    if len(tets) == 0:
        raise TetMeshError("fTetWild made no tetrahedra of the surface: is it closed?")
    return vertices, orient_for_drake(vertices, tets)


def _principal_extents(mesh):
    """The surface's extents along its principal axes (a diagonal tube's
    thickness, not its bounding box's), m."""
    points = np.asarray(mesh.vertices, dtype=float)
    centred = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    projected = centred @ axes.T
    return projected.max(axis=0) - projected.min(axis=0)


def _tetgen(mesh, max_volume, min_ratio=2.0, repaired=False):
    """Boundary-preserving quality tetrahedralization with TetGen.

    Args:
        mesh: Closed trimesh.Trimesh, m.
        max_volume: Largest tetrahedron volume, m^3.
        min_ratio: TetGen's radius-edge quality bound (the ``q`` switch).
        repaired: Internal: the surface is already a repaired outer hull.

    A self-intersecting surface (a common fault of meshes made elsewhere; the
    shared liver has 7 crossing face pairs) is replaced by its outer hull,
    with a warning.

    Returns:
        (vertices (n, 3) m, tetrahedra (k, 4) int), oriented for Drake.
    """
    try:
        import tetgen
    except ImportError as err:
        raise TetMeshError(
            f"the tetgen mesher needs the tetgen package ({err}): pip install -e '.[tetgen]' "
            "(TetGen's core is AGPL-3.0), or use the default mesher, ftetwild"
        ) from None

    check_closed(mesh)
    # TetGen's tolerances are relative, but work in mm anyway: its output is
    # then free of the 1e-9-scale coordinates that trip exact predicates.
    scale = 1e3
    # TetGen merges nearly coplanar input facets (on a coarsely meshed flank,
    # moving its boundary up to 0.3 mm); keeping them apart ("M") would cost
    # 2.6x the tetrahedra. The finely meshed probed top is exact either way.
    switches = f"pq{min_ratio}a{max_volume * scale**3:.6g}Q"
    tg = tetgen.TetGen(
        np.asarray(mesh.vertices, dtype=float) * scale, np.asarray(mesh.faces, dtype=np.int32)
    )
    try:
        # TetGen prints progress on the C stdout and leaves files of skipped
        # faces in the working directory when it fails.
        with _in_scratch():
            vertices, tets = tg.tetrahedralize(switches=switches)[:2]
    except RuntimeError as err:
        if "self-intersection" not in str(err) or repaired:
            raise TetMeshError(f"TetGen failed on the surface: {err}") from err
        fixed, pairs = repair_self_intersections(mesh)
        warnings.warn(
            f"the surface had {pairs} pairs of self-intersecting faces; meshed its outer "
            "hull instead (the same surface, less the parts inside it)",
            stacklevel=2,
        )
        return _tetgen(fixed, max_volume, min_ratio, repaired=True)
    vertices = np.asarray(vertices, dtype=float) / scale
    tets = np.asarray(tets, dtype=np.int64)
    return vertices, orient_for_drake(vertices, tets)


@contextlib.contextmanager
def _in_scratch():
    """The C stdout silenced and a scratch working directory: both meshers
    print progress there and write files into the working directory."""
    with _quiet_stdout(), tempfile.TemporaryDirectory() as scratch, contextlib.chdir(scratch):
        yield


@contextlib.contextmanager
def _quiet_stdout():
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def orient_for_drake(vertices, tets):
    """Reorder each tetrahedron (a, b, c, d) so that (b-a) x (c-a) . (d-a) > 0."""
    a, b, c, d = (vertices[tets[:, i]] for i in range(4))
    volume = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)
    tets = tets.copy()
    flip = volume < 0
    tets[flip, 1], tets[flip, 2] = tets[flip, 2].copy(), tets[flip, 1].copy()
    return tets


def vtk_text(vertices, tets):
    """A legacy ASCII VTK unstructured grid of tetrahedra (CELL_TYPES 10)."""
    lines = [
        "# vtk DataFile Version 3.0",
        "palpation tetrahedral mesh",
        "ASCII",
        "DATASET UNSTRUCTURED_GRID",
        f"POINTS {len(vertices)} double",
    ]
    lines += [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines.append(f"CELLS {len(tets)} {5 * len(tets)}")
    lines += [f"4 {a} {b} {c} {d}" for a, b, c, d in tets]
    lines.append(f"CELL_TYPES {len(tets)}")
    lines += ["10"] * len(tets)
    return "\n".join(lines) + "\n"


def _key_vertices(vertices, decimals=9):
    """The vertices as the cache key counts them: rounded to 1e-9 m (+0.0 folds -0.0)."""
    return np.round(np.ascontiguousarray(vertices, dtype=np.float64), decimals) + 0.0


def compliant_mesh_files(
    mesh, max_volume, name="tissue", directory=None, min_ratio=2.0, mesher=DEFAULT_MESHER
):
    """The tetrahedral ``.vtk`` and the visual ``.obj`` of a surface, cached by content.

    Args:
        mesh: Closed trimesh.Trimesh in its own frame, m.
        max_volume: Largest tetrahedron volume, m^3.
        name: Prefix of the file names.
        min_ratio: TetGen's radius-edge quality bound.
        directory: Cache folder (default ``cache_dir()``).
        mesher: "ftetwild" (default) or "tetgen".

    Returns:
        dict with ``vtk`` and ``obj`` paths, ``key`` (the content hash),
        ``cached`` (whether they already existed), and ``tetrahedra``.
    """
    from pydrake.geometry import RefineVolumeMeshIntoVtkFileContents

    check_closed(mesh, name)
    directory = directory or cache_dir()
    h = hashlib.sha1()
    h.update(_VERSION.encode())
    # The vertices to the nanometre: a generated organ's surface differs in
    # its last bits from one machine (numpy build, CPU) to another (numpy's
    # vectorized sin and cos), and the exact bits would miss the shipped
    # tetrahedra of the very same surface.
    h.update(_key_vertices(mesh.vertices).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(f"{max_volume:.9g} {min_ratio:.6g} {mesher}".encode())
    if mesher == "ftetwild":
        h.update(f"{FTETWILD_EPSILON:.6g} {FTETWILD_EDGE:.6g} {FTETWILD_THIN:.6g}".encode())
    key = h.hexdigest()[:16]
    vtk = os.path.join(directory, f"{name}-{key}.vtk")
    obj = os.path.join(directory, f"{name}-{key}.obj")
    # One process meshes a surface, the others wait and read its files:
    # fTetWild is not deterministic (the same surface meshed twice gives
    # slightly different tetrahedra), so two workers of one sweep must not
    # each make their own.
    with _locked(os.path.join(directory, f"{name}-{key}.lock")):
        cached = os.path.exists(vtk) and os.path.exists(obj)
        if not cached:
            shipped = os.path.join(SHIPPED_DIR, os.path.basename(vtk))
            if os.path.exists(shipped):
                # The package's scenarios ship the tetrahedra their reported
                # numbers were made with (the default mesher is not deterministic).
                with open(shipped) as f:
                    refined = f.read()
            else:
                vertices, tets = tetrahedralize(mesh, max_volume, min_ratio, mesher=mesher)
                raw = vtk_text(vertices, tets)
                refined = RefineVolumeMeshIntoVtkFileContents(_memory_source(raw))
            _atomic_write(vtk, refined)
            _atomic_write(obj, trimesh.exchange.obj.export_obj(mesh, include_normals=True))
    n_tets = _count_cells(vtk)
    with open(vtk, "rb") as f:
        digest = hashlib.sha1(f.read()).hexdigest()[:16]
    return {
        "vtk": vtk,
        "obj": obj,
        "key": key,
        "cached": cached,
        "tetrahedra": n_tets,
        # The tetrahedra's own content: what a run's tissue was, to compare
        # runs made with different caches.
        "digest": digest,
    }


@contextlib.contextmanager
def _locked(path):
    """An exclusive lock on ``path`` across processes (POSIX flock)."""
    import fcntl

    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _memory_source(text):
    from pydrake.common import MemoryFile
    from pydrake.geometry import InMemoryMesh, MeshSource

    return MeshSource(InMemoryMesh(mesh_file=MemoryFile(text, ".vtk", "tissue.vtk")))


def _atomic_write(path, text):
    _atomic_write_bytes(path, text.encode())


def _atomic_write_bytes(path, data):
    """``data`` to ``path`` whole or not at all (a reader never sees half a file)."""
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _count_cells(vtk_path):
    with open(vtk_path) as f:
        for line in f:
            if line.startswith("CELLS"):
                return int(line.split()[1])
    return 0
