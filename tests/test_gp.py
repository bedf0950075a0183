import numpy as np
import pytest
from scipy.linalg import LinAlgError
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

from systems.estimation.gp import StiffnessGP


def random_data(seed, n=40, d=2):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 0.03, size=(n, d))
    y = 300 + 200 * np.sin(X[:, 0] / 0.005) + rng.normal(0, 10, n)
    Xq = rng.uniform(0, 0.03, size=(25, d))
    return X, y, Xq


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("normalize_y", [True, False])
@pytest.mark.parametrize("alpha", [1e-2, 1e-6])
def test_posterior_equals_scikit_learn(seed, normalize_y, alpha):
    X, y, Xq = random_data(seed)
    if not normalize_y:
        y = (y - 300) / 100
    gp = StiffnessGP(length_scale=3e-3, sigma_f=1.3, alpha=alpha, normalize_y=normalize_y)
    gp.fit(X, y)
    kernel = ConstantKernel(1.3**2, "fixed") * RBF(3e-3, "fixed")
    ref = GaussianProcessRegressor(
        kernel, alpha=alpha, optimizer=None, normalize_y=normalize_y
    ).fit(X, y)
    mean, cov = gp.predict(Xq, return_cov=True)
    ref_mean, ref_cov = ref.predict(Xq, return_cov=True)
    scale = np.abs(ref_mean).max()
    assert np.max(np.abs(mean - ref_mean)) <= 1e-8 * scale
    assert np.max(np.abs(cov - ref_cov)) <= 1e-8 * np.abs(ref_cov).max()
    _, std = gp.predict(Xq, return_std=True)
    _, ref_std = ref.predict(Xq, return_std=True)
    assert np.max(np.abs(std - ref_std)) <= 1e-8 * ref_std.max()


def test_interpolates_noise_free_points():
    X, y, _ = random_data(4, n=15)
    gp = StiffnessGP(alpha=1e-10).fit(X, y)
    mean, std = gp.predict(X, return_std=True)
    np.testing.assert_allclose(mean, y, rtol=0, atol=1e-5 * np.ptp(y))
    assert np.all(std < 1e-3 * np.std(y))


def test_std_is_square_root_of_covariance_diagonal():
    X, y, Xq = random_data(5)
    gp = StiffnessGP().fit(X, y)
    _, std = gp.predict(Xq, return_std=True)
    _, cov = gp.predict(Xq, return_cov=True)
    np.testing.assert_allclose(std, np.sqrt(np.diag(cov)), rtol=1e-10)


def test_far_from_data_the_prior_returns():
    X, y, _ = random_data(6)
    gp = StiffnessGP(sigma_f=1.0).fit(X, y)
    mean, std = gp.predict(np.array([[1.0, 1.0]]), return_std=True)
    # Standardized outputs: the prior mean is the data mean, its std sigma_f
    # times the data's std.
    assert mean[0] == pytest.approx(y.mean(), rel=1e-12)
    assert std[0] == pytest.approx(y.std(), rel=1e-12)


@pytest.mark.parametrize("normalize_y", [True, False])
def test_incremental_add_equals_full_refit(normalize_y):
    X, y, Xq = random_data(7, n=60)
    full = StiffnessGP(normalize_y=normalize_y).fit(X, y)
    inc = StiffnessGP(normalize_y=normalize_y).fit(X[:3], y[:3])
    inc.set_prediction_grid(Xq)
    for x_i, y_i in zip(X[3:], y[3:], strict=True):
        inc.add(x_i, y_i)
    np.testing.assert_allclose(inc.L_, full.L_, rtol=0, atol=1e-10)
    m_full, s_full = full.predict(Xq, return_std=True)
    m_inc, s_inc = inc.predict(Xq, return_std=True)
    np.testing.assert_allclose(m_inc, m_full, rtol=1e-9)
    np.testing.assert_allclose(s_inc, s_full, rtol=1e-9, atol=1e-12)
    m_grid, s_grid = inc.predict_grid(return_std=True)
    np.testing.assert_allclose(m_grid, m_full, rtol=1e-9)
    np.testing.assert_allclose(s_grid, s_full, rtol=1e-7, atol=1e-9 * s_full.max())


