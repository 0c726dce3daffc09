"""SNMM-APF and the GMM-APF baseline: planning by descent on an artificial potential field.

Both planners move the mixture's means μ_i and precision factors L_i (Σ_i^-1 = L_i L_i^T)
with the weights fixed (assumption A.1) by gradient descent (the paper's update rules,
eqs. update_mu and update_Sigma),

    μ_i <- μ_i - λ_μ ∂U/∂μ_i,        L_i <- L_i - λ_L ∂U/∂L_i,

on the potential of :mod:`planners.potentials`: SNMM-APF on U = γ_SN U_SN + γ_CS U_CS with
BRF-SN components (eq. potential); GMM-APF on the same terms with Q ≡ 1 plus
γ_Rep 1(U_Rep >= η) ln U_Rep (eq. GMM_potential). The sequence of iterates is the planned
trajectory; "Step" is the number of iterations until the goal is reached, at most ``max_steps``
(3000, as in the paper).

The goal is reached when the relative L2 distance δ = ||p - f_goal|| / ||f_goal|| between the
iterate's density and the goal's (see :mod:`planners.trajectory`) is at most ``tol`` (1%).

Step control (the paper gives only fixed learning rates): a step is accepted only if it
lowers U, with the repulsive indicator 1(U_Rep >= η) held at its value before the step;
otherwise the step is halved and tried again, and after an accepted step its scale doubles
again up to the full learning rate. Without this, U_SN = 1/2 ln ∫(p - f_goal)^2, whose
gradient grows like 1/distance near the goal, makes fixed-rate descent jitter around the goal
instead of reaching it. When no halving (down to 2^-40) lowers U the descent has stalled in
a local minimum and stops (``termination="stalled"``).

Two limits keep the iterates a path rather than jumps: each mean moves at most
``max_mean_step`` metres per iteration, and each precision factor changes by at most the
fraction ``max_chol_step`` of its norm per iteration (far from the goal both potentials
favour inflating the covariances toward the goal, and this limit keeps that in check).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from planners._inputs import check_budget, check_positive, planner_inputs
from planners.gaussian import precision_cholesky
from planners.potentials import GridPotential, PotentialValue, cholesky_to_covariance
from planners.trajectory import DensityTrajectory
from planners.transport import mixture_distance

__all__ = ["APFSettings", "PlannerDivergenceWarning", "plan_gmm_apf", "plan_snmm_apf"]


_HISTORY = ("U", "U_SN", "U_CS", "U_Rep", "step_scale", "MW2")
_MAX_HALVINGS = 40


class PlannerDivergenceWarning(UserWarning):
    """The descent left the workspace (a mean far outside it or a covariance wider than it)."""


@dataclass(frozen=True)
class APFSettings:
    """Settings shared by SNMM-APF and GMM-APF (the same for both, for a fair comparison).

    Attributes
    ----------
    gamma_sn, gamma_cs : float, >= 0
        γ_SN and γ_CS of eq. potential.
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
        Goal reached when the relative L2 density distance δ to the goal is at most this.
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
    tol: float = 0.01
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


_D = APFSettings()


def _value(v: PotentialValue, potential: GridPotential, rep_on: bool) -> float:
    """U at a point with the repulsive indicator 1(U_Rep >= η) held at ``rep_on``."""
    total = potential.gamma_sn * v.u_sn + potential.gamma_cs * v.u_cs
    if rep_on and v.u_rep > 0:
        total += potential.gamma_rep * math.log(v.u_rep)
    return total


def _rep_on(v: PotentialValue, potential: GridPotential) -> bool:
    return potential.gamma_rep > 0 and v.u_rep >= potential.eta and v.u_rep > 0


def _proposal(
    mu: np.ndarray, L: np.ndarray, v: PotentialValue, scale: float, settings: APFSettings
) -> tuple[np.ndarray, np.ndarray]:
    """The gradient step (eqs. update_mu, update_Sigma) within the limits, times ``scale``."""
    step_mu = -settings.learning_rate_mean * v.grad_means
    norm = np.linalg.norm(step_mu, axis=1, keepdims=True)
    step_mu *= scale * np.minimum(1.0, settings.max_mean_step / np.maximum(norm, 1e-300))
    step_L = -settings.learning_rate_chol * v.grad_chol
    rel = np.linalg.norm(step_L, axis=(1, 2)) / np.linalg.norm(L, axis=(1, 2))
    limit = scale * np.minimum(1.0, settings.max_chol_step / np.maximum(rel, 1e-300))
    new_L = L + step_L * limit[:, None, None]
    # L and L·diag(±1) give the same Σ; keep the diagonal positive.
    new_L = new_L * np.sign(np.diagonal(new_L, axis1=1, axis2=2))[:, None, :]
    return mu + step_mu, new_L


