"""Hybrid force/motion control of the Cartesian probe.

The selection-matrix scheme of Khatib's operational-space formulation, as the
paper's robot ran it: along a commanded unit direction n the controller
regulates the contact force, in the plane normal to it it regulates
position, with S = n n^T selecting the force-controlled direction and
I - S the position-controlled ones. On a stiff position-controlled robot
(the plant's built-in joint PD, stable at p = 2e6 N/m with a 1 ms step) the
force loop is an admittance: the commanded position moves along -n at
v = Kf (F_des - f . n), clipped to +-v_max, so it presses until the tissue
pushes back with F_des. Position moves are rate limited.

Measured on the scenarios' tissue (DRAKE_NOTES, and this project's tests):
Kf = 0.05 m/(s N) settles on the softest tissue in about 0.1 s and stays
stable over the stiffest features (Kf k h < 1 for k up to 6000 N/m at
h = 1 ms); Kf = 0.3 never settles on a stiff inclusion.

Frames: W the world (= the robot frame R); commands are ball-centre positions
p_WB. The robot only translates, so the tool frame's axes are W's.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

POSITION_MODE = 0.0
HYBRID_MODE = 1.0


class HybridForceController(LeafSystem):
    """Position control in the tangent plane, force control along a direction.

    Args:
        period: Update period, s (the plant's time step or a multiple).
        force_gain: Admittance gain Kf, m/(s N).
        max_force_speed: Clip of the force loop's speed along n, m/s.
        max_speed: Rate limit of position moves, m/s.
        initial_position: Initial command p_WB, m (else set it in the context).

    Ports (inputs):
        mode (1): 0 pure position control, 1 hybrid force/position.
        position (3): the position set point p_WB, m.
        force_direction (3): unit direction n along which force is
            controlled; the tissue's force on the probe is f . n = F_des.
        force (1): the force set point F_des, N.
        wrench (6): the measured wrench on the tool, tool frame (torque,
            force), N m and N.

    Ports (outputs):
        desired_state (6): the commanded ball-centre position and velocity
            for the plant's PD (the robot's x, y, z joints).
    """

    def __init__(
        self,
        period=1e-3,
        force_gain=0.05,
        max_force_speed=0.01,
        max_speed=0.05,
        initial_position=(0.0, 0.0, 0.0),
    ):
        super().__init__()
        if force_gain <= 0 or period <= 0:
            raise ValueError("the force gain and the period must be positive")
        self._h = period
        self._kf = force_gain
        self._v_force = max_force_speed
        self._v_move = max_speed
        self._mode = self.DeclareVectorInputPort("mode", 1)
        self._position = self.DeclareVectorInputPort("position", 3)
        self._direction = self.DeclareVectorInputPort("force_direction", 3)
        self._force = self.DeclareVectorInputPort("force", 1)
        self._wrench = self.DeclareVectorInputPort("wrench", 6)
        # Discrete state: the commanded position (3) and velocity (3).
        self._command = self.DeclareDiscreteState(np.r_[initial_position, np.zeros(3)])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self.Update)
        self.DeclareStateOutputPort("desired_state", self._command)

    def set_position(self, context, p_WB):
        """Start the command at p_WB (e.g. the robot's initial position)."""
        context.SetDiscreteState(self._command, np.r_[p_WB, np.zeros(3)])

    def Update(self, context, discrete_state):
        x = context.get_discrete_state(self._command).get_value()[:3]
        target = self._position.Eval(context)
        mode = self._mode.Eval(context)[0]
        if mode == HYBRID_MODE:
            n = self._direction.Eval(context)
            n = n / np.linalg.norm(n)
            f = self._wrench.Eval(context)[3:]
            # I - S: position control in the plane normal to n.
            tangent = target - x
            tangent -= np.dot(tangent, n) * n
            step = _limit(tangent, self._v_move * self._h)
            # S: along n, an admittance on the force error (press along -n).
            error = self._force.Eval(context)[0] - np.dot(f, n)
            if np.isfinite(error):
                v = np.clip(self._kf * error, -self._v_force, self._v_force)
                step = step - v * self._h * n
        else:
            step = _limit(target - x, self._v_move * self._h)
        discrete_state.set_value(self._command, np.r_[x + step, step / self._h])


def _limit(vector, length):
    norm = np.linalg.norm(vector)
    return vector if norm <= length else vector * (length / norm)


__all__ = ["HYBRID_MODE", "POSITION_MODE", "HybridForceController"]
