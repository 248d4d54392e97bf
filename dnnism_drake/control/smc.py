"""Conventional first-order sliding-mode control, the baseline S5 of spec-ch5 §1.

Sliding variable (2.24) with a reference: σ = C (x − x*), C ∈ R^{m x n}; relay law (2.5),
(2.81a) applied per component: u = −ρ sign(σ). This is the "standard SMC" of the comparison
in §5.5.1 (Fig. 5.4): no model, no network, σ = (x1 − x1*) + (x2 − x2*) on the Duffing
oscillator with constant ρ.

The law is discontinuous, so :class:`SmcBaseline` evaluates it in a periodic discrete update
(period Ts) and holds u and σ in discrete state (zero-order hold); the plant's integrator
never sees ``sign()`` (CONTRIBUTING, "Sliding modes are sampled").

The numerics are the pure functions :func:`sign0`, :func:`smc_sigma` and :func:`smc_law`.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.switching_math import boundary_layer
from dnnism_drake.errors import ConfigError, as_matrix, check_finite, check_positive, check_positive_array


def sign0(s) -> np.ndarray:
    """sign with sign(0) = 0 (the relay value on σ = 0 is undefined in (2.5); 0 is in the
    Filippov set [−1, 1] and keeps a σ that is exactly zero where it is)."""
    return np.sign(np.asarray(s, dtype=float))


def smc_sigma(C, x, x_ref) -> np.ndarray:
    """σ = C (x − x*) (2.24)."""
    return np.asarray(C, dtype=float) @ (np.asarray(x, dtype=float) - np.asarray(x_ref, dtype=float))


def smc_law(sigma, rho) -> np.ndarray:
    """u = −ρ sign(σ) per component (2.5), with sign(0) = 0; ρ is a scalar or one gain per component."""
    return -np.asarray(rho, dtype=float) * sign0(sigma)


class SmcBaseline(LeafSystem):
    """Sampled first-order SMC: σ_k = C (x_k − x*_k), u_k = −ρ sign(σ_k), held on [t_k, t_k + Ts);
    or, with ``law="boundary_layer"``, u_k = −ρ σ_k / (‖σ_k‖ + ε) (5.70).

    .. pydrake_system::

        name: SmcBaseline
        input_ports:
        - x
        - x_ref
        output_ports:
        - u
        - sigma

    ``x`` and ``x_ref`` have size n (the columns of C); ``u`` and ``sigma`` have size m (the
    rows of C). Both outputs are discrete state (zero-order hold), so neither has direct
    feedthrough from either input. The first sample is at t = 0; before it (i.e. in a
    fresh context) u = σ = 0.

    Args:
        C: the sliding-surface matrix, m x n (a flat list is one row, m = 1).
        rho: the switching gain ρ > 0, a scalar or one per component of σ (size m).
        period: the sampling period Ts > 0 [s].
        num_states: if given, C must have this many columns.
        law: ``"sign"`` (default, the relay (2.5) per component) or ``"boundary_layer"`` (the
            continuous approximation (5.70) of :func:`~dnnism_drake.control.switching_math.boundary_layer`,
            on the norm of σ; ρ must then be a scalar).
        eps_bl: the boundary-layer width ε > 0 (only for ``law="boundary_layer"``).

    Raises:
        ConfigError: on a bad C, ρ, Ts, num_states, law or eps_bl (the message names the argument).

    Notes:
        sign(0) = 0: (2.5) leaves the relay undefined on σ = 0 (spec-ch2-4 §1.1); 0 is in
        its Filippov set. With a sampled relay the state chatters in a band |σ| ≲ Ts (ρ + F)
        around the surface, F the bound of |σ'| without control (a practical sliding mode,
        Sec. 2.3.6). The boundary layer is a practical sliding mode too (Sec. 5.4.2): inside
        the layer σ settles where ρ σ/(‖σ‖ + ε) balances the perturbation, not at 0.
    """

    LAWS = ("sign", "boundary_layer")

    def __init__(self, C, rho, period: float, *, num_states: int | None = None, law: str = "sign",
                 eps_bl: float | None = None):
        super().__init__()
        where = "SmcBaseline"
        if law not in self.LAWS:
            raise ConfigError(f"{where}: law={law!r} must be one of {self.LAWS}")
        self.law = law
        if law == "boundary_layer":
            self.eps_bl = check_positive(where, "eps_bl", eps_bl)
            if np.size(rho) != 1:
                raise ConfigError(f"{where}: rho={np.asarray(rho).tolist()!r} must be a scalar for "
                                  "law='boundary_layer' ((5.70) uses the norm of σ)")
        elif eps_bl is not None:
            raise ConfigError(f"{where}: eps_bl={eps_bl!r} is only used with law='boundary_layer'")
        else:
            self.eps_bl = None
        C = np.asarray(C, dtype=float) if np.ndim(C) != 1 else np.asarray(C, dtype=float).reshape(1, -1)
        if num_states is not None and (not isinstance(num_states, (int, np.integer)) or num_states < 1):
            raise ConfigError(f"{where}: num_states={num_states!r} must be a positive integer")
        self.C = as_matrix(where, "C", C, cols=num_states)
        m, n = self.C.shape
        if m < 1 or n < 1 or m > n:
            raise ConfigError(f"{where}: C has shape {self.C.shape}; expected m x n with 1 <= m <= n")
        rho_arr = check_positive_array(where, "rho", rho)
        if rho_arr.size not in (1, m):
            raise ConfigError(f"{where}: rho={np.asarray(rho).tolist()!r} must be a scalar or have size m = {m}")
        self.rho = np.full(m, rho_arr[0]) if rho_arr.size == 1 else rho_arr
        self.period = check_positive(where, "period", period)
        self._scalar = m == 1 and law == "sign"
        self._c_row = self.C[0].tolist()
        self._rho0 = float(self.rho[0])
        self._x = self.DeclareVectorInputPort("x", n)
        self._xr = self.DeclareVectorInputPort("x_ref", n)
        self._u_state = self.DeclareDiscreteState(BasicVector(np.zeros(m)))
        self._s_state = self.DeclareDiscreteState(BasicVector(np.zeros(m)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareStateOutputPort("u", self._u_state)
        self.DeclareStateOutputPort("sigma", self._s_state)

    @property
    def num_inputs(self) -> int:
        """m, the size of u and σ."""
        return self.C.shape[0]

    def _update(self, context, discrete_state):
        x = self._x.Eval(context)
        xr = self._xr.Eval(context)
        if self._scalar:  # m = 1: plain floats (numpy's per-call overhead dominates at this size)
            sigma = 0.0
            for c, xi, ri in zip(self._c_row, x.tolist(), xr.tolist()):
                sigma += c * (xi - ri)
            if not math.isfinite(sigma):
                check_finite(self.get_name() or "SmcBaseline", context.get_time(), sigma=np.array([sigma]))
            discrete_state.get_mutable_value(self._u_state)[0] = (
                -self._rho0 if sigma > 0.0 else (self._rho0 if sigma < 0.0 else 0.0))
            discrete_state.get_mutable_value(self._s_state)[0] = sigma
            return
        sigma = smc_sigma(self.C, x, xr)
        check_finite(self.get_name() or "SmcBaseline", context.get_time(), sigma=sigma)
        if self.law == "boundary_layer":
            discrete_state.set_value(self._u_state, boundary_layer(sigma, self._rho0, self.eps_bl))
        else:
            discrete_state.set_value(self._u_state, smc_law(sigma, self.rho))
        discrete_state.set_value(self._s_state, sigma)
