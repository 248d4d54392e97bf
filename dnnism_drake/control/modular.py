"""The DNN-ISM controller of Fig. 5.1 as a Diagram of the separate blocks (the modular form).

:func:`make_modular_dnn_ism` wires :class:`DnnEstimator` (Phi_hat, Psi_hat),
:class:`IntegralSlidingVariable`, the nominal law, :class:`DiscontinuousGain`,
:class:`DiscontinuousControl`, the optional :class:`AverageControlFilter`,
:class:`PhaseSupervisor`, an Adder u = u_n + u_r and a ZeroOrderHold into one sub-Diagram
with the ports of :class:`~dnnism_drake.control.dnn_ism.DnnIsmController` (``x``, ``x_ref``,
``xdot_ref`` [, ``f_true``, ``B_true``] in; ``u``, ``sigma``, ``u_n``, ``u_r``, ``rho``,
``rho_hat``, ``phase``, ``t1``, ``f_hat``, ``B_hat`` out)::

    x ──► Phi_hat ─f_hat─► nominal ─u_n─► Adder ─► ZOH(Ts) ─► u
    │     Psi_hat ─B_hat─►   ▲              ▲
    │        ▲ u_n           │ x_ref        │ u_r (or u_av)
    └──► sigma = Cx - w ──► gain ──rho──► law (─► filter)
                │  ▲ f_hat, B_hat, u_n
                └──► supervisor ──phase──► Phi_hat, Psi_hat, gain

No extra delay: the stateful blocks update at t_k from the PRE-update context, and the
stateless blocks (nominal, law, Adder) are feedthrough, so the ZOH samples at t_k exactly the
u_k of the composite controller (the filter runs in ``lookahead`` mode for this reason).
The composite :class:`DnnIsmController` is the fast path; this diagram is the reference it is
tested against (same numbers to rounding) and a template for variants.
"""

from __future__ import annotations

import dataclasses

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, PassThrough, ZeroOrderHold

from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, initial_weights
from dnnism_drake.control.estimator import DnnEstimator
from dnnism_drake.control.gains import DiscontinuousGain, PhaseSupervisor
from dnnism_drake.control.nominal import DuffingNominal, FeedbackLinearizingNominal
from dnnism_drake.control.nominal_math import DuffingNominalConfig, FeedbackLinearizingNominalConfig
from dnnism_drake.control.sliding import IntegralSlidingVariable
from dnnism_drake.control.switching import AverageControlFilter, DiscontinuousControl
from dnnism_drake.errors import ConfigError


@dataclasses.dataclass
class ModularDnnIsm:
    """The sub-Diagram and its blocks (for inspection in tests)."""

    diagram: object
    phi: DnnEstimator | None
    psi: DnnEstimator | None
    sliding: IntegralSlidingVariable
    nominal: object
    gain: DiscontinuousGain
    law: DiscontinuousControl
    filter: AverageControlFilter | None
    supervisor: PhaseSupervisor


