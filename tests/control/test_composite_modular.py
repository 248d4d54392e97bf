"""The composite DnnIsmController and the modular Diagram of the same blocks agree to round-off.

Both are driven open-loop by the same smooth x(t), x*(t), x*'(t) for >= 1000 samples in the
three settings of issue 7: the Panda size (m = 7) with C2 != I, n = 3 with m = 1 (a callable
f1), and a random (n, m) = (6, 3) with every plug-in a port can carry (BLF error, mode resets,
filtered boundary-layer switching, phase 2 with the adaptive gain). The composite fuses the
two networks into one block-diagonal network; the modular Diagram runs one LeafSystem per law;
both call the same law objects, so only the summation order of the fused forward/VJP differs.
"""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, LogVectorOutput, Multiplexer, Sine

from dnnism_drake.control.dnn_ism import DnnIsmController
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, duffing_config, panda_sim_config
from dnnism_drake.control.estimator_math import AdaptationErrorConfig, NetworkConfig
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.modular import make_modular_dnn_ism
from dnnism_drake.control.nominal import DuffingNominal
from dnnism_drake.control.nominal_math import ExternalNominalConfig, FeedbackLinearizingNominalConfig
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.control.sources import piecewise_constant_source
from dnnism_drake.control.switching_math import SwitchingConfig
from dnnism_drake.plants.duffing import DuffingPlant

STEPS = 1000


def _signal(b, n, seed, scale):
    """A smooth n-vector c + A sin(w t + phi) and its derivative, from C++ primitives."""
    rng = np.random.default_rng(seed)
    amp, w, ph = scale * rng.uniform(0.2, 1.0, n), rng.uniform(1.0, 4.0, n), rng.uniform(0, 6.28, n)
    sine = b.AddSystem(Sine(amp, w, ph))
    off = b.AddSystem(ConstantVectorSource(scale * rng.normal(size=n)))
    add = b.AddSystem(Adder(2, n))
    b.Connect(sine.get_output_port(0), add.get_input_port(0))
    b.Connect(off.get_output_port(), add.get_input_port(1))
    return add.get_output_port(), sine.get_output_port(1)


def _run_both(cfg, *, known_f1=None, mode_times=None, scale=(0.3, 0.2)):
    n, m, Ts = cfg.num_states, cfg.num_inputs, cfg.period
    b = DiagramBuilder()
    comp = b.AddNamedSystem("composite", DnnIsmController(cfg, known_f1=known_f1, name="composite"))
    mod = make_modular_dnn_ism(cfg, known_f1=known_f1)
    modd = b.AddNamedSystem("modular", mod.diagram)
    x, _ = _signal(b, n, 1, scale[0])
    xr, xdr = _signal(b, n, 2, scale[1])
    for sysm in (comp, modd):
        b.Connect(x, sysm.GetInputPort("x"))
        b.Connect(xr, sysm.GetInputPort("x_ref"))
        b.Connect(xdr, sysm.GetInputPort("xdot_ref"))
    if mode_times is not None:
        src = b.AddSystem(piecewise_constant_source(mode_times, [[float(i % 2)] for i in range(len(mode_times))]))
        b.Connect(src.get_output_port(), comp.GetInputPort("mode"))
        b.Connect(src.get_output_port(), modd.GetInputPort("mode"))
    logs = {k: LogVectorOutput(s.GetOutputPort("u"), b, Ts) for k, s in (("comp", comp), ("mod", modd))}
    lphase = LogVectorOutput(comp.GetOutputPort("phase"), b, Ts)
    lreset = LogVectorOutput(comp.GetOutputPort("reset_count"), b, Ts)
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(STEPS * Ts)
    ctx = sim.get_context()
    uc, um = (logs[k].FindLog(ctx).data() for k in ("comp", "mod"))
    tp, ts = comp.get_weights(ctx)
    mctx = modd.GetMyContextFromRoot(ctx)
    wphi = mod.phi.GetOutputPort("theta").Eval(mod.phi.GetMyContextFromRoot(ctx))
    wpsi = mod.psi.GetOutputPort("theta").Eval(mod.psi.GetMyContextFromRoot(ctx))
    del mctx
    return dict(uc=uc, um=um, tp=tp, ts=ts, wphi=wphi, wpsi=wpsi, phase=lphase.FindLog(ctx).data()[0],
                resets=lreset.FindLog(ctx).data()[0], comp=comp)


