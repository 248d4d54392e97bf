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


def project_rate_subspace(theta_a, tau_a, bound: float, alpha: float, struct2: float = 0.0,
                          metric=None) -> tuple[np.ndarray, bool]:
    """Smooth projection (5.54)/(A.4) of the rate of ONE block, acting on its adaptable entries.

    The ball is ||theta_b|| <= Vbar with ||theta_b||^2 = ||theta_a||^2 + struct2, where
    ``theta_a`` are the adaptable entries and ``struct2`` the squared norm of the fixed ones
    (the structural column [0 .. 0 1] of V_j, j < k, has struct2 = 1; spec P10). The fixed
    entries are not parameters, so the projection acts in the adaptable subspace: with
    grad P = theta_a/||theta_b||, proj(tau) = tau - c theta_a (theta_a^T tau)/||theta_a||^2
    whenever ||theta_b|| >= Vbar and theta_a^T tau > 0, c = min(1, (||theta_b|| - Vbar)/alpha).
    It keeps grad P^T proj(tau) = (1 - c) grad P^T tau (Lemma A.1). ``metric`` is the
    diagonal of Θ over the adaptable entries (None: Θ = υI, (5.54)). With struct2 = 0 it is
    :func:`smooth_projection`.

    Returns:
        (projected rate (a new array, or ``tau_a`` itself when inactive), active flag).
    """
    a2 = float(theta_a @ theta_a)
    nrm = np.sqrt(a2 + struct2)
    p = nrm - bound
    if p < 0.0 or a2 == 0.0:
        return tau_a, False
    dot = float(theta_a @ tau_a)
    if dot <= 0.0:
        return tau_a, False
    c = min(1.0, p / alpha)
    if metric is None:
        return tau_a - (c * dot / a2) * theta_a, True
    tg = metric * theta_a  # Θ ∇P up to the positive factor 1/||θ_b||, which cancels
    return tau_a - (c * dot / float(theta_a @ tg)) * tg, True


def reproject_subspace(theta_a, radius: float, struct2: float = 0.0) -> bool:
    """Radial re-projection of a block onto ||theta_b|| <= radius, in place, scaling only the
    adaptable entries (||theta_b||^2 = ||theta_a||^2 + struct2); returns whether it acted."""
    a2 = float(theta_a @ theta_a)
    if a2 + struct2 <= radius * radius or a2 == 0.0:
        return False
    theta_a *= np.sqrt(max(radius * radius - struct2, 0.0) / a2)
    return True


def project_rate_blocks(theta, tau, blocks, bounds, alphas, struct2, enabled=None, metric=None) -> int:
    """The smooth projection (5.54) of ``tau`` block by block, in place (the ONE loop used by
    :class:`BallProjection` and by the DNN-ISM controller's fused step).

    Args:
        theta, tau: flat parameter vector and its (possibly already scaled) rate; the
            projection is linear in ``tau``, so scaling by Ts before or after is the same law.
        blocks: (start, stop) or slices of the ADAPTABLE entries of each block.
        bounds, alphas, struct2: V̄_b, α_b and the squared norm of the fixed entries per block.
        enabled: optional per-block flags (False: that block is not projected).
        metric: optional diagonal of Θ over theta (None: Θ = υI).
    Returns:
        The number of blocks whose correction branch was active.
    """
    active = 0
    for b, blk in enumerate(blocks):
        if enabled is not None and not enabled[b]:
            continue
        sa = blk if isinstance(blk, slice) else slice(blk[0], blk[1])
        new, hit = project_rate_subspace(theta[sa], tau[sa], bounds[b], alphas[b], struct2[b],
                                         None if metric is None else metric[sa])
        if hit:
            tau[sa] = new
            active += 1
    return active


