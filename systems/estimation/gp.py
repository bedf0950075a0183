"""Gaussian-process regression of stiffness over the probed surface."""

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular
from scipy.optimize import minimize
from scipy.spatial.distance import cdist

from systems.estimation.constants import GP_OUTPUTS

# Bounds of the type-II maximum-likelihood hyperparameters
# (``StiffnessGP.optimize_hyperparameters``): the length-scale, m (from a
# sixth of the paper's 3 mm to a whole ROI), the prior standard deviation of
# the standardized process, and the noise variance in its units.
DEFAULT_HYPERPARAMETER_BOUNDS = {
    "length_scale": (0.5e-3, 30e-3),
    "sigma_f": (0.1, 10.0),
    "alpha": (1e-4, 1.0),
}
_HYPERPARAMETERS = tuple(DEFAULT_HYPERPARAMETER_BOUNDS)  # the order theta holds them in


def squared_exponential(XA, XB, length_scale, sigma_f):
    """k(x, x') = sigma_f^2 exp(-|x - x'|^2 / (2 l^2)), shape (len(XA), len(XB))."""
    d2 = cdist(
        np.asarray(XA, float) / length_scale,
        np.asarray(XB, float) / length_scale,
        metric="sqeuclidean",
    )
    return sigma_f**2 * np.exp(-0.5 * d2)