@dataclass
class _Descent:
    """The iterates of a descent and what was recorded at each."""

    means: list[np.ndarray]
    covariances: list[np.ndarray]
    distances: list[float]
    history: dict[str, list[float]]
    converged: bool
    termination: str


def _descend(
    potential: GridPotential,
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    goal: tuple[np.ndarray, np.ndarray, np.ndarray],
    settings: APFSettings,
    verbose: bool,
    label: str,
) -> _Descent:
    """Gradient descent with step halving on the potential (see the module docstring)."""
    mu, L, cov = means.copy(), precision_cholesky(covariances), covariances.copy()
    out = _Descent([mu.copy()], [cov.copy()], [], {k: [] for k in _HISTORY}, False, "max_steps")
    (x0, y0), (x1, y1) = potential.bounds
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    diagonal = float(np.hypot(x1 - x0, y1 - y0))
    scale = 1.0
    v = potential(mu, L)

    def record(v: PotentialValue, scale: float) -> float:
        # δ = sqrt(∫(p - f_goal)^2 / ∫f_goal^2) = exp(U_SN) / ||f_goal||.
        dist = math.exp(v.u_sn - 0.5 * potential.log_goal_sq)
        mw2 = mixture_distance(weights, mu, cov, *goal)
        out.distances.append(dist)
        values = (v.total, v.u_sn, v.u_cs, v.u_rep, scale, mw2)
        for key, value in zip(_HISTORY, values, strict=True):
            out.history[key].append(value)
        return dist

    dist = record(v, scale)
    out.converged = dist <= settings.tol
    bar = tqdm(total=settings.max_steps, desc=label, disable=not verbose, leave=False, unit="step")
    try:
        for _ in range(settings.max_steps):
            if out.converged:
                break
            rep_on = _rep_on(v, potential)
            current = _value(v, potential, rep_on)
            for _attempt in range(_MAX_HALVINGS):
                trial_mu, trial_L = _proposal(mu, L, v, scale, settings)
                try:
                    trial = potential(trial_mu, trial_L)
                except ValueError:  # a component with no free mass left: too long a step
                    trial = None
                if trial is not None and _value(trial, potential, rep_on) <= current:
                    break
                scale *= 0.5
            else:
                out.termination = "stalled"  # no descent step: a (numerical) local minimum
                break
            mu, L, v = trial_mu, trial_L, trial
            cov = cholesky_to_covariance(L)
            if not (np.isfinite(mu).all() and np.isfinite(cov).all()):
                raise RuntimeError(f"{label} produced non-finite parameters; lower the rates")
            out.means.append(mu.copy())
            out.covariances.append(cov)
            dist = record(v, scale)
            out.converged = dist <= settings.tol
            scale = min(1.0, 2.0 * scale)
            bar.update(1)
            bar.set_postfix(distance=f"{dist:.3f}", refresh=False)
            far = np.abs(mu - centre).max() > diagonal
            if far or np.linalg.eigvalsh(cov).max() > diagonal**2:
                warnings.warn(
                    f"{label} diverged at step {len(out.means) - 1}: a component "
                    + ("mean left the workspace" if far else "grew wider than the workspace")
                    + "; the plan stops there unconverged. Lower the learning rates or gamma_rep.",
                    PlannerDivergenceWarning,
                    stacklevel=4,
                )
                out.converged = False
                out.termination = "diverged"
                break
    finally:
        bar.close()
    if out.converged:
        out.termination = "converged"
    return out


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
    # One BLAS thread: a threaded BLAS sums the grid integrals in an order that depends on
    # the thread count, and the accept/reject steps of the descent turn those last-bit
    # differences into different plans (1014 vs 1002 steps on Forest-I with 2 and 1
    # threads). The products are too small (K x M) to gain from threads.
    with threadpool_limits(limits=1, user_api="blas"):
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
        run = _descend(
            potential,
            s.weights,
            s.means,
            s.covariances,
            (g.weights, g.means, g.covariances),
            settings,
            verbose,
            planner,
        )
    T = len(run.means)
    diagnostics = {k: np.asarray(v, dtype=np.float64) for k, v in run.history.items()}
    return DensityTrajectory(
        planner=planner,
        weights=np.broadcast_to(s.weights, (T, s.weights.size)).copy(),
        means=np.asarray(run.means),
        covariances=np.asarray(run.covariances),
        occupancy=occupancy,
        resolution=resolution,
        goal_weights=g.weights,
        goal_means=g.means,
        goal_covariances=g.covariances,
        skewed=skewed,
        converged=run.converged,
        planning_seconds=time.perf_counter() - t0,
        distances=np.asarray(run.distances),
        tolerance=settings.tol,
        termination=run.termination,
        diagnostics=diagnostics,
    )


