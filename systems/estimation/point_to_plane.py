"""Robust point-to-plane registration of probe touches, and how good it can be.

The paper's CMU (``systems.estimation.registration.cmu_register``) matches
every sample of every probe, pushed back to the surface by n F / c, to its
closest CAD point. Two things waste what was measured there: each probe's
samples are counted from its one touch reading, so its ten samples carry one
measurement of where the surface is, not ten; and a point-to-point cost
counts the samples' noise along the surface, which says nothing about the
pose. This module registers one point per probe instead - the zero-force
touch, where no deformation model is needed - by the distance along the CAD
normal (point-to-plane, Chen and Medioni 1992), and says how well the pose
is known:

- quality gates first (``ProbeGates``): a probe on a flank steeper than the
  force control can press along, one whose line fit is poor, and one whose
  stiffness is implausible against its neighbours' are left out, each with
  its reason;
- each seed of the multi-start is refined to convergence (Gauss-Newton on
  the point-to-plane residuals, iteratively reweighted with Cauchy weights
  of a robust scale - Holland and Welsch 1977; the robust ICP variants of
  Zhang 1994 and Bergstrom and Edlund 2014), and the seeds are compared by
  one robust cost;
- where the stiffness varies, a touch bias along the normal that follows
  the probe's log stiffness (``touch_bias_regressor``) is estimated with
  the pose, under a Gaussian prior;
- a touch still off the surface by more than ``outlier_sigmas`` robust
  scales (and ``min_outlier_m``) at the solution is left out, and the pose
  is polished by plain Gauss-Newton on the rest;
- where the multi-start leaves several minima that fit about as well, the
  answer is their posterior mean (``minima_mean``: the pose of least
  expected squared registration error under their likelihood weights), or
  the best-fitting one (``register(estimate="mode")``);
- the uncertainty (``PoseUncertainty``): the 6x6 covariance
  sigma^2 (J^T J)^-1 of the linearized point-to-plane problem at the
  solution (Censi 2007, for the point-to-plane ICP covariance), the RMS
  displacement it predicts over the probed points (the floor no estimator
  of these touches can beat on average), the achieved residual, and a flag
  with its reasons when the pose cannot be vouched for.

Frames: points in the tool frame R, the surface in the CAD frame C; the
estimate is X_CR.
"""

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular

from systems.estimation.constants import (
    DEFAULT_MAX_MISALIGNMENT_DEG,
    DEFAULT_MAX_MISALIGNMENT_M,
    DEFAULT_TOUCH_BIAS_PRIOR_M,
    TOUCH_BIAS_MIN_SPREAD,
)
from systems.estimation.errors import RegistrationError, check_wavelength_range
from systems.estimation.metrics import registration_rms
from systems.estimation.pose import _skew, cross, rotation_angle, rotation_exp, transform_points
from systems.estimation.probe_log import USABLE_STATUSES
from systems.estimation.registration import (
    _first_nonfinite,
    default_initial_guesses,
    observability,
)
from systems.estimation.statistics import order_statistic_rank
from systems.estimation.stiffness import fit_probe_stiffness

# Cauchy's weight 1 / (1 + (r / (k s))^2) with k = 2.385: 95 % efficiency
# at Gaussian noise (Holland and Welsch 1977).
_CAUCHY_K = 2.385
# The robust scale is re-estimated over this many first iterations, then held.
_SCALE_ITERATIONS = 10
# The local restarts about the multi-start's choice: turns (deg) and shifts (m)
# of the default seeds' pattern. Chosen on four runs of the registration
# benchmark (ellipsoid_r15, seeds 32, 33, 45, 46): 3 deg and 1.5 mm found the
# lower minima that 1.5 deg missed and 6 deg overshot.
RESTART_ANGLE_DEG = 3.0
RESTART_SHIFT_M = 1.5e-3
# The other minima polished for the minima's mean (``_polish_likely``): those
# within this chi^2 of the chosen one (a likelihood ratio of 1000).
_LIKELY_DELTA_CHI2 = 2 * np.log(1e3)
# ``_stiff_disagreement`` tests the touch-bias model only with this many
# touches stiffer than e times the median, and this many others.
_MIN_STIFF_TOUCHES = 3
_MIN_SOFT_TOUCHES = 12
# The median absolute deviation of a normal sample is 0.6745 sigma.
_MAD_TO_SIGMA = 1.4826
# The MAD's Gaussian efficiency (Rousseeuw and Croux 1993: 37 %): a scale
# from k residuals varies as a sample standard deviation of 0.37 k would,
# the degrees of freedom its uncertainty is counted with.
_MAD_EFFICIENCY = 0.37


@dataclass
class ProbeGates:
    """Which probes the registration trusts (each gate names its reason)."""

    # A probe's normal more than this from the tool frame's +z (the press
    # direction of the guarded descent): on such a flank the ball slides
    # and the force control presses along the surface, deg.
    max_normal_angle_deg: float = 70.0
    # The line fit of force against depth: an R^2 under min_r_squared is a
    # poor fit only if its RMS residual is also above misfit_ratio times the
    # median of the session's probes (at least min_neighbours of them):
    # where the force noise is as large as the force range (soft tissue,
    # the paper's 0.1 N: the shared liver's probes read about 100 N/m, 0.3
    # N over the ten steps), every probe's R^2 is low and the residuals
    # are the noise, not a probe that slid (at R^2 alone, 35 of its 119
    # probes were left out).
    min_r_squared: float = 0.5
    misfit_ratio: float = 3.0
    # Stiffness against the neighbours within neighbour_radius_m (at least
    # min_neighbours of them): outside [median / ratio, median * ratio] is
    # implausible (a tumour is a few times stiffer than its tissue; a probe
    # that slid reads tens of times softer).
    neighbour_radius_m: float = 5e-3
    neighbour_ratio: float = 8.0
    min_neighbours: int = 3

    def validate(self, label="gates"):
        if not 0 < self.max_normal_angle_deg <= 90:
            raise ValueError(f"{label}.max_normal_angle_deg: must be in (0, 90] deg")
        if not 0 <= self.min_r_squared < 1:
            raise ValueError(f"{label}.min_r_squared: must be in [0, 1)")
        if not self.misfit_ratio >= 1:
            raise ValueError(f"{label}.misfit_ratio: must be at least 1")
        if not (self.neighbour_radius_m > 0 and self.neighbour_ratio > 1):
            raise ValueError(f"{label}.neighbour_radius_m / neighbour_ratio: must be > 0 and > 1")
        if self.min_neighbours < 1:
            raise ValueError(f"{label}.min_neighbours: must be at least 1")
        return self


@dataclass
class MisalignmentBound:
    """How far a registration may take the CAD model from its initial guess.

    The initial guess comes from the setup (the paper: the organ placed by
    hand, a few millimetres and degrees off), so a pose far beyond it is no
    answer however well it fits: a symmetric organ fits its touches as well
    turned over, and a few early touches let the tracked pose walk there.
    The multi-start keeps only the solutions within the bound.

    Attributes:
        center: 4x4 X_CR the bound is about (the initial guess; None: identity).
        max_rotation_deg: Largest rotation from it, deg.
        max_translation_m: Largest shift of the touches' centroid from where
            the center puts it, m (the centroid, not the frame origin: a
            rotation about a far origin is no shift of the organ).
    """

    center: object = None
    max_rotation_deg: float = DEFAULT_MAX_MISALIGNMENT_DEG
    max_translation_m: float = DEFAULT_MAX_MISALIGNMENT_M

    def validate(self, label="bound"):
        for name in ("max_rotation_deg", "max_translation_m"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{label}.{name}: {value} must be positive")
        if self.max_rotation_deg > 180:
            raise ValueError(
                f"{label}.max_rotation_deg: {self.max_rotation_deg} is above 180 deg; "
                "give None for no bound"
            )
        return self

    def offset(self, T, points):
        """(rotation from the center, deg; the centroid's shift, m) of pose T."""
        C = np.eye(4) if self.center is None else np.asarray(self.center, dtype=float)
        angle = np.degrees(rotation_angle(C[:3, :3].T @ np.asarray(T, dtype=float)[:3, :3]))
        centroid = np.asarray(points, dtype=float).mean(axis=0)[None]
        return float(angle), registration_rms(T, C, centroid)

    def admits(self, T, points):
        angle, shift = self.offset(T, points)
        return angle <= self.max_rotation_deg and shift <= self.max_translation_m

    def describe(self, T, points):
        angle, shift = self.offset(T, points)
        return (
            f"{angle:.0f} deg and {shift * 1e3:.1f} mm from the initial guess (bound "
            f"{self.max_rotation_deg:g} deg, {self.max_translation_m * 1e3:g} mm)"
        )


@dataclass
class Touch:
    """One probe as the registration sees it: its zero-force surface point."""

    probe_id: int
    point: np.ndarray  # (3,) in R, m
    normal: np.ndarray  # (3,) outward unit normal in R
    stiffness: float  # the probe's line-fit slope, N/m
    fit: object = field(repr=False, default=None)


def gate_probes(records, gates=None):
    """The usable touches of ``records`` and the probes the gates leave out.

    Returns:
        (touches, rejected): list of ``Touch``; list of (probe_id, reason).
    """
    gates = (gates or ProbeGates()).validate()
    touches, rejected = [], []
    cos_max = np.cos(np.radians(gates.max_normal_angle_deg))
    for r in records:
        if r.status not in USABLE_STATUSES or r.n_samples == 0:
            rejected.append((r.probe_id, f"status {r.status}"))
            continue
        bad = _first_nonfinite(r)
        if bad:
            rejected.append((r.probe_id, bad))
            continue
        point = np.asarray(r.contact_point, dtype=float)
        normal = np.asarray(r.normal, dtype=float)
        normal = normal / np.linalg.norm(normal)
        if normal[2] < cos_max:
            angle = np.degrees(np.arccos(np.clip(normal[2], -1, 1)))
            rejected.append(
                (
                    r.probe_id,
                    f"steep flank: normal {angle:.0f} deg from the press direction "
                    f"(gate {gates.max_normal_angle_deg:g} deg)",
                )
            )
            continue
        fit = _probe_fit(r.positions, r.forces, point, normal)
        if not fit.valid:
            rejected.append((r.probe_id, fit.reason))
            continue
        if fit.slope_N_per_m <= 0:
            rejected.append((r.probe_id, f"non-positive stiffness {fit.slope_N_per_m:.3g} N/m"))
            continue
        touches.append(Touch(r.probe_id, point, normal, float(fit.slope_N_per_m), fit))
    touches = _gate_fits(touches, rejected, gates)
    return _gate_neighbours(touches, rejected, gates)


# The line fits gate_probes has made, by their inputs' bytes: a session
# registers its growing set of records after every probe, and refitting
# every record each time was a quarter of its registrations' time.
_FITS = OrderedDict()
_FITS_MAX = 20000


def _probe_fit(positions, forces, point, normal):
    """``fit_probe_stiffness`` of one probe, remembered (a pure function of its inputs)."""
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (positions, forces, point, normal)]
    key = b"|".join(a.tobytes() + repr(a.shape).encode() for a in arrays)
    fit = _FITS.get(key)
    if fit is None:
        fit = _FITS[key] = fit_probe_stiffness(*arrays)
        if len(_FITS) > _FITS_MAX:
            _FITS.popitem(last=False)
    return fit


