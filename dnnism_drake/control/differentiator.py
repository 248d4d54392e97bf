"""Sampled Levant robust exact differentiator as a LeafSystem (beyond the dissertation).

The numerics are :func:`~dnnism_drake.control.differentiator_math.levant_step` (Levant 2003's
recursive form, Livne-Levant 2014 discretisation); this block holds z in discrete state and
updates it periodically.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.differentiator_math import (LevantDifferentiatorConfig, levant_initial_state,
                                                      levant_step)
from dnnism_drake.errors import check_finite

#: the output port names, z_0, z_1, z_2
OUTPUT_NAMES = ("f_hat", "df_hat", "ddf_hat")


class LevantDifferentiator(LeafSystem):
    """Sampled k-th order (k = 1, 2) Levant differentiator of a vector signal, per component.

    .. pydrake_system::

        name: LevantDifferentiator
        input_ports:
        - f
        output_ports:
        - f_hat
        - df_hat
        - ddf_hat

    ``ddf_hat`` exists only for ``order = 2``. At each sample t_k = k Ts (first at t = 0) the
    block reads f_k and steps z_{k+1} = z_k + Ts v(z_k, f_k) (+ Taylor terms); the outputs
    are z_{k+1} held on [t_k, t_k + Ts): the estimates of f^{(i)}(t_{k+1}), so a sampled block
    reading them at t_{k+1} gets the estimate for its own instant. Outputs are discrete state
    (no direct feedthrough). With ``initialize_from_first_sample`` the first sample sets
    z_0 = f_0, z_i = 0 (i ≥ 1) before stepping; otherwise z starts at 0.

    Args:
        order: k = 1 or 2.
        L: the bound on |f^{(k+1)}|, > 0.
        period: the sampling period Ts > 0 [s].
        size: the number of components of f.
        config: a full :class:`~dnnism_drake.control.differentiator_math.LevantDifferentiatorConfig`
            instead of the four arguments (λ's, initialisation, Taylor terms).
        name: the system's name.

    Raises:
        ConfigError: on a bad order, L, period, size or λ (the message names the field).

    Notes:
        [NOT IN DISSERTATION] literature form (Levant 2003); the λ's default to Levant's table
        (1.1, 1.5[, 2]). Accuracy |z_i − f^{(i)}| ≤ μ_i L Ts^{k−i+1} after convergence.
    """

    def __init__(self, order: int = 1, L: float = float("nan"), period: float = float("nan"), size: int = 1, *,
                 config: LevantDifferentiatorConfig | None = None, name: str = "levant_differentiator"):
        super().__init__()
        cfg = config if config is not None else LevantDifferentiatorConfig(order=order, L=L, period=period,
                                                                           size=size)
        cfg.validate()
        self.config = cfg
        self.set_name(name)
        self.order, self.size = int(cfg.order), int(cfg.size)
        self.L, self.period = float(cfg.L), float(cfg.period)
        self.lambdas = cfg.resolved_lambdas()
        self._f = self.DeclareVectorInputPort("f", self.size)
        self._z = [self.DeclareDiscreteState(BasicVector(np.zeros(self.size))) for _ in range(self.order + 1)]
        self._init = self.DeclareDiscreteState(BasicVector(np.zeros(1)))  # 1 once z was initialised
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        for i in range(self.order + 1):
            self.DeclareStateOutputPort(OUTPUT_NAMES[i], self._z[i])

    def _update(self, context, discrete_state):
        f = np.asarray(self._f.Eval(context), dtype=float)
        check_finite(self.get_name(), context.get_time(), f=f)
        if self.config.initialize_from_first_sample and context.get_discrete_state(self._init).get_value()[0] == 0.0:
            z = levant_initial_state(f, self.order)
        else:
            z = np.stack([context.get_discrete_state(g).get_value() for g in self._z])
        z = levant_step(z, f, self.L, self.period, self.lambdas, taylor_terms=self.config.taylor_terms)
        check_finite(self.get_name(), context.get_time(), z=z)
        for i, g in enumerate(self._z):
            discrete_state.set_value(g, z[i])
        discrete_state.set_value(self._init, [1.0])
