"""Super-twisting (STA) law, config and LeafSystem; the boundary-layer SMC block.

Physics: on σ' = u + d with |d'| ≤ L the sampled STA with the standard gains reaches a
2-sliding mode whose accuracy is |σ| = O(Ts²) (halving Ts quarters max |σ|), and its integral
term v converges to −d (the equivalent control).
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.control.smc import SmcBaseline
from dnnism_drake.control.super_twisting import SuperTwistingController
from dnnism_drake.control.super_twisting_math import (SuperTwistingConfig, duffing_sta_config, standard_gains,
                                                      sta_output, sta_step)
from dnnism_drake.errors import ConfigError, SimulationError
from dnnism_drake.experiments import apply_overrides, dump_config, load_config


def test_standard_gains_and_one_step_by_hand():
    k1, k2 = standard_gains(0.25)
    np.testing.assert_allclose([k1[0], k2[0]], [0.75, 0.275], rtol=0, atol=1e-15)
    k1, k2 = standard_gains([1.0, 4.0])
    np.testing.assert_allclose(k1, [1.5, 3.0]) and np.testing.assert_allclose(k2, [1.1, 4.4])
    with pytest.raises(ConfigError, match="L"):
        standard_gains(-1.0)
    # σ = 0.25, v = 0.1, k1 = 2, k2 = 3, Ts = 0.01: u = −2·0.5 + 0.1, v+ = 0.1 − 0.03
    u, v = sta_step([0.25], [0.1], 2.0, 3.0, 0.01)
    np.testing.assert_allclose([u[0], v[0]], [-0.9, 0.07], rtol=0, atol=1e-15)
    u, v = sta_step([-0.04, 0.0], [0.0, 0.5], [1.0, 1.0], [2.0, 2.0], 0.1)
    np.testing.assert_allclose(u, [0.2, 0.5], atol=1e-15)   # sign(0) = 0: u = v, v kept
    np.testing.assert_allclose(v, [0.2, 0.5], atol=1e-15)
    np.testing.assert_allclose(sta_output([9.0], [0.0], 1.0), [-3.0])


def _sta_loop(Ts, T=10.0, L=1.0, sigma0=0.5):
    """σ' = u + d, d = sin t (|d'| ≤ 1 = L), u held over Ts, σ integrated exactly."""
    k1, k2 = standard_gains(L)
    n = int(round(T / Ts))
    t = np.arange(n + 1) * Ts
    D = -np.cos(t)  # ∫ sin
    s, v = np.array([sigma0]), np.zeros(1)
    S, V = np.empty(n), np.empty(n)
    for k in range(n):
        S[k], V[k] = s[0], v[0]
        u, v = sta_step(s, v, k1, k2, Ts)
        s = s + Ts * u + (D[k + 1] - D[k])
    return t[:n], S, V


def test_sta_2_sliding_accuracy_is_order_ts_squared_and_v_estimates_minus_d():
    peaks = {}
    for Ts in (2e-3, 1e-3, 5e-4):
        t, S, V = _sta_loop(Ts)
        m = t >= 5.0
        peaks[Ts] = float(np.max(np.abs(S[m])))
        # v → −d: the equivalent control, to O(Ts)
        assert np.max(np.abs(V[m] + np.sin(t[m]))) <= 20 * Ts
        assert abs(S[0]) == 0.5 and np.all(np.isfinite(S))
    r1, r2 = peaks[2e-3] / peaks[1e-3], peaks[1e-3] / peaks[5e-4]
    assert 2.8 <= r1 <= 5.7 and 2.8 <= r2 <= 5.7, (peaks, r1, r2)   # ~4: |σ| = O(Ts²)
    assert peaks[1e-3] <= 20 * 1.0 * 1e-3 ** 2, peaks  # μ L Ts² with a measured μ of a few
    # the relay with the same budget ρ = L only reaches a band |σ| ~ Ts (ρ + ...) -- and it
    # cannot slide here at all since |d| = 1 > ρ; the STA does, by its integral term.


def test_sta_with_too_small_gains_fails():
    """k2 < L cannot follow d' = cos t: the test distinguishes a working gain from a broken one."""
    Ts, n = 1e-3, 10000
    k1, k2 = 1.5, 0.3  # k2 < |d'| max = 1
    t = np.arange(n + 1) * Ts
    s, v, S = np.zeros(1), np.zeros(1), []
    for k in range(n):
        u, v = sta_step(s, v, k1, k2, Ts)
        s = s + Ts * u + (np.cos(t[k]) - np.cos(t[k + 1]))
        S.append(s[0])
    assert np.max(np.abs(S[5000:])) > 1e-2


