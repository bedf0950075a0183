"""Rotation vectors: the CMU's own exp and log maps against scipy."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from systems.estimation.pose import rotation_exp, rotation_log


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.2, 1.0, 3.0, np.pi - 1e-6, np.pi])
def test_exp_and_log_agree_with_scipy_over_the_whole_range(angle):
    rng = np.random.default_rng(3)
    for _ in range(20):
        axis = rng.normal(size=3)
        w = angle * axis / np.linalg.norm(axis)
        R = rotation_exp(w)
        np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        back = rotation_log(R)
        # Same rotation (at pi, w and -w are the same one), angle in [0, pi].
        np.testing.assert_allclose(rotation_exp(back), R, atol=1e-9)
        assert np.linalg.norm(back) <= np.pi + 1e-12
        if angle < 3.0:
            np.testing.assert_allclose(back, w, atol=1e-9)
            np.testing.assert_allclose(back, Rotation.from_matrix(R).as_rotvec(), atol=1e-9)
