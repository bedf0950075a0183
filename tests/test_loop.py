"""The palpation loop's strategy context and its GP hyperparameter schedule (no Drake)."""

import numpy as np
import pytest

from systems.estimation.loop import EstimatorConfig, PalpationLoop
from systems.estimation.synthetic import (
    PAPER_NOISE,
    PAPER_X_CR,
    artery_stiffness,
    roi_over_apex,
    simulate_probes,
)


def run(loop, surface, n, seed=0, noise=True, first_id=0):
    rng = np.random.default_rng(seed)
    for k in range(n):
        target = loop.next_target()
        (record,) = simulate_probes(
            surface,
            PAPER_X_CR,
            target[None],
            artery_stiffness,
            rng=rng,
            first_id=first_id + k,
            **(PAPER_NOISE if noise else {}),
        )
        loop.observe(record)
        yield loop


def test_ml_hyperparameters_are_refitted_on_their_schedule_only(phantom):
    config = EstimatorConfig(gp_hyperparameters="ml", gp_refit_from=10, gp_refit_every=10)
    loop = PalpationLoop(roi_over_apex(PAPER_X_CR), surface=None, config=config, seed=1)
    seen = []
    for step in run(loop, phantom, 45):
        gp = step.planner.gp
        seen.append((gp.n_samples_, gp.length_scale, gp.sigma_f, gp.alpha))
    changes = [n for (n, *a), (_, *b) in zip(seen[1:], seen[:-1], strict=True) if a != b]
    assert set(changes) <= {10, 20, 30, 40} and len(changes) >= 2
    # The artery is wider than the paper's 3 mm: the likelihood says so.
    assert seen[-1][1] > 3e-3
    fixed = PalpationLoop(roi_over_apex(PAPER_X_CR), surface=None, seed=1)
    for _ in run(fixed, phantom, 25):
        pass
    assert fixed.planner.gp.length_scale == 3e-3
    with pytest.raises(ValueError, match="gp_hyperparameters: 'map' is not one of fixed, ml"):
        EstimatorConfig(gp_hyperparameters="map").validate()


def test_the_loop_maps_log_stiffness_when_asked(phantom):
    config = EstimatorConfig(gp_output="log", gp_hyperparameters="ml")
    loop = PalpationLoop(roi_over_apex(PAPER_X_CR), surface=None, config=config, seed=1)
    for _ in run(loop, phantom, 25):
        pass
    gp = loop.planner.gp
    assert gp.output == "log"
    np.testing.assert_allclose(gp.latent_y_train_, np.log(gp.y_train_))
    mean, std = loop.stiffness_map()
    assert np.all(mean > 0) and np.all(std >= 0)
    with pytest.raises(ValueError, match="gp_output: 'ln' is not one of stiffness, log"):
        EstimatorConfig(gp_output="ln").validate()
    from systems.estimation.constants import gp_model

    assert gp_model("log_ml") == ("ml", "log")
    with pytest.raises(ValueError, match="GP 'lml' is not one of fixed, ml, log, log_ml"):
        gp_model("lml")


def test_the_pose_gain_comes_with_the_registration_and_is_zero_off_the_organ(phantom):
    roi = roi_over_apex(PAPER_X_CR)
    loop = PalpationLoop(roi, surface=phantom, config=EstimatorConfig(strategy="joint"))
    steps = run(loop, phantom, 30, noise=False)
    for _ in range(9):
        next(steps)
    assert loop.registration is None and loop._pose_gain() is None
    for _ in steps:
        pass
    gain = loop._pose_gain()
    inside = roi.grid(n=8)
    g = gain(np.vstack([inside, [[1.0, 1.0]]]))
    assert np.all(g[:-1] >= 0) and g[:-1].max() > 0 and g[-1] == 0


