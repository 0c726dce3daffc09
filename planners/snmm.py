"""The BRF-SN mixture model (SNMM) as a scikit-learn style estimator.

``p(x) = Σ_i ω_i φ(x | μ_i, Σ_i) Q(x) / c_i`` with Q the skewing function of an
:class:`~planners.occupancy.OccupancyMap` and c_i = ∫ φ_i Q dx the free mass of component i
(the paper's Definitions 3 and 4). The likelihood and its gradients live in
:mod:`planners.brfsn`, the fitting loop and its solvers in :mod:`planners.fitting`, the
JSON format in :mod:`planners.serialization`.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, DensityMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.validation import check_is_fitted

from planners import brfsn, fitting, numerics, serialization
from planners._inputs import check_weights
from planners.brfsn import MAX_REJECTION_DRAWS
from planners.fitting import MIN_CELLS_PER_STD, check_random_state
from planners.numerics import check_covariances, precision_cholesky
from planners.obstacles import MAX_COORDINATE
from planners.occupancy import OccupancyMap
from planners.validation import (
    check_array,
    check_bool,
    check_choice,
    check_float,
    check_int,
    check_points,
)

__all__ = [
    "MAX_REJECTION_DRAWS",
    "MIN_FREE_MASS",
    "CoarseGridWarning",
    "ConvergenceWarning",
    "SkewNormalMixture",
]

#: A component whose free mass c_i = E_φ[Q] falls below this is treated as lost inside
#: the obstacles: its density is not defined to any useful accuracy on the grid and it can
#: not be sampled by rejection.
MIN_FREE_MASS = 1e-10


class CoarseGridWarning(UserWarning):
    """The quadrature grid is too coarse for a component's covariance."""


