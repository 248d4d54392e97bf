"""Parameter projection of App. A and Sec. 5.3.1: (A.1)-(A.4), (5.50)-(5.55), Lemma A.1.

For a convex set B = {θ : P(θ) <= 0} and its boundary layer B^α = {P(θ) <= α}, the
smooth projection (A.4) of an update direction τ is::

    proj(τ) = τ                                            if P(θ) < 0 or ∇P^T τ <= 0
    proj(τ) = (I - c(θ) Θ ∇P ∇P^T / (∇P^T Θ ∇P)) τ          otherwise,
    c(θ) = min(1, max(0, P(θ)/α))

The DNN weights use the norm ball (5.50): P(θ) = ||θ|| - V̄ (Frobenius norm of V_j),
∇P = θ/||θ||. Chapter 5 takes the metric Θ = υI, which cancels (5.54); with a
non-scalar diagonal learning rate Γ the metric must be Θ = Γ for property 4 of Lemma A.1
to hold (spec P15), so :func:`smooth_projection` accepts the diagonal of Θ.

Discrete time: the continuous operator keeps θ in B^α only for exact integration; an
Euler step can overshoot slightly. :func:`reproject` rescales θ radially back onto
||θ|| <= V̄ + α after each step. It is not in the dissertation (spec §2.8) and can be
turned off.
"""

from __future__ import annotations

import numpy as np


def smooth_projection(theta, tau, bound: float, alpha: float, metric=None):
    """Returns (proj(τ), active) for the ball ||θ|| <= ``bound`` with layer ``alpha``.

    Args:
        theta: current estimate θ (one block).
        tau: update direction τ (same size), e.g. Γ Λ^T C^T σ.
        bound: V̄ (or Ū) > 0, the radius of B.
        alpha: α > 0, the width of the boundary layer B^α.
        metric: diagonal of Θ (vector or scalar); None means Θ = υI (5.54).
    Returns:
        The projected direction and whether the correction branch was taken.
    """
    nrm = float(np.sqrt(theta @ theta))
    p = nrm - bound
    if p < 0.0:
        return tau, False
    grad_dot_tau = float(theta @ tau) / nrm
    if grad_dot_tau <= 0.0:
        return tau, False
    c = min(1.0, p / alpha)
    grad = theta / nrm
    if metric is None:
        return tau - (c * grad_dot_tau) * grad, True
    tg = np.asarray(metric, dtype=float) * grad
    return tau - (c * grad_dot_tau / float(grad @ tg)) * tg, True


def reproject(theta, bound: float, alpha: float) -> bool:
    """Rescales θ in place onto ||θ|| <= bound + alpha; returns whether it acted."""
    nrm = float(np.sqrt(theta @ theta))
    r = bound + alpha
    if nrm > r:
        theta *= r / nrm
        return True
    return False


class BallProjection:
    """Block-wise projection of a flat parameter vector (one ball per block, (5.50)).

    Args:
        blocks: slices of θ projected separately (e.g. ``Mlp.projection_blocks()``).
        bounds: V̄ per block (array or scalar).
        alpha: α per block (array or scalar).
        reproject: apply the radial re-projection after each discrete step.
    """

    def __init__(self, blocks, bounds, alpha, *, reproject: bool = True):
        self.blocks = list(blocks)
        n = len(self.blocks)
        self.bounds = np.broadcast_to(np.asarray(bounds, dtype=float), (n,)).copy()
        self.alpha = np.broadcast_to(np.asarray(alpha, dtype=float), (n,)).copy()
        if np.any(self.bounds <= 0) or np.any(self.alpha <= 0):
            raise ValueError(f"BallProjection: bounds {self.bounds.tolist()} and alpha "
                             f"{self.alpha.tolist()} must be > 0")
        self.reproject_enabled = bool(reproject)

    def project_rate(self, theta, tau, metric=None) -> int:
        """Applies (A.4) block by block to τ in place; returns the number of active blocks."""
        active = 0
        for b, s in enumerate(self.blocks):
            th = theta[s]
            nrm2 = float(th @ th)
            if nrm2 < self.bounds[b] * self.bounds[b]:
                continue  # interior: identity (cheap path, taken almost always)
            m = None if metric is None else (metric if np.isscalar(metric) else metric[s])
            if np.isscalar(m):
                m = None  # a scalar metric cancels, (5.54)
            tau[s], hit = smooth_projection(th, tau[s], self.bounds[b], self.alpha[b], m)
            active += hit
        return active

    def reproject(self, theta) -> int:
        """Radial re-projection of each block in place; returns the number rescaled."""
        if not self.reproject_enabled:
            return 0
        n = 0
        for b, s in enumerate(self.blocks):
            n += reproject(theta[s], self.bounds[b], self.alpha[b])
        return n

    def norms(self, theta) -> np.ndarray:
        """||θ_b|| for each block."""
        return np.array([np.sqrt(theta[s] @ theta[s]) for s in self.blocks])
