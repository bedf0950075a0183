"""The probe sequencer: the paper's probing procedure as a discrete state machine.

Ayvali et al., Sec. IV: "For a particular reference probing location, the
following procedures were repeated automatically": (1) reach a 0.5 N contact
under hybrid force/motion control; (2) estimate the surface normal from the
direction of the contact force; (3) retreat and re-approach along the normal
to find the zero-force contact; (4) probe along the normal in 10 steps of
0.3 mm, recording position and force. The state machine lives in the
system's abstract state and advances only in its periodic update; each phase
below is named for the step it carries out.

Faults never hang the simulation and never vanish: each ends the probe with
a record whose status says what happened (``no_contact``, ``force_limit``,
``sensor_fault``, ``timeout``), after a safe retreat, and the sequencer
moves on to the next target. The rules (thresholds, faults, the record) are
``systems.procedure``'s, which the quasistatic prober applies too.

A probe starts only once the estimator has taken in the previous probe's
record (``probes_observed`` has caught up with ``probes_done``): the target
it reads is then the one chosen from everything measured so far.

Frames: W the world (= the robot frame R). The ball centre is B; measured
positions are p_WB, forces are the tissue's force on the probe in W axes.
"""

import copy

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.control import HYBRID_MODE, POSITION_MODE
from systems.estimation.touch import touch_onset
from systems.procedure import (
    NO_TOUCH_NOTE,
    ProbingConfig,
    no_tissue_note,
    normal_from_force,
    probe_record,
    sensor_fault,
    step_point,
    timed_out,
    touch_extra,
    touch_position,
    touch_threshold,
)

_UP = np.array([0.0, 0.0, 1.0])

# The state machine's phases, in probing order; the ``phase`` output is the
# index of the current one.
PHASES = (
    "start",
    "move_above",
    "descend",
    "press",
    "hold",
    "retreat",
    "reapproach",
    "steps",
    "retract",
)


class SequencerState(dict):
    """The sequencer's abstract state, cheap to copy.

    Drake copies the abstract state for every unrestricted update; a deep
    copy of this dict of arrays cost a quarter of a probe's Python time. The
    update never changes an array in place (it assigns new ones) and a
    finished ProbeRecord is never changed, so a copy shares them and copies
    only the lists that grow.
    """

    _GROWING = ("positions", "forces", "times", "f_window", "approach_s", "approach_f")

    def __deepcopy__(self, memo):
        new = SequencerState(self)
        for key in self._GROWING:
            new[key] = list(self[key])
        return new


