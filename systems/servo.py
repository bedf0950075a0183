"""The servo level of the hardware interface: the station's force loop over LCM.

At this level the station runs the paper's procedure itself, as in the
dynamic fidelity: the ``ProbeSequencer`` and the ``HybridForceController``
close the force loop through the wire. ``LcmServoInterface`` takes the
plant's and the sensors' place: at each control period it publishes the
controller's Cartesian setpoint on ``PALPATION_SERVO_CP`` and outputs the
robot's latest measured pose (``PALPATION_MEASURED_CP``) and wrench
(``PALPATION_MEASURED_CF``) as the sensors' ``position`` and ``wrench``, in
their frames and sign (``systems.lcm_messages``). The simulated robot of
``palpate robot-sim --level servo`` is its other end (``ServoRobotBridge``).

A robot moves in wall time, so the station's simulation is held to it
(``RealtimePacer``): each update waits for its wall time, handling the bus
meanwhile, and an update that comes late (the estimator's work between
probes) re-bases the clock instead of rushing to catch up.

Faults on the wire end as flagged records, never a hang: a measured stream
silent for longer than ``stale_s``, a message older than its predecessor,
a message that breaks the contract, or a robot that reports a fault makes
the interface tell the robot to hold (``PALPATION_HOLD``; it then sends no
setpoint until the link is sound again), output NaN readings and say why on
``link_fault``; the sequencer ends the probe as ``sensor_fault`` with that
reason. A wrench above the limit is held on at once and passed on as read
(the sequencer flags the probe ``force_limit``). A link that stays faulted
longer than ``timeout_s`` is lost: ``lost()`` says why and the station's
run ends with the records so far logged.

Stamps: servo_cp carries the station's simulated time; the robot stamps
its measurements with its own time and echoes the last setpoint's utime
(``setpoint_utime``), which gives the round-trip latency measured here.
"""

import collections
import time

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.estimation.constants import SERVO_CLOCKS
from systems.lcm_messages import (
    HOLD,
    MEASURED_CF,
    MEASURED_CP,
    ROBOT_STATUS,
    SERVO_CP,
    MessageError,
    RobotLinkError,
    cartesian_pose_t,
    hold_message,
    pose_message,
    position_from_message,
    robot_status_t,
    wrench_from_message,
    wrench_t,
)

# In lockstep, a command unanswered this long is sent again, s.
RESEND_S = 0.1


class RealtimePacer:
    """Holds a periodic loop to the wall clock, handling an LCM bus while it waits.

    ``pace(t)`` returns when the wall clock has reached simulated time ``t``
    (counted from the first call). A call that finds itself more than
    ``max_lag_s`` late re-bases the clock (an overrun): the loop goes on at
    the real rate rather than rushing through the time it lost.

    Attributes:
        lags: The wall time each call returned after its due time, s.
        overruns: How many calls re-based the clock.
    """

    def __init__(self, lcm, max_lag_s=0.02, keep=200_000):
        self._lcm = lcm
        self._max_lag = float(max_lag_s)
        self._offset = None
        self.lags = collections.deque(maxlen=keep)
        self.overruns = 0

    def pace(self, t):
        if self._offset is None:
            self._offset = time.monotonic() - t
        due = self._offset + t
        while (remaining := due - time.monotonic()) > 0:
            if remaining >= 1e-3:
                self._lcm.HandleSubscriptions(int(remaining * 1e3))  # a message wakes it
            else:
                time.sleep(remaining)
        while self._lcm.HandleSubscriptions(0) > 0:
            pass
        lag = time.monotonic() - due
        self.lags.append(lag)
        if lag > self._max_lag:
            self._offset += lag
            self.overruns += 1


class _LinkState:
    """The interface's state: the latest readings, the fault and its timing."""

    def __init__(self):
        self.position = np.full(3, np.nan)
        self.wrench = np.full(6, np.nan)
        self.wall_cp = -np.inf  # wall time at which the latest measurement came
        self.wall_cf = -np.inf
        self.utime_cp = -1  # the robot's stamp of the latest measurement
        self.utime_cf = -1
        self.echo_cp = -1  # the setpoint utime the latest measurement echoes
        self.echo_cf = -1
        self.last_utime = -1  # the last command sent
        self.unanswered_since = -np.inf  # the wall time the oldest unanswered command went out
        self.fault = ""  # why the link is unsound now ("" when sound)
        self.latched = ("", -np.inf)  # a one-off fault and until when it is told
        self.pending = ""  # a one-off fault found while waiting, for the next update
        self.t_fault = np.nan  # since when the link has been faulted
        self.over_limit = False
        self.quiet_until = -np.inf  # no setpoint goes out before (after a hold)
        self.resume = True  # the next setpoint starts from the measured position
        self.sent = np.full(3, np.nan)  # the last setpoint sent

    def __deepcopy__(self, memo):
        other = _LinkState()
        other.__dict__.update(self.__dict__)
        other.position, other.wrench = self.position.copy(), self.wrench.copy()
        other.sent = self.sent.copy()
        return other


