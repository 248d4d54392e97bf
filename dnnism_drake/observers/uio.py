"""The ISM unknown-input observers of Ch. 7 (S7a model-based, S7b DNN-ISM) as one Drake LeafSystem.

API::

    from dnnism_drake.observers import UnknownInputObserver, duffing_uio_config, duffing_model

    uio = builder.AddNamedSystem("uio", UnknownInputObserver(duffing_uio_config("dnn"),
                                                            duffing_model(known_f2=False)))
    connect_uio(builder, uio, state_port=plant.GetOutputPort("x"), control_port=ctrl.GetOutputPort("u"))

Everything numeric is in :class:`~dnnism_drake.observers.uio_math.UioCore`; this class copies
the discrete state in, calls ``core.step`` and copies it out.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.control.dnn_ism import own_context
from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.uio_math import UioConfig, UioCore


class UnknownInputObserver(LeafSystem):
    """Sampled ISM unknown-input observer, Sec. 7.2 (``model="known"``, (7.2)-(7.7)) and the
    DNN-ISM UIO of Sec. 7.3 (``model="dnn"``, (7.8)-(7.15)).

    .. pydrake_system::

        name: UnknownInputObserver
        input_ports:
        - x
        - u
        output_ports:
        - x_hat
        - z
        - v_eq_hat
        - phase
        - t1
        - rho
        - sigma
        - sigma0
        - v
        - v_n
        - v_r
        - fault_hat
        - phi_hat
        - projection_count
        - norm_ratio
        - signals

    Inputs: ``x`` (n), the measured plant state; ``u`` (m), the applied NOMINAL control
    (without the fault: the observer uses u, not u + Delta u), read at t_k as the input of
    [t_k, t_k+1). Outputs (ALL from discrete state, no direct feedthrough), the values of the
    last sample t_k (see :class:`~dnnism_drake.observers.uio_math.UioLayout`): ``x_hat`` (n),
    ``sigma``, ``sigma0``, ``z``, ``v``, ``v_n``, ``v_r``, ``v_eq_hat``, ``fault_hat`` (m each;
    ``fault_hat`` = B(x)^-1 B(x_hat) v_eq_hat is the fault estimate), ``phi_hat`` (the drift
    estimate at x: Phi_hat(x), m or n entries; f2(x) in the model-based mode), ``rho``,
    ``phase``, ``t1``, ``projection_count`` (1 each) and ``signals`` (all of them concatenated,
    slices in :meth:`signal_slices`, for one logger); ``norm_ratio`` (1: max_b ||theta_b||/(V_bar_b
    + alpha_b) of the current weights, computed from the state when evaluated; 0 without a network).

    State: two discrete groups (0: the signals of the last sample; 1: x_hat, z, int e,
    v_eq_hat, rho, phase/trigger timers and the DNN weights theta at the next sample), one
    periodic discrete update with period ``config.period`` and offset 0. A sink publishing at
    t_k reads the sample of t_{k-1} (publish before update): log with
    :func:`dnnism_drake.loops.log_sampled_output`, which re-times it.

    Args:
        config: the :class:`~dnnism_drake.observers.uio_math.UioConfig` (validated; e.g.
            :func:`~dnnism_drake.observers.uio_math.duffing_uio_config`).
        plant_model: the plant model (f1, f2, B; a
            :class:`~dnnism_drake.observers.uio_math.PlantModel`).
        name: the system name (also in SimulationError messages).

    Raises:
        ConfigError: bad configuration or sizes that do not match (names the field).
        SimulationError: NaN/inf in the observer state during simulation (name and time).

    Notes:
        * (7.8) is lost in the OCR [UNSURE, P7-1]: ``observer_drift`` selects reading A
          (default, d = Phi_hat(x)), B (Phi_hat(x_hat)) or D (0); sigma, the weights and
          v_eq_hat are the same for all three (up to round-off, T7-6); only x_hat differs.
        * v_r = +rho sigma/||sigma|| (P7-6: the observer's sign), v_r = 0 at sigma = 0.
        * x_hat(t0) = x(t0) and z(t0) = sigma0(t0), so sigma(t0) = 0 (P7-4).
        * The filter (7.7) is discretised exactly (ZOH), like (2.75)/(5.68).
        * Gain adaptation (Thm 7.3) is off by default (Sec. 7.4 reports a constant rho; P7-3);
          its trigger (t_min, window, varsigma) is not in the dissertation (spec §2.5).
        * The DNN activation (tanh), init (N(0, 0.3^2) in the Sec. 7.4 preset), V_bar = 50 and
          alpha = 1 are [UNSURE] (spec §3.1); see the config docstrings.
    """

    def __init__(self, config: UioConfig, plant_model, *, name: str = "uio"):
        super().__init__()
        self.set_name(name)
        self.core = core = UioCore(config, plant_model, name=name)
        self.config = config
        n, m, L = core.n, core.m, core.layout
        self._x = self.DeclareVectorInputPort("x", n)
        self._u = self.DeclareVectorInputPort("u", m)
        s0 = core.initial_state()
        self._nsig = L.num_signals
        self._g_sig = self.DeclareDiscreteState(BasicVector(s0[L.signals]))
        self._g_int = self.DeclareDiscreteState(BasicVector(s0[L.internal]))
        self._buf = core.buffer
        self.DeclarePeriodicDiscreteUpdateEvent(core.Ts, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._g_sig)}
        for sig in L.SIGNALS:
            sl = getattr(L, sig)
            self.DeclareVectorOutputPort(sig, sl.stop - sl.start, self._make_calc(sl), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("norm_ratio", 1, self._calc_norm_ratio,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._g_int)})
        self.DeclareStateOutputPort("signals", self._g_sig)

    def _make_calc(self, sl):
        g = self._g_sig

        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(g).get_value()[sl])

        return calc

    def _calc_norm_ratio(self, context, output):
        th = context.get_discrete_state(self._g_int).get_value()[self.core.layout.theta.start - self._nsig:]
        output.SetAtIndex(0, 0.0 if self.core.network is None else self.core.network.norm_ratio(th))

    def _update(self, context, discrete_state):
        buf, nsig = self._buf, self._nsig
        buf[:nsig] = context.get_discrete_state(self._g_sig).get_value()
        buf[nsig:] = context.get_discrete_state(self._g_int).get_value()
        self.core.step(buf, self._x.Eval(context), self._u.Eval(context), context.get_time())
        discrete_state.get_mutable_value(self._g_sig)[:] = buf[:nsig]
        discrete_state.get_mutable_value(self._g_int)[:] = buf[nsig:]

    # ---------------------------------------------------------------- helpers
    def get_state_vector(self, context) -> np.ndarray:
        """The observer's full flat state (core layout) from its own or the root context (a copy)."""
        ctx = own_context(self, context)
        return np.concatenate([ctx.get_discrete_state(self._g_sig).get_value(),
                               ctx.get_discrete_state(self._g_int).get_value()])

    def get_weights(self, context) -> np.ndarray:
        """The DNN weights theta (Mlp layout) in ``context``; empty in the model-based mode."""
        return self.core.weights(self.get_state_vector(context))

    def signal_slices(self) -> dict[str, slice]:
        """Slices of the ``signals`` output (and of a log of it) by signal name."""
        L = self.core.layout
        return {name: getattr(L, name) for name in L.SIGNALS}


def connect_uio(builder, uio: UnknownInputObserver, *, state_port, control_port) -> None:
    """Connects the plant's (measured) state output to ``uio.x`` and the nominal control (the
    controller's output, BEFORE the fault injector) to ``uio.u``, checking the sizes.

    Raises:
        ConfigError: a port size differs from n or m of the observer (names the port).
    """
    n, m = uio.core.n, uio.core.m
    for port, size, what in ((state_port, n, "x (n = num_states)"), (control_port, m, "u (m = num_inputs)")):
        if port.size() != size:
            raise ConfigError(f"connect_uio: port {port.get_name()!r} has size {port.size()}; the observer's "
                              f"input {what} has size {size}")
    builder.Connect(state_port, uio.GetInputPort("x"))
    builder.Connect(control_port, uio.GetInputPort("u"))