def test_add_from_empty_builds_the_same_gp():
    X, y, Xq = random_data(8, n=20)
    gp = StiffnessGP()
    for x_i, y_i in zip(X, y, strict=True):
        gp.add(x_i, y_i)
    ref = StiffnessGP().fit(X, y)
    np.testing.assert_allclose(gp.predict(Xq), ref.predict(Xq), rtol=1e-10)


def test_repeated_point_without_noise_says_to_increase_alpha():
    X = np.array([[0.0, 0.0], [0.001, 0.0]])
    gp = StiffnessGP(alpha=0.0).fit(X, [1.0, 2.0])
    with pytest.raises(LinAlgError, match="alpha"):
        gp.add([0.0, 0.0], 3.0)
    with pytest.raises(LinAlgError, match="alpha"):
        StiffnessGP(alpha=0.0).fit(np.vstack([X, X[:1]]), [1.0, 2.0, 3.0])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="not finite"):
        StiffnessGP().fit([[0.0, 0.0], [np.nan, 1.0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="rows"):
        StiffnessGP().fit([[0.0, 0.0]], [1.0, 2.0])
    gp = StiffnessGP().fit([[0.0, 0.0]], [1.0])
    with pytest.raises(ValueError, match="coordinates"):
        gp.add([0.0, 0.0, 0.0], 1.0)


def _bump_data(seed, n=80):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 0.04, (n, 2))
    y = 300 + 600 * np.exp(-np.sum((X - 0.02) ** 2, axis=1) / (2 * 0.005**2))
    return X, y + rng.normal(0, 30, n)


def _sklearn_gp(X, y):
    from sklearn.gaussian_process.kernels import WhiteKernel

    kernel = ConstantKernel(1.0, (1e-2, 1e2)) * RBF(3e-3, (0.5e-3, 30e-3)) + WhiteKernel(
        1e-2, (1e-4, 1.0)
    )
    return GaussianProcessRegressor(
        kernel, normalize_y=True, n_restarts_optimizer=5, random_state=0, alpha=1e-12
    ).fit(X, y)


@pytest.mark.parametrize("seed", range(3))
def test_marginal_likelihood_and_its_optimum_match_scikit_learn(seed):
    X, y = _bump_data(seed)
    sk = _sklearn_gp(X, y)
    gp = StiffnessGP().fit(X, y)
    log_c, log_l, log_noise = sk.kernel_.theta  # (sigma_f^2, l, alpha)
    theta = np.array([log_l, 0.5 * log_c, log_noise])
    assert gp.log_marginal_likelihood(theta) == pytest.approx(
        sk.log_marginal_likelihood(sk.kernel_.theta), rel=1e-9
    )
    # The analytic gradient against central differences.
    _, grad = gp.log_marginal_likelihood(theta + 0.1, eval_gradient=True)
    h = 1e-6
    numeric = [
        (
            gp.log_marginal_likelihood(theta + 0.1 + h * e)
            - gp.log_marginal_likelihood(theta + 0.1 - h * e)
        )
        / (2 * h)
        for e in np.eye(3)
    ]
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)
    gp.optimize_hyperparameters(n_restarts=2)
    assert gp.log_marginal_likelihood_value_ >= sk.log_marginal_likelihood_value_ - 1e-4
    assert gp.length_scale == pytest.approx(np.exp(log_l), rel=1e-2)
    assert gp.alpha == pytest.approx(np.exp(log_noise), rel=2e-2)
    # Refitted with the optimum: the posterior is scikit-learn's.
    np.testing.assert_allclose(gp.predict(X[:10]), sk.predict(X[:10]), rtol=1e-4)


