"""The palpation station: the probing world with the estimator choosing the targets.

``MakePalpationStation(scenario)`` wires, in one DiagramBuilder, the plant and
scene graph with the scenario's tissue, the force/torque and position
sensors, the hybrid force controller, the probe sequencer, the
PalpationEstimator (GP, strategy, CMU) and a probe-log writer. The
simulation ends when the probe budget is spent (a monitor).
"""

from diagrams.probing import MakeProbingDiagram, run_probes
from models.scenarios import organ_mesh
from systems.estimation.domain import RegionOfInterest
from systems.estimation.registration import SurfaceModel
from systems.estimator import PalpationEstimator


def MakePalpationStation(
    scenario, strategy="ei", seed=0, log_path=None, meshcat=None, organ_C=None, config=None
):
    """Build the station for a scenario.

    Args:
        scenario: A ``Scenario``.
        strategy: The estimator's strategy name.
        seed: Seed of the strategy.
        log_path: The probe log, written as probes finish.
        meshcat: Reserved for the recording (not wired yet).
        organ_C: The organ mesh, if already made.
        config: A ``ProbingConfig`` (default: the paper's procedure).

    Returns:
        ProbingDiagram whose target system is the PalpationEstimator.
    """
    mesh = organ_mesh(scenario) if organ_C is None else organ_C
    estimator = PalpationEstimator(
        RegionOfInterest(scenario.roi_xy_m),
        surface=SurfaceModel(mesh),
        strategy=strategy,
        seed=seed,
        n_initial=scenario.n_initial,
    )
    return MakeProbingDiagram(
        scenario,
        estimator,
        config=config,
        log_path=log_path,
        organ_C=mesh,
        name="palpation_station",
    )


def RunPalpation(station, n_probes, on_record=None):
    """Simulate the station until ``n_probes`` probes are done.

    Returns:
        (records, the estimator's final estimate dict, simulator).
    """
    station.logger.on_record = on_record
    records, simulator = run_probes(station, n_probes)
    estimator = station.extra["target_system"]
    estimate = estimator.GetOutputPort("estimate").Eval(
        estimator.GetMyContextFromRoot(simulator.get_context())
    )
    return records, estimate, simulator


__all__ = ["MakePalpationStation", "RunPalpation"]
