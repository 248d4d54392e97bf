"""``duffing-dnn-ism`` (§5.5.1, Fig. 5.3): a short run in the default suite, the full A1 as slow."""

import dataclasses

import numpy as np
import pytest

from dnnism_drake.diagrams import duffing_dnn_ism as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, find_experiment, load_config


def test_registered_and_config_loads():
    exp = find_experiment("duffing-dnn-ism")
    assert exp.config_type is D.DuffingDnnIsmConfig
    cfg = load_config(D.DuffingDnnIsmConfig, data="duration: 2.0\ncontroller: {gain: {rho1: 0.2}}\n")
    assert cfg.duration == 2.0 and cfg.controller.gain.rho1 == 0.2
    assert D.DuffingDnnIsmConfig().duration == 40.0


@pytest.mark.parametrize("yaml, field", [
    ("max_step: 1e-3", "max_step"),
    ("integrator: rk4", "integrator"),
    ("reference_times: [0.0, 20.0, 10.0]\nreference_values: [[1, 0], [0, 0], [1, 0]]", "times"),
    ("controller: {num_states: 14, num_inputs: 7}", "num_inputs"),
    ("controller: {num_states: 4, num_inputs: 2, nominal: !FeedbackLinearizingNominalConfig {kp: 5.0, kd: 5.0}}", "n = 2, m = 1"),
    ("controller: {phi: {learning_rate: 0.0}}", "learning_rate"),
])
def test_bad_configs(yaml, field):
    with pytest.raises(ConfigError, match=field):
        load_config(D.DuffingDnnIsmConfig, data=yaml)


def test_short_run_reaches_phase_2(tmp_path):
    """7.5 s: sigma(t0) = 0, no divergence, t1 reached (about 6.3 s), sigma small by then."""
    cfg = dataclasses.replace(D.DuffingDnnIsmConfig(), duration=7.5, save_every=50)
    res = Results(tmp_path)
    m = D.run(cfg, res, progress=False)
    assert m["sigma_t0"] == 0.0
    assert not m["diverged"] and m["failure"] is None
    assert m["t1"] is not None and 1.0 <= m["t1"] < 7.5
    assert m["max_abs_sigma_5_10"] < 1e-2                          # clipped to [5, 7.5)
    assert m["max_rho_0_20"] <= 0.3
    assert m["max_weight_norm_ratio"] <= 1.0
    for k in ("max_abs_sigma_15_20", "max_abs_e1_15_20", "max_abs_sigma_35_40", "max_abs_e1_35_40"):
        assert m[k] is None                                         # windows outside the run
    assert m["a1"]["complete"] is False and m["a1"]["t1_lt_20"] is True
    assert {p.name for p in res.figures} == {"fig5_3.png", "sigma_log.png", "weights.png"}
    data = np.load(tmp_path / "timeseries.npz")
    assert data["t"].size == 75000 // 50 and data["sigma"].shape[1] == 1


@pytest.mark.slow
def test_full_run_meets_A1(tmp_path):
    """The full 40 s of Fig. 5.3 against A1 (spec-ch5 §4.2, x(0) = [0, 0] pinned by review-ch5)."""
    m = D.run(D.DuffingDnnIsmConfig(), Results(tmp_path), progress=False)
    assert all(v for k, v in m["a1"].items()), m["a1"]
    assert m["max_abs_sigma_15_20"] <= 1e-2 and m["max_abs_sigma_35_40"] <= 1e-2
    assert m["max_abs_e1_15_20"] <= 1e-2 and m["max_abs_e1_35_40"] <= 2e-2
    assert m["max_rho_0_20"] <= 0.3 and m["t1"] < 20.0
    assert m["max_weight_norm_ratio"] <= 1.0


def test_fig_5_4_overlay_in_duffing_smc(tmp_path):
    """duffing-smc overlays the DNN-ISM curve and reports dnn_ism_max_abs_sigma_15_20."""
    from dnnism_drake.diagrams.duffing_smc import DuffingSmcConfig
    from dnnism_drake.diagrams.duffing_smc import run as run_smc

    cfg = DuffingSmcConfig(duration=0.3, rhos=[0.5], window=[0.1, 0.3])
    m = run_smc(cfg, Results(tmp_path), progress=False)
    assert len(m["runs"]) == 1 and np.isnan(m["dnn_ism_max_abs_sigma_15_20"])   # the run ends before 15 s
    assert m["dnn_ism"]["scheme"] == "DNN-ISM" and m["dnn_ism"]["max_abs_sigma_0p1_0p3"] < 0.05
    with np.load(tmp_path / "timeseries_dnn_ism.npz") as z:
        assert z["labels"].tolist() == ["DNN-ISM"] and z["sigma"][0, 0] == 0.0
    with np.load(tmp_path / "timeseries.npz") as z:
        assert z["labels"].tolist() == ["SMC ρ = 0.5"]
    off = run_smc(DuffingSmcConfig(duration=0.05, rhos=[0.5], dnn_ism=False), Results(tmp_path / "b"), progress=False)
    assert "dnn_ism_max_abs_sigma_15_20" not in off


@pytest.mark.slow
def test_fig_5_4_dnn_ism_below_every_smc(tmp_path):
    """A2, last item: the DNN-ISM max |sigma| on [15, 20] is below every SMC max on [6, 20]."""
    from dnnism_drake.diagrams.duffing_smc import DuffingSmcConfig
    from dnnism_drake.diagrams.duffing_smc import run as run_smc

    m = run_smc(DuffingSmcConfig(), Results(tmp_path), progress=False)
    assert m["dnn_ism_below_every_smc"] is True
    assert m["dnn_ism_max_abs_sigma_15_20"] <= 1e-2


def test_slow_log_is_on_the_sample_times():
    """Every ``save_every``-th logged sample holds the full-rate sample of its own time t_slow
    (the library's re-timing; the earlier t − save_every·Ts + Ts was 0.8 ms off)."""
    from dnnism_drake.control.dnn_ism_math import duffing_config

    cfg = dataclasses.replace(D.DuffingDnnIsmConfig(controller=duffing_config()), duration=0.2)
    run = D.simulate(cfg)
    Ts = cfg.controller.period
    idx = np.rint(run.t_slow / Ts).astype(int)
    np.testing.assert_allclose(run.t_slow, idx * Ts, atol=1e-12)
    ok = idx < run.t.size
    assert ok.sum() > 10
    for name in ("u", "sigma"):
        np.testing.assert_array_equal(run.slow[name][ok], run.sig[name][idx[ok]])
