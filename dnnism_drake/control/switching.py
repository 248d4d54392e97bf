"""The discontinuous part u_r (5.44) / (2.5) / (5.70) and the average-control filter (5.67)-(5.68).

Sampling. :class:`DiscontinuousControl` is a stateless feedthrough block; in a diagram its
output must reach the plant only through a sampled stage (a ZeroOrderHold, the sampled
:class:`AverageControlFilter`, or a composite controller), never directly under an
error-controlled integrator (CONTRIBUTING, "Sliding modes are sampled").
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.switching_math import SwitchingConfig, lowpass_factor, lowpass_update, switching_law
from dnnism_drake.errors import ConfigError, check_finite, check_positive


class DiscontinuousControl(LeafSystem):
    """u_r = -rho sigma/||sigma|| (5.44), -rho sign(sigma) (2.5) or -rho sigma/(||sigma|| + eps_bl) (5.70)
    (with ``config.sign = +1``: the observer injection +rho sigma/||sigma||, (7.4)).

    .. pydrake_system::

        name: DiscontinuousControl
        input_ports:
        - sigma
        - rho
        output_ports:
        - u_r

    ``sigma`` (m), ``rho`` (1) -> ``u_r`` (m), direct feedthrough from both inputs; no state.

    Args:
        config: the law and eps_bl (SwitchingConfig; ``filtered``/``mu`` are not used here).
        num_inputs: m.
        name: system name.

    Notes:
        u_r = 0 at sigma = 0 for the unit vector and sign(0) = 0 (P25).
    """

    def __init__(self, config: SwitchingConfig | None = None, *, num_inputs: int = 1,
                 name: str = "discontinuous_control"):
        super().__init__()
        config = SwitchingConfig() if config is None else config
        config.validate(f"DiscontinuousControl({name})")
        m = int(num_inputs)
        if m < 1:
            raise ConfigError(f"DiscontinuousControl({name}): num_inputs={num_inputs!r} must be >= 1")
        self.config = config
        self.set_name(name)
        self._sigma = self.DeclareVectorInputPort("sigma", m)
        self._rho = self.DeclareVectorInputPort("rho", 1)
        self.DeclareVectorOutputPort("u_r", m, self._calc)

    def _calc(self, context, output):
        rho = self._rho.Eval(context)[0]
        sigma = self._sigma.Eval(context)
        u = switching_law(self.config.law, sigma, rho, eps_bl=self.config.eps_bl, sign=float(self.config.sign))
        if not np.all(np.isfinite(u)):
            check_finite(self.get_name(), context.get_time(), sigma=sigma, rho=np.array([rho]), u_r=u)
        output.SetFromVector(u)


class AverageControlFilter(LeafSystem):
    """The sampled first-order filter mu u_av' = u_r - u_av of (2.75) / (5.67)-(5.68), exact ZOH.

    .. pydrake_system::

        name: AverageControlFilter
        input_ports:
        - u_r
        output_ports:
        - u_av

    State: discrete u_av (m), u_av(t0) = 0. Periodic update (period Ts, offset 0):
    u_av <- a u_av + (1 - a) u_r,k with a = e^{-Ts/mu} (exact for an input held over the
    sample; explicit Euler would need Ts < mu).

    Output (``lookahead=False``, default): the state, no direct feedthrough; read at t_k
    before the update (e.g. by a log sink) it is the exact continuous solution at t_k, e.g.
    1 - e^{-t_k/mu} for a unit step. ``lookahead=True``: a u_av + (1 - a) u_r (feedthrough
    from u_r), i.e. the value after the update of the current sample, so that a downstream
    sampled stage at t_k sees u_av,k+1 as the composite controller applies it (no added
    delay); used by the modular DNN-ISM diagram.

    Args:
        mu: the time constant mu > 0 [s] (P27: not a bandwidth).
        period: Ts > 0 [s].
        num_inputs: m.
        lookahead: see above.
        name: system name.
    """

    def __init__(self, mu: float = 0.01, *, period: float = 1e-4, num_inputs: int = 1, lookahead: bool = False,
                 name: str = "average_control"):
        super().__init__()
        where = f"AverageControlFilter({name})"
        self.mu = check_positive(where, "mu", mu)
        self.period = check_positive(where, "period", period)
        m = int(num_inputs)
        if m < 1:
            raise ConfigError(f"{where}: num_inputs={num_inputs!r} must be >= 1")
        self.a = lowpass_factor(self.period, self.mu)
        self.set_name(name)
        self._ur = self.DeclareVectorInputPort("u_r", m)
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(m)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        if lookahead:
            self.DeclareVectorOutputPort("u_av", m, self._calc_lookahead)
        else:
            self.DeclareStateOutputPort("u_av", self._state)

    def _calc_lookahead(self, context, output):
        s = context.get_discrete_state(self._state).get_value().copy()
        output.SetFromVector(lowpass_update(s, self._ur.Eval(context), self.a))

    def _update(self, context, discrete_state):
        s = context.get_discrete_state(self._state).get_value().copy()
        new = lowpass_update(s, self._ur.Eval(context), self.a)
        check_finite(self.get_name(), context.get_time(), u_av=new)
        discrete_state.get_mutable_value(self._state)[:] = new
