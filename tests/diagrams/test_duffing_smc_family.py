"""``duffing-smc-family``: relay, boundary-layer and super-twisting SMC vs DNN-ISM on the §5.5.1 loop.

Default tests: the Drake loop with the STA reproduces an independent numpy model of the same
discrete-time system (STA sampled, Heun steps of Ts, as duffing-smc's oracle), the physics on
8 s (the STA slides by ~5 s, the relay with the same budget does not), the metrics' keys and
files on a short run. The full 20 s run (about 2 min) is marked slow.
"""

import math

import numpy as np
import pytest

from dnnism_drake.diagrams.duffing_smc_family import (CONTROLLERS, EXPERIMENT, METRIC_NAMES,
                                                      DuffingSmcFamilyConfig, controller_metrics, run,
                                                      simulate_controller)
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, apply_overrides, dump_config, load_config

TS = 1e-4


def sta_oracle(T, L=0.25, Ts=TS, x_ref=(1.25, 0.0), A=0.1, eta=1.0):
    """σ_k = (x1 − x1*) + x2, u_k = −1.5√L |σ_k|^{1/2} sign σ_k + v_k,
    v_{k+1} = v_k − 1.1 L Ts sign σ_k; Heun steps of Ts."""
    n = int(round(T / Ts))
    h = (A * np.sin(Ts * np.arange(n + 1))).tolist()
    k1, k2 = 1.5 * math.sqrt(L), 1.1 * L
    x1 = x2 = v = 0.0
    S, U, X = np.empty(n), np.empty(n), np.empty((n, 2))
    for k in range(n):
        s = (x1 - x_ref[0]) + (x2 - x_ref[1])
        sg = 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
        u = -k1 * math.sqrt(abs(s)) * sg + v
        v -= Ts * k2 * sg
        S[k], U[k], X[k] = s, u, (x1, x2)
        a0 = x1 * (1 - x1 * x1) - eta * x2 + u + h[k]
        y1, y2 = x1 + Ts * x2, x2 + Ts * a0
        a1 = y1 * (1 - y1 * y1) - eta * y2 + u + h[k + 1]
        x1, x2 = x1 + 0.5 * Ts * (x2 + y2), x2 + 0.5 * Ts * (a0 + a1)
    return np.arange(n) * Ts, S, U, X


def test_drake_sta_loop_reproduces_the_discrete_time_model():
    cfg = DuffingSmcFamilyConfig(duration=0.6)
    log = simulate_controller(cfg, "super_twisting")
    t, s, u, x = sta_oracle(0.6)
    assert log.t.size == t.size == 6000
    np.testing.assert_allclose(log.x, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.sigma, s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.u, u, rtol=0, atol=1e-12)
    assert log.params == {"L": 0.25, "k1": 0.75, "k2": pytest.approx(0.275)}


def test_physics_on_8_s_sta_slides_the_relay_with_the_same_budget_does_not(tmp_path):
    cfg = DuffingSmcFamilyConfig(duration=8.0, controllers=["smc", "super_twisting"])
    m = run(cfg, Results(tmp_path), progress=False)
    assert m["window_s"] == [6.0, 8.0]
    smc, sta = m["max_abs_sigma_6_20_smc"], m["max_abs_sigma_6_20_super_twisting"]
    assert smc > 0.05  # ρ = 0.25 < the sliding bound 0.803: no sliding mode
    # 2-sliding of the sampled STA: |σ| = O(Ts²); 1e-6 is 100 Ts² (measured ≈ 7e-9)
    assert sta < 1e-6, sta
    assert m["ratio_max_abs_sigma_6_20_smc_over_super_twisting"] >= 100
    # the STA pays with |u| > ρ: its integral term supplies −d = −(x1 − x1³) − h ≈ 0.70 ± 0.1
    assert m["max_abs_u_smc"] == 0.25 and m["max_abs_u_super_twisting"] > 0.5
    rows = {r["figure"]: r for r in EXPERIMENT.summarize(m)}
    assert rows["max |σ| on [6, 20] s, super-twisting"]["pass"] is True
    assert rows["max |σ| on [6, 20] s, SMC (relay)"]["value"] == smc
    with np.load(tmp_path / "timeseries.npz") as z:
        u_sta = z["u"][1]
        t = z["t"]
        w = t >= 6.0
        x1 = z["x1"][1][w]
        np.testing.assert_allclose(u_sta[w], -(x1 - x1 ** 3) - 0.1 * np.sin(t[w]), atol=5e-3)  # u → u_eq = −d


