"""The BRF-SN mixture model (SNMM) as a scikit-learn style estimator.

``p(x) = Σ_i ω_i φ(x | μ_i, Σ_i) Q(x) / c_i`` with Q the skewing function of an
:class:`~planners.occupancy.OccupancyMap` and c_i = ∫ φ_i Q dx the free mass of component i
(the paper's Definitions 3 and 4). The numerics live in :mod:`planners.brfsn`.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize
from sklearn.base import BaseEstimator, DensityMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from sklearn.utils.validation import check_is_fitted
from tqdm.auto import tqdm

from planners import brfsn
from planners.gaussian import check_covariances, precision_cholesky
from planners.occupancy import OccupancyMap
from planners.validation import check_points

__all__ = [
    "MAX_REJECTION_DRAWS",
    "MIN_FREE_MASS",
    "CoarseGridWarning",
    "ConvergenceWarning",
    "SkewNormalMixture",
]

#: The JSON format tag written by :meth:`SkewNormalMixture.save`.
JSON_FORMAT = "snmm-swarm/SkewNormalMixture"
JSON_VERSION = 1

#: A component whose free mass c_i = E_φ[Q] falls below this is treated as lost inside
#: the obstacles: its density is not defined to any useful accuracy on the grid and it can
#: not be sampled by rejection.
MIN_FREE_MASS = 1e-10

#: The grid is too coarse for a component whose smallest standard deviation is below this
#: many grid cells.
MIN_CELLS_PER_STD = 2.0

#: :meth:`SkewNormalMixture.sample` refuses a component whose rejection sampling would need
#: more Gaussian draws than this on average (about ten seconds' work).
MAX_REJECTION_DRAWS = 10**8


class CoarseGridWarning(UserWarning):
    """The quadrature grid is too coarse for a component's covariance."""


def _check_occupancy(occupancy: Any) -> OccupancyMap:
    if not isinstance(occupancy, OccupancyMap):
        raise ValueError(f"occupancy must be an OccupancyMap; got {type(occupancy).__name__}")
    return occupancy


