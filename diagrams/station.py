"""The palpation station: the probing world with the estimator choosing the targets.

``MakePalpationStation(scenario)`` wires, in one DiagramBuilder, the probing
of the scenario's tissue, the PalpationEstimator (GP, strategy, CMU) and a
probe-log writer. Two fidelities probe the same tissue with the same sensor:

- ``dynamic`` (the reference): the plant and scene graph with the tissue, the
  force/torque and position sensors, the hybrid force controller and the
  probe sequencer, simulated step by step;
- ``quasistatic`` (for fast sweeps): a ``QuasistaticProber`` that answers
  each target by posed contact queries on the same tissue, one probe per
  update event.

The simulation ends when the probe budget is spent (a monitor).
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder, EventStatus

from diagrams.probing import (
    AddPlanAndLogger,
    AddProcedure,
    ExportStationPorts,
    MakeProbingDiagram,
    ProbeRecordLogger,
    run_probes,
    scenario_probing_config,
    simulate_until_budget,
)
from diagrams.static_probe import StaticProbe
from models.cad import cad_model
from models.features import top_surface
from models.scenarios import X_WC, organ_mesh, realize_pose
from models.world import populate_world
from systems.estimation.constants import FIDELITIES
from systems.estimation.domain import RegionOfInterest
from systems.estimation.surface import SurfaceModel
from systems.estimator import PalpationEstimator
from systems.quasistatic import QuasistaticProber

# The quasistatic prober's simulated time per probe, and the estimator's
# period (it must see every record: at least two updates per probe).
QUASISTATIC_PERIOD_S = 0.05
ESTIMATOR_PERIOD_S = 0.01


@dataclass
class PalpationStation:
    """The built station and the handles a caller needs.

    Attributes:
        diagram: The Diagram.
        fidelity: "dynamic", "quasistatic", or "hardware" (a real robot's).
        scenario: The Scenario.
        organ_C: The organ mesh in its CAD frame C (trimesh, m).
        estimator: The PalpationEstimator.
        logger: The ProbeRecordLogger (its ``records``, ``on_record``).
        prober: The system that probes: the ProbeSequencer, the
            QuasistaticProber, or the LcmProbeClient.
        probing: The dynamic fidelity's ProbingDiagram (None otherwise).
        static_probe: The posed-query probe of the quasistatic fidelity
            (None otherwise); ``scenario_ground_truth`` can reuse it.
        meshcat: The Meshcat the diagram publishes to, or None.
    """

    diagram: object
    fidelity: str
    scenario: object
    organ_C: object
    estimator: PalpationEstimator
    logger: ProbeRecordLogger
    prober: object
    probing: object = None
    static_probe: object = None
    meshcat: object = None
    extra: dict = field(default_factory=dict)


def MakePalpationStation(
    scenario,
    fidelity="dynamic",
    strategy=None,
    seed=0,
    log_path=None,
    meshcat=None,
    organ_C=None,
    config=None,
    publish_period=0.1,
    deformation=None,
    static_probe=None,
    registration=None,
    hardware=False,
    lcm=None,
):
    """Build the station for a scenario.

    The estimator's settings are the scenario's ``estimator``, the probing
    procedure its ``probing``; ``strategy``, ``deformation``,
    ``registration`` and ``config`` override them. Its signals are exported
    as ``<subsystem>.<signal>`` (``prober.probes_done``, ``estimator.X_CR``,
    ``logger.records``, ...).

    Args:
        scenario: A ``Scenario``.
        fidelity: "dynamic", "quasistatic", or "hardware" (as ``hardware``).
        strategy: The estimator's strategy name (None: the scenario's).
        seed: Seed of the strategy's random choices and of the true pose
            when the scenario gives it as a distribution; it also shifts
            the sensor noise's seed (the scenario's own seed plus this), so
            that on a noisy scenario each seed draws its own noise and
            seed 0 draws the scenario's.
        log_path: The probe log, written as probes finish.
        meshcat: A Meshcat to draw the world on (the dynamic fidelity also
            draws the contact forces and pressure), or None.
        organ_C: The organ mesh, if already made.
        config: A ``ProbingConfig`` (default: the scenario's ``probing``).
        publish_period: Meshcat's publish period in simulated time, s.
        deformation: The CMU's depth model, "affine" or the paper's
            "linear" (None: the scenario's).
        static_probe: The quasistatic fidelity's ``StaticProbe`` of this
            scenario, if already made (it keeps no state between queries).
        registration: "robust" or the paper's "cmu" (None: the scenario's).
        hardware: Build the station for a real robot instead of the plant,
            on the scenario's ``hardware`` bus, at its ``hardware.level``:
            at the probe level the prober is an ``LcmProbeClient`` (the
            robot, or ``palpate robot-sim``, carries out the probes); at
            the servo level the sequencer and the force controller run here
            on the robot's measured pose and wrench (``LcmServoInterface``).
            The estimator and the logger are the same, and the station's
            fidelity is "hardware".
        lcm: The ``DrakeLcmInterface`` to use with ``hardware`` (None: a
            ``DrakeLcm`` on the scenario's ``hardware.lcm``, a
            ``DrakeLcmParams``).

    Returns:
        PalpationStation.

    Raises:
        ValueError: for an unknown fidelity.
    """
    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    scenario = SeededScenario(scenario, seed)
    overrides = {
        k: v
        for k, v in (
            ("strategy", strategy),
            ("deformation", deformation),
            ("registration", registration),
        )
        if v is not None
    }
    estimator = PalpationEstimator(
        RegionOfInterest(scenario.roi_xy_m),
        # The estimator knows the organ only by its CAD model (models.cad).
        surface=SurfaceModel(cad_model(mesh, scenario.cad, seed)),
        config=dataclasses.replace(scenario.estimator, **overrides),
        seed=seed,
        n_initial=scenario.n_initial,
        period=ESTIMATOR_PERIOD_S,
        probe_radius=scenario.probe.radius_m,
    )
    if hardware or fidelity == "hardware":
        return _make_hardware(scenario, mesh, estimator, log_path, lcm, config, meshcat)
    return MakeProbingStation(
        scenario,
        estimator,
        fidelity,
        log_path,
        meshcat,
        mesh,
        config,
        publish_period,
        static_probe,
    )


def SeededScenario(scenario, seed):
    """The scenario as a session of ``seed`` runs it: a true pose given as a
    distribution drawn for the seed, the sensor noise's seed shifted by it
    (``MakePalpationStation``; the simulated robot draws the same)."""
    scenario = realize_pose(scenario, seed)
    sensor = dataclasses.replace(scenario.sensor, seed=scenario.sensor.seed + int(seed))
    return dataclasses.replace(scenario, sensor=sensor)


def MakeProbingStation(
    scenario,
    targets,
    fidelity="dynamic",
    log_path=None,
    meshcat=None,
    organ_C=None,
    config=None,
    publish_period=0.1,
    static_probe=None,
):
    """The station's probing in either fidelity, with targets from a list or a system.

    Args:
        scenario: A ``Scenario``.
        targets: (k, 2) targets (x, y) in the world, m (a fixed plan, e.g.
            to compare the fidelities at the same points), or a target
            system such as the PalpationEstimator (see
            ``diagrams.probing.MakeProbingDiagram``).
        fidelity, log_path, meshcat, organ_C, config, publish_period,
            static_probe: As for ``MakePalpationStation``.

    Returns:
        PalpationStation (its ``estimator`` is None for a target list).
    """
    if fidelity not in FIDELITIES:
        raise ValueError(f"unknown fidelity {fidelity!r}: use one of {', '.join(FIDELITIES)}")
    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    estimator = targets if isinstance(targets, PalpationEstimator) else None
    if fidelity == "dynamic":
        probing = MakeProbingDiagram(
            scenario,
            targets,
            config=config,
            log_path=log_path,
            organ_C=mesh,
            name="palpation_station",
            meshcat=meshcat,
            publish_period=publish_period,
        )
        return PalpationStation(
            probing.diagram,
            fidelity,
            scenario,
            mesh,
            estimator,
            probing.logger,
            probing.sequencer,
            probing=probing,
            meshcat=meshcat,
            extra=probing.extra,  # one dict: run_probes writes its timings there
        )
    return _make_quasistatic(
        scenario, mesh, targets, estimator, config, log_path, meshcat, static_probe
    )


def QuasistaticScenarioProber(scenario, mesh, config=None, probe=None, meshcat=None):
    """The quasistatic fidelity's prober of a scenario (drawn pose and sensor
    seed as given): its ``QuasistaticProber``, the ``StaticProbe`` it poses
    and the ``ProbingConfig`` it follows. The station and the simulated
    robot (``diagrams.robot_sim``) probe with the same one."""
    if probe is None:
        probe = StaticProbe(
            lambda plant: populate_world(plant, scenario, mesh),
            scenario.probe.radius_m,
            meshcat=meshcat,
        )
    config = scenario_probing_config(scenario, mesh, config)
    h = scenario.plant_config.time_step
    mesh_W = mesh.copy().apply_transform(X_WC(scenario))
    r = scenario.probe.radius_m

    def start_height(x, y):
        # Just above the organ's top under the target: the descent's free
        # part is not worth posing millimetre by millimetre.
        point, _ = top_surface(mesh_W, np.array([[x, y]]), missing="nan")
        return point[0, 2] + r + 2e-3

    prober = QuasistaticProber(
        probe,
        config,
        r,
        period=QUASISTATIC_PERIOD_S,
        sensor=scenario.sensor,
        start_height=start_height,
        sample_period=max(h, 2e-3),
    )
    return prober, probe, config


def _station_diagram(prober, targets, log_path, name, add=None):
    """A station's diagram around a prober with the quasistatic prober's ports
    (one probe per update): the targets' source and the logger wired to it,
    the signals exported; ``add(builder)`` adds more. Returns (diagram, the
    target system, the logger)."""
    builder = DiagramBuilder()
    builder.AddNamedSystem("prober", prober)
    plan, logger = AddPlanAndLogger(builder, prober, targets, ESTIMATOR_PERIOD_S, log_path)
    ExportStationPorts(builder, prober, plan, logger)
    if add is not None:
        add(builder)
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram, plan, logger


def _make_quasistatic(scenario, mesh, targets, estimator, config, log_path, meshcat, probe):
    prober, probe, config = QuasistaticScenarioProber(scenario, mesh, config, probe, meshcat)
    diagram, plan, logger = _station_diagram(
        prober, targets, log_path, "palpation_station_quasistatic"
    )
    station = PalpationStation(
        diagram,
        "quasistatic",
        scenario,
        mesh,
        estimator,
        logger,
        prober,
        static_probe=probe,
        meshcat=meshcat,
    )
    station.extra["config"] = config
    station.extra["target_system"] = plan
    return station


def _make_hardware(scenario, mesh, estimator, log_path, lcm, config=None, meshcat=None):
    from pydrake.lcm import DrakeLcm

    from systems.hardware import LcmProbeClient

    hw = scenario.hardware.validate()
    if lcm is None:
        lcm = DrakeLcm(hw.lcm)
    if hw.level == "servo":
        return _make_servo(scenario, mesh, estimator, log_path, lcm, config, meshcat)
    prober = LcmProbeClient(
        lcm, QUASISTATIC_PERIOD_S, timeout_s=hw.timeout_s, probe_radius=scenario.probe.radius_m
    )

    def view(builder):
        if meshcat is not None:
            from diagrams.recording import AddRobotProbeView

            r = scenario.probe.radius_m
            AddRobotProbeView(builder, meshcat, r, record=prober.GetOutputPort("probe_record"))

    diagram, plan, logger = _station_diagram(
        prober, estimator, log_path, "palpation_station_hardware", add=view
    )
    station = PalpationStation(diagram, "hardware", scenario, mesh, estimator, logger, prober)
    station.extra["lcm"] = lcm  # the bus outlives the build
    station.extra["target_system"] = plan
    return station


def _make_servo(scenario, mesh, estimator, log_path, lcm, config=None, meshcat=None):
    """The servo level's station: the sequencer and the force controller on
    the robot's measured pose and wrench over LCM (``LcmServoInterface``).
    ``estimator`` is the PalpationEstimator or, as for ``MakeProbingStation``,
    a target list (tests)."""
    from systems.servo import LcmServoInterface

    hw = scenario.hardware
    config = scenario_probing_config(scenario, mesh, config)
    builder = DiagramBuilder()
    link = builder.AddNamedSystem(
        "robot_link",
        LcmServoInterface(
            lcm,
            period=scenario.plant_config.time_step,
            stale_s=hw.stale_limit_s(),
            force_limit_N=config.force_limit_N,
            timeout_s=hw.timeout_s,
            clock=hw.clock,
            max_speed=config.move_speed_m_per_s,
        ),
    )
    controller, sequencer, plan, logger = AddProcedure(
        builder,
        scenario,
        config,
        estimator,
        link.GetOutputPort("wrench"),
        link.GetOutputPort("position"),
        log_path,
    )
    builder.Connect(link.GetOutputPort("link_fault"), sequencer.GetInputPort("link_fault"))
    builder.Connect(controller.GetOutputPort("desired_state"), link.GetInputPort("desired_state"))
    if meshcat is not None:
        from diagrams.recording import AddRobotProbeView

        r = scenario.probe.radius_m
        AddRobotProbeView(builder, meshcat, r, position=link.GetOutputPort("position"))
    ExportStationPorts(builder, sequencer, plan, logger)
    diagram = builder.Build()
    diagram.set_name("palpation_station_hardware_servo")
    estimator = estimator if isinstance(estimator, PalpationEstimator) else None
    station = PalpationStation(diagram, "hardware", scenario, mesh, estimator, logger, sequencer)
    station.extra.update(
        lcm=lcm, target_system=plan, level="servo", link=link, controller=controller, config=config
    )
    return station


@dataclass
class Checkpoint:
    """What a resumed session needs beside its probe log, after one probe.

    Attributes:
        probe_id: The probe it follows.
        time_s: The simulated time when its record was logged, s (the
            resumed simulation starts there).
        noise_state: The quasistatic prober's noise generator state
            (``QuasistaticProber.GetNoiseState``), or None (the dynamic
            fidelity's sensors draw afresh).
        rows: The rows its record takes in the probe log (a resumed
            session's log whose last probe has fewer was cut off while it
            was written); None: not recorded (an older checkpoint).
    """

    probe_id: int
    time_s: float
    noise_state: dict = None
    rows: int = None

    def to_dict(self):
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data):
        rows = data.get("rows")
        return cls(
            int(data["probe_id"]),
            float(data["time_s"]),
            data.get("noise_state"),
            None if rows is None else int(rows),
        )


def RunPalpation(station, n_probes, on_record=None, on_checkpoint=None, resume=None):
    """Simulate the station until ``n_probes`` probes are done.

    Args:
        station: A PalpationStation.
        n_probes: The probe budget (a resumed session's included).
        on_record: Called with (record, the simulator's root context) as
            each probe is logged.
        on_checkpoint: Called with a ``Checkpoint`` just before each probe
            is logged (so a log never holds a probe without one).
        resume: (records, Checkpoint after the last of them, or None) of a
            session to continue: the estimator rebuilt from the records
            (``PalpationEstimator.SetRecords``), the prober and the logger
            set to after them, the simulation started at the checkpoint's
            time. In the quasistatic fidelity, with the checkpoint, the
            session then goes on exactly as it would have uninterrupted.

    Returns:
        (records, the estimator's final estimate dict (None without an
        estimator; its registration from ``PalpationLoop.final_registration``,
        the running one in its ``loop``), simulator).
    """
    if on_record is None:
        station.logger.on_record = None
    else:
        station.logger.on_record = lambda record, _: on_record(
            record, station.extra["root_context"]
        )
    station.logger.before_write = None
    if on_checkpoint is not None:
        station.logger.before_write = lambda record, _: on_checkpoint(_checkpoint(station, record))
    prepare = None if resume is None else lambda context: _resume(station, context, *resume)
    if station.fidelity == "dynamic":
        records, simulator = run_probes(station.probing, n_probes, prepare=prepare)
    elif station.extra.get("level") == "servo":
        records, simulator = _run_servo(station, n_probes, prepare)
    else:
        # A probe per prober period, and an extra period where a probe
        # waits for its predecessor's record to be taken in.
        records, simulator = simulate_until_budget(
            station.diagram,
            station.logger,
            station.extra,
            n_probes,
            lambda remaining: 2 * (remaining + 2) * QUASISTATIC_PERIOD_S,
            prepare=prepare,
        )
    estimate = None
    if station.estimator is not None:
        estimate = dict(
            station.diagram.GetOutputPort("estimator.estimate").Eval(simulator.get_context())
        )
        # The session's answer: the full multi-start on every record (the
        # running estimate, in the loop, may only be tracked).
        estimate["registration"], estimate["registration_error"] = estimate[
            "loop"
        ].final_registration()
    return records, estimate, simulator


def _run_servo(station, n_probes, prepare):
    """Simulate the servo level's station in wall time until the budget is
    spent or the robot's link is lost (``station.extra["link_lost"]`` says
    why; the records so far are logged)."""
    link, controller = station.extra["link"], station.extra["controller"]
    station.extra["link_lost"] = ""

    def setup(context):
        # The controller starts where the robot is (RobotLinkError if none).
        p = link.WaitForRobot(link.GetMyMutableContextFromRoot(context))
        controller.set_position(controller.GetMyMutableContextFromRoot(context), p)

    def monitor(budget):
        def check(root):
            lost = link.lost(link.GetMyContextFromRoot(root))
            if lost:
                station.extra["link_lost"] = lost
                return EventStatus.ReachedTermination(station.diagram, lost)
            return budget(root)

        return check

    limit = station.extra["config"].time_limit_s + 2.0
    return simulate_until_budget(
        station.diagram,
        station.logger,
        station.extra,
        n_probes,
        lambda remaining: remaining * limit,
        setup=setup,
        prepare=prepare,
        monitor=monitor,
    )


def _checkpoint(station, record):
    root = station.extra["root_context"]
    noise = None
    if station.fidelity == "quasistatic":
        noise = station.prober.GetNoiseState(station.prober.GetMyContextFromRoot(root))
    return Checkpoint(record.probe_id, root.get_time(), noise, max(record.n_samples, 1))


def _resume(station, context, records, checkpoint):
    """Set a new simulation's ``context`` to after a session's ``records``."""
    records = list(records)
    if checkpoint is not None:
        if records and checkpoint.probe_id != records[-1].probe_id:
            raise ValueError(
                f"the checkpoint follows probe {checkpoint.probe_id}, the log ends with "
                f"probe {records[-1].probe_id}"
            )
        context.SetTime(checkpoint.time_s)
    elif records:
        times = records[-1].times
        context.SetTime(float(np.nanmax(times)) if np.any(np.isfinite(times)) else 0.0)
    noise = None if checkpoint is None else checkpoint.noise_state
    prober = station.prober
    prober.SetResumeState(prober.GetMyMutableContextFromRoot(context), records, noise)
    station.logger.SetRecords(station.logger.GetMyMutableContextFromRoot(context), records)
    if station.estimator is not None:
        station.extra["replay_s"] = station.estimator.SetRecords(
            station.estimator.GetMyMutableContextFromRoot(context), records
        )


__all__ = [
    "Checkpoint",
    "FIDELITIES",
    "MakePalpationStation",
    "MakeProbingStation",
    "PalpationStation",
    "QuasistaticScenarioProber",
    "RunPalpation",
    "SeededScenario",
]
