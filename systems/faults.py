"""Sensor faults injected into the dynamic fidelity, to test what a probe does with them.

A ``SensorFaultInjector`` sits between the sensors and the systems that read
them (the sequencer and the force controller): it passes the wrench and the
measured position through, except while a ``SensorFault`` is active, which
starts when the sequencer enters the fault's phase during the fault's probe
and lasts its duration, within that probe (and the retract after it). The
kinds are those a force-sensing robot meets:

- ``nan``: every reading NaN (a dropped sensor packet, a driver fault);
- ``force_offset``: a force added to the reading (a collision, a sensor
  spike; one above the force limit stops the probe);
- ``dead_force``: the force reads zero (an unplugged or frozen sensor: the
  re-approach never feels the touch).

The probing rules (``systems.procedure``, ``systems.sequencer``) must end
each as a flagged record in bounded simulated time; ``tests/test_faults.py``
checks that they do.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.sequencer import PHASES

FAULT_KINDS = ("nan", "force_offset", "dead_force")


@dataclass
class SensorFault:
    """One fault: what, when and for how long.

    Attributes:
        kind: One of ``FAULT_KINDS``.
        phase: The sequencer's phase it starts in (``systems.sequencer.PHASES``).
        probe: The probe it happens in, 0-based (in the retract: the probe
            just finished).
        duration_s: How long it lasts once started, s (inf: to the end of
            its probe; a fault never outlasts its probe).
        force_N: The force added by a ``force_offset``, world axes, N.
    """

    kind: str
    phase: str
    probe: int = 0
    duration_s: float = 0.02
    force_N: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind {self.kind!r} is not one of {FAULT_KINDS}")
        if self.phase not in PHASES:
            raise ValueError(f"fault phase {self.phase!r} is not one of {PHASES}")
        if not self.duration_s > 0:
            raise ValueError(f"a fault's duration_s must be positive, not {self.duration_s}")


class SensorFaultInjector(LeafSystem):
    """The sensors' readings with faults injected.

    Args:
        faults: A list of ``SensorFault``.
        period: How often it checks whether a fault starts, s (the
            sequencer's period or less).

    Ports (inputs):
        wrench (6), position (3): the sensors' readings.
        phase (1), probes_done (1): the sequencer's phase index and count
            (only the update reads them).

    Ports (outputs):
        wrench (6), position (3): the readings as the robot's software sees them.
    """

    def __init__(self, faults, period=1e-3):
        super().__init__()
        self._faults = list(faults)
        self._wrench = self.DeclareVectorInputPort("wrench", 6)
        self._position = self.DeclareVectorInputPort("position", 3)
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._done = self.DeclareVectorInputPort("probes_done", 1)
        # When each fault started (NaN: not yet).
        self._started = self.DeclareAbstractState(Value(tuple(np.nan for _ in self._faults)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.Update)
        # Each output depends on its own reading, the time and the state (not
        # on the phase: no algebraic loop through the sequencer).
        state = self.abstract_state_ticket(self._started)
        for name, size, calc, port in (
            ("wrench", 6, self.CalcWrench, self._wrench),
            ("position", 3, self.CalcPosition, self._position),
        ):
            self.DeclareVectorOutputPort(
                name,
                BasicVector(size),
                calc,
                prerequisites_of_calc={
                    self.input_port_ticket(port.get_index()),
                    self.time_ticket(),
                    state,
                },
            )

    def Update(self, context, state):
        started = list(context.get_abstract_state(self._started).get_value())
        phase = PHASES[int(self._phase.Eval(context)[0])]
        done = int(self._done.Eval(context)[0])
        # The probe the sequencer is on: in the retract, the one it just finished.
        probe = done - 1 if phase == "retract" else done
        t = context.get_time()
        for i, fault in enumerate(self._faults):
            if np.isnan(started[i]) and fault.phase == phase and fault.probe == probe:
                started[i] = t
            elif np.isfinite(started[i]) and probe != fault.probe:
                started[i] = -np.inf  # over: a fault lasts within its probe at most
        state.get_mutable_abstract_state(self._started).set_value(tuple(started))

    def _active(self, context):
        t = context.get_time()
        started = context.get_abstract_state(self._started).get_value()
        return [
            f
            for f, t0 in zip(self._faults, started, strict=True)
            if np.isfinite(t0) and t0 <= t < t0 + f.duration_s
        ]

    def CalcWrench(self, context, output):
        wrench = np.array(self._wrench.Eval(context), dtype=float)
        for fault in self._active(context):
            if fault.kind == "nan":
                wrench[:] = np.nan
            elif fault.kind == "dead_force":
                wrench[:] = 0.0
            else:
                wrench[3:] += np.asarray(fault.force_N, dtype=float)
        output.SetFromVector(wrench)

    def CalcPosition(self, context, output):
        position = np.array(self._position.Eval(context), dtype=float)
        if any(f.kind == "nan" for f in self._active(context)):
            position[:] = np.nan
        output.SetFromVector(position)


__all__ = ["FAULT_KINDS", "SensorFault", "SensorFaultInjector"]
