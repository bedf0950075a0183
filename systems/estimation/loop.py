"""The palpation loop: what one probe's record does to the estimate, and where to probe next.

Ayvali et al., Fig. 4: each probe's record gives a stiffness (the slope of
its force-depth line fit), the GP learns it at the probe's contact point,
the CMU updates the registration, and the strategy chooses the next contact
point on the GP posterior (after the initial design). This module is that
loop, once, without Drake: the station's estimator system hosts it (one
``observe`` per record event), and so do the replay on recorded data and
``palpate demo``. Every rule of the loop lives here:

- a record is *usable* if its status is one of ``USABLE_STATUSES`` and it
  has samples; its stiffness enters the GP only if the line fit is valid
  with a positive slope;
- after every probe the point it was aimed to touch is marked tried (a
  wider neighbourhood after a failed probe), so the strategy does not
  propose it again (``ProbePlanner.mark_tried``);
- the registration's schedule (``config.registration``: the robust
  point-to-plane method or the paper's CMU): the full multi-start at the ``register_from``-th
  usable probe and every ``reregister_every`` after, seeded around the
  identity (the paper's guess) and around the running estimate; one refinement
  from the last estimate in between; a failed attempt keeps the last
  estimate and its message;
- the target handed to the prober is where to aim the ball so that it
  touches at the chosen contact point (``systems.estimation.aiming``).

Frames: R the robot (tool) frame, where the map lives and probes are aimed;
C the CAD frame; the registration estimates X_CR.
"""

import copy
import typing
from dataclasses import dataclass, field

import numpy as np

from systems.estimation.aiming import aim_for_contact
from systems.estimation.constants import (
    DEFORMATIONS,
    GP_HYPERPARAMETERS,
    GP_OUTPUTS,
    STRATEGY_NAMES,
    default_gp_output,
)
from systems.estimation.errors import check_wavelength_range
from systems.estimation.gp import StiffnessGP
from systems.estimation.information import pose_information, probe_information_gain
from systems.estimation.planner import ProbePlanner
from systems.estimation.point_to_plane import CadError, TrustLimits
from systems.estimation.probe_log import USABLE_STATUSES
from systems.estimation.registration import (
    REGISTRATION_METHODS,
    RegistrationError,
    default_initial_guesses,
    register,
)
from systems.estimation.stiffness import fit_probe_stiffness