def _assert_agree(r, m):
    uc, um = r["uc"], r["um"]
    assert uc.shape == um.shape and uc.shape[1] >= STEPS
    scale = np.max(np.abs(uc))
    assert scale > 0.1
    np.testing.assert_allclose(um, uc, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(r["wphi"], r["tp"], rtol=0, atol=1e-9 * max(1.0, np.max(np.abs(r["tp"]))))
    np.testing.assert_allclose(r["wpsi"], r["ts"], rtol=0, atol=1e-9 * max(1.0, np.max(np.abs(r["ts"]))))
    # the weights moved (the comparison covers the adaptation laws, not only the forward pass)
    cfg = r["comp"].config
    th0_phi = r["comp"].core.phi.theta0
    assert np.max(np.abs(r["tp"] - th0_phi)) > 1e-6


def test_panda_size_with_C2_not_identity():
    rng = np.random.default_rng(5)
    A = 0.15 * rng.normal(size=(7, 7))
    C2 = (np.eye(7) + 0.5 * (A + A.T)).tolist()
    cfg = panda_sim_config(sliding=SlidingConfig(C2=C2, C1=(3.0 * np.eye(7)).tolist()))
    # small excursions: open loop, sigma is not regulated, and a large one makes the learning
    # loop unstable, which amplifies round-off exponentially (it then says nothing of the laws)
    r = _run_both(cfg, scale=(0.02, 0.02))
    assert r["comp"].core.fused is not None
    _assert_agree(r, 7)


def test_n3_m1_callable_f1():
    f1 = lambda x: np.array([x[1], x[2]])                     # noqa: E731
    cfg = DnnIsmConfig(period=1e-3, num_states=3, num_inputs=1, sliding=SlidingConfig(C1=[[1.0, 2.0]], f1="callable"),
                       phi=NetworkConfig(hidden=[8, 8], learning_rate=20.0),
                       psi=NetworkConfig(hidden=[8, 8], learning_rate=10.0),
                       nominal=FeedbackLinearizingNominalConfig(Kp=[[1.0, 3.0]], Kd=[[3.0]]),
                       gain=GainConfig(rho1=0.3, rho2=0.05, gamma_hi=2.5),
                       supervisor=SupervisorConfig(t_arm=0.5, t_dwell=0.0, varsigma=1e3))
    r = _run_both(cfg, known_f1=f1)
    _assert_agree(r, 1)
    assert r["phase"][-1] == 2.0                               # phase 2 (gain law) reached and compared too


def test_random_n_2m_with_port_plugins():
    m = 3
    rng = np.random.default_rng(9)
    A = 0.3 * rng.normal(size=(m, m))
    C2 = (np.eye(m) + 0.5 * (A + A.T)).tolist()
    cfg = DnnIsmConfig(period=1e-3, num_states=2 * m, num_inputs=m,
                       sliding=SlidingConfig(C1=rng.uniform(0.5, 2.0, (m, m)).tolist(), C2=C2, reset_on_mode=True),
                       phi=NetworkConfig(hidden=[6, 5, 4], learning_rate=15.0),
                       psi=NetworkConfig(hidden=[7, 3, 4], learning_rate=8.0),
                       nominal=FeedbackLinearizingNominalConfig(kp=4.0, kd=3.0),
                       error=AdaptationErrorConfig(kind="blf", eps_sigma=30.0),
                       switching=SwitchingConfig(law="boundary_layer", eps_bl=0.05, filtered=True, mu=0.01),
                       gain=GainConfig(rho1=0.5, rho2=0.2, gamma_hi=3.0),
                       supervisor=SupervisorConfig(t_arm=0.6, t_dwell=0.0, varsigma=1e3))
    r = _run_both(cfg, mode_times=[0.0, 0.3, 0.45])
    _assert_agree(r, m)
    assert r["phase"][-1] == 2.0 and r["resets"][-1] == 2.0


def test_external_nominal_reads_the_current_model_without_a_loop():
    """nominal=External: a DuffingNominal block fed by f_hat_now / B_hat_now closes the loop
    through the u_n port (no algebraic loop) and reproduces the built-in (5.71) run."""
    def loop(external):
        b = DiagramBuilder()
        plant = b.AddNamedSystem("plant", DuffingPlant())
        cfg = duffing_config(supervisor=SupervisorConfig(varsigma=5e-2, t_arm=0.2, t_dwell=0.05))
        if external:
            nominal_cfg = cfg.nominal
            cfg = dataclasses.replace(cfg, nominal=ExternalNominalConfig())
        c = b.AddNamedSystem("c", DnnIsmController(cfg))
        ref = b.AddSystem(ConstantVectorSource(np.array([1.25, 0.0])))
        b.Connect(plant.GetOutputPort("x"), c.GetInputPort("x"))
        b.Connect(c.GetOutputPort("u"), plant.GetInputPort("u"))
        b.Connect(ref.get_output_port(), c.GetInputPort("x_ref"))
        h = b.AddSystem(Sine(np.array([0.1]), np.array([1.0]), np.array([0.0])))
        b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
        if external:
            nom = b.AddSystem(DuffingNominal(nominal_cfg))
            b.Connect(plant.GetOutputPort("x"), nom.GetInputPort("x"))
            b.Connect(ref.get_output_port(), nom.GetInputPort("x_ref"))
            b.Connect(c.GetOutputPort("f_hat_now"), nom.GetInputPort("f_hat"))
            b.Connect(c.GetOutputPort("B_hat_now"), nom.GetInputPort("B_hat"))
            b.Connect(nom.GetOutputPort("u_n"), c.GetInputPort("u_n"))
        log = LogVectorOutput(c.GetOutputPort("signals"), b, 1e-4)
        d = b.Build()
        sim = Simulator(d)
        sim.AdvanceTo(0.5)
        return log.FindLog(sim.get_context()).data(), c
    a, ca = loop(False)
    e, ce = loop(True)
    assert not ce.HasDirectFeedthrough(ce.GetInputPort("u_n").get_index(), ce.GetOutputPort("f_hat_now").get_index())
    L = ca.core.layout
    for name in ("u", "sigma", "u_n", "rho", "f_hat", "B_hat"):
        sl = getattr(L, name)
        np.testing.assert_allclose(e[sl], a[sl], rtol=1e-9, atol=1e-12, err_msg=name)
    assert np.max(np.abs(a[L.u])) > 0.5 and a[L.i_phase, -1] == 2.0
