"""The simulated robot as its own process: the hardware interface's other end.

``serve_probe_level`` answers the probe level of the LCM contract
(``systems.lcm_messages``) from the Drake tissue: each target on
``PALPATION_PROBE_TARGET`` is probed by the quasistatic fidelity's prober
(the paper's four steps on posed contact queries, with the scenario's seeded
sensor noise, ``diagrams.station.QuasistaticScenarioProber``) and answered
on ``PALPATION_PROBE_RECORD``; the robot's status goes out on
``PALPATION_ROBOT_STATUS`` at 10 Hz. It is what ``palpate robot-sim`` runs:
the "hardware" a test or a user can start without a robot, in the place of
the lab's bridge to its own.

``serve_servo_level`` answers the servo level: the dynamic fidelity's plant
and tissue, with the scenario's seeded sensors, simulated in wall time; its
``ServoRobotBridge`` takes each setpoint on ``PALPATION_SERVO_CP`` to the
robot's joint servo and publishes the measured pose and wrench on
``PALPATION_MEASURED_CP`` and ``PALPATION_MEASURED_CF`` every control period.
"""

import sys
import time

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem

from systems.lcm_messages import (
    HOLD,
    MEASURED_CF,
    MEASURED_CP,
    PROBE_RECORD,
    PROBE_TARGET,
    ROBOT_STATUS,
    SERVO_CP,
    MessageError,
    cartesian_pose_t,
    hold_t,
    pose_message,
    position_from_message,
    probe_target_t,
    record_message,
    status_message,
    target_from_message,
    wrench_message,
)

# The robot's status is published at least this often, s.
STATUS_PERIOD_S = 0.1
# Before its first command the simulated robot waits at least this long (wall
# time): the station builds its world and ground truth first, s.
FIRST_COMMAND_WAIT_S = 300.0


def _idle_too_long(idle_timeout_s, last_command_wall, start_wall):
    """Whether a simulated robot has waited longer than it may for a command:
    ``idle_timeout_s`` since the last one, at least ``FIRST_COMMAND_WAIT_S``
    before the first (None: it waits for ever)."""
    if idle_timeout_s is None:
        return False
    if last_command_wall is None:
        return time.monotonic() - start_wall > max(idle_timeout_s, FIRST_COMMAND_WAIT_S)
    return time.monotonic() - last_command_wall > idle_timeout_s


def serve_probe_level(
    scenario,
    seed=0,
    lcm_url=None,
    max_probes=None,
    idle_timeout_s=None,
    organ_C=None,
    log=None,
):
    """Serve probe targets from the simulated robot until told to stop.

    Args:
        scenario: A ``Scenario`` (its ``hardware.lcm`` is the bus unless
            ``lcm_url`` is given).
        seed: The session's seed: the true pose's draw and the sensor noise,
            as ``MakePalpationStation`` with this seed would simulate them.
        lcm_url: The LCM bus's URL, or None for the scenario's bus.
        max_probes: Stop after answering this many distinct probes (None:
            never).
        idle_timeout_s: Stop after this long without a target (None: never).
        organ_C: The organ mesh, if already made.
        log: A file to report each probe on (None: quiet).

    Returns:
        The number of distinct probes answered.
    """
    from pydrake.lcm import DrakeLcm

    from diagrams.station import QuasistaticScenarioProber, SeededScenario
    from models.scenarios import organ_mesh

    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    scenario = SeededScenario(scenario, seed)
    prober, _, _ = QuasistaticScenarioProber(scenario, mesh)
    # The prober's own noise generator, as its state in a station holds it.
    rng = np.random.default_rng(scenario.sensor.seed)
    lcm = DrakeLcm(_bus(scenario, lcm_url))
    inbox = []
    lcm.Subscribe(PROBE_TARGET, lambda data: inbox.append(data))
    holds = []  # the station's hold commands (a quasistatic probe is over when answered)
    lcm.Subscribe(HOLD, lambda data: holds.append(_hold_reason(data)))
    answered = {}  # probe id -> its record's message (a repeated target gets it again)
    t_start = last_target = time.monotonic()
    last_status = -np.inf
    while max_probes is None or len(answered) < max_probes:
        lcm.HandleSubscriptions(20)
        now = time.monotonic()
        state = "enabled"
        while holds:
            # Nothing moves between probes here: holding is saying so.
            state = "holding"
            if log is not None:
                print(f"robot-sim: told to hold: {holds.pop(0)}", file=log, flush=True)
        if state == "holding" or now - last_status >= STATUS_PERIOD_S:
            lcm.Publish(ROBOT_STATUS, status_message(state, now - t_start).encode())
            last_status = now
        while inbox:
            last_target = time.monotonic()
            try:
                msg = probe_target_t.decode(inbox.pop(0))
                probe_id, target = target_from_message(msg)
            except (MessageError, ValueError) as err:
                if log is not None:
                    print(f"robot-sim: a target left unanswered: {err}", file=log)
                continue
            if probe_id not in answered:
                # Stamped from the station's time of asking, as the
                # station's own prober stamps them.
                record = prober.probe(target, probe_id, rng, msg.utime * 1e-6)
                answered[probe_id] = record_message(record, time.monotonic() - t_start)
                if log is not None:
                    print(f"robot-sim: probe {probe_id} {record.status}", file=log, flush=True)
            lcm.Publish(PROBE_RECORD, answered[probe_id].encode())
        if idle_timeout_s is not None and time.monotonic() - last_target > idle_timeout_s:
            break
    return len(answered)


