"""What a probe would add to the registration: the pose's Fisher information.

A touch at point q with outward normal n (CAD frame C) measures the pose
along n only: linearized at the current estimate, its point-to-plane
residual changes by j . dx with j = [(q - c) x n, n] for a small rotation
about the touches' centroid c and a translation dx (Censi 2007, "An
accurate closed-form estimate of ICP's covariance"; the Jacobian of
``point_to_plane.refine_point_to_plane``). With independent noise of one
variance on every touch, the information of k touches is J^T J over that
variance, and a new touch j adds

    log det(I + j j^T) - log det(I) = log(1 + j^T I^-1 j)

(the matrix determinant lemma): its leverage against what is known
(``PoseInformation.gain``, D-optimality). What the joint strategy uses is
the fraction of the predicted mean-square registration error over the
touches that the touch removes (``PoseInformation.rms_reduction``,
I-optimality). The noise variance cancels from both, so neither needs a
noise model. A candidate where the organ is not under the ROI adds
nothing (gain 0).

The candidate's touch is predicted on the registered CAD model: a vertical
ray in the robot frame R at the candidate's (x, y), as the probe descends
(``aiming.surface_normal_at``).
"""

from dataclasses import dataclass

import numpy as np
import trimesh

from systems.estimation.point_to_plane import ProbeGates, pose_jacobian
from systems.estimation.pose import _skew, invert, transform_points

_DOWN = np.array([0.0, 0.0, -1.0])
DEFAULT_MAX_NORMAL_ANGLE_DEG = ProbeGates().max_normal_angle_deg


@dataclass(frozen=True)
class PoseInformation:
    """The touches' point-to-plane information at a registration X_CR.

    Attributes:
        transform: 4x4 X_CR it is linearized at.
        center: (3,) the touches' centroid in C, m (the rotation's origin).
        information: (6, 6) J^T J of the touches (units of 1/noise variance).
        touches_C: (k, 3) the touches in C, m.
    """

    transform: np.ndarray
    center: np.ndarray
    information: np.ndarray
    touches_C: np.ndarray

    def rms_reduction(self, points_C, normals_C, over_C=None):
        """The fraction by which a touch at each point would lower the predicted
        mean-square registration error over ``over_C`` (default: the touches).

        With the pose covariance S = I^-1 (up to the noise variance) and M
        the mean of G^T G over the points, G = [-[p - c]x, 1] the
        displacement of a point under a small pose change, the mean-square
        error is tr(S M); a touch j lowers it by j^T S M S j / (1 + j^T S j)
        (Sherman-Morrison). The design criterion is the metric the paper
        reports, its RMS over the probed points ("I-optimality"; Atkinson,
        Donev & Tobias, *Optimum Experimental Designs*, 2007, ch. 10).
        """
        J = pose_jacobian(np.atleast_2d(points_C), np.atleast_2d(normals_C), self.center)
        S = self._covariance()
        M = self._displacement_moment(over_C)
        SJ = J @ S
        num = np.einsum("ij,jk,ik->i", SJ, M, SJ)
        den = (1.0 + np.einsum("ij,ij->i", SJ, J)) * np.trace(S @ M)
        return np.maximum(num / den, 0.0)

    def rms_floor(self, sigma, over_C=None):
        """The predicted RMS registration error over ``over_C`` (default: the
        touches) of a least-squares fit to these touches with independent
        noise of ``sigma`` along each normal: sigma sqrt(tr(S M)), S = I^-1
        and M as in ``rms_reduction``, m. What the design leaves to the
        noise alone; a bias the touches share is not in it."""
        return float(sigma) * float(
            np.sqrt(np.trace(self._covariance() @ self._displacement_moment(over_C)))
        )

    def _covariance(self):
        # Regularized: with few touches some direction may be unobserved, and
        # a touch that observes it is then worth the most (a large finite gain).
        # Relative to each diagonal entry: rotations (rad) and translations (m)
        # differ in scale by the lever arm squared.
        d = np.diag(self.information)
        d = np.maximum(d, 1e-12 * max(d.max(), 1e-30))
        return np.linalg.inv(self.information + 1e-9 * np.diag(d))

    def _displacement_moment(self, over_C):
        """The mean of G^T G over the points, G = [-[d]x, I] with d = p - c.

        G^T G = [[|d|^2 I - d d^T, [d]x], [-[d]x, I]], so the mean needs only
        the points' second moment and their mean (zero over the touches).
        """
        P = self.touches_C if over_C is None else np.atleast_2d(over_C)
        d = P - self.center
        second = d.T @ d / len(d)
        mean = _skew(d.mean(axis=0))
        return np.block([[np.trace(second) * np.eye(3) - second, mean], [-mean, np.eye(3)]])

    def gain(self, points_C, normals_C):
        """log(1 + j^T I^-1 j) of touches at ``points_C`` with ``normals_C`` (C), nats."""
        J = pose_jacobian(np.atleast_2d(points_C), np.atleast_2d(normals_C), self.center)
        inv = self._covariance()
        return np.log1p(np.maximum(np.einsum("ij,jk,ik->i", J, inv, J), 0.0))


