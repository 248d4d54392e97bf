"""The integral sliding variable (5.39)-(5.43) / (7.9)-(7.10) as a sampled LeafSystem (identity I1)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.sliding_math import (
    IntegralSlidingLaw,
    SlidingConfig,
    observer_rates,
    predicted_x2_rate,
    reference_jumped,
    sliding_matrices,
)
from dnnism_drake.errors import ConfigError, check_finite, check_positive


class IntegralSlidingVariable(LeafSystem):
    """sigma = C xi - w with w' = C1 y1 + C2 y2, eqs. (5.39)-(5.43) via identity I1, or (7.9)-(7.10).

    .. pydrake_system::

        name: IntegralSlidingVariable
        input_ports:
        - x
        - f_hat
        - B_hat
        - u_n
        - mode (reset_on_mode)
        - x_ref (reset_on_reference_jump)
        - xdot_ref (reset_on_reference_jump)
        output_ports:
        - sigma
        - w
        - reset_count

    State form (``config.form == "state"``, xi = x): ``f_hat`` has m entries (f2_hat; known
    f1) or n ([f1_hat; f2_hat], ``sliding.f1 == "network"``); ``B_hat`` is vec(B_hat), m^2,
    column-major; y1 = f1, y2 = f2_hat + B_hat u_n.

    Observer form (``config.form == "observer"``, xi = x - x_hat, the ISM-UIO of Ch. 7): the
    inputs are ``x``, ``x_hat``, ``f_hat`` (Phi_hat(x), n entries), ``d`` (the observer's drift,
    n), ``B_x``, ``B_xhat`` (m^2 each, column-major), ``u`` (the applied control) and ``v_n``
    (the observer's nominal injection), and y = :func:`~dnnism_drake.control.sliding_math.observer_rates`
    of (7.10). With x_hat(t0) = x(t0), w(t0) = 0 = z(t0).

    ``sigma`` depends on the state and on ``x`` (and ``x_hat``, and the reset inputs) only
    (declared prerequisites): no algebraic loop through f_hat, B_hat, u_n. ``w`` and
    ``reset_count`` come from state.

    State: discrete [w (m); initialised flag; mode_prev; reset_count; x*_prev (n); x*'_prev (n)].
    Periodic update (period Ts, offset 0): at the first sample, and at a reset, w <- C xi(t_k)
    (P2: from the ACTUAL state, whenever the plant's context was set), then
    w <- w + Ts (C1 y1_k + C2 y2_k) (forward Euler). Before the first sample ``sigma`` reads 0,
    and at a reset sample it already reads 0 (the value after the reset), so sigma(t_k) = 0
    exactly there. All numerics: :class:`~dnnism_drake.control.sliding_math.IntegralSlidingLaw`,
    shared with the composite controller.

    Args:
        config: C1, C2, the f1 mode, the form and the resets (SlidingConfig).
        num_states, num_inputs: n and m.
        period: Ts > 0 [s].
        known_f1: f1(x) for ``config.f1 == "callable"`` (state form).
        name: system name.

    Notes:
        The reference never enters: sigma = sigma0 - z_hat = C x - w exactly (spec §2.13 I1),
        so a set-point jump leaves sigma continuous (P3) unless ``reset_on_reference_jump``
        re-anchors it (spec-ch10 §2.7). The printed "sigma = sigma0 + z" of §5.5 is a typo
        (P1). z_hat is driven by u_n only, not by u (5.43). The observer drift reading (A, B
        or D of spec-ch7-8 §2.5) is the caller's choice of the ``d`` input.
    """

    def __init__(self, config: SlidingConfig | None = None, *, num_states: int = 2, num_inputs: int = 1,
                 period: float = 1e-4, known_f1=None, name: str = "sliding"):
        super().__init__()
        where = f"IntegralSlidingVariable({name})"
        config = SlidingConfig() if config is None else config
        config.validate(where)
        n, m = int(num_states), int(num_inputs)
        if not (1 <= m <= n):
            raise ConfigError(f"{where}: num_inputs={num_inputs!r} must satisfy 1 <= m <= n = {num_states!r}")
        self.observer = config.form == "observer"
        if self.observer:   # f1 is not a mode here: the f_hat input carries [Phi1; Phi2](x)
            self.C1, self.C2 = sliding_matrices(n, m, c1=config.c1, c2=config.c2, C1=config.C1, C2=config.C2,
                                                where=where)
        else:
            self.C1, self.C2 = config.matrices(n, m, where)
        self.law = IntegralSlidingLaw(self.C1, self.C2, period)
        self.C = self.law.C
        if not self.observer and (config.f1 == "callable") != (known_f1 is not None):
            raise ConfigError(f"{where}: known_f1 must be given iff config.f1 == 'callable' (f1={config.f1!r})")
        self.f1_mode, self.known_f1 = config.f1, known_f1
        self.period = check_positive(where, "period", period)
        self.n, self.m, self.p = n, m, n - m
        self.set_name(name)
        self._reset_mode = bool(config.reset_on_mode)
        self._jump = float(config.reset_on_reference_jump)
        n_f = n if (config.f1 == "network" or self.observer) else m
        self._x = self.DeclareVectorInputPort("x", n)
        pre = {self._x.ticket()}
        if self.observer:
            self._xh = self.DeclareVectorInputPort("x_hat", n)
            pre.add(self._xh.ticket())
            self._f = self.DeclareVectorInputPort("f_hat", n)
            self._d = self.DeclareVectorInputPort("d", n)
            self._Bx = self.DeclareVectorInputPort("B_x", m * m)
            self._Bxh = self.DeclareVectorInputPort("B_xhat", m * m)
            self._u = self.DeclareVectorInputPort("u", m)
            self._un = self.DeclareVectorInputPort("v_n", m)
        else:
            self._f = self.DeclareVectorInputPort("f_hat", n_f)
            self._B = self.DeclareVectorInputPort("B_hat", m * m)
            self._un = self.DeclareVectorInputPort("u_n", m)
        self._mode = self.DeclareVectorInputPort("mode", 1) if self._reset_mode else None
        if self._mode is not None:
            pre.add(self._mode.ticket())
        if self._jump > 0.0:
            self._xr = self.DeclareVectorInputPort("x_ref", n)
            self._xdr = self.DeclareVectorInputPort("xdot_ref", n)
            pre |= {self._xr.ticket(), self._xdr.ticket()}
        # state: w (m) | initialised | mode_prev | reset_count | x*_prev (n) | x*'_prev (n)
        self._i_init, self._i_mode, self._i_count = m, m + 1, m + 2
        self._xr_prev = slice(m + 3, m + 3 + n)
        self._xdr_prev = slice(m + 3 + n, m + 3 + 2 * n)
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(m + 3 + 2 * n)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        own = self.discrete_state_ticket(self._state)
        self.DeclareVectorOutputPort("sigma", m, self._calc_sigma, prerequisites_of_calc={own} | pre)
        self.DeclareVectorOutputPort("w", m, self._calc_w, prerequisites_of_calc={own})
        self.DeclareVectorOutputPort("reset_count", 1, lambda c, o: o.SetFromVector(
            [c.get_discrete_state(self._state).get_value()[self._i_count]]), prerequisites_of_calc={own})

    def _xi(self, context):
        x = self._x.Eval(context)
        return x - self._xh.Eval(context) if self.observer else x

    def _resets_now(self, context, s) -> bool:
        """Whether a reset fires at this sample (the same test as the composite controller)."""
        if s[self._i_init] == 0.0:
            return True
        if self._mode is not None and float(self._mode.Eval(context)[0]) != s[self._i_mode]:
            return True
        if self._jump > 0.0 and reference_jumped(self._xr.Eval(context), s[self._xr_prev], s[self._xdr_prev],
                                                 self.period, self._jump):
            return True
        return False

    def _calc_sigma(self, context, output):
        s = context.get_discrete_state(self._state).get_value()
        if self._resets_now(context, s):
            output.SetFromVector(np.zeros(self.m))      # w(t_k) = C xi(t_k): sigma = 0 at a (re)anchor
        else:
            out = np.zeros(self.m)
            self.law.sigma(self._xi(context), s[: self.m], out)
            output.SetFromVector(out)

    def _calc_w(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[: self.m])

    def _rates(self, context, x):
        m, p = self.m, self.p
        if self.observer:
            Bx = self._Bx.Eval(context).reshape((m, m), order="F")
            Bxh = self._Bxh.Eval(context).reshape((m, m), order="F")
            return observer_rates(self._f.Eval(context), self._d.Eval(context), Bx, Bxh, self._u.Eval(context),
                                  self._un.Eval(context), p)
        f_hat = self._f.Eval(context)
        f2 = f_hat[p:] if self.f1_mode == "network" else f_hat
        B = self._B.Eval(context).reshape((m, m), order="F")
        y2 = predicted_x2_rate(f2, B, self._un.Eval(context), np.zeros(m))
        if self.f1_mode == "x2":
            y1 = x[p:]
        elif self.f1_mode == "callable":
            y1 = np.asarray(self.known_f1(x), dtype=float)
        else:
            y1 = f_hat[:p]
        return y1, y2

    def _update(self, context, discrete_state):
        s = context.get_discrete_state(self._state).get_value()
        new = s.copy()
        w = new[: self.m]
        xi = self._xi(context)
        if self._resets_now(context, s):
            self.law.anchor(xi, w)
            if s[self._i_init] != 0.0:
                new[self._i_count] += 1.0
        new[self._i_init] = 1.0
        if self._mode is not None:
            new[self._i_mode] = float(self._mode.Eval(context)[0])
        if self._jump > 0.0:
            new[self._xr_prev] = self._xr.Eval(context)
            new[self._xdr_prev] = self._xdr.Eval(context)
        y1, y2 = self._rates(context, self._x.Eval(context))
        self.law.advance(w, y1, np.array(y2, dtype=float))
        check_finite(self.get_name(), context.get_time(), w=w)
        discrete_state.get_mutable_value(self._state)[:] = new
