"""Rigid transforms as 4x4 matrices and the paper's six pose parameters.

The six parameters (x, y, z, theta_x, theta_y, theta_z) of the paper's
Table II are read here as Drake's roll-pitch-yaw: R = Rz(theta_z) Ry(theta_y)
Rx(theta_x) (rotations about the fixed x, then y, then z axes). The paper
does not state its convention; its angles are small enough (about 0.2 rad)
that the conventions differ by less than 0.03 rad.
"""

import numpy as np


def rotation_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rotation_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rotation_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def pose_from_parameters(params):
    """4x4 transform from (x, y, z [m], theta_x, theta_y, theta_z [rad])."""
    x, y, z, rx, ry, rz = np.asarray(params, dtype=float)
    T = np.eye(4)
    T[:3, :3] = rotation_z(rz) @ rotation_y(ry) @ rotation_x(rx)
    T[:3, 3] = [x, y, z]
    return T


def pose_parameters(T):
    """(x, y, z [m], theta_x, theta_y, theta_z [rad]) of a 4x4 transform."""
    T = np.asarray(T, dtype=float)
    R = T[:3, :3]
    ry = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    rx = np.arctan2(R[2, 1], R[2, 2])
    rz = np.arctan2(R[1, 0], R[0, 0])
    return np.array([T[0, 3], T[1, 3], T[2, 3], rx, ry, rz])


def pose_parameters_mm_deg(T):
    """The paper's Table II units: (x, y, z) in mm, angles in degrees."""
    p = pose_parameters(T)
    return np.concatenate([p[:3] * 1e3, np.degrees(p[3:])])


def transform_points(T, points):
    """Apply a 4x4 transform to (n, 3) points."""
    T = np.asarray(T, dtype=float)
    return np.asarray(points, dtype=float) @ T[:3, :3].T + T[:3, 3]


def invert(T):
    T = np.asarray(T, dtype=float)
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def rotation_angle(R):
    """Angle of a rotation matrix, rad."""
    c = (np.trace(np.asarray(R, dtype=float)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def rotation_about_point(R, center):
    """4x4 transform rotating by R about ``center`` (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = center - R @ center
    return T


def is_rigid(T, tol=1e-6):
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return (
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and np.linalg.det(R) > 0
        and np.allclose(T[3], [0, 0, 0, 1], atol=tol)
    )


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def cross(a, b):
    """a x b of (3,) vectors or (n, 3) rows, as ``np.cross`` computes it (the
    same products and differences, so the same bits) without its axis
    handling, which was most of its cost on the registration's small
    arrays (a tenth of a session's registration time)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotation_exp(w):
    """The rotation matrix of a rotation vector (axis times angle, rad): Rodrigues."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    K = _skew(w)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (np.sin(theta) / theta) * K + ((1 - np.cos(theta)) / theta**2) * K @ K


def rotation_log(R):
    """The rotation vector (axis times angle in [0, pi], rad) of a rotation matrix.

    The inverse of ``rotation_exp``; scipy's ``Rotation.as_rotvec`` gives the
    same, at about 30 times the cost for one matrix (it was a third of the
    CMU's time).
    """
    R = np.asarray(R, dtype=float)
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arctan2(np.linalg.norm(v), c))  # well conditioned at 0 and pi
    if theta < 1e-6:
        return v  # sin(theta) ~ theta
    if theta < np.pi - 1e-4:
        return v * (theta / np.sin(theta))
    # Near pi the skew part vanishes: the axis from the symmetric part,
    # (R + R^T) / 2 = cos(theta) I + (1 - cos(theta)) a a^T.
    B = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
    k = int(np.argmax(np.diag(B)))
    axis = B[:, k] / np.sqrt(B[k, k])
    if np.dot(axis, v) < 0:
        axis = -axis
    return theta * axis / np.linalg.norm(axis)
