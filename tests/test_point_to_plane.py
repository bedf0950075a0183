"""The robust point-to-plane registration: accuracy, gates, outliers, and its uncertainty."""

import dataclasses

import numpy as np
import pytest
import trimesh
from conftest import paper_targets

from systems.estimation.errors import RegistrationError
from systems.estimation.metrics import registration_rms
from systems.estimation.point_to_plane import (
    CadError,
    ProbeGates,
    TrustLimits,
    gate_probes,
    refine_point_to_plane,
    register_touches,
)
from systems.estimation.pose import transform_points
from systems.estimation.registration import register, registration_note
from systems.estimation.surface import SurfaceModel
from systems.estimation.synthetic import PAPER_X_CR, random_pose, roi_over_apex, simulate_probes


def touches(phantom, X_CR, n=60, seed=0, noise=0.0, stiffness=500.0):
    targets = paper_targets(roi_over_apex(X_CR, 0.018), n, seed)
    rng = np.random.default_rng(seed)
    records = simulate_probes(phantom, X_CR, targets, stiffness, position_noise=noise, rng=rng)
    return [r for r in records if r.status == "ok"]


def points(records):
    return np.vstack([r.positions for r in records])


@pytest.mark.parametrize("seed", range(3))
def test_noise_free_touches_give_the_true_pose_from_the_default_seeds(phantom, seed):
    X_CR = PAPER_X_CR @ random_pose(np.random.default_rng(seed), np.radians(5), 3e-3)
    records = touches(phantom, X_CR, seed=seed)
    result = register(phantom, records)
    assert result.method == "robust"
    assert registration_rms(result.transform, X_CR, points(records)) < 1e-5
    u = result.uncertainty
    assert u.residual_rms_m < 1e-6 and u.trusted, u.reasons
    assert not result.rejected


def test_a_few_touches_far_off_the_surface_are_left_out_and_do_not_move_the_pose(phantom):
    records = touches(phantom, PAPER_X_CR)
    bad = {3, 17, 40}
    for r in records:
        if r.probe_id in bad:
            # 4 mm off along the normal: a probe that slid on a flank.
            r.contact_point = r.contact_point + 4e-3 * r.normal
    result = register(phantom, records, initial_guesses=[np.eye(4)])
    assert registration_rms(result.transform, PAPER_X_CR, points(records)) < 1e-5
    reasons = dict(result.rejected)
    assert set(reasons) == bad
    assert all(reasons[i].startswith("outlier") and "+4.00 mm" in reasons[i] for i in bad)


def test_each_gate_names_its_reason(phantom):
    records = touches(phantom, PAPER_X_CR, n=119)
    steep, soft, noisy = records[5], records[30], records[31]
    steep.normal = np.array([np.sin(np.radians(80)), 0.0, np.cos(np.radians(80))])
    soft.forces = soft.forces / 50.0  # reads 10 N/m among 500 N/m neighbours
    rng = np.random.default_rng(1)
    noisy.forces = noisy.forces[rng.permutation(len(noisy.forces))]
    kept, rejected = gate_probes(records)
    reasons = dict(rejected)
    assert reasons[steep.probe_id].startswith("steep flank: normal 80 deg")
    assert reasons[soft.probe_id].startswith("implausible stiffness: 10 N/m")
    assert reasons[noisy.probe_id].startswith(("poor line fit", "non-positive stiffness"))
    assert len(kept) == len(records) - 3
    # A gate opened wide keeps the flank probe.
    kept, rejected = gate_probes(records, ProbeGates(max_normal_angle_deg=90))
    assert steep.probe_id not in dict(rejected)


def test_bad_settings_and_too_few_probes_say_what_to_do(phantom):
    records = touches(phantom, PAPER_X_CR, n=19)
    with pytest.raises(RegistrationError, match="at least 6"):
        register(phantom, records[:5])
    with pytest.raises(ValueError, match="registration method must be one of"):
        register(phantom, records, method="icp")
    with pytest.raises(ValueError, match="max_normal_angle_deg"):
        gate_probes(records, ProbeGates(max_normal_angle_deg=0))


def test_the_predicted_spread_matches_a_monte_carlo_over_noise_draws(phantom):
    """The covariance sigma^2 (J^T J)^-1 against 200 noise draws of one session."""
    sigma = 0.2e-3
    clean = touches(phantom, PAPER_X_CR, n=80)
    pts = points(clean)
    # The covariance's translation is that of the touches' centroid.
    centroid = np.mean([r.contact_point for r in clean], axis=0)
    rng = np.random.default_rng(7)
    errors, floors, bounds, plug_in, params, boot = [], [], [], [], [], []
    # The model's own bounds (no calibration on sessions) against draws of
    # the model.
    linear = TrustLimits(bootstrap_draws=0, calibration=1.0)
    for i in range(200):
        noisy = [
            dataclasses.replace(r, contact_point=r.contact_point + rng.normal(0, sigma) * r.normal)
            for r in clean
        ]
        # The bootstrap on every 20th draw (it registers 32 times).
        limits = TrustLimits(bootstrap_seed=i, calibration=1.0) if i % 20 == 0 else linear
        result = register(
            phantom, noisy, initial_guesses=[PAPER_X_CR], noise_m=sigma, limits=limits
        )
        errors.append(registration_rms(result.transform, PAPER_X_CR, pts))
        floors.append(result.uncertainty.floor_rms_m)
        bounds.append(result.uncertainty.linear_rms_bound_m)
        if i % 20 == 0:
            boot.append(result.uncertainty.bootstrap_rms_m)
        params.append(transform_points(result.transform, centroid[None])[0])
        plug_in.append(
            register(phantom, noisy, initial_guesses=[PAPER_X_CR], limits=linear).uncertainty
        )
    observed = np.sqrt(np.mean(np.square(errors)))
    predicted = np.mean(floors)
    assert predicted == pytest.approx(observed, rel=0.3)
    # The parametric bootstrap, drawn about each solution, predicts it too.
    assert np.sqrt(np.mean(np.square(boot))) == pytest.approx(observed, rel=0.3)
    # The trust flag's 90 % bound against the draws' 90th percentile.
    assert np.mean(bounds) == pytest.approx(np.percentile(errors, 90), rel=0.3)
    assert np.mean(np.array(errors) > np.array(bounds)) < 0.2
    # The plug-in estimate (sigma from the residuals) predicts it as well.
    assert np.mean([u.floor_rms_m for u in plug_in]) == pytest.approx(observed, rel=0.3)
    # White touch noise: the neighbours' residuals do not correlate.
    assert abs(np.mean([u.residual_correlation for u in plug_in])) < 0.15
    assert np.mean([any("correlate" in r for r in u.reasons) for u in plug_in]) < 0.05
    # Per axis: the centroid's spread against its predicted standard deviation.
    std = np.std(params, axis=0)
    cov = register(phantom, clean, initial_guesses=[PAPER_X_CR], noise_m=sigma).uncertainty
    np.testing.assert_allclose(std, cov.std_translation_m, rtol=0.3)