def _bus(scenario, lcm_url=None):
    """The scenario's ``DrakeLcmParams``, on ``lcm_url`` if given."""
    hardware = scenario.hardware
    return (hardware if lcm_url is None else hardware.with_lcm_url(lcm_url)).lcm


def _hold_reason(data):
    try:
        return hold_t.decode(data).reason
    except Exception as err:  # still a hold: the station asked to stop
        return f"(a hold message that is no hold_t: {err})"


class _BridgeState:
    def __init__(self, start):
        self.setpoint = np.asarray(start, dtype=float).copy()
        self.velocity = np.zeros(3)
        self.setpoint_utime = -1  # the last servo_cp taken
        self.hold_utime = -1  # servo_cp at or before a hold's time is not taken
        self.holding = False

    def __deepcopy__(self, memo):
        other = _BridgeState(self.setpoint)
        other.__dict__.update(self.__dict__)
        other.setpoint, other.velocity = self.setpoint.copy(), self.velocity.copy()
        return other


class ServoRobotBridge(LeafSystem):
    """The simulated robot's servo-level driver (a lab's bridge to its robot
    does this job): commands in, measurements out, at the control period.

    Each update publishes the measured pose and the wrench the tool applies
    to the tissue (base frame, about the ball's centre), echoing the utime
    of the last command taken, then takes the newest ``PALPATION_SERVO_CP``
    (older or repeated ones are left out) as the joint servo's desired
    position, with the velocity between it and the last; on
    ``PALPATION_HOLD`` it holds where the robot is until a setpoint newer
    than the hold comes. Its status goes out at 10 Hz (wall time).

    Clocks (``systems.servo.LcmServoInterface``): "wall" holds the
    simulation to the wall clock (``RealtimePacer``; a plant slower than
    real time falls behind, and says so in its overruns); "lockstep" waits
    at each update for the station's next command (a setpoint or a hold),
    so that each command is answered by one step.

    Args:
        lcm: The robot's bus.
        period: The control period, s.
        start: The ball centre's starting position, m (held until told).
        clock: "wall" or "lockstep".
        idle_timeout_s: In lockstep, stop waiting after this long without
            a command (``stopped`` is then set; None: wait for ever; the
            first command is waited for at least ``FIRST_COMMAND_WAIT_S``).

    Ports (inputs):
        wrench (6): the tissue's wrench on the tool (torque, force), world
            axes, N m and N (the noisy F/T sensor's).
        position (3): the measured ball centre, m.

    Ports (outputs):
        desired_state (6): the joint servo's desired position and velocity.
    """

    def __init__(self, lcm, period, start, clock="lockstep", idle_timeout_s=None):
        super().__init__()
        from systems.servo import RealtimePacer

        self._lcm = lcm
        self._h = float(period)
        self.clock = clock
        self.pacer = RealtimePacer(lcm) if clock == "wall" else None
        self._idle = idle_timeout_s
        self._setpoints, self._holds = [], []
        self.last_command_wall = None  # wall time of the last command taken
        self.rejected = 0  # setpoints out of order or outside the contract
        self.stopped = False
        self._last_status = -np.inf
        self._t_start = time.monotonic()
        lcm.Subscribe(SERVO_CP, self._setpoints.append)
        lcm.Subscribe(HOLD, self._holds.append)
        self._wrench = self.DeclareVectorInputPort("wrench", 6)
        self._position = self.DeclareVectorInputPort("position", 3)
        self._state = self.DeclareAbstractState(Value(_BridgeState(start)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.Update)
        self.DeclareVectorOutputPort(
            "desired_state",
            BasicVector(6),
            self.CalcDesired,
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )

    def SetSetpoint(self, context, position):
        """Hold the servo at ``position`` (m) in the bridge's ``context``."""
        s = context.get_mutable_abstract_state(self._state).get_mutable_value()
        s.setpoint, s.velocity = np.asarray(position, dtype=float).copy(), np.zeros(3)

    def CalcDesired(self, context, output):
        s = context.get_abstract_state(self._state).get_value()
        output.SetFromVector(np.r_[s.setpoint, s.velocity])

    def _publish(self, t, p, w, s):
        echo = max(s.setpoint_utime, s.hold_utime, 0)
        self._lcm.Publish(MEASURED_CP, pose_message(p, t, setpoint_utime=echo).encode())
        # The tool's wrench on the tissue: the tissue's on the tool, negated.
        wrench = wrench_message(-w[3:], t, torque=-w[:3], setpoint_utime=echo)
        self._lcm.Publish(MEASURED_CF, wrench.encode())
        self._status(t, s)

    def _status(self, t, s):
        now = time.monotonic()
        if now - self._last_status >= STATUS_PERIOD_S:
            state_name = "holding" if s.holding else "enabled"
            self._lcm.Publish(ROBOT_STATUS, status_message(state_name, t).encode())
            self._last_status = now

    def Update(self, context, state):
        t = context.get_time()
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        p = np.asarray(self._position.Eval(context), dtype=float)
        w = np.asarray(self._wrench.Eval(context), dtype=float)
        if self.pacer is not None:
            self.pacer.pace(t)
            self._publish(t, p, w, s)
            self._lcm.HandleSubscriptions(0)
            self._take(s, p)
        elif not self._await_command(t, p, w, s):
            self.stopped = True

    def _await_command(self, t, p, w, s):
        """Lockstep: say what the robot measures and wait for the station's
        next command (a repeat of the last, sent again in case it was lost,
        is not one), saying it again while it waits (the station may be
        starting). Returns False when idle for too long."""
        self._publish(t, p, w, s)
        said = time.monotonic()
        while not self._take(s, p):
            self._lcm.HandleSubscriptions(10)
            now = time.monotonic()
            if now - said >= STATUS_PERIOD_S:
                self._publish(t, p, w, s)
                said = now
            if _idle_too_long(self._idle, self.last_command_wall, self._t_start):
                return False
        return True

    def _take(self, s, p):
        """Take the commands the bus delivered; returns whether one was new."""
        taken = False
        for data in self._holds:
            try:
                utime = hold_t.decode(data).utime
            except Exception:  # still a hold: the station asked to stop
                utime = max(s.hold_utime, s.setpoint_utime) + 1
            if utime <= max(s.hold_utime, s.setpoint_utime):
                continue  # a repeat, or older than what was taken
            s.hold_utime = utime
            s.holding = True
            s.setpoint, s.velocity = p.copy(), np.zeros(3)
            self.last_command_wall = time.monotonic()
            taken = True
        self._holds.clear()
        newest = None
        for data in self._setpoints:
            try:
                msg = cartesian_pose_t.decode(data)
                position_from_message(msg, SERVO_CP)
            except Exception:
                self.rejected += 1
                continue
            if msg.utime <= max(s.setpoint_utime, s.hold_utime):
                self.rejected += msg.utime < s.setpoint_utime
                continue
            if newest is None or msg.utime > newest.utime:
                newest = msg
        self._setpoints.clear()
        if newest is not None:
            target = np.asarray(newest.position, dtype=float)
            dt = (newest.utime - s.setpoint_utime) * 1e-6 if s.setpoint_utime >= 0 else self._h
            s.velocity = np.zeros(3) if s.holding else (target - s.setpoint) / max(dt, self._h)
            s.setpoint, s.setpoint_utime, s.holding = target, newest.utime, False
            self.last_command_wall = time.monotonic()
            taken = True
        return taken


class ServoRobot:
    """The built simulated robot of the servo level (``MakeServoRobot``).

    Attributes:
        diagram: Its Diagram.
        bridge: Its ``ServoRobotBridge``.
        plant, robot: The plant and the robot's model instance.
        start: The ball centre's starting position, m.
    """

    def __init__(self, diagram, bridge, plant, robot, start):
        self.diagram, self.bridge, self.plant, self.robot = diagram, bridge, plant, robot
        self.start = start

    def SetStart(self, context, position=None):
        """Set a simulation's root ``context`` to the robot at rest at
        ``position`` (default ``start``), held there by its servo, with the
        carriage's weight carried by the feed-forward."""
        from diagrams.probing import gravity_feedforward

        p = self.start if position is None else np.asarray(position, dtype=float)
        self.diagram.GetInputPort("robot.feedforward_force").FixValue(
            context, gravity_feedforward(self.plant, self.robot)
        )
        self.plant.SetPositions(self.plant.GetMyMutableContextFromRoot(context), self.robot, p)
        bridge_context = self.bridge.GetMyMutableContextFromRoot(context)
        self.bridge.SetSetpoint(bridge_context, p)


def MakeServoRobot(scenario, mesh, lcm, clock="lockstep", idle_timeout_s=None):
    """The simulated robot of the servo level: the plant with the scenario's
    tissue and sensors, its joint servo driven by a ``ServoRobotBridge``.

    Returns:
        ServoRobot.
    """
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder

    from diagrams.probing import safe_height
    from models.world import populate_world
    from systems.sensors import AddProbeSensors

    h = scenario.plant_config.time_step
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(scenario.plant_config, builder)
    robot, _ = populate_world(plant, scenario, mesh)
    plant.Finalize()
    wrench, position, _ = AddProbeSensors(builder, plant, robot, scenario.sensor)
    start = np.array([0.0, 0.0, safe_height(scenario, mesh)])
    bridge = builder.AddNamedSystem(
        "servo_bridge", ServoRobotBridge(lcm, h, start, clock, idle_timeout_s)
    )
    builder.Connect(wrench, bridge.GetInputPort("wrench"))
    builder.Connect(position, bridge.GetInputPort("position"))
    builder.Connect(
        bridge.GetOutputPort("desired_state"), plant.get_desired_state_input_port(robot)
    )
    builder.ExportInput(plant.get_actuation_input_port(robot), "robot.feedforward_force")
    diagram = builder.Build()
    diagram.set_name("servo_robot_sim")
    return ServoRobot(diagram, bridge, plant, robot, start)


def serve_servo_level(
    scenario,
    seed=0,
    lcm_url=None,
    idle_timeout_s=None,
    organ_C=None,
    log=None,
    lcm=None,
    clock="lockstep",
):
    """Serve the servo level from the simulated robot until no command has
    come for ``idle_timeout_s`` (None: never; before the first command it
    waits at least 300 s, while the station builds).

    Args:
        scenario, seed, lcm_url, organ_C, log: As for ``serve_probe_level``.
        idle_timeout_s: Stop after this long (wall time) without a command.
        lcm: A bus to use instead of ``lcm_url``'s.
        clock: "lockstep" (one step per command; the station's
            ``hardware.clock`` must say so too) or "wall" (the plant held
            to the wall clock, as a real robot).

    Returns:
        The simulated time served, s.
    """
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator

    from diagrams.station import SeededScenario
    from models.scenarios import organ_mesh

    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    scenario = SeededScenario(scenario, seed)
    lcm = lcm or DrakeLcm(_bus(scenario, lcm_url))
    sim_robot = MakeServoRobot(scenario, mesh, lcm, clock, idle_timeout_s)
    bridge = sim_robot.bridge
    simulator = Simulator(sim_robot.diagram)
    context = simulator.get_mutable_context()
    sim_robot.SetStart(context)
    simulator.Initialize()
    if log is not None:
        print(f"robot-sim: servo level ready ({clock} clock)", file=log, flush=True)
    t_start = time.monotonic()
    while not bridge.stopped:
        simulator.AdvanceTo(context.get_time() + 0.25)
        if clock == "wall" and _idle_too_long(idle_timeout_s, bridge.last_command_wall, t_start):
            break
    if log is not None:
        wall = time.monotonic() - t_start
        text = f"robot-sim: served {context.get_time():.1f} s of simulated time in {wall:.1f} s"
        if bridge.pacer is not None:
            lags = 1e3 * np.asarray(bridge.pacer.lags)
            text += (
                f"; lag behind the wall clock median {np.median(lags):.2f} ms, max "
                f"{lags.max():.1f} ms, {bridge.pacer.overruns} overruns"
            )
        print(f"{text}; {bridge.rejected} setpoints left out", file=log, flush=True)
    return context.get_time()


def main_robot_sim(args):
    """``palpate robot-sim``: serve the scenario's robot at a level until stopped."""
    from models.scenarios import load_scenario

    scenario = load_scenario(args.scenario)
    print(
        f"robot-sim: {args.scenario} seed {args.seed}, {args.level} level on "
        f"{args.lcm_url or scenario.hardware.lcm_url}",
        file=sys.stderr,
        flush=True,
    )
    if args.level == "servo":
        serve_servo_level(
            scenario,
            seed=args.seed,
            lcm_url=args.lcm_url,
            idle_timeout_s=args.idle_timeout,
            log=sys.stderr,
            clock=args.clock,
        )
        return 0
    n = serve_probe_level(
        scenario,
        seed=args.seed,
        lcm_url=args.lcm_url,
        max_probes=args.max_probes,
        idle_timeout_s=args.idle_timeout,
        log=sys.stderr,
    )
    print(f"robot-sim: {n} probes answered", file=sys.stderr)
    return 0
