"""Sensing: the force/torque sensor's wrench and the measured probe position, with noise.

Frames: W the world (the robot frame R), T the tool (its origin the probe
ball's centre B, axes those of W: the robot only translates).
"""

import numpy as np
from pydrake.common.value import Value
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.estimation.pose import cross


class ContactWrenchSensor(LeafSystem):
    """The wrench of the tissue on the tool, at the F/T sensor, in the tool frame.

    Sums the hydroelastic (and any point) contact forces on the tool's
    collision geometries from the plant's contact results, each shifted from
    its application point to the tool origin. This equals the sensor weld's
    reaction corrected for the tool's weight and inertia (F_ext = -F_r - m g
    + m a), without the 60 mN spikes an uncorrected reaction shows while the
    tool accelerates.

    Ports:
        contact_results (abstract ContactResults), body_poses (abstract,
        the plant's body poses) -> wrench (6: torque then force, tool frame,
        about the tool origin; N m, N).
    """

    def __init__(self, plant, tool_body):
        super().__init__()
        self._tool_index = tool_body.index()
        self._tool_geometries = set(plant.GetCollisionGeometriesForBody(tool_body))
        self._plant = plant
        self._contact_port = self.DeclareAbstractInputPort(
            "contact_results", Value(ContactResults())
        )
        self._poses_port = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate()
        )
        self.DeclareVectorOutputPort("wrench", BasicVector(6), self.CalcWrench)

    def CalcWrench(self, context, output):
        results = self._contact_port.Eval(context)
        X_WT = self._poses_port.Eval(context)[int(self._tool_index)]
        torque, force = tool_contact_wrench(
            results, self._tool_geometries, self._tool_index, X_WT.translation()
        )
        R_TW = X_WT.rotation().inverse().matrix()
        output.SetFromVector(np.concatenate([R_TW @ torque, R_TW @ force]))


def tool_contact_wrench(results, tool_geometries, tool_index, p_WT):
    """The contact wrench on the tool about its origin, in world axes.

    Args:
        results: The plant's ContactResults.
        tool_geometries: Set of the tool's collision GeometryIds.
        tool_index: The tool's BodyIndex.
        p_WT: (3,) the tool origin in W, m.

    Returns:
        (torque (3,), force (3,)), N m and N.
    """
    torque, force = np.zeros(3), np.zeros(3)
    for i in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(i)
        # F_Ac_W is the force on the body of geometry M, at the centroid C.
        sign = 1.0 if info.contact_surface().id_M() in tool_geometries else -1.0
        F = info.F_Ac_W()
        f = sign * F.translational()
        p_WC = info.contact_surface().centroid()
        torque += sign * F.rotational() + cross(p_WC - p_WT, f)
        force += f
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        sign = 1.0 if info.bodyB_index() == tool_index else -1.0
        f = sign * info.contact_force()
        torque += cross(info.contact_point() - p_WT, f)
        force += f
    return torque, force


class NoisySensor(LeafSystem):
    """A sampled sensor: the true signal plus bias and Gaussian noise, clipped.

    The noise is drawn once per ``period`` by a periodic update from a
    generator seeded with ``seed`` that lives in the context, so a
    simulation from the same seed is repeated exactly, and a cloned context
    continues the same stream.

    Args:
        size: Length of the signal.
        sigma: (size,) or scalar noise standard deviation.
        bias: (size,) or scalar constant offset.
        saturation: (size,) or scalar; the reading clips to +-saturation
            (inf for none).
        period: Sampling period, s.
        seed: Seed of the noise.

    Ports:
        true (size) -> measured (size).
    """

    def __init__(self, size, sigma=0.0, bias=0.0, saturation=np.inf, period=1e-3, seed=0):
        super().__init__()
        self._size = size
        self._sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (size,)).copy()
        self._bias = np.broadcast_to(np.asarray(bias, dtype=float), (size,)).copy()
        self._saturation = np.broadcast_to(np.asarray(saturation, dtype=float), (size,)).copy()
        if np.any(self._sigma < 0) or np.any(self._saturation <= 0):
            raise ValueError("sensor noise must be >= 0 and saturation > 0")
        self._seed = int(seed)
        self._true_port = self.DeclareVectorInputPort("true", size)
        rng = np.random.default_rng(self._seed)
        self._state = self.DeclareAbstractState(Value({"rng": rng, "noise": self._draw(rng)}))
        if np.any(self._sigma > 0):
            self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.Sample)
        self.DeclareVectorOutputPort("measured", BasicVector(size), self.CalcMeasured)

    def _draw(self, rng):
        return self._sigma * rng.standard_normal(self._size)

    def Sample(self, context, state):
        value = state.get_mutable_abstract_state(self._state).get_mutable_value()
        value["noise"] = self._draw(value["rng"])

    def CalcMeasured(self, context, output):
        noise = context.get_abstract_state(self._state).get_value()["noise"]
        y = self._true_port.Eval(context) + self._bias + noise
        output.SetFromVector(np.clip(y, -self._saturation, self._saturation))


class ProbePosition(LeafSystem):
    """The probe ball's centre p_WB from the robot's joint state (x, y, z joints).

    Ports:
        robot_state (6: q, v) -> position (3), m.
    """

    def __init__(self):
        super().__init__()
        self._state_port = self.DeclareVectorInputPort("robot_state", 6)
        self.DeclareVectorOutputPort("position", BasicVector(3), self.CalcPosition)

    def CalcPosition(self, context, output):
        output.SetFromVector(self._state_port.Eval(context)[:3])


def AddProbeSensors(builder, plant, robot, config):
    """Wire the wrench and position sensors of a scenario's ``SensorConfig``.

    Noise is drawn once per sensor period, but not faster than the plant
    steps (a faster draw would never be seen by a discrete plant).

    Returns:
        (measured wrench output port (6, tool frame), measured position
        output port (3, world), true wrench output port).
    """
    tool = plant.GetBodyByName("tool", robot)
    period = max(config.period_s, plant.time_step()) if plant.time_step() > 0 else config.period_s
    wrench = builder.AddNamedSystem("ft_sensor", ContactWrenchSensor(plant, tool))
    builder.Connect(plant.get_contact_results_output_port(), wrench.get_input_port(0))
    builder.Connect(plant.get_body_poses_output_port(), wrench.get_input_port(1))
    sat = config.force_saturation_N
    force_noise = builder.AddNamedSystem(
        "ft_sensor_noise",
        NoisySensor(
            6,
            sigma=np.r_[np.zeros(3), np.full(3, config.force_noise_N)],
            bias=np.r_[np.zeros(3), config.force_bias_N],
            saturation=np.r_[np.full(3, np.inf), np.full(3, sat)],
            period=period,
            seed=config.seed,
        ),
    )
    builder.Connect(wrench.get_output_port(), force_noise.get_input_port())
    position = builder.AddNamedSystem("probe_position", ProbePosition())
    builder.Connect(plant.get_state_output_port(robot), position.get_input_port())
    position_noise = builder.AddNamedSystem(
        "probe_position_noise",
        NoisySensor(
            3,
            sigma=config.position_noise_m,
            bias=config.position_bias_m,
            period=period,
            seed=config.seed + 1,
        ),
    )
    builder.Connect(position.get_output_port(), position_noise.get_input_port())
    return (
        force_noise.get_output_port(),
        position_noise.get_output_port(),
        wrench.get_output_port(),
    )
