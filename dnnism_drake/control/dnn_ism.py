"""The composite sampled DNN-ISM controller of Ch. 5 (Fig. 5.1) as one Drake LeafSystem.

API (stable)::

    from dnnism_drake.control.dnn_ism import DnnIsmController, add_dnn_ism_controller
    from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, duffing_config, panda_sim_config

    ctrl = builder.AddNamedSystem("controller", DnnIsmController(config, known_f1=None))
    # or, with the size checks against the plant's ports:
    ctrl = add_dnn_ism_controller(builder, config, state_port=plant.GetOutputPort("x"),
                                  input_port=plant.GetInputPort("u"), name="controller")

* ``config``: a :class:`~dnnism_drake.control.dnn_ism_math.DnnIsmConfig` (YAML-loadable; the
  defaults are the Duffing controller of §5.5.1, :func:`panda_sim_config` gives §5.5.2).
* Inputs: ``x`` (n), ``x_ref`` (n), ``xdot_ref`` (n; may be left unconnected = 0; only
  its last m entries x2*' = q̈* are used, by the nominal feed-forward); oracle mode only:
  ``f_true`` (m, or n if ``sliding.f1 == "network"``) and ``B_true`` (m^2, column-major),
  e.g. from :class:`~dnnism_drake.control.oracle.DuffingOracle` or the Panda's
  ``OracleDynamics`` (outputs ``f2``, ``B_vec``).
* Outputs (ALL from discrete state, no direct feedthrough): ``u`` (m), ``sigma`` (m), ``u_n``
  (m), ``u_r`` (m, the switching law's output), ``u_av`` (m, the filtered u_r), ``rho`` (1),
  ``rho_hat`` (2), ``phase`` (1: 1 or 2), ``t1`` (1, -1 before phase 2), ``w`` (m), ``f_hat``
  (m or n), ``B_hat`` (m^2, column-major), ``norm_ratio`` (1: max_b ||theta_b||/(Vbar_b +
  alpha_b)), ``projection_count`` (1, cumulative), ``svd_count`` (1, cumulative pinv SVD
  fallbacks), ``block_norms2`` (||theta_b||^2 per projection block, labels in
  ``controller.core.block_labels``), ``weight_norms`` (2: ||theta_Phi||, ||theta_Psi||) and
  ``signals`` (every signal above except ``weight_norms``, concatenated in the order of
  ``StateLayout.SIGNALS``; slices in ``controller.core.layout`` or :meth:`signal_slices`),
  for one logger.
* Weights: :meth:`get_weights` / :meth:`set_weights` (Mlp layout); the state may hold them
  in the fused layout of :class:`~dnnism_drake.control.fused_pair.FusedPair`.
* The value on an output at time t is the sample computed at the last t_k <= t (u_k is held
  on [t_k, t_k+1)); a log sink that publishes at t_k reads the value of t_{k-1}, because
  publish events run before the discrete update at the same time.

Everything numeric is in :class:`~dnnism_drake.control.dnn_ism_math.DnnIsmCore`; this class
copies the discrete state in, calls ``core.step`` and copies it out.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, DnnIsmCore
from dnnism_drake.errors import ConfigError



def own_context(system, context):
    """``system``'s own context, given its own context or the root (diagram) context of a
    Diagram that contains it (for the ``get_*`` accessors of the controller and observer blocks)."""
    try:
        system.ValidateContext(context)
        return context
    except RuntimeError:
        return system.GetMyContextFromRoot(context)


class DnnIsmController(LeafSystem):
    """Sampled DNN-ISM (schemes S1/S3, with S0 = oracle mode), eqs. (5.39)-(5.49), (5.60), (5.71)/(5.73).

    .. pydrake_system::

        name: DnnIsmController
        input_ports:
        - x
        - x_ref
        - xdot_ref
        - f_true (oracle mode)
        - B_true (oracle mode)
        - u_n (external nominal)
        - B_known (model known_B, port)
        - mode (sliding.reset_on_mode)
        output_ports:
        - u
        - sigma
        - u_n
        - u_r
        - u_av
        - rho
        - rho_hat
        - phase
        - t1
        - w
        - f_hat
        - B_hat
        - norm_ratio
        - projection_count
        - svd_count
        - block_norms2
        - weight_norms
        - signals
        - f_hat_now
        - B_hat_now

    State: three discrete groups (0: u; 1: the logged signals; 2: w-initialised flag,
    supervisor timers, t0 and the weights of both networks, flat column-major theta as in
    :class:`~dnnism_drake.networks.Mlp`). One periodic discrete update with period
    ``config.period`` and offset 0 runs the whole sample (per-step order in
    :mod:`~dnnism_drake.control.dnn_ism_math`): a single system, so nothing is delayed by a
    sample (spec-ch5 §5.3). No output has direct feedthrough.

    Plug-in points (config choices and ports, all YAML-loadable):

    * ``nominal: !ExternalNominalConfig {}``: u_n,k is read from the ``u_n`` input at t_k.
      ``f_hat_now`` / ``B_hat_now`` give Phi_hat(x(t)), B_hat(x(t)) with the current weights
      (direct feedthrough from ``x`` only, never from ``u_n``): at a sample time t_k they are
      exactly the f_hat_k, B_hat_k of that sample's update, so a nominal block (MPC, QP,
      human reference) evaluated at t_k sees the model the controller uses. (The ``f_hat`` /
      ``B_hat`` outputs are the values logged by the last update, i.e. of t_{k-1} at t_k.)
    * ``error``: linear sigma, or the BLF error of scheme C (6.53)-(6.55).
    * ``sliding.reset_on_mode`` (input ``mode``) and ``sliding.reset_on_reference_jump``:
      anchored sigma re-set to 0 (spec-ch6 §2.6/§3.5, spec-ch10 §2.7).
    * ``switching.sign`` and ``gain.law``: (5.60), (7.14a), leaky (9.22), constant.
    * ``model="known_B"``: B(x) (or M(q), ``known_B_form="M"``) from the ``B_known`` port or
      the ``known_B`` callable, only the drift learned; ``drift_output="torque"`` for the
      torque-level drift network of Ch. 9 (f2_hat = M^-1 Phi_hat, cotangent M^-T C2^T sigma).

    Args:
        config: the controller configuration (validated; ConfigError names the field). There
            is no default: use a preset (``duffing_config()``, ``panda_sim_config()``).
        known_f1: f1(x) for ``config.sliding.f1 == "callable"``.
        known_B: x -> B(x) (or M) for ``model="known_B"`` with ``known_B_source="callable"``.
        name: the system name (also used in SimulationError messages).

    Raises:
        ConfigError: bad configuration (dimensions, non-positive gains, learning rates or
            periods, C2 B_hat(t0) singular).
        SimulationError: during simulation, NaN/inf in x or in the state (name and time).

    Notes:
        * sigma = C x - w (identity I1), w initialised from the ACTUAL x at the first sample
          (P2), so sigma(t0) = 0 exactly and set-point jumps do not move sigma (P3). The
          printed "sigma = sigma0 + z" of §5.5 is a typo (P1).
        * u_r = 0 at sigma = 0 (P25).
        * t1: arming and dwell (P4, spec §2.10 [NOT REPORTED]); after t1 only about 60 % of
          the samples have ||sigma|| < varsigma (review-ch5 §1.2 item 8).
        * The weight update is R(theta + Ts proj(Gamma ⊙ Lambda^T g)) (review-ch5 §1.2 item 1)
          with one ball per V_j and per output head (spec §2.8 [UNSURE]).
        * Every [NOT REPORTED] default is documented on the config dataclasses.
    """

    def __init__(self, config: DnnIsmConfig | None = None, *, known_f1=None, known_B=None, name: str = "dnn_ism"):
        super().__init__()
        if config is None:
            raise ConfigError(f"DnnIsmController({name}): a config is required (the controller has no plant-neutral "
                              "gains); start from a preset: duffing_config() (§5.5.1), panda_sim_config() (§5.5.2), "
                              "or a DnnIsmConfig with every plant-specific field set")
        self.set_name(name)
        self.core = core = DnnIsmCore(config, known_f1=known_f1, known_B=known_B, name=name)
        self.config = config
        n, m, L = core.n, core.m, core.layout
        self._x = self.DeclareVectorInputPort("x", n)
        self._xr = self.DeclareVectorInputPort("x_ref", n)
        self._xdr = self.DeclareVectorInputPort("xdot_ref", n)
        self._f_true = self._B_true = self._un_in = self._B_in = self._mode = None
        if core.oracle:
            self._f_true = self.DeclareVectorInputPort("f_true", core.n_f)
            self._B_true = self.DeclareVectorInputPort("B_true", m * m)
        if core.external_nominal:
            self._un_in = self.DeclareVectorInputPort("u_n", m)
        if core.known_B_port:
            self._B_in = self.DeclareVectorInputPort("B_known", m * m)
        if core.mode_port:
            self._mode = self.DeclareVectorInputPort("mode", 1)
        s0 = core.initial_state()
        self._g_u = self.DeclareDiscreteState(BasicVector(s0[L.u]))
        self._g_sig = self.DeclareDiscreteState(BasicVector(s0[L.signals]))
        self._g_int = self.DeclareDiscreteState(BasicVector(s0[L.internal]))
        self._nsig = L.num_signals
        self._buf = core.buffer              # the core steps this array in place (no extra copies)
        self._zeros_n = np.zeros(n)
        self.DeclarePeriodicDiscreteUpdateEvent(core.Ts, 0.0, self._update)
        self.DeclareStateOutputPort("u", self._g_u)
        ticket = {self.discrete_state_ticket(self._g_sig)}
        for sig in L.SIGNALS[1:]:
            sl = getattr(L, sig)
            self.DeclareVectorOutputPort(sig, sl.stop - sl.start, self._make_calc(sl), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("weight_norms", 2, self._calc_weight_norms, prerequisites_of_calc=ticket)
        self.DeclareStateOutputPort("signals", self._g_sig)
        # the model at the CURRENT x and weights, for an external nominal (no dependence on u_n)
        now = {self.discrete_state_ticket(self._g_int), self._x.ticket()}
        for port in (self._f_true, self._B_true, self._B_in):
            if port is not None:
                now.add(port.ticket())
        # one evaluation per context for both outputs (a cache entry, not two forward passes)
        self._now = self.DeclareCacheEntry("model_now", ValueProducer(
            allocate=lambda: AbstractValue.Make(np.zeros(core.n_f + m * m)), calc=self._calc_model_now),
            prerequisites_of_calc=now)
        nf = core.n_f
        self.DeclareVectorOutputPort("f_hat_now", nf, lambda c, o: o.SetFromVector(self._now.Eval(c)[:nf]),
                                     prerequisites_of_calc={self._now.ticket()})
        self.DeclareVectorOutputPort("B_hat_now", m * m, lambda c, o: o.SetFromVector(self._now.Eval(c)[nf:]),
                                     prerequisites_of_calc={self._now.ticket()})

    def _calc_model_now(self, context, abstract_value):
        f, B = self._model_now(context)
        abstract_value.set_value(np.concatenate([f, B]))

    def _model_now(self, context):
        if self.core.oracle:
            B = np.asarray(self._B_true.Eval(context), dtype=float)
            return np.asarray(self._f_true.Eval(context), dtype=float), B.reshape(-1, order="F") if B.ndim == 2 else B
        L = self.core.layout
        th = context.get_discrete_state(self._g_int).get_value()[L.theta.start - self._nsig:]
        Bk = self._B_in.Eval(context) if self._B_in is not None else None
        f, B = self.core.estimates_from_theta(th, self._x.Eval(context), B_known=Bk)
        return f, B.reshape(-1, order="F")


    def _make_calc(self, sl):
        g = self._g_sig

        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(g).get_value()[sl])

        return calc

    def _calc_weight_norms(self, context, output):
        sig = context.get_discrete_state(self._g_sig).get_value()
        full = np.concatenate([sig, np.zeros(self.core.layout.size - self._nsig)])
        output.SetFromVector(self.core.weight_norms(full))

    def _update(self, context, discrete_state):
        buf, nsig = self._buf, self._nsig
        buf[:nsig] = context.get_discrete_state(self._g_sig).get_value()
        buf[nsig:] = context.get_discrete_state(self._g_int).get_value()
        x = self._x.Eval(context)
        xr = self._xr.Eval(context)
        xdr = self._xdr.Eval(context) if self._xdr.HasValue(context) else self._zeros_n
        t = context.get_time()
        core = self.core
        if core.oracle or core.external_nominal or core.known_B_port or core.mode_port:
            core.step(buf, x, xr, xdr, t,
                      self._f_true.Eval(context) if self._f_true is not None else None,
                      self._B_true.Eval(context) if self._B_true is not None else None,
                      u_n=self._un_in.Eval(context) if self._un_in is not None else None,
                      B_known=self._B_in.Eval(context) if self._B_in is not None else None,
                      mode=self._mode.Eval(context) if self._mode is not None else None)
        else:
            core.step(buf, x, xr, xdr, t)
        discrete_state.get_mutable_value(self._g_sig)[:] = buf[:nsig]
        discrete_state.get_mutable_value(self._g_int)[:] = buf[nsig:]
        discrete_state.get_mutable_value(self._g_u)[:] = buf[self.core.layout.u]

    # ---------------------------------------------------------------- helpers
    def get_state_vector(self, context) -> np.ndarray:
        """The controller's full flat state (core layout) from ``context`` (a copy)."""
        ctx = own_context(self, context)
        nsig = self._nsig
        s = np.empty(self.core.layout.size)
        s[:nsig] = ctx.get_discrete_state(self._g_sig).get_value()
        s[nsig:] = ctx.get_discrete_state(self._g_int).get_value()
        return s

    def set_state_vector(self, context, state) -> None:
        """Writes a full flat state (core layout) into ``context`` (own or root context)."""
        ctx = own_context(self, context)
        state = np.asarray(state, dtype=float)
        L = self.core.layout
        if state.shape != (L.size,):
            raise ConfigError(f"{self.get_name()}.set_state_vector: state has shape {state.shape}; "
                              f"expected ({L.size},)")
        ctx.get_mutable_discrete_state(self._g_u).SetFromVector(state[L.u])
        ctx.get_mutable_discrete_state(self._g_sig).SetFromVector(state[L.signals])
        ctx.get_mutable_discrete_state(self._g_int).SetFromVector(state[L.internal])

    def get_weights(self, context) -> tuple[np.ndarray, np.ndarray]:
        """(theta_Phi, theta_Psi) in ``context``, in the :class:`~dnnism_drake.networks.Mlp` layout."""
        return self.core.weights(self.get_state_vector(context))

    def set_weights(self, context, theta_phi=None, theta_psi=None) -> None:
        """Replaces the weights in ``context`` (Mlp layout) and refreshes the stored norms."""
        s = self.get_state_vector(context)
        tp, ts = self.core.weights(s)
        self.core.set_weights(s, tp if theta_phi is None else theta_phi, ts if theta_psi is None else theta_psi)
        self.set_state_vector(context, s)

    def signal_slices(self) -> dict[str, slice]:
        """Slices of the ``signals`` output (and of a log of it) by signal name."""
        L = self.core.layout
        return {name: getattr(L, name) for name in L.SIGNALS}


