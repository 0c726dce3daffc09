"""The planners' potentials U_SN, U_CS and U_Rep on a quadrature grid, with analytic gradients.

The distribution path planners of the paper (Section IV-B) move the parameters
Θ_i = (μ_i, Σ_i) of a mixture p(x) = Σ_i w_i f_i(x) with fixed weights (assumption A.1)
down the potential

    U = γ_SN U_SN + γ_CS U_CS + γ_Rep 1(U_Rep >= η) ln U_Rep    (eqs. potential, GMM_potential)

    U_SN  = 1/2 ln ∫ (p(x) - f_goal(x))^2 dx               (eq. log_potential_ED_SNMM)
    U_CS  = Σ_i w_i D_CS(f_i || f_goal),
    D_CS(f1 || f2) = -ln ( ∫ f1 f2 / sqrt(∫ f1^2 ∫ f2^2) )
    U_Rep = ∫ p(x) (1 - Q(x)) dx        (GMM-APF only, p made of plain Gaussians)

Each component is a BRF-SN, f_i(x) = φ(x | μ_i, Σ_i) Q(x) / c_i with c_i = ∫ φ_i Q, where Q is
the skewing function (SNMM-APF), or Q ≡ 1 on the workspace (GMM-APF: then f_i is the Gaussian
normalised over the workspace). All integrals are sums over the occupancy's quadrature grid
times the cell area, as in the paper; the densities on the grid come from
:func:`planners.numerics.grid_log_densities`.

Gradients. With Σ_i^-1 = L_i L_i^T (L_i lower triangular), m_i = E_fi[X],
S_i = E_fi[(X - μ_i)(X - μ_i)^T] and d = x - μ_i,

    ∂f_i(x)/∂μ_i = f_i(x) Σ_i^-1 (x - m_i),
    ∂f_i(x)/∂L_i = f_i(x) (S_i - d d^T) L_i          (lower-triangular part),

because the normaliser c_i contributes -E_fi[∂ ln φ_i]. Every term of U is a functional
whose derivative is ∫ h_i(x) ∂f_i(x) dx for some h_i, so with r_i = h_i f_i on the grid,

    ∂U/∂μ_i = Σ_i^-1 (∫ r_i (x - μ_i) - ∫ r_i · (m_i - μ_i)),
    ∂U/∂L_i = tril((∫ r_i · S_i - ∫ r_i d d^T) L_i),

    r_i = γ_SN w_i f_i (p - f_goal) / ∫(p - f_goal)^2
        + γ_CS w_i (f_i^2 / ∫ f_i^2 - f_i f_goal / ∫ f_i f_goal)
        + γ_Rep 1(U_Rep >= η) w_i f_i (1 - Q) / U_Rep .

The Cauchy-Schwarz overlaps ∫ f_i f_goal are formed in log space, so that two components
22 m apart (overlap ~ e^-500) still give finite, exact gradients.

No sum goes through BLAS: the mixture, the integrals, the moments and the 2 x 2 algebra are
element-wise operations and numpy's pairwise sums (:mod:`planners.fixed_order`), so the
descent takes the same steps whatever BLAS kernel the machine's OpenBLAS picks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.fixed_order import (
    matvec_2d,
    mixture_rows,
    moment_features,
    precision_cholesky_2d,
    raw_moments,
    tril_product_2d,
)
from planners.numerics import grid_log_densities, logsumexp_rows, moments_about
from planners.occupancy import Quadrature

__all__ = ["GridPotential", "PotentialValue"]


@dataclass(frozen=True)
class PotentialValue:
    """The potential and its gradient at one parameter point.

    Attributes
    ----------
    total : float
        U.
    u_sn, u_cs, u_rep : float
        U_SN, U_CS and U_Rep (U_Rep is the obstacle mass ∫ p (1 - Q), reported for both
        planners; it enters U only when ``gamma_rep > 0`` and ``U_Rep >= eta``).
    grad_means : ndarray, shape (K, 2)
        ∂U/∂μ_i.
    grad_chol : ndarray, shape (K, 2, 2)
        ∂U/∂L_i (lower triangular).
    """

    total: float
    u_sn: float
    u_cs: float
    u_rep: float
    grad_means: np.ndarray
    grad_chol: np.ndarray


class GridPotential:
    """The planners' potential U on a quadrature grid, for a mixture with fixed weights.

    Parameters
    ----------
    quadrature : Quadrature
        The occupancy's grid; ``quadrature.free`` is the real skewing function Q.
    weights : ndarray, shape (K,)
        The mixture's fixed weights w_i (assumption A.1).
    goal_weights : ndarray, shape (J,)
    goal_means : ndarray, shape (J, 2)
    goal_covariances : ndarray, shape (J, 2, 2)
        The goal mixture (the paper's goal is one BRF-SN, J = 1).
    skewed : bool
        True: the densities are BRF-SN, skewed by Q (SNMM-APF). False: Q ≡ 1 on the
        workspace, plain Gaussians normalised over it (GMM-APF).
    gamma_sn, gamma_cs : float, >= 0
        γ_SN and γ_CS of eq. potential.
    gamma_rep : float, >= 0
        γ_Rep of eq. GMM_potential; 0 switches the repulsive term off.
    eta : float, in [0, 1]
        η of eq. GMM_potential: the repulsive term acts while U_Rep >= η.

    Notes
    -----
    Cells where the planner's Q is zero carry no density and are dropped from the
    integrals; the grid coordinates are centred on the workspace to keep the moment sums
    well conditioned.
    """

    def __init__(
        self,
        quadrature: Quadrature,
        weights: np.ndarray,
        goal_weights: np.ndarray,
        goal_means: np.ndarray,
        goal_covariances: np.ndarray,
        *,
        skewed: bool,
        gamma_sn: float,
        gamma_cs: float,
        gamma_rep: float = 0.0,
        eta: float = 0.05,
    ) -> None:
        q = np.asarray(quadrature.free, dtype=np.float64)
        lo, hi = quadrature.points.min(axis=0), quadrature.points.max(axis=0)
        half = np.asarray(quadrature.spacing) / 2
        #: The workspace ((x_min, y_min), (x_max, y_max)) covered by the grid.
        self.bounds = (tuple(lo - half), tuple(hi + half))
        plan_q = q if skewed else np.ones_like(q)
        keep = plan_q > 0.0
        self.origin = quadrature.points.mean(axis=0)
        self.points = np.ascontiguousarray(quadrature.points[keep] - self.origin)
        log_q = np.log(plan_q[keep])
        self.log_q = None if np.all(log_q == 0.0) else log_q
        self.obstacle = 1.0 - q[keep]
        self.cell_area = float(quadrature.cell_area)
        self.weights = np.asarray(weights, dtype=np.float64)
        self.skewed = bool(skewed)
        self.gamma_sn = float(gamma_sn)
        self.gamma_cs = float(gamma_cs)
        self.gamma_rep = float(gamma_rep)
        self.eta = float(eta)
        gw = np.asarray(goal_weights, dtype=np.float64)
        gL = precision_cholesky_2d(np.asarray(goal_covariances, dtype=np.float64))
        log_fg, fg, _ = grid_log_densities(
            self.points, self.log_q, self.cell_area, goal_means - self.origin, gL, "goal component"
        )
        self.goal = mixture_rows(gw, fg)
        with np.errstate(divide="ignore"):
            self.log_goal = np.log(self.goal) if gw.size > 1 else log_fg[0]
        self.log_goal_sq = math.log(float(np.sum(self.goal**2)) * self.cell_area)
        # Raw moment features [1, x, y, x^2, xy, y^2] of the centred grid, shape (6, M).
        self.features = moment_features(self.points)

    def obstacle_mass(self, means: np.ndarray, L: np.ndarray) -> float:
        """U_Rep = ∫ p (1 - Q): the mixture's mass over obstacles (the paper's U_Rep).

        Parameters
        ----------
        means : ndarray, shape (K, 2)
        L : ndarray, shape (K, 2, 2)

        Returns
        -------
        float
        """
        _, f, _ = grid_log_densities(
            self.points, self.log_q, self.cell_area, means - self.origin, L
        )
        p = mixture_rows(self.weights, f)
        return float(np.sum(p * self.obstacle) * self.cell_area)

    def __call__(self, means: np.ndarray, L: np.ndarray) -> PotentialValue:
        """U and its gradient at (μ, L).

        Parameters
        ----------
        means : ndarray, shape (K, 2)
        L : ndarray, shape (K, 2, 2)
            Lower-triangular precision factors, Σ_i^-1 = L_i L_i^T.

        Returns
        -------
        PotentialValue
        """
        dA = self.cell_area
        w = self.weights
        mu = means - self.origin
        log_f, f, _ = grid_log_densities(self.points, self.log_q, dA, mu, L)  # (K, M)
        p = mixture_rows(w, f)
        diff = p - self.goal
        D = max(float(np.sum(diff * diff)) * dA, 1e-300)
        u_sn = 0.5 * math.log(D)

        # Cauchy-Schwarz terms, in log space: A_i = ∫ f_i f_g, B_i = ∫ f_i^2.
        log_A, u = logsumexp_rows(log_f + self.log_goal, return_exp=True)
        u /= u.sum(axis=1, keepdims=True) * dA  # f_i f_g / A_i
        log_A += math.log(dA)
        ff = f * f
        B = ff.sum(axis=1) * dA
        d_cs = -log_A + 0.5 * np.log(B) + 0.5 * self.log_goal_sq
        u_cs = float(np.sum(w * d_cs))

        u_rep = float(np.sum(p * self.obstacle)) * dA
        rep_active = self.gamma_rep > 0.0 and u_rep >= self.eta and u_rep > 0.0
        total = self.gamma_sn * u_sn + self.gamma_cs * u_cs
        if rep_active:
            total += self.gamma_rep * math.log(u_rep)

        # r_i = h_i f_i: the signed weights whose integral against ∂ ln f_i gives ∂U.
        r = (self.gamma_sn / D) * (f * diff)
        r += self.gamma_cs * (ff / B[:, None] - u)
        if rep_active:
            r += (self.gamma_rep / u_rep) * (f * self.obstacle)
        r *= w[:, None]

        # Raw moments of f_i and r_i, then central ones about μ_i (coordinates are centred
        # on the workspace, so the cancellation costs at most ~3 digits).
        K = mu.shape[0]
        mom = raw_moments(np.concatenate([f, r]), self.features) * dA  # (2K, 6)
        means_f, scatters_f = moments_about(mom[:K], mu)  # E_fi[X], E_fi[(X - μ_i)(.)^T]
        rm = mom[K:]
        R0, R1 = rm[:, 0], rm[:, 1:3]
        R2raw = np.stack([rm[:, 3], rm[:, 4], rm[:, 4], rm[:, 5]], axis=1).reshape(K, 2, 2)
        R2 = (
            R2raw
            - R1[:, :, None] * mu[:, None, :]
            - mu[:, :, None] * R1[:, None, :]
            + R0[:, None, None] * (mu[:, :, None] * mu[:, None, :])
        )
        R1d = R1 - R0[:, None] * mu  # ∫ r_i (x - μ_i)
        precision = np.empty((K, 2, 2))  # L_i L_i^T
        precision[:, 0, 0] = L[:, 0, 0] * L[:, 0, 0]
        precision[:, 0, 1] = precision[:, 1, 0] = L[:, 0, 0] * L[:, 1, 0]
        precision[:, 1, 1] = L[:, 1, 0] * L[:, 1, 0] + L[:, 1, 1] * L[:, 1, 1]
        grad_means = matvec_2d(precision, R1d - R0[:, None] * (means_f - mu))
        grad_chol = tril_product_2d(R0[:, None, None] * scatters_f - R2, L)
        return PotentialValue(total, u_sn, u_cs, u_rep, grad_means, grad_chol)