def _check_weights(weights: Any, name: str = "weights", *, normalise: bool = True) -> np.ndarray:
    try:
        w = np.asarray(weights, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric (K,) array; got {weights!r}") from exc
    if w.ndim != 1 or w.shape[0] < 1:
        raise ValueError(f"{name} must have shape (K,) with K >= 1; got shape {w.shape}")
    if not np.isfinite(w).all() or (w <= 0).any():
        raise ValueError(f"{name} must be finite and positive; got {w.tolist()}")
    if abs(w.sum() - 1.0) > 1e-6:
        raise ValueError(f"{name} must sum to 1; got sum {w.sum():.8g} for {w.tolist()}")
    return w / w.sum() if normalise else w


def _check_means(means: Any, n_components: int, name: str = "means") -> np.ndarray:
    try:
        m = np.asarray(means, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric (K, 2) array; got {means!r}") from exc
    if m.shape != (n_components, 2):
        raise ValueError(f"{name} must have shape ({n_components}, 2); got {m.shape}")
    if not np.isfinite(m).all():
        raise ValueError(f"{name} holds non-finite values: {m.tolist()}")
    return m


def _check_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def _check_float(value: Any, name: str, *, positive: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number; got {value!r}") from exc
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        kind = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be a {kind} finite number; got {value!r}")
    return v


def _check_random_state(value: Any, name: str = "random_state") -> np.random.Generator:
    try:
        return np.random.default_rng(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{name} must be None, a non-negative integer or a numpy.random.Generator; "
            f"got {value!r}"
        ) from exc


_SOLVERS = ("lbfgs", "em")


class SkewNormalMixture(DensityMixin, BaseEstimator):
    """A mixture of BRF-SN distributions: Gaussians skewed by the probability of being free.

    ``p(x) = Σ_i ω_i φ(x | μ_i, Σ_i) Q(x) / c_i`` (the paper's BRF-SNMM), fitted by maximum
    likelihood. Every integral is a sum over the even grid of
    ``occupancy.quadrature(resolution)``.

    Parameters
    ----------
    n_components : int, default 1
        N_C, the number of BRF-SN components.
    occupancy : OccupancyMap
        The workspace and its skewing function Q(x).
    resolution : float, default 0.1
        Largest cell size of the even quadrature grid (the paper's Δx, Δy). A
        :class:`CoarseGridWarning` says when it is too coarse for a component.
    solver : {"lbfgs", "em"}, default "lbfgs"
        ``"em"`` is the paper's Algorithm 1: EM whose M-step is gradient descent on μ_i and
        L_i (Σ_i^-1 = L_i L_i^T) with fixed learning rates, ``inner_iter`` steps per E-step.
        ``"lbfgs"`` minimises the same negative log-likelihood with scipy's L-BFGS-B on the
        analytic gradient, over softmax weight logits, the means and the Cholesky factors of
        the precisions (log diagonal); it needs far fewer grid passes. Its box bounds keep
        every component's smallest standard deviation at least ``MIN_CELLS_PER_STD``
        grid cells (where the quadrature is accurate), its mean inside the workspace and
        its precision invertible; ``"em"`` has no such bounds.
    max_iter : int, default 200
        Outer iterations: E-steps (``"em"``, the paper's L_1) or L-BFGS iterations.
    tol : float, default 1e-6
        Convergence threshold on the change of the mean negative log-likelihood per
        iteration (``"em"``); for ``"lbfgs"``, scipy's ``ftol`` (the relative reduction of
        the mean negative log-likelihood in an iteration) is ``tol / 1000``, so that it
        stops no earlier than Algorithm 1 would.
    n_init : int, default 1
        Number of starts (each from scikit-learn's GaussianMixture with its own seed); the
        best fit is kept.
    reg_covar : float, default 1e-6
        Added to the diagonal of the covariances of the initial Gaussian mixture.
    inner_iter : int, default 10
        Gradient steps per M-step for ``"em"`` (the paper's L_2).
    learning_rate_mean : float, default 0.2
        λ_μ for ``"em"``, applied to the per-sample objective J̃ / N (the paper's λ_μ is
        this divided by N): μ_i <- μ_i - λ_μ ω_i Σ_i^-1 (E_fi[X] - μ̂_i).
    learning_rate_precision : float, default 0.1
        λ_L for ``"em"``, applied likewise: L_i <- L_i + λ_L ω_i (E_fi[(X-μ_i)(X-μ_i)^T] -
        Σ̂_i(μ_i)) L_i.
    weights_init, means_init, covariances_init : array-like, optional
        A start of shapes (K,), (K, 2), (K, 2, 2) instead of scikit-learn's GaussianMixture
        (give all three or none).
    random_state : None, int or numpy.random.Generator
        Seeds the initial Gaussian mixtures.
    verbose : bool, default False
        Show a progress bar.

    Attributes
    ----------
    weights_ : ndarray, shape (K,)
        ω_i.
    means_ : ndarray, shape (K, 2)
        μ_i, the means of the underlying Gaussians (not of the BRF-SN components).
    covariances_ : ndarray, shape (K, 2, 2)
        Σ_i of the underlying Gaussians.
    precisions_cholesky_ : ndarray, shape (K, 2, 2)
        L_i, lower triangular, Σ_i^-1 = L_i L_i^T.
    log_normalizers_ : ndarray, shape (K,)
        log c_i on the quadrature grid.
    converged_ : bool
    n_iter_ : int
        Iterations of the best start.
    lower_bound_ : float
        Mean log-likelihood of the training data at the best start's end.

    Examples
    --------
    >>> from planners import OccupancyMap, Rectangle, SkewNormalMixture
    >>> occ = OccupancyMap([Rectangle((9.5, 5), (12, 14))], bounds=((4, 2), (15, 17)))
    >>> truth = SkewNormalMixture.from_parameters(
    ...     [0.5, 0.5], [[9, 12], [9, 7]],
    ...     [[[1, 0.3], [0.3, 0.7]], [[1, -0.3], [-0.3, 0.7]]], occupancy=occ)
    >>> X, _ = truth.sample(300, random_state=0)
    >>> model = SkewNormalMixture(2, occupancy=occ, random_state=0).fit(X)
    >>> model.weights_.shape
    (2,)
    """

    def __init__(
        self,
        n_components: int = 1,
        *,
        occupancy: OccupancyMap,
        resolution: float = 0.1,
        solver: str = "lbfgs",
        max_iter: int = 200,
        tol: float = 1e-6,
        n_init: int = 1,
        reg_covar: float = 1e-6,
        inner_iter: int = 10,
        learning_rate_mean: float = 0.2,
        learning_rate_precision: float = 0.1,
        weights_init: Any = None,
        means_init: Any = None,
        covariances_init: Any = None,
        random_state: Any = None,
        verbose: bool = False,
    ) -> None:
        self.n_components = n_components
        self.occupancy = occupancy
        self.resolution = resolution
        self.solver = solver
        self.max_iter = max_iter
        self.tol = tol
        self.n_init = n_init
        self.reg_covar = reg_covar
        self.inner_iter = inner_iter
        self.learning_rate_mean = learning_rate_mean
        self.learning_rate_precision = learning_rate_precision
        self.weights_init = weights_init
        self.means_init = means_init
        self.covariances_init = covariances_init
        self.random_state = random_state
        self.verbose = verbose

    # -- construction -------------------------------------------------------------------

    @classmethod
    def from_parameters(
        cls,
        weights: Any,
        means: Any,
        covariances: Any,
        *,
        occupancy: OccupancyMap,
        resolution: float = 0.1,
        **kwargs: Any,
    ) -> SkewNormalMixture:
        """A fitted model with known parameters.

        Parameters
        ----------
        weights : array-like, shape (K,)
            Positive, summing to 1 (to within 1e-6; renormalised).
        means : array-like, shape (K, 2)
        covariances : array-like, shape (K, 2, 2)
            Symmetric positive definite.
        occupancy : OccupancyMap
        resolution : float, default 0.1
        **kwargs
            Further constructor arguments (used if the model is later refitted).

        Returns
        -------
        SkewNormalMixture

        Raises
        ------
        ValueError
            On malformed parameters, or when a component's free mass c_i is below
            :data:`MIN_FREE_MASS` (it lies inside the obstacles or outside the workspace).
        """
        w = _check_weights(weights)
        return cls._from_checked(w, means, covariances, occupancy, resolution, kwargs)

    @classmethod
    def _from_checked(cls, w, means, covariances, occupancy, resolution, kwargs):
        unknown = set(kwargs) - (set(cls._get_param_names()) - {"n_components", "occupancy"})
        if unknown:
            raise ValueError(
                f"unknown SkewNormalMixture arguments {sorted(unknown)}; expected some of "
                f"{sorted(set(cls._get_param_names()) - {'n_components', 'occupancy'})}"
            )
        model = cls(n_components=w.shape[0], occupancy=occupancy, resolution=resolution, **kwargs)
        model._check_hyperparameters()
        m = _check_means(means, w.shape[0])
        C = check_covariances(covariances, w.shape[0])
        if C.shape[1] != 2:
            raise ValueError(f"covariances must have shape (K, 2, 2); got {C.shape}")
        model._set_parameters(w, m, C)
        model.converged_ = True
        model.n_iter_ = 0
        return model

    def _check_hyperparameters(self) -> None:
        _check_int(self.n_components, "n_components", 1)
        _check_occupancy(self.occupancy)
        _check_float(self.resolution, "resolution", positive=True)
        if self.solver not in _SOLVERS:
            raise ValueError(f"solver must be one of {_SOLVERS}; got {self.solver!r}")
        _check_int(self.max_iter, "max_iter", 1)
        _check_float(self.tol, "tol", positive=False)
        _check_int(self.n_init, "n_init", 1)
        _check_float(self.reg_covar, "reg_covar", positive=False)
        _check_int(self.inner_iter, "inner_iter", 1)
        _check_float(self.learning_rate_mean, "learning_rate_mean", positive=True)
        _check_float(self.learning_rate_precision, "learning_rate_precision", positive=True)

    def _quadrature(self):
        return self.occupancy.quadrature(_check_float(self.resolution, "resolution", positive=True))

    def _set_parameters(self, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray):
        """Store parameters and the normalisers; check free masses and the grid."""
        L = precision_cholesky(covariances)
        quad = self._quadrature()
        log_c = brfsn._grid_log_weights(quad, means, L)[2]
        self._check_free_mass(log_c, means, covariances)
        self._warn_coarse_grid(covariances, quad.spacing)
        self.weights_ = weights
        self.means_ = means
        self.covariances_ = covariances
        self.precisions_cholesky_ = L
        self.log_normalizers_ = log_c

    def _check_free_mass(
        self, log_c: np.ndarray, means: np.ndarray, covariances: np.ndarray
    ) -> None:
        lost = np.flatnonzero(~(log_c >= math.log(MIN_FREE_MASS)))
        if not lost.size:
            return
        k = int(lost[0])
        mass = math.exp(log_c[k]) if np.isfinite(log_c[k]) else 0.0
        std = math.sqrt(max(float(np.linalg.eigvalsh(covariances[k])[0]), 0.0))
        cell = self._quadrature().resolution
        head = f"component {k} (mean {means[k].tolist()}) has free mass c = {mass:.3g} < "
        if std < MIN_CELLS_PER_STD * cell and self.occupancy.free_probability(means[k])[0] > 0:
            # Its mean is free: the grid, not the obstacles, lost it between the nodes.
            raise ValueError(
                f"{head}{MIN_FREE_MASS:g} on the quadrature grid, but its mean is free: its "
                f"smallest standard deviation {std:.3g} is below {MIN_CELLS_PER_STD:g} grid "
                f"cells ({cell:.3g} each), so the grid misses it. Use a finer resolution "
                f"(now {self.resolution!r}) or a wider covariance."
            )
        raise ValueError(
            f"{head}{MIN_FREE_MASS:g}: it lies inside the obstacles or outside the workspace. "
            "Move its mean into free space, widen its covariance, or use fewer components."
        )

    @staticmethod
    def _warn_coarse_grid(covariances: np.ndarray, spacing: tuple[float, float]) -> None:
        std = np.sqrt(np.linalg.eigvalsh(covariances)[:, 0])
        cell = max(spacing)
        for k in np.flatnonzero(std < MIN_CELLS_PER_STD * cell):
            warnings.warn(
                f"component {k} has smallest standard deviation {std[k]:.3g}, below "
                f"{MIN_CELLS_PER_STD:g} grid cells ({cell:.3g} each): its normaliser and "
                "moments are inaccurate. Use a finer resolution.",
                CoarseGridWarning,
                stacklevel=4,
            )

    # -- fitting ------------------------------------------------------------------------

    def _check_training_data(self, X: Any) -> tuple[np.ndarray, np.ndarray]:
        X = check_points(X)
        K = self.n_components
        if X.shape[0] < K:
            raise ValueError(
                f"X has {X.shape[0]} samples, fewer than n_components={K}; "
                "give more samples or fewer components"
            )
        distinct = np.unique(X, axis=0).shape[0]
        if distinct < K:
            raise ValueError(
                f"X has {distinct} distinct point(s) among its {X.shape[0]} samples, fewer "
                f"than n_components={K}; give more varied samples or fewer components"
            )
        q = self.occupancy.free_probability(X)
        bad = np.flatnonzero(q <= 0.0)
        if bad.size:
            raise ValueError(
                f"{bad.size} of {X.shape[0]} training samples lie where Q = 0 (inside an "
                f"obstacle or outside the workspace bounds {self.occupancy.bounds}), e.g. "
                f"rows {bad[:5].tolist()} at {X[bad[:5]].tolist()}; their likelihood is 0"
            )
        return X, np.log(q)

    def fit(self, X: Any, y: Any = None) -> SkewNormalMixture:
        """Estimate the parameters by maximum likelihood, starting from a Gaussian mixture.

        Parameters
        ----------
        X : array-like, shape (n_samples, 2)
            Training points, all where Q > 0.
        y : ignored

        Returns
        -------
        self

        Raises
        ------
        ValueError
            On bad hyperparameters or data (see :meth:`_check_training_data`), or when a
            component's free mass vanishes during fitting.

        Warns
        -----
        ConvergenceWarning
            When the best start did not converge within ``max_iter``.
        CoarseGridWarning
            When the grid is too coarse for a fitted component.
        """
        self._check_hyperparameters()
        X, log_q = self._check_training_data(X)
        rng = _check_random_state(self.random_state)
        quad = self._quadrature()
        best = None
        given = self._check_init()
        if given is None and X.shape[0] < 2:
            raise ValueError(
                f"X has {X.shape[0]} sample; the Gaussian-mixture start needs at least 2 "
                "(or give weights_init, means_init and covariances_init)"
            )
        for _ in range(self.n_init):
            seed = int(rng.integers(2**31 - 1))
            if given is not None:
                start = given
            else:
                gmm = GaussianMixture(
                    self.n_components,
                    covariance_type="full",
                    reg_covar=self.reg_covar,
                    random_state=seed,
                ).fit(X)
                start = (gmm.weights_, gmm.means_, gmm.covariances_)
            if self.solver == "lbfgs":
                result = self._fit_lbfgs(X, log_q, quad, *start)
            else:
                result = self._fit_em(X, log_q, quad, *start)
            if best is None or result[0] < best[0]:
                best = result
        nll, w, m, C, converged, n_iter = best
        self._set_parameters(w, m, C)
        self.converged_ = converged
        self.n_iter_ = n_iter
        self.lower_bound_ = -nll / X.shape[0]
        if not converged:
            hint = (
                "increase max_iter, or raise tol"
                if self.solver == "lbfgs"
                else "increase max_iter or inner_iter, raise the learning rates if the NLL "
                "falls steadily but slowly (lower them if it oscillates), or use "
                "solver='lbfgs'"
            )
            warnings.warn(
                f"SkewNormalMixture (solver={self.solver!r}) did not converge in "
                f"max_iter={self.max_iter} iterations (tol={self.tol:g}): {hint}.",
                ConvergenceWarning,
                stacklevel=2,
            )
        return self

    def _check_init(self):
        """The user's start (weights, means, covariances), validated, or None."""
        init = (self.weights_init, self.means_init, self.covariances_init)
        if all(v is None for v in init):
            return None
        if any(v is None for v in init):
            raise ValueError(
                "give all of weights_init, means_init and covariances_init, or none of them"
            )
        K = self.n_components
        w = _check_weights(self.weights_init, "weights_init")
        if w.shape[0] != K:
            raise ValueError(f"weights_init must have shape ({K},); got {w.shape}")
        m = _check_means(self.means_init, K, "means_init")
        C = check_covariances(self.covariances_init, K, "covariances_init")
        if C.shape[1] != 2:
            raise ValueError(f"covariances_init must have shape ({K}, 2, 2); got {C.shape}")
        return w, m, C

    def _fit_lbfgs(self, X, log_q, quad, weights, means, covariances):
        """Minimise the mean NLL with L-BFGS-B on the analytic gradient."""
        K, n = self.n_components, X.shape[0]
        rows, cols = np.tril_indices(2)
        diag = rows == cols
        L0 = precision_cholesky(covariances)
        tri0 = L0[:, rows, cols].copy()
        tri0[:, diag] = np.log(tri0[:, diag])  # the diagonal of a Cholesky factor is > 0
        # Keep every component's smallest standard deviation at least MIN_CELLS_PER_STD grid
        # cells, where the quadrature is accurate (and the likelihood's singularities, a
        # component collapsing onto a few samples, are out of reach): bounding each entry
        # of L by b gives trace(L L^T) <= 3 b^2, so the largest precision is <= 1 / s_min^2.
        s_min = MIN_CELLS_PER_STD * quad.resolution
        b = 1.0 / (math.sqrt(3.0) * s_min)
        # Keep the means in the workspace and the diagonal of L at least 1 / (10 D), D the
        # workspace's diagonal: det(L L^T) >= (10 D)^-4 keeps the precision invertible. On
        # near-uniform data the likelihood otherwise improves without end as a component's
        # mean runs off and its variance diverges (the truncated Gaussian tends to a tilted
        # plane), until the covariance is singular or the free mass vanishes.
        (x0, y0), (x1, y1) = self.occupancy.bounds
        log_l_min = min(-math.log(10.0 * math.hypot(x1 - x0, y1 - y0)), math.log(b) - 1.0)
        tri_bounds = [(log_l_min, math.log(b)) if dg else (-b, b) for dg in diag]
        bounds = [(None, None)] * K + [(x0, x1), (y0, y1)] * K + tri_bounds * K
        lower = np.array([-np.inf if lo is None else lo for lo, _ in bounds])
        upper = np.array([np.inf if hi is None else hi for _, hi in bounds])
        theta0 = np.concatenate(
            [np.log(weights) - np.log(weights).mean(), means.ravel(), tri0.ravel()]
        )
        theta0 = np.clip(theta0, lower, upper)

        def unpack(theta):
            logits = theta[:K]
            w = np.exp(logits - logits.max())
            w /= w.sum()
            mu = theta[K : 3 * K].reshape(K, 2)
            tri = theta[3 * K :].reshape(K, 3)
            L = np.zeros((K, 2, 2))
            L[:, rows, cols] = np.where(diag, np.exp(tri), tri)
            return w, mu, L

        def objective(theta):
            w, mu, L = unpack(theta)
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                nll, g_w, g_mu, g_L = brfsn.nll_gradients(X, log_q, quad, w, mu, L)
            if not np.isfinite(nll):
                return np.inf, np.zeros_like(theta)
            Nk = -g_w * w  # N_k
            g_logits = -(Nk - n * w)
            g_tri = g_L[:, rows, cols] * np.where(diag, L[:, rows, cols], 1.0)
            grad = np.concatenate([g_logits, g_mu.ravel(), g_tri.ravel()]) / n
            return nll / n, grad

        bar = tqdm(total=self.max_iter, disable=not self.verbose, desc="SNMM L-BFGS")
        res = minimize(
            objective,
            theta0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            callback=lambda *_: bar.update(1),
            options={"maxiter": self.max_iter, "ftol": self.tol * 1e-3, "gtol": 1e-8},
        )
        bar.close()
        w, mu, L = unpack(res.x)
        P = L @ np.swapaxes(L, 1, 2)
        C = np.linalg.inv(P)
        C = 0.5 * (C + np.swapaxes(C, 1, 2))
        # status 1: the iteration limit; status 2 (line search stalls) happens at the optimum
        # when the grid's round-off dominates the remaining decrease.
        converged = res.status != 1 and bool(np.isfinite(res.fun))
        return float(res.fun) * n, w, mu, C, converged, int(res.nit)

    def _fit_em(self, X, log_q, quad, weights, means, covariances):
        """The paper's Algorithm 1: EM with gradient-descent M-steps on μ_i and L_i.

        The inner loops of the components (the algorithm's ``for i = 1 to N_C``) are run
        side by side: given Γ, component i's gradients depend only on (μ_i, L_i), so this is
        the same computation.
        """
        n = X.shape[0]
        lr_mu, lr_L = self.learning_rate_mean, self.learning_rate_precision
        w, mu, C = weights.copy(), means.copy(), covariances.copy()
        prev = np.inf
        converged = False
        bar = tqdm(total=self.max_iter, disable=not self.verbose, desc="SNMM EM")
        n_iter = 0
        for n_iter in range(1, self.max_iter + 1):
            L = precision_cholesky(C)
            log_c = brfsn._grid_log_weights(quad, mu, L)[2]
            self._check_em_step(log_c, mu, C, n_iter)
            log_prob, resp = brfsn.responsibilities(
                X, self.occupancy, w, mu, None, log_c, prec_chol=L
            )
            nll = -float(np.sum(log_prob))
            if abs(prev - nll) / n < self.tol:
                converged = True
                break
            prev = nll
            w = resp.mean(axis=0)  # eq. cal_omega_k
            for _ in range(self.inner_iter):
                L = precision_cholesky(C)
                _, g_mu, g_L = brfsn.m_step_gradients(X, resp, quad, mu, L)
                mu = mu - lr_mu * g_mu / n  # eq. update_mu
                L = L - lr_L * g_L / n
                P = L @ np.swapaxes(L, 1, 2)
                C = np.linalg.inv(P)  # eq. update_Sigma
                C = 0.5 * (C + np.swapaxes(C, 1, 2))
                if not np.all(np.linalg.eigvalsh(C)[:, 0] > 0):
                    raise ValueError(
                        "Algorithm 1 produced a covariance that is not positive definite; "
                        f"lower learning_rate_precision (now {lr_L:g})"
                    )
            bar.update(1)
        bar.close()
        L = precision_cholesky(C)
        log_c = brfsn._grid_log_weights(quad, mu, L)[2]
        self._check_free_mass(log_c, mu, C)
        log_prob = brfsn.log_density(X, self.occupancy, w, mu, None, log_c, prec_chol=L)
        return -float(np.sum(log_prob)), w, mu, C, converged, n_iter

    def _check_em_step(self, log_c: np.ndarray, mu: np.ndarray, C: np.ndarray, n_iter: int) -> None:
        if not np.all(np.isfinite(mu)) or not np.all(np.isfinite(log_c)):
            raise ValueError(
                f"Algorithm 1 diverged at iteration {n_iter} (non-finite parameters): lower "
                f"learning_rate_mean (now {self.learning_rate_mean:g}) and "
                f"learning_rate_precision (now {self.learning_rate_precision:g})"
            )
        try:
            self._check_free_mass(log_c, mu, C)
        except ValueError as exc:
            raise ValueError(
                f"Algorithm 1 at iteration {n_iter}: {exc} If the fit diverged, lower "
                f"learning_rate_mean (now {self.learning_rate_mean:g}) and "
                f"learning_rate_precision (now {self.learning_rate_precision:g})."
            ) from exc

    # -- evaluation ---------------------------------------------------------------------

    def _joint(self, X: Any) -> np.ndarray:
        check_is_fitted(self, ["weights_", "means_", "covariances_", "log_normalizers_"])
        X = check_points(X)
        return brfsn.component_log_densities(
            X,
            self.occupancy,
            self.weights_,
            self.means_,
            None,
            self.log_normalizers_,
            prec_chol=self.precisions_cholesky_,
        )

    def score_samples(self, X: Any) -> np.ndarray:
        """Log density log p(x) of each point.

        Parameters
        ----------
        X : array-like, shape (n, 2)

        Returns
        -------
        ndarray, shape (n,)
            -inf inside obstacles and outside the workspace (where Q = 0).
        """
        return brfsn._row_logsumexp(self._joint(X))

    def score(self, X: Any, y: Any = None) -> float:
        """Mean log-likelihood of the points (-inf if any lies where Q = 0).

        Raises
        ------
        ValueError
            If X holds no points (the mean is undefined).
        """
        X = check_points(X)
        if X.shape[0] == 0:
            raise ValueError("X holds no points; the mean log-likelihood needs at least one")
        return float(np.mean(self.score_samples(X)))

    def predict_proba(self, X: Any) -> np.ndarray:
        """Responsibilities γ_ni (the paper's eq. gamma_n_i), shape (n, K).

        Uniform 1/K for points where p = 0.
        """
        return brfsn._normalise_joint(self._joint(X))[1]

    def predict(self, X: Any) -> np.ndarray:
        """The most responsible component of each point, shape (n,) of int."""
        return np.argmax(self.predict_proba(X), axis=1)

    def _n_parameters(self) -> int:
        K = self.weights_.shape[0]
        return (K - 1) + 2 * K + 3 * K

    def bic(self, X: Any) -> float:
        """Bayesian information criterion, ``-2 log L + p ln n`` with p = 6K - 1."""
        X = check_points(X)
        return -2.0 * self.score(X) * X.shape[0] + self._n_parameters() * math.log(X.shape[0])

    def aic(self, X: Any) -> float:
        """Akaike information criterion, ``-2 log L + 2 p`` with p = 6K - 1."""
        X = check_points(X)
        return -2.0 * self.score(X) * X.shape[0] + 2.0 * self._n_parameters()

    # -- sampling -----------------------------------------------------------------------

    def sample(self, n_samples: int = 1, random_state: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Draw points from the mixture.

        Component counts are multinomial in ω; each component draws Gaussian points and
        accepts each with probability Q(x) (rejection sampling of φ Q / c), so points never
        fall where Q = 0.

        Parameters
        ----------
        n_samples : int, >= 1
        random_state : None, int or numpy.random.Generator
            Same seed, same points.

        Returns
        -------
        X : ndarray, shape (n_samples, 2)
        labels : ndarray, shape (n_samples,) of int
            The component of each point, sorted by component like scikit-learn's.

        Raises
        ------
        ValueError
            If a component's free mass is below :data:`MIN_FREE_MASS`, or so small that
            rejection would need more than :data:`MAX_REJECTION_DRAWS` Gaussian draws on
            average (the component lies almost entirely inside the obstacles).
        """
        check_is_fitted(self, ["weights_", "means_", "covariances_", "log_normalizers_"])
        n_samples = _check_int(n_samples, "n_samples", 1)
        self._check_free_mass(self.log_normalizers_, self.means_, self.covariances_)
        rng = _check_random_state(random_state)
        counts = rng.multinomial(n_samples, self.weights_)
        expected_draws = counts / np.exp(self.log_normalizers_)
        for k in np.flatnonzero(expected_draws > MAX_REJECTION_DRAWS):
            raise ValueError(
                f"component {k} (mean {self.means_[k].tolist()}) has free mass "
                f"c = {math.exp(self.log_normalizers_[k]):.3g}: rejection sampling of its "
                f"{counts[k]} points would need about {expected_draws[k]:.3g} Gaussian draws "
                f"(more than MAX_REJECTION_DRAWS = {MAX_REJECTION_DRAWS:g}). It lies almost "
                "entirely inside the obstacles or outside the workspace."
            )
        chunks, labels = [], []
        for k, count in enumerate(counts):
            if count == 0:
                continue
            accept_rate = math.exp(self.log_normalizers_[k])
            got: list[np.ndarray] = []
            have = 0
            for _ in range(10_000):
                batch = int(min(1.2 * (count - have) / accept_rate + 16, 1_000_000))
                draws = rng.multivariate_normal(self.means_[k], self.covariances_[k], size=batch)
                keep = rng.random(batch) < self.occupancy.free_probability(draws)
                got.append(draws[keep])
                have += int(keep.sum())
                if have >= count:
                    break
            else:  # pragma: no cover - only with a wildly wrong normaliser
                raise RuntimeError(f"rejection sampling of component {k} did not finish")
            chunks.append(np.concatenate(got)[:count])
            labels.append(np.full(count, k, dtype=np.int64))
        return np.concatenate(chunks), np.concatenate(labels)

    # -- serialisation ------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description: hyperparameters, occupancy map and fitted parameters."""
        check_is_fitted(self, ["weights_", "means_", "covariances_", "log_normalizers_"])
        params = self.get_params()
        params.pop("occupancy")
        params.pop("n_components")
        for key, value in params.items():
            if isinstance(value, np.generic):  # numpy scalars are not JSON-serialisable
                params[key] = value.item()
        if not (params["random_state"] is None or isinstance(params["random_state"], int)):
            params["random_state"] = None  # a Generator is not serialisable
        for key in ("weights_init", "means_init", "covariances_init"):
            if params[key] is not None:
                params[key] = np.asarray(params[key], dtype=np.float64).tolist()
        return {
            "format": JSON_FORMAT,
            "version": JSON_VERSION,
            "params": params,
            "occupancy": self.occupancy.to_dict(),
            "weights": self.weights_.tolist(),
            "means": self.means_.tolist(),
            "covariances": self.covariances_.tolist(),
            "converged": bool(getattr(self, "converged_", True)),
            "n_iter": int(getattr(self, "n_iter_", 0)),
        }

    @classmethod
    def from_dict(cls, data: Any) -> SkewNormalMixture:
        """Read the dictionary written by :meth:`to_dict`.

        Raises
        ------
        ValueError
            On a wrong format tag or version, missing or unknown keys, or malformed values.
        """
        if not isinstance(data, dict):
            raise ValueError(
                f"a SkewNormalMixture must be a JSON object; got {type(data).__name__}"
            )
        required = {"format", "version", "params", "occupancy", "weights", "means", "covariances"}
        known = required | {"converged", "n_iter"}
        missing, unknown = required - set(data), set(data) - known
        if missing:
            raise ValueError(f"SkewNormalMixture JSON is missing keys {sorted(missing)}")
        if unknown:
            raise ValueError(f"SkewNormalMixture JSON has unknown keys {sorted(unknown)}")
        if data["format"] != JSON_FORMAT:
            raise ValueError(f"format must be {JSON_FORMAT!r}; got {data['format']!r}")
        if data["version"] != JSON_VERSION:
            raise ValueError(f"unsupported version {data['version']!r}; expected {JSON_VERSION}")
        params = data["params"]
        if not isinstance(params, dict):
            raise ValueError(f"'params' must be an object; got {params!r}")
        allowed = set(cls._get_param_names()) - {"occupancy", "n_components"}
        bad = set(params) - allowed
        if bad:
            raise ValueError(f"unknown params {sorted(bad)}; expected some of {sorted(allowed)}")
        occupancy = OccupancyMap.from_dict(data["occupancy"])
        w = _check_weights(data["weights"], normalise=False)
        params = dict(params)
        resolution = params.pop("resolution", 0.1)
        model = cls._from_checked(
            w, data["means"], data["covariances"], occupancy, resolution, params
        )
        converged = data.get("converged", True)
        if not isinstance(converged, bool):
            raise ValueError(f"'converged' must be true or false; got {converged!r}")
        model.converged_ = converged
        model.n_iter_ = _check_int(data.get("n_iter", 0), "n_iter", 0)
        return model

    def to_json(self) -> str:
        """The model as a JSON string (floats written exactly)."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> SkewNormalMixture:
        """Read a model from the string written by :meth:`to_json`."""
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, TypeError) as exc:
            raise ValueError(f"not a valid SkewNormalMixture JSON document: {exc}") from exc
        return cls.from_dict(data)

    def save(self, path: str | Path) -> None:
        """Write the model to a JSON file."""
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> SkewNormalMixture:
        """Read a model from a JSON file written by :meth:`save`."""
        try:
            text = Path(path).read_text()
        except UnicodeDecodeError as exc:
            raise ValueError(f"{path} is not a text JSON file: {exc}") from exc
        try:
            return cls.from_json(text)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
