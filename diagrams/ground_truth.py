"""The exhaustive-grid stiffness map of a scenario, by static posed indentation.

As the paper built its ground truth by probing every point of a grid, the
probe is posed at the 10 depths of the paper's protocol (0.3 to 3 mm) along
the true surface normal at each grid point of the ROI, and the line-fit
slope of the normal force against depth is the stiffness there. Forces come
from the scene graph with no dynamics (``StaticProbe``).
"""

import time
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
