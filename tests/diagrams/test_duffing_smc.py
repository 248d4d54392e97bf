"""``duffing-smc`` (§5.5.1, Fig. 5.4): the Drake diagram, its physics, metrics and files.

The full experiment (4 gains x 20 s at Ts = 1e-4 s, about 50 s through Drake) is marked slow.
The default tests check the physics of the full 20 s window on an independent numpy model of
the SAME discrete-time system (sampled relay held over each Ts, Heun steps of Ts, which is what
Drake's fixed-step runge_kutta2 does), after checking that the Drake diagram reproduces that
model to round-off on a shorter horizon.
"""

import json
import math

import numpy as np
import pytest

from dnnism_drake.diagrams.duffing_smc import (EXPERIMENT, DuffingSmcConfig, metric_window, run, simulate_smc,
                                  sliding_gain_bound)
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, apply_overrides, dump_config, load_config

RHOS = (0.15, 0.25, 0.5, 0.75)
TS = 1e-4


def oracle(rho, T, Ts=TS, x0=(0.0, 0.0), x_ref=(1.25, 0.0), A=0.1, w=1.0, eta=1.0):
    """σ_k = (x1 − x1*) + (x2 − x2*), u_k = −ρ sign(σ_k) held on [t_k, t_k+1), Heun step Ts."""
    n = int(round(T / Ts))
    h = (A * np.sin(w * Ts * np.arange(n + 1))).tolist()
    x1, x2 = x0
    S, X1, X2 = [0.0] * n, [0.0] * n, [0.0] * n
    for k in range(n):
        s = (x1 - x_ref[0]) + (x2 - x_ref[1])
        u = -rho if s > 0 else (rho if s < 0 else 0.0)
        S[k], X1[k], X2[k] = s, x1, x2
        a0 = x1 * (1 - x1 * x1) - eta * x2 + u + h[k]
        y1, y2 = x1 + Ts * x2, x2 + Ts * a0
        a1 = y1 * (1 - y1 * y1) - eta * y2 + u + h[k + 1]
        x1, x2 = x1 + 0.5 * Ts * (x2 + y2), x2 + 0.5 * Ts * (a0 + a1)
    return np.arange(n) * Ts, np.array(S), np.stack([X1, X2], axis=1)


def _max_sigma_6_20(t, s):
    m = (t >= 6.0) & (t <= 20.0)
    return float(np.max(np.abs(s[m])))