def _gate_fits(touches, rejected, gates):
    """The poor line fits: R^2 under the gate and a misfit above the session's."""
    misfits = np.array([t.fit.rms_residual_N for t in touches])
    typical = float(np.median(misfits)) if len(touches) >= gates.min_neighbours else 0.0
    kept = []
    for t, misfit in zip(touches, misfits, strict=True):
        if t.fit.r_squared < gates.min_r_squared and misfit > gates.misfit_ratio * typical:
            rejected.append(
                (
                    t.probe_id,
                    f"poor line fit: R^2 {t.fit.r_squared:.2f} < {gates.min_r_squared:g} and "
                    f"RMS residual {misfit:.3g} N > {gates.misfit_ratio:g} x the probes' "
                    f"median {typical:.3g} N",
                )
            )
            continue
        kept.append(t)
    return kept


def _gate_neighbours(touches, rejected, gates):
    if len(touches) <= gates.min_neighbours:
        return touches, rejected
    xy = np.array([t.point[:2] for t in touches])
    log_c = np.log([t.stiffness for t in touches])
    kept = []
    for i, t in enumerate(touches):
        d = np.linalg.norm(xy - xy[i], axis=1)
        near = (d <= gates.neighbour_radius_m) & (np.arange(len(touches)) != i)
        if near.sum() >= gates.min_neighbours:
            median = float(np.exp(np.median(log_c[near])))
            ratio = t.stiffness / median
            if not 1 / gates.neighbour_ratio <= ratio <= gates.neighbour_ratio:
                rejected.append(
                    (
                        t.probe_id,
                        f"implausible stiffness: {t.stiffness:.0f} N/m against the median "
                        f"{median:.0f} N/m of its {int(near.sum())} neighbours within "
                        f"{gates.neighbour_radius_m * 1e3:g} mm (gate: a factor "
                        f"{gates.neighbour_ratio:g})",
                    )
                )
                continue
        kept.append(t)
    return kept, rejected