def test_the_rms_bound_is_the_quantile_of_the_pose_errors_distribution():
    """rms_quantile against closed forms: a translation error alone (RMS^2 =
    |v|^2, s^2 chi^2(3)), and a mixture of two minima."""
    from scipy.stats import chi2

    from systems.estimation.point_to_plane import (
        _displacement_metric,
        _rms_displacement,
        rms_quantile,
    )

    s = 0.3e-3
    covariance = np.diag([0, 0, 0, s**2, s**2, s**2])
    d = np.random.default_rng(0).normal(0, 0.01, (50, 3))
    for q in (0.5, 0.9, 0.99):
        expected = s * np.sqrt(chi2.ppf(q, 3))
        assert rms_quantile(covariance, d, q) == pytest.approx(expected, rel=0.02)
    # The noise's scale estimated with nu degrees of freedom: RMS^2 / (3 s^2)
    # is then F(3, nu).
    from scipy.stats import f

    for nu in (4.0, 30.0):
        expected = s * np.sqrt(3 * f.ppf(0.9, 3, nu))
        assert rms_quantile(covariance, d, 0.9, dof=nu) == pytest.approx(expected, rel=0.03)
    # A fixed part (a stated CAD error's) is added unscaled.
    both = rms_quantile(covariance, d, 0.9, dof=4.0, fixed=covariance)
    assert rms_quantile(2 * covariance, d, 0.9) < both
    # With rotations: the mean of the squared RMS is the floor's square,
    # trace(M covariance), M the displacement metric (a point at a time).
    rng = np.random.default_rng(1)
    B = rng.normal(size=(6, 6)) * np.r_[1e-2, 1e-2, 2e-2, s, s, s][:, None]
    covariance = B @ B.T
    floor = _rms_displacement(covariance, d)
    M = _displacement_metric(d)
    assert np.trace(M @ covariance) == pytest.approx(floor**2, rel=1e-12)
    A = [np.hstack([-np.cross(np.eye(3), p), np.eye(3)]) for p in d]  # [-[p]x, I]
    np.testing.assert_allclose(M, np.mean([a.T @ a for a in A], axis=0), atol=1e-15)
    assert rms_quantile(covariance, d, 0.5) < floor < rms_quantile(covariance, d, 0.9)
    # Two minima, equally likely, 2 mm apart: the 90 % bound is the far one's.
    tiny = np.diag([0, 0, 0, 1e-12, 1e-12, 1e-12])
    far = rms_quantile(tiny, d, 0.9, weights=[1.0, 1.0], distances=[0.0, 2e-3])
    assert far == pytest.approx(2e-3, rel=0.01)
    assert rms_quantile(tiny, d, 0.4, weights=[1.0, 1.0], distances=[0.0, 2e-3]) < 1e-5


def test_trust_limits_are_checked():
    with pytest.raises(ValueError, match="confidence"):
        TrustLimits(confidence=1.0).validate()
    with pytest.raises(ValueError, match="max_rms_m"):
        TrustLimits(max_rms_m=0.0).validate()
    for draws in (-1, 2.5, True):
        with pytest.raises(ValueError, match="bootstrap_draws.*whole number"):
            TrustLimits(bootstrap_draws=draws).validate()
    for name in ("calibration", "calibration_stated"):
        for value in (0.8, float("nan"), float("inf")):
            with pytest.raises(ValueError, match=f"{name}.*at least 1.*never narrows"):
                TrustLimits(**{name: value}).validate()


def test_a_calibration_widens_every_bound_by_its_factor_and_the_flag_reads_it(phantom):
    """``TrustLimits.calibration`` multiplies the bounds (the linearized and
    the bootstrap's) and nothing else; the stated-error factor is taken only
    with a CAD error stated."""
    records = touches(phantom, PAPER_X_CR, n=30, seed=1, noise=0.3e-3)
    plain, wide = (
        register(phantom, records, limits=TrustLimits(calibration=c)).uncertainty
        for c in (1.0, 1.7)
    )
    assert wide.rms_bound_m == pytest.approx(1.7 * plain.rms_bound_m, rel=1e-9)
    assert wide.linear_rms_bound_m == pytest.approx(1.7 * plain.linear_rms_bound_m, rel=1e-9)
    assert wide.floor_rms_m == plain.floor_rms_m
    assert np.array_equal(wide.transform, plain.transform)
    assert wide.calibration == 1.7 and plain.calibration == 1.0
    assert wide.summary()["rms_bound_calibration"] == 1.7
    # A limit the model's bound is within and the widened one is not.
    limit = 1.3 * plain.rms_bound_m
    trusted = register(phantom, records, limits=TrustLimits(max_rms_m=limit, calibration=1.0))
    assert trusted.uncertainty.trusted
    flagged = register(
        phantom, records, limits=TrustLimits(max_rms_m=limit, calibration=1.7)
    ).uncertainty
    assert not flagged.trusted
    assert any("calibration on sessions" in r for r in flagged.reasons), flagged.reasons
    # The stated-error factor leaves an exact model's bound alone ...
    other = register(
        phantom, records, limits=TrustLimits(calibration=1.0, calibration_stated=3.0)
    ).uncertainty
    assert other.rms_bound_m == plain.rms_bound_m and other.calibration == 1.0
    # ... and is the one taken with an error stated.
    stated = CadError(0.3e-3, (0.02, 0.04))
    u1, u3 = (
        register(
            phantom,
            records,
            cad_error=stated,
            limits=TrustLimits(bootstrap_draws=0, calibration=2.0, calibration_stated=c),
        ).uncertainty
        for c in (1.0, 3.0)
    )
    assert u3.rms_bound_m == pytest.approx(3.0 * u1.rms_bound_m, rel=1e-9)
    assert u3.calibration == 3.0 and u1.calibration == 1.0


def test_the_bootstrap_is_seeded_and_its_quantile_bounds_the_rms(phantom):
    """The bootstrap reproduces with its seed, and the bound reported is the
    larger of the linearized one and the draws' quantile."""
    records = touches(phantom, PAPER_X_CR, n=30, seed=1, noise=0.3e-3)
    one, again, other = (
        register(phantom, records, limits=TrustLimits(bootstrap_seed=s)).uncertainty
        for s in (0, 0, 1)
    )
    assert one.bootstrap_rms_m == again.bootstrap_rms_m
    assert one.bootstrap_rms_m != other.bootstrap_rms_m
    assert one.rms_bound_m >= one.linear_rms_bound_m
    assert one.bootstrap_rms_m == pytest.approx(one.floor_rms_m, rel=0.5)
    summary = one.summary()
    assert summary["bootstrap_rms_mm"] == pytest.approx(one.bootstrap_rms_m * 1e3)
    assert summary["linear_rms_bound_mm"] == pytest.approx(one.linear_rms_bound_m * 1e3)
    # Without draws, the linearized bound alone.
    plain = register(phantom, records, limits=TrustLimits(bootstrap_draws=0)).uncertainty
    assert np.isnan(plain.bootstrap_rms_m) and plain.rms_bound_m == plain.linear_rms_bound_m
    # A limit between the linearized bound and the draws' quantile: the
    # bootstrap's reason says so.
    # (Here, 30 touches at 0.3 mm, the draws' bound is 1.11 mm, the
    # linearized bound 0.81 mm.)
    assert one.rms_bound_m > 1.05 * one.linear_rms_bound_m
    between = 0.5 * (one.linear_rms_bound_m + one.rms_bound_m)
    flagged = register(phantom, records, limits=TrustLimits(max_rms_m=between)).uncertainty
    assert not flagged.trusted
    (reason,) = flagged.reasons
    assert "registrations of touches drawn at the solution" in reason