def pose_information(surface, X_CR, touch_points):
    """The ``PoseInformation`` of touches at ``touch_points`` (R, m) posed by X_CR."""
    T = np.asarray(X_CR, dtype=float)
    A = np.asarray(touch_points, dtype=float).reshape(-1, 3)
    if len(A) == 0:
        raise ValueError("no touches to compute the pose information from")
    Q = transform_points(T, A)
    _, n, _, _ = surface.closest(Q)
    center = Q.mean(axis=0)
    J = pose_jacobian(Q, n, center)
    return PoseInformation(T, center, J.T @ J, Q)


def predicted_touches(surface, X_CR, xy):
    """Where vertical descents at (x, y) in R meet the CAD posed by X_CR.

    Returns:
        (points (k, 3), normals (k, 3), hit (k,)) in C; NaN where no hit.
    """
    T = np.asarray(X_CR, dtype=float)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    corners = trimesh.bounds.corners(surface.mesh.bounds)
    top = transform_points(invert(T), corners).max(axis=0)[2] + 0.01
    origins = transform_points(T, np.column_stack([xy, np.full(len(xy), top)]))
    directions = np.repeat((T[:3, :3] @ _DOWN)[None, :], len(xy), axis=0)
    return surface.raycast(origins, directions)


def probe_information_gain(
    surface, information, xy, criterion="rms", max_normal_angle_deg=DEFAULT_MAX_NORMAL_ANGLE_DEG
):
    """What a probe at each (x, y) in R would add to the registration.

    0 off the organ, and where the predicted normal is further than
    ``max_normal_angle_deg`` from the press direction (+z of R): the
    registration's gate leaves such a probe out (``ProbeGates``), so it
    would add nothing.

    Args:
        criterion: ``rms``, the fraction of the predicted mean-square error
            over the touches it removes (``PoseInformation.rms_reduction``),
            or ``logdet``, the log-determinant increase of the information
            in nats (``PoseInformation.gain``, D-optimality).
        max_normal_angle_deg: The steepest predicted touch that counts, deg.
    """
    if criterion not in ("rms", "logdet"):
        raise ValueError(f"criterion {criterion!r} is not one of rms, logdet")
    points, normals, hit = predicted_touches(surface, information.transform, xy)
    if hit.any():
        up_C = information.transform[:3, :3] @ np.array([0.0, 0.0, 1.0])
        cos = np.where(hit, normals @ up_C, -1.0)
        hit &= cos >= np.cos(np.radians(max_normal_angle_deg))
    gain = np.zeros(len(hit))
    if hit.any():
        f = information.rms_reduction if criterion == "rms" else information.gain
        gain[hit] = f(points[hit], normals[hit])
    return gain