def plan_snmm_apf(
    start: Any,
    goal: Any,
    *,
    gamma_sn: float = _D.gamma_sn,
    gamma_cs: float = _D.gamma_cs,
    learning_rate_mean: float = _D.learning_rate_mean,
    learning_rate_chol: float = _D.learning_rate_chol,
    max_mean_step: float = _D.max_mean_step,
    max_chol_step: float = _D.max_chol_step,
    max_steps: int = _D.max_steps,
    tol: float = _D.tol,
    resolution: float | None = _D.resolution,
    verbose: bool = True,
) -> DensityTrajectory:
    """SNMM-APF: descend U = γ_SN U_SN + γ_CS U_CS over BRF-SN components (eq. potential).

    Parameters
    ----------
    start : SkewNormalMixture
        The start BRF-SNMM; its weights stay fixed.
    goal : SkewNormalMixture
        The goal (the paper's one BRF-SN; a mixture goal works too).
    gamma_sn, gamma_cs, learning_rate_mean, learning_rate_chol, max_mean_step, \
    max_chol_step, max_steps, tol, resolution
        The fields of :class:`APFSettings` (see there): γ_SN = γ_CS = 1, λ_μ = 0.05,
        λ_L = 0.01, 0.1 m and 0.15% per step at most, 3000 steps, δ <= 1%, the start's grid.
    verbose : bool, default True
        Show a tqdm progress bar.

    Returns
    -------
    DensityTrajectory
        ``planner="snmm-apf"``; ``diagnostics`` holds, per iterate, U, U_SN, U_CS, U_Rep
        (obstacle mass), ``step_scale`` (the accepted fraction of the full step) and MW2
        (the GMM-OT parameter distance to the goal, metres).

    Raises
    ------
    ValueError
        On bad settings or a bad start or goal (malformed or non-finite parameters,
        different dimensions or maps, a goal inside an obstacle).
    """
    settings = APFSettings(
        gamma_sn=gamma_sn,
        gamma_cs=gamma_cs,
        learning_rate_mean=learning_rate_mean,
        learning_rate_chol=learning_rate_chol,
        max_mean_step=max_mean_step,
        max_chol_step=max_chol_step,
        max_steps=max_steps,
        tol=tol,
        resolution=resolution,
    )
    return _plan(
        "snmm-apf", start, goal, settings, skewed=True, gamma_rep=0.0, eta=0.05, verbose=verbose
    )


def plan_gmm_apf(
    start: Any,
    goal: Any,
    *,
    gamma_rep: float = 1.0,
    eta: float = 0.05,
    gamma_sn: float = _D.gamma_sn,
    gamma_cs: float = _D.gamma_cs,
    learning_rate_mean: float = _D.learning_rate_mean,
    learning_rate_chol: float = _D.learning_rate_chol,
    max_mean_step: float = _D.max_mean_step,
    max_chol_step: float = _D.max_chol_step,
    max_steps: int = _D.max_steps,
    tol: float = _D.tol,
    resolution: float | None = _D.resolution,
    verbose: bool = True,
) -> DensityTrajectory:
    """GMM-APF: the same potentials with Q ≡ 1, plus γ_Rep 1(U_Rep >= η) ln U_Rep.

    The paper's eq. GMM_potential.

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
    gamma_sn, gamma_cs, learning_rate_mean, learning_rate_chol, max_mean_step, \
    max_chol_step, max_steps, tol, resolution
        The fields of :class:`APFSettings` (see there): γ_SN = γ_CS = 1, λ_μ = 0.05,
        λ_L = 0.01, 0.1 m and 0.15% per step at most, 3000 steps, δ <= 1%, the start's grid.
    verbose : bool, default True
        Show a tqdm progress bar.

    Returns
    -------
    DensityTrajectory
        ``planner="gmm-apf"``, ``skewed=False``; diagnostics as for :func:`plan_snmm_apf`.

    Raises
    ------
    ValueError
        As :func:`plan_snmm_apf`, and for ``gamma_rep < 0`` or ``eta`` outside [0, 1].
    """
    gamma_rep = check_positive(gamma_rep, "gamma_rep", allow_zero=True)
    eta = check_positive(eta, "eta", allow_zero=True)
    if eta > 1:
        raise ValueError(f"eta must be in [0, 1]; got {eta!r}")
    settings = APFSettings(
        gamma_sn=gamma_sn,
        gamma_cs=gamma_cs,
        learning_rate_mean=learning_rate_mean,
        learning_rate_chol=learning_rate_chol,
        max_mean_step=max_mean_step,
        max_chol_step=max_chol_step,
        max_steps=max_steps,
        tol=tol,
        resolution=resolution,
    )
    return _plan(
        "gmm-apf",
        start,
        goal,
        settings,
        skewed=False,
        gamma_rep=gamma_rep,
        eta=eta,
        verbose=verbose,
    )