def test_the_bootstraps_bound_covers_a_new_draw_as_often_as_it_claims():
    """The ceil(q (B + 1))-th of B draws lies above a new draw with chance
    ceil(q (B + 1)) / (B + 1): 30/33 at q = 0.9, B = 32. The interpolated
    sample quantile, 28.9/33, is short of the 0.9 it claims."""
    from systems.estimation.point_to_plane import bootstrap_quantile

    rng = np.random.default_rng(0)
    draws = rng.standard_normal((4000, 33))
    bound = np.array([bootstrap_quantile(d[:32], 0.9) for d in draws])
    interpolated = np.quantile(draws[:, :32], 0.9, axis=1)
    assert np.mean(draws[:, 32] <= bound) == pytest.approx(30 / 33, abs=0.015)
    assert np.mean(draws[:, 32] <= interpolated) == pytest.approx(28.9 / 33, abs=0.015)
    # Too few draws for the level: the largest.
    assert bootstrap_quantile([3.0, 1.0, 2.0], 0.9) == 3.0
    with pytest.raises(ValueError, match="at least one draw"):
        bootstrap_quantile([], 0.9)


def test_the_bootstrap_draws_its_touches_from_the_model_not_from_the_data(phantom, monkeypatch):
    """A parametric bootstrap draws from the fitted model: the touches' closest
    points on the CAD surface, moved by the fitted bias and fresh noise. Handed
    the touches themselves, each draw had carried the data's own residuals
    (and the fitted bias twice) beside its noise."""
    import systems.estimation.point_to_plane as p2p

    seen = {}
    real = p2p.bootstrap_rms

    def spy(surface, Q, normals, T, *args, **kwargs):
        seen["Q"] = np.array(Q)
        return real(surface, Q, normals, T, *args, **kwargs)

    monkeypatch.setattr(p2p, "bootstrap_rms", spy)
    records = touches(phantom, PAPER_X_CR, n=30, seed=2, noise=0.3e-3)
    result = register(phantom, records, limits=TrustLimits(bootstrap_draws=4))
    A = np.array([s.contact_point for s in result.sets])
    off_data = np.abs(p2p.point_to_plane_residuals(phantom, A, result.transform)[2])
    off_drawn = np.abs(phantom.closest(seen["Q"])[2])
    assert np.median(off_data) > 0.05e-3  # the data: 0.3 mm of noise
    assert np.max(off_drawn) < 1e-9


def test_on_a_small_patch_the_bootstrap_bound_covers_what_the_linearized_one_misses(phantom):
    """20 touches on a 16 mm patch at 0.3 mm of noise: the pose's valley is
    curved enough that the linearized 90 % bound covers the true error in
    too few of 40 noise draws, and the bootstrap's bound in about 90 %: the
    model's own bounds against its own (white Gaussian) touches, without
    the calibration on sessions."""
    model = TrustLimits(calibration=1.0)
    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.008), 20, 0)
    clean = [r for r in simulate_probes(phantom, PAPER_X_CR, targets, 500.0) if r.status == "ok"]
    pts = points(clean)
    sigma = 0.3e-3
    rng = np.random.default_rng(5)
    linear, bootstrap, plug_in = [], [], []
    for _ in range(40):
        noisy = [
            dataclasses.replace(r, contact_point=r.contact_point + rng.normal(0, sigma) * r.normal)
            for r in clean
        ]
        u = register(
            phantom, noisy, initial_guesses=[PAPER_X_CR], noise_m=sigma, limits=model
        ).uncertainty
        error = registration_rms(u.transform, PAPER_X_CR, pts)
        linear.append(error <= u.linear_rms_bound_m)
        bootstrap.append(error <= u.rms_bound_m)
        # The noise estimated from 20 residuals: its own uncertainty counted.
        u = register(phantom, noisy, initial_guesses=[PAPER_X_CR], limits=model).uncertainty
        plug_in.append(registration_rms(u.transform, PAPER_X_CR, pts) <= u.rms_bound_m)
    # Measured: 0.78 and 0.93; with the noise estimated, 0.88 (0.68 with the
    # estimate taken as known). The draws centred on the data, not on the
    # model, had covered 0.97 and 0.90: their noise came on top of the
    # data's.
    assert np.mean(linear) < 0.85
    assert np.mean(bootstrap) >= 0.85
    assert np.mean(bootstrap) > np.mean(linear) + 0.1
    assert np.mean(plug_in) >= 0.85