@dataclass
class CadError:
    """What the registration is told of its CAD model's own error.

    A preoperative model differs from the organ by a smooth error along its
    normals (segmentation, deformation since the scan). The touches cannot
    show the part of it a rigid motion absorbs, which is what moves the
    pose: only a statement of the model's accuracy can. The error is taken
    as a random field of plane waves along the normals, as ``models.cad``
    makes it: between two touches h apart, a covariance of rms^2 times the
    mean over wavelengths of sin(k h) / (k h), k = 2 pi / wavelength (a
    plane wave of random direction in 3D).

    Attributes:
        rms_m: The model's RMS error along its normals over the organ, m.
        wavelength_range_m: (shortest, longest) wavelength of its waves, m.
    """

    rms_m: float
    wavelength_range_m: tuple = (0.02, 0.04)

    def validate(self, label="cad_error"):
        if not (np.isfinite(self.rms_m) and self.rms_m >= 0):
            raise ValueError(f"{label}.rms_m: {self.rms_m} must be a length >= 0 (m)")
        check_wavelength_range(self.wavelength_range_m, f"{label}.wavelength_range_m")
        return self

    def covariance(self, points):
        """(k, k) covariance of the error at ``points`` (any one rigid frame), m^2."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        h = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
        wavelengths = np.linspace(*self.wavelength_range_m, 16)
        k = 2 * np.pi / wavelengths
        # np.sinc(x) = sin(pi x) / (pi x).
        kernel = np.mean(np.sinc(k[:, None, None] * h[None] / np.pi), axis=0)
        return self.rms_m**2 * kernel


@dataclass
class PoseUncertainty:
    """How well a registration is known, from the information of its touches.

    Attributes:
        covariance: 6x6 covariance of the pose error (rotation vector, rad,
            then translation, m; a perturbation applied in the CAD frame
            about the touches' centroid), sigma^2 (J^T J)^-1.
        sigma_m: The touches' noise along the normal the covariance uses:
            ``noise_m`` if given, else the residuals' robust scale, m.
        floor_rms_m: The RMS displacement of the probed points the
            covariance predicts (sqrt of the mean trace over the points):
            the expected registration RMS of an unbiased estimator, m.
        residual_rms_m: The achieved RMS point-to-plane residual, m.
        condition_number: Of J^T J (rotations scaled by the touches' RMS
            radius).
        residual_correlation: Of each touch's residual with the mean of its
            neighbours' (``neighbour_correlation``): about 0 for white
            noise, near 1 for a smooth model error.
        trusted: False when any reason below applies.
        reasons: Why the pose cannot be vouched for (empty if trusted).
        touch_bias_m, touch_bias_std_m: The touch bias estimated with the
            pose (``touch_bias_regressor``: m per e-fold of stiffness) and
            its standard deviation; NaN when it was not modelled. The
            covariance is the pose's marginal, with the bias's uncertainty
            in it.
        cad_floor_rms_m: The RMS displacement of the probed points that the
            CAD model's stated error (``CadError``) alone predicts, m (0
            when none is stated). The covariance holds both parts; the
            floor above is the touches' noise alone.
        ambiguity_rms_m: How far the multi-start's minima that fit about
            as well lie from the pose reported (``_minima``; the chosen
            minimum or their mean), weighted by their likelihood, m: what
            the covariance at one minimum cannot show.
        rms_bound_m: The registration RMS over the probed points that the
            uncertainty predicts is not exceeded with probability
            ``confidence`` (``rms_quantile``: the covariance's Gaussian and
            the other minima's mixture; the touches' noise taken at no less
            than ``TrustLimits.min_sigma_m``), m. The trust flag compares this,
            not the mean, with its limit: an RMS is a sum of a few squared
            pose errors, so a mean of 0.6 mm still leaves one run in four
            or five above 1 mm. With ``TrustLimits.bootstrap_draws``, the
            larger of that and the parametric bootstrap's quantile. Both
            are about the least-squares minimum of the touches and add
            ``offset_from_minimum_m``.
        linear_rms_bound_m: The linearized bound alone (with the offset), m.
        bootstrap_rms_m: The bootstrap's RMS registration error
            (``bootstrap_rms``), m; NaN without it.
        offset_from_minimum_m: The RMS over the probed points between the
            pose and the least-squares minimum its touches reach from it
            (about 0 for the robust method; the paper's CMU stops short of
            it), m.
        stiff_disagreement_m, stiff_disagreement_limit_m: How far the pose
            of the touches not over stiff tissue lies from the pose of all
            of them, and the ``confidence`` quantile of that distance under
            the touches' noise alone (``_stiff_disagreement``), m. NaN when
            not tested (no touch-bias term, too few touches either side).
        stiff_shift_m: When the first exceeds the second, the distance
            from the pose reported (``transform``) to the soft touches' pose,
            added to both bounds (the triangle inequality: the pose
            reported is within that of where the soft touches put it); NaN
            when the test did not reject, m.
        confidence: The probability ``rms_bound_m`` is stated at.
        calibration: The factor the model's bounds were widened by
            (``TrustLimits.calibration``, or ``calibration_stated`` with a
            CAD error stated); ``rms_bound_m`` and ``linear_rms_bound_m``
            hold it, so the model's own bound is either over it.
        transform: The X_CR it describes: the chosen minimum, or with
            ``mean`` the minima's posterior mean (``minima_mean``); the
            registration reports it.
        beta_m: The touch bias at ``transform`` (0 when not modelled), m.
        minima_weights: The distinct minima's weights, the chosen one
            first (``_minima``; [1] with one).
        estimate: "mean" when ``transform`` is the minima's mean, "mode"
            when it is the chosen minimum.
    """

    covariance: np.ndarray
    sigma_m: float
    floor_rms_m: float
    residual_rms_m: float
    condition_number: float
    residual_correlation: float
    trusted: bool
    reasons: list
    touch_bias_m: float = float("nan")
    touch_bias_std_m: float = float("nan")
    cad_floor_rms_m: float = 0.0
    ambiguity_rms_m: float = 0.0
    rms_bound_m: float = float("nan")
    linear_rms_bound_m: float = float("nan")
    bootstrap_rms_m: float = float("nan")
    offset_from_minimum_m: float = 0.0
    stiff_disagreement_m: float = float("nan")
    stiff_disagreement_limit_m: float = float("nan")
    stiff_shift_m: float = float("nan")
    confidence: float = float("nan")
    calibration: float = 1.0
    transform: np.ndarray = field(default=None, repr=False)
    beta_m: float = 0.0
    minima_weights: np.ndarray = field(default=None, repr=False)
    estimate: str = "mode"

    @property
    def total_floor_rms_m(self):
        """The expected registration RMS: the noise's floor, the CAD model's
        stated error's and the other minima's, in quadrature, m."""
        parts = (self.floor_rms_m, self.cad_floor_rms_m, self.ambiguity_rms_m)
        return float(np.sqrt(np.sum(np.square(parts))))

    @property
    def std_rotation_deg(self):
        return np.degrees(np.sqrt(np.diag(self.covariance)[:3]))

    @property
    def std_translation_m(self):
        return np.sqrt(np.diag(self.covariance)[3:])

    def summary(self):
        """A JSON-ready dict (mm and deg)."""
        return {
            "floor_rms_mm": self.floor_rms_m * 1e3,
            "residual_rms_mm": self.residual_rms_m * 1e3,
            "sigma_mm": self.sigma_m * 1e3,
            "std_translation_mm": [float(v) * 1e3 for v in self.std_translation_m],
            "std_rotation_deg": [float(v) for v in self.std_rotation_deg],
            "condition_number": self.condition_number,
            "residual_correlation": self.residual_correlation,
            "touch_bias_mm_per_efold": self.touch_bias_m * 1e3,
            "touch_bias_std_mm_per_efold": self.touch_bias_std_m * 1e3,
            "cad_floor_rms_mm": self.cad_floor_rms_m * 1e3,
            "ambiguity_rms_mm": self.ambiguity_rms_m * 1e3,
            "total_floor_rms_mm": self.total_floor_rms_m * 1e3,
            "rms_bound_mm": self.rms_bound_m * 1e3,
            "linear_rms_bound_mm": self.linear_rms_bound_m * 1e3,
            "bootstrap_rms_mm": self.bootstrap_rms_m * 1e3,
            "offset_from_minimum_mm": self.offset_from_minimum_m * 1e3,
            "stiff_disagreement_mm": self.stiff_disagreement_m * 1e3,
            "stiff_disagreement_limit_mm": self.stiff_disagreement_limit_m * 1e3,
            "stiff_shift_mm": self.stiff_shift_m * 1e3,
            "rms_bound_confidence": self.confidence,
            "rms_bound_calibration": self.calibration,
            "minima_weights": (
                [] if self.minima_weights is None else [float(w) for w in self.minima_weights]
            ),
            "estimate": self.estimate,
            "trusted": self.trusted,
            "untrusted_reasons": list(self.reasons),
        }


@dataclass
class TrustLimits:
    """When a registration's uncertainty says it cannot be vouched for."""

    # The registration RMS over the probed points that must not be exceeded,
    # m, with probability ``confidence`` (``PoseUncertainty.rms_bound_m``).
    max_rms_m: float = 1e-3
    confidence: float = 0.9
    # The touch noise the bound assumes at least, m: a noise-free
    # simulation's residuals (a few micrometres, the tissue's mesh) would
    # vouch for any geometry, eight probes in a 3 mm patch among them. The
    # touch-bias test's limit takes it too (``_stiff_disagreement``).
    min_sigma_m: float = 0.05e-3
    # The normal matrix's condition number (rotations scaled by the touches'
    # RMS radius): a guard for a direction the surface leaves nearly free,
    # where an error the noise model does not hold (a bias, the CAD model)
    # moves the pose most. The noise's own spread along such a direction is
    # in the bound above. 10^5: over the registration benchmark's seeds
    # 30-49 (7 organs, 560 registrations to the exact model) the largest
    # was 1.7 x 10^4, a noise-free run on a 60 mm curvature radius 0.23 mm
    # off; the earlier 10^4 flagged 15 of those 20 accurate runs.
    max_condition_number: float = 1e5
    # The achieved residual against the expected noise (only when the
    # noise is given): above this the model and the touches disagree (a
    # CAD model that differs from the organ, a bad probe).
    max_residual_ratio: float = 2.5
    # The correlation of each touch's residual with its neighbours' (the
    # nearest ``neighbours`` within ``neighbour_radius_m``): touch noise is
    # white, a CAD model that differs smoothly from the organ (or a bias
    # the touches share over a region) is not. Flagged above this, once the
    # residuals are above min_residual_m (the simulated tissue's own mesh
    # leaves a few hundredths of a mm).
    max_residual_correlation: float = 0.5
    # With a CAD error stated (``CadError``), smooth residuals are what the
    # statement predicts, and its cost is in the bound: the check is then
    # whether the statement holds. The residuals' smooth part (their RMS
    # times the square root of that correlation, the share of their
    # variance neighbours hold in common) is what the model's error leaves
    # after the rigid fit, at most about the stated RMS; above this many
    # times it, the model differs from the organ more than stated. 1.5: on
    # the registration benchmark's logs of seeds 60-61 (bean and the 30 mm
    # ellipsoid, noise-free and at the paper's noise, 16 registrations with
    # their error stated right) the ratio was 0.71-1.04 where the run was
    # not already flagged by its bound; the bean's 1 mm models stated as
    # 0.3 mm gave 2.21-2.65, runs of 0.98-2.01 mm that the bound alone
    # (0.69-0.96 mm) would have vouched for.
    max_smooth_to_stated: float = 1.5
    neighbours: int = 3
    neighbour_radius_m: float = 8e-3
    min_residual_m: float = 0.05e-3
    # The bound is also read off a parametric bootstrap of the registration
    # (Efron and Tibshirani 1993, ch. 6): this many sets of touches drawn at
    # the solution, on the CAD surface moved along its normals by the fitted
    # touch bias and by noise of the residuals' scale (at least min_sigma_m,
    # and with a stated CAD error's covariance), each registered again from
    # the solution; the bound is the larger of the linearized one and the
    # draws' bound at ``confidence`` (``bootstrap_quantile``). The
    # linearized covariance (as Censi's closed form, which Brossard,
    # Bonnabel and Barrau 2020 found optimistic) misses how far a curved,
    # flat-bottomed valley lets the pose go. On the registration benchmark
    # (``analysis/registration/generalization_seeds0-19.md``, at 9be78b8: 7
    # organs, the session logs of seeds 0-19 registered again), with the
    # paper's noise and the exact CAD model the reported bound covered the
    # true error in 128 of 140 runs and the flag vouched for 2 above 1 mm
    # (the shared liver: its tumour's touch bias against the linear model,
    # which no draw from the model sees; ``_stiff_disagreement`` catches it
    # when the touches over the tumour pull the pose, 2 of the 4 runs it
    # had vouched for); with the CAD error stated, 448 of 560 and 1. Drawn
    # about the data instead (before 37897b2), each draw had carried the
    # data's own residuals and the fitted bias twice: wider bounds by
    # accident, and on the small patch of tests/test_point_to_plane.py a
    # coverage of 0.97 where the model's draws give 0.93.
    # 0: the linearized bound alone (a session's running registrations, one
    # a probe).
    bootstrap_draws: int = 32
    bootstrap_seed: int = 0
    # What the model of the touches lacks, measured: the bound above (the
    # larger of the linearized and the bootstrap's, with their offsets)
    # multiplied by this. The touches a session makes are not the white
    # Gaussian ones the model draws (``analysis.bound_diagnosis``: under
    # the prober's own noise the least-squares fit lands in the model's far
    # tail in some draws, along the pose's weak direction), and on session
    # logs the model's 90 % bound covered 0.79 of held-out runs at the
    # paper's noise. The factor is a split-conformal calibration (Vovk,
    # Gammerman and Shafer 2005; Angelopoulos and Bates 2023, sec. 2.3,
    # the score the error over the model's bound): the ceil((n + 1) q)-th
    # smallest score of n registrations of calibration sessions, which
    # bounds a new run's score with probability at least q when the run is
    # drawn like them (organs, poses, noise). Measured with
    # ``python -m analysis.bound_calibration`` (its table:
    # ``analysis/registration/bound_calibration.md``); 1: the model's bound
    # as it is (what the tests of the model against its own draws take).
    # 1.058: from the benchmark's 7 organs at the paper's noise, seeds
    # 60-69 (70 registrations to the exact model, at 9ef8976). Checked on
    # seeds 80-99 (140 runs, none calibrated on): the bound covered 0.79
    # of them before and 0.83 after, 2 and 1 runs vouched for above 1 mm.
    # Coverage given one calibration set of 70 scatters (its law is
    # Beta(64, 7): 0.84-0.95 in 90 % of sets), and the model's own
    # coverage was 0.86 on seeds 60-69 against 0.79 on 80-99: the factor
    # takes the first, and the second is what a user should expect of it.
    calibration: float = 1.058
    # ... with a CAD error stated (``CadError``), whose model (a stationary
    # field of given RMS and wavelengths) the deviating models meet less
    # well still: its own factor, from the same calibration (140
    # registrations, the seeds' models deviating 0.3 and 1 mm). On seeds
    # 80-99 at the paper's noise it took coverage from 0.76 to 0.90 at
    # 0.3 mm and from 0.66 to 0.81 at 1 mm.
    calibration_stated: float = 1.490

    def validate(self, label="limits"):
        if not self.max_rms_m > 0:
            raise ValueError(f"{label}.max_rms_m: {self.max_rms_m} must be positive (m)")
        if not self.min_sigma_m >= 0:
            raise ValueError(f"{label}.min_sigma_m: {self.min_sigma_m} must not be negative (m)")
        if not 0 < self.confidence < 1:
            raise ValueError(f"{label}.confidence: {self.confidence} must be within (0, 1)")
        if not self.max_smooth_to_stated > 0:
            raise ValueError(
                f"{label}.max_smooth_to_stated: {self.max_smooth_to_stated} must be positive"
            )
        for name in ("calibration", "calibration_stated"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 1):
                raise ValueError(
                    f"{label}.{name}: {value} must be a finite factor of at least 1 (1: the "
                    "model's bound as it is; a calibration widens it, never narrows it)"
                )
        draws = self.bootstrap_draws
        if isinstance(draws, bool) or not isinstance(draws, (int, np.integer)) or draws < 0:
            raise ValueError(
                f"{label}.bootstrap_draws: {draws!r} must be a whole number, 0 or more "
                "(0: no bootstrap, the linearized bound alone)"
            )
        return self


def pose_jacobian(Q, normals, center):
    """Point-to-plane Jacobian rows [(q - center) x n, n] of a small rotation
    about ``center`` and a translation, for points Q with normals n (frame C)."""
    return np.hstack([cross(Q - center, normals), normals])


def point_to_plane_residuals(surface, A, T):
    """Touches A (R) posed by X_CR = T: (Q in C, the CAD normals at their
    closest points, the signed distances along them), m."""
    Q = transform_points(T, A)
    C, n, _, _ = surface.closest(Q)
    return Q, n, np.einsum("ij,ij->i", Q - C, n)


