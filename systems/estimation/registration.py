"""Complementary Model Update (CMU) registration of probed points to a CAD mesh.

Ayvali et al. 2016, appendix (after Srivatsan et al., ICRA 2016): collect
compatible sets of force-position measurements, fit a stiffness per set, then
alternate closest-point correspondence on the CAD mesh with Arun's SVD
minimization against the deformation-corrected targets p_C - n_C F / c,
from several initial guesses, keeping the best by residual.
"""

from dataclasses import dataclass, field

import numpy as np

from systems.estimation.constants import (
    DEFAULT_MAX_MISALIGNMENT_DEG,
    DEFAULT_MAX_MISALIGNMENT_M,
    DEFAULT_POSE_ESTIMATE,
    DEFAULT_TOUCH_BIAS_PRIOR_M,
    DEFORMATIONS,
    POSE_ESTIMATES,
    REGISTRATION_METHODS,
)
from systems.estimation.errors import RegistrationError
from systems.estimation.pose import (
    is_rigid,
    rotation_about_point,
    rotation_exp,
    rotation_log,
    rotation_x,
    rotation_y,
    rotation_z,
    transform_points,
)
from systems.estimation.probe_log import USABLE_STATUSES, copy_problem
from systems.estimation.stiffness import fit_stiffness, normal_forces, probe_depths
from systems.estimation.surface import SurfaceModel

_TEN_DEGREES = np.radians(10.0)
_FIFTEEN_DEGREES = np.radians(15.0)


@dataclass
class CompatibleSet:
    """Measurements that share one stiffness (the CMU's collection step).

    Attributes:
        probe_ids: The probes whose samples form the set.
        points: (k, 3) measured surface points in the tool frame R, m.
        forces: (k,) normal force at each point, N.
        stiffness: Fitted stiffness c of the set, N/m.
        contact_point: (3,) mean zero-force contact point, m.
        normal: (3,) mean outward normal in R.
    """

    probe_ids: list
    points: np.ndarray
    forces: np.ndarray
    stiffness: float
    contact_point: np.ndarray
    normal: np.ndarray
    # The fitted line's force at zero depth, N.
    intercept: float = 0.0


def collect_compatible_sets(records, radius=0.5e-3, max_angle=_TEN_DEGREES, min_samples=3):
    """Group probes into compatible sets and fit a stiffness to each.

    The paper's three conditions: different force magnitudes, spatially
    close positions, similar normals. Each probe's samples lie on one normal
    with rising force, so each usable probe is a set; probes whose contact
    points are within ``radius`` and normals within ``max_angle`` (repeat
    probes of one spot) are merged into one set.

    Args:
        records: Iterable of ``ProbeRecord``.
        radius: Largest distance between contact points of one set, m.
        max_angle: Largest angle between normals of one set, rad.
        min_samples: Fewest distinct depths for a stiffness fit.

    Returns:
        (sets, rejected): list of CompatibleSet, and a list of
        (probe_id, reason) for every probe left out.
    """
    rejected = []
    usable = []
    for r in records:
        if r.status not in USABLE_STATUSES:
            rejected.append((r.probe_id, f"status {r.status}"))
            continue
        bad = _first_nonfinite(r)
        if bad:
            rejected.append((r.probe_id, bad))
            continue
        n = r.normal / np.linalg.norm(r.normal)
        usable.append((r, n))
    groups = []
    for r, n in usable:
        for g in groups:
            r0, n0 = g[0]
            if np.linalg.norm(r.contact_point - r0.contact_point) <= radius and np.dot(
                n, n0
            ) >= np.cos(max_angle):
                g.append((r, n))
                break
        else:
            groups.append([(r, n)])
    sets = []
    for g in groups:
        depths = np.concatenate([probe_depths(r.positions, r.contact_point, n) for r, n in g])
        forces = np.concatenate([normal_forces(r.forces, n) for r, n in g])
        fit = fit_stiffness(depths, forces, min_samples=min_samples)
        ids = [r.probe_id for r, _ in g]
        if not fit.valid:
            rejected.extend((i, fit.reason) for i in ids)
            continue
        if fit.slope_N_per_m <= 0:
            rejected.extend(
                (i, f"non-positive stiffness {fit.slope_N_per_m:.3g} N/m") for i in ids
            )
            continue
        normal = np.mean([n for _, n in g], axis=0)
        sets.append(
            CompatibleSet(
                probe_ids=ids,
                points=np.vstack([r.positions for r, _ in g]),
                forces=forces,
                stiffness=fit.slope_N_per_m,
                intercept=fit.intercept_N,
                contact_point=np.mean([r.contact_point for r, _ in g], axis=0),
                normal=normal / np.linalg.norm(normal),
            )
        )
    return sets, rejected


