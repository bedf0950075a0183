"""A probing diagram: the world, the sensors, the controller and the sequencer.

Used by the probe-cycle benchmark and the tests, with targets from a fixed
list; the palpation station puts the estimator in the list's place.
"""

import time
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.common.value import Value
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem

from models.scenarios import X_WC, organ_mesh
from models.world import populate_world
from systems.control import HybridForceController
from systems.estimation.probe_log import ProbeLogWriter
from systems.procedure import ProbingConfig
from systems.sensors import AddProbeSensors
from systems.sequencer import ProbeSequencer


class TargetList(LeafSystem):
    """The targets of a fixed plan: target k while k probes are done.

    Ports: probes_done (1) -> target (3), probes_observed (1) (a list takes
    each record in at once: it is probes_done).
    """

    def __init__(self, targets):
        super().__init__()
        self._targets = np.atleast_2d(np.asarray(targets, dtype=float))
        if self._targets.shape[1] == 2:
            self._targets = np.column_stack([self._targets, np.zeros(len(self._targets))])
        self._done = self.DeclareVectorInputPort("probes_done", 1)
        self.DeclareVectorOutputPort("target", BasicVector(3), self.CalcTarget)
        self.DeclareVectorOutputPort(
            "probes_observed",
            BasicVector(1),
            lambda context, output: output.SetFromVector(self._done.Eval(context)),
        )

    def CalcTarget(self, context, output):
        k = int(self._done.Eval(context)[0])
        output.SetFromVector(self._targets[min(k, len(self._targets) - 1)])


class _Records(tuple):
    """The logged records: immutable, so a copied context shares them."""

    def __deepcopy__(self, memo):
        return self


class ProbeRecordLogger(LeafSystem):
    """Collects each finished ProbeRecord in its state and appends it to a probe log.

    Its periodic update keeps the prober's record in the logger's abstract
    state when the count of finished probes has grown (so every simulation
    of the diagram has its own log, and a cloned context its own copy); its
    publish then writes the new records to ``log_path`` (flushed to disk
    per probe) and calls ``on_record``. A log file belongs to one
    simulation: a second simulation of the same diagram with a log path is
    refused when it logs its first record (build a new station for it).

    Ports (inputs):
        probe_record (abstract), probes_done (1).

    Ports (outputs):
        records (abstract): the tuple of records so far.
        records_logged (1): how many.
    """

    def __init__(self, period=1e-3, log_path=None):
        super().__init__()
        self._record = self.DeclareAbstractInputPort("probe_record", Value(object()))
        self._done = self.DeclareVectorInputPort("probes_done", 1)
        self._state = self.DeclareAbstractState(Value(_Records()))
        self.on_record = None  # called with (record, context) as each record is written
        # Called with (record, context) just before a record is written: a
        # resumable session saves what the log does not hold (the prober's
        # noise state) there, so a log never holds a probe it cannot resume after.
        self.before_write = None
        self._log_path = log_path
        # Opened at the first record: a new session's log must not exist yet
        # (ProbeLogWriter refuses to mix logs), a resumed one's is appended to.
        self._writer = None
        self._resumed = False
        self._written = 0
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self.Collect)
        self.DeclarePeriodicPublishEvent(period, 0.0, self.Write)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort(
            "records",
            lambda: Value(_Records()),
            lambda context, out: out.set_value(self._records(context)),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "records_logged",
            BasicVector(1),
            lambda context, out: out.SetFromVector([len(self._records(context))]),
            prerequisites_of_calc=ticket,
        )

    def _records(self, context):
        return context.get_abstract_state(self._state).get_value()

    def Collect(self, context, state):
        done = int(self._done.Eval(context)[0])
        records = self._records(context)
        if done > len(records):
            record = self._record.Eval(context)
            state.get_mutable_abstract_state(self._state).set_value(_Records((*records, record)))

    def Write(self, context):
        records = self._records(context)
        if len(records) < self._written:  # another simulation of this diagram
            if self._log_path is not None:
                raise RuntimeError(
                    f"the probe log {self._log_path} holds another simulation's records: "
                    "build a new station (with its own log_path) for each simulation"
                )
            self._written = 0
        for record in records[self._written :]:
            if self.before_write is not None:
                self.before_write(record, context)
            if self._log_path is not None:
                if self._writer is None:
                    self._writer = ProbeLogWriter(self._log_path, append=self._resumed)
                self._writer.write(record)
            if self.on_record is not None:
                self.on_record(record, context)
        self._written = len(records)
        return EventStatus.Succeeded()

    def SetRecords(self, context, records):
        """Set the logger's state in ``context`` to a resumed session's
        ``records``, already in its log: the log is appended to from the
        next record on, and ``records`` reports them all."""
        self._resumed = True
        context.get_mutable_abstract_state(self._state).set_value(_Records(records))
        self._written = len(records)

    def records(self, root_context):
        """The records logged in a simulation, from its root context."""
        return list(self._records(self.GetMyContextFromRoot(root_context)))

    def close(self):
        if self._writer is not None:
            self._writer.close()
            self._writer = None


