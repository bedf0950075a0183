"""The palpation estimator: the palpation loop hosted in a Drake system.

On each new ``ProbeRecord`` (an event: the count of finished probes grew, seen
by a periodic update, not a per-step recomputation) it hands the record to
its ``PalpationLoop`` (``systems.estimation.loop``: stiffness fit, GP, CMU
schedule, tried points) and publishes the loop's next target. Everything it
knows lives in its abstract state; ``probes_observed`` tells the prober that
the last record was taken in (the prober waits for it before the next probe).

Frames: W the world (= the robot frame R); C the organ's CAD frame; the
registration estimates X_CR.
"""

import copy
import time

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.estimation.loop import PalpationLoop


class EstimatorState:
    """The estimator's knowledge (its ``PalpationLoop``), copied on write.

    Drake copies the abstract state for every unrestricted update, about 100
    times a second here, while it changes once a probe. A copy shares the
    data (``_shared``) until the first change, which makes a private deep
    copy: so a cloned context never sees another's updates, and an update
    without a new probe costs nothing.
    """

    def __init__(self, loop, target):
        self._data = {
            "loop": loop,
            "target": target,
            # Wall time of each probe's update (fit, GP, CMU, next target), s.
            "latency_s": [],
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
        config: ``EstimatorConfig`` (strategy, GP, CMU schedule, depth
            model; default: the paper's).
        seed: Seed of the strategy's random choices.
        n_initial: Initial-design probes (the ROI's vertices, then interior).
        period: How often it looks for a new record, s.
        probe_radius: The ball's radius, m: targets are aimed so the ball
            touches where the planner chose (0: aim at the chosen point).

    Ports (inputs):
        probe_record (abstract ProbeRecord), probes_done (1).

    Ports (outputs):
        target (3): the next probe target (x, y, 0) in the robot frame: where
            to aim the ball.
        X_CR (16): the registration estimate, row-major 4x4 (identity before).
        probes_observed (1): probes the estimator has taken in.
        estimate (abstract dict): the loop's planner, records, fits,
            registration (and its last error), desired points, GP sample
            counts, and the per-probe latency.
    """

    def __init__(
        self,
        roi,
        surface=None,
        config=None,
        seed=0,
        n_initial=19,
        period=0.01,
        probe_radius=0.0,
    ):
        super().__init__()
        self._loop_args = dict(
            roi=roi,
            surface=surface,
            config=config,
            seed=seed,
            n_initial=n_initial,
            probe_radius=probe_radius,
        )
        loop = PalpationLoop(**self._loop_args)
        first = loop.next_target()
        self._record = self.DeclareAbstractInputPort("probe_record", Value(object()))
        self._done = self.DeclareVectorInputPort("probes_done", 1)
        self._state = self.DeclareAbstractState(Value(EstimatorState(loop, np.r_[first, 0.0])))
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

    def SetRecords(self, context, records):
        """Set the estimator's state in ``context`` to what it knew after
        ``records`` (a resumed session's log): its loop, built anew with
        this estimator's settings and seed, replays them
        (``PalpationLoop.replay``), so the next target is the one the
        session would have chosen.

        Returns:
            The wall time of the replay, s.
        """
        t0 = time.perf_counter()
        loop = PalpationLoop(**self._loop_args)
        target = loop.replay(records)
        state = EstimatorState(loop, np.r_[target, 0.0])
        state.write()["seen"] = len(records)
        context.get_mutable_abstract_state(self._state).set_value(state)
        return time.perf_counter() - t0

    def CalcTarget(self, context, output):
        output.SetFromVector(self._read(context)["target"])

    def CalcTransform(self, context, output):
        reg = self._read(context)["loop"].registration
        output.SetFromVector((np.eye(4) if reg is None else reg.transform).ravel())

    def CalcObserved(self, context, output):
        output.SetFromVector([self._read(context)["seen"]])

    def CalcEstimate(self, context, output):
        data = self._read(context)
        loop = data["loop"]
        output.set_value(
            {
                "loop": loop,
                "planner": loop.planner,
                "records": list(loop.records),
                "fits": list(loop.fits),
                "registration": loop.registration,
                "registration_error": loop.registration_error,
                "desired": list(loop.desired),
                "gp_samples": list(loop.gp_samples),
                "latency_s": list(data["latency_s"]),
                "seen": data["seen"],
            }
        )

    def Update(self, context, state):
        holder = state.get_mutable_abstract_state(self._state).get_mutable_value()
        done = int(self._done.Eval(context)[0])
        seen = holder.read()["seen"]
        if done <= seen:
            return  # nothing new: the shared data stays shared
        if done > seen + 1:
            raise RuntimeError(
                f"{done - seen} probes finished between two estimator updates and only "
                "the last record is on the port: the prober must wait for probes_observed"
            )
        t0 = time.perf_counter()
        data = holder.write()
        loop = data["loop"]
        loop.observe(self._record.Eval(context))
        data["seen"] = done
        data["target"] = np.r_[loop.next_target(), 0.0]
        data["latency_s"].append(time.perf_counter() - t0)