def add_signal_selector(builder, controller: DnnIsmController, names, *, name: str = "signal_selector"):
    """Adds a C++ MatrixGain that picks the named signals out of ``controller``'s ``signals``
    output (in the order given), so that a full-rate logger records only those columns.

    Returns the MatrixGain (its input is already connected); split a log of its output with
    :func:`split_selected_signals`.
    """
    from pydrake.systems.primitives import MatrixGain

    slices = controller.signal_slices()
    rows = [i for nm in names for i in range(slices[nm].start, slices[nm].stop)]
    D = np.zeros((len(rows), controller.core.layout.num_signals))
    D[np.arange(len(rows)), rows] = 1.0
    sel = builder.AddNamedSystem(name, MatrixGain(D))
    builder.Connect(controller.GetOutputPort("signals"), sel.get_input_port())
    return sel


def split_selected_signals(data, controller: DnnIsmController, names) -> dict[str, np.ndarray]:
    """Splits logged rows (time-major, (N, k_total)) of an :func:`add_signal_selector` output
    back into ``{name: (N, k) array}``, in the same ``names`` order."""
    slices = controller.signal_slices()
    out, col = {}, 0
    for nm in names:
        k = slices[nm].stop - slices[nm].start
        out[nm] = data[:, col:col + k]
        col += k
    return out