def test_all_controllers_short_run_keys_files_and_definitions(tmp_path):
    cfg = DuffingSmcFamilyConfig(duration=0.3, window=[0.1, 0.3])
    m = run(cfg, Results(tmp_path), progress=False)
    assert m["controllers"] == list(CONTROLLERS)
    for c in CONTROLLERS:
        for name in ("max_abs_sigma_0p1_0p3", "rms_e1_0p1_0p3", "chattering_0p1_0p3", "control_total_variation",
                     "control_energy", "max_abs_u"):
            assert math.isfinite(m[f"{name}_{c}"]), (name, c)
    assert "max_abs_sigma_ism_0p1_0p3_dnn_ism" in m
    # definitions: the relay holds u = +ρ while σ < 0 (reaching): no variation, energy ρ² T
    assert m["control_total_variation_smc"] == 0.0  # u_k = +ρ from the first sample on
    assert m["control_energy_smc"] == pytest.approx(0.25 ** 2 * 0.3, rel=1e-9)
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["sigma.png", "u.png"]
    with np.load(tmp_path / "timeseries.npz") as z:
        assert z["sigma"].shape == (4, 300)


def test_metrics_of_a_known_log():
    from dnnism_drake.diagrams.duffing_smc import RunLog

    cfg = DuffingSmcFamilyConfig(duration=1.0, window=[0.0, 1.0], period=0.25, max_step=0.25)
    t = np.arange(4) * 0.25
    x = np.array([[1.25, 0.0], [1.5, 0.5], [1.25, -0.25], [1.0, 0.0]])
    log = RunLog("k", t, x, sigma=np.zeros(4), u=np.array([1.0, -1.0, 2.0, 2.0]), wall_time_s=0.0)
    out = controller_metrics(cfg, log)
    assert out["max_abs_sigma_0_1"] == 0.75  # σ0 = C (x − x*) from x, not the log's σ
    assert out["control_total_variation"] == 5.0
    assert out["control_energy"] == pytest.approx(0.25 * 10.0)
    assert out["rms_e1_0_1"] == pytest.approx(math.sqrt((0 + 0.0625 + 0 + 0.0625) / 4))
    assert set(out) == {f"{n}".replace("6_20", "0_1") for n in METRIC_NAMES}


def test_config_defaults_validation_and_yaml():
    cfg = DuffingSmcFamilyConfig()
    assert (cfg.duration, cfg.rho, cfg.sta_L, cfg.period, cfg.window) == (20.0, 0.25, 0.25, 1e-4, [6.0, 20.0])
    assert load_config(DuffingSmcFamilyConfig, data=dump_config(cfg)) == cfg
    for item, name in (("controllers=[pid]", "controllers"), ("controllers=[]", "controllers"),
                       ("rho=0", "rho"), ("eps_bl=-1", "eps_bl"), ("sta_L=0", "sta_L"), ("period=0", "period"),
                       ("max_step=2e-4", "max_step"), ("duration=0", "duration")):
        with pytest.raises(ConfigError, match=name):
            apply_overrides(DuffingSmcFamilyConfig(), [item])
    assert EXPERIMENT.name == "duffing-smc-family" and EXPERIMENT.config_type is DuffingSmcFamilyConfig


@pytest.mark.slow
def test_full_length_targets(tmp_path):
    """The issue's target: STA max |σ| on [6, 20] s at least 100x below the relay's 0.216."""
    m = run(DuffingSmcFamilyConfig(), Results(tmp_path), progress=False)
    smc = m["max_abs_sigma_6_20_smc"]
    assert smc == pytest.approx(0.216, abs=5e-4)  # Fig. 5.4's ρ = 0.25 curve, as duffing-smc
    assert m["max_abs_sigma_6_20_super_twisting"] <= smc / 100
    assert m["max_abs_sigma_6_20_super_twisting"] <= 1e-6
    assert m["max_abs_sigma_6_20_boundary_layer"] == pytest.approx(smc, rel=0.01)  # |u| <= ρ < 0.803 too
    assert m["max_abs_sigma_6_20_dnn_ism"] < smc  # the DNN-ISM also beats the relay
    assert m["control_total_variation_boundary_layer"] < m["control_total_variation_smc"]
