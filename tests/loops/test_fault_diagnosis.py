"""The Fig. 8.2 fault-diagnosis loop of the library (dnnism_drake.loops.fault_diagnosis).

* with a zero-output actor the loop is bit for bit the loop without the estimator (FE3);
* (8.19) in the loop: q_c = q̃ − f_s ⊙ δ̂_q sample by sample, δ̂_q = the actor on [p_e; q̃] of the
  same sample, p_e = FK of the TRUE q, q̃ = q + δ_q + ν with δ_q the scenario;
* the port dependencies (no algebraic loop through the direct-feedthrough estimator);
* the config / scenario errors and the pure-numpy metric helpers.
"""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.faults import FaultEntry, chapter8_fault_entries, chapter8_fault_scenario, scenario_from_entries
from dnnism_drake.loops import fault_diagnosis as fd
from dnnism_drake.observers.drl_math import ActorWeights, actor_forward, save_actor
from dnnism_drake.plants.panda.kinematics import fk_ee

N = 7


def zero_actor() -> ActorWeights:
    """An actor whose output is exactly 0 (last layer zero, symmetric bounds: tanh(0) = 0)."""
    w = ActorWeights.random([10, 64, 64, 7], seed=5)
    return ActorWeights([w.layers[0], w.layers[1], (np.zeros((7, 64)), np.zeros(7))], w.obs_mean, w.obs_std,
                        w.action_low, w.action_high)


def random_actor() -> ActorWeights:
    """Random weights: δ̂_q ≈ ±0.01..0.09 on the test motion, so some joints are flagged, some not."""
    return ActorWeights.random([10, 64, 64, 7], seed=1)