def test_drake_diagram_reproduces_the_discrete_time_model():
    cfg = DuffingSmcConfig(duration=1.5)
    for rho in (0.5, 0.85):
        log = simulate_smc(cfg, rho)
        t, s, x = oracle(rho, 1.5)
        assert log.t.size == t.size == 15000
        np.testing.assert_allclose(log.t, t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(log.x, x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(log.sigma, s, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(log.u, -rho * np.sign(log.sigma))  # u_k from σ_k, no delay
        assert log.sigma[0] == -1.25  # σ(0) = (0 − 1.25) + 0


def test_fig_5_4_physics_no_gain_below_0_803_slides():
    """Sliding at x1* = 1.25 needs ρ > |x1* − x1*³| + max|h| = 0.703 + 0.1 ≈ 0.803."""
    F = sliding_gain_bound(DuffingSmcConfig())
    assert F == pytest.approx(abs(1.25 - 1.25 ** 3) + 0.1)
    peaks = {}
    for rho in (*RHOS, 0.85):
        t, s, x = oracle(rho, 20.0)
        peaks[rho] = _max_sigma_6_20(t, s)
    for rho in RHOS:  # all four fail (spec-ch5 §4.2 A2: >= 0.05 for ρ <= 0.5, >= 0.01 for 0.75)
        assert peaks[rho] >= (0.05 if rho <= 0.5 else 0.01), (rho, peaks[rho])
    assert peaks[0.15] > peaks[0.25] > peaks[0.5] > peaks[0.75]
    # ρ = 0.85 > F slides. Tolerance from the discretisation: with u held over one period,
    # |Δσ| <= Ts sup|σ'| per sample and σ' = x1 − x1³ + h + u (η_d = 1, C = [1 1]), so once σ
    # changes sign |σ_k| <= Ts (ρ + F) ≈ 1.65e-4; a factor 2 covers F's growth with the small
    # excursion of x1 around x1* and the O(Ts²) terms of the Heun step.
    assert peaks[0.85] <= 2 * TS * (0.85 + F), peaks[0.85]
    assert peaks[0.85] >= 0.5 * TS * (0.85 - F)  # it is a chattering band, not exactly zero


def test_config_defaults_validation_and_yaml():
    cfg = DuffingSmcConfig()
    assert (cfg.duration, cfg.rhos, cfg.x_ref, cfg.period, cfg.plant.x0, cfg.window) == \
        (20.0, [0.15, 0.25, 0.5, 0.75], [1.25, 0.0], 1e-4, [0.0, 0.0], [6.0, 20.0])
    assert load_config(DuffingSmcConfig, data=dump_config(cfg)) == cfg
    for item, name in (("rhos=[0.5, -0.1]", "rhos"), ("rhos=[]", "rhos"), ("period=0", "period"),
                       ("max_step=2e-4", "max_step"), ("integrator=rk4", "integrator"),
                       ("window=[5, 2]", "window"), ("save_every=0", "save_every"), ("C=[1]", "C"),
                       ("plant.eta_d=-1", "eta_d"), ("h_amplitude=.inf", "h_amplitude")):
        with pytest.raises(ConfigError, match=name):
            apply_overrides(DuffingSmcConfig(), [item])
    assert EXPERIMENT.name == "duffing-smc" and EXPERIMENT.config_type is DuffingSmcConfig


def test_short_run_writes_metrics_npz_and_plots(tmp_path):
    cfg = DuffingSmcConfig(duration=0.5, rhos=[0.5, 0.85], window=[0.2, 0.4])
    res = Results(tmp_path)
    metrics = run(cfg, res, progress=False)
    assert metrics["window_s"] == [0.2, 0.4]
    assert [r["rho"] for r in metrics["runs"]] == [0.5, 0.85]
    for r in metrics["runs"]:
        assert r["max_abs_sigma_0p2_0p4"] > 0.5  # still reaching: σ(0) = −1.25
        assert r["max_abs_sigma"] == 1.25
        assert r["chattering_0p2_0p4"] == 0.0  # u = +ρ throughout the reaching phase
    with np.load(tmp_path / "timeseries.npz") as z:
        assert z["sigma"].shape == (2, 500) and z["x1"].shape == (2, 500) and z["t"].shape == (500,)
        np.testing.assert_array_equal(z["rho"], [0.5, 0.85])
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["sigma_window.png", "states.png"]
    # a run that ends before the window: metrics are NaN (null in JSON), not an exception
    metrics = run(DuffingSmcConfig(duration=0.05, rhos=[0.5]), Results(tmp_path / "b"), progress=False)
    assert metrics["window_s"] is None and math.isnan(metrics["runs"][0]["max_abs_sigma_6_20"])
    assert metric_window(DuffingSmcConfig(duration=7.0)) == (6.0, 7.0)


@pytest.mark.slow
def test_full_fig_5_4_reproduction(tmp_path):
    from dnnism_drake.cli import run_experiment

    metrics, res = run_experiment("duffing-smc", out=tmp_path, progress=False)
    table = {r["rho"]: r["max_abs_sigma_6_20"] for r in metrics["runs"]}
    assert sorted(table) == list(RHOS)
    for rho in RHOS:
        t, s, _ = oracle(rho, 20.0)
        assert table[rho] == pytest.approx(_max_sigma_6_20(t, s), rel=1e-9)
        assert table[rho] >= 0.01
    assert json.loads((tmp_path / "metrics.json").read_text())["runs"][0]["rho"] == 0.15
    metrics, _ = run_experiment("duffing-smc", out=tmp_path / "rho085", overrides=["rhos=[0.85]"], progress=False)
    assert metrics["runs"][0]["max_abs_sigma_6_20"] <= 2 * TS * (0.85 + sliding_gain_bound(DuffingSmcConfig()))


def test_an_extra_curve_can_be_overlaid(tmp_path):
    """The hook for the DNN-ISM overlay: any sampled controller through simulate(), its log in
    report(extra=...) and its own metric window."""
    from dnnism_drake.diagrams.duffing_smc import report, run_metrics, simulate
    from dnnism_drake.control.smc import SmcBaseline

    cfg = DuffingSmcConfig(duration=0.3, rhos=[0.5], window=[0.1, 0.3])
    smc = [simulate_smc(cfg, 0.5)]
    other = simulate(cfg, lambda b: b.AddSystem(SmcBaseline([[2.0, 1.0]], 1.0, cfg.period)), label="other")
    metrics = report(cfg, smc, Results(tmp_path), extra=[other])
    assert len(metrics["runs"]) == 1
    extra = run_metrics(cfg, other, window=[0.2, 0.3])
    assert set(extra) >= {"max_abs_sigma_0p2_0p3", "rms_sigma_0p2_0p3"}
    np.testing.assert_allclose(other.sigma, 2.0 * (other.x[:, 0] - 1.25) + other.x[:, 1], atol=1e-15)
    with np.load(tmp_path / "timeseries.npz") as z:
        assert z["labels"].tolist() == ["SMC ρ = 0.5", "other"] and z["sigma"].shape == (2, 300)
