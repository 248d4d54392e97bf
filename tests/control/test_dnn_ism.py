"""The composite sampled DNN-ISM controller (DnnIsmCore + DnnIsmController).

Short runs only: Duffing (n = 2, m = 1) for at most a few simulated seconds, Panda-sized
configurations for a few steps. The full Fig. 5.3 run is in tests/diagrams.
"""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, Sine

from dnnism_drake.control.dnn_ism import DnnIsmController, add_dnn_ism_controller
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig, DnnIsmCore, duffing_config, panda_sim_config
from dnnism_drake.control.estimator_math import NetworkConfig
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.modular import make_modular_dnn_ism
from dnnism_drake.control.estimator_math import AdaptationErrorConfig
from dnnism_drake.control.nominal_math import ExternalNominalConfig, FeedbackLinearizingNominalConfig
from dnnism_drake.control.oracle import DuffingOracle
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.control.sources import piecewise_constant_source
from dnnism_drake.control.switching_math import SwitchingConfig
from dnnism_drake.errors import ConfigError, SimulationError
from dnnism_drake.experiments import load_config
from dnnism_drake.experiments.config import dump_config
from dnnism_drake.plants.duffing import DuffingConfig, DuffingPlant, duffing_rhs

TS = 1e-4
FAST_SUP = SupervisorConfig(varsigma=5e-2, t_arm=0.2, t_dwell=0.05)   # phase 2 within a short run


def duffing_core_loop(core, T, x0=(0.0, 0.0), x_ref=lambda t: np.array([1.25, 0.0]), h=lambda t: 0.1 * math.sin(t)):
    """Numpy closed loop: RK4 plant with ZOH input, the core at every sample; returns logs."""
    s = core.initial_state()
    L = core.layout
    x = np.array(x0, float)
    N = int(round(T / core.Ts))
    log = {"x": np.empty((N, 2)), "sig": np.empty((N, L.num_signals)), "theta": []}
    for k in range(N):
        t = k * core.Ts
        core.step(s, x, x_ref(t), np.zeros(2), t)
        log["x"][k] = x
        log["sig"][k] = s[L.signals]
        if k % 50 == 0:
            log["theta"].append((t, s[L.theta].copy(), s[L.i_phase]))
        u, dt = s[L.u][0], core.Ts
        f = lambda y, tt: duffing_rhs(y, u, h(tt))   # noqa: E731
        k1 = f(x, t)
        k2 = f(x + dt / 2 * k1, t + dt / 2)
        k3 = f(x + dt / 2 * k2, t + dt / 2)
        k4 = f(x + dt * k3, t + dt)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    log["state"] = s
    return log