def pose_uncertainty(
    surface,
    touch_points,
    T,
    points=None,
    noise_m=None,
    limits=None,
    z=None,
    beta=0.0,
    bias_prior_m=None,
    cad_error=None,
    solutions=None,
    mean=False,
):
    """The ``PoseUncertainty`` of X_CR = T from touches at ``touch_points`` (R).

    Args:
        surface: The CAD ``SurfaceModel``.
        touch_points: (k, 3) zero-force surface points in R, m.
        T: 4x4 X_CR at the solution.
        points: (n, 3) the probed points to predict the RMS over (default
            the touches), in R, m.
        noise_m: The touches' noise along the normal, m; None: the robust
            scale of the residuals (the plug-in estimate).
        limits: ``TrustLimits``.
        z, beta, bias_prior_m: The touch bias estimated with the pose
            (``refine_point_to_plane``); None: none.
        cad_error: A ``CadError``: the CAD model's stated error, propagated
            through the least-squares solution, (J^T J)^-1 J^T K J (J^T J)^-1
            with K its covariance between the touches (the sandwich form of
            a fit whose errors correlate); None: the model taken as exact.
        solutions: The multi-start's minima [(T, beta)], the chosen one
            (or the best-fitting one, ``least_squares_minima``) first
            (``register_touches``), for ``_minima``; each one's distance is
            taken from T, so T need not be one of them; None: not counted.
        mean: Report the minima's posterior mean (``minima_mean``) in
            place of the chosen minimum T: ``PoseUncertainty.transform``,
            the spread of the other minima and the residual taken about
            it; False: T.
    """
    limits = (limits or TrustLimits()).validate()
    A = np.asarray(touch_points, dtype=float).reshape(-1, 3)
    Q, n, r = point_to_plane_residuals(surface, A, T)
    center = Q.mean(axis=0)
    J = pose_jacobian(Q, n, center)
    with_bias = z is not None
    if with_bias:
        z = np.asarray(z, dtype=float).reshape(-1)
        r = r - beta * z
        J = np.hstack([J, -z[:, None]])
    k = len(A)
    residual_rms = float(np.sqrt(np.mean(r**2)))
    scale = _robust_scale(r) * np.sqrt(k / max(k - J.shape[1], 1))
    sigma = float(noise_m) if noise_m is not None else scale
    eig = observability(Q, n)[0]
    condition = float(eig[-1] / eig[0]) if eig[0] > 0 else np.inf
    stated = cad_error is not None and cad_error.validate().rms_m > 0
    # The residuals' covariance: the noise's, and a stated CAD error's
    # (the fit is then generalized least squares, ``register_touches``).
    K = cad_error.covariance(A) if stated else np.zeros((k, k))
    C = sigma**2 * np.eye(k) + K
    information, Jw = _information(J, sigma, C if stated else None, bias_prior_m)
    inverse = np.linalg.pinv(information)
    # The estimate's sensitivity to the residuals, G = (J^T C^-1 J)^-1 J^T C^-1,
    # and each part's covariance through it (their sum is the inverse).
    G = inverse @ Jw.T
    full = sigma**2 * (G @ G.T)
    if with_bias and bias_prior_m:
        full = full + inverse @ np.diag([0.0] * 6 + [1.0 / bias_prior_m**2]) @ inverse
    covariance = full[:6, :6]
    P_R = A if points is None else np.asarray(points, float).reshape(-1, 3)
    P = transform_points(T, P_R)
    floor = _rms_displacement(covariance, P - center)
    cad_floor = 0.0
    if stated:
        cad_covariance = (G @ K @ G.T)[:6, :6]
        cad_floor = _rms_displacement(cad_covariance, P - center)
        covariance = covariance + cad_covariance
    weights, kept = [1.0], [(np.asarray(T, dtype=float), float(beta))]
    if solutions:
        weights, kept = _minima(
            surface,
            A,
            solutions[1:],
            solutions[0],
            P_R,
            sigma,
            z,
            bias_prior_m,
            np.hypot(floor, cad_floor),
            covariance=C if stated else None,
        )
    use_mean = mean and len(kept) > 1
    estimate = (np.asarray(T, dtype=float), float(beta))
    if use_mean:
        # The covariance, the noise's scale and the minima's weights are
        # the chosen minimum's (each minimum's curvature about alike); the
        # mixture's spread is about the mean reported.
        estimate = minima_mean(weights, kept, P_R)
        r_reported = point_to_plane_residuals(surface, A, estimate[0])[2]
        if with_bias:
            r_reported = r_reported - estimate[1] * z
        residual_rms = float(np.sqrt(np.mean(r_reported**2)))
    # Each minimum's distance from the pose reported (0 for the chosen one
    # when it is reported).
    distances = np.array([registration_rms(K, estimate[0], P_R) for K, _ in kept])
    minima = (np.asarray(weights, dtype=float), distances)
    spread = _mixture_rms(*minima)
    total = float(np.sqrt(floor**2 + cad_floor**2 + spread**2))
    # The noise's part at no less than min_sigma_m, the CAD error's as stated.
    inflate = max(limits.min_sigma_m / sigma, 1.0) ** 2 if sigma > 0 else 1.0
    # With the noise's scale estimated from the residuals, its own
    # uncertainty widens the bound (a t, not a normal: at 20 touches on a
    # small patch the normal's 90 % bound covered 0.57 of noise draws).
    dof = None if noise_m is not None else max(_MAD_EFFICIENCY * (k - J.shape[1]), 1.0)
    bound = rms_quantile(
        inflate * full[:6, :6],
        P - center,
        limits.confidence,
        *minima,
        dof=dof,
        fixed=cad_covariance if stated else None,
    )
    bootstrap = np.zeros(0)
    if limits.bootstrap_draws:
        # The draws start from the model, not from the data: the touches'
        # closest points on the CAD surface (the posed touches Q themselves,
        # taken before, put each draw's noise on top of the data's own and
        # the fitted bias on top of the bias already in them).
        bootstrap = bootstrap_rms(
            surface,
            surface.closest(Q)[0],
            n,
            T,
            P_R,
            max(sigma, limits.min_sigma_m),
            limits.bootstrap_draws,
            limits.bootstrap_seed,
            dof=dof,
            z=z,
            beta=beta,
            bias_prior_m=bias_prior_m,
            cad_covariance=K if stated else None,
        )
    bootstrap_bound = (
        bootstrap_quantile(bootstrap, limits.confidence) if len(bootstrap) else float("nan")
    )
    # How far T is from the least-squares minimum of its own touches (the
    # polish the bootstrap's draws get, from T): nothing for the robust
    # method, whose answer is such a minimum (or the minima's mean, whose
    # spread is counted above); the paper's CMU, point to point on closest
    # points less its deformation offsets, stops elsewhere. The bounds above
    # are about that minimum; T's error is within their sum with the offset
    # (the triangle inequality). Drawn about the data instead of the model,
    # the bootstrap had measured this offset by the way (before 37897b2).
    T_min = refine_point_to_plane(
        surface,
        A,
        T,
        scale=sigma,
        robust=False,
        z=z,
        beta=beta,
        bias_prior_m=bias_prior_m,
        covariance=C if stated else None,
    )[0]
    offset = registration_rms(T_min, T, P_R)
    # With the minima counted from T (the paper's CMU, ``register``), T's
    # own minimum is among them and its distance is in the spread already.
    counted = solutions is not None and min(
        registration_rms(T_min, K, P_R) for K, _ in kept
    ) < max(np.hypot(floor, cad_floor), 1e-6)
    bound = bound + (0.0 if counted else offset)
    bootstrap_bound = bootstrap_bound + offset
    disagreement, disagreement_limit, T_soft = _stiff_disagreement(
        surface,
        A,
        T,
        J,
        z,
        beta,
        bias_prior_m,
        sigma,
        C if stated else None,
        P_R,
        P - center,
        limits,
        dof,
    )
    pulled = ""
    shift = float("nan")
    if disagreement > disagreement_limit:
        # The touch-bias model fails over the stiff tissue: the pose reported
        # is within the soft touches' bound of where they alone put it, plus
        # its distance from there (the triangle inequality, from the pose
        # reported: the minima's mean when it is reported, not T).
        shift = registration_rms(T_soft, estimate[0], P_R)
        bound = bound + shift
        bootstrap_bound = bootstrap_bound + shift
        pulled = (
            f"the touches over stiff tissue pulling the pose {disagreement * 1e3:.2f} mm from "
            f"where the rest put it (their noise allows {disagreement_limit * 1e3:.2f} mm; "
            f"the pose reported is {shift * 1e3:.2f} mm from there"
        )
    # The calibration (``TrustLimits.calibration``) widens what the model
    # says, before the flag reads it; the reasons name both.
    factor = limits.calibration_stated if stated else limits.calibration
    model_bound, model_bootstrap_bound = bound, bootstrap_bound
    bound, bootstrap_bound = factor * bound, factor * bootstrap_bound
    correlation = neighbour_correlation(A, r, limits.neighbours, limits.neighbour_radius_m)
    reasons = []
    if offset > limits.max_rms_m:
        reasons.append(
            f"the pose is {offset * 1e3:.2f} mm (RMS over the probed points) from the "
            "least-squares minimum of its own touches: the method stopped short of it"
        )
    if stated:
        # The model's error was stated: smooth residuals are expected; are
        # they as small as stated?
        smooth = np.sqrt(max(correlation, 0.0)) * float(np.sqrt(np.mean(r**2)))
        if (
            smooth > limits.max_smooth_to_stated * cad_error.rms_m
            and scale > limits.min_residual_m
        ):
            reasons.append(
                f"the residuals' smooth part ({smooth * 1e3:.3f} mm: neighbouring touches' "
                f"residuals correlate {correlation:.2f}) is {smooth / cad_error.rms_m:.1f} "
                f"times the CAD model's stated {cad_error.rms_m * 1e3:.3f} mm RMS error "
                f"(above {limits.max_smooth_to_stated:g}): the model differs from the organ "
                "more than stated, or the touches share a bias"
            )
    elif correlation > limits.max_residual_correlation and scale > limits.min_residual_m:
        reasons.append(
            f"neighbouring touches' residuals correlate ({correlation:.2f} > "
            f"{limits.max_residual_correlation:g}): the CAD model and the organ differ "
            "smoothly, or the touches share a bias"
        )
    if bootstrap_bound > max(bound, limits.max_rms_m):
        reasons.append(
            f"the registration RMS may exceed {limits.max_rms_m * 1e3:g} mm: "
            f"{limits.confidence:.0%} of {len(bootstrap)} registrations of touches drawn at the "
            f"solution (its noise and bias) are within {model_bootstrap_bound * 1e3:.2f} mm "
            f"of it (the linearized bound {model_bound * 1e3:.2f} mm): the pose lies in a "
            "valley that lets it go further than its curvature says"
            + (f"; both bounds count {pulled})" if pulled else "")
            + (
                f"; widened {factor:g} times by its calibration on sessions, "
                f"{bootstrap_bound * 1e3:.2f} mm"
                if factor > 1
                else ""
            )
        )
    if bound > limits.max_rms_m:
        parts = []
        if cad_floor:
            parts.append(
                f"the CAD model's stated {cad_error.rms_m * 1e3:.2f} mm RMS error "
                f"{cad_floor * 1e3:.2f} mm"
            )
        if spread:
            parts.append(f"other minima that fit about as well {spread * 1e3:.2f} mm")
        if pulled:
            parts.append(pulled + ": their touch bias does not follow the model)")
        part = f"the touches' noise {floor * 1e3:.2f} mm"
        if parts:
            part += ", " + ", ".join(parts)
        at = ""
        if inflate > 1:
            at = (
                f" at a touch noise of {limits.min_sigma_m * 1e3:g} mm, the least it assumes "
                f"(the residuals' {sigma * 1e3:.3f} mm would vouch for any geometry)"
            )
        if factor > 1:
            at += f", widened {factor:g} times by its calibration on sessions"
        reasons.append(
            f"the registration RMS may exceed {limits.max_rms_m * 1e3:g} mm: its "
            f"{limits.confidence:.0%} bound is {bound * 1e3:.2f} mm{at} (predicted floor "
            f"{total * 1e3:.2f} mm: {part})"
        )
    if condition > limits.max_condition_number:
        reasons.append(
            f"condition number {condition:.0f} above {limits.max_condition_number:g}: "
            "a pose direction the surface hardly fixes"
        )
    if noise_m is not None and scale > limits.max_residual_ratio * noise_m:
        reasons.append(
            f"residual scale {scale * 1e3:.2f} mm is {scale / noise_m:.1f} times the "
            f"expected {noise_m * 1e3:.2f} mm: the CAD model and the touches disagree"
        )
    return PoseUncertainty(
        covariance=covariance,
        sigma_m=sigma,
        floor_rms_m=floor,
        residual_rms_m=residual_rms,
        condition_number=condition,
        residual_correlation=correlation,
        trusted=not reasons,
        reasons=reasons,
        touch_bias_m=float(beta) if with_bias else float("nan"),
        touch_bias_std_m=float(np.sqrt(full[6, 6])) if with_bias else float("nan"),
        cad_floor_rms_m=cad_floor,
        ambiguity_rms_m=spread,
        rms_bound_m=max(bound, bootstrap_bound) if len(bootstrap) else bound,
        linear_rms_bound_m=bound,
        offset_from_minimum_m=offset,
        stiff_disagreement_m=disagreement,
        stiff_disagreement_limit_m=disagreement_limit,
        stiff_shift_m=shift,
        bootstrap_rms_m=(
            float(np.sqrt(np.mean(bootstrap**2))) if len(bootstrap) else float("nan")
        ),
        confidence=limits.confidence,
        calibration=factor,
        transform=estimate[0],
        beta_m=estimate[1],
        minima_weights=minima[0],
        estimate="mean" if use_mean else "mode",
    )


