"""The sampled super-twisting (STA) controller LeafSystem (beyond the dissertation).

It mirrors :class:`~dnnism_drake.control.smc.SmcBaseline` (whose ``law="boundary_layer"`` is
the boundary-layer SMC (5.70)): inputs ``x`` and ``x_ref`` (σ = C (x − x*),
:func:`~dnnism_drake.control.smc.smc_sigma`) or ``sigma``, a periodic discrete update of
period Ts with the first sample at t = 0, outputs ``u``, ``sigma`` and ``v`` from discrete state
(zero-order hold, no direct feedthrough). The law is
:func:`~dnnism_drake.control.super_twisting_math.sta_step`.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.smc import smc_sigma
from dnnism_drake.control.super_twisting_math import SuperTwistingConfig, sta_step
from dnnism_drake.errors import check_finite


class SuperTwistingController(LeafSystem):
    """Sampled super-twisting controller: u_k = −k1 |σ_k|^{1/2} sign σ_k + v_k, v_{k+1} = v_k − Ts k2 sign σ_k.

    .. pydrake_system::

        name: SuperTwistingController
        input_ports:
        - x
        - x_ref
        output_ports:
        - u
        - sigma
        - v

    With ``input_mode="sigma"`` the two inputs are replaced by one input ``sigma`` (size m).
    ``u`` and ``sigma`` are the values computed at the last sample t_k (held on
    [t_k, t_k + Ts)); ``v`` is the integral term v_{k+1} that the next sample will use. All
    outputs are discrete state: no direct feedthrough. In a fresh context u = σ = 0, v = v0.

    Args:
        config: a :class:`~dnnism_drake.control.super_twisting_math.SuperTwistingConfig`
            (validated here).
        name: the system's name (also used in SimulationError messages).

    Raises:
        ConfigError: on a bad config (the message names the field).

    Notes:
        [NOT IN DISSERTATION] spec-ch7-8 §2.10: the dissertation does not write out the STA;
        the law is Levant's (1993) and the standard gains k1 = 1.5 √L, k2 = 1.1 L are the
        Levant / Moreno-Osorio (2012) tuning for σ' = u + d, |d'| ≤ L. Explicit Euler of v.
    """

    def __init__(self, config: SuperTwistingConfig, *, name: str = "super_twisting"):
        super().__init__()
        config.validate()
        self.config = config
        self.set_name(name)
        m, n = config.sizes()
        self.k1, self.k2 = config.resolved_gains()
        self.period = float(config.period)
        self._mode = config.input_mode
        if self._mode == "state":
            self.C = config.matrix()
            self._x = self.DeclareVectorInputPort("x", n)
            self._xr = self.DeclareVectorInputPort("x_ref", n)
        else:
            self.C = None
            self._s_in = self.DeclareVectorInputPort("sigma", m)
        v0 = np.broadcast_to(np.asarray(config.v0, float), (m,)).copy()
        self._u_state = self.DeclareDiscreteState(BasicVector(np.zeros(m)))
        self._s_state = self.DeclareDiscreteState(BasicVector(np.zeros(m)))
        self._v_state = self.DeclareDiscreteState(BasicVector(v0))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareStateOutputPort("u", self._u_state)
        self.DeclareStateOutputPort("sigma", self._s_state)
        self.DeclareStateOutputPort("v", self._v_state)

    @property
    def num_inputs(self) -> int:
        """m, the size of u and σ."""
        return self.k1.size

    def _update(self, context, discrete_state):
        if self._mode == "state":
            sigma = smc_sigma(self.C, self._x.Eval(context), self._xr.Eval(context))
        else:
            sigma = np.asarray(self._s_in.Eval(context), dtype=float)
        check_finite(self.get_name(), context.get_time(), sigma=sigma)
        v = context.get_discrete_state(self._v_state).get_value()
        u, v_next = sta_step(sigma, v, self.k1, self.k2, self.period)
        discrete_state.set_value(self._u_state, u)
        discrete_state.set_value(self._s_state, sigma)
        discrete_state.set_value(self._v_state, v_next)