def random_waves(points, rms, wavelength_range, rng, n_waves=64):
    """A draw of the plane-wave field ``CadError`` assumes, of variance rms^2."""
    direction = rng.normal(size=(n_waves, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    k = direction * (2 * np.pi / rng.uniform(*wavelength_range, size=n_waves))[:, None]
    phase = rng.uniform(0, 2 * np.pi, size=n_waves)
    return rms * np.sqrt(2 / n_waves) * np.cos(points @ k.T + phase).sum(axis=1)


def test_a_stated_cad_error_predicts_what_it_costs_the_pose(phantom):
    """The CAD model's error against 100 draws of a smooth error under the
    touches: stated, the polish is generalized least squares and its
    predicted cost holds; unstated, ordinary least squares pays more."""
    rms, waves = 0.3e-3, (0.02, 0.04)
    noise = 0.1e-3
    clean = touches(phantom, PAPER_X_CR, n=60)
    pts = points(clean)
    C = np.array([r.contact_point for r in clean])
    stated = CadError(rms, waves)
    rng = np.random.default_rng(11)
    gls, ols = [], []
    for _ in range(100):
        d = random_waves(C, rms, waves, rng) + rng.normal(0, noise, len(C))
        moved = [
            dataclasses.replace(r, contact_point=r.contact_point + di * r.normal)
            for r, di in zip(clean, d, strict=True)
        ]
        kwargs = dict(
            initial_guesses=[PAPER_X_CR],
            touch_bias_prior_m=None,
            noise_m=noise,
            limits=TrustLimits(bootstrap_draws=0),
        )
        T = register(phantom, moved, cad_error=stated, **kwargs).transform
        gls.append(registration_rms(T, PAPER_X_CR, pts))
        ols.append(registration_rms(register(phantom, moved, **kwargs).transform, PAPER_X_CR, pts))
    observed = np.sqrt(np.mean(np.square(gls)))
    u = register(
        phantom, clean, initial_guesses=[PAPER_X_CR], noise_m=noise, cad_error=stated
    ).uncertainty
    assert u.total_floor_rms_m == pytest.approx(observed, rel=0.3)
    assert u.total_floor_rms_m == pytest.approx(np.hypot(u.floor_rms_m, u.cad_floor_rms_m))
    # Weighing the touches by the error's covariance moves the pose less
    # than ordinary least squares does (measured over 100 draws: 0.58
    # against 0.72 mm; predicted 0.51).
    assert observed < 0.9 * np.sqrt(np.mean(np.square(ols)))
    # A smooth error moves the pose more than white noise of its size.
    white = register(phantom, clean, initial_guesses=[PAPER_X_CR], noise_m=rms).uncertainty
    assert u.cad_floor_rms_m > white.floor_rms_m  # 0.42 against 0.33 mm
    # Stated large enough, it is a reason not to trust the pose.
    u = register(phantom, clean, cad_error=CadError(3e-3, waves)).uncertainty
    assert not u.trusted and any("CAD model's stated" in r for r in u.reasons)
    with pytest.raises(ValueError, match="cad_error.rms_m"):
        register(phantom, clean, cad_error=CadError(-1.0))


def test_a_precomputed_whitening_registers_as_its_covariance_does(phantom):
    """The bootstrap forms a stated covariance's whitening once for all its
    draws: handed in, it gives the generalized fit that the covariance does,
    and that fit differs from the ordinary one (the whitening is applied)."""
    from systems.estimation.point_to_plane import _whitening_of

    clean = touches(phantom, PAPER_X_CR, n=40)
    C = np.array([r.contact_point for r in clean])
    rng = np.random.default_rng(3)
    A = (
        C
        + np.array([r.normal for r in clean]) * random_waves(C, 0.3e-3, (0.02, 0.04), rng)[:, None]
    )
    K = 0.1e-3**2 * np.eye(len(A)) + CadError(0.3e-3, (0.02, 0.04)).covariance(A)
    start = PAPER_X_CR @ random_pose(np.random.default_rng(4), np.radians(1), 0.5e-3)
    by_covariance = refine_point_to_plane(phantom, A, start, robust=False, covariance=K)
    by_whitening = refine_point_to_plane(
        phantom, A, start, robust=False, whitening=_whitening_of(K)
    )
    ordinary = refine_point_to_plane(phantom, A, start, robust=False)
    np.testing.assert_allclose(by_whitening[0], by_covariance[0], atol=1e-12)
    assert by_whitening[2] == by_covariance[2]
    # Measured: 0.21 mm between the generalized and the ordinary fit.
    assert registration_rms(ordinary[0], by_covariance[0], C) > 0.05e-3
    with pytest.raises(ValueError, match="robust=False"):
        refine_point_to_plane(phantom, A, start, whitening=_whitening_of(K))


def test_the_flag_says_why_a_pose_cannot_be_vouched_for(phantom):
    rng = np.random.default_rng(3)
    records = [
        dataclasses.replace(r, contact_point=r.contact_point + rng.normal(0, 1e-3) * r.normal)
        for r in touches(phantom, PAPER_X_CR, n=40)
    ]
    result = register(phantom, records, noise_m=1e-3)
    u = result.uncertainty
    assert not u.trusted
    assert any(r.startswith("the registration RMS may exceed 1 mm") for r in u.reasons)
    assert "UNTRUSTED" in registration_note(result)
    # A touch noise claimed far below the residuals: the model and the touches disagree.
    u = register(phantom, records, noise_m=0.1e-3, limits=TrustLimits(10.0)).uncertainty
    assert any("disagree" in r for r in u.reasons)


def _small_ellipsoid_session(seed):
    """60 noise-free probes over the apex of a 15/25 mm ellipsoid top at a
    pose drawn by ``seed`` (up to 9 degrees, 6 mm): (surface, X_CR, records)."""
    from models.organs import ellipsoid_top

    surface = SurfaceModel(ellipsoid_top(0.015, 0.025))
    X = random_pose(np.random.default_rng(seed), np.radians(9), 6e-3)
    targets = paper_targets(roi_over_apex(X, 0.01), 60, 1)
    records = [r for r in simulate_probes(surface, X, targets, 500.0) if r.status == "ok"]
    return surface, X, records


def test_a_pose_short_of_its_touches_least_squares_minimum_says_so():
    """The paper's CMU (point to point on closest points) can stop where the
    point-to-plane cost of its own touches still falls: on a small ellipsoid
    top at a drawn pose (seed 1) it stopped 1.43 mm from that minimum, which
    lies at the true pose. Its bound adds the offset and the flag names it;
    the robust method's answer is such a minimum (offset about 0)."""
    surface, X, records = _small_ellipsoid_session(1)
    pts = points(records)
    cmu = register(surface, records, method="cmu")
    robust = register(surface, records)
    error = registration_rms(cmu.transform, X, pts)
    u = cmu.uncertainty
    assert error > 1e-3
    assert u.offset_from_minimum_m == pytest.approx(error, rel=0.05)
    assert u.rms_bound_m >= error and not u.trusted
    assert any("least-squares minimum of its own touches" in r for r in u.reasons)
    assert u.summary()["offset_from_minimum_mm"] == pytest.approx(u.offset_from_minimum_m * 1e3)
    assert robust.uncertainty.offset_from_minimum_m < 1e-6
    assert registration_rms(robust.transform, X, pts) < 1e-5


def test_a_cmu_answer_in_another_minimum_than_the_best_fitting_one_is_not_vouched_for():
    """On the same ellipsoid at seed 0 the CMU stops 1.7 mm off but only about
    0.1 mm from the least-squares minimum it stopped by, so the offset alone
    cannot tell. The touches' other minima (``least_squares_minima``) hold
    the true pose, which fits them far better: weighed by their fit, the
    spread measured from the CMU's pose is its error, and the flag is down."""
    surface, X, records = _small_ellipsoid_session(0)
    pts = points(records)
    cmu = register(surface, records, method="cmu")
    error = registration_rms(cmu.transform, X, pts)
    u = cmu.uncertainty
    assert error > 1.5e-3
    assert u.offset_from_minimum_m < 0.2 * error
    assert u.ambiguity_rms_m == pytest.approx(error, rel=0.15)
    assert u.linear_rms_bound_m > 0.9 * error and not u.trusted
    assert any("other minima" in r for r in u.reasons)
    # A single seed (the loop's tracked pose) does not search for minima.
    tracked = register(surface, records, method="cmu", initial_guesses=[cmu.transform])
    assert tracked.uncertainty.ambiguity_rms_m == 0.0


def test_least_squares_minima_start_from_the_pose_and_come_best_fitting_first(phantom):
    """Noise-free touches at the paper's pose: refined from a pose up to 1 mm
    and 2 degrees off, every minimum found is the true pose or fits worse, and the
    first one is the true pose."""
    from systems.estimation.point_to_plane import least_squares_minima, point_to_plane_residuals

    records = touches(phantom, PAPER_X_CR, n=40)
    A = np.array([r.contact_point for r in records])
    T = PAPER_X_CR @ random_pose(np.random.default_rng(3), np.radians(2.0), 1e-3)
    minima = least_squares_minima(phantom, A, T, [np.eye(4)])
    sse = [float(np.sum(point_to_plane_residuals(phantom, A, K)[2] ** 2)) for K, _ in minima]
    assert sse == sorted(sse)
    assert all(b == 0.0 for _, b in minima)
    assert registration_rms(minima[0][0], PAPER_X_CR, points(records)) < 1e-5


def test_the_papers_cmu_stays_available_and_reports_its_uncertainty(phantom):
    records = touches(phantom, PAPER_X_CR, n=30)
    result = register(phantom, records, method="cmu", initial_guesses=[np.eye(4)])
    assert result.method == "cmu"
    assert registration_rms(result.transform, PAPER_X_CR, points(records)) < 1e-4
    assert result.uncertainty.trusted


def _stiff_blob(X_CR, center_R, radius=6e-3, soft=500.0, stiff=3000.0):
    """A stiffness field in C: ``stiff`` within ``radius`` of center_R (in R), else ``soft``."""
    center_C = transform_points(X_CR, np.asarray(center_R, float)[None])[0]

    def field(P):
        d = np.linalg.norm(np.asarray(P)[:, :2] - center_C[:2], axis=1)
        return np.where(d < radius, stiff, soft)

    return field


def test_a_touch_bias_that_follows_the_stiffness_is_estimated_with_the_pose(phantom):
    """Touches over a stiff inclusion reading 0.4 mm deeper than the rest (the
    onset fit's law error, ``touch_bias_regressor``): the joint estimate
    recovers the pose and the bias; taking the touches as they read does not."""
    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.018), 80, 0)
    field = _stiff_blob(PAPER_X_CR, [0.006, 0.004, 0.0])
    records = [r for r in simulate_probes(phantom, PAPER_X_CR, targets, field) if r.status == "ok"]
    z_true = np.log(
        field(transform_points(PAPER_X_CR, np.array([r.contact_point for r in records])))
    )
    z_true -= np.median(z_true)
    beta = -0.4e-3 / np.log(6.0)  # 0.4 mm deeper over the six times stiffer blob
    biased = [
        dataclasses.replace(r, contact_point=r.contact_point + beta * z * r.normal)
        for r, z in zip(records, z_true, strict=True)
    ]
    assert np.ptp(z_true) > 1.0  # the blob is probed
    pts = points(records)
    plain = register(phantom, biased, touch_bias_prior_m=None)
    joint = register(phantom, biased)
    assert registration_rms(plain.transform, PAPER_X_CR, pts) > 0.05e-3
    assert registration_rms(joint.transform, PAPER_X_CR, pts) < 0.01e-3
    u = joint.uncertainty
    assert u.touch_bias_m == pytest.approx(beta, rel=0.05)
    assert u.summary()["touch_bias_mm_per_efold"] == pytest.approx(beta * 1e3, rel=0.05)
    assert np.isnan(plain.uncertainty.touch_bias_m)
    assert "touch bias" in registration_note(joint)
    assert "touch bias" not in registration_note(plain)


