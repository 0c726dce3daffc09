"""SNMM-APF and the GMM-APF baseline: planning by descent on an artificial potential field.

Both planners move the mixture's means μ_i and precision factors L_i (Σ_i^-1 = L_i L_i^T)
with the weights fixed (assumption A.1) by gradient descent (the paper's eqs. 10-11),

    μ_i <- μ_i - λ_μ ∂U/∂μ_i,        L_i <- L_i - λ_L ∂U/∂L_i,

on the potential of :mod:`planners.potentials`: SNMM-APF on U = γ_SN U_SN + γ_CS U_CS with
BRF-SN components (eq. 19); GMM-APF on the same terms with Q ≡ 1 plus
γ_Rep 1(U_Rep >= η) ln U_Rep (eq. 21). The sequence of iterates is the planned trajectory;
"Step" is the number of iterations until the goal is reached, at most ``max_steps``
(3000, as in the paper).

The goal is reached when the MW2 distance between the iterate's parameters and the goal's
(see :mod:`planners.trajectory`) is at most ``tol``.

Two safeguards the paper does not mention keep fixed-rate descent stable: each mean moves at
most ``max_mean_step`` metres per iteration (the gradient step is scaled down when longer),
and each precision factor changes by at most the fraction ``max_chol_step`` of its norm per
iteration. Near the goal U_SN = 1/2 ln ∫(p - f_goal)^2 has a gradient that grows like
1/distance, so these limits also set how closely fixed-rate descent can approach the goal.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from planners._inputs import check_budget, check_positive, planner_inputs
from planners.gaussian import precision_cholesky
from planners.potentials import GridPotential, cholesky_to_covariance
from planners.trajectory import DensityTrajectory
from planners.transport import mixture_distance

__all__ = ["APFSettings", "PlannerDivergenceWarning", "plan_gmm_apf", "plan_snmm_apf"]


class PlannerDivergenceWarning(UserWarning):
    """The descent left the workspace (a mean far outside it or a covariance wider than it)."""


@dataclass(frozen=True)
class APFSettings:
    """Settings shared by SNMM-APF and GMM-APF (the same for both, for a fair comparison).

    Attributes
    ----------
    gamma_sn, gamma_cs : float, >= 0
        γ_SN and γ_CS of eq. (19).
    learning_rate_mean : float, > 0
        λ_μ (m^2 per unit of potential gradient).
    learning_rate_chol : float, > 0
        λ_L.
    max_mean_step : float, > 0
        Largest move of a mean per iteration, metres.
    max_chol_step : float, > 0
        Largest relative change ``|ΔL_i| / |L_i|`` (Frobenius) per iteration.
    max_steps : int, >= 1
        Step budget (the paper: 3000).
    tol : float, > 0
        Goal reached when the MW2 distance to the goal is at most this, metres.
    resolution : float or None
        Quadrature grid cell size; None takes the start mixture's.
    """

    gamma_sn: float = 1.0
    gamma_cs: float = 1.0
    learning_rate_mean: float = 0.05
    learning_rate_chol: float = 0.01
    max_mean_step: float = 0.1
    max_chol_step: float = 0.0015
    max_steps: int = 3000
    tol: float = 0.1
    resolution: float | None = None

    def __post_init__(self) -> None:
        for name in ("gamma_sn", "gamma_cs"):
            object.__setattr__(
                self, name, check_positive(getattr(self, name), name, allow_zero=True)
            )
        if self.gamma_sn == 0 and self.gamma_cs == 0:
            raise ValueError("gamma_sn and gamma_cs cannot both be 0")
        for name in (
            "learning_rate_mean",
            "learning_rate_chol",
            "max_mean_step",
            "max_chol_step",
            "tol",
        ):
            object.__setattr__(self, name, check_positive(getattr(self, name), name))
        object.__setattr__(self, "max_steps", check_budget(self.max_steps, "max_steps"))
        if self.resolution is not None:
            object.__setattr__(self, "resolution", check_positive(self.resolution, "resolution"))


def _descend(
    potential: GridPotential,
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    goal: tuple[np.ndarray, np.ndarray, np.ndarray],
    settings: APFSettings,
    verbose: bool,
    label: str,
) -> tuple[list[np.ndarray], list[np.ndarray], list[float], dict[str, list[float]], bool]:
    """Gradient descent on the potential; returns the iterates and their distances."""
    mu = means.copy()
    L = precision_cholesky(covariances)
    cov = covariances.copy()
    traj_means, traj_covs = [mu.copy()], [cov.copy()]
    dist = mixture_distance(weights, mu, cov, *goal)
    distances = [dist]
    history: dict[str, list[float]] = {"U": [], "U_SN": [], "U_CS": [], "U_Rep": []}
    converged = dist <= settings.tol
    (x0, y0), (x1, y1) = potential.bounds
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    diagonal = float(np.hypot(x1 - x0, y1 - y0))
    bar = tqdm(total=settings.max_steps, desc=label, disable=not verbose, leave=False, unit="step")
    try:
        for _ in range(settings.max_steps):
            if converged:
                break
            v = potential(mu, L)
            for key, value in (
                ("U", v.total),
                ("U_SN", v.u_sn),
                ("U_CS", v.u_cs),
                ("U_Rep", v.u_rep),
            ):
                history[key].append(value)
            step_mu = -settings.learning_rate_mean * v.grad_means
            norm = np.linalg.norm(step_mu, axis=1, keepdims=True)
            step_mu *= np.minimum(1.0, settings.max_mean_step / np.maximum(norm, 1e-300))
            step_L = -settings.learning_rate_chol * v.grad_chol
            rel = np.linalg.norm(step_L, axis=(1, 2)) / np.linalg.norm(L, axis=(1, 2))
            step_L *= np.minimum(1.0, settings.max_chol_step / np.maximum(rel, 1e-300))[
                :, None, None
            ]
            mu = mu + step_mu
            L = L + step_L
            # L and L·diag(±1) give the same Σ; keep the diagonal positive.
            L = L * np.sign(np.diagonal(L, axis1=1, axis2=2))[:, None, :]
            cov = cholesky_to_covariance(L)
            if not (np.isfinite(mu).all() and np.isfinite(cov).all()):
                raise RuntimeError(
                    f"{label} diverged at step {len(distances)}: non-finite parameters; "
                    "lower the learning rates"
                )
            traj_means.append(mu.copy())
            traj_covs.append(cov)
            far = np.abs(mu - centre).max() > diagonal
            wide = np.linalg.eigvalsh(cov).max() > diagonal**2
            if far or wide:
                warnings.warn(
                    f"{label} diverged at step {len(traj_means) - 1}: a component "
                    + ("mean left the workspace" if far else "grew wider than the workspace")
                    + "; the plan stops there unconverged. Lower the learning rates or gamma_rep.",
                    PlannerDivergenceWarning,
                    stacklevel=4,
                )
                distances.append(mixture_distance(weights, mu, cov, *goal))
                break
            dist = mixture_distance(weights, mu, cov, *goal)
            distances.append(dist)
            converged = dist <= settings.tol
            bar.update(1)
            bar.set_postfix(distance=f"{dist:.3f}", refresh=False)
    finally:
        bar.close()
    v = potential(mu, L)  # at the final iterate, so that every iterate has its potentials
    for key, value in (("U", v.total), ("U_SN", v.u_sn), ("U_CS", v.u_cs), ("U_Rep", v.u_rep)):
        history[key].append(value)
    return traj_means, traj_covs, distances, history, converged


def _plan(
    planner: str,
    start: Any,
    goal: Any,
    settings: APFSettings,
    *,
    skewed: bool,
    gamma_rep: float,
    eta: float,
    verbose: bool,
) -> DensityTrajectory:
    t0 = time.perf_counter()
    s, g, occupancy, resolution = planner_inputs(start, goal, settings.resolution)
    quad = occupancy.quadrature(resolution)
    potential = GridPotential(
        quad,
        s.weights,
        g.weights,
        g.means,
        g.covariances,
        skewed=skewed,
        gamma_sn=settings.gamma_sn,
        gamma_cs=settings.gamma_cs,
        gamma_rep=gamma_rep,
        eta=eta,
    )
    means, covs, distances, history, converged = _descend(
        potential,
        s.weights,
        s.means,
        s.covariances,
        (g.weights, g.means, g.covariances),
        settings,
        verbose,
        planner,
    )
    T = len(means)
    diagnostics = {k: np.asarray(v, dtype=np.float64) for k, v in history.items()}
    return DensityTrajectory(
        planner=planner,
        weights=np.broadcast_to(s.weights, (T, s.weights.size)).copy(),
        means=np.asarray(means),
        covariances=np.asarray(covs),
        occupancy=occupancy,
        resolution=resolution,
        goal_weights=g.weights,
        goal_means=g.means,
        goal_covariances=g.covariances,
        skewed=skewed,
        converged=converged,
        planning_seconds=time.perf_counter() - t0,
        distances=np.asarray(distances),
        tolerance=settings.tol,
        diagnostics=diagnostics,
    )


def plan_snmm_apf(
    start: Any, goal: Any, *, verbose: bool = True, **settings: Any
) -> DensityTrajectory:
    """SNMM-APF: descend U = γ_SN U_SN + γ_CS U_CS over BRF-SN components (eq. 19).

    Parameters
    ----------
    start : SkewNormalMixture
        The start BRF-SNMM; its weights stay fixed.
    goal : SkewNormalMixture
        The goal (the paper's one BRF-SN; a mixture goal works too).
    verbose : bool, default True
        Show a tqdm progress bar.
    **settings
        Fields of :class:`APFSettings`: ``gamma_sn``, ``gamma_cs``,
        ``learning_rate_mean``, ``learning_rate_chol``, ``max_mean_step``,
        ``max_chol_step``, ``max_steps`` (3000), ``tol``, ``resolution``. Unknown names are
        a ValueError.

    Returns
    -------
    DensityTrajectory
        ``planner="snmm-apf"``; ``diagnostics`` holds U, U_SN, U_CS and U_Rep per iterate.

    Raises
    ------
    ValueError
        On bad settings or bad start/goal (see :func:`planners._inputs.planner_inputs`).
    """
    return _plan(
        "snmm-apf",
        start,
        goal,
        _settings(settings),
        skewed=True,
        gamma_rep=0.0,
        eta=0.05,
        verbose=verbose,
    )


def plan_gmm_apf(
    start: Any,
    goal: Any,
    *,
    gamma_rep: float = 1.0,
    eta: float = 0.05,
    verbose: bool = True,
    **settings: Any,
) -> DensityTrajectory:
    """GMM-APF: the same potentials with Q ≡ 1, plus γ_Rep 1(U_Rep >= η) ln U_Rep (eq. 21).

    Parameters
    ----------
    start : SkewNormalMixture
        The start mixture; its parameters are read as a Gaussian mixture.
    goal : SkewNormalMixture
        The goal; its parameters are read as a Gaussian.
    gamma_rep : float, default 1
        γ_Rep (the paper: 1).
    eta : float, default 0.05
        η, the tolerated mass over obstacles (the paper: 5%).
    verbose : bool, default True
        Show a tqdm progress bar.
    **settings
        Fields of :class:`APFSettings`, the same as for :func:`plan_snmm_apf`.

    Returns
    -------
    DensityTrajectory
        ``planner="gmm-apf"``, ``skewed=False``.
    """
    gamma_rep = check_positive(gamma_rep, "gamma_rep", allow_zero=True)
    eta = check_positive(eta, "eta", allow_zero=True)
    if eta > 1:
        raise ValueError(f"eta must be in [0, 1]; got {eta!r}")
    return _plan(
        "gmm-apf",
        start,
        goal,
        _settings(settings),
        skewed=False,
        gamma_rep=gamma_rep,
        eta=eta,
        verbose=verbose,
    )


def _settings(settings: dict[str, Any]) -> APFSettings:
    known = set(APFSettings.__dataclass_fields__)
    unknown = set(settings) - known
    if unknown:
        raise ValueError(f"unknown planner settings {sorted(unknown)}; expected {sorted(known)}")
    return APFSettings(**settings)
