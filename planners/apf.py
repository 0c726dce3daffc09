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

The repulsive indicator. The paper writes GMM-APF's last term γ_Rep 1(U_Rep(t), η) ln U_Rep(t)
and calls η "the tolerant maximum cumulated probability of agents over the occupied areas".
The paper defines its two-argument indicator only for U_CA, where 1(ρ_n, ρ_0) is one if
ρ_n <= ρ_0 (the first argument at most the second). Read the same way, 1(U_Rep, η) would be
one while the mass over obstacles is within the tolerance and zero beyond it: the other way
round from what η is said to be. The code follows the description of η, a tolerated maximum:
the term is on when U_Rep >= η, 1(U_Rep >= η), and off while the mass over obstacles is
below η. (With U_Rep in [0, 1], ln U_Rep <= 0 and its gradient grows like 1 / U_Rep, so the
other reading would push hardest on plans that already keep out of the trees.)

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

Every setting of both planners (the potential's weights γ_SN, γ_CS, γ_Rep and η, the
learning rates, the step limits, the budget, the goal tolerance and the grid) lives in one
frozen :class:`APFSettings`, validated once and passed as the planners' ``settings``
argument: ``plan_snmm_apf(start, goal, APFSettings(max_steps=500))``.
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

from planners._inputs import planner_inputs
from planners.fixed_order import cholesky_to_covariance_2d, precision_cholesky_2d
from planners.potentials import GridPotential, PotentialValue
from planners.trajectory import DensityTrajectory
from planners.transport import mixture_distance
from planners.validation import check_bool, check_float, check_int

__all__ = ["APFSettings", "PlannerDivergenceWarning", "plan_gmm_apf", "plan_snmm_apf"]


#: What the descent records at every iterate (the potential, its terms, the step scale).
_TIMED_HISTORY = ("U", "U_SN", "U_CS", "U_Rep", "step_scale")
#: ... and, after the timed planning, the GMM-OT parameter distance to the goal.
_HISTORY = (*_TIMED_HISTORY, "MW2")
_MAX_HALVINGS = 40


class PlannerDivergenceWarning(UserWarning):
    """The descent left the workspace (a mean far outside it or a covariance wider than it)."""


