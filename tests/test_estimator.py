"""The estimator system: the estimation core driven by probe-record events."""

import numpy as np
import pytest
from pydrake.common.value import Value
from pydrake.systems.analysis import Simulator

from systems.estimation.loop import EstimatorConfig
from systems.estimation.metrics import registration_rms
from systems.estimation.synthetic import (
    PAPER_X_CR,
    artery_stiffness,
    roi_over_apex,
    simulate_probes,
)
from systems.estimator import PalpationEstimator


def drive(estimator, surface, n, seed=0, simulator=None):
    """Answer the estimator's targets with synthetic probes; return the targets."""
    if simulator is None:
        simulator = Simulator(estimator)
        simulator.Initialize()
    context = simulator.get_mutable_context()
    rng = np.random.default_rng(seed)
    targets = []
    start = int(estimator.GetOutputPort("probes_observed").Eval(context)[0])
    for k in range(start, start + n):
        target = estimator.GetOutputPort("target").Eval(context).copy()
        targets.append(target[:2])
        (record,) = simulate_probes(
            surface, PAPER_X_CR, target[None, :2], artery_stiffness, rng=rng, first_id=k
        )
        estimator.GetInputPort("probe_record").FixValue(context, Value(record))
        estimator.GetInputPort("probes_done").FixValue(context, [k + 1])
        simulator.AdvanceTo(context.get_time() + 0.015)  # one 10 ms update
    return np.array(targets), simulator


@pytest.fixture(scope="module")
def roi():
    return roi_over_apex(PAPER_X_CR)


def test_initial_design_first_then_the_strategy(phantom, roi):
    estimator = PalpationEstimator(
        roi, surface=phantom, config=EstimatorConfig(strategy="ei"), seed=3
    )
    targets, simulator = drive(estimator, phantom, 30)
    design = roi.initial_design()
    np.testing.assert_allclose(targets[:19], design, atol=1e-12)
    context = simulator.get_context()
    assert estimator.GetOutputPort("probes_observed").Eval(context)[0] == 30
    estimate = estimator.GetOutputPort("estimate").Eval(context)
    assert estimate["planner"].gp.n_samples_ == 30
    # Noise-free probes register the organ: the CMU ran inside the system.
    X_CR = estimator.GetOutputPort("X_CR").Eval(context).reshape(4, 4)
    points = np.vstack([r.positions for r in estimate["records"]])
    assert registration_rms(X_CR, PAPER_X_CR, points) < 0.2e-3


def test_state_is_reproducible_and_clones_do_not_share(phantom, roi):
    a, sim_a = drive(PalpationEstimator(roi, surface=None, seed=5), phantom, 26)
    estimator = PalpationEstimator(roi, surface=None, seed=5)
    b, sim_b = drive(estimator, phantom, 26)
    np.testing.assert_array_equal(a, b)  # the same seed, the same probes
    # A clone of the context evolves on its own: updating the original does
    # not change the clone's GP (the state is copied on write).
    clone = sim_b.get_context().Clone()
    before = estimator.GetOutputPort("estimate").Eval(clone)["planner"].gp.n_samples_
    drive(estimator, phantom, 3, seed=9, simulator=sim_b)
    after_original = estimator.GetOutputPort("estimate").Eval(sim_b.get_context())
    assert after_original["planner"].gp.n_samples_ == before + 3
    assert estimator.GetOutputPort("estimate").Eval(clone)["planner"].gp.n_samples_ == before


def test_no_new_record_changes_nothing(phantom, roi):
    estimator = PalpationEstimator(roi, surface=None)
    simulator = Simulator(estimator)
    context = simulator.get_mutable_context()
    estimator.GetInputPort("probe_record").FixValue(context, Value(None))
    estimator.GetInputPort("probes_done").FixValue(context, [0])
    first = estimator.GetOutputPort("target").Eval(context).copy()
    simulator.AdvanceTo(1.0)  # 100 updates, no probe
    np.testing.assert_array_equal(estimator.GetOutputPort("target").Eval(context), first)
    assert estimator.GetOutputPort("probes_observed").Eval(context)[0] == 0
