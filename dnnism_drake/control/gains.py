"""The discontinuous gain (Thm 5.1 / Thm 5.2, (5.60)) and the phase supervisor as LeafSystems."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig, gain_step, supervisor_step
from dnnism_drake.errors import ConfigError, as_matrix, check_finite, check_positive


class DiscontinuousGain(LeafSystem):
    """rho = rho1_hat + rho2_hat ||u_n||, with (rho1_hat, rho2_hat) adapted by (5.60) in phase 2.

    .. pydrake_system::

        name: DiscontinuousGain
        input_ports:
        - u_n
        - sigma
        - phase (optional)
        output_ports:
        - rho
        - rho_hat

    ``rho`` (1) has direct feedthrough from ``u_n`` only; ``rho_hat`` (2) comes from state.

    State: discrete (rho1_hat, rho2_hat), initially (rho1, rho2). Periodic update (period
    Ts, offset 0): in phase 2 (``phase`` input > 1.5) and if ``config.adaptive``,
    rho_i <- min(rho_bar_i, rho_i + Ts rate_i) with the rates of (5.60); constant otherwise
    (and always when ``phase`` is unconnected: the constant gain of Thm 5.1).

    Args:
        config: rho1, rho2, a1, a2, gamma_hi and the caps (GainConfig).
        C2: the sliding matrix C2 (m x m), for ||C2|| in (5.60).
        period: Ts > 0 [s].
        name: system name.

    Notes:
        (5.60) uses the upper bound gamma_hi [UNSURE, spec §2.10 (i)]; a1, a2, the caps and
        gamma_hi are [NOT REPORTED] (defaults on GainConfig). The gains never decrease
        (spec P22).
    """

    def __init__(self, config: GainConfig | None = None, *, C2=None, period: float = 1e-4, name: str = "gain"):
        super().__init__()
        where = f"DiscontinuousGain({name})"
        config = GainConfig() if config is None else config
        config.validate(where)
        C2 = np.eye(1) if C2 is None else as_matrix(where, "C2", C2)
        if C2.shape[0] != C2.shape[1]:
            raise ConfigError(f"{where}: C2 has shape {C2.shape}; expected a square m x m matrix")
        m = C2.shape[0]
        self.config = config
        self.c2_norm = float(np.linalg.norm(C2, 2))
        self.period = check_positive(where, "period", period)
        self.caps = config.caps()
        self.set_name(name)
        self._un = self.DeclareVectorInputPort("u_n", m)
        self._sigma = self.DeclareVectorInputPort("sigma", m)
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._state = self.DeclareDiscreteState(BasicVector(np.array([config.rho1, config.rho2])))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        own = self.discrete_state_ticket(self._state)
        self.DeclareVectorOutputPort("rho", 1, self._calc_rho, prerequisites_of_calc={own, self._un.ticket()})
        self.DeclareStateOutputPort("rho_hat", self._state)

    def _calc_rho(self, context, output):
        r1, r2 = context.get_discrete_state(self._state).get_value()
        un = self._un.Eval(context)
        output.SetFromVector([r1 + r2 * math.sqrt(float(un @ un))])

    def _update(self, context, discrete_state):
        if not self.config.adaptive or not self._phase.HasValue(context) or self._phase.Eval(context)[0] < 1.5:
            return
        r1, r2 = context.get_discrete_state(self._state).get_value()
        s, un = self._sigma.Eval(context), self._un.Eval(context)
        g = self.config
        new = gain_step(r1, r2, math.sqrt(float(s @ s)), math.sqrt(float(un @ un)), self.period,
                        c2_norm=self.c2_norm, gamma_hi=g.gamma_hi, a1=g.a1, a2=g.a2,
                        rho1_bar=self.caps[0], rho2_bar=self.caps[1])
        check_finite(self.get_name(), context.get_time(), rho_hat=np.array(new))
        discrete_state.get_mutable_value(self._state)[:] = new


class PhaseSupervisor(LeafSystem):
    """Switches from phase 1 (adapt the weights) to phase 2 (adapt the gain) at t1 (Prop. 5.4, §5.3.2).

    .. pydrake_system::

        name: PhaseSupervisor
        input_ports:
        - sigma
        output_ports:
        - phase
        - t1

    ``phase`` (1: 1.0 or 2.0) and ``t1`` (1: -1 until the switch) come from state: no
    direct feedthrough.

    State: discrete [phase, below, below_since, t0, initialised, t1]. Periodic update (period
    Ts, offset 0): phase 2 starts at the first sample t with t - t0 >= T_arm and
    ||sigma(s)|| < varsigma for every sample s in [t - T_dwell, t]; one-way
    (:func:`~dnnism_drake.control.gains_math.supervisor_step`).

    Args:
        config: varsigma, T_arm, T_dwell, enabled (SupervisorConfig).
        num_inputs: m (the size of sigma).
        period: Ts > 0 [s].
        name: system name.

    Notes:
        The dissertation gives no rule for t1; the literal "first ||sigma|| < varsigma"
        fires at t0 where sigma = 0 (P4). Arming/dwell are [NOT REPORTED] (spec §2.10);
        ``t_dwell = 0`` is the literal rule after arming.
    """

    def __init__(self, config: SupervisorConfig | None = None, *, num_inputs: int = 1, period: float = 1e-4,
                 name: str = "supervisor"):
        super().__init__()
        where = f"PhaseSupervisor({name})"
        config = SupervisorConfig() if config is None else config
        config.validate(where)
        self.config = config
        self.period = check_positive(where, "period", period)
        self.set_name(name)
        self._sigma = self.DeclareVectorInputPort("sigma", int(num_inputs))
        self._state = self.DeclareDiscreteState(BasicVector(np.array([1.0, 0.0, 0.0, 0.0, 0.0, -1.0])))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        own = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetFromVector(self._get(c)[0:1]),
                                     prerequisites_of_calc=own)
        self.DeclareVectorOutputPort("t1", 1, lambda c, o: o.SetFromVector(self._get(c)[5:6]),
                                     prerequisites_of_calc=own)

    def _get(self, context):
        return context.get_discrete_state(self._state).get_value()

    def _update(self, context, discrete_state):
        phase, below, since, t0, init, t1 = self._get(context)
        t = context.get_time()
        if init == 0.0:
            t0, init = t, 1.0
        s = self._sigma.Eval(context)
        c = self.config
        phase, below, since, switched = supervisor_step(phase, below, since, t, t0, math.sqrt(float(s @ s)),
                                                        varsigma=c.varsigma, t_arm=c.t_arm, t_dwell=c.t_dwell,
                                                        enabled=c.enabled)
        if switched:
            t1 = t
        discrete_state.get_mutable_value(self._state)[:] = (phase, below, since, t0, init, t1)
