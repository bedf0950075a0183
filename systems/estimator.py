"""The palpation estimator: the estimation core hosted in a Drake system.

On each new ``ProbeRecord`` (an event: the count of finished probes grew, seen
by a periodic update, not a per-step recomputation) it fits the probe's
stiffness, adds it to the GP, updates the CMU registration, and picks the
next target: the initial design first, then the strategy (Ayvali et al.,
Fig. 4). The planner chooses the next *contact* point; the target handed to
the prober is where to aim the ball so that it touches there
(``systems.estimation.aiming``). Everything it knows lives in its abstract
state.

Frames: W the world (= the robot frame R); C the organ's CAD frame; the
registration estimates X_CR.
"""

import copy
import time

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.estimation.aiming import aim_for_contact
from systems.estimation.planner import ProbePlanner
from systems.estimation.probe_log import USABLE_STATUSES
from systems.estimation.registration import (
    RegistrationError,
    cmu_register,
    default_initial_guesses,
)
from systems.estimation.stiffness import fit_probe_stiffness


class EstimatorState:
    """The estimator's knowledge, copied on write.

    Drake copies the abstract state for every unrestricted update, about 100
    times a second here, while it changes once a probe. A copy shares the
    data (``_shared``) until the first change, which makes a private deep
    copy: so a cloned context never sees another's updates, and an update
    without a new probe costs nothing.
    """

    def __init__(self, planner, target=None, desired=None):
        self._data = {
            "planner": planner,
            "records": [],
            "registration": None,
            # The last registration attempt's error, if it failed.
            "registration_error": None,
            "target": target,
            # The contact points the planner chose, one per target.
            "desired": [] if desired is None else [desired],
            # Wall time of each probe's update (fit, GP, CMU, next target), s.
            "latency_s": [],
            # The GP's sample count after each probe (a failed probe adds
            # none): the map after probe k is the GP on the first
            # gp_samples[k - 1] samples.
            "gp_samples": [],
            "seen": 0,
        }
        self._shared = False

    def __deepcopy__(self, memo):
        other = EstimatorState.__new__(EstimatorState)
        other._data = self._data
        other._shared = True
        self._shared = True
        return other

    def read(self):
        return self._data

    def write(self):
        """The data, made private first if shared with a copy."""
        if self._shared:
            self._data = copy.deepcopy(self._data)
            self._shared = False
        return self._data