def duffing_diagram(controller_factory, *, x0=(0.0, 0.0), ref=None, oracle=False, log_x=False):
    b = DiagramBuilder()
    plant = b.AddNamedSystem("plant", DuffingPlant(DuffingConfig(x0=list(x0))))
    h = b.AddSystem(Sine(np.array([0.1]), np.array([1.0]), np.array([0.0])))
    ref = ref if ref is not None else ConstantVectorSource(np.array([1.25, 0.0]))
    r = b.AddSystem(ref)
    c = b.AddNamedSystem("controller", controller_factory())
    b.Connect(plant.GetOutputPort("x"), c.GetInputPort("x"))
    b.Connect(c.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
    b.Connect(r.get_output_port(), c.GetInputPort("x_ref"))
    if oracle:
        o = b.AddSystem(DuffingOracle())
        b.Connect(plant.GetOutputPort("x"), o.GetInputPort("x"))
        b.Connect(o.GetOutputPort("f2"), c.GetInputPort("f_true"))
        b.Connect(o.GetOutputPort("B_vec"), c.GetInputPort("B_true"))
    logs = {}
    for name in ("u", "sigma", "u_n", "u_r", "rho", "rho_hat", "phase", "f_hat", "B_hat"):
        logs[name] = LogVectorOutput(c.GetOutputPort(name), b, TS)
    logs["x"] = LogVectorOutput(plant.GetOutputPort("x"), b, TS)
    diagram = b.Build()
    return diagram, c, logs


def simulate(diagram, T, context=None):
    sim = Simulator(diagram, context) if context is not None else Simulator(diagram)
    integ = ResetIntegratorFromFlags(sim, "runge_kutta2", TS)
    integ.set_fixed_step_mode(True)
    sim.Initialize()
    sim.AdvanceTo(T)
    return sim


def get_logs(sim, logs):
    ctx = sim.get_context()
    return {k: v.FindLog(ctx).data().copy() for k, v in logs.items()}


# ---------------------------------------------------------------------- configuration
def test_config_yaml_round_trip():
    for cfg in (duffing_config(), panda_sim_config()):
        text = dump_config(cfg)
        back = load_config(DnnIsmConfig, data=text)
        assert dump_config(back) == text
    cfg = load_config(DnnIsmConfig, data="nominal: !FeedbackLinearizingNominalConfig {kp: 2.0}\n"
                                         "gain: {rho1: 0.7, rho2: 1.5}\n", defaults=panda_sim_config())
    assert isinstance(cfg.nominal, FeedbackLinearizingNominalConfig) and cfg.nominal.kp == 2.0
    assert cfg.gain.rho1 == 0.7 and cfg.gain.gamma_hi == 5.0 and cfg.num_states == 14
    # plant-neutral: the bare config holds no Duffing (or Panda) numbers and says what is missing
    bare = DnnIsmConfig()
    assert bare.num_states == 0 and bare.phi.learning_rate == 0.0 and math.isnan(bare.gain.rho1)
    with pytest.raises(ConfigError, match="duffing_config"):
        bare.validate()
    with pytest.raises(ConfigError, match="panda_sim_config"):
        DnnIsmController()
    text = dump_config(DnnIsmConfig(model="known_B", nominal=ExternalNominalConfig(),
                                    error=AdaptationErrorConfig(kind="blf", eps_sigma=0.1),
                                    gain=GainConfig(law="leaky", rho1=0.0, rho2=0.0, mu=0.85, eps_sigma=0.3, rho1_bar=50.0)))
    back = load_config(DnnIsmConfig, data=text + "num_states: 4\nnum_inputs: 2\nphi: {learning_rate: 1.0}\n")
    assert isinstance(back.nominal, ExternalNominalConfig) and back.error.kind == "blf" and back.gain.law == "leaky"


@pytest.mark.parametrize("overrides, field", [
    (dict(period=0.0), "period"),
    (dict(period=-1e-4), "period"),
    (dict(num_states=3), "n - m = m"),
    (dict(num_inputs=2), "num_inputs"),
    (dict(phi=NetworkConfig(learning_rate=0.0)), "phi.learning_rate is not set"),
    (dict(psi=NetworkConfig(learning_rate=-5.0)), "psi: learning_rate"),
    (dict(gain=GainConfig(rho1=0.0, rho2=0.01, gamma_hi=1.0)), "rho1"),
    (dict(gain=GainConfig(rho1=0.1, rho2=-0.01, gamma_hi=1.0)), "rho2"),
    (dict(gain=GainConfig()), "gain.rho1 is not set"),
    (dict(gain=GainConfig(rho1=0.1, rho2=0.01)), "gamma_hi is not set"),
    (dict(num_states=0), "preset"),
    (dict(nominal=FeedbackLinearizingNominalConfig()), "kd is not set"),
    (dict(nominal=FeedbackLinearizingNominalConfig(kd=1.0)), "kp is not set"),
    (dict(num_states=1, num_inputs=1), "f1='none'"),
    (dict(switching=SwitchingConfig(sign=0.5)), "sign"),
    (dict(gain=GainConfig(rho1=0.0, rho2=0.0, law="leaky", mu=0.85, eps_sigma=0.3)), "rho1_bar"),
    (dict(sliding=SlidingConfig(form="observer")), "observer"),
    (dict(drift_output="torque"), "known_B"),
    (dict(supervisor=SupervisorConfig(varsigma=0.0)), "varsigma"),
    (dict(switching=SwitchingConfig(mu=0.0)), "mu"),
    (dict(sliding=SlidingConfig(C2=[[0.0]])), "C2"),
    (dict(num_states=14, num_inputs=7), "DuffingNominalConfig"),
    (dict(vjp="kron"), "vjp"),
    (dict(model="exact"), "model"),
    (dict(psi_output_bias=0.0, psi=NetworkConfig(init_std=0.0, learning_rate=5.0)), "positive definite"),
    # C2 B_hat(t0) = -I: nonsingular, but not positive definite (Ass. 5.4)
    (dict(psi_output_bias=-1.0, psi=NetworkConfig(init_std=0.0, learning_rate=5.0)), "positive definite"),
])
def test_bad_config_is_rejected_naming_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        DnnIsmController(dataclasses.replace(duffing_config(), **overrides))


def test_ports_must_match_the_plant():
    b = DiagramBuilder()
    plant = b.AddSystem(DuffingPlant())
    with pytest.raises(ConfigError, match="num_states"):
        add_dnn_ism_controller(b, panda_sim_config(), state_port=plant.GetOutputPort("x"))
    with pytest.raises(ConfigError, match="num_inputs"):
        add_dnn_ism_controller(b, DnnIsmConfig(num_states=4, num_inputs=2, nominal=FeedbackLinearizingNominalConfig()),
                               input_port=plant.GetInputPort("u"))


def test_no_direct_feedthrough_at_all():
    """Every output comes from state, except f_hat_now / B_hat_now (the model at the current x,
    by design: feedthrough from x (and the oracle / known-model inputs), never from u_n)."""
    now = ("f_hat_now", "B_hat_now")
    for cfg in (duffing_config(), dataclasses.replace(duffing_config(), model="oracle"), panda_sim_config()):
        c = DnnIsmController(cfg)
        assert c.num_output_ports() == len(c.core.layout.SIGNALS) + 4   # + weight_norms, signals, *_now
        for j in range(c.num_output_ports()):
            name = c.get_output_port(j).get_name()
            for i in range(c.num_input_ports()):
                inp = c.get_input_port(i).get_name()
                expect = name in now and inp in ("x", "f_true", "B_true")
                assert c.HasDirectFeedthrough(i, j) == expect, (name, inp)


# ---------------------------------------------------------------------- structure
@pytest.mark.parametrize("x0", [(0.0, 0.0), (0.5, -0.3)])
def test_sigma_is_zero_at_t0_from_the_actual_state(x0):
    diagram, c, logs = duffing_diagram(lambda: DnnIsmController(duffing_config()), x0=x0)
    sim = simulate(diagram, 5 * TS)
    lg = get_logs(sim, logs)
    # a sink publishing at t_k reads the sample of t_{k-1}: column 1 is the sample of t0
    assert lg["sigma"][0, 1] == 0.0
    np.testing.assert_array_equal(lg["x"][:, 0], x0)


def test_core_equals_leafsystem():
    cfg = dataclasses.replace(duffing_config(), supervisor=FAST_SUP)
    diagram, c, _ = duffing_diagram(lambda: DnnIsmController(cfg))
    sim = Simulator(diagram)
    ResetIntegratorFromFlags(sim, "runge_kutta2", TS).set_fixed_step_mode(True)
    sim.Initialize()
    xs, sigs = [], []
    plant = diagram.GetSubsystemByName("plant")
    for k in range(4000):
        # AdvanceTo(t_k) returns at t_k BEFORE the update of t_k (it runs when the next step
        # starts): x(t_k) and the controller state after the update of t_{k-1}
        sim.AdvanceTo(k * TS)
        ctx = sim.get_context()
        xs.append(plant.GetOutputPort("x").Eval(plant.GetMyContextFromRoot(ctx)).copy())
        sigs.append(c.get_state_vector(ctx)[c.core.layout.signals].copy())
    core = DnnIsmCore(cfg)
    s = core.initial_state()
    for k in range(len(xs) - 1):
        core.step(s, xs[k], np.array([1.25, 0.0]), np.zeros(2), k * TS)
        np.testing.assert_array_equal(s[core.layout.signals], sigs[k + 1])
    assert s[core.layout.i_phase] == 2.0


@pytest.mark.parametrize("variant", ["unit", "filtered_sign", "general", "unfused"])
def test_composite_equals_modular_diagram(variant):
    cfg = dataclasses.replace(duffing_config(), supervisor=FAST_SUP)
    if variant == "unfused":   # different depths (like the real-robot nets of §5.6): two workspaces
        cfg = dataclasses.replace(cfg, psi=NetworkConfig(hidden=[8, 8, 8], learning_rate=5.0))
        assert DnnIsmController(cfg).core.fused is None
    if variant == "filtered_sign":
        cfg = dataclasses.replace(cfg, switching=SwitchingConfig(law="sign", filtered=True, mu=0.01))
    if variant == "general":
        cfg = dataclasses.replace(cfg, sliding=SlidingConfig(f1="network"))
    T = 0.35
    d1, _, l1 = duffing_diagram(lambda: DnnIsmController(cfg))
    d2, _, l2 = duffing_diagram(lambda: make_modular_dnn_ism(cfg).diagram)
    a, m = get_logs(simulate(d1, T), l1), get_logs(simulate(d2, T), l2)
    np.testing.assert_allclose(a["x"], m["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["u"], m["u"], rtol=0, atol=1e-12)
    # the composite's outputs are its state (the sample of t_{k-1} at a publish at t_k); the
    # modular sigma, u_n, rho, f_hat, B_hat are live feedthrough values (the sample of t_k)
    for k in ("sigma", "u_n", "rho", "f_hat", "B_hat"):
        np.testing.assert_allclose(a[k][:, 1:], m[k][:, :-1], rtol=0, atol=1e-11)
    for k in ("phase", "rho_hat"):
        np.testing.assert_allclose(a[k], m[k], rtol=0, atol=1e-12)
    assert a["phase"].max() == 2.0


def test_fused_and_separate_paths_agree():
    cfg = dataclasses.replace(duffing_config(), supervisor=FAST_SUP)
    c1, c2 = DnnIsmCore(cfg), DnnIsmCore(cfg, fuse=False)
    assert c1.fused is not None and c2.fused is None
    l1, l2 = duffing_core_loop(c1, 0.4), duffing_core_loop(c2, 0.4)
    L = c1.layout
    keep = [i for i in range(L.num_signals) if not (L.block_norms2.start <= i < L.block_norms2.stop)]
    np.testing.assert_allclose(l1["sig"][:, keep], l2["sig"][:, keep], rtol=0, atol=1e-11)
    for a, b in zip(c1.weights(l1["state"]), c2.weights(l2["state"])):
        np.testing.assert_allclose(a, b, atol=1e-11)
    np.testing.assert_allclose(c1.weight_norms(l1["state"]), c2.weight_norms(l2["state"]), rtol=1e-12)


def test_explicit_lambda_mode_equals_backprop():
    cfg = duffing_config()
    l1 = duffing_core_loop(DnnIsmCore(cfg), 0.01)
    l2 = duffing_core_loop(DnnIsmCore(dataclasses.replace(cfg, vjp="explicit")), 0.01)
    np.testing.assert_allclose(l1["sig"], l2["sig"], atol=1e-12)


# ---------------------------------------------------------------------- behaviour
def test_weights_frozen_after_t1_and_gain_monotone_capped():
    cfg = dataclasses.replace(duffing_config(), supervisor=FAST_SUP,
                              gain=GainConfig(rho1=0.11, rho2=0.01, rho1_bar=0.13, rho2_bar=0.012, a1=5.0, a2=5.0,
                                                              gamma_hi=1.0))
    core = DnnIsmCore(cfg)
    log = duffing_core_loop(core, 2.0)
    L = core.layout
    t1 = log["state"][L.i_t1]
    assert 0.2 <= t1 < 2.0
    after = [th for t, th, ph in log["theta"] if t > t1]
    before = [th for t, th, ph in log["theta"] if t < t1]
    assert len(after) > 5 and not np.array_equal(before[0], before[-1])
    for th in after:
        np.testing.assert_array_equal(th, after[0])
    rho_hat = log["sig"][:, L.rho_hat]
    assert np.all(np.diff(rho_hat, axis=0) >= 0)
    assert np.all(rho_hat[:, 0] <= 0.13) and np.all(rho_hat[:, 1] <= 0.012)
    assert rho_hat[-1, 0] == 0.13                                  # reached the cap
    ph = log["sig"][:, L.phase][:, 0]
    k1 = int(np.argmax(ph > 1.5))
    assert np.all(ph[:k1] == 1.0) and np.all(ph[k1:] == 2.0)       # exactly one switch


def test_projection_keeps_every_block_in_its_ball():
    tight = NetworkConfig(learning_rate=200.0, bound=1.5)
    cfg = dataclasses.replace(duffing_config(), phi=tight, psi=dataclasses.replace(tight, bound=1.6),
                              supervisor=SupervisorConfig(enabled=False))
    core = DnnIsmCore(cfg)
    log = duffing_core_loop(core, 1.0)
    L = core.layout
    assert log["state"][L.i_projection_count] > 0                    # the projection acted
    assert np.max(log["sig"][:, L.norm_ratio]) <= 1.0 + 1e-12
    for _, th, _ in log["theta"]:
        s = log["state"].copy()
        s[L.theta] = th
        tp, ts = core.weights(s)
        for est, t in ((core.phi, tp), (core.psi, ts)):
            assert np.all(est.block_norms(t) <= est.radius * (1 + 1e-12))
            np.testing.assert_array_equal(t[est.net.bias_carrier_mask()], est.theta0[est.net.bias_carrier_mask()])


def test_oracle_ism_stays_in_the_discretisation_band():
    cfg = dataclasses.replace(duffing_config(), model="oracle")
    diagram, c, logs = duffing_diagram(lambda: DnnIsmController(cfg), oracle=True)
    lg = get_logs(simulate(diagram, 1.0), logs)
    sig, rho = lg["sigma"][0], lg["rho"][0]
    # |sigma| <= c Ts rho lambda_max(C2 B), with C2 B = 1 and c = 2 (the sampled unit vector
    # overshoots by Ts (rho + |h|) < 2 Ts rho)
    assert np.max(np.abs(sig)) <= 2.0 * TS * np.max(rho)
    assert lg["sigma"][0, 1] == 0.0


def test_set_point_jump_leaves_sigma_continuous():
    ref = piecewise_constant_source([0.0, 0.2], [[1.25, 0.0], [-0.25, 0.0]])
    diagram, c, logs = duffing_diagram(lambda: DnnIsmController(duffing_config()), ref=ref)
    lg = get_logs(simulate(diagram, 0.4), logs)
    sig = lg["sigma"][0]
    # the literal (5.43) with x*' = 0 would jump by -C dx* = 1.5 at t = 0.2 s
    assert np.max(np.abs(np.diff(sig))) < 1e-3
    un = lg["u_n"][0]
    assert np.max(np.abs(np.diff(un))) > 1.0                        # the nominal law does see the jump


@pytest.mark.filterwarnings("ignore:invalid value encountered")
def test_nan_stops_the_run_with_name_and_time():
    cfg = duffing_config()
    b = DiagramBuilder()
    c = b.AddNamedSystem("ctrl", DnnIsmController(cfg, name="ctrl"))
    x = b.AddSystem(ConstantVectorSource(np.array([np.nan, 0.0])))
    r = b.AddSystem(ConstantVectorSource(np.array([1.25, 0.0])))
    b.Connect(x.get_output_port(), c.GetInputPort("x"))
    b.Connect(r.get_output_port(), c.GetInputPort("x_ref"))
    sim = Simulator(b.Build())
    with pytest.raises(SimulationError, match=r"ctrl: non-finite x at t = 0"):
        sim.AdvanceTo(1e-3)
    # NaN weights (e.g. a corrupted context)
    diagram, c, _ = duffing_diagram(lambda: DnnIsmController(cfg, name="dnn"))
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    tp, ts = c.core.weights(c.get_state_vector(ctx))
    tp[3] = np.inf
    c.set_weights(ctx, tp, ts)
    with pytest.raises(SimulationError, match=r"dnn: non-finite .* at t = 0"):
        sim.AdvanceTo(1e-3)


def test_determinism_two_runs_context_copy_and_reset():
    cfg = dataclasses.replace(duffing_config(), supervisor=FAST_SUP)
    d1, c1, l1 = duffing_diagram(lambda: DnnIsmController(cfg))
    d2, c2, l2 = duffing_diagram(lambda: DnnIsmController(cfg))
    a, b = get_logs(simulate(d1, 0.3), l1), get_logs(simulate(d2, 0.3), l2)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    # a context copy continues identically; a reset context repeats the run
    sim = simulate(d1, 0.25)
    ctx_copy = sim.get_context().Clone()
    sim.AdvanceTo(0.3)
    s_end = c1.get_state_vector(sim.get_context())
    sim2 = Simulator(d1, ctx_copy)
    ResetIntegratorFromFlags(sim2, "runge_kutta2", TS).set_fixed_step_mode(True)
    sim2.AdvanceTo(0.3)
    np.testing.assert_array_equal(c1.get_state_vector(sim2.get_context()), s_end)
    fresh = d1.CreateDefaultContext()
    sim3 = simulate(d1, 0.3, context=fresh)
    np.testing.assert_array_equal(c1.get_state_vector(sim3.get_context()), s_end)


def test_frozen_weights_option():
    cfg = dataclasses.replace(duffing_config(), adapt_weights=False, supervisor=SupervisorConfig(enabled=False))
    core = DnnIsmCore(cfg)
    log = duffing_core_loop(core, 0.05)
    for _, th, _ in log["theta"]:
        np.testing.assert_array_equal(th, log["theta"][0][1])


def test_panda_sized_core_runs_and_is_fused():
    core = DnnIsmCore(panda_sim_config())
    assert core.fused is not None and core.n == 14 and core.m == 7
    s = core.initial_state()
    rng = np.random.default_rng(0)
    x = rng.normal(size=14) * 0.1
    for k in range(20):
        core.step(s, x, np.zeros(14), np.zeros(14), k * 1e-4)
        if k == 0:
            assert np.all(s[core.layout.sigma] == 0.0)
    assert np.all(np.isfinite(s)) and s[core.layout.i_svd_count] == 0.0
    tp, ts = core.weights(s)
    assert tp.size == core.phi.net.num_params and ts.size == core.psi.net.num_params
    B0 = core.psi.forward(core.psi.theta0, np.zeros(14)).reshape(7, 7, order="F")
    assert np.linalg.norm(B0 - np.eye(7)) < 1.0                     # vec(I) output bias (P6)


def test_panda_oracle_ism_band():
    """S0 on the project's Panda: the true f2, B from OracleDynamics, sigma in the sampled band."""
    from dnnism_drake.plants.panda import PandaConfig, add_oracle, add_panda

    b = DiagramBuilder()
    panda = add_panda(b, PandaConfig())
    cfg = panda_sim_config(model="oracle")
    c = add_dnn_ism_controller(b, cfg, state_port=panda.state_output, input_port=panda.actuation_input)
    oracle = add_oracle(b, panda)
    b.Connect(oracle.GetOutputPort("f2"), c.GetInputPort("f_true"))
    b.Connect(oracle.GetOutputPort("B_vec"), c.GetInputPort("B_true"))
    q0 = np.array([np.pi / 2, -np.pi / 4, 0.0, -5 * np.pi / 6, 0.0, np.pi / 2, -np.pi / 4])
    ref = b.AddSystem(ConstantVectorSource(np.concatenate([q0 + 0.05, np.zeros(7)])))
    b.Connect(ref.get_output_port(), c.GetInputPort("x_ref"))
    ls = LogVectorOutput(c.GetOutputPort("sigma"), b, 1e-4)
    lr = LogVectorOutput(c.GetOutputPort("rho"), b, 1e-4)
    lB = LogVectorOutput(c.GetOutputPort("B_hat"), b, 1e-4)
    d = b.Build()
    sim = Simulator(d)
    pc = panda.plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    panda.plant.SetPositions(pc, panda.model_instance, q0)
    ResetIntegratorFromFlags(sim, "runge_kutta2", 1e-4).set_fixed_step_mode(True)
    sim.AdvanceTo(0.05)
    ctx = sim.get_context()
    sig = np.linalg.norm(ls.FindLog(ctx).data(), axis=0)
    rho = lr.FindLog(ctx).data()[0]
    lam = max(np.linalg.eigvals(v.reshape(7, 7, order="F")).real.max() for v in lB.FindLog(ctx).data()[:, 1:].T)
    assert sig[1] == 0.0
    assert np.max(sig) <= 2.0 * 1e-4 * np.max(rho) * lam            # ||sigma|| <~ c Ts rho lambda_max(C2 B)


def test_generic_plant_class_n3_m1_callable_f1():
    """Any plant of class (5.1): n = 3, m = 1, x1 = [a, b] with the known f1 = [b, c], C1 = [1 2]."""
    f1 = lambda x: np.array([x[1], x[2]])                            # noqa: E731
    f2 = lambda x: -x[0] - 2.0 * x[1] - 0.5 * x[2] + 0.3 * np.sin(x[0])   # noqa: E731
    Bf = lambda x: 2.0 + 0.5 * np.cos(x[0])                          # noqa: E731
    base = DnnIsmConfig(num_states=3, num_inputs=1, sliding=SlidingConfig(C1=[[1.0, 2.0]], f1="callable"),
                        nominal=FeedbackLinearizingNominalConfig(Kp=[[1.0, 3.0]], Kd=[[3.0]]),
                        gain=GainConfig(rho1=0.3, rho2=0.05, gamma_hi=2.5), supervisor=SupervisorConfig(enabled=False),
                        phi=NetworkConfig(learning_rate=10.0), psi=NetworkConfig(learning_rate=5.0))
    for model in ("oracle", "dnn"):
        core = DnnIsmCore(dataclasses.replace(base, model=model), known_f1=f1)
        s = core.initial_state()
        x, dt = np.array([0.5, 0.0, 0.0]), core.Ts
        sig, rho = [], []
        for k in range(5000):
            t = k * dt
            core.step(s, x, np.zeros(3), np.zeros(3), t, np.array([f2(x)]), np.array([Bf(x)]))
            sig.append(s[core.layout.sigma][0])
            rho.append(s[core.layout.i_rho])
            u = s[core.layout.u][0]
            x = x + dt * np.array([x[1], x[2], f2(x) + Bf(x) * u + 0.2 * np.sin(3 * t)])
        sig = np.abs(np.array(sig))
        assert sig[0] == 0.0 and np.all(np.isfinite(s))
        if model == "oracle":   # exact model, Euler plant = Euler w: |sigma| <= Ts (rho B_max + |h|)
            assert sig.max() <= dt * (max(rho) * 2.5 + 0.2)
        else:
            assert sig.max() < 0.05


def test_signal_selector_picks_and_splits_named_signals():
    """add_signal_selector + split_selected_signals round-trip the named columns."""
    import numpy as np
    from pydrake.systems.framework import DiagramBuilder

    from dnnism_drake.control.dnn_ism import DnnIsmController, add_signal_selector, split_selected_signals

    b = DiagramBuilder()
    ctrl = b.AddSystem(DnnIsmController(duffing_config()))
    names = ("rho", "sigma", "rho_hat")
    sel = add_signal_selector(b, ctrl, names)
    D = sel.D()
    sl = ctrl.signal_slices()
    full = np.arange(D.shape[1], dtype=float)[None, :] + 0.5
    parts = split_selected_signals(full @ D.T, ctrl, names)
    for nm in names:
        np.testing.assert_array_equal(parts[nm], full[:, sl[nm]])