def _information(J, sigma, covariance=None, bias_prior_m=None):
    """The Fisher information of residuals with Jacobian J: (J^T C^-1 J, C^-1 J).

    C is ``covariance`` (a stated CAD error's, generalized least squares) or
    sigma^2 I; with a bias column (J's seventh) and ``bias_prior_m``, the
    bias's Gaussian prior is added to its diagonal entry.
    """
    Jw = J / sigma**2 if covariance is None else np.linalg.solve(covariance, J)
    information = J.T @ Jw
    if J.shape[1] > 6 and bias_prior_m:
        information[6, 6] += 1.0 / bias_prior_m**2
    return information, Jw


# The touch-bias model's test leaves out the touches stiffer than e^STIFF_TOUCH_Z
# times the median (``touch_bias_regressor`` above this).
STIFF_TOUCH_Z = 1.0


def _stiff_disagreement(
    surface, A, T, J, z, beta, bias_prior_m, sigma, covariance, points, d, limits, dof
):
    """A specification test of the touch-bias model: (d, limit), m.

    The touch bias is modelled as linear in log stiffness
    (``touch_bias_regressor``). Over a stiff inclusion buried under soft
    tissue it is not: at the paper's noise the soft layer's force stays in
    the noise, the touch reads at the inclusion (about 1 mm deep on the
    shared liver's tumour, buried 1 mm), and the pose takes up what the
    fitted bias leaves: on the shared liver at seed 19 the answer was 2.05
    mm off and vouched for (bound 0.78 mm), its residuals as small over the
    tumour as elsewhere (a feasible GLS on the residuals' scales could not
    see it), and the fit without those touches 1.55 mm away from it, where
    the noise allows 0.36 mm. So the pose is fitted again from
    T without the touches stiffer than e times the median (z > 1), the
    bias term kept for the rest, and its distance d from T (the RMS over the
    probed points) is set against what the touches' noise alone lets two
    such fits differ by. Under the model both fits are consistent and the
    one on all touches is efficient, so their difference has the covariance
    V_soft - V_all (Hausman 1978); ``limit`` is its ``confidence`` quantile
    over the points (``rms_quantile``). Beyond it, the pose is as far from
    the truth as the soft touches' fit is, plus its distance from that
    fit (the triangle inequality): ``pose_uncertainty`` adds the distance
    of the pose it reports (which is T, or the minima's mean) to its
    bounds.

    Args:
        J: (k, 6 or 7) the residuals' Jacobian at T (the bias column last).
        z: The touch-bias regressor, or None (then untested).
        covariance: (k, k) the residuals' covariance under a stated CAD
            error, or None.
        points, d: The probed points in R, and the same posed by T about the
            touches' centre (``pose_jacobian``'s), m.

    Returns:
        (d, limit, T_soft), the soft touches' pose last; NaN, NaN and None
        when untested: no bias term, fewer than ``_MIN_STIFF_TOUCHES``
        stiff touches, or fewer than ``_MIN_SOFT_TOUCHES`` others.
    """
    nan = (float("nan"), float("nan"), None)
    if z is None:
        return nan
    stiff = np.asarray(z, dtype=float) > STIFF_TOUCH_Z
    soft = ~stiff
    if stiff.sum() < _MIN_STIFF_TOUCHES or soft.sum() < _MIN_SOFT_TOUCHES:
        return nan
    C_soft = None if covariance is None else covariance[np.ix_(soft, soft)]
    T_soft = refine_point_to_plane(
        surface,
        A[soft],
        T,
        scale=sigma,
        robust=False,
        z=z[soft],
        beta=beta,
        bias_prior_m=bias_prior_m,
        covariance=C_soft,
    )[0]
    # The limit at a touch noise of no less than ``min_sigma_m``, as the
    # bounds take it: noise-free touches' residual scale (0.01 mm on Table
    # II's Example 4) would otherwise call a 0.09 mm disagreement a failed
    # model, where the bounds already assume five times that noise.
    noise = max(sigma, limits.min_sigma_m)
    if covariance is not None:
        covariance = covariance + (noise**2 - sigma**2) * np.eye(len(A))
    C_soft = None if covariance is None else covariance[np.ix_(soft, soft)]
    D = np.linalg.pinv(_information(J[soft], noise, C_soft, bias_prior_m)[0])[:6, :6]
    D = D - np.linalg.pinv(_information(J, noise, covariance, bias_prior_m)[0])[:6, :6]
    w, U = np.linalg.eigh(0.5 * (D + D.T))
    D = (U * np.maximum(w, 0.0)) @ U.T
    limit = rms_quantile(D, d, limits.confidence, dof=dof)
    return registration_rms(T_soft, T, points), limit, T_soft


def bootstrap_rms(
    surface,
    Q,
    normals,
    T,
    points,
    sigma,
    draws,
    seed,
    dof=None,
    z=None,
    beta=0.0,
    bias_prior_m=None,
    cad_covariance=None,
):
    """The registration RMS of a parametric bootstrap about the solution T, m.

    Each draw puts the touches on the CAD surface where T reads them (their
    closest points Q, outward normals in C), moves them along the normals by
    the fitted touch bias beta z and by white noise of ``sigma`` (and, with
    ``cad_covariance``, by the stated CAD error's correlated part), and
    registers them again from T, as the final polish does (least squares,
    generalized under a stated error); its RMS displacement of ``points``
    from T is one sample of the estimator's own error (Efron and Tibshirani
    1993, ch. 6). ``TrustLimits.bootstrap_draws``: why.

    Args:
        Q, normals: (k, 3) the touches' closest points on the CAD surface
            and its outward normals there, in C (``SurfaceModel.closest`` of
            the touches posed by T; not the posed touches themselves, which
            ``point_to_plane_residuals`` returns: draws about them carry the
            data's residuals).
        T: 4x4 X_CR at the solution.
        points: (n, 3) the probed points in R, m.
        sigma: The touches' noise along the normal, m.
        draws, seed: How many draws, and the seed of their generator.
        dof: The degrees of freedom of ``sigma`` when it was estimated from
            the residuals: each draw's noise is then sigma sqrt(dof /
            chi^2(dof)) (``rms_quantile``); None: sigma known.
        z, beta, bias_prior_m: The touch bias term (None: none).
        cad_covariance: (k, k) the stated CAD error's covariance between the
            touches, m^2; None: the model taken as exact.

    Returns:
        (draws,) RMS displacements, m.
    """
    rng = np.random.default_rng(seed)
    T = np.asarray(T, dtype=float)
    k = len(Q)
    on_surface = transform_points(np.linalg.inv(T), Q)
    n_R = np.asarray(normals, dtype=float) @ T[:3, :3]
    offset = np.zeros(k) if z is None else float(beta) * np.asarray(z, dtype=float)
    whitening, F = None, None
    if cad_covariance is not None:
        K = np.asarray(cad_covariance, dtype=float)
        whitening = _whitening_of(sigma**2 * np.eye(k) + K)
        F = _square_root(K)
    out = np.empty(draws)
    for i in range(draws):
        s = sigma if dof is None else sigma * np.sqrt(dof / rng.chisquare(dof))
        e = s * rng.standard_normal(k)
        if F is not None:
            e = e + F @ rng.standard_normal(k)
        A = on_surface + n_R * (offset + e)[:, None]
        Tb = refine_point_to_plane(
            surface,
            A,
            T,
            scale=sigma,
            robust=False,
            z=z,
            beta=beta,
            bias_prior_m=bias_prior_m if z is not None else None,
            whitening=whitening,
        )[0]
        out[i] = registration_rms(Tb, T, points)
    return out