def _blob_touches(phantom, bias, draws, limits=None, noise_m=1e-4, drop=False, full=False):
    """80 touches on the phantom at the paper's pose over a 9 mm stiff blob
    (six times the soft tissue), each moved along its normal by ``bias(point
    R, over the blob)`` and by ``noise_m`` of noise (0.1 mm); registered from
    the true pose with the noise stated, ``draws`` times: [(RMS error,
    uncertainty)], or with ``full`` [(RMS error, result, ids of the touches
    over the blob)]. ``drop``: ``register``'s drop_stiff_on_disagreement (off:
    the test's own verdict on every touch is what is looked at)."""
    center = np.array([0.006, 0.004, 0.0])
    field = _stiff_blob(PAPER_X_CR, center, radius=9e-3)
    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.018), 80, 0)
    records = [r for r in simulate_probes(phantom, PAPER_X_CR, targets, field) if r.status == "ok"]
    over = field(transform_points(PAPER_X_CR, np.array([r.contact_point for r in records]))) > 1e3
    assert over.sum() >= 6
    pts = points(records)
    out = []
    for d in range(draws):
        rng = np.random.default_rng(d)
        moved = [
            dataclasses.replace(
                r,
                contact_point=r.contact_point
                + (bias(r.contact_point - center, s) + rng.normal(0, noise_m)) * r.normal,
            )
            for r, s in zip(records, over, strict=True)
        ]
        result = register(
            phantom,
            moved,
            initial_guesses=[PAPER_X_CR],
            noise_m=noise_m,
            limits=limits or TrustLimits(bootstrap_draws=0),
            drop_stiff_on_disagreement=drop,
        )
        rms = registration_rms(result.transform, PAPER_X_CR, pts)
        if full:
            blob = {r.probe_id for r, s in zip(records, over, strict=True) if s}
            out.append((rms, result, blob))
        else:
            out.append((rms, result.uncertainty))
    return out


def test_the_touch_bias_models_test_rejects_at_its_level_when_the_model_holds(phantom):
    """Touches over the blob reading 0.4 mm deeper, as the log-linear model
    has it: the fit without them and the fit of all differ by what the noise
    allows, and the test (``_stiff_disagreement``, at 90 %) rejects about one
    draw in ten (measured: 6 of 40)."""
    runs = _blob_touches(phantom, lambda p, over: -0.4e-3 * over, 40)
    rejected = [u.stiff_disagreement_m > u.stiff_disagreement_limit_m for _, u in runs]
    assert sum(rejected) <= 10
    assert all(np.isfinite(u.stiff_disagreement_limit_m) for _, u in runs)


def test_a_touch_bias_the_model_cannot_follow_is_found_and_counted_in_the_bound(phantom):
    """Over the blob the touches read 0.7 mm deep on the mean but from 0.3 to
    1.7 mm across it (a tilt: no function of the stiffness): the bias term
    takes the mean, the pose part of the tilt, and the fits with and without
    those touches disagree beyond the noise. The pose's distance from the
    soft touches' fit is added to the bound, and the reason names it (here
    under a limit every bound exceeds)."""

    def tilted(p, over):
        return (-0.7e-3 + 1.0e-3 * np.clip(p[0] / 9e-3, -1.0, 1.0)) * over

    runs = _blob_touches(phantom, tilted, 10, TrustLimits(max_rms_m=0.01e-3, bootstrap_draws=0))
    named = "touches over stiff tissue pulling the pose"
    rejected = 0
    for _, u in runs:
        beyond = u.stiff_disagreement_m > u.stiff_disagreement_limit_m
        rejected += beyond
        assert any(named in r for r in u.reasons) == beyond
        # What the bounds add is the distance from the pose reported; with
        # one seed that is the fit's own minimum, so the test's distance.
        assert np.isfinite(u.stiff_shift_m) == beyond
        if beyond:
            assert u.estimate == "mode"
            assert u.stiff_shift_m == pytest.approx(u.stiff_disagreement_m, rel=1e-9)
            assert u.linear_rms_bound_m >= u.stiff_shift_m
        assert u.summary()["stiff_disagreement_mm"] == pytest.approx(u.stiff_disagreement_m * 1e3)
    assert rejected >= 8