def reproject_blocks(theta, blocks, radius, struct2, enabled=None, norms2=None) -> int:
    """Radial re-projection of each block onto ||theta_b|| <= radius_b, in place (the ONE loop
    used by :class:`BallProjection` and the controller's fused step); ``norms2`` (optional,
    per block) is updated for the blocks that were rescaled. Returns how many were."""
    count = 0
    for b, blk in enumerate(blocks):
        if enabled is not None and not enabled[b]:
            continue
        sa = blk if isinstance(blk, slice) else slice(blk[0], blk[1])
        if reproject_subspace(theta[sa], radius[b], struct2[b]):
            count += 1
            if norms2 is not None:
                norms2[b] = float(theta[sa] @ theta[sa]) + struct2[b]
    return count


class BallProjection:
    """Block-wise projection of a flat parameter vector (one ball per block, (5.50)).

    Each block b is a slice of θ bounded by ||θ_b|| <= V̄_b; within it, only the
    ``adapt_blocks[b]`` entries are parameters, and the rest are fixed entries with squared
    norm ``fixed_norm2[b]`` (the structural column [0 .. 0 1] of an Mlp's V_j, j < k, spec
    P10) that count in ||θ_b|| but are never moved. Use :meth:`for_mlp` to build it for a
    network.

    Args:
        blocks: slices of θ projected separately (e.g. ``Mlp.projection_blocks()``).
        bounds: V̄ per block (array or scalar).
        alpha: α per block (array or scalar).
        reproject: apply the radial re-projection after each discrete step.
        adapt_blocks: the adaptable sub-slice of each block (default: the whole block).
        fixed_norm2: squared norm of each block's fixed entries (default 0).
    """

    def __init__(self, blocks, bounds, alpha, *, reproject: bool = True, adapt_blocks=None,
                 fixed_norm2=None):
        self.blocks = list(blocks)
        n = len(self.blocks)
        self.bounds = np.broadcast_to(np.asarray(bounds, dtype=float), (n,)).copy()
        self.alpha = np.broadcast_to(np.asarray(alpha, dtype=float), (n,)).copy()
        if np.any(self.bounds <= 0) or np.any(self.alpha <= 0):
            raise ValueError(f"BallProjection: bounds {self.bounds.tolist()} and alpha "
                             f"{self.alpha.tolist()} must be > 0")
        self.adapt_blocks = list(self.blocks if adapt_blocks is None else adapt_blocks)
        self.fixed_norm2 = np.zeros(n) if fixed_norm2 is None else np.asarray(fixed_norm2, dtype=float)
        self.reproject_enabled = bool(reproject)

    @classmethod
    def for_mlp(cls, net, bounds, alpha, *, reproject: bool = True) -> "BallProjection":
        """The projection blocks of an :class:`~dnnism_drake.networks.Mlp` (each V_j, j < k,
        and each output head), with the structural columns held fixed unless the network
        adapts them (``adapt_bias_carrier``)."""
        blocks = net.projection_blocks()
        fixed = not net.adapt_bias_carrier
        L = net.layer_sizes
        adapt = [slice(s.start, s.stop - L[j]) if (fixed and j < net.k) else s
                 for j, s in enumerate(blocks)]
        fixed2 = [1.0 if (fixed and j < net.k) else 0.0 for j in range(len(blocks))]
        return cls(blocks, bounds, alpha, reproject=reproject, adapt_blocks=adapt, fixed_norm2=fixed2)

    def project_rate(self, theta, tau, metric=None) -> int:
        """Applies (A.4)/(5.54) block by block to τ in place; returns the number of active
        blocks. ``metric``: diagonal of Θ over θ (e.g. the learning rates Γ, spec P15) or
        None / a scalar for Θ = υI."""
        if metric is not None and np.isscalar(metric):
            metric = None  # a scalar metric cancels, (5.54)
        return project_rate_blocks(theta, tau, self.adapt_blocks, self.bounds, self.alpha, self.fixed_norm2,
                                   metric=metric)

    def reproject(self, theta) -> int:
        """Radial re-projection of each block in place; returns the number rescaled."""
        if not self.reproject_enabled:
            return 0
        return reproject_blocks(theta, self.adapt_blocks, self.bounds + self.alpha, self.fixed_norm2)

    def norms(self, theta) -> np.ndarray:
        """||θ_b|| for each block."""
        return np.array([np.sqrt(theta[s] @ theta[s]) for s in self.blocks])