class PalpationEstimator(LeafSystem):
    """Stiffness map, registration and the next probe target, updated per probe.

    Args:
        roi: ``RegionOfInterest`` in the robot frame.
        surface: ``SurfaceModel`` of the CAD organ in its frame C, or None
            to skip the registration.
        strategy: A strategy name or ``ProbingStrategy``.
        seed: Seed of the strategy's random choices.
        n_initial: Initial-design probes (the ROI's vertices, then interior).
        grid_n: Candidate grid points per side of the ROI's box.
        period: How often it looks for a new record, s.
        register_from: Usable probes before the first registration (the full
            multi-start CMU runs then, and again every ``reregister_every``;
            between, one refinement from the last estimate).
        probe_radius: The ball's radius, m: targets are aimed so the ball
            touches where the planner chose (0: aim at the chosen point).
        deformation: The CMU's depth model, "affine" or the paper's
            "linear" (see ``cmu_register``).
        tried_radius, failed_radius: After a probe, the strategy no longer
            proposes points within these of where it was aimed to touch
            (usable probe, failed probe), m (``ProbePlanner.mark_tried``).

    Ports (inputs):
        probe_record (abstract ProbeRecord), probes_done (1).

    Ports (outputs):
        target (3): the next probe target (x, y, 0) in the robot frame: where
            to aim the ball.
        X_CR (16): the registration estimate, row-major 4x4 (identity before).
        probes_observed (1): probes the estimator has taken in.
        estimate (abstract dict): planner, records and registration.
    """

    def __init__(
        self,
        roi,
        surface=None,
        strategy="ei",
        seed=0,
        n_initial=19,
        grid_n=60,
        period=0.01,
        register_from=10,
        reregister_every=20,
        probe_radius=0.0,
        deformation="affine",
        tried_radius=1e-3,
        failed_radius=3e-3,
    ):
        super().__init__()
        self._deformation = deformation
        self._tried_radius = tried_radius
        self._failed_radius = failed_radius
        self._surface = surface
        self._r = probe_radius
        self._register_from = register_from
        self._reregister_every = reregister_every
        n_interior = max(0, n_initial - len(roi.vertices))
        planner = ProbePlanner(
            roi, strategy=strategy, grid_n=grid_n, seed=seed, n_interior=n_interior
        )
        first = planner.next_target()
        self._record = self.DeclareAbstractInputPort("probe_record", Value(object()))
        self._done = self.DeclareVectorInputPort("probes_done", 1)
        self._state = self.DeclareAbstractState(
            Value(EstimatorState(planner, target=np.r_[first, 0.0], desired=first))
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.Update)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "target", BasicVector(3), self.CalcTarget, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "X_CR", BasicVector(16), self.CalcTransform, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "probes_observed", BasicVector(1), self.CalcObserved, prerequisites_of_calc=ticket
        )
        self.DeclareAbstractOutputPort(
            "estimate", lambda: Value(dict()), self.CalcEstimate, prerequisites_of_calc=ticket
        )

    def _read(self, context):
        return context.get_abstract_state(self._state).get_value().read()

    def CalcTarget(self, context, output):
        output.SetFromVector(self._read(context)["target"])

    def CalcTransform(self, context, output):
        reg = self._read(context)["registration"]
        output.SetFromVector((np.eye(4) if reg is None else reg.transform).ravel())

    def CalcObserved(self, context, output):
        output.SetFromVector([self._read(context)["seen"]])

    def CalcEstimate(self, context, output):
        output.set_value(dict(self._read(context)))

    def Update(self, context, state):
        holder = state.get_mutable_abstract_state(self._state).get_mutable_value()
        done = int(self._done.Eval(context)[0])
        if done <= holder.read()["seen"]:
            return  # nothing new: the shared data stays shared
        if done > holder.read()["seen"] + 1:
            raise RuntimeError(
                f"{done - holder.read()['seen']} probes finished between two estimator "
                "updates and only the last record is on the port: lower the estimator's period"
            )
        t0 = time.perf_counter()
        data = holder.write()
        record = self._record.Eval(context)
        data["records"].append(record)
        data["seen"] = done
        planner = data["planner"]
        # The point this probe was aimed to touch is not proposed again: nor,
        # after a failed probe, its neighbourhood.
        usable = record.status in USABLE_STATUSES and record.n_samples > 0
        planner.mark_tried(
            data["desired"][done - 1], self._tried_radius if usable else self._failed_radius
        )
        if record.status in USABLE_STATUSES:
            fit = fit_probe_stiffness(
                record.positions, record.forces, record.contact_point, record.normal
            )
            if fit.valid and fit.slope_N_per_m > 0:
                planner.observe(record.contact_point[:2], fit.slope_N_per_m)
        data["gp_samples"].append(planner.gp.n_samples_)
        self._register(data)
        desired = planner.next_target()
        reg = data["registration"]
        aim, _, _ = aim_for_contact(
            desired,
            self._r,
            self._surface,
            None if reg is None else reg.transform,
            data["records"],
        )
        data["desired"].append(desired)
        data["target"] = np.r_[aim, 0.0]
        data["latency_s"].append(time.perf_counter() - t0)

    def _register(self, data):
        """The CMU on the usable probes so far; a failure keeps the last
        estimate and its message is kept in ``registration_error``."""
        if self._surface is None:
            return
        usable = _distinct(
            [r for r in data["records"] if r.status in USABLE_STATUSES and r.n_samples]
        )
        n = len(usable)
        if n < self._register_from:
            return
        previous = data["registration"]
        full = previous is None or (n - self._register_from) % self._reregister_every == 0
        try:
            if full:
                # The multi-start: the paper's guess (the identity) and, once
                # there is an estimate, the default seeds around it instead
                # (nearer the answer: fewer iterations for each).
                seeds = None
                if previous is not None:
                    points = np.vstack([r.positions for r in usable])
                    seeds = [np.eye(4), *default_initial_guesses(previous.transform, points)]
                data["registration"] = cmu_register(
                    self._surface, usable, initial_guesses=seeds, deformation=self._deformation
                )
            else:
                data["registration"] = cmu_register(
                    self._surface,
                    usable,
                    initial_guesses=[previous.transform],
                    deformation=self._deformation,
                )
            data["registration_error"] = None
        except RegistrationError as err:
            data["registration_error"] = str(err)


def _distinct(records):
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
