"""The pose information a probe would add (systems.estimation.information)."""

import numpy as np
import pytest

from systems.estimation.information import (
    PoseInformation,
    pose_information,
    probe_information_gain,
)
from systems.estimation.point_to_plane import pose_jacobian
from systems.estimation.pose import invert, transform_points
from systems.estimation.synthetic import PAPER_X_CR, roi_over_apex, surface_below


def _random_touches(seed, k=30):
    rng = np.random.default_rng(seed)
    Q = rng.normal(size=(k, 3)) * 0.01
    n = rng.normal(size=(k, 3))
    return Q, n / np.linalg.norm(n, axis=1, keepdims=True)


def _mean_square_error(information, points, center):
    """tr(G S G^T) averaged over the points, by brute force."""
    S = np.linalg.inv(information)
    total = 0.0
    for d in points - center:
        skew = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
        G = np.hstack([-skew, np.eye(3)])
        total += np.trace(G @ S @ G.T)
    return total / len(points)


def _information_of_random_touches(seed):
    """(touches, their centroid, Jacobian, PoseInformation) of 30 random touches."""
    Q, n = _random_touches(seed)
    c = Q.mean(axis=0)
    J = pose_jacobian(Q, n, c)
    return Q, c, J, PoseInformation(np.eye(4), c, J.T @ J, Q)


@pytest.mark.parametrize("seed", range(3))
def test_gains_are_the_determinant_and_the_error_they_change(seed):
    Q, c, J, info = _information_of_random_touches(seed)
    q, m = _random_touches(seed + 10, k=4)
    j = pose_jacobian(q, m, c)
    for i in range(4):
        I_new = J.T @ J + np.outer(j[i], j[i])
        logdet = np.linalg.slogdet(I_new)[1] - np.linalg.slogdet(J.T @ J)[1]
        assert info.gain(q[i], m[i])[0] == pytest.approx(logdet, rel=1e-6)
        before = _mean_square_error(J.T @ J, Q, c)
        after = _mean_square_error(I_new, Q, c)
        assert info.rms_reduction(q[i], m[i])[0] == pytest.approx(
            (before - after) / before, rel=1e-6
        )


@pytest.mark.parametrize("seed", range(2))
def test_the_floor_is_the_rms_error_of_least_squares_under_touch_noise(seed):
    # Least squares on touches with white noise sigma along their normals
    # moves the pose by (J^T J)^-1 J^T e; its mean-square displacement over
    # other points, over many draws, is the floor squared.
    Q, c, J, info = _information_of_random_touches(seed)
    over = _random_touches(seed + 20, k=50)[0] * 1.5
    sigma = 2e-4
    rng = np.random.default_rng(seed)
    dx = np.linalg.solve(J.T @ J, J.T @ (sigma * rng.standard_normal((len(Q), 4000))))
    d = over - c
    moved = np.cross(dx[:3].T[:, None, :], d[None, :, :]) + dx[3:].T[:, None, :]
    observed = np.sqrt(np.mean(np.sum(moved**2, axis=2)))
    assert info.rms_floor(sigma, over) == pytest.approx(observed, rel=0.03)
    # Twice the noise, twice the floor; over the touches by default.
    assert info.rms_floor(2 * sigma, over) == pytest.approx(2 * info.rms_floor(sigma, over))
    assert info.rms_floor(sigma) == pytest.approx(
        sigma * np.sqrt(_mean_square_error(J.T @ J, Q, c)), rel=1e-6
    )


def test_a_probe_that_observes_what_the_touches_do_not_is_worth_most(phantom):
    # Touches on the phantom's flat top observe height and two tilts only;
    # one on a flank observes a sideways shift. The flank gains the most,
    # and a candidate off the organ gains nothing.
    X_CR = PAPER_X_CR
    roi = roi_over_apex(X_CR, half_width=0.004)
    top = roi.grid(n=5)
    hits, _, hit = surface_below(phantom, X_CR, top)
    touches_R = transform_points(invert(X_CR), hits[hit])
    info = pose_information(phantom, X_CR, touches_R)
    centre = touches_R[:, :2].mean(axis=0)
    candidates = np.array([centre, centre + [0.02, 0.0], centre + [0.5, 0.0]])
    for criterion in ("rms", "logdet"):
        g = probe_information_gain(phantom, info, candidates, criterion=criterion)
        assert g[1] > 3 * g[0] > 0 and g[2] == 0
    # A flank steeper than the gate is left out (it would add nothing): the
    # centre is 23 deg from +z of R here, the flank 40 deg.
    steep = probe_information_gain(phantom, info, candidates, max_normal_angle_deg=30.0)
    assert steep[0] > 0 and steep[1] == 0
    with pytest.raises(ValueError, match="criterion 'aopt'"):
        probe_information_gain(phantom, info, candidates, criterion="aopt")