def test_a_rejected_touch_bias_model_leaves_the_stiff_touches_out(phantom):
    """The tilted bias over the blob (0.3 to 1.7 mm deep, no function of the
    stiffness): where the test rejects the model, ``register`` reports the
    pose without the stiff touches (the consistent fit), each of them left
    out with the reason. Its error is the soft touches' and its bound covers
    it; the fit of every touch is pulled by the tilt."""

    def tilted(p, over):
        return (-0.7e-3 + 1.0e-3 * np.clip(p[0] / 9e-3, -1.0, 1.0)) * over

    kept = _blob_touches(phantom, tilted, 12, full=True)
    dropped = _blob_touches(phantom, tilted, 12, drop=True, full=True)
    errors = []
    for (rms_all, all_, over), (rms_soft, soft, _) in zip(kept, dropped, strict=True):
        u = all_.uncertainty
        if not u.stiff_disagreement_m > u.stiff_disagreement_limit_m:
            np.testing.assert_allclose(soft.transform, all_.transform)
            continue
        left_out = {i for i, why in soft.rejected if why.startswith("over stiff tissue")}
        assert left_out and left_out <= over, "only touches over the blob are left out"
        assert not left_out & {s.probe_ids[0] for s in soft.sets}
        assert rms_soft <= soft.uncertainty.rms_bound_m
        errors.append((rms_all, rms_soft))
    # Measured: 11 of 12 draws rejected; mean error 0.094 mm with every
    # touch, 0.084 mm without the stiff ones (fewer touches, no tilt).
    assert len(errors) >= 8
    rms_all, rms_soft = np.mean(errors, axis=0)
    assert rms_soft < rms_all, (rms_soft, rms_all)


def test_a_rejecting_touch_bias_test_adds_the_reported_poses_distance(phantom, monkeypatch):
    """The bounds are about the pose reported, here the mean of two minima
    0.6 mm apart; when the test rejects, what they add is that pose's
    distance from the soft touches' fit (the triangle inequality from it),
    not the chosen minimum's."""
    from systems.estimation import point_to_plane as p2p

    A = np.array([r.contact_point for r in touches(phantom, PAPER_X_CR)])
    other, soft = np.eye(4), np.eye(4)
    other[0, 3], soft[1, 3] = 0.6e-3, 0.4e-3
    other, soft = other @ PAPER_X_CR, soft @ PAPER_X_CR
    monkeypatch.setattr(
        p2p, "_minima", lambda *a, **k: (np.array([0.5, 0.5]), [(PAPER_X_CR, 0.0), (other, 0.0)])
    )

    def uncertainty(test):
        monkeypatch.setattr(p2p, "_stiff_disagreement", lambda *a, **k: test)
        return p2p.pose_uncertainty(
            phantom,
            A,
            PAPER_X_CR,
            noise_m=1e-4,
            limits=TrustLimits(
                max_rms_m=0.01e-3, bootstrap_draws=0, calibration=1.0
            ),  # reasons always
            solutions=[(PAPER_X_CR, 0.0), (other, 0.0)],
            mean=True,
        )

    quiet = uncertainty((float("nan"), float("nan"), None))
    pulled = uncertainty((1e-3, 0.1e-3, soft))
    assert pulled.estimate == "mean"
    np.testing.assert_allclose(pulled.transform, quiet.transform)
    shift = registration_rms(soft, pulled.transform, A)
    assert abs(shift - registration_rms(soft, PAPER_X_CR, A)) > 0.02e-3
    assert pulled.stiff_shift_m == pytest.approx(shift)
    assert pulled.linear_rms_bound_m == pytest.approx(quiet.linear_rms_bound_m + shift)
    assert np.isnan(quiet.stiff_shift_m)
    assert any("the pose reported is" in r for r in pulled.reasons)


def test_the_touch_bias_models_test_assumes_no_less_noise_than_the_bounds_do(phantom):
    """Nearly noise-free touches (1 um) with a 0.06 mm tilt over the blob, as
    noise-free simulation leaves (Table II's Example 4: 0.09 mm against a
    limit of 0.05 mm at its 0.01 mm residual scale): the test's limit is
    taken at ``TrustLimits.min_sigma_m``, the least noise the bounds assume,
    and does not call that a failed model."""

    def tilted(p, over):
        return 0.06e-3 * np.clip(p[0] / 9e-3, -1.0, 1.0) * over

    limits = TrustLimits(bootstrap_draws=0)
    ((_, quiet),) = _blob_touches(phantom, tilted, 1, noise_m=1e-6)
    ((_, floor),) = _blob_touches(phantom, tilted, 1, noise_m=limits.min_sigma_m)
    assert quiet.sigma_m == pytest.approx(1e-6)
    assert quiet.stiff_disagreement_limit_m == pytest.approx(
        floor.stiff_disagreement_limit_m, rel=0.02
    )
    # Not rejected; at the residuals' own scale (the limit scales with the
    # noise) it would have been, by far (measured: 0.010 mm against 0.014).
    assert quiet.stiff_disagreement_m < quiet.stiff_disagreement_limit_m
    assert quiet.stiff_disagreement_m > 10 * quiet.stiff_disagreement_limit_m * (
        quiet.sigma_m / limits.min_sigma_m
    )
    assert np.isnan(quiet.stiff_shift_m)
    assert not any("stiff tissue" in r for r in quiet.reasons)


def test_the_touch_bias_term_is_left_out_where_the_stiffness_is_uniform(phantom):
    """No stiffness spread, no stiffness-borne bias: the term is not
    estimated and the pose and its floor are those without it."""
    rng = np.random.default_rng(5)
    records = [
        dataclasses.replace(r, contact_point=r.contact_point + rng.normal(0, 0.2e-3) * r.normal)
        for r in touches(phantom, PAPER_X_CR, n=60)
    ]
    joint = register(phantom, records, initial_guesses=[PAPER_X_CR], noise_m=0.2e-3)
    plain = register(
        phantom, records, initial_guesses=[PAPER_X_CR], noise_m=0.2e-3, touch_bias_prior_m=None
    )
    np.testing.assert_allclose(joint.transform, plain.transform, atol=1e-9)
    assert np.isnan(joint.uncertainty.touch_bias_m)
    assert np.isnan(joint.uncertainty.stiff_disagreement_m)  # no bias term, nothing to test
    assert joint.uncertainty.floor_rms_m == pytest.approx(plain.uncertainty.floor_rms_m, rel=1e-6)