@dataclass
class ProbingDiagram:
    """The built diagram and the handles a caller needs."""

    diagram: object
    plant: object
    robot: object
    tissue: object
    controller: HybridForceController
    sequencer: ProbeSequencer
    logger: ProbeRecordLogger
    config: ProbingConfig
    extra: dict = field(default_factory=dict)


def safe_height(scenario, mesh_C):
    """A z in the world clear of the organ over the ROI: its highest point there,
    the ball's radius and 5 mm. Free-space moves between targets in the ROI
    run at this height (targets outside it descend from there too)."""
    from models.features import top_surface
    from systems.estimation.domain import RegionOfInterest

    mesh_W = mesh_C.copy().apply_transform(X_WC(scenario))
    roi = RegionOfInterest(scenario.roi_xy_m)
    # A probe's radius around the ROI: the ball must clear the tissue beside it too.
    lo, hi = roi.bounds
    r = scenario.probe.radius_m
    xs, ys = np.meshgrid(
        np.linspace(lo[0] - r, hi[0] + r, 15), np.linspace(lo[1] - r, hi[1] + r, 15)
    )
    xy = np.column_stack([xs.ravel(), ys.ravel()])
    points, _ = top_surface(mesh_W, xy, missing="nan")  # NaN beside the organ
    return float(np.nanmax(points[:, 2]) + r + 5e-3)


def scenario_probing_config(scenario, mesh_C, config=None):
    """The probing procedure (default: the scenario's ``probing``) with the
    scenario's sensor range and noise, and a safe height above its organ
    unless one is set."""
    config = config or scenario.probing
    return replace(
        config,
        safe_height_m=(
            safe_height(scenario, mesh_C)
            if np.isnan(config.safe_height_m)
            else config.safe_height_m
        ),
        force_saturation_N=scenario.sensor.force_saturation_N,
        force_noise_N=scenario.sensor.force_noise_N,
        position_noise_m=scenario.sensor.position_noise_m,
    )


def AddPlanAndLogger(builder, prober, targets, logger_period, log_path):
    """Where the targets come from, and the probe-log writer, wired to a prober.

    Args:
        builder: The DiagramBuilder.
        prober: A system with ``target`` input and ``probe_record`` and
            ``probes_done`` outputs (the ProbeSequencer, the QuasistaticProber).
        targets: (k, 2) targets (x, y), m, for a TargetList; or a target
            system (named "estimator") with a ``probes_done`` input,
            optionally a ``probe_record`` input, and ``target`` and
            ``probes_observed`` outputs (the prober waits for the latter).
        logger_period: The logger's publish period, s.
        log_path: The probe log, or None.

    Returns:
        (the target system, the ProbeRecordLogger).
    """
    if isinstance(targets, LeafSystem):
        plan = builder.AddNamedSystem("estimator", targets)
    else:
        plan = builder.AddNamedSystem("targets", TargetList(targets))
    logger = builder.AddNamedSystem("logger", ProbeRecordLogger(logger_period, log_path))
    builder.Connect(prober.GetOutputPort("probes_done"), plan.GetInputPort("probes_done"))
    builder.Connect(plan.GetOutputPort("probes_observed"), prober.GetInputPort("probes_observed"))
    if plan.HasInputPort("probe_record"):
        builder.Connect(prober.GetOutputPort("probe_record"), plan.GetInputPort("probe_record"))
    for port in ("probe_record", "probes_done"):
        builder.Connect(prober.GetOutputPort(port), logger.GetInputPort(port))
    builder.Connect(plan.GetOutputPort("target"), prober.GetInputPort("target"))
    return plan, logger


def AddVisualization(builder, plant, scene_graph, meshcat, publish_period):
    """Meshcat drawings of the world (illustration geometry) and of the
    contact (force arrows, hydroelastic pressure) at ``publish_period``."""
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams
    from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams

    MeshcatVisualizer.AddToBuilder(
        builder, scene_graph, meshcat, MeshcatVisualizerParams(publish_period=publish_period)
    )
    ContactVisualizer.AddToBuilder(
        builder,
        plant,
        meshcat,
        ContactVisualizerParams(publish_period=publish_period, newtons_per_meter=100.0),
    )