def connect_external_nominal(builder, nominal, controller: DnnIsmController, *, state_port=None, x_ref_port=None,
                             xdot_ref_port=None, to_controller=(), from_controller=(),
                             nominal_output: str = "u_n", where: str = "connect_external_nominal") -> None:
    """Closes the loop between a nominal block (an MPC, a QP, the constrained-state law) and a
    :class:`DnnIsmController` built with ``nominal=ExternalNominalConfig()``.

    Connects ``state_port``, ``x_ref_port``, ``xdot_ref_port`` (when given) to the block's ``x``,
    ``x_ref``, ``xdot_ref``; the controller's ``f_hat_now`` / ``B_hat_now`` to the block's
    ``f_hat`` / ``B_hat``; the block's ``nominal_output`` (``u_n``; ``u_qp`` for
    :class:`~dnnism_drake.control.cbf.ClfCbfQp`) to the controller's ``u_n``. ``to_controller`` lists
    further (block output, controller input) names (e.g. ``("mode", "mode")``) and
    ``from_controller`` (controller output, block input) names (e.g. ``("sigma", "sigma")``).
    No algebraic loop: ``f_hat_now``/``B_hat_now`` do not depend on ``u_n``.

    Raises:
        ConfigError: the controller has no ``u_n`` input (its config's nominal is not an
            ExternalNominalConfig) or lacks a named input.
    """
    names = {controller.get_input_port(i).get_name() for i in range(controller.num_input_ports())}
    if "u_n" not in names:
        raise ConfigError(f"{where}: the controller has no 'u_n' input; set DnnIsmConfig.nominal = "
                          "ExternalNominalConfig()")
    for _, dst in to_controller:
        if dst not in names:
            hint = " (set DnnIsmConfig.sliding.reset_on_mode = True)" if dst == "mode" else ""
            raise ConfigError(f"{where}: the controller has no {dst!r} input{hint}")
    for src, port in (("x", state_port), ("x_ref", x_ref_port), ("xdot_ref", xdot_ref_port)):
        if port is not None:
            builder.Connect(port, nominal.GetInputPort(src))
    builder.Connect(controller.GetOutputPort("f_hat_now"), nominal.GetInputPort("f_hat"))
    builder.Connect(controller.GetOutputPort("B_hat_now"), nominal.GetInputPort("B_hat"))
    builder.Connect(nominal.GetOutputPort(nominal_output), controller.GetInputPort("u_n"))
    for src, dst in to_controller:
        builder.Connect(nominal.GetOutputPort(src), controller.GetInputPort(dst))
    for src, dst in from_controller:
        builder.Connect(controller.GetOutputPort(src), nominal.GetInputPort(dst))