def _same(a, b):
    for name in ("t", "x", "q_meas", "delta_q", "delta_y", "delta_tau", "q_c"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.banks.keys() == b.banks.keys()
    for lab in a.banks:
        for k in a.banks[lab]:
            np.testing.assert_array_equal(a.banks[lab][k], b.banks[lab][k], err_msg=f"{lab}.{k}")


def test_zero_actor_reproduces_the_loop_without_estimator_exactly():
    """FE3 (acceleration faults, no sensor fault), 0.6 s: the estimator with a zero actor (and the
    p_e sampler it brings) changes nothing, bit for bit: δ̂_q = f_s = 0 and q_c = q̃ exactly, and
    no extra event or step of the integrator. Both equal the panda-fd-fe3 experiment's loop
    (its reading with the default α)."""
    from dnnism_drake.diagrams import panda_fd_fe3 as D

    cfg = fd.FaultDiagnosisLoopConfig(duration=0.6)
    scen = chapter8_fault_scenario("FE3")
    none = fd.simulate_fault_diagnosis(cfg, scen)
    zero = fd.simulate_fault_diagnosis(cfg, scen, actor=zero_actor())
    assert none.failure is None and zero.failure is None and none.t.size == 600
    _same(none, zero)
    assert none.p_e is None and zero.p_e.shape == (600, 3)
    np.testing.assert_array_equal(zero.delta_q_hat, 0.0)
    np.testing.assert_array_equal(zero.sensor_flags, 0.0)
    np.testing.assert_array_equal(none.delta_q_hat, 0.0)
    np.testing.assert_array_equal(none.q_c, none.q_meas)
    fe3 = D.simulate(D.PandaFdFe3Config(duration=0.6, readings=["pi_alpha100"]))["runs"]["pi"]
    np.testing.assert_array_equal(fe3["x"], none.x)
    for k, a in fe3["banks"]["pi_alpha100"].items():
        np.testing.assert_array_equal(a, none.banks["bank"][k])
    # the physics of the shared loop: δ_τ = M(q(t_k)) δ_y(t_k) with the TRUE q (8.13)
    from dnnism_drake.loops import make_control_plant
    from dnnism_drake.plants.panda import PandaConfig

    model = make_control_plant(PandaConfig(collision_geometry=False, effort_limits=False))
    ctx = model.CreateDefaultContext()
    for i in range(0, 600, 113):
        model.SetPositions(ctx, none.q[i])
        np.testing.assert_allclose(none.delta_tau[i], model.CalcMassMatrix(ctx) @ none.delta_y[i], atol=1e-9)


@pytest.fixture(scope="module")
def corrected():
    """0.5 s, sensor steps on joints 4 (+0.08 rad at 0.2 s) and 2 (−0.05 rad at 0.3 s, until 0.45 s), a
    random actor, correction on."""
    faults = [FaultEntry(joint=4, kind="sensor", shape="step", onset=0.2, amplitude=0.08),
              FaultEntry(joint=2, kind="sensor", shape="step", onset=0.3, end=0.45, amplitude=-0.05)]
    cfg = fd.FaultDiagnosisLoopConfig(duration=0.5)
    w = random_actor()
    loop = fd.build_fault_diagnosis_loop(cfg, faults, actor=w)
    sim = loop.make_simulator()
    sim.Initialize()
    sim.AdvanceTo(cfg.duration)
    return cfg, faults, w, loop, loop.collect(sim.get_context()), sim


def test_correction_8_19_in_the_loop_sample_by_sample(corrected):
    cfg, faults, w, loop, r, _ = corrected
    assert r.t.size == 500
    np.testing.assert_allclose(r.t, np.arange(500) * 1e-3, rtol=0, atol=1e-12)
    # δ_q logged = the scenario at the sample times; q̃ = q + δ_q + ν_k (the sensor's own noise law)
    scen = scenario_from_entries(faults)
    np.testing.assert_array_equal(r.delta_q, scen.sensor.values(r.t))
    assert r.delta_q[199, 3] == 0.0 and r.delta_q[200, 3] == 0.08 and r.delta_q[450, 1] == 0.0
    nu = np.array([loop.position_sensor.noise_sample(k) for k in range(r.t.size)])
    np.testing.assert_allclose(r.q_meas, r.q + r.delta_q + nu, rtol=0, atol=1e-15)
    assert np.max(np.abs(nu)) <= math.radians(0.2)
    # p_e = FK of the TRUE q of the same sample (Ass. 8.5), not of q̃
    for i in range(0, 500, 37):
        np.testing.assert_allclose(r.p_e[i], fk_ee(r.q[i])[:3, 3], rtol=0, atol=1e-12)
    # δ̂_q = the actor on [p_e; q̃] of the same sample (8.14)-(8.15); the flags (8.18)
    ref = np.array([actor_forward(w, np.r_[p, q]) for p, q in zip(r.p_e, r.q_meas)])
    np.testing.assert_allclose(r.delta_q_hat, ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r.sensor_flags, (np.abs(r.delta_q_hat) > 0.026).astype(float))
    f = r.sensor_flags
    assert 0.0 < f.mean() < 1.0                      # both branches of (8.19) exercised
    # (8.19): q_c = q̃ − f_s ⊙ δ̂_q, every sample
    np.testing.assert_array_equal(r.q_c, r.q_meas - f * r.delta_q_hat)
    untouched = f == 0.0
    np.testing.assert_array_equal(r.q_c[untouched], r.q_meas[untouched])


def test_the_controller_acts_on_q_c(corrected):
    """Switching the correction off changes the plant's motion (the PD and the bank read q_c), and
    then q_c = q̃ exactly: the sensor fault goes straight into q_c."""
    cfg, faults, w, _, r, _ = corrected
    off = fd.simulate_fault_diagnosis(dataclasses.replace(cfg, enable_correction=False), faults, actor=w)
    np.testing.assert_array_equal(off.q_c, off.q_meas)
    np.testing.assert_array_equal(off.delta_q_hat[:1], r.delta_q_hat[:1])    # same first sample
    np.testing.assert_array_equal(off.x[0], r.x[0])            # the same initial state, then
    assert np.max(np.abs(off.x - r.x)) > 1e-3                  # q_c enters y = K_p (q* − q_c) − K_d q̇_c


def test_port_dependencies_no_algebraic_loop(corrected):
    """The estimator is direct feedthrough; every path back to the plant passes a sampled state
    (the sensors and the p_e sampler have no feedthrough), so the diagram builds. The bank is
    wired to q_c."""
    _, _, _, loop, r, sim = corrected
    est = loop.estimator
    for i in range(2):
        for o in range(3):
            assert est.HasDirectFeedthrough(i, o)
    for block in (loop.position_sensor, loop.velocity_sensor, loop.p_e_sensor):
        assert not block.HasAnyDirectFeedthrough()
    assert loop.diagram.num_input_ports() == 0
    # the PD and the bank read q_c (8.19)-(8.20), not q̃; the estimator reads q̃ and p_e
    root = sim.get_context()
    at = {sys_: sys_.GetMyContextFromRoot(root) for sys_ in (loop.controller, loop.banks["bank"], est,
                                                             loop.position_sensor, loop.p_e_sensor)}
    q_c = est.GetOutputPort("q_corrected").Eval(at[est])
    q_meas = loop.position_sensor.GetOutputPort("y_meas").Eval(at[loop.position_sensor])
    flags = est.GetOutputPort("flags").Eval(at[est])
    assert np.any(flags == 1.0) and np.min(np.abs(q_c - q_meas)[flags == 1.0]) > 0.026
    np.testing.assert_array_equal(loop.controller.GetInputPort("q").Eval(at[loop.controller]), q_c)
    np.testing.assert_array_equal(loop.banks["bank"].GetInputPort("q_c").Eval(at[loop.banks["bank"]]), q_c)
    np.testing.assert_array_equal(est.GetInputPort("q_meas").Eval(at[est]), q_meas)
    np.testing.assert_array_equal(est.GetInputPort("p_e").Eval(at[est]),
                                  loop.p_e_sensor.GetOutputPort("p_e").Eval(at[loop.p_e_sensor]))
    assert not loop.panda.plant.HasDirectFeedthrough(
        loop.panda.plant.get_actuation_input_port().get_index(), loop.panda.plant.get_state_output_port().get_index())


def test_sampled_tcp_position_equals_drake_frame_with_offset():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dnnism_drake.loops import make_control_plant
    from dnnism_drake.plants.panda import Q_READY, PandaConfig

    q = np.asarray(Q_READY) + np.array([0.3, -0.2, 0.4, 0.1, -0.5, 0.2, 0.9])
    off = [0.05, -0.02, 0.01]
    b = DiagramBuilder()
    src = b.AddSystem(ConstantVectorSource(q))
    pe = b.AddSystem(fd.SampledTcpPosition(1e-3, offset=off))
    b.Connect(src.get_output_port(), pe.get_input_port(0))
    d = b.Build()
    ctx = d.CreateDefaultContext()
    d.ExecuteInitializationEvents(ctx)
    got = pe.GetOutputPort("p_e").Eval(pe.GetMyContextFromRoot(ctx))
    plant = make_control_plant(PandaConfig(collision_geometry=False))
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, q)
    X = plant.GetFrameByName("panda_ee").CalcPoseInWorld(pc)
    np.testing.assert_allclose(got, X.multiply(np.array(off)), rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match="offset"):
        fd.SampledTcpPosition(1e-3, offset=[0.0, 0.0])


