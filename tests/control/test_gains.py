"""Discontinuous gain (5.60) and the phase supervisor (t1 with arming and dwell)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dnnism_drake.control.gains import DiscontinuousGain, PhaseSupervisor
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig, gain_step, supervisor_step
from dnnism_drake.errors import ConfigError


def test_gain_adaptation_is_monotone_and_capped():
    rng = np.random.default_rng(1)
    r1, r2 = 0.11, 0.01
    caps = (0.5, 0.05)
    prev = (r1, r2)
    for _ in range(5000):
        r1, r2 = gain_step(r1, r2, rng.uniform(0, 5), rng.uniform(0, 10), 1e-2, c2_norm=1.0, gamma_hi=1.0,
                           a1=0.1, a2=0.1, rho1_bar=caps[0], rho2_bar=caps[1])
        assert r1 >= prev[0] and r2 >= prev[1]
        assert r1 <= caps[0] and r2 <= caps[1]
        prev = (r1, r2)
    assert (r1, r2) == caps


def test_gain_rates_match_5_60():
    r1, r2 = gain_step(1.0, 2.0, 0.5, 3.0, 0.1, c2_norm=2.0, gamma_hi=5.0, a1=0.1, a2=0.2,
                       rho1_bar=100.0, rho2_bar=100.0)
    assert r1 == pytest.approx(1.0 + 0.1 * (2.0 * 5.0 + 0.1) * 0.5)
    assert r2 == pytest.approx(2.0 + 0.1 * (2.0 * 5.0 * 3.0 + 0.2) * 0.5)


def _run_supervisor(sigmas, Ts, **kw):
    phase, below, since, t1 = 1.0, 0.0, 0.0, None
    for k, s in enumerate(sigmas):
        t = k * Ts
        phase, below, since, sw = supervisor_step(phase, below, since, t, 0.0, s, **kw)
        if sw:
            assert t1 is None, "switch is one-way and happens once"
            t1 = t
    return phase, t1


def test_no_switch_at_t0_and_dwell():
    Ts = 1e-2
    kw = dict(varsigma=1e-3, t_arm=1.0, t_dwell=0.5)
    # sigma(t0) = 0 < varsigma, then a transient above the threshold, then small
    sig = [0.0] + [0.1] * 99 + [1e-4] * 200
    phase, t1 = _run_supervisor(sig, Ts, **kw)
    assert phase == 2.0 and t1 == pytest.approx(1.0 + 0.5)
    # arming alone: small from t0, switches exactly at t_arm (dwell already satisfied)
    phase, t1 = _run_supervisor([0.0] + [1e-4] * 300, Ts, **kw)
    assert t1 == pytest.approx(1.0)
    # a break of the run resets the dwell
    sig = [0.0] + [0.1] * 99 + [1e-4] * 30 + [0.1] + [1e-4] * 100
    _, t1 = _run_supervisor(sig, Ts, **kw)
    assert t1 == pytest.approx(1.31 + 0.5)
    # literal rule after arming
    _, t1 = _run_supervisor([0.0] + [0.1] * 99 + [1e-4] * 10, Ts, varsigma=1e-3, t_arm=0.5, t_dwell=0.0)
    assert t1 == pytest.approx(1.0)
    # disabled: never
    phase, t1 = _run_supervisor([1e-4] * 300, Ts, enabled=False, **kw)
    assert phase == 1.0 and t1 is None


def test_supervisor_and_gain_blocks():
    Ts = 1e-3
    b = DiagramBuilder()
    sup = b.AddSystem(PhaseSupervisor(SupervisorConfig(t_arm=0.01, t_dwell=0.005), num_inputs=2, period=Ts))
    gain = b.AddSystem(DiscontinuousGain(GainConfig(rho1=0.2, rho2=0.1, gamma_hi=1.0), C2=np.eye(2), period=Ts))
    sigma = b.AddSystem(ConstantVectorSource(np.array([1e-4, 0.0])))
    un = b.AddSystem(ConstantVectorSource(np.array([3.0, 4.0])))
    b.Connect(sigma.get_output_port(), sup.GetInputPort("sigma"))
    b.Connect(sigma.get_output_port(), gain.GetInputPort("sigma"))
    b.Connect(un.get_output_port(), gain.GetInputPort("u_n"))
    b.Connect(sup.GetOutputPort("phase"), gain.GetInputPort("phase"))
    lp = LogVectorOutput(sup.GetOutputPort("phase"), b, Ts)
    lr = LogVectorOutput(gain.GetOutputPort("rho_hat"), b, Ts)
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.05)
    ctx = sim.get_context()
    phase = lp.FindLog(ctx).data()[0]
    rho_hat = lr.FindLog(ctx).data()
    k1 = int(np.argmax(phase > 1.5))
    assert phase[:k1].max() == 1.0 and phase[k1:].min() == 2.0
    assert sup.GetOutputPort("t1").Eval(sup.GetMyContextFromRoot(ctx))[0] == pytest.approx(0.01)
    assert np.all(np.diff(rho_hat, axis=1) >= 0) and rho_hat[0, -1] > 0.2   # grows only in phase 2
    np.testing.assert_array_equal(rho_hat[:, :k1], [[0.2] * k1, [0.1] * k1])
    rho = gain.GetOutputPort("rho").Eval(gain.GetMyContextFromRoot(ctx))[0]
    assert rho == pytest.approx(rho_hat[0, -1] + 5.0 * rho_hat[1, -1], rel=1e-3)
    assert not sup.HasAnyDirectFeedthrough()
    assert not gain.HasDirectFeedthrough(gain.GetInputPort("sigma").get_index(), gain.GetOutputPort("rho").get_index())


@pytest.mark.parametrize("kw, field", [(dict(rho1=0.0), "rho1"), (dict(rho2=-1.0), "rho2"), (dict(a1=0.0), "a1"),
                                       (dict(gamma_hi=-1.0), "gamma_hi"), (dict(rho1_bar=0.05), "caps")])
def test_gain_config_errors(kw, field):
    with pytest.raises(ConfigError, match=field):
        GainConfig(**{**dict(rho1=0.1, rho2=0.01, gamma_hi=1.0), **kw}).validate()


def test_supervisor_config_errors():
    with pytest.raises(ConfigError, match="varsigma"):
        SupervisorConfig(varsigma=0.0).validate()
    with pytest.raises(ConfigError, match="t_dwell"):
        SupervisorConfig(t_dwell=-1.0).validate()