@pytest.mark.parametrize("changes, name", [
    (dict(gains="fast"), "gains"), (dict(input_mode="x"), "input_mode"), (dict(period=0.0), "period"),
    (dict(period=math.nan), "period"), (dict(L=[]), "L"), (dict(L=[-1.0]), "L"), (dict(L=[1.0, 2.0]), "L"),
    (dict(gains="user", k1=[], k2=[1.0]), "k1"), (dict(gains="user", k1=[1.0], k2=[0.0]), "k2"),
    (dict(C=[]), "C"), (dict(C=[[1.0], [1.0]]), "C"), (dict(C=[[1.0, math.inf]]), "C"),
    (dict(input_mode="sigma", num_channels=0), "num_channels"), (dict(v0=[0.0, 1.0]), "v0"),
])
def test_config_validation_names_the_field(changes, name):
    cfg = SuperTwistingConfig(L=[1.0], period=1e-3, C=[[1.0, 1.0]])
    cfg.validate()
    for key, value in changes.items():
        setattr(cfg, key, value)
    with pytest.raises(ConfigError, match=rf"SuperTwistingConfig[.:] ?{name}"):
        cfg.validate()


def test_config_yaml_and_presets():
    cfg = duffing_sta_config()
    assert load_config(SuperTwistingConfig, data=dump_config(cfg)) == cfg
    k1, k2 = cfg.resolved_gains()
    np.testing.assert_allclose([k1[0], k2[0]], [0.75, 0.275])
    with pytest.raises(ConfigError, match="period"):
        apply_overrides(SuperTwistingConfig(L=[1.0], C=[[1.0]]), ["period=-1"]).validate()
    user = SuperTwistingConfig(gains="user", k1=[1.0, 2.0], k2=[3.0], period=1e-3, input_mode="sigma",
                               num_channels=2)
    user.validate()
    np.testing.assert_allclose(np.stack(user.resolved_gains()), [[1.0, 2.0], [3.0, 3.0]])


def _advance(system, inputs, T):
    b = DiagramBuilder()
    s = b.AddSystem(system)
    for port, value in inputs.items():
        src = b.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        b.Connect(src.get_output_port(), s.GetInputPort(port))
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(T)
    return s, s.GetMyContextFromRoot(sim.get_context())


def test_leaf_system_ports_no_feedthrough_and_the_recursion():
    cfg = SuperTwistingConfig(L=[1.0], period=0.01, C=[[1.0, 2.0]], v0=[0.05])
    sta = SuperTwistingController(cfg)
    assert [sta.get_input_port(i).get_name() for i in range(sta.num_input_ports())] == ["x", "x_ref"]
    assert [sta.get_output_port(i).get_name() for i in range(sta.num_output_ports())] == ["u", "sigma", "v"]
    assert not any(sta.HasDirectFeedthrough(i, j) for i in range(2) for j in range(3))
    ctx = sta.CreateDefaultContext()
    assert sta.GetOutputPort("u").Eval(ctx)[0] == 0.0 and sta.GetOutputPort("v").Eval(ctx)[0] == 0.05
    # constant σ = (0.5 − 0.1) + 2 (0 − 0) = 0.4; after the samples at 0, 0.01, ..., 0.09 (10 updates)
    sta, ctx = _advance(sta, {"x": [0.5, 0.0], "x_ref": [0.1, 0.0]}, 0.095)
    k1, k2 = 1.5, 1.1
    assert sta.GetOutputPort("sigma").Eval(ctx)[0] == pytest.approx(0.4, abs=1e-15)
    assert sta.GetOutputPort("v").Eval(ctx)[0] == pytest.approx(0.05 - 10 * 0.01 * k2, abs=1e-14)
    assert sta.GetOutputPort("u").Eval(ctx)[0] == pytest.approx(-k1 * math.sqrt(0.4) + 0.05 - 9 * 0.01 * k2,
                                                                abs=1e-14)