def test_the_learned_length_scale_follows_the_tissue():
    # Data drawn from the model itself with l = 8 mm: ML finds it, the
    # paper's fixed 3 mm is far off.
    rng = np.random.default_rng(5)
    X = rng.uniform(0, 0.05, (100, 2))
    K = np.exp(-0.5 * np.sum((X[:, None] - X[None]) ** 2, axis=2) / 0.008**2)
    y = 400 + 100 * (np.linalg.cholesky(K + 1e-8 * np.eye(100)) @ rng.normal(size=100))
    y += rng.normal(0, 5, 100)
    gp = StiffnessGP().fit(X, y).optimize_hyperparameters()
    assert 0.006 < gp.length_scale < 0.011


def test_hyperparameter_bounds_are_checked():
    X, y = _bump_data(0, n=10)
    gp = StiffnessGP().fit(X, y)
    with pytest.raises(ValueError, match="unknown hyperparameter 'nu'"):
        gp.optimize_hyperparameters(bounds={"nu": (1, 2)})
    with pytest.raises(ValueError, match="0 < low <= high"):
        gp.optimize_hyperparameters(bounds={"alpha": (1.0, 0.1)})
    with pytest.raises(ValueError, match="at least 2"):
        StiffnessGP().fit(X[:1], y[:1]).optimize_hyperparameters()


def test_posterior_mean_at_the_observations():
    X, y = _bump_data(1, n=40)
    gp = StiffnessGP().fit(X, y)
    np.testing.assert_allclose(gp.predict_observed(), gp.predict(X), rtol=1e-10)


def test_a_log_gp_is_the_gp_of_log_stiffness_returned_in_n_per_m():
    X, y, Xq = random_data(9, n=40)
    log_gp = StiffnessGP(output="log").fit(X, y)
    ref = StiffnessGP().fit(X, np.log(y))
    mu, sigma = ref.predict(Xq, return_std=True)
    mean, std = log_gp.predict(Xq, return_std=True)
    # The posterior median exp(mu), and the delta method's exp(mu) sigma.
    np.testing.assert_allclose(mean, np.exp(mu), rtol=1e-12)
    np.testing.assert_allclose(std, np.exp(mu) * sigma, rtol=1e-12)
    np.testing.assert_allclose(log_gp.y_train_, y, rtol=1e-12)
    np.testing.assert_allclose(log_gp.latent_y_train_, np.log(y), rtol=1e-12)
    _, cov = log_gp.predict(Xq, return_cov=True)
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), std, rtol=1e-6)
    # Incremental, with a grid: the same as the full fit; the strategies'
    # latent grid is the log GP's own.
    inc = StiffnessGP(output="log").fit(X[:5], y[:5])
    inc.set_prediction_grid(Xq)
    for x_i, y_i in zip(X[5:], y[5:], strict=True):
        inc.add(x_i, y_i)
    np.testing.assert_allclose(inc.predict_grid(), mean, rtol=1e-9)
    np.testing.assert_allclose(inc.latent_grid(), mu, rtol=1e-9)
    np.testing.assert_allclose(inc.predict_observed(), np.exp(ref.predict_observed()), rtol=1e-9)
    # Its likelihood is that of the log data (what the optimizer maximizes).
    assert log_gp.log_marginal_likelihood() == pytest.approx(ref.log_marginal_likelihood())


def test_a_log_gp_refuses_what_it_cannot_take():
    X, y, _ = random_data(10, n=10)
    y[3] = -5.0
    with pytest.raises(ValueError, match="not positive: a log GP"):
        StiffnessGP(output="log").fit(X, y)
    with pytest.raises(ValueError, match="not positive: a log GP"):
        StiffnessGP(output="log").fit(X[:3], np.abs(y[:3])).add(X[3], 0.0)
    with pytest.raises(ValueError, match="output must be one of stiffness, log"):
        StiffnessGP(output="logarithm")