@dataclass(frozen=True, kw_only=True)
class APFSettings:
    """Every setting of SNMM-APF and GMM-APF, validated once (keyword arguments only).

    One object serves both planners, so that they are compared under the same settings.
    The potential is

        U = γ_SN U_SN + γ_CS U_CS + γ_Rep 1(U_Rep >= η) ln U_Rep,

    the last term GMM-APF's only (eq. GMM_potential): SNMM-APF's BRF-SN components carry
    no mass over obstacles, so it has no repulsive term and :func:`plan_snmm_apf` refuses
    settings whose ``gamma_rep`` or ``eta`` differ from the defaults rather than ignore them.
    Change one setting with ``APFSettings(max_steps=500)`` or
    ``dataclasses.replace(settings, max_steps=500)``.

    Attributes
    ----------
    gamma_sn, gamma_cs : float, >= 0, default 1
        γ_SN and γ_CS of eq. potential (not both 0).
    gamma_rep : float, >= 0, default 1
        γ_Rep of eq. GMM_potential (the paper: 1); 0 switches the repulsion off. GMM-APF only.
    eta : float, in [0, 1], default 0.05
        η of eq. GMM_potential, the tolerated mass over obstacles (the paper: 5%). GMM-APF
        only.
    learning_rate_mean : float, > 0, default 0.05
        λ_μ of eq. update_mu (m^2 per unit of potential gradient).
    learning_rate_chol : float, > 0, default 0.01
        λ_L of eq. update_Sigma.
    max_mean_step : float, > 0, default 0.1
        Largest move of a mean per iteration, metres.
    max_chol_step : float, > 0, default 0.0015
        Largest relative change ``|ΔL_i| / |L_i|`` (Frobenius) per iteration.
    max_steps : int, >= 1, default 3000
        Step budget (the paper: 3000).
    tol : float, > 0, default 0.01
        Goal reached when the relative L2 density distance δ to the goal is at most this.
    resolution : float > 0 or None, default None
        Quadrature grid cell size, metres; None takes the start mixture's.

    Raises
    ------
    ValueError
        Naming the field and the value, for a value out of range, a non-number (a bool is
        not a number) or a non-integer ``max_steps``.
    """

    gamma_sn: float = 1.0
    gamma_cs: float = 1.0
    gamma_rep: float = 1.0
    eta: float = 0.05
    learning_rate_mean: float = 0.05
    learning_rate_chol: float = 0.01
    max_mean_step: float = 0.1
    max_chol_step: float = 0.0015
    max_steps: int = 3000
    tol: float = 0.01
    resolution: float | None = None

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for name in ("gamma_sn", "gamma_cs", "gamma_rep"):
            put(name, check_float(getattr(self, name), f"APFSettings.{name}", low=0.0))
        if self.gamma_sn == 0 and self.gamma_cs == 0:
            raise ValueError("APFSettings.gamma_sn and APFSettings.gamma_cs cannot both be 0")
        put("eta", check_float(self.eta, "APFSettings.eta", low=0.0, high=1.0))
        for name in (
            "learning_rate_mean",
            "learning_rate_chol",
            "max_mean_step",
            "max_chol_step",
            "tol",
        ):
            value = check_float(getattr(self, name), f"APFSettings.{name}", low=0.0, low_open=True)
            put(name, value)
        put("max_steps", check_int(self.max_steps, "APFSettings.max_steps", low=1))
        if self.resolution is not None:
            put(
                "resolution",
                check_float(self.resolution, "APFSettings.resolution", low=0.0, low_open=True),
            )


_DEFAULT = APFSettings()


def _check_settings(settings: Any) -> APFSettings:
    """``settings`` itself, or the defaults for None; anything else is a ValueError."""
    if settings is None:
        return _DEFAULT
    if not isinstance(settings, APFSettings):
        raise ValueError(
            f"settings must be an APFSettings or None; got {type(settings).__name__} "
            f"{settings!r:.200} (write APFSettings(max_steps=500), for example)"
        )
    return settings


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
    means: np.ndarray,
    covariances: np.ndarray,
    settings: APFSettings,
    verbose: bool,
    label: str,
) -> _Descent:
    """Gradient descent with step halving on the potential (see the module docstring)."""
    mu, L, cov = means.copy(), precision_cholesky_2d(covariances), covariances.copy()
    out = _Descent(
        [mu.copy()], [cov.copy()], [], {k: [] for k in _TIMED_HISTORY}, False, "max_steps"
    )
    (x0, y0), (x1, y1) = potential.bounds
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    diagonal = float(np.hypot(x1 - x0, y1 - y0))
    scale = 1.0
    v = potential(mu, L)

    def record(v: PotentialValue, scale: float) -> float:
        # δ = sqrt(∫(p - f_goal)^2 / ∫f_goal^2) = exp(U_SN) / ||f_goal||.
        dist = math.exp(v.u_sn - 0.5 * potential.log_goal_sq)
        out.distances.append(dist)
        values = (v.total, v.u_sn, v.u_cs, v.u_rep, scale)
        for key, value in zip(_TIMED_HISTORY, values, strict=True):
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
            cov = cholesky_to_covariance_2d(L)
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
    verbose: bool,
) -> DensityTrajectory:
    """Validate the inputs, descend, and wrap the iterates in a DensityTrajectory."""
    verbose = check_bool(verbose, "verbose")
    t0 = time.perf_counter()
    s, g, occupancy, resolution = planner_inputs(start, goal, settings.resolution)
    quad = occupancy.quadrature(resolution)
    # The potential and the descent go through no BLAS (planners.fixed_order), so neither
    # the BLAS kernel nor its thread count changes their bits; one thread all the same for
    # what still calls LAPACK (the start's validation, the divergence check's eigenvalues).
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
            eta=settings.eta,
        )
        run = _descend(
            potential,
            s.means,
            s.covariances,
            settings,
            verbose,
            planner,
        )
    # Table I's Time is the time to obtain the planned densities: the descent above. The
    # per-iterate MW2 diagnostic is not part of planning, so it is computed after the clock.
    planning_seconds = time.perf_counter() - t0
    with threadpool_limits(limits=1, user_api="blas"):
        run.history["MW2"] = [
            mixture_distance(s.weights, mu, cov, g.weights, g.means, g.covariances)
            for mu, cov in zip(run.means, run.covariances, strict=True)
        ]
    T = len(run.means)
    diagnostics = {k: np.asarray(run.history[k], dtype=np.float64) for k in _HISTORY}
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
        planning_seconds=planning_seconds,
        distances=np.asarray(run.distances),
        tolerance=settings.tol,
        termination=run.termination,
        diagnostics=diagnostics,
    )