def test_sigma_input_mode_two_channels():
    cfg = SuperTwistingConfig(gains="user", k1=[1.0, 2.0], k2=[1.0, 3.0], period=0.1, input_mode="sigma",
                              num_channels=2)
    sta = SuperTwistingController(cfg, name="sta2")
    assert sta.num_input_ports() == 1 and sta.get_input_port(0).get_name() == "sigma"
    assert not sta.HasDirectFeedthrough(0, 0)
    sta, ctx = _advance(sta, {"sigma": [0.25, -4.0]}, 0.05)  # one update
    np.testing.assert_allclose(sta.GetOutputPort("u").Eval(ctx), [-0.5, 4.0], atol=1e-15)
    np.testing.assert_allclose(sta.GetOutputPort("v").Eval(ctx), [-0.1, 0.3], atol=1e-15)


def test_nan_input_raises_simulation_error_with_the_name():
    cfg = SuperTwistingConfig(L=[1.0], period=0.01, input_mode="sigma")
    with pytest.raises(SimulationError, match="sta_nan"):
        _advance(SuperTwistingController(cfg, name="sta_nan"), {"sigma": [math.nan]}, 0.005)


def test_boundary_layer_law_of_the_first_order_block():
    """SmcBaseline(law="boundary_layer"): u = −ρ σ/(|σ| + ε) (5.70), same ports and timing as the relay."""
    base = dict(C=[[1.0, 1.0]], rho=0.25, period=1e-3, law="boundary_layer", eps_bl=1e-3)
    for kwargs, name in ((dict(rho=0.0), "rho"), (dict(eps_bl=-1.0), "eps_bl"), (dict(eps_bl=None), "eps_bl"),
                         (dict(period=0.0), "period"), (dict(C=[[1.0], [1.0]]), "C"), (dict(law="tanh"), "law"),
                         (dict(rho=[0.1, 0.2]), "rho")):
        with pytest.raises(ConfigError, match=rf"SmcBaseline: {name}"):
            SmcBaseline(**(base | kwargs))
    with pytest.raises(ConfigError, match="SmcBaseline: eps_bl"):
        SmcBaseline([1.0, 1.0], 0.25, 0.01, eps_bl=0.1)          # eps_bl without the boundary layer
    bl = SmcBaseline([1.0, 1.0], 0.25, 0.01, law="boundary_layer", eps_bl=0.1)
    assert not any(bl.HasDirectFeedthrough(i, j) for i in range(2) for j in range(2))
    bl, ctx = _advance(bl, {"x": [0.5, -0.2], "x_ref": [0.0, 0.0]}, 0.005)
    assert bl.GetOutputPort("sigma").Eval(ctx)[0] == pytest.approx(0.3)
    assert bl.GetOutputPort("u").Eval(ctx)[0] == pytest.approx(-0.25 * 0.3 / 0.4, abs=1e-15)  # (5.70)
    relay = SmcBaseline([1.0, 1.0], 0.25, 0.01)
    relay, ctx = _advance(relay, {"x": [0.5, -0.2], "x_ref": [0.0, 0.0]}, 0.005)
    assert relay.GetOutputPort("u").Eval(ctx)[0] == -0.25