def arun(P, Q):
    """Rigid transform minimizing sum |Q_i - (R P_i + t)|^2 (Arun et al. 1987).

    No scale; a reflection is corrected by flipping the sign of the singular
    vector of the smallest singular value (Umeyama 1991).

    Args:
        P, Q: (n, 3) corresponding points.

    Returns:
        4x4 transform.
    """
    p0, q0 = P.mean(axis=0), Q.mean(axis=0)
    H = (P - p0).T @ (Q - q0)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = q0 - R @ p0
    return T


@dataclass
class RegistrationResult:
    """The CMU's estimate of X_CR (tool frame R to CAD frame C).

    Attributes:
        transform: 4x4 X_CR.
        rms: RMS of the final residuals |p_C - n_C F / c - X_CR p_R|, m.
        residuals: (k,) per-point residuals, m.
        point_set: (k,) index into ``sets`` of each point.
        iterations: Correspondence-minimization iterations of the best seed.
        converged: Whether the best seed met the tolerance.
        residuals, point_set: For the "robust" method, the point-to-plane
            residual of each kept probe's touch and the probe's index into
            ``sets`` (one set a probe).
        condition_number: Of the registration's 6x6 normal matrix (the
            point-to-plane Gauss-Newton matrix at the solution, rotations
            scaled by the points' RMS radius): how well the surface fixes
            the six pose parameters. Large means a weakly observable
            direction.
        seed_index: Which initial guess gave the best result.
        seed_rms: (s,) final RMS from each initial guess (on the seed
            subsample when there was one), m; for the "robust" method, each
            seed's robust (Cauchy) cost at one common scale.
        sets: The compatible sets used.
        rejected: (probe_id, reason) of every probe left out.
    """

    transform: np.ndarray
    rms: float
    residuals: np.ndarray
    point_set: np.ndarray
    iterations: int
    converged: bool
    condition_number: float
    seed_index: int
    seed_rms: np.ndarray
    sets: list = field(repr=False)
    rejected: list = field(default_factory=list)
    # Which method made it: "robust" (point-to-plane on the touches) or
    # "cmu" (the paper's).
    method: str = "cmu"
    # How well the pose is known (``point_to_plane.PoseUncertainty``).
    uncertainty: object = None

    def set_rms(self):
        """RMS residual of each compatible set, m."""
        return np.array(
            [
                np.sqrt(np.mean(self.residuals[self.point_set == i] ** 2))
                for i in range(len(self.sets))
            ]
        )


def default_initial_guesses(T0, points, angle=_FIFTEEN_DEGREES, shift=10e-3):
    """T0 and 14 perturbations of it: the seeds of the multi-start CMU.

    The local minima of ICP on an organ are mostly rotations that trade
    against translations, and in-plane shifts that match one lobe of the
    organ to another. So: T0 turned by +-``angle`` about each axis through
    the probed points' centroid (turning about the points, not the frame
    origin, leaves their centroid where T0 puts it), and T0 shifted by
    ``shift`` along +-x, +-y and the four diagonals of the tool frame's
    x-y plane (the ROI's plane).

    Args:
        T0: 4x4 central guess X_CR.
        points: (n, 3) probed points in R, m.
        angle: Rotation of the turned seeds, rad.
        shift: Translation of the shifted seeds, m.

    Returns:
        list of 15 4x4 transforms, T0 first.
    """
    T0 = np.asarray(T0, dtype=float)
    center = np.asarray(points, dtype=float).mean(axis=0)
    guesses = [T0]
    for rot in (rotation_x, rotation_y, rotation_z):
        for sign in (1.0, -1.0):
            guesses.append(T0 @ rotation_about_point(rot(sign * angle), center))
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
        step = np.eye(4)
        step[:2, 3] = shift * np.array([dx, dy]) / np.hypot(dx, dy)
        guesses.append(T0 @ step)
    return guesses


