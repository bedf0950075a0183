import numpy as np
import pytest

from systems.estimation.domain import RegionOfInterest


def test_rectangle_design_is_four_corners_and_fifteen_interior():
    roi = RegionOfInterest.rectangle(0.0, 0.05, 0.0, 0.03)
    design = roi.initial_design()
    assert design.shape == (19, 2)
    np.testing.assert_allclose(design[:4], roi.vertices)
    assert roi.contains(design).all()
    interior = design[4:]
    assert np.all(roi.distance_to_boundary(interior) > 1e-3)
    assert len(np.unique(interior[:, 0])) == 5  # the long side gets 5


def test_polygon_design_is_its_vertices_and_twelve_interior():
    angles = np.linspace(0, 2 * np.pi, 8)[:-1]
    heptagon = 0.02 * np.column_stack([np.cos(angles), 0.7 * np.sin(angles)])
    roi = RegionOfInterest(heptagon)
    design = roi.initial_design()
    assert design.shape == (19, 2)  # the paper's Example 4: 7 + 12
    assert roi.contains(design).all()
    pair = np.linalg.norm(design[:, None] - design[None], axis=2)
    np.fill_diagonal(pair, np.inf)
    assert pair.min() > 3e-3  # spread out, no two points bunched


def test_non_convex_polygon_keeps_points_inside():
    roi = RegionOfInterest([[0, 0], [0.04, 0], [0.04, 0.04], [0.02, 0.01], [0, 0.04]])
    assert roi.contains(roi.initial_design()).all()
    grid = roi.grid(n=50)
    assert roi.contains(grid).all()
    assert not roi.contains([[0.02, 0.03]])[0]


@pytest.mark.parametrize(
    "vertices, match",
    [
        ([[0, 0], [1, 1]], "at least 3"),
        ([[0, 0], [0.01, 0.01], [0.02, 0.02]], "no area"),
        ([[0, 0], [np.nan, 0], [0, 1]], "NaN"),
    ],
)
def test_bad_polygons_are_named(vertices, match):
    with pytest.raises(ValueError, match=match):
        RegionOfInterest(vertices)


def test_hull_of_a_probed_grid_drops_its_sliver_vertices():
    rng = np.random.default_rng(0)
    X, Y = np.meshgrid(np.arange(0, 40e-3, 2e-3), np.arange(0, 30e-3, 2e-3))
    points = np.column_stack([X.ravel(), Y.ravel()]) + rng.normal(0, 0.1e-3, (X.size, 2))
    from scipy.spatial import ConvexHull

    full = ConvexHull(points)
    roi = RegionOfInterest.hull(points)
    assert len(roi.vertices) < len(full.vertices) and len(roi.vertices) <= 8
    assert roi.area > 0.97 * full.volume
    # Every vertex is a probe, and the region stays inside the data's hull.
    assert all(np.min(np.linalg.norm(points - v, axis=1)) < 1e-12 for v in roi.vertices)
    assert RegionOfInterest(points[full.vertices]).contains(roi.grid(n=50)).all()
    with pytest.raises(ValueError, match="on a line"):
        RegionOfInterest.hull(np.column_stack([np.arange(5.0), np.arange(5.0)]))
