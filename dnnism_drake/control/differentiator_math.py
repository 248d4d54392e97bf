"""Levant's robust exact differentiator, sampled, pure numpy (never imports pydrake).

Beyond the dissertation: Ch. 2 (spec-ch2-4 §1.11) only says that the derivatives an r-th order
sliding-mode controller needs "can come from Levant's differentiator"; the differentiator is
not written out. The form here is the recursive one of Levant's 2003 paper on higher-order
sliding modes, differentiation and output-feedback control (cited in words; no code copied).
For a k-th order differentiator of a signal f whose (k+1)-th derivative is bounded,
|f^{(k+1)}| ≤ L, with z_i estimating f^{(i)}:

    v_0 = −λ_k L^{1/(k+1)} |z_0 − f|^{k/(k+1)} sign(z_0 − f) + z_1,         z_0' = v_0
    v_j = −λ_{k−j} L^{1/(k−j+1)} |z_j − v_{j−1}|^{(k−j)/(k−j+1)} sign(z_j − v_{j−1}) + z_{j+1},
                                                                        z_j' = v_j (0 < j < k)
    z_k' = −λ_0 L sign(z_k − v_{k−1})

First order (k = 1, Levant 1998): z_0' = −1.5 L^{1/2} |z_0 − f|^{1/2} sign(z_0 − f) + z_1,
z_1' = −1.1 L sign(z_0 − f) (sign(z_1 − v_0) = sign(z_0 − f) there). Second order (k = 2): the
coefficients 2, 1.5, 1.1 on L^{1/3}, L^{1/2}, L. The λ table of Levant 2003 is λ_0 = 1.1,
λ_1 = 1.5, λ_2 = 2 (then 3, 5, 8 for orders up to 5; only orders 1 and 2 are offered here).

Sampled form (:func:`levant_step`): explicit Euler with the sample f_k held, plus the Taylor
terms of Livne and Levant's 2014 "proper discretization" of homogeneous differentiators,

    z_{j,k+1} = z_{j,k} + Ts v_j(z_k, f_k) + Σ_{l=2}^{k−j} Ts^l / l! z_{j+l,k}

(no extra term for k = 1, where the form is plain Euler; z_0 gets + Ts²/2 z_2 for k = 2).
Levant 2003 (Thm. 6): with sampling step τ the accuracy is |z_i − f^{(i)}| ≤ μ_i L τ^{k−i+1}:
the first derivative is O(L Ts) with the first-order differentiator and O(L Ts²) with the
second-order one. Plain Euler (``taylor_terms=False``) loses this for k = 2: z_1 then
estimates f' half a step late, |z_1 − f'| ≈ (Ts/2)|f''| = O(Ts) (measured in
tests/control/test_differentiator.py, which also measures the μ_i on f = sin t).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive

#: Levant 2003's λ_0, λ_1, λ_2 (λ_0 multiplies L in the last equation, λ_k the first).
LEVANT_LAMBDAS = (1.1, 1.5, 2.0)
#: The differentiator orders offered.
DIFFERENTIATOR_ORDERS = (1, 2)


def standard_lambdas(order: int) -> tuple[float, ...]:
    """(λ_0, ..., λ_k) of Levant 2003 for order k: (1.1, 1.5) for k = 1, (1.1, 1.5, 2) for k = 2."""
    if order not in DIFFERENTIATOR_ORDERS:
        raise ConfigError(f"standard_lambdas: order={order!r}; allowed: {DIFFERENTIATOR_ORDERS}")
    return LEVANT_LAMBDAS[:order + 1]


def levant_rates(z, f, L: float, lambdas) -> np.ndarray:
    """The right-hand side v = z' of the recursive differentiator (one row per z_i).

    Args:
        z: the estimates, shape (k + 1, size): z[i] estimates f^{(i)}.
        f: the sample of the signal, shape (size,).
        L: the bound on |f^{(k+1)}| (> 0).
        lambdas: (λ_0, ..., λ_k).
    """
    z = np.asarray(z, dtype=float)
    k = z.shape[0] - 1
    v = np.empty_like(z)
    prev = np.asarray(f, dtype=float)  # z_0 is driven by f, z_j by v_{j-1}
    for j in range(k):
        e = z[j] - prev
        p = k - j  # the power of this row: |e|^{p/(p+1)}, gain λ_p L^{1/(p+1)}
        v[j] = -lambdas[p] * L ** (1.0 / (p + 1)) * np.abs(e) ** (p / (p + 1.0)) * np.sign(e) + z[j + 1]
        prev = v[j]
    v[k] = -lambdas[0] * L * np.sign(z[k] - prev)
    return v


def levant_step(z, f, L: float, period: float, lambdas, *, taylor_terms: bool = True) -> np.ndarray:
    """One sampled step z_{k+1} = z_k + Ts v(z_k, f_k) [+ Σ_{l>=2} Ts^l/l! z_{j+l}] (a new array).

    Args:
        z, f, L, lambdas: as in :func:`levant_rates`.
        period: the sampling step Ts.
        taylor_terms: add Livne-Levant's Taylor terms (needed for the O(Ts^{k-i+1}) accuracy
            when k >= 2); False is plain explicit Euler.
    """
    z = np.asarray(z, dtype=float)
    Ts = float(period)
    out = z + Ts * levant_rates(z, f, L, lambdas)
    if taylor_terms:
        k = z.shape[0] - 1
        for j in range(k - 1):
            for ell in range(2, k - j + 1):
                out[j] += Ts ** ell / math.factorial(ell) * z[j + ell]
    return out


def levant_initial_state(f0, order: int) -> np.ndarray:
    """z(0) = [f_0, 0, ..., 0]: the estimate of f starts at the first sample, the derivatives at 0."""
    f0 = np.atleast_1d(np.asarray(f0, dtype=float))
    z = np.zeros((order + 1, f0.size))
    z[0] = f0
    return z


@dataclasses.dataclass
class LevantDifferentiatorConfig:
    """Config of the sampled Levant differentiator (beyond the dissertation).

    Attributes:
        order: k, 1 (estimates f, f') or 2 (f, f', f'').
        L: the bound on |f^{(k+1)}| (> 0); NaN = not set (signal-specific).
        period: the sampling period Ts > 0 [s]; NaN = not set.
        size: the number of components of f (each differentiated on its own).
        lambdas: (λ_0, ..., λ_k); empty = Levant 2003's (1.1, 1.5[, 2]) [literature default].
        initialize_from_first_sample: set z_0 = f at the first sample (the derivatives start
            at 0) instead of z = 0: a shorter transient for a signal far from 0 [choice].
        taylor_terms: Livne-Levant's Taylor terms in the discrete step (True); False is plain
            explicit Euler, whose f' estimate is only O(Ts) for order 2 [literature choice].

    Notes:
        [NOT IN DISSERTATION] the differentiator (spec-ch2-4 §1.11 mentions it only). The λ
        table and the discretisation are the literature's (Levant 2003; Livne-Levant 2014).
    """

    order: int = 1
    L: float = math.nan
    period: float = math.nan
    size: int = 1
    lambdas: list[float] = dataclasses.field(default_factory=list)
    initialize_from_first_sample: bool = True
    taylor_terms: bool = True

    def validate(self, where: str = "LevantDifferentiatorConfig") -> None:
        if self.order not in DIFFERENTIATOR_ORDERS or isinstance(self.order, bool):
            raise ConfigError(f"{where}.order={self.order!r}; allowed: {DIFFERENTIATOR_ORDERS}")
        check_positive(where, "L", self.L)
        check_positive(where, "period", self.period)
        if not isinstance(self.size, (int, np.integer)) or isinstance(self.size, bool) or self.size < 1:
            raise ConfigError(f"{where}.size={self.size!r} must be a positive integer")
        if len(self.lambdas) not in (0, self.order + 1):
            raise ConfigError(f"{where}.lambdas={self.lambdas!r} must be empty (Levant 2003's table) or have "
                              f"order + 1 = {self.order + 1} entries")
        for lam in self.lambdas:
            check_positive(where, "lambdas[i]", lam)

    def resolved_lambdas(self) -> tuple[float, ...]:
        """The λ's used: ``lambdas`` or Levant 2003's table."""
        return tuple(float(x) for x in self.lambdas) if self.lambdas else standard_lambdas(self.order)
