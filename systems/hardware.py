"""The station's side of the hardware interface: the probe level, over LCM.

``LcmProbeClient`` takes the prober's place in the station (the same ports
as ``systems.quasistatic.QuasistaticProber``): at each update, once the
estimator has taken in the last record, it publishes the next target on
``PALPATION_PROBE_TARGET`` and waits, in wall time, for the robot's record
of that probe on ``PALPATION_PROBE_RECORD`` (``systems.lcm_messages``). The
robot's own controller carries out the paper's four steps, as the paper's
robot did. What goes wrong on the wire ends as a flagged record, never a
hang, and the robot is told to hold (``PALPATION_HOLD``) before the probe
is flagged: no record within the timeout is a ``timeout`` record; a record that
breaks the contract, a message that is no record, or a robot that reports
a fault is a ``sensor_fault`` one; each with the reason in its note.
Records of other probes (late answers, repeats) are left out.

The station waits inside the update (a probe takes one update period of
simulated time, as in the quasistatic fidelity); the simulated time is the
station's clock for the records' order, the robot's own clock stamps its
samples.
"""

import time

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import LeafSystem

from systems.estimation.probe_log import ProbeRecord
from systems.lcm_messages import (
    HOLD,
    PROBE_RECORD,
    PROBE_TARGET,
    ROBOT_STATUS,
    MessageError,
    hold_message,
    probe_record_t,
    record_from_message,
    robot_status_t,
    target_message,
)
from systems.quasistatic import DeclareProberOutputs


class _ClientState:
    """Probes done and the last record (a finished record is never changed)."""

    def __init__(self):
        self.done = 0
        self.record = None

    def __deepcopy__(self, memo):
        other = _ClientState()
        other.done, other.record = self.done, self.record
        return other


class LcmProbeClient(LeafSystem):
    """The probe level of the hardware interface (see the module docstring).

    A target is sent only to a robot whose last status is "enabled", and
    sent again every ``RESEND_S`` until its record comes.

    Args:
        lcm: A ``DrakeLcmInterface`` on the robot's bus.
        period: Simulated time per probe (the update period), s.
        timeout_s: Wall time to wait for a probe's record once its target
            is sent, s.
        connect_timeout_s: Wall time to wait for the robot to be heard
            from at all (a simulated robot builds its world first), s.
        probe_radius: The ball's radius, m, for the flagged records.
        poll_ms: How long each wait for a message blocks, ms.

    Ports (inputs):
        target (3): the next target's (x, y, -) in R.
        probes_observed (1): records the target's source has taken in; a
            probe starts only when it equals probes_done.

    Ports (outputs):
        probe_record (abstract): the last finished ProbeRecord (None before).
        probes_done (1): how many probes have finished.
    """

    # A target unanswered this long is sent again, s.
    RESEND_S = 0.5

    def __init__(
        self,
        lcm,
        period=0.05,
        timeout_s=30.0,
        probe_radius=np.nan,
        poll_ms=10,
        connect_timeout_s=300.0,
    ):
        super().__init__()
        if not timeout_s > 0:
            raise ValueError(f"timeout_s: {timeout_s} must be positive (s)")
        self._lcm = lcm
        self._timeout = float(timeout_s)
        self._radius = float(probe_radius)
        self._poll_ms = int(poll_ms)
        # The record messages the bus delivered, by probe id (made records when due).
        self._inbox = {}
        self._robot = None  # the last robot_status_t
        self._heard = False  # whether the robot has been heard from at all
        self._garbled = None  # why the last undecodable record message was
        self._connect_timeout = float(connect_timeout_s)
        lcm.Subscribe(PROBE_RECORD, self._on_record)
        lcm.Subscribe(ROBOT_STATUS, self._on_status)
        self._target = self.DeclareVectorInputPort("target", 3)
        self._observed = self.DeclareVectorInputPort("probes_observed", 1)
        self._state = self.DeclareAbstractState(Value(_ClientState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, period, self.Update)
        DeclareProberOutputs(self, self._state)

    def _on_record(self, data):
        try:
            msg = probe_record_t.decode(data)
        except Exception as err:  # lcm-gen's decode raises ValueError or struct.error
            # Not a probe_record_t: it answers the probe being waited for.
            self._garbled = f"a message on {PROBE_RECORD} is not a probe_record_t ({err})"
            return
        self._inbox[int(msg.probe_id)] = msg

    def _on_status(self, data):
        try:
            self._robot = robot_status_t.decode(data)
            self._heard = True
        except Exception:  # a garbled status is no status: the timeout still holds
            pass

    def SetResumeState(self, context, records, noise_state=None):
        """Set the client's state to after ``records`` (a resumed session)."""
        s = _ClientState()
        s.done = len(records)
        s.record = records[-1] if records else None
        context.get_mutable_abstract_state(self._state).set_value(s)

    def Update(self, context, state):
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        if int(self._observed.Eval(context)[0]) < s.done:
            return  # the last record is not taken in yet: its target may change
        target = np.asarray(self._target.Eval(context), dtype=float)
        s.record = self.probe(target, s.done, context.get_time())
        s.done += 1

    def probe(self, target, probe_id, t=0.0):
        """Ask the robot for one probe and wait for its record (or flag why not).

        The target goes out once the robot's last status says "enabled",
        and again every ``RESEND_S`` until the record comes: a robot answers
        a repeated target with the same record, so a lost datagram costs a
        resend, not the probe.
        """
        self._inbox.clear()  # late answers to earlier probes are not this one's
        self._garbled = None
        data = target_message(probe_id, target, t).encode()
        # Until the robot is first heard from, it may still be starting.
        wait = self._timeout if self._heard else max(self._timeout, self._connect_timeout)
        deadline = time.monotonic() + wait
        sent = -np.inf
        while True:
            now = time.monotonic()
            ready = self._robot is not None and self._robot.state == "enabled"
            if ready and now - sent >= self.RESEND_S:
                if sent == -np.inf:
                    # The probe's own time runs from its target's first sending.
                    deadline = now + self._timeout
                self._lcm.Publish(PROBE_TARGET, data)
                sent = now
            self._lcm.HandleSubscriptions(self._poll_ms)
            msg = self._inbox.pop(probe_id, None)
            if msg is not None:
                try:
                    return record_from_message(msg)
                except MessageError as err:
                    return self._flagged(probe_id, target, "sensor_fault", str(err))
            if self._garbled is not None:
                return self._flagged(probe_id, target, "sensor_fault", self._garbled)
            if self._robot is not None and self._robot.state == "fault":
                reason = self._robot.fault or "no reason given"
                self._robot = None
                return self._flagged(
                    probe_id, target, "sensor_fault", f"the robot reports a fault: {reason}"
                )
            if time.monotonic() > deadline:
                if sent > -np.inf:
                    why = f"no record of probe {probe_id} on {PROBE_RECORD} within "
                    why += f"{self._timeout:g} s"
                else:
                    why = f"no robot enabled on {ROBOT_STATUS} within {wait:g} s "
                    why += f"(probe {probe_id} not sent)"
                return self._flagged(probe_id, target, "timeout", why)

    def _flagged(self, probe_id, target, status, note):
        # The robot is told to stop and hold before the probe is given up.
        self._lcm.Publish(HOLD, hold_message(note, time.monotonic()).encode())
        nan = np.full(3, np.nan)
        return ProbeRecord(
            probe_id=probe_id,
            status=status,
            target=target,
            contact_point=nan,
            normal=nan,
            probe_radius=self._radius,
            note=note,
        )