class StiffnessGP:
    """Zero-mean GP with a squared-exponential kernel over probe positions.

    The kernel is the standard one,
    k(x, x') = sigma_f^2 exp(-|x - x'|^2 / (2 l^2)).
    Ayvali et al. (2016) print it in their eq. (1) as
    sigma_f exp(-|x - x'| / (2 l^2)): without the square on the distance and
    with sigma_f unsquared. We take that as a misprint: with the distance
    unsquared the kernel is not the squared exponential they name, and its
    units do not work out.

    The paper's sigma_f = 1 only means something if the outputs have unit
    scale, and stiffness does not (20 to 400 N/m in real tissue). With
    ``normalize_y=True`` (the default) the outputs are standardized by the
    mean and standard deviation of the observations so far, the GP runs on
    the standardized values (prior variance sigma_f^2, observation noise
    variance ``alpha``, both in units of the observations' variance), and
    predictions are returned in N/m. This is scikit-learn's ``normalize_y``.
    The zero prior mean is then the mean of the observations.

    Parameters
    ----------
    length_scale : float, default=3e-3
        Kernel length-scale l in m (the paper: 3 mm, about the probe's tip).
    sigma_f : float, default=1.0
        Prior standard deviation of the (standardized) process.
    alpha : float, default=1e-2
        Observation-noise variance added to the kernel diagonal, in the units
        of the standardized outputs (1e-2: a noise of 10% of the spread of
        the observed stiffness). Increase it if the kernel matrix is reported
        not positive definite.
    normalize_y : bool, default=True
        Standardize the outputs (see above).
    output : {"stiffness", "log"}, default="stiffness"
        What the GP models: the stiffness itself (the paper), or its
        logarithm. Stiffness is positive and spreads over decades, and its
        features are contrasts (twice the surroundings), which a log makes
        additive; on the recorded sets the marginal likelihood prefers it
        (silicone, 119 probes: -66.6 against -145.6 at the optimum, before
        the log's Jacobian). With "log" the GP runs on log(y) (standardized as
        above) and the predictions are returned in N/m: the mean as
        exp(mu), the posterior median, and the std by the delta method,
        exp(mu) sigma. The strategies see the GP's own (latent) values
        (``latent_grid``, ``latent_observed``, ``to_latent``).

    Attributes
    ----------
    X_train_ : ndarray of shape (n_samples, n_features)
    y_train_ : ndarray of shape (n_samples,)
    L_ : ndarray of shape (n_samples, n_samples)
        Lower Cholesky factor of K(X, X) + alpha I.
    """

    def __init__(
        self, length_scale=3e-3, sigma_f=1.0, alpha=1e-2, normalize_y=True, output="stiffness"
    ):
        if output not in GP_OUTPUTS:
            raise ValueError(f"output must be one of {', '.join(GP_OUTPUTS)}, not {output!r}")
        self.length_scale = length_scale
        self.sigma_f = sigma_f
        self.alpha = alpha
        self.normalize_y = normalize_y
        self.output = output

    # -- the latent space ------------------------------------------------

    def to_latent(self, y):
        """Stiffness (N/m) to the GP's own values: itself, or its log."""
        return np.log(y) if self.output == "log" else np.asarray(y, dtype=float)

    def from_latent(self, v):
        """The GP's own values to stiffness, N/m."""
        return np.exp(v) if self.output == "log" else np.asarray(v, dtype=float)

    def _latent_of(self, y):
        """``to_latent`` of observations, checked: a log GP takes positive ones only."""
        y = np.asarray(y, dtype=float)
        if self.output == "log" and np.any(y <= 0):
            raise ValueError(
                f"stiffness {y[y <= 0].flat[0]} N/m is not positive: a log GP cannot take it "
                "(drop the probe, or use output='stiffness')"
            )
        return self.to_latent(y)

    def _to_stiffness(self, mean, std=None):
        """Latent mean (and std) to N/m: exp(mu), exp(mu) sigma for the log."""
        if self.output != "log":
            return mean if std is None else (mean, std)
        value = np.exp(mean)
        return value if std is None else (value, value * std)

    # -- fitting ---------------------------------------------------------

    def fit(self, X, y):
        """Condition the GP on observations.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Probe positions, m.
        y : array-like of shape (n_samples,)
            Stiffness at each position, N/m.

        Returns
        -------
        self : StiffnessGP
        """
        X, y = self._validate(X, y)
        return self._fit_latent(X, self._latent_of(y))

    def _fit_latent(self, X, y):
        """``fit`` on observations already in the GP's own values."""
        n = len(y)
        self._n = n
        self._d = X.shape[1]
        self._X = np.empty((max(16, n), self._d))
        self._y = np.empty(max(16, n))
        self._L = np.zeros((max(16, n), max(16, n)))
        self._X[:n] = X
        self._y[:n] = y
        if n:
            K = self._kernel(X, X)
            K[np.diag_indices_from(K)] += self.alpha
            try:
                self._L[:n, :n] = cholesky(K, lower=True)
            except LinAlgError as err:
                raise LinAlgError(
                    "The kernel matrix K(X, X) + alpha I is not positive definite "
                    f"(alpha={self.alpha}): two probes are (nearly) at the same "
                    "place; increase the noise term `alpha`."
                ) from err
        # Rasmussen & Williams Alg. 2.1, line 3, split by linearity so that a
        # change of the output normalization costs nothing:
        # L^-1 y_norm = (L^-1 y - m L^-1 1) / s.
        self._beta_y = np.empty(self._L.shape[0])
        self._beta_1 = np.empty(self._L.shape[0])
        if n:
            L = self._L[:n, :n]
            self._beta_y[:n] = solve_triangular(L, y, lower=True)
            self._beta_1[:n] = solve_triangular(L, np.ones(n), lower=True)
        self._grid = None
        if getattr(self, "_grid_X", None) is not None:
            self.set_prediction_grid(self._grid_X)
        return self

    def add(self, x, y):
        """Add one observation, extending the Cholesky factor in O(n^2).

        Equal to ``fit`` on all observations so far (to rounding); with a
        prediction grid set, its cached posterior is updated in O(n m).

        Parameters
        ----------
        x : array-like of shape (n_features,)
        y : float

        Returns
        -------
        self : StiffnessGP
        """
        if not hasattr(self, "_n"):
            x = np.asarray(x, float).reshape(1, -1)
            return self._fit_latent(np.empty((0, x.shape[1])), np.empty(0)).add(x[0], y)
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self._d,):
            raise ValueError(f"x has {x.size} coordinates but the GP was fitted on {self._d}")
        if not (np.all(np.isfinite(x)) and np.isfinite(y)):
            raise ValueError(f"observation ({x}, {y}) is not finite: drop it first")
        y = float(self._latent_of(y))
        n = self._n
        if n == self._L.shape[0]:
            self._grow(2 * n)
        k = self._kernel(self._X[:n], x[None, :])[:, 0]
        l = solve_triangular(self._L[:n, :n], k, lower=True) if n else k
        l_nn2 = self.sigma_f**2 + self.alpha - l @ l
        if l_nn2 <= 1e-12 * (self.sigma_f**2 + self.alpha):
            raise LinAlgError(
                f"Adding x={x} makes the kernel matrix not positive definite: it "
                "repeats an earlier probe; increase the noise term `alpha`."
            )
        l_nn = np.sqrt(l_nn2)
        self._L[n, :n] = l
        self._L[n, n] = l_nn
        self._X[n] = x
        self._y[n] = y
        self._beta_y[n] = (y - l @ self._beta_y[:n]) / l_nn
        self._beta_1[n] = (1.0 - l @ self._beta_1[:n]) / l_nn
        if self._grid is not None:
            g = self._grid
            if n == g["V"].shape[0]:
                V = np.empty((2 * n, g["V"].shape[1]))
                V[:n] = g["V"][:n]
                g["V"] = V
            k_grid = self._kernel(x[None, :], self._grid_X)[0]
            v = (k_grid - l @ g["V"][:n]) / l_nn
            g["V"][n] = v
            g["a_y"] += v * self._beta_y[n]
            g["a_1"] += v * self._beta_1[n]
            g["q"] += v * v
        self._n = n + 1
        return self

    # -- prediction ------------------------------------------------------

    def predict(self, X, return_std=False, return_cov=False):
        """Posterior mean (and std or covariance) at X, in N/m.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
        return_std : bool
        return_cov : bool

        Returns
        -------
        mean : ndarray of shape (n_queries,)
        std : ndarray of shape (n_queries,), if return_std
        cov : ndarray of shape (n_queries, n_queries), if return_cov
        """
        if return_std and return_cov:
            raise ValueError("ask for return_std or return_cov, not both")
        X = np.asarray(X, dtype=float)
        if X.ndim != 2:
            raise ValueError(f"X must be 2-D (n_queries, n_features); got {X.shape}")
        n = getattr(self, "_n", 0)
        m, s = self._normalization()
        if n:
            W = solve_triangular(self._L[:n, :n], self._kernel(self._X[:n], X), lower=True)
            mean = m + s * (W.T @ self._beta_norm())
        else:
            W = np.zeros((0, len(X)))
            mean = np.full(len(X), m)
        if return_cov:
            cov = s**2 * (self._kernel(X, X) - W.T @ W)
            value = self._to_stiffness(mean)
            if self.output == "log":
                cov = value[:, None] * cov * value[None, :]
            return value, cov
        if return_std:
            var = self.sigma_f**2 - np.einsum("ij,ij->j", W, W)
            return self._to_stiffness(mean, s * np.sqrt(np.clip(var, 0.0, None)))
        return self._to_stiffness(mean)

    def predict_observed(self):
        """Posterior mean at the observations themselves, N/m, in O(n^2)."""
        return self._to_stiffness(self.latent_observed())

    def latent_observed(self):
        """``predict_observed`` in the GP's own values (``to_latent``).

        mu(X) = K (K + alpha I)^-1 y = y - alpha (K + alpha I)^-1 y (in the
        standardized units), one triangular solve on the cached factor.
        """
        n = self.n_samples_
        if n == 0:
            return np.empty(0)
        m, s = self._normalization()
        w = solve_triangular(self._L[:n, :n], self._beta_norm(), lower=True, trans="T")
        return self._y[:n] - s * self.alpha * w

    def set_prediction_grid(self, X_grid):
        """Cache the posterior on a fixed grid (the candidates), kept by ``add``.

        Costs O(n m) memory; ``predict_grid`` is then O(m) and ``add`` O(n m).

        Parameters
        ----------
        X_grid : array-like of shape (n_grid, n_features)

        Returns
        -------
        self : StiffnessGP
        """
        self._grid_X = np.asarray(X_grid, dtype=float)
        n = getattr(self, "_n", 0)
        if not hasattr(self, "_n"):
            self.fit(np.empty((0, self._grid_X.shape[1])), np.empty(0))
            return self
        V = np.empty((max(self._L.shape[0], 1), len(self._grid_X)))
        if n:
            V[:n] = solve_triangular(
                self._L[:n, :n], self._kernel(self._X[:n], self._grid_X), lower=True
            )
        self._grid = {
            "V": V,
            "a_y": V[:n].T @ self._beta_y[:n],
            "a_1": V[:n].T @ self._beta_1[:n],
            "q": np.einsum("ij,ij->j", V[:n], V[:n]),
        }
        return self

    def predict_grid(self, return_std=False):
        """Posterior mean (and std) on the grid given to ``set_prediction_grid``, N/m."""
        if return_std:
            return self._to_stiffness(*self.latent_grid(return_std=True))
        return self._to_stiffness(self.latent_grid())

    def latent_grid(self, return_std=False):
        """``predict_grid`` in the GP's own values (``to_latent``)."""
        if getattr(self, "_grid", None) is None:
            raise RuntimeError("no prediction grid: call set_prediction_grid first")
        g = self._grid
        m, s = self._normalization()
        # mean = m + s k^T K^-1 (y - m) / s; the scale cancels.
        mean = m + (g["a_y"] - m * g["a_1"])
        if return_std:
            var = self.sigma_f**2 - g["q"]
            return mean, s * np.sqrt(np.clip(var, 0.0, None))
        return mean

    # -- hyperparameters -------------------------------------------------

    def log_marginal_likelihood(self, theta=None, eval_gradient=False):
        """log p(y | X, theta) of the (standardized) observations.

        Rasmussen & Williams eq. (5.8), with the gradient of eq. (5.9).

        Parameters
        ----------
        theta : array-like of shape (3,), optional
            log(length_scale), log(sigma_f), log(alpha); default the GP's own.
        eval_gradient : bool
            Also return the gradient with respect to theta.

        Returns
        -------
        lml : float
        grad : ndarray of shape (3,), if eval_gradient
        """
        n = self.n_samples_
        if n == 0:
            raise ValueError("no observations: fit the GP first")
        if theta is None:
            theta = np.log([self.length_scale, self.sigma_f, self.alpha])
        length_scale, sigma_f, alpha = np.exp(np.asarray(theta, dtype=float))
        X = self.X_train_
        m, s = self._normalization()
        y = (self.latent_y_train_ - m) / s
        d2 = cdist(X / length_scale, X / length_scale, metric="sqeuclidean")
        Kf = sigma_f**2 * np.exp(-0.5 * d2)
        K = Kf + alpha * np.eye(n)
        try:
            L = cholesky(K, lower=True)
        except LinAlgError:
            return (-np.inf, np.zeros(3)) if eval_gradient else -np.inf
        a = cho_solve((L, True), y)
        lml = -0.5 * y @ a - np.log(np.diag(L)).sum() - 0.5 * n * np.log(2 * np.pi)
        if not eval_gradient:
            return float(lml)
        W = np.outer(a, a) - cho_solve((L, True), np.eye(n))
        dK = (Kf * d2, 2.0 * Kf, alpha * np.eye(n))
        grad = np.array([0.5 * np.einsum("ij,ji->", W, D) for D in dK])
        return float(lml), grad

    def optimize_hyperparameters(self, bounds=None, n_restarts=2, seed=0):
        """Set the hyperparameters to their type-II maximum likelihood, and refit.

        Maximizes ``log_marginal_likelihood`` over log(length_scale),
        log(sigma_f), log(alpha) within ``bounds`` with L-BFGS-B, from the
        current values and ``n_restarts`` log-uniform draws (as
        scikit-learn's ``GaussianProcessRegressor(n_restarts_optimizer=)``),
        then conditions on the same observations with the optimum.

        Parameters
        ----------
        bounds : dict, optional
            (low, high) per name in ``DEFAULT_HYPERPARAMETER_BOUNDS``.
        n_restarts : int
            Random starts besides the current values.
        seed : int
            Seed of the random starts.

        Returns
        -------
        self : StiffnessGP
        """
        bounds = {**DEFAULT_HYPERPARAMETER_BOUNDS, **(bounds or {})}
        for name, (lo, hi) in bounds.items():
            if name not in DEFAULT_HYPERPARAMETER_BOUNDS:
                raise ValueError(
                    f"unknown hyperparameter {name!r}: bound one of {list(_HYPERPARAMETERS)}"
                )
            if not 0 < lo <= hi:
                raise ValueError(f"bounds of {name} must be 0 < low <= high; got ({lo}, {hi})")
        log_bounds = np.log([bounds[name] for name in _HYPERPARAMETERS])
        if self.n_samples_ < 2:
            raise ValueError(
                f"{self.n_samples_} observation(s): the marginal likelihood needs at least 2"
            )
        start = np.clip(
            np.log([self.length_scale, self.sigma_f, self.alpha]),
            log_bounds[:, 0],
            log_bounds[:, 1],
        )
        rng = np.random.default_rng(seed)
        starts = [start] + [
            rng.uniform(log_bounds[:, 0], log_bounds[:, 1]) for _ in range(n_restarts)
        ]

        def objective(theta):
            lml, grad = self.log_marginal_likelihood(theta, eval_gradient=True)
            if not np.isfinite(lml):
                return 1e25, np.zeros(3)
            return -lml, -grad

        best = None
        for x0 in starts:
            res = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=log_bounds)
            if best is None or res.fun < best.fun:
                best = res
        self.length_scale, self.sigma_f, self.alpha = (float(v) for v in np.exp(best.x))
        self.log_marginal_likelihood_value_ = -float(best.fun)
        return self._fit_latent(self.X_train_.copy(), self.latent_y_train_.copy())

    # -- state -----------------------------------------------------------

    @property
    def n_samples_(self):
        return getattr(self, "_n", 0)

    @property
    def X_train_(self):
        return self._X[: self.n_samples_]

    @property
    def y_train_(self):
        """The observations, N/m."""
        return self.from_latent(self.latent_y_train_)

    @property
    def latent_y_train_(self):
        """The observations in the GP's own values (``to_latent``)."""
        return self._y[: self.n_samples_]

    @property
    def L_(self):
        n = self.n_samples_
        return self._L[:n, :n]

    # -- internals -------------------------------------------------------

    def _kernel(self, XA, XB):
        return squared_exponential(XA, XB, self.length_scale, self.sigma_f)

    def _normalization(self):
        n = getattr(self, "_n", 0)
        if not self.normalize_y or n == 0:
            return 0.0, 1.0
        y = self._y[:n]
        s = y.std()
        # scikit-learn's _handle_zeros_in_scale: a constant output keeps scale 1.
        return float(y.mean()), float(s) if s > 10 * np.finfo(float).eps else 1.0

    def _beta_norm(self):
        n = self._n
        m, s = self._normalization()
        return (self._beta_y[:n] - m * self._beta_1[:n]) / s

    def _grow(self, capacity):
        n = self._n
        L = np.zeros((capacity, capacity))
        L[:n, :n] = self._L[:n, :n]
        self._L = L
        for name in ("_X", "_y", "_beta_y", "_beta_1"):
            old = getattr(self, name)
            new = np.empty((capacity,) + old.shape[1:])
            new[:n] = old[:n]
            setattr(self, name, new)

    def _validate(self, X, y):
        X = np.asarray(X, dtype=float)
        y = np.asarray(y, dtype=float).reshape(-1)
        if X.ndim != 2:
            raise ValueError(f"X must be 2-D (n_samples, n_features); got {X.shape}")
        if len(X) != len(y):
            raise ValueError(f"X has {len(X)} rows but y has {len(y)} values")
        bad = ~(np.all(np.isfinite(X), axis=1) & np.isfinite(y))
        if bad.any():
            raise ValueError(
                f"rows {np.flatnonzero(bad).tolist()} of (X, y) are not finite: "
                "drop rejected probes before fitting"
            )
        return X, y