def _correspond(surface, P, F, c, T):
    """The CMU's correspondence step: Q = T p_R and its targets p_C - n_C F / c.

    Returns:
        (Q (k, 3), targets (k, 3), normals n_C (k, 3)).
    """
    Q = transform_points(T, P)
    closest, normals, _, _ = surface.closest(Q)
    return Q, closest - normals * (F / c)[:, None], normals


def cmu_step(surface, P, F, c, T):
    """One correspondence + minimization step; returns (T_new, rms before)."""
    Q, targets, _ = _correspond(surface, P, F, c, T)
    rms = float(np.sqrt(np.mean(np.sum((targets - Q) ** 2, axis=1))))
    return arun(P, targets), rms


def _to_vector(T):
    return np.concatenate([rotation_log(T[:3, :3]), T[:3, 3]])


def _from_vector(x):
    T = np.eye(4)
    T[:3, :3] = rotation_exp(x[:3])
    T[:3, 3] = x[3:]
    return T


def _refine(surface, P, F, c, T, max_iterations, tolerance, memory=5):
    """Iterate correspondence and Arun's minimization from one seed.

    Arun's step is a fixed-point map T -> G(T), and plain ICP iterations of
    it crawl along a smooth organ's tangent directions (200 iterations did
    not converge on the phantom). We apply Anderson acceleration to that map
    (Pavlov et al., "AA-ICP", ICRA 2018): the next pose extrapolates the last
    ``memory`` Arun steps. An extrapolated pose is kept only if the Arun step
    taken from it is shorter than the last plain one (the fixed-point
    residual falls); otherwise the plain step is taken and the history
    restarts. Every step is still an Arun minimization.

    Returns:
        (T, residuals (k,), normals (k, 3) at the solution, iterations,
        converged).
    """

    def arun_step(T):
        return _to_vector(arun(P, _correspond(surface, P, F, c, T)[1]))

    scale = max(np.sqrt(np.mean(np.sum((P - P.mean(axis=0)) ** 2, axis=1))), 1e-9)

    def size(dx):
        # How far a pose change moves the probed points: rotation times their
        # RMS radius, plus translation, m.
        return np.linalg.norm(dx[:3]) * scale + np.linalg.norm(dx[3:])

    x = _to_vector(T)
    g = arun_step(T)
    history_g, history_f = [], []
    converged = False
    iterations = 0
    while iterations < max_iterations and not converged:
        iterations += 1
        history_g.append(g)
        history_f.append(g - x)
        del history_g[: -memory - 1], history_f[: -memory - 1]
        x_next = g
        if len(history_f) > 1:
            dF = np.diff(history_f, axis=0)
            dG = np.diff(history_g, axis=0)
            gamma = np.linalg.lstsq(dF.T, history_f[-1], rcond=None)[0]
            x_next = g - dG.T @ gamma
        g_next = arun_step(_from_vector(x_next))
        if x_next is not g and size(g_next - x_next) > size(g - x):
            x_next = g
            g_next = arun_step(_from_vector(g))
            history_g, history_f = [], []
        converged = bool(size(x_next - x) < tolerance)
        x, g = x_next, g_next
    T = _from_vector(x)
    Q, targets, normals = _correspond(surface, P, F, c, T)
    return T, np.linalg.norm(targets - Q, axis=1), normals, iterations, converged


def observability(points_C, normals_C):
    """Eigenvalues and eigenvectors of the registration's 6x6 normal matrix.

    Point-to-plane linearization about the points' centroid: each point
    contributes J = [(r x n) / L, n], r = p - centroid, L = RMS |r|, so the
    rotation block is in the same unit (m) as the translation block.

    Returns:
        (eigenvalues ascending (6,), eigenvectors (6, 6) as columns), the
        first three components of a vector are rotation, the last three
        translation.
    """
    r = points_C - points_C.mean(axis=0)
    L = max(np.sqrt(np.mean(np.sum(r**2, axis=1))), 1e-12)
    J = np.hstack([np.cross(r, normals_C) / L, normals_C])
    return np.linalg.eigh(J.T @ J)


