"""The discontinuous gain (Thm 5.1 / Thm 5.2, (5.60)) and the phase supervisor as LeafSystems."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.gains_math import GainConfig, GainLaw, SupervisorConfig, supervisor_step
from dnnism_drake.errors import ConfigError, as_matrix, check_finite, check_positive


class DiscontinuousGain(LeafSystem):
    """rho = rho1_hat + rho2_hat ||u_n||, the coefficients moved by the law of ``config.law``:
    constant (Thm 5.1), (5.60) (Thm 5.2), (7.14a) (Thm 7.3) or the leaky (9.22) (Thm 9.1).

    .. pydrake_system::

        name: DiscontinuousGain
        input_ports:
        - u_n
        - sigma
        - phase (optional)
        - B (law 'leaky' with leaky_norm 'proof')
        output_ports:
        - rho
        - rho_hat

    ``rho`` (1) has direct feedthrough from ``u_n`` only; ``rho_hat`` (2) comes from state.

    State: discrete (rho1_hat, rho2_hat), initially (rho1, rho2). Periodic update (period
    Ts, offset 0): :meth:`GainLaw.step <dnnism_drake.control.gains_math.GainLaw.step>` when
    the law acts (``adapt_in="always"``, or ``"phase2"`` with the ``phase`` input > 1.5; an
    unconnected ``phase`` reads as phase 1, so the Thm 5.1 gain stays constant).

    Args:
        config: rho1, rho2, the law and its constants (GainConfig).
        C2: the sliding matrix C2 (m x m).
        period: Ts > 0 [s].
        name: system name.

    Notes:
        (5.60) uses the upper bound gamma_hi [UNSURE, spec §2.10 (i)]; a1, a2, the caps and
        gamma_hi are [NOT REPORTED] (defaults on GainConfig). The (5.60) and (7.14a) gains never
        decrease (spec P22); the leaky gain is clamped to [0, rho1_bar].
    """

    def __init__(self, config: GainConfig | None = None, *, C2=None, period: float = 1e-4, name: str = "gain"):
        super().__init__()
        where = f"DiscontinuousGain({name})"
        if config is None:
            raise ConfigError(f"{where}: a GainConfig is required (rho1, rho2 depend on the plant; e.g. "
                              "duffing_config().gain, panda_sim_config().gain)")
        C2 = np.eye(1) if C2 is None else as_matrix(where, "C2", C2)
        if C2.shape[0] != C2.shape[1]:
            raise ConfigError(f"{where}: C2 has shape {C2.shape}; expected a square m x m matrix")
        m = C2.shape[0]
        self.period = check_positive(where, "period", period)
        self.law = GainLaw(config, C2, self.period, where)
        self.config = config
        self.c2_norm = self.law.c2_norm
        self.caps = self.law.caps
        self.m = m
        self.set_name(name)
        self._un = self.DeclareVectorInputPort("u_n", m)
        self._sigma = self.DeclareVectorInputPort("sigma", m)
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._B = self.DeclareVectorInputPort("B", m * m) if self.law.needs_B else None
        self._state = self.DeclareDiscreteState(BasicVector(np.array(self.law.initial())))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        own = self.discrete_state_ticket(self._state)
        self.DeclareVectorOutputPort("rho", 1, self._calc_rho, prerequisites_of_calc={own, self._un.ticket()})
        self.DeclareStateOutputPort("rho_hat", self._state)

    def _calc_rho(self, context, output):
        un = self._un.Eval(context)
        rho = self.law.value(context.get_discrete_state(self._state).get_value(), math.sqrt(float(un @ un)))
        if not math.isfinite(rho):
            check_finite(self.get_name(), context.get_time(), u_n=un, rho=np.array([rho]))
        output.SetFromVector([rho])

    def _update(self, context, discrete_state):
        phase = self._phase.Eval(context)[0] if self._phase.HasValue(context) else 1.0
        if not self.law.adapts(2.0 if phase > 1.5 else 1.0):
            return
        rho_hat = context.get_discrete_state(self._state).get_value().copy()
        s, un = self._sigma.Eval(context), self._un.Eval(context)
        B = self._B.Eval(context).reshape((self.m, self.m), order="F") if self._B is not None else None
        self.law.step(rho_hat, math.sqrt(float(s @ s)), math.sqrt(float(un @ un)), B)
        check_finite(self.get_name(), context.get_time(), rho_hat=rho_hat)
        discrete_state.get_mutable_value(self._state)[:] = rho_hat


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
        norm = math.sqrt(float(s @ s))
        if not math.isfinite(norm):  # NaN would read as "not below varsigma" and hide the failure
            check_finite(self.get_name(), t, sigma=s)
        phase, below, since, switched = supervisor_step(phase, below, since, t, t0, norm,
                                                        varsigma=c.varsigma, t_arm=c.t_arm, t_dwell=c.t_dwell,
                                                        enabled=c.enabled)
        if switched:
            t1 = t
        discrete_state.get_mutable_value(self._state)[:] = (phase, below, since, t0, init, t1)
