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
from pydrake.systems.primitives import Adder, ZeroOrderHold

from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, initial_weights
from dnnism_drake.control.estimator import DnnEstimator
from dnnism_drake.control.gains import DiscontinuousGain, PhaseSupervisor
from dnnism_drake.control.nominal import DuffingNominal, FeedbackLinearizingNominal
from dnnism_drake.control.nominal_math import DuffingNominalConfig
from dnnism_drake.control.sliding import IntegralSlidingVariable
from dnnism_drake.control.switching import AverageControlFilter, DiscontinuousControl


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
    """Builds the modular DNN-ISM Diagram for ``config`` (see the module docstring)."""
    config.validate()
    n, m, Ts = int(config.num_states), int(config.num_inputs), float(config.period)
    C1, C2 = config.sliding.matrices(n, m)
    general = config.sliding.f1 == "network"
    n_f = n if general else m
    b = DiagramBuilder()
    isv = b.AddNamedSystem("sliding", IntegralSlidingVariable(config.sliding, num_states=n, num_inputs=m,
                                                              period=Ts, known_f1=known_f1))
    if isinstance(config.nominal, DuffingNominalConfig):
        nom = b.AddNamedSystem("nominal", DuffingNominal(config.nominal, num_states=n, n_f=n_f))
    else:
        nom = b.AddNamedSystem("nominal", FeedbackLinearizingNominal(config.nominal, num_states=n, num_inputs=m,
                                                                     n_f=n_f))
    gain = b.AddNamedSystem("gain", DiscontinuousGain(config.gain, C2=C2, period=Ts))
    law = b.AddNamedSystem("law", DiscontinuousControl(config.switching, num_inputs=m))
    sup = b.AddNamedSystem("supervisor", PhaseSupervisor(config.supervisor, num_inputs=m, period=Ts))
    add = b.AddNamedSystem("sum", Adder(2, m))
    zoh = b.AddNamedSystem("zoh", ZeroOrderHold(Ts, m))
    b.ExportInput(isv.GetInputPort("x"), "x")
    b.ConnectInput("x", nom.GetInputPort("x"))
    b.ExportInput(nom.GetInputPort("x_ref"), "x_ref")
    b.ExportInput(nom.GetInputPort("xdot_ref"), "xdot_ref")
    if config.model == "oracle":
        phi = psi = None
        b.ExportInput(isv.GetInputPort("f_hat"), "f_true")
        b.ConnectInput("f_true", nom.GetInputPort("f_hat"))
        b.ExportInput(isv.GetInputPort("B_hat"), "B_true")
        b.ConnectInput("B_true", nom.GetInputPort("B_hat"))
        f_out, B_out = "f_true", "B_true"
    else:
        th_phi, th_psi = initial_weights(config)
        common = dict(num_states=n, num_inputs=m, period=Ts, sliding=config.sliding, adapt=config.adapt_weights)
        phi = b.AddNamedSystem("phi", DnnEstimator(config.phi, kind="drift", theta0=th_phi, name="phi", **common))
        psi = b.AddNamedSystem("psi", DnnEstimator(config.psi, kind="effectiveness", theta0=th_psi, name="psi",
                                                   **common))
        for est in (phi, psi):
            b.ConnectInput("x", est.GetInputPort("x"))
            b.Connect(isv.GetOutputPort("sigma"), est.GetInputPort("sigma"))
            b.Connect(sup.GetOutputPort("phase"), est.GetInputPort("phase"))
        b.Connect(nom.GetOutputPort("u_n"), psi.GetInputPort("u_n"))
        b.Connect(phi.GetOutputPort("y"), isv.GetInputPort("f_hat"))
        b.Connect(phi.GetOutputPort("y"), nom.GetInputPort("f_hat"))
        b.Connect(psi.GetOutputPort("y"), isv.GetInputPort("B_hat"))
        b.Connect(psi.GetOutputPort("y"), nom.GetInputPort("B_hat"))
        f_out, B_out = None, None
    b.Connect(nom.GetOutputPort("u_n"), isv.GetInputPort("u_n"))
    b.Connect(nom.GetOutputPort("u_n"), gain.GetInputPort("u_n"))
    b.Connect(nom.GetOutputPort("u_n"), add.get_input_port(0))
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
    b.ExportOutput(nom.GetOutputPort("u_n"), "u_n")
    b.ExportOutput(law.GetOutputPort("u_r"), "u_r")
    b.ExportOutput(gain.GetOutputPort("rho"), "rho")
    b.ExportOutput(gain.GetOutputPort("rho_hat"), "rho_hat")
    b.ExportOutput(sup.GetOutputPort("phase"), "phase")
    b.ExportOutput(sup.GetOutputPort("t1"), "t1")
    if phi is not None:
        b.ExportOutput(phi.GetOutputPort("y"), "f_hat")
        b.ExportOutput(psi.GetOutputPort("y"), "B_hat")
    del f_out, B_out
    diagram = b.Build()
    diagram.set_name(name)
    return ModularDnnIsm(diagram, phi, psi, isv, nom, gain, law, filt, sup)