def test_low_r_squared_from_force_noise_alone_is_no_poor_fit(phantom):
    """Soft tissue under the paper's 0.1 N: every probe's R^2 is low and its
    residuals are the noise; none is left out for it. A probe whose forces
    are scrambled among clean ones still is."""
    targets = paper_targets(roi_over_apex(PAPER_X_CR, 0.018), 60, 0)
    rng = np.random.default_rng(2)
    soft = simulate_probes(phantom, PAPER_X_CR, targets, 100.0, force_noise=0.1, rng=rng)
    soft = [r for r in soft if r.status == "ok"]
    kept, rejected = gate_probes(soft)
    r2 = [t.fit.r_squared for t in kept]
    assert np.median(r2) < 0.8  # the noise is as large as the force range
    assert not [why for _, why in rejected if why.startswith("poor line fit")]


def _ellipsoid(semi=(0.015, 0.025, 0.012)):
    """A whole ellipsoid about C's origin: it fits its top's touches as well
    turned over (180 deg about x) as the right way up."""
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    mesh.apply_scale(semi)
    return SurfaceModel(mesh)


def _turn_over(X_CR):
    F = np.eye(4)
    F[:3, :3] = np.diag([1.0, -1.0, -1.0])  # 180 deg about C's x axis
    return F @ X_CR


def test_a_turned_over_fit_is_beyond_the_misalignment_bound_and_the_true_pose_is_found():
    surface = _ellipsoid()
    X_CR = random_pose(np.random.default_rng(4), np.radians(5), 2e-3)
    records = touches(surface, X_CR, n=40)
    flipped = _turn_over(X_CR)
    # Without the bound the turned-over pose is kept: it fits exactly.
    free = register(
        surface,
        records,
        initial_guesses=[flipped],
        max_misalignment_deg=None,
        max_misalignment_m=None,
    )
    assert registration_rms(free.transform, X_CR, points(records)) > 10e-3
    assert free.uncertainty.residual_rms_m < 1e-5
    # With it (45 deg, 30 mm about the identity), the multi-start starts
    # again about the identity and finds the pose.
    bounded = register(surface, records, initial_guesses=[flipped])
    assert registration_rms(bounded.transform, X_CR, points(records)) < 1e-5


def test_other_minima_that_fit_as_well_count_in_the_floor(phantom):
    surface = _ellipsoid()
    X_CR = random_pose(np.random.default_rng(4), np.radians(5), 2e-3)
    records = touches(surface, X_CR, n=40, seed=1, noise=5e-5)
    flipped = _turn_over(X_CR)
    # Unbounded, the upright and the turned-over fits are two minima: each
    # is the truth in proportion to its likelihood, exp(-chi^2 / 2), and the
    # expected squared error is the other's weight times their separation^2
    # (about half of it: the mesh is nearly symmetric).
    free = register(
        surface,
        records,
        initial_guesses=[X_CR, flipped],
        noise_m=5e-5,
        max_misalignment_deg=None,
        max_misalignment_m=None,
        estimate="mode",
    )
    kept, _ = gate_probes(records)
    A = np.array([t.point for t in kept])
    minima = [refine_point_to_plane(surface, A, T0, robust=False)[:2] for T0 in (X_CR, flipped)]
    chi2 = [np.sum(r**2) / 5e-5**2 for _, r in minima]
    other = int(np.argmax(chi2))
    w = np.exp(-0.5 * (chi2[other] - min(chi2)))
    w /= 1 + w
    separation = registration_rms(minima[0][0], minima[1][0], points(records))
    u = free.uncertainty
    assert 0.2 < w <= 0.5
    assert u.ambiguity_rms_m == pytest.approx(np.sqrt(w) * separation, rel=0.05)
    assert not u.trusted and any("other minima" in r for r in u.reasons)
    # Bounded, the turned-over one is no candidate.
    bounded = register(surface, records, initial_guesses=[X_CR, flipped], noise_m=5e-5)
    assert bounded.uncertainty.ambiguity_rms_m == 0.0
    # A well-posed registration's seeds all find its one minimum.
    u = register(phantom, touches(phantom, PAPER_X_CR, n=60, noise=1e-4), noise_m=1e-4).uncertainty
    assert u.ambiguity_rms_m < 0.1 * u.floor_rms_m


