"""The BRF-SN mixture model (SNMM) as a scikit-learn style estimator.

``p(x) = Σ_i ω_i φ(x | μ_i, Σ_i) Q(x) / c_i`` with Q the skewing function of an
:class:`~planners.occupancy.OccupancyMap` and c_i = ∫ φ_i Q dx the free mass of component i
(the paper's Definitions 3 and 4). The numerics live in :mod:`planners.brfsn`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planners import brfsn
from planners.gaussian import check_covariances, precision_cholesky
from planners.occupancy import OccupancyMap, as_points

__all__ = [
    "MIN_FREE_MASS",
    "CoarseGridWarning",
    "SkewNormalMixture",
]

#: A component whose free mass c_i = E_φ[Q] falls below this is treated as lost inside
#: the obstacles: its density is not defined to any useful accuracy on the grid and it can
#: not be sampled by rejection.
MIN_FREE_MASS = 1e-10

#: The grid is too coarse for a component whose smallest standard deviation is below this
#: many grid cells.
MIN_CELLS_PER_STD = 2.0


class CoarseGridWarning(UserWarning):
    """The quadrature grid is too coarse for a component's covariance."""


def _check_occupancy(occupancy: Any) -> OccupancyMap:
    if not isinstance(occupancy, OccupancyMap):
        raise ValueError(f"occupancy must be an OccupancyMap; got {type(occupancy).__name__}")
    return occupancy


def _check_resolution(resolution: Any) -> float:
    try:
        r = float(resolution)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"resolution must be a positive number; got {resolution!r}") from exc
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"resolution must be a positive finite number; got {resolution!r}")
    return r


def _check_weights(weights: Any, name: str = "weights") -> np.ndarray:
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
    return w / w.sum()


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


class SkewNormalMixture:
    """A mixture of BRF-SN distributions: Gaussians skewed by the probability of being free.

    Parameters
    ----------
    n_components : int, default 1
        N_C, the number of BRF-SN components.
    occupancy : OccupancyMap
        The workspace and its skewing function Q(x).
    resolution : float, default 0.1
        Largest cell size of the even quadrature grid used for every integral.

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
    """

    def __init__(
        self,
        n_components: int = 1,
        *,
        occupancy: OccupancyMap,
        resolution: float = 0.1,
    ) -> None:
        self.n_components = n_components
        self.occupancy = occupancy
        self.resolution = resolution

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
            Positive, summing to 1.
        means : array-like, shape (K, 2)
        covariances : array-like, shape (K, 2, 2)
            Symmetric positive definite.
        occupancy : OccupancyMap
        resolution : float, default 0.1
        **kwargs
            Further constructor arguments (used when the model is later refitted).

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
        model = cls(n_components=w.shape[0], occupancy=occupancy, resolution=resolution, **kwargs)
        _check_occupancy(occupancy)
        _check_resolution(resolution)
        m = _check_means(means, w.shape[0])
        C = check_covariances(covariances, w.shape[0])
        if C.shape[1] != 2:
            raise ValueError(f"covariances must have shape (K, 2, 2); got {C.shape}")
        model._set_parameters(w, m, C)
        return model

    def _quadrature(self):
        return self.occupancy.quadrature(_check_resolution(self.resolution))

    def _set_parameters(self, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray):
        """Store parameters and the normalisers; check free masses and the grid."""
        L = precision_cholesky(covariances)
        quad = self._quadrature()
        log_c = brfsn._grid_log_weights(quad, means, L)[2]
        self._check_free_mass(log_c, means)
        self._warn_coarse_grid(covariances, quad.spacing)
        self.weights_ = weights
        self.means_ = means
        self.covariances_ = covariances
        self.precisions_cholesky_ = L
        self.log_normalizers_ = log_c

    @staticmethod
    def _check_free_mass(log_c: np.ndarray, means: np.ndarray) -> None:
        lost = np.flatnonzero(~(log_c >= math.log(MIN_FREE_MASS)))
        if lost.size:
            k = int(lost[0])
            raise ValueError(
                f"component {k} (mean {means[k].tolist()}) has free mass "
                f"c = {math.exp(log_c[k]) if np.isfinite(log_c[k]) else 0.0:.3g} "
                f"< {MIN_FREE_MASS:g}: it lies inside the obstacles or outside the workspace. "
                "Move its mean into free space or widen its covariance."
            )

    @staticmethod
    def _warn_coarse_grid(covariances: np.ndarray, spacing: tuple[float, float]) -> None:
        import warnings

        std = np.sqrt(np.linalg.eigvalsh(covariances)[:, 0])
        cell = max(spacing)
        for k in np.flatnonzero(std < MIN_CELLS_PER_STD * cell):
            warnings.warn(
                f"component {k} has smallest standard deviation {std[k]:.3g}, below "
                f"{MIN_CELLS_PER_STD:g} grid cells ({cell:.3g} each): its normaliser is "
                "inaccurate. Use a finer resolution.",
                CoarseGridWarning,
                stacklevel=3,
            )

    # -- fitted checks ------------------------------------------------------------------

    def _check_is_fitted(self) -> None:
        if not hasattr(self, "weights_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError(
                "This SkewNormalMixture is not fitted yet: call fit(X) or build it with "
                "SkewNormalMixture.from_parameters(...)."
            )

    # -- evaluation ---------------------------------------------------------------------

    def _joint(self, X: Any) -> np.ndarray:
        self._check_is_fitted()
        X = as_points(X)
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
        """Mean log-likelihood of the points (-inf if any lies where Q = 0)."""
        return float(np.mean(self.score_samples(X)))

    def predict_proba(self, X: Any) -> np.ndarray:
        """Responsibilities γ_ni, shape (n, K); uniform for points where p = 0."""
        joint = self._joint(X)
        log_prob = brfsn._row_logsumexp(joint)
        resp = np.full(joint.shape, 1.0 / joint.shape[1])
        ok = np.isfinite(log_prob)
        resp[ok] = np.exp(joint[ok] - log_prob[ok, None])
        return resp

    def predict(self, X: Any) -> np.ndarray:
        """The most responsible component of each point, shape (n,) of int."""
        return np.argmax(self.predict_proba(X), axis=1)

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
            If a component's free mass is below :data:`MIN_FREE_MASS` (rejection would
            never finish).
        """
        self._check_is_fitted()
        if isinstance(n_samples, bool) or not isinstance(n_samples, int | np.integer):
            raise ValueError(f"n_samples must be a positive integer; got {n_samples!r}")
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1; got {n_samples}")
        self._check_free_mass(self.log_normalizers_, self.means_)
        rng = np.random.default_rng(random_state)
        counts = rng.multinomial(n_samples, self.weights_)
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