def plan_snmm_apf(
    start: Any, goal: Any, settings: APFSettings | None = None, *, verbose: bool = True
) -> DensityTrajectory:
    """SNMM-APF: descend U = γ_SN U_SN + γ_CS U_CS over BRF-SN components (eq. potential).

    Parameters
    ----------
    start : SkewNormalMixture
        The start BRF-SNMM; its weights stay fixed.
    goal : SkewNormalMixture
        The goal (the paper's one BRF-SN; a mixture goal works too).
    settings : APFSettings or None
        The planner's settings; None takes the defaults (the paper's). Its ``gamma_rep``
        and ``eta`` must keep their defaults: SNMM-APF has no repulsive term.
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
        If ``settings`` is not an APFSettings or sets ``gamma_rep`` or ``eta``; on a bad
        start or goal (malformed or non-finite parameters, different dimensions or maps, a
        goal inside an obstacle).
    """
    settings = _check_settings(settings)
    changed = [
        f"{name}={getattr(settings, name)!r}"
        for name in ("gamma_rep", "eta")
        if getattr(settings, name) != getattr(_DEFAULT, name)
    ]
    if changed:
        raise ValueError(
            f"SNMM-APF has no repulsive term (its BRF-SN components carry no mass over "
            f"obstacles), so APFSettings {', '.join(changed)} would have no effect; they are "
            "GMM-APF's. Leave gamma_rep and eta at their defaults for plan_snmm_apf."
        )
    return _plan("snmm-apf", start, goal, settings, skewed=True, gamma_rep=0.0, verbose=verbose)


def plan_gmm_apf(
    start: Any, goal: Any, settings: APFSettings | None = None, *, verbose: bool = True
) -> DensityTrajectory:
    """GMM-APF: the same potentials with Q ≡ 1, plus γ_Rep 1(U_Rep >= η) ln U_Rep.

    The paper's eq. GMM_potential, with γ_Rep and η from ``settings``.

    Parameters
    ----------
    start : SkewNormalMixture
        The start mixture; its parameters are read as a Gaussian mixture.
    goal : SkewNormalMixture
        The goal; its parameters are read as a Gaussian.
    settings : APFSettings or None
        The planner's settings; None takes the defaults (the paper's: γ_Rep = 1, η = 5%).
    verbose : bool, default True
        Show a tqdm progress bar.

    Returns
    -------
    DensityTrajectory
        ``planner="gmm-apf"``, ``skewed=False``; diagnostics as for :func:`plan_snmm_apf`.

    Raises
    ------
    ValueError
        If ``settings`` is not an APFSettings; on a bad start or goal as
        :func:`plan_snmm_apf`.
    """
    settings = _check_settings(settings)
    return _plan(
        "gmm-apf",
        start,
        goal,
        settings,
        skewed=False,
        gamma_rep=settings.gamma_rep,
        verbose=verbose,
    )
