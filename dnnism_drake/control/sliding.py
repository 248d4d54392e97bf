"""The integral sliding variable (5.39)-(5.43) as a sampled LeafSystem (identity I1)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.errors import ConfigError, check_finite, check_positive


class IntegralSlidingVariable(LeafSystem):
    """sigma = C x - w with w' = C1 f1 + C2 (f2_hat + B_hat u_n), eqs. (5.39)-(5.43) via identity I1.

    .. pydrake_system::

        name: IntegralSlidingVariable
        input_ports:
        - x
        - f_hat
        - B_hat
        - u_n
        output_ports:
        - sigma
        - w

    ``f_hat`` has m entries (f2_hat; known f1) or n ([f1_hat; f2_hat], ``sliding.f1 ==
    "network"``); ``B_hat`` is vec(B_hat), m^2, column-major. ``sigma`` depends on the state
    and ``x`` only (declared prerequisites): no algebraic loop through f_hat, B_hat, u_n.
    ``w`` comes from state.

    State: discrete [w (m); initialised flag]. Periodic update (period Ts, offset 0):
    at the first sample w <- C x(t0) (P2: from the ACTUAL initial state, whenever the
    plant's context was set), then w <- w + Ts (C1 f1_k + C2 (f2_hat_k + B_hat_k u_n,k))
    (forward Euler). Before the first sample ``sigma`` reads 0, the value that
    w(t0) = C x(t0) gives, so sigma(t0) = 0 exactly.

    Args:
        config: C1, C2 and the f1 mode (SlidingConfig).
        num_states, num_inputs: n and m.
        period: Ts > 0 [s].
        known_f1: f1(x) for ``config.f1 == "callable"``.
        name: system name.

    Notes:
        The reference never enters: sigma = sigma0 - z_hat = C x - w exactly (spec §2.13 I1),
        so a set-point jump leaves sigma continuous (P3). The printed "sigma = sigma0 + z" of
        §5.5 is a typo (P1). z_hat is driven by u_n only, not by u (5.43).
    """

    def __init__(self, config: SlidingConfig | None = None, *, num_states: int = 2, num_inputs: int = 1,
                 period: float = 1e-4, known_f1=None, name: str = "sliding"):
        super().__init__()
        where = f"IntegralSlidingVariable({name})"
        config = SlidingConfig() if config is None else config
        config.validate(where)
        n, m = int(num_states), int(num_inputs)
        if not (1 <= m < n):
            raise ConfigError(f"{where}: num_inputs={num_inputs!r} must satisfy 1 <= m < n = {num_states!r}")
        self.C1, self.C2 = config.matrices(n, m, where)
        self.C = np.hstack([self.C1, self.C2])
        if (config.f1 == "callable") != (known_f1 is not None):
            raise ConfigError(f"{where}: known_f1 must be given iff config.f1 == 'callable' (f1={config.f1!r})")
        self.f1_mode, self.known_f1 = config.f1, known_f1
        self.period = check_positive(where, "period", period)
        self.n, self.m, self.p = n, m, n - m
        self.set_name(name)
        n_f = n if config.f1 == "network" else m
        self._x = self.DeclareVectorInputPort("x", n)
        self._f = self.DeclareVectorInputPort("f_hat", n_f)
        self._B = self.DeclareVectorInputPort("B_hat", m * m)
        self._un = self.DeclareVectorInputPort("u_n", m)
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(m + 1)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        own = self.discrete_state_ticket(self._state)
        self.DeclareVectorOutputPort("sigma", m, self._calc_sigma, prerequisites_of_calc={own, self._x.ticket()})
        self.DeclareVectorOutputPort("w", m, self._calc_w, prerequisites_of_calc={own})

    def _calc_sigma(self, context, output):
        s = context.get_discrete_state(self._state).get_value()
        if s[self.m] == 0.0:
            output.SetFromVector(np.zeros(self.m))      # w(t0) = C x(t0)
        else:
            output.SetFromVector(self.C @ self._x.Eval(context) - s[: self.m])

    def _calc_w(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[: self.m])

    def _f1(self, x, f_hat):
        if self.f1_mode == "x2":
            return x[self.p:]
        if self.f1_mode == "callable":
            return np.asarray(self.known_f1(x), dtype=float)
        return f_hat[: self.p]

    def _update(self, context, discrete_state):
        s = context.get_discrete_state(self._state).get_value()
        x = self._x.Eval(context)
        w = self.C @ x if s[self.m] == 0.0 else s[: self.m].copy()
        f_hat = self._f.Eval(context)
        f2 = f_hat[self.p:] if self.f1_mode == "network" else f_hat
        B = self._B.Eval(context).reshape((self.m, self.m), order="F")
        w += self.period * (self.C1 @ self._f1(x, f_hat) + self.C2 @ (f2 + B @ self._un.Eval(context)))
        check_finite(self.get_name(), context.get_time(), w=w)
        out = discrete_state.get_mutable_value(self._state)
        out[: self.m] = w
        out[self.m] = 1.0
