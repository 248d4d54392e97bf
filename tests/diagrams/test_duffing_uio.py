"""``duffing-uio`` (§7.4, Fig. 7.2): a 2 s run of all four observers (model-based, DNN readings
A, B, D) in one diagram checks what holds at that length (T7-1 on [1, 2] s, T7-6, sigma(t0) = 0,
the fault is Delta u of §7.4 and the observers get u without it); the slow test runs the full
20 s and asserts T7-1..T7-6 of spec-ch7-8 §4.1 as measured."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.diagrams import duffing_uio as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config
from dnnism_drake.faults import chapter7_actuator_fault


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp("duffing_uio")
    cfg = dataclasses.replace(D.DuffingUioConfig(), duration=2.0, save_every=1)
    m = D.run(cfg, Results(out), progress=False)
    return cfg, m, dict(np.load(out / "timeseries.npz")), out


def test_short_run_files_keys_and_signals(short):
    cfg, m, ts, out = short
    assert m["failure"] is None and m["steps"] == 20000
    for fig in ("fig7_2", "sigma_log", "dnn_estimate"):
        assert (out / f"{fig}.png").exists()
    for key in ("rms_fault_err_model_1_20", "max_abs_sigma_model", "t1", "t1_trigger", "wall_time_s",
                "max_diff_sigma_ABD", "max_diff_veq_ABD"):
        assert key in m
    for sfx in ("_A", "_B", "_D"):
        for key in D.READING_KEYS:
            assert f"{key}{sfx}" in m and m[f"{key}{sfx}"] is None        # [5, 20] not reached
    t = ts["t"]
    assert t[0] == 0.0 and np.allclose(np.diff(t), 1e-4)
    np.testing.assert_allclose(ts["fault"][:, 0], chapter7_actuator_fault().values(t)[:, 0], atol=1e-15)
    for lab in ("model", "A", "B", "D"):
        assert ts[f"sigma_{lab}"][0, 0] == 0.0                               # sigma(t0) = 0 (P7-4)
        np.testing.assert_array_equal(ts[f"x_hat_{lab}"][0], ts["x"][0])     # x_hat(t0) = x(t0)
    # the PI controller of §7.4 (Drake's PidController), u_k = -3 (x1 - 1.5) - 3 x2 - 2 xi_k with
    # xi = int (x1 - 1.5) dt integrated with the plant (RK2: the trapezoid of the samples to O(Ts^3)
    # per step); u before the fault: what the observers read
    x = ts["x"]
    e1 = x[:, 0] - 1.5
    xi = np.concatenate([[0.0], np.cumsum(0.5e-4 * (e1[:-1] + e1[1:]))])
    np.testing.assert_allclose(ts["u"][:, 0], -3.0 * e1 - 3.0 * x[:, 1] - 2.0 * xi, atol=1e-9)
    assert ts["u"][0, 0] == pytest.approx(4.5)


def test_t7_1_model_based_on_the_short_window(short):
    """T7-1 on [1, 2] s: RMS(Delta u_hat - Delta u) <= 0.015 and max |sigma| <= 1e-3 (sampled ideal SM:
    |sigma| <= Ts (rho + delta_bar + O(Ts)) = 3.3e-5)."""
    _, m, _, _ = short
    assert m["rms_fault_err_model_1_20"] <= 0.015
    assert m["max_abs_sigma_model"] <= 4e-5
    assert m["targets"]["T7-1"] is True


def test_t7_6_sigma_and_veq_identical_across_readings(short):
    """T7-6 (P7-1): sigma, v_eq_hat and the weights of readings A, B, D agree to round-off; x_hat does
    not (reading D: x_hat1 never moves)."""
    _, m, ts, _ = short
    assert m["max_diff_sigma_ABD"] <= 1e-10 and m["max_diff_veq_ABD"] <= 1e-10
    assert m["max_diff_weights_ABD"] <= 1e-10 and m["targets"]["T7-6"] is True
    assert np.max(np.abs(ts["sigma_A"])) > 1e-3                           # a real (practical) SM transient
    np.testing.assert_array_equal(ts["x_hat_D"][:, 0], 0.0)
    assert np.max(np.abs(ts["x_hat_A"] - ts["x"])) < np.max(np.abs(ts["x_hat_D"] - ts["x"]))


def test_config_round_trip_and_errors():
    cfg = D.DuffingUioConfig()
    assert load_config(D.DuffingUioConfig, data=dump_config(cfg)) == cfg
    with pytest.raises(ConfigError, match="onset"):
        dataclasses.replace(cfg, duration=0.5, fault=dataclasses.replace(
            chapter7_actuator_fault(), terms=[dataclasses.replace(chapter7_actuator_fault().terms[0],
                                                                  onset=1.0)])).validate()
    with pytest.raises(ConfigError, match="readings"):
        dataclasses.replace(cfg, readings=["dnn_at_x", "dnn_at_x"]).validate()
    with pytest.raises(ConfigError, match="model_based.model"):
        dataclasses.replace(cfg, model_based=dataclasses.replace(cfg.dnn)).validate()
    with pytest.raises(ConfigError, match="max_step"):
        dataclasses.replace(cfg, max_step=1e-3).validate()


def test_metric_helpers():
    t = np.arange(10) * 0.1
    y = np.array([0, 2, 0, 0, 2, 0, 0, 0, 0, 0], dtype=float)
    assert D.settle_time(t, y, 1.0) == pytest.approx(0.5)
    assert D.settle_time(t, np.zeros(10), 1.0) == 0.0
    assert D.settle_time(t, np.ones(10) * 3, 1.0) is None
    assert D.trigger_time(t, y, 1.0, 0.0, 0.3) == pytest.approx(0.8)      # run from 0.5: 0.5 + 0.3
    assert D.trigger_time(t, y, 1.0, 0.0, 0.0) == 0.0
    assert D.trigger_time(t, y, 1.0, 0.95, 0.0) is None


@pytest.mark.slow
def test_full_run_t7_targets(tmp_path):
    """The full 20 s of §7.4: T7-1..T7-6 of spec §4.1 as measured; D fails T7-5 (P7-1: x_hat1
    frozen), which documents the ambiguity of (7.8)."""
    m = D.run(D.DuffingUioConfig(), Results(tmp_path), progress=False)
    tg = m["targets"]
    assert m["failure"] is None and m["steps"] == 200000
    assert tg["T7-1"] and m["rms_fault_err_model_1_20"] <= 0.015 and m["max_abs_sigma_model"] <= 1e-3
    for sfx in ("_A", "_B", "_D"):
        assert m[f"max_abs_sigma_5_20{sfx}"] <= 1e-2                          # T7-2
        assert m[f"corr_fault_5_20{sfx}"] >= 0.9                              # T7-3
        assert m[f"rms_fault_err_5_20{sfx}"] <= 0.10                          # T7-4
    assert m["rms_state_err_5_20_A"] <= 1e-2 and m["rms_state_err_5_20_B"] <= 1e-2     # T7-5
    assert m["rms_state_err_5_20_D"] > 0.5                                    # T7-5 fails for D, as expected
    assert tg["T7-6"] and m["max_diff_sigma_ABD"] <= 1e-10
    assert m["t1"] is not None and 1.0 < m["t1"] < 20.0 and math.isfinite(m["wall_time_s"])