def test_the_session_answer_is_a_full_multi_start_not_the_tracked_pose(phantom):
    from systems.estimation.loop import distinct, is_usable
    from systems.estimation.metrics import registration_rms
    from systems.estimation.pose import rotation_z
    from systems.estimation.registration import register, rotation_about_point

    config = EstimatorConfig(register_from=10, reregister_every=20)
    loop = PalpationLoop(roi_over_apex(PAPER_X_CR), surface=phantom, config=config, seed=2)
    for _ in run(loop, phantom, 25, noise=False):
        pass
    # Probe 25 was tracked (one refinement); put the tracked pose in a wrong
    # basin, as a session's can be, and see the answer leave it.
    usable = distinct([r for r in loop.records if is_usable(r)])
    points = np.vstack([r.positions for r in usable])
    wrong = PAPER_X_CR @ rotation_about_point(rotation_z(np.radians(45)), points.mean(axis=0))
    wrong[:3, 3] += [10e-3, 0.0, 0.0]
    free = dict(max_misalignment_deg=None, max_misalignment_m=None)
    loop.registration = register(phantom, usable, initial_guesses=[wrong], **free)
    assert registration_rms(loop.registration.transform, PAPER_X_CR, points) > 1e-3
    tracked = loop.registration
    final, error = loop.final_registration()
    assert error is None and loop.registration is tracked  # the loop is left as it is
    assert len(final.seed_rms) > 15  # every seed of the multi-start was tried
    assert registration_rms(final.transform, PAPER_X_CR, points) < 0.3e-3
    # After a full multi-start the answer is the same minimum, its
    # uncertainty with the bootstrap the running registrations leave out.
    for _ in run(loop, phantom, 5, noise=False, first_id=25):
        pass
    assert loop._full and loop.registration_error is None
    answer, error = loop.final_registration()
    assert error is None
    assert registration_rms(answer.transform, loop.registration.transform, points) < 1e-6
    assert np.isnan(loop.registration.uncertainty.bootstrap_rms_m)
    assert answer.uncertainty.bootstrap_rms_m > 0


def test_what_the_gp_models_by_default_follows_the_strategy():
    from systems.estimation.acquisition import make_strategy

    roi = roi_over_apex(PAPER_X_CR)
    # Level-set estimation on log stiffness (the strategy statistics); the
    # paper's EI, and every other strategy, on the stiffness.
    assert PalpationLoop(roi).planner.gp.output == "log"
    assert PalpationLoop(roi, config=EstimatorConfig(strategy="ei")).planner.gp.output == (
        "stiffness"
    )
    assert PalpationLoop(roi, strategy=make_strategy("ucb")).planner.gp.output == "stiffness"
    # What a configuration states wins.
    stated = EstimatorConfig(strategy="lse", gp_output="stiffness")
    assert PalpationLoop(roi, config=stated).planner.gp.output == "stiffness"
    assert stated.resolved_gp_output() == "stiffness"
    assert EstimatorConfig(strategy="ei").resolved_gp_output("lse") == "log"


def test_a_copy_shares_the_records_and_goes_on_as_the_original_would(phantom):
    # The estimator copies its loop on every probe: the records and fits,
    # never changed once taken in, are shared; the rest is the copy's own,
    # so a copy that goes on probing leaves the original as it was and
    # chooses what the original then does.
    import copy

    loop = PalpationLoop(roi_over_apex(PAPER_X_CR), surface=phantom, seed=3)
    for _ in run(loop, phantom, 22):
        pass
    other = copy.deepcopy(loop)
    assert other.records is not loop.records and other.records[5] is loop.records[5]
    assert other.fits[5] is loop.fits[5] and other.planner is not loop.planner
    assert other.surface is loop.surface
    theirs = [s.desired[-1].copy() for s in run(other, phantom, 3, seed=9, first_id=22)]
    assert len(loop.records) == len(loop.fits) == len(loop.desired) == 22
    assert loop.planner.gp.n_samples_ < other.planner.gp.n_samples_
    ours = [s.desired[-1].copy() for s in run(loop, phantom, 3, seed=9, first_id=22)]
    np.testing.assert_array_equal(ours, theirs)
    np.testing.assert_array_equal(other.registration.transform, loop.registration.transform)
