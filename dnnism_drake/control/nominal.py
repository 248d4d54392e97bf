"""The nominal laws (5.71) and (5.73) as stateless LeafSystems (numerics in nominal_math)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from dnnism_drake.control.nominal_math import (
    DuffingNominalConfig,
    DuffingNominalLaw,
    FeedbackLinearizingLaw,
    FeedbackLinearizingNominalConfig,
)
from dnnism_drake.errors import ConfigError, check_finite


class _NominalBase(LeafSystem):
    def _declare(self, n: int, m: int, n_f: int):
        self.n, self.m, self.p, self.n_f = n, m, n - m, n_f
        self._x = self.DeclareVectorInputPort("x", n)
        self._xr = self.DeclareVectorInputPort("x_ref", n)
        self._xdr = self.DeclareVectorInputPort("xdot_ref", n)
        self._f = self.DeclareVectorInputPort("f_hat", n_f)
        self._B = self.DeclareVectorInputPort("B_hat", m * m)
        self.DeclareVectorOutputPort("u_n", m, self._calc)

    def _inputs(self, context):
        x, xr = self._x.Eval(context), self._xr.Eval(context)
        xdr = self._xdr.Eval(context) if self._xdr.HasValue(context) else np.zeros(self.n)
        f = self._f.Eval(context)
        f2 = f[self.n_f - self.m:]
        B = self._B.Eval(context).reshape((self.m, self.m), order="F")
        return x - xr, xdr[self.p:], f2, B

    def _check(self, context, u) -> None:
        """SimulationError (block, time, the first non-finite input) when u_n is not finite."""
        if not np.all(np.isfinite(u)):
            xdr = self._xdr.Eval(context) if self._xdr.HasValue(context) else np.zeros(self.n)
            check_finite(self.get_name(), context.get_time(), x=self._x.Eval(context), x_ref=self._xr.Eval(context),
                         xdot_ref=xdr, f_hat=self._f.Eval(context), B_hat=self._B.Eval(context), u_n=u)


class DuffingNominal(_NominalBase):
    """u_n = -(f2_hat + K (x - x*) - x2*') / (B_hat + eps_den), eq. (5.71) (m = 1).

    .. pydrake_system::

        name: DuffingNominal
        input_ports:
        - x
        - x_ref
        - xdot_ref (optional)
        - f_hat
        - B_hat
        output_ports:
        - u_n

    Stateless; ``u_n`` has direct feedthrough from every input.

    Args:
        config: K, eps_den, the denominator mode and the feed-forward flag.
        num_states: n (K has n entries).
        n_f: the size of ``f_hat`` (1, or n when it carries [f1; f2]; its last entry is f2_hat).
        name: system name.

    Notes:
        The leading minus and Phi_hat inside the braces of (5.71) are rebuilt from stability
        [UNSURE, spec §3.1]; eps_den is [NOT REPORTED] (1e-4, P7).
    """

    def __init__(self, config: DuffingNominalConfig | None = None, *, num_states: int = 2, n_f: int = 1,
                 name: str = "nominal"):
        super().__init__()
        config = DuffingNominalConfig() if config is None else config
        self.config = config
        self.law = DuffingNominalLaw(config, int(num_states), f"DuffingNominal({name})")
        self.K = self.law.K
        self.set_name(name)
        self._declare(int(num_states), 1, int(n_f))
        self._out = np.zeros(1)

    def _calc(self, context, output):
        e, xdr2, f2, B = self._inputs(context)
        u = self.law(e, xdr2, f2, B, self._out)
        self._check(context, u)
        output.SetFromVector(u)


class FeedbackLinearizingNominal(_NominalBase):
    """u_n = -B_hat^+ (f2_hat + Kp (x1 - x1*) + Kd (x2 - x2*) - x2*'), eq. (5.73).

    .. pydrake_system::

        name: FeedbackLinearizingNominal
        input_ports:
        - x
        - x_ref
        - xdot_ref (optional)
        - f_hat
        - B_hat
        output_ports:
        - u_n

    Stateless; ``u_n`` has direct feedthrough from every input. ``B_hat`` is vec(B_hat)
    (column-major); ``f_hat`` has m entries (f2_hat) or n ([f1; f2]).

    Args:
        config: Kp, Kd and the pseudoinverse mode (FeedbackLinearizingNominalConfig).
        num_states, num_inputs: n and m.
        n_f: the size of ``f_hat`` (m, or n).
        name: system name.

    Notes:
        ^+ is the Moore-Penrose pseudoinverse (Def. 4.2), computed by LU when B_hat is well
        conditioned (it then equals the inverse) with an SVD fallback; ``inverse="damped"``
        is the damped least-squares option of spec P8.
    """

    def __init__(self, config: FeedbackLinearizingNominalConfig | None = None, *, num_states: int = 14,
                 num_inputs: int = 7, n_f: int | None = None, name: str = "nominal"):
        super().__init__()
        where = f"FeedbackLinearizingNominal({name})"
        if config is None:
            raise ConfigError(f"{where}: a FeedbackLinearizingNominalConfig is required (Kp, Kd depend on the plant; "
                              "panda_sim_config().nominal has Kp = Kd = 5 I)")
        n, m = int(num_states), int(num_inputs)
        if not (1 <= m <= n):
            raise ConfigError(f"{where}: num_inputs={num_inputs!r} must satisfy 1 <= m <= n = {num_states!r}")
        n_f = m if n_f is None else int(n_f)
        if n_f not in (m, n):
            raise ConfigError(f"{where}: n_f={n_f!r} must be m={m} or n={n}")
        self.config = config
        self.law = FeedbackLinearizingLaw(config, n, m, where)
        self.K, self.solver = self.law.K, self.law.solver
        self.set_name(name)
        self._declare(n, m, n_f)
        self._out = np.zeros(m)

    def _calc(self, context, output):
        e, xdr2, f2, B = self._inputs(context)
        u = self.law(e, xdr2, f2, np.asfortranarray(B), self._out)
        self._check(context, u)
        output.SetFromVector(u)