def bootstrap_quantile(draws, q):
    """The q bound of B bootstrap draws: their ceil(q (B + 1))-th smallest
    (at most the largest). The draws cut the line into B + 1 parts of equal
    chance, so this order statistic lies above a new error with probability
    at least q (Davison and Hinkley 1997, sec. 5.2); the interpolated sample
    quantile covers less (about 0.88 at q = 0.9 and B = 32)."""
    x = np.sort(np.asarray(draws, dtype=float).reshape(-1))
    if x.size == 0:
        raise ValueError("bootstrap_quantile needs at least one draw")
    return float(x[min(order_statistic_rank(x.size, q), x.size) - 1])


def _square_root(C):
    """F with F F^T = C, for a symmetric positive semi-definite C (its
    eigenvectors scaled by the roots of its eigenvalues, the negative ones of
    rounding taken as 0): draws F x of x ~ N(0, I) have covariance C."""
    value, vector = np.linalg.eigh(0.5 * (C + C.T))
    return vector * np.sqrt(np.clip(value, 0.0, None))


def _rms_displacement(covariance, d):
    """The RMS displacement over points d (from the centre) that a 6x6 pose
    covariance predicts: a point p moves by w x (p - center) + v, its
    variance is the trace of A_p Cov A_p^T with A_p = [-[p - center]x, I]."""
    Cr, Ct, Crt = covariance[:3, :3], covariance[3:, 3:], covariance[:3, 3:]
    trace_rot = np.einsum("ij,ij->i", d, d) * np.trace(Cr) - np.einsum("ij,jk,ik->i", d, Cr, d)
    # The cross term, twice trace(-[d]x Crt) = 2 a . d, with a the vector of
    # Crt's antisymmetric part.
    a = np.array([Crt[2, 1] - Crt[1, 2], Crt[0, 2] - Crt[2, 0], Crt[1, 0] - Crt[0, 1]])
    variance = trace_rot + np.trace(Ct) + 2 * (d @ a)
    return float(np.sqrt(max(np.mean(variance), 0.0)))


def rms_quantile(
    covariance, d, q, weights=(1.0,), distances=(0.0,), draws=8000, dof=None, fixed=None
):
    """The q-quantile of the registration RMS over points d (from the centre), m.

    A pose error delta ~ N(0, covariance) moves the points by A_p delta
    (``_rms_displacement``), so the squared RMS is the quadratic form
    delta^T M delta, M the mean of A_p^T A_p: a weighted sum of six chi^2(1)
    variables, whose quantile has no closed form. It is drawn (a fixed
    seed: the same answer every call), each draw about one of the minima of
    ``_minima`` (the chosen one at distance 0), picked with its weight:
    RMS^2 = d_k^2 + delta^T M delta.

    Args:
        dof: The degrees of freedom of the noise's scale when it was
            estimated from the residuals: each draw's ``covariance`` is then
            scaled by dof / chi^2(dof), the pose error a multivariate t (the
            predictive distribution of a fit whose noise is estimated, Box
            and Tiao 1973); None: the scale known.
        fixed: A (6, 6) covariance added to each draw unscaled (a stated CAD
            error's part); None: none.
    """
    M = _displacement_metric(d)
    rng = np.random.default_rng(0)
    delta = rng.standard_normal((draws, 6)) @ _square_root(covariance).T
    if dof is not None:
        delta = delta * np.sqrt(dof / rng.chisquare(dof, draws))[:, None]
    if fixed is not None:
        delta = delta + rng.standard_normal((draws, 6)) @ _square_root(fixed).T
    squared = np.einsum("ni,ij,nj->n", delta, M, delta)
    w = np.asarray(weights, dtype=float)
    if len(w) > 1:
        k = rng.choice(len(w), size=draws, p=w / w.sum())
        squared = squared + np.asarray(distances, dtype=float)[k] ** 2
    return float(np.sqrt(np.quantile(squared, q)))


def _displacement_metric(d):
    """M = mean over points of A_p^T A_p, A_p = [-[d_p]x, I]: the squared RMS
    displacement of points d (from the centre) under a pose error delta is
    delta^T M delta. In closed form, with m the mean of d:
    [[mean(|d|^2) I - mean(d d^T), [m]x], [-[m]x, I]]."""
    d = np.asarray(d, dtype=float).reshape(-1, 3)
    m = d.mean(axis=0) if len(d) else np.zeros(3)
    M = np.eye(6)
    M[:3, :3] = np.mean(np.sum(d**2, axis=1)) * np.eye(3) - d.T @ d / max(len(d), 1)
    M[:3, 3:] = _skew(m)
    M[3:, :3] = -_skew(m)
    return M


def _mixture_rms(weights, distances):
    """The RMS of the minima's mixture, sqrt(sum_k w_k d_k^2), m."""
    w = np.asarray(weights, dtype=float)
    return float(np.sqrt(np.sum(w / w.sum() * np.square(distances))))


def _minima(
    surface,
    A,
    solutions,
    best,
    points,
    sigma,
    z=None,
    bias_prior_m=None,
    same_m=0.0,
    covariance=None,
):
    """The distinct minima of the multi-start and how well each fits:
    (weights w_k, minima [(T_k, beta_k)]), the chosen one first.

    The covariance describes the minimum the multi-start chose; a noise draw
    on a barely observed organ leaves other minima nearly as low (seen on a
    15 mm curvature radius at the paper's noise: two minima 2.5 mm apart,
    their chi^2 1.7 apart, a barrier of 21 between). Each distinct minimum
    k of the seeds is weighted by its likelihood against the chosen one,
    w_k ~ exp(-delta chi^2_k / 2) (a mixture of the minima, each a point);
    ``pose_uncertainty`` takes each one's RMS displacement of the probed
    points from the pose reported: the expected squared error if the truth
    lay at any of them.

    Args:
        A: (k, 3) the touches the chi^2 is counted over (the inliers), R, m.
        solutions: [(T, beta)] of the other seeds (``register_touches``).
        best: (T, beta) chosen (as ``register_touches`` reports it).
        points: (n, 3) probed points in R, m.
        sigma: The touches' noise along the normal, m.
        z, bias_prior_m: The touch bias term (None: none).
        same_m: Minima closer than this (RMS over the points) are one, m
            (``pose_uncertainty``: the floor; a minimum nearer adds less
            than the floor itself).
        covariance: (k, k) the residuals' covariance under a stated CAD
            error, m^2 (the chi^2 then generalized: e^T C^-1 e); None:
            sigma^2 I.
    """
    chi2 = _chi2(surface, A, z, bias_prior_m, sigma, covariance)
    base = chi2(*best)
    kept = [(np.asarray(best[0], dtype=float), float(best[1]))]
    weights = [1.0]
    for T, b in solutions:
        T = np.asarray(T, dtype=float)
        near = [registration_rms(T, K, points) for K, _ in kept]
        if min(near) < max(same_m, 1e-6):
            continue  # the same minimum, found again
        kept.append((T, float(b)))
        weights.append(float(np.exp(-0.5 * max(chi2(T, b) - base, 0.0))))
    return np.array(weights) / np.sum(weights), kept


def minima_mean(weights, minima, points):
    """The posterior mean of a mixture of minima: (X_CR, beta).

    Under the minima's mixture (``_minima``: each minimum k the truth with
    probability w_k) the estimate of least expected squared registration
    error - the RMS over the probed points, ``registration_rms`` - is the
    rigid pose nearest, over those points, to their mean position
    sum_k w_k T_k p: Arun's fit of the points to it (the Bayes estimator
    under squared loss; the pose's Frechet mean in that metric). With one
    minimum it is that minimum. Where the data leave two minima nearly as
    likely (a round top under noise), choosing one is right half the time
    and off by their separation otherwise; the mean is off by half of it
    either way.

    Args:
        weights: (m,) the minima's weights (summing to 1).
        minima: [(T, beta)] (``_minima``).
        points: (n, 3) the probed points in R, m.
    """
    from systems.estimation.registration import arun

    w = np.asarray(weights, dtype=float)
    if len(minima) == 1:
        return np.asarray(minima[0][0], dtype=float), float(minima[0][1])
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    target = sum(wk * transform_points(T, P) for wk, (T, _) in zip(w, minima, strict=True))
    beta = float(sum(wk * b for wk, (_, b) in zip(w, minima, strict=True)))
    return arun(P, target), beta


def _chi2(surface, A, z=None, bias_prior_m=None, sigma=None, covariance=None):
    """The chi^2 of a pose and touch bias on the touches A: chi2(T, beta).

    The residuals less the bias (``touch_bias_regressor`` z; None: none),
    whitened by the Cholesky factor of ``covariance`` (generalized least
    squares) or divided by ``sigma``, squared and summed, plus the bias's
    Gaussian prior of standard deviation ``bias_prior_m``.
    """
    zz = np.zeros(len(A)) if z is None else np.asarray(z, dtype=float)
    lam = 1.0 / bias_prior_m**2 if (z is not None and bias_prior_m) else 0.0
    L = None if covariance is None else np.linalg.cholesky(covariance)

    def chi2(T, b):
        e = point_to_plane_residuals(surface, A, T)[2] - b * zz
        if L is not None:
            e = solve_triangular(L, e, lower=True)
            return float(e @ e) + lam * b**2
        return float(np.sum(e**2)) / sigma**2 + lam * b**2

    return chi2


