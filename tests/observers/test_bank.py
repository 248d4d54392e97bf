"""SosmUioBank (Sec. 8.3.2): per-joint parameters, δ̂_τ = M(q_c) δ̂_y (8.30), the "α raised"
reading of the untrackable faults (P8-1), and the bank on the simulated Panda under
InverseDynamicsPd (Ts = 1 ms): δ̂_y → δ_y on the faulty joints, ≈ 0 with flags off on the others."""

import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, LogVectorOutput

from dnnism_drake.errors import ConfigError
from dnnism_drake.faults import (ActuatorFaultInjector, FaultProfile, SensorFaultInjector, chapter8_fault_scenario,
                                 sinusoid_term, step_term)
from dnnism_drake.loops import make_control_plant
from dnnism_drake.observers.bank import SosmUioBank, SosmUioBankConfig, raise_alpha_for_slew
from dnnism_drake.observers.residual import InverseDynamicsPd
from dnnism_drake.observers.residual_math import InverseDynamicsPdConfig
from dnnism_drake.observers.sosm_math import SosmUioConfig
from dnnism_drake.plants.panda import PandaConfig, add_panda
from dnnism_drake.plants.panda.disturbance import add_disturbance_injection

N, TS = 7, 1e-3
Q_STEP = np.array([0.3, 0.2, -0.3, 0.3, 0.2, -0.2, 0.3])   # spec §3.2: q* = q_ready + this
OUTPUTS = ("delta_y_hat", "flags", "delta_tau_hat", "sigma", "q_hat", "v_hat")


def rms(a, axis=0):
    return np.sqrt(np.mean(np.square(a), axis=axis))


@pytest.fixture(scope="module")
def models():
    return {g: make_control_plant(PandaConfig(gravity=g, collision_geometry=False)) for g in (False, True)}


# ---------------------------------------------------------------------------------- config
def test_config_per_joint_F_and_yaml():
    p = SosmUioBankConfig(alpha=[100, 100, 300, 100, 100, 100, 100], F=[80.0], beta=[1, 2, 1, 1, 1, 1, 1]).resolve(N)
    np.testing.assert_array_equal(p["alpha_r"], [20, 20, 220, 20, 20, 20, 20])     # α_r = α − F (8.26)
    np.testing.assert_array_equal(p["F"], np.full(N, 80.0))
    assert [g.tolist() for g in p["groups"]] == [[0, 2, 3, 4, 5, 6], [1]]
    cfg = yaml_load_typed(schema=SosmUioBankConfig, data="alpha: [100]\nalpha_r: [20]\nbeta: [1, 1, 1, 1, 1, 1, 2]\n"
                                                         "threshold_high: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.8]\n")
    p = cfg.resolve(N)
    assert p["beta"][-1] == 2.0 and p["high"][-1] == 0.8 and p["low"][0] == -0.5
    uio = cfg.uio_config([6], p)
    assert uio.beta == 2.0 and uio.threshold_high == [0.8] and uio.alpha_r == [20.0]


@pytest.mark.parametrize("kwargs, field", [
    (dict(alpha=[100.0, 100.0]), "alpha"), (dict(F=[120.0]), "F"), (dict(F=[-1.0]), "F"),
    (dict(alpha_r=[150.0]), "alpha_r"), (dict(beta=[0.0]), "beta"), (dict(period=0.0), "period"),
    (dict(threshold_low=[1.0]), "threshold_low"), (dict(sigma2_mode="levant"), "sigma2_mode"),
    (dict(y_timing="now"), "y_timing"),
])
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        SosmUioBankConfig(**kwargs).validate(N)


