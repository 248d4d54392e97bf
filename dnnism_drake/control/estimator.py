"""The DNN estimator with online adaptation, eqs. (5.15)-(5.17) and (5.45)-(5.49), as a LeafSystem.

One :class:`DnnEstimator` per network: ``kind="drift"`` is Phi_hat (f2, or [f1; f2] in the
general case), ``kind="effectiveness"`` is Psi_hat (vec B, column-major, m heads). The
numerics are :class:`~dnnism_drake.control.estimator_math.AdaptiveNetwork`.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.estimator_math import (
    AdaptationError,
    AdaptationErrorConfig,
    AdaptiveNetwork,
    Cotangents,
    NetworkConfig,
)
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.errors import ConfigError, check_finite, check_positive

KINDS = ("drift", "effectiveness")


class DnnEstimator(LeafSystem):
    """A DNN estimator adapted online by (5.45)-(5.49) with the projection of App. A.

    .. pydrake_system::

        name: DnnEstimator
        input_ports:
        - x
        - sigma
        - u_n (effectiveness only)
        - phase (optional)
        - premultiplier (drift, premultiplied only)
        output_ports:
        - y
        - norm_ratio
        - projection_count
        - theta

    ``y`` = Phi_hat(x) with the current weights: f_hat (m; n in the general case) or
    vec(B_hat) (m^2, column-major (5.17)). It depends on the state and on ``x`` only
    (declared prerequisites), so the estimator closes no algebraic loop with the nominal law
    and the sliding variable. ``norm_ratio`` = max_b ||theta_b||/(Vbar_b + alpha_b),
    ``projection_count`` (cumulative activations) and ``theta`` (flat column-major, the
    :class:`~dnnism_drake.networks.Mlp` layout) come from state.

    State: discrete, [theta; projection_count]. Periodic update (period Ts, offset 0): in
    phase 1 (``phase`` input < 1.5, or unconnected), theta <- R(theta + Ts proj(Gamma ⊙
    Lambda^T g)) at x_k with the cotangent (known f1) g = C2^T sigma_k, (general) g = C^T
    sigma_k, (effectiveness) g = kron(u_n,k, C2^T sigma_k); in phase 2 theta is frozen.

    Args:
        config: architecture, Gamma, initialisation and projection (NetworkConfig).
        kind: ``"drift"`` or ``"effectiveness"``.
        num_states, num_inputs: n and m.
        period: Ts > 0 [s].
        sliding: C1, C2 and the f1 mode (``"network"`` = the general case).
        theta0: initial weights (Mlp layout); default drawn from ``default_rng(seed)``.
        seed: seed of the default initial weights.
        output_bias: b0 of the initial output bias vec(b0 I) (effectiveness; spec P6).
        adapt: False freezes the weights.
        error: the adaptation error e(sigma) that replaces sigma in the cotangents (linear or
            BLF, :class:`~dnnism_drake.control.estimator_math.AdaptationErrorConfig`).
        premultiplied: (drift only) the output is P(x) Phi_hat(x) with a known m x m P on the
            ``premultiplier`` input (m^2, column-major; Ch. 9: P = M(q)^-1, a torque-level
            network), and the cotangent is P^T C2^T e (9.19).
        name: system name.

    Notes:
        The projection acts on the adaptable entries of each block (the structural column
        [0 .. 0 1] of V_j is fixed, spec P10), one ball per V_j and per output head
        [UNSURE, spec §2.8]; Vbar_b = max(10, 5 ||theta_b(t0)||), alpha = 0.1 Vbar by default
        [NOT REPORTED].
    """

    def __init__(self, config: NetworkConfig | None = None, *, kind: str = "drift", num_states: int = 2,
                 num_inputs: int = 1, period: float = 1e-4, sliding: SlidingConfig | None = None,
                 theta0=None, seed: int = 0, output_bias: float = 1.0, adapt: bool = True,
                 error: AdaptationErrorConfig | None = None, premultiplied: bool = False,
                 name: str = "dnn_estimator"):
        super().__init__()
        where = f"DnnEstimator({name})"
        if config is None:
            raise ConfigError(f"{where}: a NetworkConfig is required (its learning rate depends on the plant; e.g. "
                              "duffing_config().phi)")
        sliding = SlidingConfig() if sliding is None else sliding
        if kind not in KINDS:
            raise ConfigError(f"{where}: kind={kind!r}; allowed: {KINDS}")
        n, m = int(num_states), int(num_inputs)
        if not (1 <= m <= n):
            raise ConfigError(f"{where}: num_inputs={num_inputs!r} must satisfy 1 <= m <= n = {num_states!r}")
        self.period = check_positive(where, "period", period)
        sliding.validate(f"{where}.sliding")
        self.C1, self.C2 = sliding.matrices(n, m, f"{where}.sliding")
        self.general = sliding.f1 == "network"
        self.kind = kind
        self.set_name(name)
        if kind == "drift":
            net = config.make_mlp(n, n, heads=(n - m, m)) if self.general else config.make_mlp(n, m)
        else:
            net = config.make_mlp(n, m * m, heads=(m,) * m)
        if theta0 is None:
            bias = None if kind == "drift" else output_bias * np.eye(m).reshape(-1, order="F")
            theta0 = net.init_params(np.random.default_rng(int(seed)), std=config.init_std, output_bias=bias)
        self.estimator = AdaptiveNetwork(net, config, theta0, where=where)
        self.adapt = bool(adapt)
        self.n, self.m = n, m
        self.cotangents = Cotangents(self.C1, self.C2, self.general)
        self.error = AdaptationError(AdaptationErrorConfig() if error is None else error, m, f"{where}.error")
        if premultiplied and (kind != "drift" or self.general):
            raise ConfigError(f"{where}: premultiplied=True is for a drift network with known f1 (kind='drift'); got "
                              f"kind={kind!r}, sliding.f1={sliding.f1!r}")
        self.premultiplied = bool(premultiplied)
        N = net.num_params
        self._N = N
        self._x = self.DeclareVectorInputPort("x", n)
        self._sigma = self.DeclareVectorInputPort("sigma", m)
        self._un = self.DeclareVectorInputPort("u_n", m) if kind == "effectiveness" else None
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._P = self.DeclareVectorInputPort("premultiplier", m * m) if self.premultiplied else None
        self._state = self.DeclareDiscreteState(BasicVector(np.concatenate([self.estimator.theta0, [0.0]])))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        own = {self.discrete_state_ticket(self._state)}
        y_pre = {self.discrete_state_ticket(self._state), self._x.ticket()}
        if self._P is not None:
            y_pre.add(self._P.ticket())
        self.DeclareVectorOutputPort("y", net.n_out, self._calc_y, prerequisites_of_calc=y_pre)
        self.DeclareVectorOutputPort("norm_ratio", 1, self._calc_ratio, prerequisites_of_calc=own)
        self.DeclareVectorOutputPort("projection_count", 1, self._calc_count, prerequisites_of_calc=own)
        self.DeclareVectorOutputPort("theta", N, self._calc_theta, prerequisites_of_calc=own)

    @property
    def net(self):
        """The :class:`~dnnism_drake.networks.Mlp`."""
        return self.estimator.net

    def _theta(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()[: self._N]

    def _premultiplier(self, context):
        return self._P.Eval(context).reshape((self.m, self.m), order="F") if self._P is not None else None

    def _calc_y(self, context, output):
        y = self.estimator.forward(self._theta(context), self._x.Eval(context))
        P = self._premultiplier(context)
        output.SetFromVector(y if P is None else P @ y)

    def _calc_ratio(self, context, output):
        output.SetFromVector([self.estimator.norm_ratio(self._theta(context))])

    def _calc_count(self, context, output):
        output.SetFromVector([context.get_discrete_state(self._state).get_value()[self._N]])

    def _calc_theta(self, context, output):
        output.SetFromVector(self._theta(context))

    def cotangent(self, sigma, u_n=None, premultiplier=None) -> np.ndarray:
        """g of (5.45)-(5.49) with e = e(sigma): P^T C2^T e, C^T e (general) or kron(u_n, C2^T e)
        (:class:`~dnnism_drake.control.estimator_math.Cotangents`)."""
        e, _ = self.error(np.asarray(sigma, dtype=float))
        g2 = self.cotangents.c2t_e(e).copy()
        if self.kind == "drift":
            return self.cotangents.drift(e, np.zeros(self.net.n_out), g2=g2, premultiplier=premultiplier)
        out = np.zeros((self.m, self.m))
        return self.cotangents.effectiveness(np.asarray(u_n, dtype=float), g2, out).reshape(-1)

    def _update(self, context, discrete_state):
        phase = self._phase.Eval(context)[0] if self._phase.HasValue(context) else 1.0
        if not self.adapt or phase > 1.5:
            return
        s = context.get_discrete_state(self._state).get_value()
        x = self._x.Eval(context)
        g = self.cotangent(self._sigma.Eval(context), self._un.Eval(context) if self._un is not None else None,
                           self._premultiplier(context))
        theta, active = self.estimator.adapt(s[: self._N], x, g, self.period)
        check_finite(self.get_name(), context.get_time(), theta=theta)
        out = discrete_state.get_mutable_value(self._state)
        out[: self._N] = theta
        out[self._N] = s[self._N] + active