@dataclass
class EstimatorConfig:
    """The estimator's settings (the paper's by default, but for the strategy);
    a field of a ``Scenario``."""

    # The probing strategy after the initial design (systems.estimation.
    # acquisition.STRATEGIES): lse (level-set estimation of the stiff region,
    # the default: the fewest probes to the stiff region on every simulated
    # scenario and recorded set but one in the strategy statistics,
    # analysis/paper/strategies/table.md), ei (the paper's expected
    # improvement), ei_plugin (EI on the best posterior mean), joint (lse,
    # with every fourth probe where it helps the registration most), ucb,
    # maxvar, uniform or grid.
    strategy: str = "lse"
    # Candidate grid points along each side of the ROI's bounding box.
    grid_n: int = 60
    # The GP's squared-exponential kernel: length-scale (m; the paper: 3 mm,
    # about the probe's tip) and prior standard deviation of the
    # standardized process (the paper: 1).
    gp_length_scale_m: float = 3e-3
    gp_sigma_f: float = 1.0
    # The GP's observation-noise variance, in units of the standardized
    # observations' variance.
    gp_alpha: float = 1e-2
    # The GP's hyperparameters: fixed (the paper's, the three above) or ml
    # (type-II maximum likelihood within gp.DEFAULT_HYPERPARAMETER_BOUNDS,
    # started from the three above), refitted once gp_refit_from stiffness
    # observations are in and every gp_refit_every after.
    gp_hyperparameters: str = "fixed"
    gp_refit_from: int = 10
    gp_refit_every: int = 10
    # What the GP models: the stiffness (the paper) or its log (gp.StiffnessGP);
    # None: the strategy's (constants.STRATEGY_GP_OUTPUT: log for lse, the
    # stiffness for every other).
    gp_output: typing.Optional[str] = None  # noqa: UP045 (Drake's YAML reads Optional)
    # The CMU's multi-start schedule: the first registration (all seeds)
    # once this many usable probes are in, again every reregister_every
    # usable probes after it; one refinement from the last estimate between.
    register_from: int = 10
    reregister_every: int = 20
    # The registration: robust (point-to-plane on the probes' touches, with
    # quality gates and the pose's uncertainty; systems.estimation.
    # point_to_plane) or the paper's CMU (cmu).
    registration: str = "robust"
    # The CMU's depth model: affine, d = (F - b) / c, or the paper's linear,
    # d = F / c (see systems.estimation.registration.cmu_register).
    deformation: str = "affine"
    # What the user states of the CAD model's accuracy: its RMS error along
    # the normals, m (0: taken as exact), and the wavelengths of that error,
    # m. Its part of the pose's uncertainty is reported and counted in the
    # trust flag (systems.estimation.point_to_plane.CadError).
    cad_error_rms_m: float = 0.0
    cad_error_wavelength_range_m: list[float] = field(default_factory=lambda: [0.02, 0.04])
    # After a probe the strategy no longer proposes points within this of
    # where it was aimed to touch (usable probe; failed probe), m.
    tried_radius_m: float = 1e-3
    failed_radius_m: float = 3e-3

    def validate(self, label="estimator"):
        """Raise ValueError naming the first field that is wrong."""

        def require(ok, name, why):
            if not ok:
                raise ValueError(f"{label}.{name}: {why}")

        require(
            self.strategy in STRATEGY_NAMES,
            "strategy",
            f"{self.strategy!r} is not one of {', '.join(STRATEGY_NAMES)}",
        )
        require(
            self.registration in REGISTRATION_METHODS,
            "registration",
            f"{self.registration!r} is not one of {', '.join(REGISTRATION_METHODS)}",
        )
        require(
            self.deformation in DEFORMATIONS,
            "deformation",
            f"{self.deformation!r} is not one of {', '.join(DEFORMATIONS)}",
        )
        require(
            self.gp_hyperparameters in GP_HYPERPARAMETERS,
            "gp_hyperparameters",
            f"{self.gp_hyperparameters!r} is not one of {', '.join(GP_HYPERPARAMETERS)}",
        )
        require(
            self.gp_output is None or self.gp_output in GP_OUTPUTS,
            "gp_output",
            f"{self.gp_output!r} is not one of {', '.join(GP_OUTPUTS)}",
        )
        require(self.gp_refit_from >= 2, "gp_refit_from", "the likelihood needs at least 2")
        require(self.gp_refit_every >= 1, "gp_refit_every", "must be at least 1")
        require(self.grid_n >= 2, "grid_n", f"{self.grid_n} must be at least 2")
        require(self.cad_error_rms_m >= 0, "cad_error_rms_m", "must not be negative (m)")
        check_wavelength_range(
            self.cad_error_wavelength_range_m, f"{label}.cad_error_wavelength_range_m"
        )
        require(self.gp_length_scale_m > 0, "gp_length_scale_m", "must be positive (m)")
        require(self.gp_sigma_f > 0, "gp_sigma_f", "must be positive")
        require(self.gp_alpha > 0, "gp_alpha", "must be positive")
        require(self.register_from >= 3, "register_from", "need at least 3 probes to register")
        require(self.reregister_every >= 1, "reregister_every", "must be at least 1")
        require(
            self.tried_radius_m >= 0 and self.failed_radius_m >= 0,
            "tried_radius_m",
            "the tried radii must not be negative (m)",
        )
        return self

    def resolved_gp_output(self, strategy=None):
        """What the GP models: ``gp_output``, or the default of ``strategy``
        (a name; None: this config's)."""
        if self.gp_output is not None:
            return self.gp_output
        return default_gp_output(self.strategy if strategy is None else strategy)

    def cad_error(self):
        """The stated CAD error as a ``CadError``, or None (0: exact)."""
        if not self.cad_error_rms_m:
            return None
        return CadError(self.cad_error_rms_m, tuple(self.cad_error_wavelength_range_m))


def _strategy_name(strategy):
    """A strategy's name (a ``ProbingStrategy``'s, or the name itself; None: None)."""
    return strategy if strategy is None or isinstance(strategy, str) else strategy.name


def is_usable(record):
    """Whether a record's samples may be used (map and registration)."""
    return record.status in USABLE_STATUSES and record.n_samples > 0