def cmu_register(
    surface,
    records,
    initial_guesses=None,
    initial_guess=None,
    max_iterations=200,
    tolerance=1e-6,
    radius=0.5e-3,
    max_angle=_TEN_DEGREES,
    unobservable_ratio=1e-9,
    seed_points=300,
    deformation="affine",
    seed_iterations=30,
):
    """Register probed points to a CAD surface with the CMU.

    Args:
        surface: A ``SurfaceModel`` (or a trimesh, wrapped on the fly).
        records: Iterable of ``ProbeRecord`` in the tool frame R.
        initial_guesses: List of 4x4 seeds X_CR. Default:
            ``default_initial_guesses(initial_guess, points)``.
        initial_guess: The central seed for the default list; identity if
            None (the paper's guess).
        max_iterations: Iterations per seed.
        tolerance: Stop when no point moves more than this in one
            iteration, m.
        radius, max_angle: Of the collection step (see
            ``collect_compatible_sets``).
        unobservable_ratio: The smallest eigenvalue of the normal matrix
            below this fraction of the largest means a pose direction is
            not fixed by the surface: an error.
        deformation: How deep each sample pressed the surface in, from its
            set's line fit F = c d + b: "affine" (default), d = (F - b) / c;
            or "linear", the paper's d = F / c. The paper's model assumes
            the line passes through zero. A ball on elastic tissue is
            stiffening (Hertz, F ~ d^1.5; hydroelastic, F ~ d^2), its
            intercept is negative, and F / c then under-reads the depth by
            0.4 to 1.1 mm over the paper's 3 mm probe (measured on the
            silicone scenarios), which the registration absorbs as a pose
            error of about 1 mm.
        seed_points: With more points than this and several seeds, each
            seed is refined on this many points spread evenly over the
            probes (they choose the basin), and the best is then refined on
            all of them: a multi-start costs the same at 30 probes or 300.
        seed_iterations: With several seeds, iterations of each seed's
            refinement (None: ``max_iterations``); the best seed is then
            refined for up to ``max_iterations`` more. Thirty AA-ICP
            iterations tell the basins apart: on the four scenarios'
            119-probe quasistatic sessions (EI, seed 0), 30 against 200 cut
            the probing-and-estimation time from 27, 30, 24 and 14 s to 14,
            20, 14 and 9 s; the registration RMS went from 0.52, 2.23, 0.32
            and 0.13 mm to 0.18, 1.26, 0.16 and 0.14 mm (the sessions'
            probes differ too: the registration aims them).

    Returns:
        RegistrationResult.

    Raises:
        RegistrationError: with fewer than 3 usable probes, duplicate probe
            ids, an invalid seed, or an unobservable pose (a flat surface).
    """
    if not isinstance(surface, SurfaceModel):
        surface = SurfaceModel(surface)
    records = list(records)
    _check_records(records)
    sets, rejected = collect_compatible_sets(records, radius, max_angle)
    if len(sets) < 3:
        reasons = "; ".join(f"probe {i}: {why}" for i, why in rejected[:10])
        raise RegistrationError(
            f"{len(sets)} usable probes (need at least 3 to fix the 6 pose "
            f"parameters) out of {len(records)}" + (f". Left out: {reasons}" if reasons else "")
        )
    if deformation not in DEFORMATIONS:
        raise ValueError(
            f"deformation must be one of {', '.join(map(repr, DEFORMATIONS))}, not {deformation!r}"
        )
    P = np.vstack([s.points for s in sets])
    # F enters the CMU only as the depth F / c: the affine model's F - b.
    F = np.concatenate(
        [s.forces - (s.intercept if deformation == "affine" else 0.0) for s in sets]
    )
    c = np.concatenate([np.full(len(s.forces), s.stiffness) for s in sets])
    point_set = np.concatenate([np.full(len(s.forces), i) for i, s in enumerate(sets)])
    initial_guesses = _seeds(initial_guesses, initial_guess, P)
    sub = np.arange(len(P))
    if len(initial_guesses) > 1 and len(P) > seed_points:
        sub = np.unique(np.linspace(0, len(P) - 1, seed_points).round().astype(int))
    best = None
    seed_rms = []
    per_seed = max_iterations
    if len(initial_guesses) > 1 and seed_iterations is not None:
        per_seed = seed_iterations
    for k, T in enumerate(initial_guesses):
        T, residuals, normals, it, converged = _refine(
            surface, P[sub], F[sub], c[sub], np.asarray(T, float), per_seed, tolerance
        )
        rms = float(np.sqrt(np.mean(residuals**2)))
        seed_rms.append(rms)
        if best is None or rms < best[1]:
            best = (T, rms, residuals, normals, it, converged, k)
    if len(sub) < len(P) or (per_seed < max_iterations and not best[5]):
        T, residuals, normals, it, converged = _refine(
            surface, P, F, c, best[0], max_iterations, tolerance
        )
        rms = float(np.sqrt(np.mean(residuals**2)))
        best = (T, rms, residuals, normals, best[4] + it, converged, best[6])
    T, rms, residuals, normals, it, converged, k = best
    eigvals, eigvecs = observability(transform_points(T, P), normals)
    condition = eigvals[-1] / eigvals[0] if eigvals[0] > 0 else np.inf
    _check_observable(eigvals, eigvecs, unobservable_ratio)
    return RegistrationResult(
        transform=T,
        rms=rms,
        residuals=residuals,
        point_set=point_set,
        iterations=it,
        converged=converged,
        condition_number=float(condition),
        seed_index=k,
        seed_rms=np.array(seed_rms),
        sets=sets,
        rejected=rejected,
    )


