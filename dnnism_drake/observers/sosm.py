"""The bank of second-order sliding-mode UIOs of Sec. 8.3.2 as a Drake block.

The numerics (observer (8.22), sliding variables (8.23), the optimal-reaching law (8.25),
the estimate (8.28) and the flags (8.29)) are in :mod:`dnnism_drake.observers.sosm_math`;
:class:`SosmUio` only declares the ports, the discrete state and the periodic update.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.sosm_math import SosmUioConfig, SosmUioLaw, threshold_flags


class SosmUio(LeafSystem):
    """n scalar SOSM unknown-input observers (one per joint), sampled with period Ts.

    .. pydrake_system::

        name: SosmUio
        input_ports:
        - q_c
        - v_c
        - y
        - qddot (only with sigma2_mode="oracle")
        output_ports:
        - delta_y_hat
        - flags
        - sigma
        - q_hat
        - v_hat

    Inputs (size n): ``q_c``, ``v_c`` the (corrected) joint positions and velocities, ``y``
    the acceleration command of the inverse-dynamics law (8.20) (so that q̈_c = y + δ_y,
    (8.21)), ``qddot`` the plant's true acceleration (oracle mode only). Outputs: the
    estimate δ̂_y = v (8.28) (n), the actuator-fault flags (8.29) (n), ``sigma`` = [σ1; σ2]
    (2n, (8.23)), the observer states q̂_c, q̂̇_c (n each). Every output is a function of the
    discrete state only (no direct feedthrough); they change at the samples t_k = k Ts.

    One periodic update per sample (offset 0) runs :meth:`SosmUioLaw.step`: the first sample
    initialises q̂_c = q_c, q̂̇_c = q̇_c, v = 0 (spec §3.2); then the observer (8.22) is
    propagated over [t_(k−1), t_k), σ1, σ2 are formed, w = α sign(σ1 + σ2|σ2|/(2α_r)) (8.25)
    and v += Ts w. The discrete state is one vector of size 7n + 1 (layout in
    :mod:`~dnnism_drake.observers.sosm_math`). The torque estimate δ̂_τ = M(q_c) δ̂_y (8.30)
    needs the robot model and is left to the loop.

    Args:
        config: the :class:`SosmUioConfig` (α, α_r, β, Ts, thresholds, σ2 mode, y timing).
        num_channels: n >= 1 (7 for the Panda).
        name: the system's name (default ``"sosm_uio"``).

    Raises:
        ConfigError: on a bad config or n (the message names the field).

    Notes:
        [UNSURE] items of spec-ch7-8 §2.9 / §3.2, all config fields: α_r = 20 (F_i not given);
        Ts = 1 ms (not stated); σ2 by differencing the measured velocity (``velocity_fd``; the
        dissertation does not say how σ2 is obtained); the y read at t_k is taken as the y
        applied on [t_(k−1), t_k) (``y_timing="applied_before"``, y held from the previous
        sample); with a sampled sensor feeding both the controller and the observer the
        matching choice is ``"applied_after"`` (see :mod:`.sosm_math`). The
        observer model (8.22) with its held input is integrated exactly (ZOH), which removes
        the O(Ts²) per-step bias of (semi-implicit) Euler.
    """

    def __init__(self, config: SosmUioConfig | None = None, num_channels: int = 1, *, name: str = "sosm_uio"):
        super().__init__()
        where = "SosmUio"
        config = SosmUioConfig() if config is None else config
        if not isinstance(config, SosmUioConfig):
            raise ConfigError(f"{where}: config={config!r} must be a SosmUioConfig")
        self.law = law = SosmUioLaw(config, num_channels, where)
        self.config = config
        self.set_name(name)
        n = law.n
        self._q = self.DeclareVectorInputPort("q_c", n)
        self._v = self.DeclareVectorInputPort("v_c", n)
        self._y = self.DeclareVectorInputPort("y", n)
        self._qdd = self.DeclareVectorInputPort("qddot", n) if config.sigma2_mode == "oracle" else None
        self._state = self.DeclareDiscreteState(BasicVector(law.initial_state()))
        self.DeclarePeriodicDiscreteUpdateEvent(law.period, 0.0, self._update)
        pre = {self.xd_ticket()}
        s = law.slices
        self.DeclareVectorOutputPort("delta_y_hat", n, lambda c, o: o.SetFromVector(self._field(c, s["v"])),
                                     prerequisites_of_calc=pre)
        self.DeclareVectorOutputPort("flags", n, self._calc_flags, prerequisites_of_calc=pre)
        self.DeclareVectorOutputPort("sigma", 2 * n, lambda c, o: o.SetFromVector(
            self._field(c, slice(s["sigma1"].start, s["sigma2"].stop))), prerequisites_of_calc=pre)
        self.DeclareVectorOutputPort("q_hat", n, lambda c, o: o.SetFromVector(self._field(c, s["q_hat"])),
                                     prerequisites_of_calc=pre)
        self.DeclareVectorOutputPort("v_hat", n, lambda c, o: o.SetFromVector(self._field(c, s["v_hat"])),
                                     prerequisites_of_calc=pre)

    @property
    def num_channels(self) -> int:
        return self.law.n

    def _field(self, context, sl) -> np.ndarray:
        return context.get_discrete_state(self._state).get_value()[sl]

    def _calc_flags(self, context, output):
        output.SetFromVector(threshold_flags(self._field(context, self.law.slices["v"]), self.law.low, self.law.high))

    def _update(self, context, discrete_state):
        state = context.get_discrete_state(self._state).get_value().copy()
        qdd = self._qdd.Eval(context) if self._qdd is not None else None
        self.law.step(state, self._q.Eval(context), self._v.Eval(context), self._y.Eval(context), qdd,
                      time=context.get_time())
        discrete_state.set_value(self._state, state)