class ProbeSequencer(LeafSystem):
    """Runs one probe per target, emitting a ``ProbeRecord`` after each.

    Args:
        config: ProbingConfig.
        probe_radius: The ball's radius, m.
        period: Update period, s.

    Ports (inputs):
        target (3): the next target's (x, y, -) in W; read when a probe starts.
        probes_observed (1): records the target's source has taken in; a
            probe starts only when it equals probes_done.
        wrench (6): measured wrench on the tool (torque, force), N m and N.
        position (3): measured ball centre p_WB, m.
        link_fault (abstract str, optional): why the robot's link is
            unsound (the servo level's ``LcmServoInterface``): a probe under
            way ends ``sensor_fault`` with the reason.

    Ports (outputs):
        mode (1), position (3), force_direction (3), force (1): the
            HybridForceController's set points.
        probe_record (abstract): the last finished ProbeRecord (None before).
        probes_done (1): how many probes have finished.
        hold_force (3): the mean force of the last step-2 hold, N.
    """

    def __init__(self, config=None, probe_radius=9e-3, period=1e-3):
        super().__init__()
        self._c = config or ProbingConfig()
        if not np.isfinite(self._c.safe_height_m):
            raise ValueError(
                "ProbingConfig.safe_height_m is not set: give the z (m, world) that clears "
                "the organ, or build with diagrams.probing.MakeProbingDiagram, which computes it"
            )
        self._r = probe_radius
        self._h = period
        c = self._c
        self._touch = touch_threshold(c)
        self._touch_extra = touch_extra(c)
        self._settle_tol = max(c.contact_tolerance_N, 3 * c.force_noise_N / np.sqrt(10))
        # A measured position is "there" within 3 sigma of its noise (3-D).
        self._position_tol = 3 * np.sqrt(3) * c.position_noise_m
        self._target = self.DeclareVectorInputPort("target", 3)
        self._observed = self.DeclareVectorInputPort("probes_observed", 1)
        self._wrench = self.DeclareVectorInputPort("wrench", 6)
        self._position = self.DeclareVectorInputPort("position", 3)
        # Optional: why the robot's link is unsound ("" when sound), from the
        # servo level's LcmServoInterface; unconnected in simulation.
        self._link = self.DeclareAbstractInputPort("link_fault", Value(""))
        self._state = self.DeclareAbstractState(Value(self._initial_state()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.Update)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "mode", BasicVector(1), self._out("mode"), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "position", BasicVector(3), self._out("setpoint"), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "force_direction", BasicVector(3), self._out("direction"), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "force", BasicVector(1), self._out("force"), prerequisites_of_calc=ticket
        )
        self.DeclareAbstractOutputPort(
            "probe_record",
            lambda: Value(object()),
            self.CalcRecord,
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "probes_done", BasicVector(1), self.CalcDone, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "hold_force", BasicVector(3), self._out("hold_force"), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "phase",
            BasicVector(1),
            lambda context, out: out.SetFromVector(
                [PHASES.index(context.get_abstract_state(self._state).get_value()["phase"])]
            ),
            prerequisites_of_calc=ticket,
        )

    def _initial_state(self):
        return SequencerState(
            {
                "phase": "start",
                "t_phase": 0.0,
                "t_probe": 0.0,
                "probe_id": 0,
                "mode": np.array([POSITION_MODE]),
                "setpoint": None,
                "direction": _UP.copy(),
                "force": np.array([0.0]),
                "target": np.zeros(3),
                "start": np.zeros(3),
                "normal": _UP.copy(),
                "touch": np.full(3, np.nan),
                "f_sum": np.zeros(3),
                "hold_force": np.zeros(3),
                "first_touch": np.zeros(3),
                "armed": False,
                "move_time": 0.0,
                "n_sum": 0,
                "f_window": [],
                # The armed re-approach's samples: advance along -n (of the
                # set point, m) and normal force, N.
                "approach_s": [],
                "approach_f": [],
                # ... and the sum of its position readings' offsets from
                # their set points, m (the touch is read from their mean).
                "approach_offset": np.zeros(3),
                "step": 0,
                "positions": [],
                "forces": [],
                "times": [],
                "record": None,
                "done": 0,
                # NaN readings during the current retract, s, and what the
                # next probe's record says of them.
                "retract_nan_s": 0.0,
                "carry_note": "",
            }
        )

    def _out(self, key):
        def calc(context, output):
            s = context.get_abstract_state(self._state).get_value()
            value = s[key]
            if value is None:  # before the first update: hold where the robot is
                value = self._position.Eval(context)
            output.SetFromVector(value)

        return calc

    def SetResumeState(self, context, records, noise_state=None):
        """Set the sequencer's state in ``context`` to after ``records`` (a
        resumed session's log): that many probes done, the last one's record
        on the port, waiting to start the next probe from where the robot
        is. (``noise_state`` is for the quasistatic prober's interface: the
        dynamic sensors draw their noise afresh.)"""
        s = copy.deepcopy(context.get_abstract_state(self._state).get_value())
        s["done"] = len(records)
        s["probe_id"] = len(records)
        s["record"] = records[-1] if records else None
        context.get_mutable_abstract_state(self._state).set_value(s)

    def CalcRecord(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value()["record"])

    def CalcDone(self, context, output):
        output.SetFromVector([context.get_abstract_state(self._state).get_value()["done"]])

    # -- the state machine ---------------------------------------------------

    def Update(self, context, state):
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        t = context.get_time()
        c = self._c
        p = np.asarray(self._position.Eval(context), dtype=float)
        f = np.asarray(self._wrench.Eval(context), dtype=float)[3:]
        if s["setpoint"] is None:
            s["setpoint"] = p.copy()
        phase = s["phase"]
        if phase == "start":
            if self._ready(context, s):
                self._begin_probe(s, context, t, p)
            return
        link = self._link.Eval(context) if self._link.HasValue(context) else ""
        if phase not in ("retract", "start") and self._fault(s, t, p, f, link):
            return
        elapsed = t - s["t_phase"]
        if phase == "move_above":
            # Free space, to the safe height above the target.
            if self._arrived(s, p, t, 2e-4):
                self._enter(s, "descend", t)
                s["start"] = p.copy()
                s["f_window"] = []
        elif phase == "descend":
            # Step 1, first half: a guarded descent until the tissue is felt.
            z = s["start"][2] - c.descent_speed_m_per_s * elapsed
            s["setpoint"] = np.array([s["target"][0], s["target"][1], z])
            # The same 3-sample touch as the re-approach: a single noisy sample
            # over the threshold (1 % of them at 0.1 N noise) is not the tissue.
            window = (s["f_window"] + [float(np.dot(f, _UP))])[-3:]
            s["f_window"] = window
            if len(window) == 3 and np.mean(window) > self._touch:
                self._enter(s, "press", t)
                s["mode"] = np.array([HYBRID_MODE])
                s["direction"] = _UP.copy()
                s["force"] = np.array([c.contact_force_N])
                s["setpoint"] = np.array([s["target"][0], s["target"][1], p[2]])
                s["first_touch"] = p.copy()
                s["f_window"] = []
            elif p[2] < c.floor_m:
                self._finish(s, t, "no_contact", no_tissue_note(c))
        elif phase == "press":
            # Step 1: "a 0.5 N contact under hybrid force/motion control",
            # judged on a 10-sample mean (its tolerance widened to 3 sigma of
            # that mean when the sensor is noisy).
            window = (s["f_window"] + [float(np.dot(f, s["direction"]))])[-10:]
            s["f_window"] = window
            if len(window) < 10 or abs(np.mean(window) - c.contact_force_N) > self._settle_tol:
                s["t_phase"] = t  # restart the settle timer
            elif elapsed >= c.settle_s:
                self._enter(s, "hold", t)
                s["f_sum"] = np.zeros(3)
                s["n_sum"] = 0
        elif phase == "hold":
            # Step 2: "the surface normal from the direction of the force".
            s["f_sum"] = s["f_sum"] + f
            s["n_sum"] += 1
            if elapsed >= c.hold_s:
                mean = s["f_sum"] / s["n_sum"]
                s["normal"] = normal_from_force(mean)
                s["hold_force"] = mean
                self._enter(s, "retreat", t)
                s["mode"] = np.array([POSITION_MODE])
                depth = max(0.0, float(np.dot(s["first_touch"] - p, s["normal"])))
                # Past the first touch by the margin, widened by the position
                # noise of the two readings the depth comes from.
                margin = c.retreat_m + 3 * np.sqrt(2) * c.position_noise_m
                s["start"] = p + (depth + margin) * s["normal"]
                s["setpoint"] = s["start"].copy()
                s["move_time"] = t + np.linalg.norm(s["setpoint"] - p) / c.move_speed_m_per_s
        elif phase == "retreat":
            # Step 3, first half: back off along the normal.
            if self._arrived(s, p, t, 5e-5):
                self._enter(s, "reapproach", t)
                s["start"] = p.copy()
                s["f_window"] = []
                s["armed"] = False
                s["approach_s"], s["approach_f"] = [], []
                s["approach_offset"] = np.zeros(3)
        elif phase == "reapproach":
            # Step 3: re-approach along the normal "to the zero-force contact".
            n = s["normal"]
            s["setpoint"] = s["start"] - c.touch_speed_m_per_s * elapsed * n
            window = (s["f_window"] + [float(np.dot(f, n))])[-3:]
            s["f_window"] = window
            full = len(window) == 3
            # Armed only once free of the tissue: a touch is a rise from zero force.
            s["armed"] = s["armed"] or (full and np.mean(window) < 0.5 * self._touch)
            if not s["armed"]:
                # Still pressed (the retreat fell short: a steep flank where
                # the ball slid, a late first touch): back off along n at the
                # touch speed until free, then come back.
                s["start"] = s["start"] + 2 * c.touch_speed_m_per_s * self._h * n
            if s["armed"]:
                s["approach_offset"] = s["approach_offset"] + (p - s["setpoint"])
                s["approach_s"].append(-float(np.dot(s["setpoint"], n)))
                s["approach_f"].append(window[-1])
            if s["armed"] and full and np.mean(window) > self._touch * self._touch_extra:
                onset = s["approach_s"][-1]
                if self._touch_extra > 1 and len(s["approach_s"]) >= 4:
                    onset = touch_onset(s["approach_s"], s["approach_f"], c.touch_onset_power)
                # The set point's line at the onset (back along n by how far
                # past it the press went), offset as the readings say.
                s["touch"] = touch_position(
                    s["setpoint"] + (s["approach_s"][-1] - onset) * n,
                    s["approach_offset"] / len(s["approach_s"]),
                )
                self._enter(s, "steps", t)
                s["step"] = 1
                s["setpoint"] = step_point(s["touch"], n, 1, c)
            elif np.dot(s["start"] - p, n) > c.retreat_m + 6e-3:
                self._finish(s, t, "no_contact", NO_TOUCH_NOTE)
        elif phase == "steps":
            # Step 4: 10 steps of 0.3 mm along the normal, measured, not commanded.
            if elapsed >= c.settle_s:
                s["positions"].append(p - self._r * s["normal"])
                s["forces"].append(f.copy())
                s["times"].append(t)
                if s["step"] == c.n_steps:
                    self._finish(s, t, "ok", self._shortfall_note(s))
                else:
                    s["step"] += 1
                    self._enter(s, "steps", t)
                    s["setpoint"] = step_point(s["touch"], s["normal"], s["step"], c)
        elif phase == "retract":
            # Back to free space above the organ, then the next target once
            # the estimator has taken in this probe's record. The record is
            # out: a fault now is told by the next probe's record (its note,
            # or, when the retract cannot end, its status).
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(f))):
                s["retract_nan_s"] += self._h
            if self._arrived(s, p, t, 2e-4) and self._ready(context, s):
                self._begin_probe(s, context, t, p)
            elif elapsed > c.time_limit_s and self._ready(context, s):
                nan_s = s["retract_nan_s"]
                self._begin_probe(s, context, t, p)
                s["carry_note"] = ""
                self._finish(
                    s,
                    t,
                    "sensor_fault",
                    f"the retract after probe {s['probe_id'] - 1} did not end within "
                    f"{c.time_limit_s:g} s ({nan_s:.3f} s of NaN readings): this probe was "
                    "not run",
                )

    def _ready(self, context, s):
        return int(self._observed.Eval(context)[0]) >= s["done"]

    def _begin_probe(self, s, context, t, p):
        target = np.asarray(self._target.Eval(context), dtype=float)
        if s["retract_nan_s"] > 0:
            s["carry_note"] = (
                f"the sensor read NaN for {s['retract_nan_s']:.3f} s in the retract before "
                "this probe"
            )
        s.update(
            phase="move_above",
            t_phase=t,
            t_probe=t,
            probe_id=s["done"],
            target=target,
            mode=np.array([POSITION_MODE]),
            direction=_UP.copy(),
            force=np.array([0.0]),
            normal=_UP.copy(),
            touch=np.full(3, np.nan),
            positions=[],
            forces=[],
            times=[],
        )
        s["setpoint"] = np.array([target[0], target[1], self._c.safe_height_m])
        s["move_time"] = t + np.linalg.norm(s["setpoint"] - p) / self._c.move_speed_m_per_s

    def _arrived(self, s, p, t, tol):
        """A free move is done: its time at full speed has passed and the
        measured position is within ``tol`` (or 3 sigma of its noise)."""
        near = np.linalg.norm(p - s["setpoint"]) < max(tol, self._position_tol)
        return near and t >= s.get("move_time", 0.0)

    def _enter(self, s, phase, t):
        s["phase"] = phase
        s["t_phase"] = t

    def _fault(self, s, t, p, f, link=""):
        if link:
            self._finish(s, t, "sensor_fault", f"the robot link: {link}")
            return True
        fault = sensor_fault(self._c, f, p, len(s["positions"])) or timed_out(
            self._c, t - s["t_probe"], s["phase"]
        )
        if fault:
            self._finish(s, t, *fault)
            return True
        return False

    def _shortfall_note(self, s):
        c = self._c
        depth = (s["touch"] - np.asarray(s["positions"])[-1] - self._r * s["normal"]) @ s["normal"]
        commanded = c.n_steps * c.step_m
        if commanded - depth > 0.02e-3 * c.n_steps:
            return (
                f"reached {depth * 1e3:.2f} mm of the commanded {commanded * 1e3:.2f} mm "
                "(the servo deflects against stiff tissue)"
            )
        return ""

    def _finish(self, s, t, status, note):
        """End the probe: the record on the output, then a safe retreat."""
        if s["carry_note"]:
            note = f"{note}; {s['carry_note']}" if note else s["carry_note"]
            s["carry_note"] = ""
        s["retract_nan_s"] = 0.0
        touched = np.all(np.isfinite(s["touch"]))
        normal = s["normal"] if s["phase"] not in ("move_above", "descend") else np.full(3, np.nan)
        contact = s["touch"] - self._r * s["normal"] if touched else np.full(3, np.nan)
        s["record"] = probe_record(
            s["probe_id"],
            status,
            note,
            s["target"],
            self._r,
            normal=normal,
            contact=contact,
            positions=s["positions"],
            forces=s["forces"],
            times=s["times"],
        )
        s["done"] += 1
        # A safe retreat: straight up (away from any tissue) in position mode.
        s["mode"] = np.array([POSITION_MODE])
        p = s["setpoint"]
        s["setpoint"] = np.array([p[0], p[1], self._c.safe_height_m])
        s["move_time"] = t + np.linalg.norm(s["setpoint"] - p) / self._c.move_speed_m_per_s
        self._enter(s, "retract", t)