def _seeds(initial_guesses, initial_guess, points):
    """The multi-start's seeds: those given, else the defaults around the guess (identity)."""
    if initial_guesses is None:
        T0 = np.eye(4) if initial_guess is None else np.asarray(initial_guess, float)
        initial_guesses = default_initial_guesses(T0, points)
    for k, T in enumerate(initial_guesses):
        if not is_rigid(T):
            raise RegistrationError(
                f"initial guess {k} is not a rigid 4x4 transform (orthonormal "
                "rotation, det +1, last row 0 0 0 1)"
            )
    return initial_guesses


def _bound(initial_guess, max_deg, max_m):
    """The ``MisalignmentBound`` about the initial guess, or None."""
    from systems.estimation.point_to_plane import MisalignmentBound

    if max_deg is None and max_m is None:
        return None
    center = None if initial_guess is None else np.asarray(initial_guess, dtype=float)
    return MisalignmentBound(
        center,
        180.0 if max_deg is None else float(max_deg),
        np.inf if max_m is None else float(max_m),
    ).validate("registration bound")


def _check_records(records):
    ids = [r.probe_id for r in records]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise RegistrationError(
            f"probe ids {dup} appear more than once: give each probe its own id"
        )
    _check_copies(records)


def _check_observable(eigvals, eigvecs, ratio):
    if eigvals[0] < ratio * eigvals[-1]:
        raise RegistrationError(
            "the probed surface does not fix the pose: "
            + _describe_unobservable(eigvals, eigvecs, ratio)
            + ". Probe a more curved region (a flat patch leaves in-plane "
            "translation and rotation about its normal free)."
        )


def _describe_unobservable(eigvals, eigvecs, ratio):
    names = [
        "rotation about x",
        "rotation about y",
        "rotation about z",
        "translation along x",
        "translation along y",
        "translation along z",
    ]
    free = eigvecs[:, eigvals < ratio * eigvals[-1]]
    weight = np.sum(free**2, axis=1)
    parts = [names[i] for i in np.argsort(-weight) if weight[i] > 0.2]
    return f"{free.shape[1]} free direction(s) ({', '.join(parts)})"