class PalpationLoop:
    """The estimate after each probe, and the next probe's target.

    Call ``next_target`` for a probe, probe there, then ``observe`` its
    record; repeat. Deterministic given the seed and the records.

    Args:
        roi: ``RegionOfInterest`` in the robot frame R.
        surface: The CAD ``SurfaceModel`` (frame C), or None to skip the
            registration (a replay of recorded data has no CAD model).
        config: ``EstimatorConfig`` (default: the paper's settings).
        seed: Seed of the strategy's random choices.
        n_initial: Probes of the initial design (the ROI's vertices, then
            interior points; the paper: 19).
        probe_radius: The ball's radius, m: targets are aimed so that the
            ball touches where the strategy chose (0: aim at that point).
        strategy: A ``ProbingStrategy`` to use instead of
            ``config.strategy`` (e.g. a raster with its budget).

    Attributes:
        planner: The ``ProbePlanner`` (its ``gp`` is the stiffness map).
        records: The records observed, in order.
        fits: Each record's ``StiffnessFit`` (None for an unusable record).
        registration: The last ``RegistrationResult``, or None.
        registration_error: The last failed attempt's message, or None.
        desired: The contact point chosen for each target, (x, y), m.
        gp_samples: The GP's sample count after each record (the map after
            probe k is the GP on its first ``gp_samples[k - 1]`` samples).
    """

    def __init__(
        self,
        roi,
        surface=None,
        config=None,
        seed=0,
        n_initial=19,
        probe_radius=0.0,
        strategy=None,
    ):
        self.config = (config or EstimatorConfig()).validate()
        c = self.config
        n_vertices = len(roi.vertices)
        if n_initial < n_vertices:
            raise ValueError(
                f"the initial design needs the ROI's {n_vertices} vertices; "
                f"{n_initial} initial probes are fewer"
            )
        gp = StiffnessGP(
            length_scale=c.gp_length_scale_m,
            sigma_f=c.gp_sigma_f,
            alpha=c.gp_alpha,
            output=c.resolved_gp_output(_strategy_name(strategy)),
        )
        self.planner = ProbePlanner(
            roi,
            strategy=c.strategy if strategy is None else strategy,
            gp=gp,
            grid_n=c.grid_n,
            n_interior=n_initial - n_vertices,
            seed=seed,
        )
        self.surface = surface
        self.probe_radius = float(probe_radius)
        self.records = []
        self.fits = []
        self.registration = None
        self.registration_error = None
        # Whether the last registration was a full multi-start.
        self._full = True
        self.desired = []
        self.gp_samples = []

    def __deepcopy__(self, memo):
        """A copy whose state is its own, sharing the probe records and their
        fits: those are taken in once and never changed (the lists are
        appended to, each the copy's own), and they are most of what a copy
        would otherwise duplicate (the estimator copies its loop on every
        probe: ``systems.estimator.EstimatorState``)."""
        for item in (*self.records, *self.fits):
            memo[id(item)] = item
        other = PalpationLoop.__new__(PalpationLoop)
        memo[id(self)] = other
        other.__dict__.update(copy.deepcopy(self.__dict__, memo))
        return other

    def replay(self, records):
        """Take in a session's records as if they had been probed: the loop of a
        resumed session.

        Each record is observed after the ``next_target`` that aimed it, as
        the session did (the strategy draws its random numbers there), so a
        loop built with the session's settings and seed ends in the state
        the session's had after these records, and proposes the target it
        would have proposed next.

        Args:
            records: The records, in probing order, with probe ids
                0, 1, ... continuing this loop's (a loop that has seen
                none: from 0).

        Returns:
            The target after the last record, (x, y), m (it is pending:
            ``observe`` its record next).

        Raises:
            ValueError: for probe ids out of order.
        """
        for record in records:
            if record.probe_id != len(self.records):
                raise ValueError(
                    f"probe {record.probe_id} comes where probe {len(self.records)} "
                    "was due: a session's records replay in probing order, each once"
                )
            self.next_target()
            self.observe(record)
        return self.next_target()

    def next_target(self, available=None):
        """The (x, y) to aim the next probe at, m (see the module docstring).

        Args:
            available: Optional boolean mask of the planner's candidates the
                strategy may choose (a replay: where recorded data is left).
        """
        if len(self.desired) > len(self.records):
            raise RuntimeError(
                "the last target's record has not been observed: call observe(record) "
                "before asking for the next target"
            )
        desired = self.planner.next_target(available=available, pose_gain=self._pose_gain())
        X_CR = None if self.registration is None else self.registration.transform
        aim, _, _ = aim_for_contact(desired, self.probe_radius, self.surface, X_CR, self.records)
        self.desired.append(desired)
        return aim

    def _pose_gain(self):
        """The pose information a probe would add, at the current registration
        (``ProposalContext.pose_gain``); None without one."""
        if self.surface is None or self.registration is None:
            return None
        surface, T, records = self.surface, self.registration.transform, list(self.records)
        cache = {}

        def gain(xy):
            # Made on the first call only: most strategies never ask.
            if "info" not in cache:
                touches = [
                    r.contact_point
                    for r in distinct([r for r in records if is_usable(r)])
                    if np.all(np.isfinite(r.contact_point))
                ]
                cache["info"] = (
                    pose_information(surface, T, np.asarray(touches)) if touches else None
                )
            if cache["info"] is None:
                return np.zeros(len(np.atleast_2d(xy)))
            return probe_information_gain(surface, cache["info"], xy)

        return gain

    def observe(self, record):
        """Take in the record of the probe aimed by the last ``next_target``.

        Returns:
            The record's ``StiffnessFit``, or None if it was not usable.
        """
        k = len(self.records)
        if k >= len(self.desired):
            raise RuntimeError("observe(record) comes after next_target(): no probe is pending")
        self.records.append(record)
        usable = is_usable(record)
        c = self.config
        self.planner.mark_tried(self.desired[k], c.tried_radius_m if usable else c.failed_radius_m)
        fit = None
        if usable:
            fit = fit_probe_stiffness(
                record.positions, record.forces, record.contact_point, record.normal
            )
            if fit.valid and fit.slope_N_per_m > 0:
                self.planner.observe(record.contact_point[:2], fit.slope_N_per_m)
                self._refit_hyperparameters()
        self.fits.append(fit)
        self.gp_samples.append(self.planner.gp.n_samples_)
        self._register()
        return fit

    def _refit_hyperparameters(self):
        c = self.config
        n = self.planner.gp.n_samples_
        if (
            c.gp_hyperparameters == "ml"
            and n >= c.gp_refit_from
            and (n - c.gp_refit_from) % c.gp_refit_every == 0
        ):
            self.planner.gp.optimize_hyperparameters(n_restarts=1, seed=n)

    def _register(self):
        if self.surface is None:
            return
        usable = distinct([r for r in self.records if is_usable(r)])
        n = len(usable)
        c = self.config
        if n < c.register_from:
            return
        previous = self.registration
        full = previous is None or (n - c.register_from) % c.reregister_every == 0
        seeds = self._full_seeds(usable) if full else [previous.transform]
        self.registration, self.registration_error = self._try_register(usable, seeds)
        self._full = full

    def _full_seeds(self, usable):
        # The multi-start: the default seeds about the paper's guess (the
        # identity) and, once there is an estimate, about it as well. With
        # the identity alone beside the estimate's seeds, a session whose
        # running pose had gone 24 mm off stayed there, where the seeds about
        # the identity found 0.98 mm at a lower cost (shared liver, the
        # paper's noise, seed 63).
        if self.registration is None:
            return None
        points = np.vstack([r.positions for r in usable])
        return [
            *default_initial_guesses(np.eye(4), points),
            *default_initial_guesses(self.registration.transform, points),
        ]

    def _try_register(self, usable, seeds, final=False):
        # The running registrations, one a probe, take the linearized bound
        # alone; the session's answer adds the bootstrap's (about 0.3-1.5 s).
        c = self.config
        limits = None if final else TrustLimits(bootstrap_draws=0)
        try:
            result = register(
                self.surface,
                usable,
                method=c.registration,
                initial_guesses=seeds,
                deformation=c.deformation,
                cad_error=c.cad_error(),
                limits=limits,
            )
            return result, None
        except RegistrationError as err:
            return self.registration, str(err)

    def final_registration(self):
        """The session's registration on all its records, from the full multi-start.

        Between full multi-starts the loop only tracks its estimate (one
        refinement from the last pose), and a tracked pose neither leaves a
        wrong basin nor knows the other minima its uncertainty counts. A
        session's answer is therefore a full multi-start on every usable
        record (``_full_seeds``: about the identity and the running
        estimate), even when the last registration was one: the answer's
        uncertainty adds the parametric bootstrap
        (``TrustLimits.bootstrap_draws``) that the running registrations
        leave out. The loop itself is left as it is.

        Returns:
            (RegistrationResult or None, its error message or None): the
            running ones when there is nothing to register.
        """
        usable = distinct([r for r in self.records if is_usable(r)])
        if self.surface is None or len(usable) < self.config.register_from:
            return self.registration, self.registration_error
        return self._try_register(usable, self._full_seeds(usable), final=True)

    def stiffness_map(self):
        """Posterior mean and std on the candidate grid, N/m."""
        return self.planner.stiffness_map()


def distinct(records):
    """The records less exact repeats of an earlier one (a deterministic
    simulation answers the same target twice with the same numbers; the CMU
    takes such a copy for a data error)."""
    kept, seen = [], set()
    for r in records:
        key = r.positions.tobytes() + r.forces.tobytes()
        if key not in seen:
            seen.add(key)
            kept.append(r)
    return kept