def _check_occupancy(occupancy: Any) -> OccupancyMap:
    if not isinstance(occupancy, OccupancyMap):
        raise ValueError(f"occupancy must be an OccupancyMap; got {type(occupancy).__name__}")
    return occupancy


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
        its precision invertible; ``"em"`` has no such bounds, and refuses (a ValueError
        saying what to change) a fit that diverges or runs off to a standard deviation
        beyond ``MAX_STD_PER_DIAGONAL`` (10) workspace diagonals. Either solver warns
        (ConvergenceWarning) when a component ends wider than the workspace's diagonal.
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
        Added to the diagonal of the covariances of the initial Gaussian mixture, and for
        ``"em"`` to the diagonal of the weighted scatter Σ̂_i that each M-step matches, as
        scikit-learn's GaussianMixture adds it to its M-step's covariances (the fixed point
        then has E_fi[(X - μ_i)(X - μ_i)^T] = Σ̂_i + reg_covar I). Raise it (to about
        ``(2 * resolution) ** 2``) for few or repeated samples.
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
    window_sigmas : float or None, default None
        Sum each component's integrals (its normaliser c_i, and in fitting its truncated
        moments) over its window of this many marginal standard deviations about its mean
        only (:mod:`planners.windowed`): within ``4 Φ(-window_sigmas)`` of the whole grid's
        c_i (3.9e-9 at 6), at the cost of the window's nodes rather than the grid's. None
        sums the whole grid.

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
        window_sigmas: float | None = None,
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
        self.window_sigmas = window_sigmas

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
        return cls._from_checked(weights, means, covariances, occupancy, resolution, kwargs)

    @classmethod
    def _from_checked(
        cls, weights, means, covariances, occupancy, resolution, kwargs, *, normalise=True
    ):
        """A fitted model from parameters; ``normalise=False`` keeps the weights as given."""
        w = check_weights(weights, normalise=normalise)
        unknown = set(kwargs) - (set(cls._get_param_names()) - {"n_components", "occupancy"})
        if unknown:
            raise ValueError(
                f"unknown SkewNormalMixture arguments {sorted(unknown)}; expected some of "
                f"{sorted(set(cls._get_param_names()) - {'n_components', 'occupancy'})}"
            )
        model = cls(n_components=w.shape[0], occupancy=occupancy, resolution=resolution, **kwargs)
        model._check_hyperparameters()
        m = check_array(means, "means", shape=(w.shape[0], 2), max_abs=MAX_COORDINATE)
        C = check_covariances(covariances, w.shape[0])
        if C.shape[1] != 2:
            raise ValueError(f"covariances must have shape (K, 2, 2); got {C.shape}")
        model._set_parameters(w, m, C)
        model.converged_ = True
        model.n_iter_ = 0
        return model

    def _check_hyperparameters(self) -> None:
        check_int(self.n_components, "n_components", low=1)
        _check_occupancy(self.occupancy)
        check_float(self.resolution, "resolution", low=0, low_open=True)
        check_choice(self.solver, "solver", _SOLVERS)
        check_int(self.max_iter, "max_iter", low=1)
        check_float(self.tol, "tol", low=0)
        check_int(self.n_init, "n_init", low=1)
        check_float(self.reg_covar, "reg_covar", low=0)
        check_int(self.inner_iter, "inner_iter", low=1)
        check_float(self.learning_rate_mean, "learning_rate_mean", low=0, low_open=True)
        check_float(self.learning_rate_precision, "learning_rate_precision", low=0, low_open=True)
        check_random_state(self.random_state)
        check_bool(self.verbose, "verbose")
        if self.window_sigmas is not None:
            check_float(self.window_sigmas, "window_sigmas", low=3.0)
        fitting.check_start(self)

    def _quadrature(self):
        resolution = check_float(self.resolution, "resolution", low=0, low_open=True)
        return self.occupancy.quadrature(resolution)

    def _set_parameters(
        self,
        weights: np.ndarray,
        means: np.ndarray,
        covariances: np.ndarray,
        stacklevel: int = 5,
    ):
        """Store parameters and the normalisers; check free masses and the grid.

        ``stacklevel`` is that of a :class:`CoarseGridWarning`, counted from here.
        """
        L = precision_cholesky(covariances)
        quad = self._quadrature()
        log_c = brfsn.log_normalizers(quad, means, prec_chol=L, window=self.window_sigmas)
        self._check_free_mass(log_c, means, covariances)
        self._warn_coarse_grid(covariances, quad.spacing, stacklevel)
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
    def _warn_coarse_grid(
        covariances: np.ndarray, spacing: tuple[float, float], stacklevel: int
    ) -> None:
        std = np.sqrt(np.linalg.eigvalsh(covariances)[:, 0])
        cell = max(spacing)
        for k in np.flatnonzero(std < MIN_CELLS_PER_STD * cell):
            warnings.warn(
                f"component {k} has smallest standard deviation {std[k]:.3g}, below "
                f"{MIN_CELLS_PER_STD:g} grid cells ({cell:.3g} each): its normaliser and "
                "moments are inaccurate. Use a finer resolution.",
                CoarseGridWarning,
                stacklevel=stacklevel,
            )

    # -- fitting ------------------------------------------------------------------------

    def fit(self, X: Any, y: Any = None) -> SkewNormalMixture:
        """Estimate the parameters by maximum likelihood, starting from a Gaussian mixture.

        See :func:`planners.fitting.fit` for the loop and its two solvers.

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
            On bad hyperparameters or data (fewer points than components, points where
            Q = 0), or when a component's free mass vanishes during fitting.

        Warns
        -----
        ConvergenceWarning
            When the best start did not converge within ``max_iter``.
        CoarseGridWarning
            When the grid is too coarse for a fitted component.
        """
        return fitting.fit(self, X)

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
        return numerics.logsumexp_rows(self._joint(X))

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
        return numerics.responsibilities(self._joint(X))[1]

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
        n_samples = check_int(n_samples, "n_samples", low=1)
        self._check_free_mass(self.log_normalizers_, self.means_, self.covariances_)
        rng = check_random_state(random_state)
        return brfsn.rejection_sample(
            rng,
            n_samples,
            self.occupancy,
            self.weights_,
            self.means_,
            self.covariances_,
            self.log_normalizers_,
        )

    # -- serialisation ------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description: hyperparameters, occupancy map and fitted parameters."""
        return serialization.mixture_to_dict(self)

    @classmethod
    def from_dict(cls, data: Any) -> SkewNormalMixture:
        """Read the dictionary written by :meth:`to_dict`.

        Raises
        ------
        ValueError
            On a wrong format tag or version, missing or unknown keys, or malformed values.
        """
        return serialization.mixture_from_dict(cls, data)

    def to_json(self) -> str:
        """The model as a JSON string (floats written exactly)."""
        return json.dumps(self.to_dict(), allow_nan=False)

    @classmethod
    def from_json(cls, text: str | bytes) -> SkewNormalMixture:
        """Read a model from the string written by :meth:`to_json`.

        Raises
        ------
        ValueError
            If the text is not strict JSON (:func:`planners.serialization.parse_json`) or
            not a valid SkewNormalMixture document.
        """
        return cls.from_dict(serialization.parse_json(text, "SkewNormalMixture JSON"))

    def save(self, path: str | Path) -> None:
        """Write the model to a JSON file (atomically; floats exactly)."""
        serialization.save_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> SkewNormalMixture:
        """Read a model from a JSON file written by :meth:`save`.

        Raises
        ------
        ValueError
            Naming the file (and the field at fault): it cannot be read, is not strict
            UTF-8 JSON (:func:`planners.serialization.read_json`), or is not a valid model.
        """
        return serialization.load_json(path, "mixture", cls.from_dict)
