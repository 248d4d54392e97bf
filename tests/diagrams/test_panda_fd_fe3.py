"""``panda-fd-fe3`` (§8.4 FE3, Fig. 8.4, Table 8.2): a 1.5 s run of the three readings (π with α
raised, π with α = 100, no-π) checks the loop's physics (δ_τ = M(q) δ_y with the true q, the
0.2° uniform position noise, δ_y of (8.31)), the isolation (healthy flags off, faulty flags on as
often as |δ_y| exceeds the threshold), and the tracking on the measured level; the slow test runs
the full 5 s and asserts A8-1 / A8-2 of spec-ch7-8 §4.2 as measured."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_fd_fe3 as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config

FAULTY = [0, 2, 3, 5]      # 0-based joints 1, 3, 4, 6
HEALTHY = [1, 4, 6]


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp("panda_fd_fe3")
    cfg = dataclasses.replace(D.PandaFdFe3Config(), duration=1.5, save_every=1)
    m = D.run(cfg, Results(out), progress=False)
    return cfg, m, dict(np.load(out / "timeseries.npz")), out


def test_files_keys_and_bookkeeping(short):
    cfg, m, ts, out = short
    assert m["failure"] is None and m["steps"] == 1500 and m["window"] == [0.5, 1.5]
    for fig in ("fig8_4_pi", "fig8_4_no_pi", "flags_pi", "flags_no_pi"):
        assert (out / f"{fig}.png").exists()
    for sfx in ("", "_pi_alpha100", "_no_pi"):
        for key in D.READING_KEYS:
            assert f"{key}{sfx}" in m, key + sfx
        assert len(m[f"rms_accel_fault_err{sfx}"]) == 7 and len(m[f"flag_rate_faulty{sfx}"]) == 4
        assert len(m[f"false_flag_rate_healthy{sfx}"]) == 3
    assert m["table_8_2_rms"] == [0.2107, 0.2698, 0.5392, 0.2234]
    np.testing.assert_allclose(m["rms_ratio_to_table"],
                               np.array(m["rms_accel_fault_err"])[FAULTY] / np.array(m["table_8_2_rms"]))
    # α raised only where the π fault slews faster than F = α − α_r = 80 allows (P8-1)
    np.testing.assert_allclose(m["alpha"], [100, 100, 20 + 70 * math.pi, 100, 100, 20 + 32 * math.pi, 100])
    assert m["alpha_pi_alpha100"] == [100.0] * 7 and m["alpha_no_pi"] == [100.0] * 7
    np.testing.assert_allclose(m["slew_rate_bound_no_pi"], [24, 0, 70, 6, 0, 32, 0])


def test_the_loop_physics(short):
    """δ_y(t_k) is (8.31) in both readings; the injected torque is M(q(t_k)) δ_y(t_k) with the
    TRUE q and the plant's own mass matrix (8.13), P8-11; the position samples are q(t_k) + ν_k
    with ν uniform in ±0.2° (std a/√3), the velocity samples are noiseless."""
    from dnnism_drake.loops import make_control_plant
    from dnnism_drake.plants.panda import PandaConfig

    _, _, ts, _ = short
    for variant, k in (("pi", math.pi), ("no_pi", 1.0)):
        t, x = ts[f"t_{variant}"], ts[f"x_{variant}"]
        expect = np.zeros((t.size, 7))
        for j, a, w in ((0, 4, 6), (2, 7, 10), (3, 3, 2), (5, 8, 4)):
            expect[:, j] = a * np.sin(w * k * t)
        np.testing.assert_allclose(ts[f"delta_y_{variant}"], expect, rtol=0, atol=1e-12)
        model = make_control_plant(PandaConfig(collision_geometry=False, effort_limits=False))
        ctx = model.CreateDefaultContext()
        for i in range(0, t.size, 97):
            model.SetPositions(ctx, x[i, :7])
            np.testing.assert_allclose(ts[f"delta_tau_{variant}"][i], model.CalcMassMatrix(ctx) @ expect[i],
                                       rtol=0, atol=1e-9)
        nu = ts[f"q_c_{variant}"] - x[:, :7]
        a = math.radians(0.2)
        assert np.max(np.abs(nu)) <= a + 1e-12 and np.max(np.abs(nu)) > 0.99 * a
        assert abs(np.std(nu) - a / math.sqrt(3.0)) < 0.05 * a


def test_isolation_after_onset_plus_half_a_second(short):
    """A8-2 on the short window [0.5, 1.5] s: healthy flags off on ≥ 99 % of the samples
    (measured 0 % in every reading), faulty flags on ≥ 50 %, and within 0.03 of the fraction
    of samples where |δ_y| > 0.5 (the best a threshold flag can do; measured |diff| ≤ 0.02)."""
    _, m, ts, _ = short
    for sfx in ("", "_pi_alpha100", "_no_pi"):
        assert m[f"false_flag_rate_healthy_max{sfx}"] <= 0.01
        assert min(m[f"flag_rate_faulty{sfx}"]) >= 0.5
        assert m["targets"][f"A8-2{sfx}"] is True
    for sfx in ("", "_no_pi"):      # the readings in which v can follow δ_y
        diff = np.array(m[f"flag_rate{sfx}"]) - np.array(m[f"flag_rate_expected{sfx}"])
        assert np.max(np.abs(diff)) <= 0.03, diff
    t = ts["t_pi"]
    assert np.max(np.abs(ts["delta_y_hat_pi"][t >= 0.5][:, HEALTHY])) < 0.5      # the noise floor is below Λ


def test_fault_estimate_tracks_at_the_measured_level(short):
    """RMS(δ̂_y − δ_y) on [0.5, 1.5] s (measured 0.17-0.25 on the faulty joints with α raised,
    0.15-0.17 in the no-π reading; the 0.2° noise floor is 0.16-0.17 on healthy joints). With
    α = 100 the π fault of joint 3 (slope 220 rad/s³) cannot be followed: RMS ≈ 5 (P8-1)."""
    _, m, _, _ = short
    rms = np.array(m["rms_accel_fault_err"])
    assert np.all(rms[FAULTY] < 0.3) and np.all(rms[HEALTHY] < 0.22), rms
    assert np.all(np.array(m["rms_accel_fault_err_no_pi"])[FAULTY] < 0.22)
    a100 = np.array(m["rms_accel_fault_err_pi_alpha100"])
    assert a100[2] > 3.0
    np.testing.assert_array_equal(a100[[0, 3]], rms[[0, 3]])      # α not raised there: same bank law, same data
    assert m["targets"]["A8-1"] is True


def test_config_yaml_and_errors():
    cfg = D.PandaFdFe3Config(duration=2.0, readings=["no_pi"])
    back = load_config(D.PandaFdFe3Config, data=dump_config(cfg))
    assert back.readings == ["no_pi"] and back.duration == 2.0 and back.bank.alpha == [100.0]
    for kwargs, field in ((dict(readings=["pi", "pi"]), "readings"), (dict(readings=["x"]), "readings"),
                          (dict(period=2e-3), "period"), (dict(q_step=[0.1]), "q_step"),
                          (dict(slew_margin=0.5), "slew_margin"), (dict(noise_amplitude=-1.0), "noise_amplitude"),
                          (dict(integrator="euler_typo"), "integrator")):
        with pytest.raises(ConfigError, match=field):
            D.PandaFdFe3Config(**kwargs).validate()


@pytest.mark.slow
def test_full_length_a8_targets(tmp_path):
    """The full 5 s (spec §3.2): A8-1 and A8-2 of spec §4.2 as measured."""
    m = D.run(D.PandaFdFe3Config(), Results(tmp_path), progress=False)
    assert m["failure"] is None and m["steps"] == 5000
    t = m["targets"]
    for key in ("A8-1", "A8-1_feasible", "A8-1a", "A8-1b", "A8-2", "A8-2_pi_alpha100", "A8-2_no_pi"):
        assert t[key] is True, (key, m)
    assert np.all(np.array(m["rms_ratio_to_table"]) <= 2.0)
    assert np.all(np.array(m["rms_ratio_to_table_no_pi"]) <= 2.0)
    assert m["rms_accel_fault_err_pi_alpha100"][2] > 3.0