def AddProcedure(builder, scenario, config, targets, wrench, position, log_path=None):
    """The paper's probing procedure on a robot's readings: the hybrid force
    controller, the probe sequencer, the targets' source and the probe log.

    Args:
        builder: The DiagramBuilder.
        scenario: A ``Scenario`` (its time step and probe radius).
        config: The ``ProbingConfig`` (``scenario_probing_config``'s).
        targets: As for ``MakeProbingDiagram``.
        wrench: The output port of the measured wrench on the tool (6).
        position: The output port of the measured ball centre (3).
        log_path: The probe log, or None.

    Returns:
        (controller, sequencer, target system, logger); the controller's
        ``desired_state`` is for the caller to connect (the plant's PD, or
        a robot's setpoint).
    """
    h = scenario.plant_config.time_step
    controller = builder.AddNamedSystem(
        "controller", HybridForceController(period=h, max_speed=config.move_speed_m_per_s)
    )
    # The sequencer decides at 500 Hz at most: at the 4 mm/s touch speed that
    # is 8 um per decision, and it halves its Python cost at h = 1 ms.
    sequencer = builder.AddNamedSystem(
        "sequencer", ProbeSequencer(config, scenario.probe.radius_m, period=max(h, 2e-3))
    )
    plan, logger = AddPlanAndLogger(builder, sequencer, targets, h, log_path)
    for name in ("mode", "position", "force_direction", "force"):
        builder.Connect(sequencer.GetOutputPort(name), controller.GetInputPort(name))
    builder.Connect(wrench, controller.GetInputPort("wrench"))
    builder.Connect(wrench, sequencer.GetInputPort("wrench"))
    builder.Connect(position, sequencer.GetInputPort("position"))
    return controller, sequencer, plan, logger


def MakeProbingDiagram(
    scenario,
    targets,
    config=None,
    log_path=None,
    organ_C=None,
    name="probing",
    meshcat=None,
    publish_period=0.1,
    faults=None,
):
    """The plant with the scenario's tissue, sensors, controller and sequencer.

    Args:
        scenario: A ``Scenario``.
        targets: (k, 2) target (x, y) in the world, m; or a target system
            (named "estimator" in the diagram) with a ``probes_done`` input,
            optionally a ``probe_record`` input, and a ``target`` output,
            such as the PalpationEstimator.
        config: ProbingConfig (default: the paper's procedure, with the
            scenario's sensor range and noise and a safe height above it).
        log_path: Probe log written as the probes finish.
        organ_C: The organ mesh, if already made.
        name: The diagram's name.
        meshcat: A Meshcat to draw the world and the contact on, or None.
        publish_period: Meshcat's publish period in simulated time, s.
        faults: Optional list of ``systems.faults.SensorFault``, injected
            between the sensors and the sequencer and controller (a
            ``SensorFaultInjector`` named "sensor_faults").

    Returns:
        ProbingDiagram.
    """
    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    h = scenario.plant_config.time_step
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    robot, tissue = populate_world(plant, scenario, mesh)
    plant.Finalize()
    if meshcat is not None:
        AddVisualization(builder, plant, scene_graph, meshcat, publish_period)
    config = scenario_probing_config(scenario, mesh, config)
    wrench, position, _ = AddProbeSensors(builder, plant, robot, scenario.sensor)
    if faults:
        from systems.faults import SensorFaultInjector

        injector = builder.AddNamedSystem("sensor_faults", SensorFaultInjector(faults, h))
        builder.Connect(wrench, injector.GetInputPort("wrench"))
        builder.Connect(position, injector.GetInputPort("position"))
        wrench, position = injector.GetOutputPort("wrench"), injector.GetOutputPort("position")
    controller, sequencer, plan, logger = AddProcedure(
        builder, scenario, config, targets, wrench, position, log_path
    )
    if faults:
        for name in ("phase", "probes_done"):
            builder.Connect(sequencer.GetOutputPort(name), injector.GetInputPort(name))
    builder.Connect(
        controller.GetOutputPort("desired_state"), plant.get_desired_state_input_port(robot)
    )
    builder.ExportInput(plant.get_actuation_input_port(robot), "robot.feedforward_force")
    ExportStationPorts(builder, sequencer, plan, logger)
    diagram = builder.Build()
    diagram.set_name(name)
    out = ProbingDiagram(diagram, plant, robot, tissue, controller, sequencer, logger, config)
    out.extra["target_system"] = plan
    out.extra["gravity_feedforward"] = gravity_feedforward(plant, robot)
    return out