def test_config_yaml_errors_and_actor_resolution(tmp_path):
    cfg = fd.FaultDiagnosisLoopConfig(actor="x.npz", enable_correction=False, sensor_threshold_low=[-0.03])
    back = load_config(fd.FaultDiagnosisLoopConfig, data=dump_config(cfg))
    assert back == cfg
    assert load_config(fd.FaultDiagnosisLoopConfig, data="{}").actor == "none"
    with pytest.raises(ConfigError, match="actor"):
        load_config(fd.FaultDiagnosisLoopConfig, data="actor: null")
    for kwargs, field in ((dict(period=2e-3), "period"), (dict(q_step=[0.1]), "q_step"),
                          (dict(actor=""), "actor"), (dict(sensor_threshold_low=[0.1]), "sensor_threshold_low"),
                          (dict(sensor_threshold_high=[0.1, 0.2]), "sensor_threshold_high"),
                          (dict(p_e_offset=[0.0]), "p_e_offset"), (dict(noise_seed=-1), "noise_seed"),
                          (dict(integrator="rk_typo"), "integrator")):
        with pytest.raises(ConfigError, match=field):
            fd.FaultDiagnosisLoopConfig(**kwargs).validate()
    with pytest.raises(ConfigError, match=r"actor='missing\.npz'.*does not exist"):
        fd.build_fault_diagnosis_loop(fd.FaultDiagnosisLoopConfig(actor="missing.npz"), [])
    if not fd.DEFAULT_ACTOR.exists():
        with pytest.raises(ConfigError, match="drl_sensor_fault_actor.npz"):
            fd.resolve_actor("default")
    path = tmp_path / "a.npz"
    save_actor(path, random_actor())
    assert fd.resolve_actor(str(path)).sizes == [10, 64, 64, 7]
    assert fd.resolve_actor(None) is None and fd.resolve_actor("none") is None
    assert fd.actor_path("default") == fd.DEFAULT_ACTOR and fd.actor_path("none") is None
    # a scenario outside the run, a bank with another period, a wrong scenario type
    with pytest.raises(ConfigError, match=r"scenario\[0\]\.onset=1\.5 is outside the run"):
        fd.build_fault_diagnosis_loop(fd.FaultDiagnosisLoopConfig(duration=1.0), chapter8_fault_entries("FE2"))
    with pytest.raises(ConfigError, match=r"scenario\.sensor\.terms\[0\]\.onset=1\.5"):
        fd.build_fault_diagnosis_loop(fd.FaultDiagnosisLoopConfig(duration=1.0), chapter8_fault_scenario("FE2"))
    from dnnism_drake.observers.bank import SosmUioBankConfig

    with pytest.raises(ConfigError, match=r"banks\['slow'\]\.period"):
        fd.build_fault_diagnosis_loop(fd.FaultDiagnosisLoopConfig(), [], banks={"slow": SosmUioBankConfig(period=2e-3)})
    with pytest.raises(ConfigError, match="FaultScenario or a list of FaultEntry"):
        fd.build_fault_diagnosis_loop(fd.FaultDiagnosisLoopConfig(), "FE4")


