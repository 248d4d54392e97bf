"""SOSM UIO (Sec. 8.3.2): the law (8.25), finite-time convergence, tracking of δ_y (8.28), the
Drake block in a double-integrator loop."""

import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LinearSystem, LogVectorOutput, MatrixGain, ZeroOrderHold

from dnnism_drake.errors import ConfigError
from dnnism_drake.faults import ActuatorFaultInjector, FaultProfile, sinusoid_term, step_term
from dnnism_drake.observers.sosm import SosmUio
from dnnism_drake.observers.sosm_math import SosmUioConfig, SosmUioLaw, sosm_switching, threshold_flags

KP, KD = 31.0, 2.0   # the PD of Sec. 8.4


def run_scalar(delta, *, Ts=1e-3, T=5.0, mode="velocity_fd", timing="applied_before", alpha=100.0, alpha_r=20.0,
               noise=0.0, substeps=2, n=1):
    """The Sec. 8.4 joint model q̈ = y + δ_y(t), y = −K_p q − K_d q̇ held on [t_k, t_k + Ts), q(0) = 0.3,
    integrated with RK4 on Ts/substeps; the observer sees q(t_k) (+ seeded uniform noise)."""
    law = SosmUioLaw(SosmUioConfig(alpha=[alpha], alpha_r=[alpha_r], period=Ts, sigma2_mode=mode, y_timing=timing), n)
    state = law.initial_state()
    x = np.array([np.full(n, 0.3), np.zeros(n)])
    y = np.zeros(n)
    h = Ts / substeps
    rng = np.random.default_rng(0)
    log = []
    for k in range(int(round(T / Ts)) + 1):
        t = k * Ts
        q_meas = x[0] + (rng.uniform(-noise, noise, n) if noise else 0.0)
        y_new = -KP * q_meas - KD * x[1]
        law.step(state, q_meas, x[1], y if timing == "applied_before" else y_new, qddot=y + delta(t))
        log.append(np.concatenate([[t], law.field(state, "v"), delta(t), law.field(state, "sigma1"),
                                   law.field(state, "sigma2")]))
        y = y_new
        f = lambda s, z: np.array([z[1], y + delta(s)])
        for j in range(substeps):
            s = t + j * h
            k1 = f(s, x)
            k2 = f(s + h / 2, x + h / 2 * k1)
            k3 = f(s + h / 2, x + h / 2 * k2)
            k4 = f(s + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    log = np.array(log)
    return dict(t=log[:, 0], v=log[:, 1:1 + n], delta=log[:, 1 + n:1 + 2 * n], s1=log[:, 1 + 2 * n:1 + 3 * n],
                s2=log[:, 1 + 3 * n:])


def rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


SMOOTH = lambda t: np.array([0.5 * math.sin(t)])


def test_switching_law_sign_and_curve():
    # (8.25): positive above the curve σ1 = −σ2|σ2|/(2α_r), negative below, 0 on it
    assert sosm_switching(0.1, 0.0, 100.0, 20.0) == 100.0
    assert sosm_switching(-0.1, 0.0, 100.0, 20.0) == -100.0
    assert sosm_switching(0.0, 1.0, 100.0, 20.0) == 100.0       # σ2 > 0: v below δ_y → v rises
    s2 = 2.0
    assert sosm_switching(-s2 * s2 / 40.0, s2, 100.0, 20.0) == 0.0
    assert sosm_switching(-s2 * s2 / 40.0 - 1e-9, s2, 100.0, 20.0) == -100.0
    np.testing.assert_array_equal(sosm_switching([1.0, -1.0], [0.0, 0.0], [5.0, 7.0], [1.0, 1.0]), [5.0, -7.0])
    np.testing.assert_array_equal(threshold_flags([-0.6, -0.5, 0.0, 0.5, 0.51], -0.5, 0.5), [1, 0, 0, 0, 1])


def test_observer_is_the_exact_sampled_double_integrator():
    """No fault, y held on [t_0, t_1): the observer (8.22) propagates its held input exactly (ZOH),
    so at t_1 it matches the plant, σ1 = σ2 = 0 (to round-off) and δ̂_y = v = 0."""
    Ts = 1e-3
    law = SosmUioLaw(SosmUioConfig(period=Ts), 2)
    state = law.initial_state()
    q, qd, y = np.array([0.3, -1.0]), np.array([0.5, 0.0]), np.array([3.0, -2.0])
    law.step(state, q, qd, np.zeros(2))                 # first sample: initialise
    q1, qd1 = q + Ts * qd + 0.5 * Ts * Ts * y, qd + Ts * y
    law.step(state, q1, qd1, y)                         # y was applied on [t_0, t_1)
    np.testing.assert_allclose(law.field(state, "q_hat"), q1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(law.field(state, "v_hat"), qd1, rtol=0, atol=1e-15)
    assert np.max(np.abs(law.field(state, "sigma1"))) < 1e-12
    assert np.max(np.abs(law.field(state, "sigma2"))) < 1e-9
    assert np.max(np.abs(law.field(state, "v"))) <= 100.0 * Ts   # at most one round-off switch


def test_tracks_a_smooth_fault_with_an_error_of_order_alpha_ts():
    """After the reaching phase the sampled 2-SM leaves a limit cycle in v of size O(α Ts):
    RMS(v − δ_y) over [1, 5] s is 0.066 at Ts = 1 ms (α Ts = 0.1) and doubles with Ts."""
    out = {}
    for Ts in (1e-3, 2e-3):
        r = run_scalar(SMOOTH, Ts=Ts)
        m = r["t"] >= 1.0
        out[Ts] = rms(r["v"][m] - r["delta"][m])
        assert out[Ts] < 100.0 * Ts                                 # below α Ts
        assert np.max(np.abs(r["v"][m] - r["delta"][m])) < 2.0 * 100.0 * Ts
    assert out[2e-3] / out[1e-3] == pytest.approx(2.0, rel=0.2)      # first order in Ts
    # the estimate is of δ_y, not of 0: without the observer the error would be RMS(δ_y) ≈ 0.35
    assert out[1e-3] < 0.25 * 0.5 / math.sqrt(2)


def test_finite_time_convergence_and_second_order_accuracy():
    """A fault jump of 2 rad/s² at t = 0: v cannot reach it before 2/α = 0.02 s (slew limit); the
    law brings (σ1, σ2) into |σ1| ≤ 2α Ts², |σ2| ≤ 2α Ts in finite time (Thm 8.1), and the residual
    set scales as (Ts², Ts) (second-order sliding accuracy)."""
    delta = lambda t: np.array([2.0 + 0.5 * math.sin(t)])
    size = {}
    for Ts in (1e-3, 5e-4):
        r = run_scalar(delta, Ts=Ts, T=1.0)
        outside = (np.abs(r["s1"][:, 0]) > 2 * 100 * Ts * Ts) | (np.abs(r["s2"][:, 0]) > 2 * 100 * Ts)
        t_r = r["t"][np.nonzero(outside)[0].max()]
        assert 2.0 / 100.0 <= t_r < 0.15
        after = r["t"] > 0.2
        size[Ts] = (np.max(np.abs(r["s1"][after])), np.max(np.abs(r["s2"][after])))
        assert abs(r["v"][r["t"] >= 0.2][0, 0] - delta(0.2)[0]) < 2 * 100 * Ts
    assert size[1e-3][0] / size[5e-4][0] == pytest.approx(4.0, rel=0.25)
    assert size[1e-3][1] / size[5e-4][1] == pytest.approx(2.0, rel=0.25)


@pytest.mark.parametrize("mode", ["sigma_fd", "oracle"])
def test_other_sigma2_modes_track_without_noise(mode):
    r = run_scalar(SMOOTH, mode=mode, T=3.0)
    m = r["t"] >= 1.0
    assert rms(r["v"][m] - r["delta"][m]) < 0.1


def test_y_timing_applied_after_matches_when_fed_the_next_y():
    """The same loop, y fed as the past interval's (default) or as the next one's: same estimate."""
    a = run_scalar(SMOOTH, T=1.0)
    b = run_scalar(SMOOTH, T=1.0, timing="applied_after")
    assert np.max(np.abs(a["v"])) > 0.3
    np.testing.assert_allclose(a["v"], b["v"], atol=1e-9)


def test_velocity_fd_is_robust_to_position_noise():
    """Sec. 8.4 noise (uniform ±0.2°): velocity_fd stays near the spec's quick check (0.16 at 1 ms,
    §6.4); differencing σ1 is worse (P8-3)."""
    noise = math.radians(0.2)
    rv = run_scalar(SMOOTH, noise=noise, T=3.0)
    rs = run_scalar(SMOOTH, noise=noise, T=3.0, mode="sigma_fd")
    m = rv["t"] >= 1.0
    e_v, e_s = rms(rv["v"][m] - rv["delta"][m]), rms(rs["v"][m] - rs["delta"][m])
    assert e_v < 0.25 and e_s > 1.3 * e_v


def test_bank_channels_are_independent():
    delta = lambda t: np.array([0.5 * math.sin(t), 0.0, 1.0])
    r = run_scalar(delta, n=3, T=2.0)
    m = r["t"] >= 1.0
    for i in range(3):
        assert rms(r["v"][m, i] - r["delta"][m, i]) < 0.1
    flags = threshold_flags(r["v"][-1], -0.5, 0.5)
    assert flags[1] == 0.0 and flags[2] == 1.0


@pytest.mark.parametrize("kwargs, field", [
    (dict(alpha=[0.0]), "alpha"),
    (dict(alpha_r=[150.0]), "alpha_r"),
    (dict(alpha_r=[-1.0]), "alpha_r"),
    (dict(beta=0.0), "beta"),
    (dict(period=-1e-3), "period"),
    (dict(threshold_low=[0.5], threshold_high=[-0.5]), "threshold_low"),
    (dict(sigma2_mode="levant"), "sigma2_mode"),
    (dict(y_timing="now"), "y_timing"),
    (dict(alpha=[100.0, 100.0]), "alpha"),             # 2 entries for n = 3
])
def test_config_errors_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        SosmUioLaw(SosmUioConfig(**kwargs), 3)


def test_config_from_yaml():
    cfg = yaml_load_typed(schema=SosmUioConfig, data="alpha: [100, 300]\nalpha_r: [20]\nsigma2_mode: oracle\n")
    law = SosmUioLaw(cfg, 2)
    np.testing.assert_array_equal(law.alpha, [100.0, 300.0])
    np.testing.assert_array_equal(law.F, [80.0, 280.0])
    assert SosmUioConfig().period == 1e-3 and SosmUioConfig().alpha == [100.0]


def _double_integrator_loop(delta_profile, Ts=1e-3, oracle=False):
    """q̈ = u_cmd + δ_y(t) (ActuatorFaultInjector on the acceleration), u_cmd = −K_p q − K_d q̇
    through a ZeroOrderHold(Ts); the SOSM UIO observes q, q̇ and y = the held command."""
    b = DiagramBuilder()
    plant = b.AddSystem(LinearSystem(A=np.array([[0.0, 1.0], [0.0, 0.0]]), B=np.array([[0.0], [1.0]]),
                                     C=np.eye(2), D=np.zeros((2, 1))))
    pd = b.AddSystem(MatrixGain(np.array([[-KP, -KD]])))
    zoh = b.AddSystem(ZeroOrderHold(Ts, 1))
    fault = b.AddSystem(ActuatorFaultInjector(delta_profile))
    demux = b.AddSystem(Demultiplexer(2, 1))
    uio = b.AddSystem(SosmUio(SosmUioConfig(period=Ts, sigma2_mode="oracle" if oracle else "velocity_fd"), 1))
    b.Connect(plant.get_output_port(0), pd.get_input_port(0))
    b.Connect(pd.get_output_port(0), zoh.get_input_port(0))
    b.Connect(zoh.get_output_port(0), fault.get_input_port(0))
    b.Connect(fault.GetOutputPort("u_applied"), plant.get_input_port(0))
    b.Connect(plant.get_output_port(0), demux.get_input_port(0))
    b.Connect(demux.get_output_port(0), uio.GetInputPort("q_c"))
    b.Connect(demux.get_output_port(1), uio.GetInputPort("v_c"))
    b.Connect(zoh.get_output_port(0), uio.GetInputPort("y"))
    if oracle:  # the plant's true acceleration is its input
        b.Connect(fault.GetOutputPort("u_applied"), uio.GetInputPort("qddot"))
    log = LogVectorOutput(uio.GetOutputPort("delta_y_hat"), b, publish_period=Ts)
    flog = LogVectorOutput(uio.GetOutputPort("flags"), b, publish_period=Ts)
    return b.Build(), plant, uio, log, flog


def test_block_ports_and_no_feedthrough():
    uio = SosmUio(SosmUioConfig(), 7)
    names = [uio.get_output_port(i).get_name() for i in range(uio.num_output_ports())]
    assert names == ["delta_y_hat", "flags", "sigma", "q_hat", "v_hat"]
    assert uio.GetOutputPort("sigma").size() == 14 and uio.num_input_ports() == 3
    assert not any(uio.HasDirectFeedthrough(i, o) for i in range(3) for o in range(5))
    assert SosmUio(SosmUioConfig(sigma2_mode="oracle"), 2).num_input_ports() == 4
    with pytest.raises(ConfigError, match="n=0"):
        SosmUio(SosmUioConfig(), 0)


@pytest.mark.parametrize("oracle", [False, True])
def test_block_estimates_the_acceleration_fault_in_a_drake_loop(oracle):
    """v → δ_y (8.27)-(8.28) in a continuous double-integrator plant with a sampled PD: a constant
    fault 1 rad/s² from 0.5 s on top of 0.5 sin(t); flags (8.29) fire only after the step."""
    prof = FaultProfile(terms=[sinusoid_term([0.5], 1.0), step_term([1.0], onset=0.5)])
    diagram, plant, uio, log, flog = _double_integrator_loop(prof, oracle=oracle)
    ctx = diagram.CreateDefaultContext()
    diagram.GetSubsystemContext(plant, ctx).SetContinuousState([0.3, 0.0])
    sim = Simulator(diagram, ctx)
    sim.AdvanceTo(2.0)
    d = log.FindLog(sim.get_context())
    t, v = d.sample_times(), d.data()[0]
    delta = prof.values(t)[:, 0]
    m = t >= 0.8
    err = rms(v[m] - delta[m])
    assert err < 0.1, err
    f = flog.FindLog(sim.get_context()).data()[0]
    assert np.all(f[(t > 0.05) & (t < 0.45)] == 0.0) and np.all(f[t >= 0.8] == 1.0)