def gravity_feedforward(plant, robot):
    """The joint forces (x, y, z) that carry the probe's moving carriage and tool, N."""
    weight = 9.81 * sum(
        plant.GetBodyByName(b, robot).default_mass() for b in ("z_carriage", "tool")
    )
    return np.array([0.0, 0.0, weight])


def ExportStationPorts(builder, prober, plan, logger):
    """Export the station's signals as ``<subsystem>.<signal>``, as Drake's
    hardware station does: the prober's, the target source's (the estimator
    or a target list) and the logger's."""
    plan_name = plan.get_name()
    ports = [
        (prober, "prober", ("probe_record", "probes_done")),
        (plan, plan_name, ("target", "probes_observed", "X_CR", "estimate")),
        (logger, "logger", ("records", "records_logged")),
    ]
    for system, name, signals in ports:
        for signal in signals:
            if system.HasOutputPort(signal):
                builder.ExportOutput(system.GetOutputPort(signal), f"{name}.{signal}")


def budget_monitor(diagram, n_probes):
    """A simulator monitor that ends the run once the probe budget is spent:
    ``n_probes`` probes done by the prober, logged by the logger and learned
    from by the target source (all read from the simulation's Context,
    through the station's exported ports)."""
    names = ("prober.probes_done", "logger.records_logged", "estimator.probes_observed")
    ports = [diagram.GetOutputPort(n) for n in names if diagram.HasOutputPort(n)]

    def monitor(context):
        if all(port.Eval(context)[0] >= n_probes for port in ports):
            return EventStatus.ReachedTermination(diagram, "probe budget spent")
        return EventStatus.Succeeded()

    return monitor


def run_probes(probing, n_probes, start=None, time_limit=None, prepare=None):
    """Simulate until ``n_probes`` probes are done (a monitor ends it).

    Args:
        probing: A ProbingDiagram.
        n_probes: Probes to finish.
        start: Initial ball centre p_WB (default: above the first target).
        time_limit: Simulated-time bound, s (default: the probes' limits),
            from the start.
        prepare: Optional callable given the root context before the
            simulator initializes (e.g. to set a resumed session's state
            and start time); ``n_probes`` counts the probes it set as done.

    Returns:
        (records, simulator); ``probing.extra`` gets ``setup_s`` (creating
        the simulator and its context: SceneGraph copies the tissue's
        hydroelastic geometry) and ``advance_s`` (the probing itself).
    """

    def setup(context):
        probing.diagram.GetInputPort("robot.feedforward_force").FixValue(
            context, probing.extra["gravity_feedforward"]
        )
        p = start
        if p is None:
            p = np.array([0.0, 0.0, probing.config.safe_height_m])
        plant_context = probing.plant.GetMyMutableContextFromRoot(context)
        probing.plant.SetPositions(plant_context, probing.robot, p)
        probing.controller.set_position(probing.controller.GetMyMutableContextFromRoot(context), p)

    return simulate_until_budget(
        probing.diagram,
        probing.logger,
        probing.extra,
        n_probes,
        lambda remaining: time_limit or remaining * (probing.config.time_limit_s + 2.0),
        setup=setup,
        prepare=prepare,
    )


def simulate_until_budget(
    diagram, logger, extra, n_probes, horizon, setup=None, prepare=None, monitor=None
):
    """Simulate a station's diagram until ``n_probes`` probes are logged.

    Args:
        diagram: The station's diagram (with ``budget_monitor``'s ports).
        logger: Its ProbeRecordLogger.
        extra: A dict that gets ``root_context``, ``setup_s`` (creating the
            simulator and its context) and ``advance_s`` (the probing).
        n_probes: The probe budget (a resumed session's included).
        horizon: ``horizon(remaining probes)``: the simulated time to allow, s.
        setup: Called with the root context first (initial positions, fixed
            inputs).
        prepare: Called with the root context next (a resumed session's state).
        monitor: ``monitor(budget)`` -> the simulator's monitor, wrapping the
            budget's (None: the budget's).

    Returns:
        (records, simulator).
    """
    t0 = time.perf_counter()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    extra["root_context"] = context
    if setup is not None:
        setup(context)
    if prepare is not None:
        prepare(context)
    remaining = max(n_probes - len(logger.records(context)), 0)
    budget = budget_monitor(diagram, n_probes)
    simulator.set_monitor(budget if monitor is None else monitor(budget))
    simulator.Initialize()
    t1 = time.perf_counter()
    simulator.AdvanceTo(context.get_time() + horizon(remaining))
    extra["setup_s"] = t1 - t0
    extra["advance_s"] = time.perf_counter() - t1
    logger.close()
    return logger.records(context), simulator