def _first_nonfinite(r):
    for name, value in (
        ("contact point", r.contact_point),
        ("normal", r.normal),
        ("positions", r.positions),
        ("forces", r.forces),
    ):
        if not np.all(np.isfinite(value)):
            return f"NaN or infinite {name}"
    if r.n_samples == 0:
        return "no samples"
    if np.linalg.norm(r.normal) < 1e-9:
        return "zero normal"
    return ""


def _check_copies(records):
    problem = copy_problem(records)
    if problem:
        raise RegistrationError(problem)


def register(
    surface,
    records,
    method="robust",
    initial_guesses=None,
    initial_guess=None,
    gates=None,
    noise_m=None,
    limits=None,
    deformation="affine",
    unobservable_ratio=1e-9,
    touch_bias_prior_m=DEFAULT_TOUCH_BIAS_PRIOR_M,
    max_misalignment_deg=DEFAULT_MAX_MISALIGNMENT_DEG,
    max_misalignment_m=DEFAULT_MAX_MISALIGNMENT_M,
    cad_error=None,
    estimate=DEFAULT_POSE_ESTIMATE,
    drop_stiff_on_disagreement=True,
):
    """Register probed points to a CAD surface, with the pose's uncertainty.

    Args:
        surface: A ``SurfaceModel`` (or a trimesh, wrapped on the fly).
        records: Iterable of ``ProbeRecord`` in the tool frame R.
        method: "robust" (default): the probes' zero-force touches, gated
            and registered point-to-plane with a robust multi-start
            (``systems.estimation.point_to_plane``); "cmu": the paper's
            Complementary Model Update (``cmu_register``), kept for Table II.
        initial_guesses, initial_guess: The multi-start's seeds, or the
            central one of ``default_initial_guesses`` (identity if None).
        gates: ``point_to_plane.ProbeGates`` (robust method).
        noise_m: The touches' noise along the normal, m, for the
            uncertainty (None: estimated from the residuals).
        limits: ``point_to_plane.TrustLimits``.
        deformation: The CMU's depth model (method "cmu").
        touch_bias_prior_m: The robust method estimates with the pose a
            touch bias that follows the probes' log stiffness
            (``point_to_plane.touch_bias_regressor``), under a Gaussian prior
            of this standard deviation (m per e-fold); None: the touches as
            they read.
        max_misalignment_deg, max_misalignment_m: The robust method answers
            only with a pose within this rotation and this shift of the
            touches' centroid of ``initial_guess`` (identity if None;
            ``point_to_plane.MisalignmentBound``); when no seed's solution
            is, it tries the default seeds about the guess, then raises.
            None: no bound on that part.
        cad_error: ``point_to_plane.CadError``, the CAD model's stated
            accuracy: the robust method's final polish weighs the touches
            by it (generalized least squares, the error's covariance
            between the touches beside their noise), and its part of the
            pose's uncertainty is reported (``cad_floor_rms_m``) and
            counted in the trust flag; None: the model taken as exact.
        estimate: The robust method's answer when its multi-start leaves
            several minima that fit about as well: "mean", their posterior
            mean, the pose of least expected registration error
            (``point_to_plane.minima_mean``); "mode": the best-fitting one
            (default ``DEFAULT_POSE_ESTIMATE``).
        drop_stiff_on_disagreement: When the touch-bias model's test
            rejects it (``PoseUncertainty.stiff_disagreement_m`` above its
            limit: the touches over stiff tissue pull the pose further from
            the rest's fit than their noise allows), the robust method
            leaves the stiff touches out (in ``rejected``, with the reason)
            and reports the rest's pose and uncertainty; False: the pose of
            every touch, its bounds widened by the disagreement.

    Returns:
        RegistrationResult with ``uncertainty`` set.

    Raises:
        RegistrationError: too few usable probes, copied records, an invalid
            seed, an unobservable pose, no pose within the misalignment
            bound.
    """
    from systems.estimation import point_to_plane as p2p

    if method not in REGISTRATION_METHODS:
        raise ValueError(
            f"registration method must be one of {', '.join(map(repr, REGISTRATION_METHODS))}, "
            f"not {method!r}"
        )
    if estimate not in POSE_ESTIMATES:
        raise ValueError(
            f"estimate must be one of {', '.join(map(repr, POSE_ESTIMATES))}, not {estimate!r}"
        )
    if not isinstance(surface, SurfaceModel):
        surface = SurfaceModel(surface)
    records = list(records)
    if method == "cmu":
        result = cmu_register(
            surface,
            records,
            initial_guesses=initial_guesses,
            initial_guess=initial_guess,
            deformation=deformation,
            unobservable_ratio=unobservable_ratio,
        )
        touches = np.array([s.contact_point for s in result.sets])
        points = np.vstack([s.points for s in result.sets])
        seeds = _seeds(initial_guesses, initial_guess, points)
        # A multi-start's answer is weighed against the touches' other
        # least-squares minima (the robust method's are its own); a single
        # seed, the tracked pose between full registrations, is not.
        solutions = None
        if len(seeds) > 1 and len(touches) >= 6:
            solutions = p2p.least_squares_minima(surface, touches, result.transform, seeds)
        result.uncertainty = p2p.pose_uncertainty(
            surface,
            touches,
            result.transform,
            points,
            noise_m,
            limits,
            cad_error=cad_error,
            solutions=solutions,
        )
        return result
    _check_records(records)
    touches, rejected = p2p.gate_probes(records, gates)
    if len(touches) < 6:
        reasons = "; ".join(f"probe {i}: {why}" for i, why in rejected[:10])
        raise RegistrationError(
            f"{len(touches)} usable probes (the robust registration needs at least 6) out of "
            f"{len(records)}" + (f". Left out: {reasons}" if reasons else "")
        )
    A = np.array([t.point for t in touches])
    initial_guesses = _seeds(initial_guesses, initial_guess, A)
    bound = _bound(initial_guess, max_misalignment_deg, max_misalignment_m)

    def fit_from(seeds):
        # A full multi-start also hops to the lower minima about its choice;
        # a single seed (the tracked pose between full registrations) does not.
        return p2p.register_touches(
            surface,
            touches,
            seeds,
            bias_prior_m=touch_bias_prior_m,
            bound=bound,
            restarts=3 if len(seeds) > 1 else 0,
            cad_error=cad_error,
            noise_m=noise_m,
        )

    fit = fit_from(initial_guesses)
    if not fit["admissible"]:
        # The seeds given (a tracked pose that walked off) found nothing
        # within the bound: start again about the guess.
        center = np.eye(4) if bound.center is None else bound.center
        fit = fit_from(default_initial_guesses(center, A))
        if not fit["admissible"]:
            raise RegistrationError(
                f"no pose within the misalignment bound fits the probes: the best is "
                f"{bound.describe(fit['transform'], A)}. Give an initial guess closer to "
                "the organ's pose (initial_guess), or a wider bound (max_misalignment_deg, "
                "max_misalignment_m)"
            )
    common = dict(
        noise_m=noise_m,
        limits=limits,
        unobservable_ratio=unobservable_ratio,
        touch_bias_prior_m=touch_bias_prior_m,
        cad_error=cad_error,
        estimate=estimate,
    )
    result = _robust_result(surface, records, touches, fit, rejected, **common)
    u = result.uncertainty
    if not (drop_stiff_on_disagreement and u.stiff_disagreement_m > u.stiff_disagreement_limit_m):
        return result
    # The specification test rejected the touch-bias model over the stiff
    # tissue (point_to_plane._stiff_disagreement: a buried inclusion reads
    # its touches deep). The fit on every touch is then not consistent and
    # the one without the stiff touches is (Hausman 1978: report the
    # consistent estimator when the test rejects), so those touches are left
    # out of the pose, with the reason, and the rest registered again from
    # where the first fit put them.
    # The test's own regressor (set whenever the test ran).
    stiff = {t.probe_id for t, zi in zip(touches, fit["z"], strict=True) if zi > p2p.STIFF_TOUCH_Z}
    why = (
        f"over stiff tissue (stiffness above e times the median): the touches there pulled "
        f"the pose {u.stiff_disagreement_m * 1e3:.2f} mm from where the rest put it, beyond "
        f"the {u.stiff_disagreement_limit_m * 1e3:.2f} mm their noise allows (a touch bias "
        "that does not follow its model, as over a buried inclusion)"
    )
    soft = [t for t in touches if t.probe_id not in stiff]
    if len(soft) < 6:
        return result
    rejected = [r for r in rejected if r[0] not in stiff] + [(i, why) for i in sorted(stiff)]
    refit = p2p.register_touches(
        surface,
        soft,
        [result.transform],
        bias_prior_m=touch_bias_prior_m,
        bound=bound,
        cad_error=cad_error,
        noise_m=noise_m,
    )
    if not refit["admissible"]:
        return result
    return _robust_result(surface, records, soft, refit, rejected, **common)