def test_raise_alpha_for_slew_numbers():
    """α_i' = max(α_i, α_r,i + margin r_i), r_i = Σ|A_i| ω_i: with α = 100, α_r = 20 the π
    variant raises FE3 joint 3 (r = 70π = 219.9) and joint 6 (r = 32π = 100.5) and FE5 joint 7
    (r = 60π = 188.5); FE3 joints 1, 4 (r = 24π = 75.4, 6π) and every no-π fault keep α = 100."""
    cfg = SosmUioBankConfig()
    fe3 = chapter8_fault_scenario("FE3", variant="pi").acceleration
    out = raise_alpha_for_slew(cfg, fe3)
    np.testing.assert_allclose(out.alpha, [100, 100, 20 + 70 * math.pi, 100, 100, 20 + 32 * math.pi, 100])
    assert out.alpha_r == [20.0] * N and cfg.alpha == [100.0]                   # a copy; α_r kept
    p = out.resolve(N)
    assert np.all(p["F"] >= fe3.rate_bound() - 1e-12)                           # F ≥ max|δ̇_y| (Ass. 8.6)
    fe5 = chapter8_fault_scenario("FE5", variant="pi").acceleration
    # margin 1.5: FE5 joint 1 (r = 24π, 1.5 r = 113 > F = 80) is raised too
    np.testing.assert_allclose(raise_alpha_for_slew(cfg, fe5, 1.5).alpha,
                               [20 + 1.5 * 24 * math.pi] + [100] * 5 + [20 + 1.5 * 60 * math.pi])
    np.testing.assert_allclose(raise_alpha_for_slew(cfg, fe5).alpha, [100] * 6 + [20 + 60 * math.pi])
    for name in ("FE3", "FE5"):
        prof = chapter8_fault_scenario(name, variant="no_pi").acceleration
        assert raise_alpha_for_slew(cfg, prof).alpha == [100.0] * N
    # F given instead of α_r: F is replaced by the explicit α_r
    out = raise_alpha_for_slew(SosmUioBankConfig(F=[50.0]), fe3)
    assert out.F == [] and out.alpha_r == [50.0] * N and out.alpha[0] == pytest.approx(50 + 24 * math.pi)
    # a SosmUioConfig works the same way
    assert raise_alpha_for_slew(SosmUioConfig(), fe3).alpha == pytest.approx(
        raise_alpha_for_slew(cfg, fe3).alpha)
    with pytest.raises(ConfigError, match="margin"):
        raise_alpha_for_slew(cfg, fe3, 0.5)
    with pytest.raises(ConfigError, match="fault_profile"):
        raise_alpha_for_slew(cfg, [1.0])


# ---------------------------------------------------------------------------------- block
def test_ports_and_feedthrough(models):
    bank = SosmUioBank(models[False])
    assert [bank.get_input_port(i).get_name() for i in range(bank.num_input_ports())] == ["q_c", "v_c", "y"]
    assert [bank.get_output_port(i).get_name() for i in range(bank.num_output_ports())] == list(OUTPUTS)
    assert bank.GetOutputPort("sigma").size() == 2 * N and len(bank.uios) == 1
    tau = OUTPUTS.index("delta_tau_hat")
    for i in range(3):
        for o in range(len(OUTPUTS)):
            assert bank.HasDirectFeedthrough(i, o) == (i == 0 and o == tau), (i, o)
    oracle = SosmUioBank(models[False], SosmUioBankConfig(sigma2_mode="oracle", beta=[1, 2, 1, 1, 1, 1, 1]))
    assert oracle.num_input_ports() == 4 and len(oracle.uios) == 2
    uio_cfg = SosmUioConfig(alpha=[100.0] * 6 + [300.0], beta=2.0, y_timing="applied_before")
    from_uio = SosmUioBank(models[False], uio_cfg)
    assert from_uio.parameters["alpha"][-1] == 300.0 and np.all(from_uio.parameters["beta"] == 2.0)
    assert from_uio.uios[0].config.y_timing == "applied_before" and len(from_uio.uios) == 1
    with pytest.raises(ConfigError, match="finalized"):
        SosmUioBank(object())
    with pytest.raises(ConfigError, match="alpha"):
        SosmUioBank(models[False], SosmUioBankConfig(alpha=[1.0, 2.0]))


