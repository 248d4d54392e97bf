"""Scheme A of Ch. 6 (§6.1) as a Drake block: the constrained nominal law and its mode logic
(numerics in :mod:`dnnism_drake.control.constraints_math`).

Wiring with the DNN-ISM controller (spec-ch6 §8.3)::

    from dnnism_drake.control.constraints import ConstrainedNominal
    from dnnism_drake.control.constraints_math import planar_panda_constrained_config

    cfg = dataclasses.replace(panda_cfg, nominal=ExternalNominalConfig(),
                              sliding=dataclasses.replace(panda_cfg.sliding, reset_on_mode=True))
    ctrl = builder.AddSystem(DnnIsmController(cfg))
    nom = builder.AddSystem(ConstrainedNominal(planar_panda_constrained_config(), num_positions=3))
    connect_constrained_nominal(builder, nom, ctrl, state_port=plant_x, x_ref=..., xdot_ref=...)
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.constraints_math import ConstrainedNominalConfig, ConstrainedNominalLaw
from dnnism_drake.errors import ConfigError, check_finite


class ConstrainedNominal(LeafSystem):
    """u_n = (1 - delta_a) u_n,r + delta_a u_n,a with the mode delta_a of (6.6), the safe state
    x_s and the box distance d_c of (6.3) (§6.1, spec-ch6 §3.5), for a time-varying box on q.

    .. pydrake_system::

        name: ConstrainedNominal
        input_ports:
        - x
        - x_ref
        - xdot_ref (optional, 0)
        - f_hat
        - B_hat
        output_ports:
        - u_n
        - mode
        - d_c
        - x_s
        - x_c
        - critical_index
        - signals

    * ``x``, ``x_ref``, ``xdot_ref``: n = 2m (x = [q; q̇]; only q̈* = xdot_ref[m:] is used).
    * ``f_hat`` (m, or n: its last m entries are f2_hat) and ``B_hat`` (m^2, column-major):
      connect the controller's ``f_hat_now`` / ``B_hat_now``.
    * ``u_n`` -> the controller's ``u_n`` (``nominal: ExternalNominalConfig``); ``mode`` (1:
      delta_a in {0, 1}) -> the controller's ``mode`` (``SlidingConfig(reset_on_mode=True)``:
      sigma is re-anchored to 0 at every change); ``d_c`` (1), ``x_s`` (n), ``x_c`` (n),
      ``critical_index`` (1, i*), ``signals`` = [u_n, mode, d_c, x_s, x_c, i*, slack] for one
      logger.

    Discrete, with a periodic update at ``config.period`` and offset 0: every output is
    computed from the state only (no feedthrough), so there is no algebraic loop with the
    controller whatever its ports depend on.

    Args:
        config: the scheme-A configuration (validated; ConfigError names the field).
        num_positions: m.
        n_f: the size of ``f_hat`` (m, default, or n for ``sliding.f1 == "network"``).
        name: system name.

    Notes:
        * Timing [implementation choice]: the update at t_k reads x(t_k) and the model of
          t_k (f_hat_now, B_hat_now) and the controller's update at the same t_k reads the
          previous value of this block's state, so u_n and delta_a reach the controller one
          sample (1e-4 s) late; u_n = 0 and delta_a = 0 at t0. The controller integrates its
          sigma anchor with the u_n it is given, so sigma stays consistent.
        * The reading of the threshold (Euclidean d_c with d* = sqrt(0.05), or squared d_c) is
          ``threshold_reading`` [UNSURE, P11]; the safe state reading A (x_c + 0.2 n_hat) or B
          (x + 0.2 n_hat) is ``safe_state_reading`` [UNSURE, P12].
        * Outside the box (and on a face) x_c is on the most violated face and n_hat is its
          inward normal, d_c = 0 [DEVIATION, spec §3.5].
        * delta_a uses strict d_c < d* [UNSURE, harmless]; hysteresis and damping on the
          critical joint are [DEVIATION options], off by default.
        * Ties between equal slacks: lower faces before upper, lower joint first.
        * With C_a = C_r (every §6.A experiment) the controller's C needs no switching; a
          mode-dependent C (6.13) is not supported by the controller and is not needed here.
    """

    def __init__(self, config: ConstrainedNominalConfig | None = None, *, num_positions: int, n_f: int | None = None,
                 name: str = "constrained_nominal"):
        super().__init__()
        if config is None:
            raise ConfigError(f"ConstrainedNominal({name}): a config is required; start from "
                              "planar_panda_constrained_config() (§6.A)")
        self.set_name(name)
        self.config = config
        self.law = law = ConstrainedNominalLaw(config, int(num_positions), f"ConstrainedNominal({name}).config")
        m, n = law.m, law.n
        self.m, self.n = m, n
        self._x = self.DeclareVectorInputPort("x", n)
        self._xr = self.DeclareVectorInputPort("x_ref", n)
        self._xdr = self.DeclareVectorInputPort("xdot_ref", n)
        self._nf = m if n_f is None else int(n_f)
        if self._nf not in (m, n):
            raise ConfigError(f"ConstrainedNominal({name}): n_f={n_f!r}; allowed: m={m} or n={n}")
        self._f = self.DeclareVectorInputPort("f_hat", self._nf)
        self._B = self.DeclareVectorInputPort("B_hat", m * m)
        # state layout: u_n (m), mode, d_c, x_s (n), x_c (n), i*, slack
        self.slices = {"u_n": slice(0, m), "mode": slice(m, m + 1), "d_c": slice(m + 1, m + 2),
                       "x_s": slice(m + 2, m + 2 + n), "x_c": slice(m + 2 + n, m + 2 + 2 * n),
                       "critical_index": slice(m + 2 + 2 * n, m + 3 + 2 * n),
                       "slack": slice(m + 3 + 2 * n, m + 4 + 2 * n)}
        size = m + 4 + 2 * n
        self._g = self.DeclareDiscreteState(BasicVector(np.zeros(size)))
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._g)}
        for nm in ("u_n", "mode", "d_c", "x_s", "x_c", "critical_index"):
            sl = self.slices[nm]
            self.DeclareVectorOutputPort(nm, sl.stop - sl.start, self._make_calc(sl), prerequisites_of_calc=ticket)
        self.DeclareStateOutputPort("signals", self._g)
        self._zeros_n = np.zeros(n)

    def _make_calc(self, sl):
        g = self._g

        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(g).get_value()[sl])

        return calc

    def _update(self, context, discrete_state):
        m, S = self.m, self.slices
        s = context.get_discrete_state(self._g).get_value()
        x = self._x.Eval(context)
        xr = self._xr.Eval(context)
        xdr = self._xdr.Eval(context) if self._xdr.HasValue(context) else self._zeros_n
        f = self._f.Eval(context)[self._nf - m:]
        B = self._B.Eval(context).reshape((m, m), order="F")
        check_finite(self.get_name(), context.get_time(), x=x, x_ref=xr, xdot_ref=xdr, f_hat=f, B_hat=B)
        un, mode, g, x_s = self.law(context.get_time(), x, xr, xdr, f, B, previous_mode=float(s[S["mode"]][0]))
        out = discrete_state.get_mutable_value(self._g)
        out[S["u_n"]] = un
        out[S["mode"]] = mode
        out[S["d_c"]] = g.d_c
        out[S["x_s"]] = x_s
        out[S["x_c"]] = np.concatenate([g.q_c, x[m:]])
        out[S["critical_index"]] = g.index
        out[S["slack"]] = g.slack


def connect_constrained_nominal(builder, nominal: ConstrainedNominal, controller, *, state_port, x_ref_port,
                                xdot_ref_port=None) -> None:
    """Connects a :class:`ConstrainedNominal` to a DnnIsmController built with
    ``nominal=ExternalNominalConfig()`` and ``sliding.reset_on_mode=True``: x, x_ref, xdot_ref
    to both, the controller's f_hat_now / B_hat_now to the block, its u_n and mode back.

    Raises:
        ConfigError: the controller has no ``u_n`` or no ``mode`` input (names the config
            field), or the two periods differ.
    """
    from dnnism_drake.control.dnn_ism import connect_external_nominal

    period = getattr(getattr(controller, "config", None), "period", None)
    if period is not None and abs(period - nominal.config.period) > 1e-12 * period:
        raise ConfigError(f"connect_constrained_nominal: ConstrainedNominalConfig.period={nominal.config.period!r} "
                          f"differs from the controller's DnnIsmConfig.period={period!r}; they must be equal")
    connect_external_nominal(builder, nominal, controller, state_port=state_port, x_ref_port=x_ref_port,
                             xdot_ref_port=xdot_ref_port, to_controller=[("mode", "mode")],
                             where="connect_constrained_nominal")
