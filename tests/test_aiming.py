"""Aiming a vertically descending ball so that it touches where the planner chose."""

import numpy as np
import trimesh

from systems.estimation.aiming import aim_for_contact, surface_normal_at
from systems.estimation.domain import RegionOfInterest
from systems.estimation.planner import ProbePlanner
from systems.estimation.pose import pose_from_parameters, transform_points
from systems.estimation.probe_log import ProbeRecord
from systems.estimation.surface import SurfaceModel

R_ORGAN, R_BALL = 0.05, 9e-3


def test_on_a_sphere_the_aimed_ball_touches_at_the_chosen_point():
    # An organ that is a sphere, placed in the robot frame by X_CR^-1.
    surface = SurfaceModel(trimesh.creation.icosphere(subdivisions=6, radius=R_ORGAN))
    X_CR = pose_from_parameters([0.004, -0.003, -0.02, 0.1, -0.05, 0.2])
    centre_R = transform_points(np.linalg.inv(X_CR), np.zeros((1, 3)))[0]
    for xy in ([0.0, 0.0], [0.01, -0.015], [-0.02, 0.02]):
        aim, n, source = aim_for_contact(np.array(xy), R_BALL, surface, X_CR)
        assert source == "cad"
        # A ball descending at ``aim`` first touches the sphere where the line
        # from the centre to the ball's centre crosses it.
        d = np.asarray(aim) - centre_R[:2]
        z = centre_R[2] + np.sqrt((R_ORGAN + R_BALL) ** 2 - d @ d)
        ball = np.r_[aim, z]
        touch = centre_R + R_ORGAN * (ball - centre_R) / np.linalg.norm(ball - centre_R)
        # Within the mesh's faceting (icosphere edges of 0.8 mm).
        assert np.linalg.norm(touch[:2] - xy) < 0.1e-3, (xy, touch)
        assert np.linalg.norm(n - (touch - centre_R) / R_ORGAN) < 0.01


def test_without_a_registration_a_near_probe_gives_the_normal_else_it_is_vertical():
    n_probe = np.array([0.3, 0.0, np.sqrt(1 - 0.09)])
    record = ProbeRecord(
        0, "ok", np.zeros(3), [0.01, 0.0, 0.0], n_probe, [[0.01, 0, 0]], [[0, 0, 1]]
    )
    n, source = surface_normal_at([0.012, 0.0], records=[record])
    assert source == "probe" and np.allclose(n, n_probe)
    n, source = surface_normal_at([0.03, 0.0], records=[record])
    assert source == "vertical" and np.allclose(n, [0, 0, 1])
    aim, _, _ = aim_for_contact([0.012, 0.0], R_BALL, records=[record])
    np.testing.assert_allclose(aim, [0.012 + R_BALL * 0.3, 0.0])


def test_a_tried_point_is_not_proposed_again():
    roi = RegionOfInterest([[0, 0], [0.02, 0], [0.02, 0.02], [0, 0.02]])
    planner = ProbePlanner(roi, "maxvar", grid_n=21, n_interior=0)
    for _ in range(4):
        planner.next_target()  # the corners
    planner.observe([0.01, 0.01], 500.0)
    first = planner.next_target()
    planner.mark_tried(first, 3e-3)
    second = planner.next_target()
    assert np.linalg.norm(second - first) > 3e-3
    planner.mark_tried([0.01, 0.01], 1.0)  # everything: the strategy may repeat
    assert roi.contains(planner.next_target()[None])[0]