def test_the_minima_mean_is_the_pose_of_least_expected_squared_error():
    from systems.estimation.point_to_plane import minima_mean

    P = np.random.default_rng(0).uniform(-0.02, 0.02, (50, 3))
    shifted = np.eye(4)
    shifted[0, 3] = 2e-3
    # Two translations: the mean is the weighted shift, exactly.
    T, beta = minima_mean([0.7, 0.3], [(np.eye(4), 0.0), (shifted, 1e-4)], P)
    np.testing.assert_allclose(T[:3, 3], [0.6e-3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    assert beta == pytest.approx(0.3e-4)
    # One minimum is itself.
    T1 = random_pose(np.random.default_rng(1), np.radians(10), 5e-3)
    assert np.array_equal(minima_mean([1.0], [(T1, 0.0)], P)[0], T1)
    # Among rigid poses it minimizes sum_k w_k RMS(T, T_k)^2 over the points.
    rng = np.random.default_rng(2)
    minima = [(random_pose(rng, np.radians(8), 4e-3), 0.0) for _ in range(3)]
    w = np.array([0.5, 0.3, 0.2])
    T, _ = minima_mean(w, minima, P)

    def loss(T_):
        return sum(
            wk * registration_rms(T_, K, P) ** 2 for wk, (K, _) in zip(w, minima, strict=True)
        )

    for _ in range(30):
        assert loss(T) <= loss(T @ random_pose(rng, np.radians(0.5), 0.2e-3))


def test_the_mean_of_two_minima_that_fit_about_as_well_lies_between_them(phantom):
    """The turned-over ellipsoid (unbounded): the mean is reported, the minima's
    spread about it is below their spread about the best-fitting one, and
    the 'mode' is the best-fitting minimum itself."""
    surface = _ellipsoid()
    X_CR = random_pose(np.random.default_rng(4), np.radians(5), 2e-3)
    records = touches(surface, X_CR, n=40, seed=1, noise=5e-5)
    P = points(records)
    kwargs = {
        "initial_guesses": [X_CR, _turn_over(X_CR)],
        "noise_m": 5e-5,
        "max_misalignment_deg": None,
        "max_misalignment_m": None,
    }
    mode = register(surface, records, estimate="mode", **kwargs)
    mean = register(surface, records, **kwargs)
    um, uM = mode.uncertainty, mean.uncertainty
    assert len(uM.minima_weights) == 2 and uM.minima_weights[1] > 0.2
    assert (uM.estimate, um.estimate) == ("mean", "mode")
    assert uM.summary()["estimate"] == "mean"
    assert np.array_equal(um.transform, mode.transform)
    assert not np.allclose(mean.transform, mode.transform)
    # The same two minima, weighed alike, and the mean of them reported.
    np.testing.assert_allclose(uM.minima_weights, um.minima_weights)
    # Its spread about the mean: sum_k w_k d_k^2 at its least.
    assert uM.ambiguity_rms_m < um.ambiguity_rms_m
    assert uM.rms_bound_m < um.rms_bound_m
    # And it is the minima's mean: the reported pose nearer the less likely
    # minimum than the best-fitting one is.
    assert registration_rms(mean.transform, _turn_over(mode.transform), P) < registration_rms(
        mode.transform, _turn_over(mode.transform), P
    )
    # Both untrusted: a mean between two far minima fits neither.
    assert not um.trusted and not uM.trusted
    assert mean.rms > mode.rms
    with pytest.raises(ValueError, match="estimate must be one of 'mean', 'mode'"):
        register(surface, records, estimate="median")


def _corrugated(wavelength=2.5e-3, amplitude=0.2e-3, radius=0.03, half=0.03, n=241):
    """A dome with ridges across x: a shift by one wavelength is a local minimum."""
    x = np.linspace(-half, half, n)
    X, Y = np.meshgrid(x, x)
    Z = -(X**2 + Y**2) / (2 * radius) + amplitude * np.cos(2 * np.pi * X / wavelength)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = (
        idx[:-1, :-1].ravel(),
        idx[1:, :-1].ravel(),
        idx[1:, 1:].ravel(),
        idx[:-1, 1:].ravel(),
    )
    faces = np.r_[np.c_[a, c, b], np.c_[a, d, c]]  # normals up
    return SurfaceModel(
        trimesh.Trimesh(np.c_[X.ravel(), Y.ravel(), Z.ravel()], faces, process=False)
    )


def test_local_restarts_hop_to_the_lower_minimum_next_door():
    surface = _corrugated()
    X_CR = np.eye(4)
    targets = paper_targets(roi_over_apex(X_CR, 0.012), 80, 0)
    records = simulate_probes(surface, X_CR, targets, 500.0, probe_radius=0.5e-3)
    kept, _ = gate_probes([r for r in records if r.status == "ok"])
    seed = np.eye(4)
    seed[0, 3] = 2.5e-3  # one ridge over
    P = points(records)
    stuck = register_touches(surface, kept, [seed], bias_prior_m=None)
    assert registration_rms(stuck["transform"], X_CR, P) > 2e-3
    hopped = register_touches(surface, kept, [seed], bias_prior_m=None, restarts=3)
    assert registration_rms(hopped["transform"], X_CR, P) < 1e-5


def test_no_pose_within_the_bound_is_an_error_that_says_what_to_do(phantom):
    X_CR = PAPER_X_CR.copy()
    turn = np.eye(4)
    turn[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 deg about z
    X_CR = turn @ X_CR
    records = touches(phantom, X_CR, n=40)
    with pytest.raises(RegistrationError, match="misalignment bound.*initial guess closer"):
        register(phantom, records, initial_guesses=[X_CR], max_misalignment_deg=45.0)
    # Centred on a guess near the pose, the same bound admits it.
    result = register(phantom, records, initial_guess=X_CR, max_misalignment_deg=45.0)
    assert registration_rms(result.transform, X_CR, points(records)) < 1e-5
    with pytest.raises(ValueError, match="max_rotation_deg"):
        register(phantom, records, max_misalignment_deg=0.0)


def test_the_refinement_settles_in_a_weakly_observed_valley():
    # A small, round cap: rotation about its centre of curvature is barely
    # observed. Undamped Gauss-Newton went back and forth there; the damped
    # steps must stop in one minimum, the same from two starts.
    surface = _ellipsoid()
    X_CR = random_pose(np.random.default_rng(5), np.radians(5), 2e-3)
    records = touches(surface, X_CR, n=80, seed=2, noise=1e-4)
    kept, _ = gate_probes(records)
    A = np.array([t.point for t in kept])
    start = X_CR @ random_pose(np.random.default_rng(6), np.radians(2), 1e-3)
    results = [
        refine_point_to_plane(surface, A, T0, max_iterations=m)
        for T0, m in ((X_CR, 100), (start, 100), (start, 400))
    ]
    for _, _, iterations, converged, _ in results:
        assert converged and iterations < 100
    P = points(records)
    assert registration_rms(results[0][0], results[1][0], P) < 2e-5
    assert registration_rms(results[1][0], results[2][0], P) < 1e-9


@pytest.mark.parametrize("seed", [0, 3])
def test_a_stated_cad_error_chooses_the_minimum_by_its_own_cost(seed):
    """On a barely observed top (15 mm curvature radius) a 0.1 mm RMS CAD
    error moves the ordinary fit's minimum millimetres, and the generalized
    fit polished from there stayed in that basin (seed 3: 6.2 mm off, 0.1 mm
    when each minimum is polished). The search must find a generalized
    minimum at least as low as the one about the true pose."""
    from scipy.linalg import solve_triangular

    from models.cad import CadConfig, cad_model
    from models.organs import ellipsoid_top
    from systems.estimation.point_to_plane import point_to_plane_residuals

    mesh = ellipsoid_top(0.015, 0.025)
    X_CR = np.eye(4)
    targets = paper_targets(roi_over_apex(X_CR, 0.01), 60, seed)
    rng = np.random.default_rng(seed)
    records = [
        r
        for r in simulate_probes(SurfaceModel(mesh), X_CR, targets, 500.0, rng=rng)
        if r.status == "ok"
    ]
    cad = cad_model(mesh, CadConfig(deviation_m=0.3e-3), seed)
    d = np.sum((cad.vertices - mesh.vertices) * mesh.vertex_normals, axis=1)
    stated = CadError(float(np.sqrt(np.mean(d**2))))
    surface = SurfaceModel(cad)
    # The search's choice (the best-fitting minimum), not the minima's mean.
    result = register(surface, records, cad_error=stated, noise_m=0.02e-3, estimate="mode")
    A = np.array([s.contact_point for s in result.sets])
    C = (0.02e-3) ** 2 * np.eye(len(A)) + stated.covariance(A)
    L = np.linalg.cholesky(C)

    def cost(T):
        e = solve_triangular(L, point_to_plane_residuals(surface, A, T)[2], lower=True)
        return float(e @ e)

    about_truth = refine_point_to_plane(surface, A, X_CR, robust=False, covariance=C)[0]
    assert cost(result.transform) <= cost(about_truth) + 1.0
    # What the minima say of the pose is in its uncertainty: a pose several
    # millimetres off is never vouched for.
    rms = registration_rms(result.transform, X_CR, points(records))
    assert result.uncertainty.trusted is False or rms < 1e-3