@pytest.mark.parametrize("gravity", [False, True])
def test_delta_tau_hat_is_the_mass_matrix_times_the_estimate(models, gravity):
    """(8.30) δ̂_τ = M(q_c) δ̂_y with M from the model's CalcMassMatrix (gravity in the model is
    removed, so it is M δ̂_y, not M δ̂_y − τ_g); per-joint β groups are reassembled in joint order."""
    model = models[gravity]
    bank = SosmUioBank(model, SosmUioBankConfig(beta=[1, 2, 1, 3, 1, 2, 1]))
    assert [g.tolist() for g in bank.groups] == [[0, 2, 4, 6], [1, 5], [3]]
    ctx = bank.CreateDefaultContext()
    rng = np.random.default_rng(3)
    q_c, dy = np.array([0.1, -0.6, 0.2, -2.2, 0.3, 1.7, 0.5]), rng.uniform(-2, 2, N)
    for uio, uctx in bank.uio_contexts(ctx):
        joints = bank.groups[bank.uios.index(uio)]
        state = uctx.get_discrete_state_vector().CopyToVector()
        state[uio.law.slices["v"]] = dy[joints]
        uctx.SetDiscreteState(state)
    bank.GetInputPort("q_c").FixValue(ctx, q_c)
    np.testing.assert_array_equal(bank.GetOutputPort("delta_y_hat").Eval(ctx), dy)
    np.testing.assert_array_equal(bank.GetOutputPort("flags").Eval(ctx), (np.abs(dy) > 0.5).astype(float))
    mctx = model.CreateDefaultContext()
    model.SetPositions(mctx, q_c)
    np.testing.assert_allclose(bank.GetOutputPort("delta_tau_hat").Eval(ctx), model.CalcMassMatrix(mctx) @ dy,
                               rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------- Panda
def _panda_with_banks(delta_y, bank_configs, *, T, noise=0.0):
    """The Panda (continuous plant) under InverseDynamicsPd (same model, K_p = 31, K_d = 2,
    q* = q_ready + Q_STEP) fed by sampled sensors (Ts = 1 ms; seeded uniform noise of amplitude
    ``noise`` on q only, q̇ noiseless as in spec §3.2); δ_τ = M(q) δ_y with the true q; each
    bank observes (q_c, q̇_c, y). Logs at the samples."""
    cfg = PandaConfig(collision_geometry=False, effort_limits=False)
    b = DiagramBuilder()
    panda = add_panda(b, cfg)
    model = make_control_plant(cfg)
    ctrl = b.AddSystem(InverseDynamicsPd(model, InverseDynamicsPdConfig(q_des=(panda.q_ready + Q_STEP).tolist())))
    q_sens = b.AddSystem(SensorFaultInjector(FaultProfile(), period=TS, size=2 * N, noise_amplitude=noise, seed=7))
    v_sens = b.AddSystem(SensorFaultInjector(FaultProfile(), period=TS, size=2 * N, name="velocity_sensor"))
    q_split, v_split = b.AddSystem(Demultiplexer([N, N])), b.AddSystem(Demultiplexer([N, N]))
    for sens, split in ((q_sens, q_split), (v_sens, v_split)):
        b.Connect(panda.state_output, sens.get_input_port(0))
        b.Connect(sens.GetOutputPort("y_meas"), split.get_input_port(0))
    q_c, v_c = q_split.get_output_port(0), v_split.get_output_port(1)
    b.Connect(q_c, ctrl.GetInputPort("q"))
    b.Connect(v_c, ctrl.GetInputPort("v"))
    b.Connect(ctrl.GetOutputPort("tau"), panda.actuation_input)
    fault = b.AddSystem(ActuatorFaultInjector(delta_y))
    b.Connect(b.AddSystem(ConstantVectorSource(np.zeros(N))).get_output_port(), fault.get_input_port(0))
    add_disturbance_injection(b, panda, fault.GetOutputPort("u_applied"))
    logs = []
    for k, bcfg in enumerate(bank_configs):
        bank = b.AddSystem(SosmUioBank(model, bcfg, name=f"bank_{k}"))
        b.Connect(q_c, bank.GetInputPort("q_c"))
        b.Connect(v_c, bank.GetInputPort("v_c"))
        b.Connect(ctrl.GetOutputPort("y"), bank.GetInputPort("y"))
        logs.append({p: LogVectorOutput(bank.GetOutputPort(p), b, TS)
                     for p in ("delta_y_hat", "flags", "delta_tau_hat", "sigma")})
    qlog = LogVectorOutput(q_c, b, TS)
    sim = Simulator(b.Build())
    sim.AdvanceTo(T)
    c = sim.get_context()
    t = qlog.FindLog(c).sample_times()
    banks = [{p: log.FindLog(c).data().T for p, log in d.items()} for d in logs]
    return t, qlog.FindLog(c).data().T, banks, model


def test_bank_on_the_panda_tracks_two_smooth_faults_and_stays_quiet_elsewhere(models):
    """δ_y = [0, 2 sin(2πt), 0, 0, 0, 0, 1.2 + 0.5 sin(3t)] (slopes 12.6 and 1.5 ≪ F = 80),
    injected as δ_τ = M(q) δ_y. After the reaching phase (t ≥ 0.5 s): on joints 2 and 7
    RMS(δ̂_y − δ_y) = 0.068 and 0.065 (measured; the O(α Ts) limit cycle, α Ts = 0.1); the
    flags are on exactly while |δ_y| > 0.5 (away from the ±1.5 α Ts chattering band); on the
    other joints |δ̂_y| ≤ α Ts, and every flag is off from t = 0.05 s. (Start-up: the sensor's
    initialization sample and its first periodic sample are both x(0), so over the bank's
    first interval y_0 ≈ 9 rad/s² "did not move" the arm; the reaching transient peaks at
    |δ̂_y| = 0.6 at 7 ms and sets healthy flags for 2 samples before 10 ms.) A second bank
    with β_3 = 3 (its own SosmUio) gives bit-identical outputs on the other joints.
    δ̂_τ = M(q_c) δ̂_y at every logged sample."""
    delta_y = FaultProfile(terms=[sinusoid_term([0, 2.0, 0, 0, 0, 0, 0], 2.0 * math.pi),
                                  step_term([0, 0, 0, 0, 0, 0, 1.2]), sinusoid_term([0, 0, 0, 0, 0, 0, 0.5], 3.0)])
    configs = [SosmUioBankConfig(), SosmUioBankConfig(beta=[1, 1, 3, 1, 1, 1, 1])]
    t, q_c, (a, b), model = _panda_with_banks(delta_y, configs, T=1.5)
    true = delta_y.values(t)
    after = t >= 0.5
    faulty, healthy = [1, 6], [0, 2, 3, 4, 5]
    err = rms(a["delta_y_hat"][after] - true[after])
    assert np.all(err[faulty] < 0.1), err
    assert np.max(np.abs(a["delta_y_hat"][after][:, healthy])) <= 100.0 * TS + 1e-9
    assert np.all(a["flags"][t >= 0.05][:, healthy] == 0.0)
    assert np.mean(a["flags"][:, healthy]) < 0.002
    # flags (8.29) follow |δ_y| > 0.5 on the faulty joints, except where |δ_y| is within the
    # chattering band 1.5 α Ts of the threshold (there they flicker)
    should = (np.abs(true) > 0.5).astype(float)
    for j in faulty:
        clear = after & (np.abs(np.abs(true[:, j]) - 0.5) > 1.5 * 100.0 * TS)
        np.testing.assert_array_equal(a["flags"][clear, j], should[clear, j])
    assert 0.7 < np.mean(a["flags"][after, 1]) < 0.9                      # 1 − (2/π) asin(1/4) = 0.84
    assert np.all(a["flags"][after, 6] == 1.0)                            # δ_y,7 ≥ 0.7
    # per-joint β: same law, other joints untouched
    others = [0, 1, 3, 4, 5, 6]
    np.testing.assert_array_equal(b["delta_y_hat"][:, others], a["delta_y_hat"][:, others])
    sig = others + [N + j for j in others]                                # [σ1; σ2] in joint order
    np.testing.assert_array_equal(b["sigma"][:, sig], a["sigma"][:, sig])
    assert np.max(np.abs(b["sigma"][:, [2, N + 2]] - a["sigma"][:, [2, N + 2]])) > 0.0
    assert np.max(np.abs(b["delta_y_hat"][after, 2])) <= 100.0 * TS + 1e-9
    assert np.max(np.abs(b["delta_y_hat"][:, 2] - a["delta_y_hat"][:, 2])) > 0.05   # β_3 = 3 changed joint 3
    # δ̂_τ = M(q_c) δ̂_y (8.30)
    ctx = model.CreateDefaultContext()
    for k in range(0, t.size, 100):
        model.SetPositions(ctx, q_c[k])
        np.testing.assert_allclose(a["delta_tau_hat"][k], model.CalcMassMatrix(ctx) @ a["delta_y_hat"][k],
                                   rtol=0, atol=1e-12)


def test_raised_alpha_makes_the_fe3_pi_faults_trackable():
    """FE3, π variant (8.31): δ_y = [4 sin(6πt), 0, 7 sin(10πt), 3 sin(2πt), 0, 8 sin(4πt), 0]
    with 0.2° sensor noise (Sec. 8.4). The default α = 100 cannot slew at joint 3's 220 rad/s³
    (RMS 5.2); raise_alpha_for_slew (α_3 = 240, α_6 = 120.5) brings joint 3 to RMS 0.36 and
    joints 1, 4, 6 to 0.17-0.20 over [0.5, 1.2] s (measured); healthy joints keep α, so both
    banks agree there exactly, and their flags stay off."""
    prof = chapter8_fault_scenario("FE3", variant="pi").acceleration
    base = SosmUioBankConfig()
    t, _, (a, b), _ = _panda_with_banks(prof, [base, raise_alpha_for_slew(base, prof)], T=1.2,
                                        noise=math.radians(0.2))
    true = prof.values(t)
    after = t >= 0.5
    ea, eb = rms(a["delta_y_hat"][after] - true[after]), rms(b["delta_y_hat"][after] - true[after])
    assert ea[2] > 2.0, ea
    assert eb[2] < 0.45 and np.all(eb[[0, 3, 5]] < 0.25), eb
    healthy = [1, 4, 6]
    np.testing.assert_array_equal(a["delta_y_hat"][:, healthy], b["delta_y_hat"][:, healthy])
    assert np.mean(b["flags"][after][:, healthy]) < 0.01