def test_metric_helpers_on_a_synthetic_run():
    """Each joint on its own window (FE5 onsets), healthy joints from the earliest onset of the kind;
    RMS, flag rates and the P8-9 jump against hand computations."""
    scen = chapter8_fault_scenario("FE5")
    np.testing.assert_array_equal(fd.joint_onsets(scen.sensor), [1.5] + [np.nan] * 6)
    np.testing.assert_array_equal(fd.joint_onsets(scen.acceleration), [1.0] + [np.nan] * 5 + [3.0])
    t = np.arange(4000) * 1e-3
    win = fd.joint_windows(t, fd.joint_onsets(scen.acceleration), 0.5, 3.999)
    assert win[:, 0].sum() == 2500 and win[:, 6].sum() == 500 and win[:, 3].sum() == 2500   # healthy: from 1.0 + 0.5
    assert fd.joint_windows(t, [np.nan] * 7, 0.25, 1.0)[:, 2].sum() == 751                 # no fault at all: from 0
    assert fd.window_starts([np.nan, 2.0], 0.5) == [2.5, 2.5]
    rng = np.random.default_rng(0)
    err = rng.normal(size=(4000, 7))
    rms = fd.windowed_rms(err, win)
    assert rms[6] == pytest.approx(math.sqrt(np.mean(err[3500:, 6] ** 2)), rel=1e-12)
    assert fd.windowed_rms(err, np.zeros(4000, bool)) == [None] * 7
    flags = (err > 1.0).astype(float)
    assert fd.windowed_rate(flags, win)[0] == pytest.approx(np.mean(err[1500:, 0] > 1.0))
    # a synthetic run: δ̂_q − δ_q = 0.01 on joint 1 after its onset, the bank exact but 0.2 on joint 7
    n = t.size
    dq = scen.sensor.values(t)
    dy = scen.acceleration.values(t)
    x = np.zeros((n, 14))
    dq_hat = dq.copy()
    dq_hat[t >= 1.5, 0] += 0.01
    q_c = dq - dq_hat         # = q_c − q (q = 0): the residual sensor error
    dyh = dy.copy()
    dyh[:, 6] += 0.2
    run = fd.FaultDiagnosisRun(t=t, x=x, q_meas=dq, delta_q=dq, delta_y=dy, delta_tau=dy, p_e=None,
                               delta_q_hat=dq_hat, sensor_flags=(np.abs(dq_hat) > 0.026).astype(float), q_c=q_c,
                               banks={"b": {"delta_y_hat": dyh, "flags": (np.abs(dyh) > 0.5).astype(float),
                                            "delta_tau_hat": dyh}}, t_end=float(t[-1]))
    m = fd.diagnosis_metrics(run, scen, "b", sensor_window_start=0.0, accel_window_start=0.5, end=5.0,
                             sensor_thresholds=(np.full(7, -0.026), np.full(7, 0.026)),
                             accel_thresholds=(np.full(7, -0.5), np.full(7, 0.5)))
    assert m["rms_sensor_fault_err"][0] == pytest.approx(0.01, rel=1e-12)
    assert m["rms_sensor_fault_err_full"][0] == pytest.approx(0.01 * math.sqrt(2500 / 4000), rel=1e-9)
    assert m["rms_sensor_fault_err"][1:] == [0.0] * 6
    assert m["sensor_flag_rate"][0] == 1.0 and m["sensor_flag_rate_full"][0] == pytest.approx(2500 / 4000)
    assert m["rms_accel_fault_err"][6] == pytest.approx(0.2, rel=1e-12) and m["rms_accel_fault_err"][0] == 0.0
    assert m["rms_torque_fault_err"][6] == pytest.approx(0.2, rel=1e-12)
    assert m["sensor_window_start"] == [1.5] * 7 and m["accel_window_start"] == [1.5] * 6 + [3.5]
    assert m["sensor_faulty_joints"] == [1] and m["accel_faulty_joints"] == [1, 7]
    assert m["accel_flag_rate"][0] == pytest.approx(m["accel_flag_rate_expected"][0])
    tr = fd.sensor_onset_transient(run, scen, "b", half_width=0.1)
    assert tr["joints"] == [1] and tr["onset"] == [1.5]
    assert tr["q_c_jump"][0] == pytest.approx(-0.01, abs=1e-15)    # the residual error appears at 1.5 s
    assert tr["accel_err_peak"] == [0.0] and tr["accel_err_peak_before"] == [0.0]
