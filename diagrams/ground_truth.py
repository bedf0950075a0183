"""The exhaustive-grid stiffness map of a scenario, by static posed indentation.

As the paper built its ground truth by probing every point of a grid, the
probe is posed at the 10 depths of the paper's protocol (0.3 to 3 mm) along
the true surface normal at each grid point of the ROI, and the line-fit
slope of the normal force against depth is the stiffness there. Forces come
from the scene graph with no dynamics (``StaticProbe``).
"""

import hashlib
import io
import os
import time
import warnings
from dataclasses import dataclass

import numpy as np

from diagrams.static_probe import PAPER_DEPTHS, StaticProbe
from models.features import top_surface
from models.scenarios import X_WC, organ_mesh
from models.world import populate_world
from systems.estimation.domain import RegionOfInterest


@dataclass
class ScenarioGroundTruth:
    """A scenario's stiffness on a grid over its ROI (robot frame W = R).

    Attributes:
        roi: The ROI in the robot frame's x-y plane.
        grid: (m, 2) grid points, m.
        points: (m, 3) surface points below them, m.
        normals: (m, 3) outward surface normals there.
        stiffness: (m,) line-fit slope, N/m.
        wall_time_s: Time to compute it.
    """

    roi: RegionOfInterest
    grid: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    stiffness: np.ndarray
    wall_time_s: float
    # Read from the cache (``cached_scenario_ground_truth``), not computed.
    cached: bool = False

    def to_csv(self, path):
        np.savetxt(
            path,
            np.column_stack([self.grid, self.points[:, 2], self.normals, self.stiffness]),
            delimiter=",",
            header="x_m,y_m,z_m,normal_x,normal_y,normal_z,stiffness_N_per_m",
            comments="",
        )


def scenario_ground_truth(scenario, spacing=None, probe=None, depths=PAPER_DEPTHS, organ_C=None):
    """The exhaustive-grid ground truth of a scenario.

    Args:
        scenario: A ``Scenario``.
        spacing: Grid spacing, m (default the scenario's).
        probe: A ``StaticProbe`` of the scenario, if already built.
        depths: Indentation depths, m.
        organ_C: The organ mesh, if already made.

    Returns:
        ScenarioGroundTruth.
    """
    t0 = time.perf_counter()
    mesh_C = organ_mesh(scenario) if organ_C is None else organ_C
    if probe is None:
        probe = StaticProbe(
            lambda plant: populate_world(plant, scenario, mesh_C), scenario.probe.radius_m
        )
    roi = RegionOfInterest(scenario.roi_xy_m)
    grid = roi.grid(spacing=spacing or scenario.ground_truth_spacing_m)
    mesh_W = mesh_C.copy().apply_transform(X_WC(scenario))
    if scenario.pose_seed is None:
        points, normals = top_surface(mesh_W, grid, "roi_xy_m")
    else:
        # A drawn pose may move part of the organ from under the ROI: the
        # truth is what is there.
        points, normals = top_surface(mesh_W, grid, missing="nan")
        over = np.all(np.isfinite(points), axis=1)
        grid, points, normals = grid[over], points[over], normals[over]
    stiffness = np.array(
        [probe.stiffness(p, n, depths) for p, n in zip(points, normals, strict=True)]
    )
    return ScenarioGroundTruth(roi, grid, points, normals, stiffness, time.perf_counter() - t0)


# Bumped when what the ground truth computes changes (the depths' rule, the
# fit, the grid), so that no cached map made by other code is read.
_CACHE_VERSION = "1"
# The arrays a cached map keeps (the ROI is the scenario's).
_CACHED_FIELDS = ("grid", "points", "normals", "stiffness")


def ground_truth_key(scenario, mesh_C, probe, spacing=None, depths=PAPER_DEPTHS):
    """The content key of a scenario's ground truth: what it is computed from.

    The tissue (the organ's and the features' configuration and the
    tetrahedra the probe presses, by their digests: the default mesher is
    not deterministic), the organ's surface, its true pose, the probe, the
    ROI and grid, the depths, the plant's contact settings, and the
    versions of this code and of Drake. The sensor, the estimator and the
    budget do not enter: Example 1 and 2 share their truth.
    """
    import pydrake

    from models.scenarios import X_CR
    from models.tetmesh import _key_vertices

    h = hashlib.sha256()
    h.update(f"{_CACHE_VERSION} {getattr(pydrake, '__version__', '')}".encode())
    for part in (scenario.plant_config, scenario.probe, scenario.organ, scenario.roi_xy_m):
        h.update(repr(part).encode())
    h.update(f"{spacing or scenario.ground_truth_spacing_m:.9g}".encode())
    h.update(np.round(np.asarray(X_CR(scenario), dtype=float), 12).tobytes())
    h.update(np.asarray(depths, dtype=float).tobytes())
    h.update(_key_vertices(mesh_C.vertices).tobytes())
    h.update(np.ascontiguousarray(mesh_C.faces, dtype=np.int64).tobytes())
    for name in sorted(probe.tissue.files):
        h.update(f"{name} {probe.tissue.files[name]['digest']}".encode())
    return h.hexdigest()[:20]


def cached_scenario_ground_truth(scenario, mesh_C, probe, spacing=None, depths=PAPER_DEPTHS):
    """``scenario_ground_truth``, read from the cache when it was made before.

    Kept by content (``ground_truth_key``) in ``$PALPATION_CACHE/ground_truth``
    (default ~/.cache/palpation); ``PALPATION_GROUND_TRUTH_CACHE=0`` turns
    the cache off. A cache file that cannot be read is made again, with a
    warning.
    """
    from models.tetmesh import _atomic_write_bytes, cache_dir

    if os.environ.get("PALPATION_GROUND_TRUTH_CACHE", "1") == "0":
        return scenario_ground_truth(scenario, spacing, probe, depths, mesh_C)
    t0 = time.perf_counter()
    key = ground_truth_key(scenario, mesh_C, probe, spacing, depths)
    path = os.path.join(cache_dir("ground_truth"), f"{key}.npz")
    if os.path.exists(path):
        try:
            with np.load(path) as f:
                fields = {k: f[k] for k in _CACHED_FIELDS}
            return ScenarioGroundTruth(
                RegionOfInterest(scenario.roi_xy_m),
                **fields,
                wall_time_s=time.perf_counter() - t0,
                cached=True,
            )
        except (OSError, ValueError, KeyError) as err:
            warnings.warn(
                f"the cached ground truth {path} cannot be read ({err}); making it again",
                stacklevel=2,
            )
    truth = scenario_ground_truth(scenario, spacing, probe, depths, mesh_C)
    buffer = io.BytesIO()
    np.savez(buffer, **{k: getattr(truth, k) for k in _CACHED_FIELDS})
    _atomic_write_bytes(path, buffer.getvalue())
    return truth