def make_modular_dnn_ism(config: DnnIsmConfig, *, known_f1=None, name: str = "dnn_ism_modular") -> ModularDnnIsm:
    """Builds the modular DNN-ISM Diagram for ``config`` (see the module docstring).

    Supports every plug-in of :class:`~dnnism_drake.control.dnn_ism.DnnIsmController` that is a
    port: the external nominal (input ``u_n``), the adaptation error, the resets (input
    ``mode``; the reference-jump reset reads ``x_ref``/``xdot_ref``), the switching sign, the
    gain laws, ``model="known_B"`` with ``known_B_source="port"`` and ``known_B_form="B"``
    (input ``B_known``) and the torque-level drift. Raises ConfigError for the callable known
    B and the M form (composite controller only).
    """
    config.validate()
    n, m, Ts = int(config.num_states), int(config.num_inputs), float(config.period)
    C1, C2 = config.sliding.matrices(n, m)
    general = config.sliding.f1 == "network"
    n_f = n if general else m
    if config.model == "known_B" and (config.known_B_source != "port" or config.known_B_form != "B"):
        raise ConfigError(f"make_modular_dnn_ism: model='known_B' needs known_B_source='port' and known_B_form='B' "
                          f"here (got {config.known_B_source!r}, {config.known_B_form!r}); the composite "
                          "DnnIsmController supports the others")
    b = DiagramBuilder()
    isv = b.AddNamedSystem("sliding", IntegralSlidingVariable(config.sliding, num_states=n, num_inputs=m,
                                                              period=Ts, known_f1=known_f1))
    nom = None
    if isinstance(config.nominal, DuffingNominalConfig):
        nom = b.AddNamedSystem("nominal", DuffingNominal(config.nominal, num_states=n, n_f=n_f))
    elif isinstance(config.nominal, FeedbackLinearizingNominalConfig):
        nom = b.AddNamedSystem("nominal", FeedbackLinearizingNominal(config.nominal, num_states=n, num_inputs=m,
                                                                     n_f=n_f))
    gain = b.AddNamedSystem("gain", DiscontinuousGain(config.gain, C2=C2, period=Ts))
    law = b.AddNamedSystem("law", DiscontinuousControl(config.switching, num_inputs=m))
    sup = b.AddNamedSystem("supervisor", PhaseSupervisor(config.supervisor, num_inputs=m, period=Ts))
    add = b.AddNamedSystem("sum", Adder(2, m))
    zoh = b.AddNamedSystem("zoh", ZeroOrderHold(Ts, m))
    b.ExportInput(isv.GetInputPort("x"), "x")
    # the nominal u_n: the built-in law, or an exported input
    if nom is not None:
        b.ConnectInput("x", nom.GetInputPort("x"))
        b.ExportInput(nom.GetInputPort("x_ref"), "x_ref")
        b.ExportInput(nom.GetInputPort("xdot_ref"), "xdot_ref")
        un_sinks = []
        un_src = nom.GetOutputPort("u_n")
    else:
        un_pass = b.AddNamedSystem("u_n_in", PassThrough(m))
        b.ExportInput(un_pass.get_input_port(), "u_n")
        un_src = un_pass.get_output_port()
        un_sinks = []
    if config.sliding.reset_on_mode:
        b.ExportInput(isv.GetInputPort("mode"), "mode")
    if config.sliding.reset_on_reference_jump > 0.0:
        if nom is not None:
            b.ConnectInput("x_ref", isv.GetInputPort("x_ref"))
            b.ConnectInput("xdot_ref", isv.GetInputPort("xdot_ref"))
        else:
            b.ExportInput(isv.GetInputPort("x_ref"), "x_ref")
            b.ExportInput(isv.GetInputPort("xdot_ref"), "xdot_ref")
    del un_sinks
    phi = psi = None
    if config.model == "oracle":
        b.ExportInput(isv.GetInputPort("f_hat"), "f_true")
        b.ExportInput(isv.GetInputPort("B_hat"), "B_true")
        if nom is not None:
            b.ConnectInput("f_true", nom.GetInputPort("f_hat"))
            b.ConnectInput("B_true", nom.GetInputPort("B_hat"))
        f_src = B_src = None
        B_sink_input = "B_true"
    else:
        th_phi, th_psi = initial_weights(config)
        common = dict(num_states=n, num_inputs=m, period=Ts, sliding=config.sliding, adapt=config.adapt_weights,
                      error=config.error)
        torque = config.drift_output == "torque"
        phi = b.AddNamedSystem("phi", DnnEstimator(config.phi, kind="drift", theta0=th_phi, name="phi",
                                                   premultiplied=torque, **common))
        ests = [phi]
        if config.model == "dnn":
            psi = b.AddNamedSystem("psi", DnnEstimator(config.psi, kind="effectiveness", theta0=th_psi, name="psi",
                                                       **common))
            ests.append(psi)
            b.Connect(un_src, psi.GetInputPort("u_n"))
            B_src = psi.GetOutputPort("y")
            B_sink_input = None
        else:
            B_pass = b.AddNamedSystem("B_known_in", PassThrough(m * m))
            b.ExportInput(B_pass.get_input_port(), "B_known")
            B_src = B_pass.get_output_port()
            B_sink_input = None
            if torque:
                b.Connect(B_src, phi.GetInputPort("premultiplier"))
        for est in ests:
            b.ConnectInput("x", est.GetInputPort("x"))
            b.Connect(isv.GetOutputPort("sigma"), est.GetInputPort("sigma"))
            b.Connect(sup.GetOutputPort("phase"), est.GetInputPort("phase"))
        f_src = phi.GetOutputPort("y")
        b.Connect(f_src, isv.GetInputPort("f_hat"))
        b.Connect(B_src, isv.GetInputPort("B_hat"))
        if nom is not None:
            b.Connect(f_src, nom.GetInputPort("f_hat"))
            b.Connect(B_src, nom.GetInputPort("B_hat"))
    if gain.law.needs_B:
        if B_src is not None:
            b.Connect(B_src, gain.GetInputPort("B"))
        else:
            b.ConnectInput(B_sink_input, gain.GetInputPort("B"))
    b.Connect(un_src, isv.GetInputPort("u_n"))
    b.Connect(un_src, gain.GetInputPort("u_n"))
    b.Connect(un_src, add.get_input_port(0))
    for dst in (gain.GetInputPort("sigma"), law.GetInputPort("sigma"), sup.GetInputPort("sigma")):
        b.Connect(isv.GetOutputPort("sigma"), dst)
    b.Connect(sup.GetOutputPort("phase"), gain.GetInputPort("phase"))
    b.Connect(gain.GetOutputPort("rho"), law.GetInputPort("rho"))
    filt = None
    if config.switching.filtered:
        filt = b.AddNamedSystem("filter", AverageControlFilter(config.switching.mu, period=Ts, num_inputs=m,
                                                               lookahead=True))
        b.Connect(law.GetOutputPort("u_r"), filt.GetInputPort("u_r"))
        b.Connect(filt.GetOutputPort("u_av"), add.get_input_port(1))
    else:
        b.Connect(law.GetOutputPort("u_r"), add.get_input_port(1))
    b.Connect(add.get_output_port(), zoh.get_input_port())
    b.ExportOutput(zoh.get_output_port(), "u")
    b.ExportOutput(isv.GetOutputPort("sigma"), "sigma")
    b.ExportOutput(isv.GetOutputPort("w"), "w")
    b.ExportOutput(un_src, "u_n")
    b.ExportOutput(law.GetOutputPort("u_r"), "u_r")
    b.ExportOutput(gain.GetOutputPort("rho"), "rho")
    b.ExportOutput(gain.GetOutputPort("rho_hat"), "rho_hat")
    b.ExportOutput(sup.GetOutputPort("phase"), "phase")
    b.ExportOutput(sup.GetOutputPort("t1"), "t1")
    if phi is not None:
        b.ExportOutput(f_src, "f_hat")
        b.ExportOutput(B_src, "B_hat")
    diagram = b.Build()
    diagram.set_name(name)
    return ModularDnnIsm(diagram, phi, psi, isv, nom, gain, law, filt, sup)