def add_dnn_ism_controller(builder, config: DnnIsmConfig, *, state_port=None, input_port=None,
                           known_f1=None, known_B=None, name: str = "dnn_ism") -> DnnIsmController:
    """Adds a :class:`DnnIsmController` and, if given, connects the plant's ports.

    Args:
        builder: the DiagramBuilder.
        config: the controller configuration.
        state_port: the plant's state output port (size must equal ``config.num_states``);
            connected to the controller's ``x``.
        input_port: the plant's input port (size must equal ``config.num_inputs``); the
            controller's ``u`` is connected to it.
        known_f1: f1(x) for ``sliding.f1 == "callable"``.
        known_B: x -> B(x) (or M) for ``model="known_B"`` with ``known_B_source="callable"``.
        name: the system name.
    Raises:
        ConfigError: a port size does not match (the message names the config field).
    """
    if state_port is not None and state_port.size() != config.num_states:
        raise ConfigError(f"DnnIsmConfig.num_states={config.num_states!r} does not match the plant's state port "
                          f"{state_port.get_name()!r} of size {state_port.size()}")
    if input_port is not None and input_port.size() != config.num_inputs:
        raise ConfigError(f"DnnIsmConfig.num_inputs={config.num_inputs!r} does not match the plant's input port "
                          f"{input_port.get_name()!r} of size {input_port.size()}")
    ctrl = builder.AddNamedSystem(name, DnnIsmController(config, known_f1=known_f1, known_B=known_B, name=name))
    if state_port is not None:
        builder.Connect(state_port, ctrl.GetInputPort("x"))
    if input_port is not None:
        builder.Connect(ctrl.GetOutputPort("u"), input_port)
    return ctrl