class LcmServoInterface(LeafSystem):
    """The robot's side of the station at the servo level (see the module docstring).

    Args:
        lcm: A ``DrakeLcmInterface`` on the robot's bus.
        period: The control period, s (the controller's).
        stale_s: A measured stream silent this long (wall time) is a fault,
            s; in lockstep, a command unanswered this long.
        force_limit_N: A measured force above this is held on at once, N.
        timeout_s: A link faulted this long is lost (``lost``), s.
        connect_timeout_s: Wall time ``WaitForRobot`` waits, s.
        clock: "wall": the simulation is held to the wall clock and the
            robot streams its measurements at its own rate (a real robot);
            "lockstep": each update sends one command (a setpoint, or a
            hold while faulted) and waits for the measurements that echo
            it: the robot steps once per command (a simulated robot slower
            than real time, ``palpate robot-sim --level servo``, or an
            in-process one in tests).
        latch_s: How long a one-off fault (a message out of order or
            outside the contract) is told on ``link_fault``, and how long
            no setpoint goes out after a hold on a wrench above the
            limit, s (covers the sequencer's and controller's steps).
        max_speed: The rate limit of the setpoints sent, m/s; after a hold
            they start from the measured position.

    Ports (inputs):
        desired_state (6): the controller's setpoint p_WB, m, and its
            velocity (not sent: the robot servoes to the pose).

    Ports (outputs):
        position (3): the measured ball centre p_WB, m (NaN while faulted).
        wrench (6): the tissue's wrench on the tool (torque, force), N m
            and N, world axes (NaN while faulted).
        link_fault (abstract str): why the link is unsound ("" when sound).
    """

    def __init__(
        self,
        lcm,
        period=2e-3,
        stale_s=0.05,
        force_limit_N=np.inf,
        timeout_s=30.0,
        connect_timeout_s=300.0,
        clock="wall",
        latch_s=0.02,
        max_speed=0.05,
    ):
        super().__init__()
        for name, value in (("period", period), ("stale_s", stale_s), ("timeout_s", timeout_s)):
            if not value > 0:
                raise ValueError(f"{name}: {value} must be positive (s)")
        if clock not in SERVO_CLOCKS:
            raise ValueError(f"clock: {clock!r} is not one of {', '.join(SERVO_CLOCKS)}")
        self._lcm = lcm
        self._period = float(period)
        self._stale = float(stale_s)
        self._limit = float(force_limit_N)
        self._timeout = float(timeout_s)
        self._connect_timeout = float(connect_timeout_s)
        self._latch = float(latch_s)
        self._max_speed = float(max_speed)
        self.clock = clock
        self.pacer = RealtimePacer(lcm) if clock == "wall" else None
        # What the bus delivered since the last update.
        self._inbox = []
        self._robot = None  # the last robot_status_t
        # Wall time each command went out, by its utime (the latency's start).
        self._sent = collections.OrderedDict()
        self.latencies = collections.deque(maxlen=200_000)  # round trips, s
        self.faults = []  # (simulated time, reason) of each fault told
        self.holds = []  # (simulated time, reason) of each hold told
        self.updates = 0
        self.update_walls = collections.deque(maxlen=200_000)  # each update's wall time
        lcm.Subscribe(MEASURED_CP, lambda data: self._inbox.append((MEASURED_CP, data)))
        lcm.Subscribe(MEASURED_CF, lambda data: self._inbox.append((MEASURED_CF, data)))
        lcm.Subscribe(ROBOT_STATUS, self._on_status)
        self._desired = self.DeclareVectorInputPort("desired_state", 6)
        self._state = self.DeclareAbstractState(Value(_LinkState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.Update)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "position", BasicVector(3), self._reading("position"), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "wrench", BasicVector(6), self._reading("wrench"), prerequisites_of_calc=ticket
        )
        self.DeclareAbstractOutputPort(
            "link_fault",
            lambda: Value(""),
            lambda context, out: out.set_value(self._link(context).fault),
            prerequisites_of_calc=ticket,
        )

    def _link(self, context):
        return context.get_abstract_state(self._state).get_value()

    def _reading(self, key):
        def calc(context, output):
            s = self._link(context)
            value = getattr(s, key)
            output.SetFromVector(np.full(value.shape, np.nan) if s.fault else value)

        return calc

    def _on_status(self, data):
        try:
            self._robot = robot_status_t.decode(data)
        except Exception:
            self._inbox.append((ROBOT_STATUS, None))  # told as a message outside the contract

    def WaitForRobot(self, context):
        """Wait (wall time) for the robot's first pose and wrench and an
        "enabled" status, and set the interface's state in ``context`` to
        them. Returns the measured position (the controller starts there).

        Raises:
            RobotLinkError: when none come within ``connect_timeout_s``.
        """
        deadline = time.monotonic() + self._connect_timeout
        s = self._link(context)
        while time.monotonic() < deadline:
            self._lcm.HandleSubscriptions(10)
            self._take_in(s)
            enabled = self._robot is not None and self._robot.state == "enabled"
            if enabled and s.utime_cp >= 0 and s.utime_cf >= 0 and not s.fault:
                return s.position.copy()
        heard = "an enabled status" if self._robot is None else f"status {self._robot.state!r}"
        raise RobotLinkError(
            f"no robot on the bus within {self._connect_timeout:g} s (waiting for "
            f"{MEASURED_CP}, {MEASURED_CF} and {heard}): start the robot's bridge or "
            "palpate robot-sim SCENARIO --level servo on the same --lcm-url"
        )

    def _take_in(self, s):
        """Apply the messages the bus delivered; returns a one-off fault or ""."""
        fault = ""
        now = time.monotonic()
        for channel, data in self._inbox:
            try:
                if channel == ROBOT_STATUS:
                    raise MessageError(f"a message on {ROBOT_STATUS} is not a robot_status_t")
                kind = cartesian_pose_t if channel == MEASURED_CP else wrench_t
                try:
                    msg = kind.decode(data)
                except Exception as err:
                    raise MessageError(
                        f"a message on {channel} is not a {kind.__name__} ({err})"
                    ) from None
                last = s.utime_cp if channel == MEASURED_CP else s.utime_cf
                if msg.utime < last:
                    raise MessageError(
                        f"{channel} out of order: utime {msg.utime} us after {last} us"
                    )
                if msg.utime == last:
                    continue  # a repeat
                if channel == MEASURED_CP:
                    s.position = position_from_message(msg)
                    s.utime_cp, s.wall_cp, s.echo_cp = msg.utime, now, msg.setpoint_utime
                    sent = self._sent.pop(msg.setpoint_utime, None)
                    if sent is not None:
                        self.latencies.append(now - sent)
                else:
                    s.wrench = wrench_from_message(msg)
                    s.utime_cf, s.wall_cf, s.echo_cf = msg.utime, now, msg.setpoint_utime
            except MessageError as err:
                fault = fault or str(err)
        self._inbox.clear()
        return fault

    def Update(self, context, state):
        t = context.get_time()
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        if self.pacer is not None:
            self.pacer.pace(t)
        else:
            self._lcm.HandleSubscriptions(0)
        self.updates += 1
        self.update_walls.append(time.monotonic())
        taken = self._take_in(s)
        one_off, s.pending = s.pending or taken, ""
        if one_off:
            s.latched = (one_off, t + self._latch)
        fault = s.latched[0] if t <= s.latched[1] else ""
        robot = self._robot
        if not fault and robot is not None and robot.state == "fault":
            fault = f"the robot reports a fault: {robot.fault or 'no reason given'}"
        fault = fault or self._stale_fault(s)
        force = np.linalg.norm(s.wrench[3:])
        over = bool(force > self._limit)  # NaN is not over
        onset = over and not s.over_limit
        s.over_limit = over
        if onset:
            # Stopped at once; the reading goes on to the sequencer, which
            # flags the probe, and its retreat goes out once the hold is over.
            self._hold(s, t, f"|f| = {force:.2f} N passed the {self._limit:g} N limit")
            s.quiet_until = t + self._latch
        if fault and not s.fault:
            self.faults.append((t, fault))
            s.t_fault = t
            if not onset:  # one command an update
                self._hold(s, t, fault)
        elif onset:
            pass
        elif fault or t < s.quiet_until:
            if self.clock == "lockstep":
                # Time goes on, held; a robot that has gone silent is not
                # waited for at every step.
                self._hold(s, t, fault or "holding", told=False, wait_s=self._period)
        else:
            s.t_fault = np.nan
            if s.resume:
                # After a hold the setpoints start again from where the
                # robot is (the controller's command ran on meanwhile).
                s.sent = s.position.copy()
                s.resume = False
            self._send(context, s, t)
        s.fault = fault
        if fault or t < s.quiet_until:
            s.resume = True

    def _stale_fault(self, s):
        """Why a measured stream is stale, or "". On the wall clock: silent
        for ``stale_s``. In lockstep: the last command unanswered for
        ``stale_s`` (the station's own work between updates, such as the
        estimator's after a probe, is not the robot's silence)."""
        now = time.monotonic()
        limit = f"(the limit is {1e3 * self._stale:g} ms)"
        for channel, wall, echo in (
            (MEASURED_CP, s.wall_cp, s.echo_cp),
            (MEASURED_CF, s.wall_cf, s.echo_cf),
        ):
            if self.clock == "lockstep":
                if echo < s.last_utime and now - s.unanswered_since > self._stale:
                    waited = 1e3 * (now - s.unanswered_since)
                    return (
                        f"no {channel} answering the commands of the last {waited:.0f} ms {limit}"
                    )
            elif now - wall > self._stale:
                silent = "yet" if wall == -np.inf else f"for {1e3 * (now - wall):.0f} ms"
                return f"no {channel} {silent} {limit}"
        return ""

    def _hold(self, s, t, reason, told=True, wait_s=None):
        msg = hold_message(reason, t)
        self._last_command = (HOLD, msg.encode())
        self._lcm.Publish(*self._last_command)
        if told:
            self.holds.append((t, reason))
        self._await(s, msg.utime, wait_s)

    def _send(self, context, s, t):
        desired = self._desired.Eval(context)[:3]
        # The rate limit of a move, on what goes out (the controller's own
        # limit binds first in a sound loop).
        step = desired - s.sent if np.all(np.isfinite(s.sent)) else np.zeros(3)
        norm, most = np.linalg.norm(step), self._max_speed * self._period
        s.sent = desired if norm <= most or not np.isfinite(norm) else s.sent + step * most / norm
        msg = pose_message(s.sent, t)
        self._last_command = (SERVO_CP, msg.encode())
        self._lcm.Publish(*self._last_command)
        self._await(s, msg.utime)

    def _await(self, s, utime, wait_s=None):
        """Note when a command went out; in lockstep, wait (up to ``wait_s``,
        default ``stale_s``, wall time) for the measurements that echo it."""
        now = time.monotonic()
        if min(s.echo_cp, s.echo_cf) >= s.last_utime:
            s.unanswered_since = now  # the oldest command still unanswered went out now
        self._sent[utime] = now
        s.last_utime = utime
        while len(self._sent) > 1000:  # commands the robot never echoed
            self._sent.popitem(last=False)
        if self.clock != "lockstep":
            return
        deadline = time.monotonic() + (self._stale if wait_s is None else wait_s)
        resend = time.monotonic() + RESEND_S
        while not (s.echo_cp >= utime and s.echo_cf >= utime):
            now = time.monotonic()
            remaining = deadline - now
            if remaining <= 0:
                return  # the next update finds the streams stale
            if now > resend:
                # A lost datagram would stop the lockstep: say it again (the
                # robot takes a repeat of what it has taken as nothing).
                self._lcm.Publish(*self._last_command)
                resend = now + RESEND_S
            self._lcm.HandleSubscriptions(max(1, min(10, int(remaining * 1e3))))
            one_off = self._take_in(s)
            if one_off:
                s.pending = one_off  # told at the next update
                return

    def lost(self, context):
        """Why the link is lost (faulted for longer than ``timeout_s``), or ""."""
        s = self._link(context)
        if s.fault and context.get_time() - s.t_fault > self._timeout:
            return f"the robot link has been down for {self._timeout:g} s: {s.fault}"
        return ""

    def stats(self):
        """The link's figures so far (JSON-ready): updates and the loop rate
        they achieved in wall time, the update interval's jitter, lags
        behind the wall clock and overruns (wall clock only), the command
        round trips' latencies (ms) and the faults told."""

        def ms(values):
            v = 1e3 * np.asarray(values, dtype=float)
            if v.size == 0:
                return None
            q = np.percentile(v, [50, 95, 99])
            return {
                "median": float(q[0]),
                "p95": float(q[1]),
                "p99": float(q[2]),
                "max": float(v.max()),
            }

        walls = np.asarray(self.update_walls, dtype=float)
        intervals = np.diff(walls)
        return {
            "clock": self.clock,
            "period_ms": 1e3 * self._period,
            "updates": self.updates,
            "rate_hz": float(len(intervals) / (walls[-1] - walls[0])) if len(walls) > 1 else None,
            "interval_ms": ms(intervals),
            "interval_jitter_ms": float(1e3 * np.std(intervals)) if len(intervals) else None,
            "lag_ms": None if self.pacer is None else ms(self.pacer.lags),
            "overruns": None if self.pacer is None else self.pacer.overruns,
            "latency_ms": ms(self.latencies),
            "round_trips": len(self.latencies),
            "faults": len(self.faults),
            "holds": len(self.holds),
        }


__all__ = ["SERVO_CLOCKS", "LcmServoInterface", "RealtimePacer", "RobotLinkError"]