def _robust_result(
    surface,
    records,
    touches,
    fit,
    rejected,
    noise_m,
    limits,
    unobservable_ratio,
    touch_bias_prior_m,
    cad_error,
    estimate,
):
    """The robust method's RegistrationResult from ``register_touches``' fit."""
    from systems.estimation import point_to_plane as p2p

    rejected = list(rejected)
    A = np.array([t.point for t in touches])
    T = fit["transform"]
    inliers = fit["inliers"]
    kept = [t for t, ok in zip(touches, inliers, strict=True) if ok]
    for t, ok, r in zip(touches, inliers, fit["residuals"], strict=True):
        if not ok:
            rejected.append(
                (
                    t.probe_id,
                    f"outlier: its touch is {r * 1e3:+.2f} mm off the CAD surface at the "
                    f"solution (robust scale {fit['scale'] * 1e3:.2f} mm)",
                )
            )
    A_in = A[inliers]
    Q, normals, _ = p2p.point_to_plane_residuals(surface, A_in, T)
    eigvals, eigvecs = observability(Q, normals)
    _check_observable(eigvals, eigvecs, unobservable_ratio)
    by_id = {r.probe_id: r for r in records}
    sets = []
    for t in kept:
        rec = by_id[t.probe_id]
        sets.append(
            CompatibleSet(
                probe_ids=[t.probe_id],
                points=np.asarray(rec.positions, dtype=float),
                forces=normal_forces(rec.forces, t.normal),
                stiffness=t.stiffness,
                contact_point=t.point,
                normal=t.normal,
                intercept=t.fit.intercept_N,
            )
        )
    points = np.vstack([s.points for s in sets])
    z = None if fit["z"] is None else fit["z"][inliers]
    uncertainty = p2p.pose_uncertainty(
        surface,
        A_in,
        T,
        points,
        noise_m,
        limits,
        z,
        fit["beta"],
        touch_bias_prior_m,
        cad_error,
        fit["solutions"],
        mean=estimate == "mean",
    )
    residuals = fit["residuals"][inliers]
    if uncertainty.estimate == "mean":
        T = uncertainty.transform
        residuals = p2p.point_to_plane_residuals(surface, A_in, T)[2]
        if z is not None:
            residuals = residuals - uncertainty.beta_m * z
    return RegistrationResult(
        transform=T,
        rms=float(np.sqrt(np.mean(residuals**2))),
        residuals=np.abs(residuals),
        point_set=np.arange(len(sets)),
        iterations=fit["iterations"],
        converged=fit["converged"],
        condition_number=uncertainty.condition_number,
        seed_index=fit["seed_index"],
        seed_rms=fit["seed_cost"],
        sets=sets,
        rejected=rejected,
        method="robust",
        uncertainty=uncertainty,
    )


def registration_note(result):
    """A short note of a registration's quality: residual, floor, trust."""
    u = result.uncertainty
    if u is None:
        return f"residual {result.rms * 1e3:.2f} mm"
    note = f"residual {u.residual_rms_m * 1e3:.2f}, floor {u.floor_rms_m * 1e3:.2f} mm"
    if u.cad_floor_rms_m or u.ambiguity_rms_m:
        note += f" ({u.total_floor_rms_m * 1e3:.2f} with the CAD error and other minima)"
    note += f", {u.confidence:.0%} bound {u.rms_bound_m * 1e3:.2f} mm"
    if np.isfinite(u.touch_bias_m):
        note += f", touch bias {u.touch_bias_m * 1e3:+.2f} mm/e-fold"
    return note + ("" if u.trusted else ", UNTRUSTED")