def neighbour_correlation(points, residuals, k=3, radius=8e-3):
    """Correlation of each point's residual with the mean of its neighbours' residuals.

    The neighbours of a point are its ``k`` nearest others within ``radius``
    (points with none are left out). NaN with fewer than 10 points that
    have neighbours.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    r = np.asarray(residuals, dtype=float).reshape(-1)
    if len(P) < 11:
        return float("nan")
    d = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    order = np.argsort(d, axis=1)[:, :k]
    near = np.take_along_axis(d, order, axis=1) <= radius
    has = near.any(axis=1)
    if has.sum() < 10:
        return float("nan")
    mean_near = np.array([r[order[i][near[i]]].mean() for i in np.flatnonzero(has)], dtype=float)
    a, b = r[has] - r[has].mean(), mean_near - mean_near.mean()
    den = np.sqrt(np.sum(a**2) * np.sum(b**2))
    return float(np.sum(a * b) / den) if den > 0 else 0.0


def _robust_scale(r, floor=1e-6):
    return max(_MAD_TO_SIGMA * float(np.median(np.abs(r - np.median(r)))), floor)


def _step(T, dx, center):
    """exp(dx) applied in C about ``center``: Q -> center + R (Q - center) + v."""
    R = rotation_exp(dx[:3])
    D = np.eye(4)
    D[:3, :3] = R
    D[:3, 3] = center - R @ center + dx[3:]
    return D @ T


def refine_point_to_plane(
    surface,
    A,
    T,
    scale=None,
    max_iterations=100,
    tolerance=1e-8,
    robust=True,
    z=None,
    beta=0.0,
    bias_prior_m=None,
    covariance=None,
    whitening=None,
):
    """Levenberg-Marquardt on the point-to-plane residuals of touches A (R) from X_CR = T.

    Each step is Gauss-Newton's on the Cauchy-weighted (IRLS) residuals,
    damped as Levenberg-Marquardt's (Marquardt 1963; the damping on the
    diagonal of the normal equations) and kept only if it lowers the cost,
    so the pose settles in a minimum instead of wandering: the cost is
    piecewise smooth (the closest point moves from facet to facet), and
    along a weakly observed direction undamped steps went back and forth,
    200 iterations without converging, the pose anywhere in a 2 mm valley.

    Args:
        scale: The Cauchy weights' scale, m; None: the residuals' robust
            scale, re-estimated over the first ``_SCALE_ITERATIONS``
            iterations, then held (a moving scale moves the minimum).
        robust: False: plain least squares (the final polish).
        z, beta, bias_prior_m: The touch bias (``touch_bias_regressor``):
            with z (k,) given, each touch's residual is r - beta z and beta
            (m) is estimated with the pose, under a zero-mean Gaussian prior
            of standard deviation ``bias_prior_m``; None: no bias term.
        covariance: (k, k) the residuals' covariance, m^2, for generalized
            least squares (with ``robust=False``): the cost is
            e^T C^-1 e, the residuals whitened by C's Cholesky factor
            (Aitken 1935). A CAD model's stated error correlates the
            touches' residuals (``CadError.covariance``): ordinary least
            squares then moves the pose with the error's smooth part, and
            the generalized one, the best linear unbiased estimator, by
            less. None: ordinary (or robust) least squares.
        whitening: (k, k) ``covariance``'s whitening L^-1 (``_whitening_of``),
            in its place, when the caller has it already: a bootstrap
            registers many sets of touches under one covariance.

    Returns:
        (T, residuals (k,) less the bias, iterations, converged, beta).
        Converged: the step fell below ``tolerance`` (m of motion over the
        touches), or no damped step lowers the cost any more.
    """
    A = np.asarray(A, dtype=float)
    with_bias = z is not None
    z = np.zeros(len(A)) if z is None else np.asarray(z, dtype=float)
    c = _CAUCHY_K
    L = None
    if covariance is not None or whitening is not None:
        if robust:
            raise ValueError("generalized least squares (covariance) is for robust=False")
        L = whitening if whitening is not None else _whitening_of(covariance)
        # Whitened residuals have unit variance: the prior's scale is 1.
        scale = 1.0

    def whiten(x):
        return x if L is None else L @ x

    def evaluate(T, beta):
        Q, n, r = point_to_plane_residuals(surface, A, T)
        return Q, n, whiten(r - beta * z)

    def prior(s):
        return (s / bias_prior_m) ** 2 if (with_bias and bias_prior_m) else 0.0

    def cost(e, beta, s):
        data = (c * s) ** 2 * np.log1p((e / (c * s)) ** 2) if robust else e**2
        return 0.5 * float(np.sum(data)) + 0.5 * prior(s) * beta**2

    Q, n, e = evaluate(T, beta)
    s = scale if scale is not None else _robust_scale(e, 1e-5)
    current = cost(e, beta, s)
    zs = float(np.sqrt(np.mean(z**2)))  # the bias step's motion over the touches
    mu = 1e-6  # the damping, relative to the normal equations' diagonal
    converged = False
    iterations = 0
    while iterations < max_iterations and not converged:
        iterations += 1
        center = Q.mean(axis=0)
        J = pose_jacobian(Q, n, center)
        w = 1.0 / (1.0 + (e / (c * s)) ** 2) if robust else np.ones_like(e)
        if with_bias:
            J = np.hstack([J, -z[:, None]])
        J = whiten(J)
        H = J.T @ (J * w[:, None])
        g = J.T @ (w * e)
        lam = prior(s)
        if with_bias:
            H[6, 6] += lam
            g[6] += lam * beta
        lever = np.sqrt(np.mean(np.sum((Q - center) ** 2, axis=1)))
        D = np.diag(np.maximum(np.diag(H), 1e-12 * np.max(np.diag(H))))
        while True:
            dx = -np.linalg.lstsq(H + mu * D, g, rcond=None)[0]
            T_new = _step(T, dx[:6], center)
            beta_new = beta + float(dx[6]) if with_bias else beta
            Q_new, n_new, e_new = evaluate(T_new, beta_new)
            trial = cost(e_new, beta_new, s)
            step = np.linalg.norm(dx[:3]) * lever + np.linalg.norm(dx[3:6])
            if with_bias:
                step += abs(dx[6]) * zs
            if trial <= current:
                break
            if step < tolerance or mu > 1e10:
                # No step downhill, down to the tolerance: a minimum (or a
                # facet's kink that no step along the local model crosses).
                converged = True
                break
            mu *= 10.0
        if converged:
            break
        T, beta, Q, n, e, current = T_new, beta_new, Q_new, n_new, e_new, trial
        mu = max(mu / 10.0, 1e-9)
        converged = bool(step < tolerance)
        if scale is None and iterations < _SCALE_ITERATIONS:
            s = _robust_scale(e, 1e-5)
            current = cost(e, beta, s)
    r = point_to_plane_residuals(surface, A, T)[2] - beta * z
    return T, r, iterations, converged, beta


def _whitening_of(covariance):
    """L^-1 for the Cholesky factor L of ``covariance``: L^-1 e has unit
    covariance. Formed once, it is a product at each step of a refinement (a
    triangular solve a step took most of a bootstrap's time)."""
    L = np.linalg.cholesky(np.asarray(covariance, dtype=float))
    return solve_triangular(L, np.eye(len(L)), lower=True)


def _restart_guesses(T, A):
    """The local restarts' seeds about T (T itself first): the default seeds'
    pattern, ``RESTART_ANGLE_DEG`` and ``RESTART_SHIFT_M`` wide, about the
    touches A's centroid."""
    return default_initial_guesses(T, A, np.radians(RESTART_ANGLE_DEG), RESTART_SHIFT_M)


def least_squares_minima(surface, A, T, seeds, max_iterations=100):
    """The point-to-plane least-squares minima of touches A about a pose T
    that is not one: [(T_k, 0.0)], the best-fitting first.

    The paper's CMU (``registration.cmu_register``) answers with a pose of
    its own cost, which can sit in another minimum of the touches' than the
    one that fits them best: on a 15 mm curvature radius at a drawn pose,
    noise-free, 1.73 mm off and 0.11 mm from the minimum it stopped by, the
    true pose fitting the same touches exactly. Refined from T, from the
    restarts' pattern about it (``RESTART_ANGLE_DEG``, ``RESTART_SHIFT_M``,
    the robust multi-start's basin hopping) and from the CMU's own seeds,
    these minima are what ``pose_uncertainty`` weighs (``_minima``) and
    measures T against.

    Args:
        A: (k, 3) the touches, R, m.
        T: 4x4 X_CR, the pose reported.
        seeds: The multi-start's seeds (4x4 each).

    Returns:
        The minima, ordered by their sum of squared residuals (no touch bias).
    """
    A = np.asarray(A, dtype=float)
    T = np.asarray(T, dtype=float)
    found = []
    for T0 in [*_restart_guesses(T, A), *seeds]:
        T_k, r = refine_point_to_plane(
            surface, A, np.asarray(T0, dtype=float), max_iterations=max_iterations, robust=False
        )[:2]
        found.append((float(r @ r), T_k))
    found.sort(key=lambda item: item[0])
    return [(T_k, 0.0) for _, T_k in found]


def bias_regressor_used(
    touches, bias_prior_m=DEFAULT_TOUCH_BIAS_PRIOR_M, min_spread=TOUCH_BIAS_MIN_SPREAD
):
    """The touch-bias regressor ``register_touches`` estimates beta on, or None
    where it models no bias: none asked for (``bias_prior_m`` None), or the
    touches' log stiffness spreads less than ``min_spread``."""
    if bias_prior_m is None:
        return None
    z = touch_bias_regressor(touches)
    return None if np.std(z) < min_spread else z


def touch_bias_regressor(touches):
    """Each touch's log stiffness less the median: what its bias follows.

    The touch is the onset of a fit of one contact law to the re-approach
    (``systems.estimation.touch``), pressed on until the force stands out
    of the noise. Where the tissue's law differs from the fit's (a buried
    inclusion engaged on the way in, a ball that is not a paraboloid, real
    tissue), the onset is off by an amount that grows with how far the
    press went, which falls as the tissue stiffens: the touches over stiff
    tissue read deeper or shallower than those over soft tissue by an
    amount close to linear in log stiffness (at the paper's noise, on the
    liver lobe and the shared liver, the touches' residuals at the true pose
    correlate with log stiffness at about -0.9; a Monte Carlo of the fit on
    a d^1.8 law gives -0.06 mm at 1e5 N/m^2 and -0.01 mm at 3e6). So the
    registration estimates beta, in m per e-fold of stiffness, with the
    pose: residual = distance to the CAD - beta z.
    """
    log_c = np.log([t.stiffness for t in touches])
    return log_c - np.median(log_c)


def robust_cost(r, scale):
    """Cauchy's cost of residuals r at one scale (lower is better)."""
    return float(np.sum(np.log1p((np.asarray(r) / (_CAUCHY_K * scale)) ** 2)))


def register_touches(
    surface,
    touches,
    initial_guesses,
    outlier_sigmas=4.0,
    min_outlier_m=0.5e-3,
    max_iterations=100,
    bias_prior_m=DEFAULT_TOUCH_BIAS_PRIOR_M,
    bias_min_spread=TOUCH_BIAS_MIN_SPREAD,
    bound=None,
    restarts=0,
    cad_error=None,
    noise_m=None,
):
    """Multi-start robust point-to-plane registration of ``Touch``es.

    Args:
        restarts: Rounds of local restarts about the chosen solution (the
            default seeds' pattern, ``RESTART_ANGLE_DEG`` and
            ``RESTART_SHIFT_M`` wide), each kept if it finds a lower cost;
            they stop at the first round that does not.
        bound: A ``MisalignmentBound``: the seeds whose solution lies beyond
            it are not chosen (their cost is reported as inf); None: any.
        cad_error: A ``CadError``, the CAD model's stated error: the final
            polish is generalized least squares with the residuals'
            covariance noise^2 I + K (``refine_point_to_plane(covariance=)``;
            K the error's between the touches); None: ordinary.
        noise_m: The touches' noise for that covariance, m; None: the
            residuals' robust scale.
        bias_prior_m: The prior standard deviation of the touch bias beta
            (m per e-fold of stiffness, ``touch_bias_regressor``), estimated
            with the pose; None: no bias term (the touches taken as they
            read).
        bias_min_spread: The bias term is used only when the touches' log
            stiffness spreads at least this much (standard deviation): on
            a uniform tissue there is no stiffness-borne bias to estimate,
            and what little the stiffness varies follows the geometry, so a
            term on it trades against the pose (noise-free, on a 15 mm
            curvature radius, log stiffness spread 0.02-0.03: 0.65 mm
            without the term, 1.16 mm with it, with the probe's 2 mm
            tessellation; 0.078 and 0.093 mm with the 1 mm one).

    Returns:
        dict with transform, residuals (of every touch at the final pose,
        less the bias), inliers (bool per touch), iterations, converged,
        seed_index, seed_cost, scale, beta (m; 0 without the bias term), z
        (the regressor, or None), admissible (whether the chosen solution is
        within the bound: False only when no seed's is).
    """
    if len(touches) < 6:
        raise RegistrationError(
            f"{len(touches)} usable touches: point-to-plane registration needs at least 6 "
            "(one constraint each on the 6 pose parameters); probe more, or use the "
            "paper's CMU (method 'cmu'), which counts every sample"
        )
    A = np.array([t.point for t in touches])
    z = bias_regressor_used(touches, bias_prior_m, bias_min_spread)
    bias = {"z": z, "bias_prior_m": bias_prior_m}

    def refine_all(seeds):
        return [
            refine_point_to_plane(surface, A, np.asarray(T0, float), None, max_iterations, **bias)
            for T0 in seeds
        ]

    def choose(results):
        # One scale for every seed's cost: the smallest robust scale among them.
        scale = min(_robust_scale(r, 1e-5) for _, r, _, _, _ in results)
        costs = np.array([robust_cost(r, scale) for _, r, _, _, _ in results])
        admissible = np.ones(len(results), dtype=bool)
        if bound is not None:
            admissible = np.array([bound.admits(T, A) for T, _, _, _, _ in results])
        if admissible.any():
            costs[~admissible] = np.inf
        return int(np.argmin(costs)), costs, admissible

    results = refine_all(initial_guesses)
    k, costs, admissible = choose(results)
    for _ in range(restarts):
        # Basin hopping: the valley of a barely observed pose holds minima a
        # few degrees apart that the wide seeds step over (noise-free, on a
        # 15 mm curvature radius: the chosen one 1.26 mm off, one 3 degrees
        # away 0.05 mm).
        results += refine_all(_restart_guesses(results[k][0], A)[1:])
        previous, (k, costs, admissible) = k, choose(results)
        if k == previous:
            break
    T, r, it, ok, beta = results[k]
    s = _robust_scale(r, 1e-5)
    inliers = np.abs(r) <= max(outlier_sigmas * s, min_outlier_m)
    # Every seed's solution before the polish, the chosen one first, for how
    # far apart the fits that fit about as well lie (``_minima``): (T, beta)
    # where admissible.
    solutions = [(results[k][0], results[k][4])] + [
        (T_, b_)
        for i, ((T_, _, _, _, b_), ok_) in enumerate(zip(results, admissible, strict=True))
        if ok_ and i != k
    ]
    if inliers.sum() >= 6:
        polish = {
            "scale": s,
            "max_iterations": max_iterations,
            "robust": False,
            "z": None if z is None else z[inliers],
            "bias_prior_m": bias_prior_m,
        }
        if cad_error is not None and cad_error.rms_m > 0:
            sigma = s if noise_m is None else float(noise_m)
            covariance = sigma**2 * np.eye(int(inliers.sum())) + cad_error.covariance(A[inliers])
            T, beta, it2, ok, solutions = _gls_multi_start(
                surface, A[inliers], solutions, covariance, polish, bound, restarts
            )
        else:
            T, _, it2, ok, beta = refine_point_to_plane(
                surface, A[inliers], T, beta=beta, **polish
            )
            others, it3 = _polish_likely(
                surface, A[inliers], (T, beta), solutions[1:], polish, bound
            )
            solutions = [(T, beta), *others]
            it2 += it3
        it += it2
        r = point_to_plane_residuals(surface, A, T)[2] - (0.0 if z is None else beta * z)
    else:
        inliers = np.ones(len(A), dtype=bool)
    return {
        "transform": T,
        "residuals": r,
        "inliers": inliers,
        "iterations": it,
        "converged": ok,
        "seed_index": k,
        "seed_cost": costs,
        "scale": s,
        "beta": beta if z is not None else 0.0,
        "z": z,
        "admissible": bool(admissible[k]),
        "solutions": solutions,
    }


def _polish_likely(surface, A, chosen, others, polish, bound, max_delta_chi2=_LIKELY_DELTA_CHI2):
    """The other minima that could weigh beside the chosen polished one, polished alike.

    The robust minima sit a little away from the least-squares ones the
    chosen minimum is polished to; for their weights and their mean
    (``_minima``, ``minima_mean``) each is polished the same way, once
    (found again by several seeds: one), if its chi^2 (at the polish's
    scale) is within ``max_delta_chi2`` of the chosen one's (a likelihood
    ratio of 1000); the rest are kept as they are, their weight nil.

    Returns:
        ([(T, beta)] the others, within ``bound``; iterations).
    """
    chi2 = _chi2(surface, A, polish["z"], polish["bias_prior_m"], sigma=polish["scale"])
    base = chi2(*chosen)
    kept, polished, seen, iterations = [], [np.asarray(chosen[0], dtype=float)], [], 0
    for T0, b0 in others:
        T0 = np.asarray(T0, dtype=float)
        if chi2(T0, b0) - base > max_delta_chi2:
            kept.append((T0, b0))
            continue
        if any(registration_rms(T0, K, A) < 1e-5 for K in seen):
            continue  # the same robust minimum, found by another seed
        seen.append(T0)
        T, _, it, _, beta = refine_point_to_plane(surface, A, T0, beta=b0, **polish)
        iterations += it
        if bound is not None and not bound.admits(T, A):
            continue
        if min(registration_rms(T, K, A) for K in polished) < 1e-6:
            continue  # a minimum already polished
        polished.append(T)
        kept.append((T, beta))
    return kept, iterations


def _gls_multi_start(surface, A, solutions, covariance, polish, bound, restarts):
    """The generalized least-squares polish, from every minimum of the robust
    multi-start, chosen by its own cost.

    A stated CAD error changes which minimum fits best, not only where a
    minimum lies: on a barely observed organ the ordinary fit's minimum is
    a pose that reads part of the model's smooth error as motion, and the
    generalized fit polished from there stays in that basin (a 15 mm
    curvature radius, noise-free, 0.1 mm RMS error: 3 mm off when polished
    from the ordinary fit's minimum, 0.1-0.4 mm when from the true pose).
    So each of the robust minima is polished, the lowest generalized cost
    chosen (within ``bound``), and local restarts made about it as in the
    robust search.

    Args:
        A: (k, 3) the inlier touches, R, m.
        solutions: [(T, beta)] the robust minima, the robust choice first.
        covariance: (k, k) the residuals' covariance, m^2.
        polish: ``refine_point_to_plane``'s other arguments (z, the prior).

    Returns:
        (T, beta, iterations, converged, solutions): the chosen minimum
        and every polished one within the bound, the chosen first
        ([(T, beta)], for ``_minima``).
    """
    chi2 = _chi2(surface, A, polish["z"], polish["bias_prior_m"], covariance=covariance)

    def polished(T0, beta0):
        T, _, it, ok, beta = refine_point_to_plane(
            surface, A, np.asarray(T0, float), beta=beta0, covariance=covariance, **polish
        )
        cost = chi2(T, beta)
        if bound is not None and not bound.admits(T, A):
            cost = np.inf
        return T, beta, it, ok, cost

    found = [polished(T0, b0) for T0, b0 in solutions]
    costs = [f[4] for f in found]
    k = int(np.argmin(costs))
    for _ in range(restarts):
        T0, b0 = found[k][0], found[k][1]
        found += [polished(T_, b0) for T_ in _restart_guesses(T0, A)[1:]]
        costs = [f[4] for f in found]
        previous, k = k, int(np.argmin(costs))
        if k == previous:
            break
    if not np.isfinite(costs[k]):
        k = 0  # none within the bound: the robust choice, polished
    T, beta, _, ok, _ = found[k]
    iterations = sum(f[2] for f in found)
    ordered = [found[k]] + [f for i, f in enumerate(found) if i != k and np.isfinite(f[4])]
    return T, beta, iterations, ok, [(f[0], f[1]) for f in ordered]
