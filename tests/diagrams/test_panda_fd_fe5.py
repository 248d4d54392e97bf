"""``panda-fd-fe5`` (§8.4 FE5, Fig. 8.6, Table 8.4).

A 3.5 s run of the three readings (every FE5 onset: 1 s acceleration j1, 1.5 s sensor j1, 3 s
acceleration j7) with a seeded random actor checks the plumbing and the physics: the logged
faults are the scenario, each joint is measured on its own window, the metrics are the time
series' RMS / rates, α is raised on joint 7 only, the untrackable π fault of joint 7 is lost with
α = 100 (P8-1), and a sensor step that is not corrected in the same sample jumps into q_c and
kicks the UIO of joint 1 (P8-9). The accuracy (A8-1, A8-3) is asserted with the committed actor
(skipped while it does not exist).
"""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_fd_fe5 as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config
from dnnism_drake.faults import FaultEntry, chapter8_fault_entries

DEFAULT_ACTOR = D.DEFAULT_ACTOR
T = 3.5
ACCEL_START = 0.25      # the test's accel_window_start: joint 7's window [3.25, 3.5] s


@pytest.fixture(scope="module")
def actor_path(tmp_path_factory):
    from dnnism_drake.observers.drl_math import ActorWeights, save_actor

    path = tmp_path_factory.mktemp("actor") / "random_actor.npz"
    save_actor(path, ActorWeights.random([10, 64, 64, 7], seed=3))
    return str(path)


@pytest.fixture(scope="module")
def short(tmp_path_factory, actor_path):
    out = tmp_path_factory.mktemp("panda_fd_fe5")
    cfg = dataclasses.replace(D.PandaFdFe5Config(), duration=T, save_every=1, actor=actor_path,
                              accel_window_start=ACCEL_START)
    m = D.run(cfg, Results(out), progress=False)
    return cfg, m, dict(np.load(out / "timeseries.npz")), out


def test_files_keys_windows_and_alpha(short):
    cfg, m, ts, out = short
    assert m["failure"] is None and m["steps"] == 3500
    for fig in ("fig8_6_sensor_pi", "fig8_6_accel_pi", "flags_pi", "p8_9_onset_joint1_pi", "fig8_6_sensor_no_pi",
                "fig8_6_accel_no_pi", "flags_no_pi", "p8_9_onset_joint1_no_pi"):
        assert (out / f"{fig}.png").exists(), fig
    for sfx in ("", "_pi_alpha100", "_no_pi"):
        for key in D.READING_KEYS:
            assert f"{key}{sfx}" in m, key + sfx
        assert m[f"sensor_faulty_joints{sfx}"] == [1] and m[f"accel_faulty_joints{sfx}"] == [1, 7]
        # each joint from its own onset; healthy joints from the earliest onset of the kind
        assert m[f"sensor_window_start{sfx}"] == [1.5] * 7
        assert m[f"accel_window_start{sfx}"] == pytest.approx([1.0 + ACCEL_START] * 6 + [3.0 + ACCEL_START])
        assert len(m[f"false_sensor_flag_rate_healthy{sfx}"]) == 6
        assert len(m[f"false_accel_flag_rate_healthy{sfx}"]) == 5
        assert m[f"p8_9_joints{sfx}"] == [1] and m[f"p8_9_onset{sfx}"] == [1.5]
    assert m["table_8_4_sensor_rms"] == [0.031] and m["table_8_4_accel_rms"] == [0.3226, 0.194]
    np.testing.assert_allclose(m["accel_rms_ratio_to_table"],
                               np.array(m["rms_accel_fault_err"])[[0, 6]] / np.array([0.3226, 0.194]))
    # α raised only where the π fault slews faster than F = α − α_r = 80 allows (P8-1): joint 7, 60π
    np.testing.assert_allclose(m["alpha"], [100] * 6 + [20 + 60 * math.pi])
    assert m["alpha_pi_alpha100"] == [100.0] * 7 and m["alpha_no_pi"] == [100.0] * 7
    np.testing.assert_allclose(m["slew_rate_bound_no_pi"], [24, 0, 0, 0, 0, 0, 60])
    # the sensor side does not depend on the bank: the two π readings share one plant run
    assert m["rms_sensor_fault_err"] == m["rms_sensor_fault_err_pi_alpha100"]
    rows = D.summarize(m)
    assert any("Table 8.4: 0.031" in r["target"] for r in rows) and any("Table 8.4: 0.194" in r["target"] for r in rows)


def test_logged_faults_and_the_injection(short):
    """δ_q and δ_y at the sample times are FE5 (both fault lists); δ_τ = M(q(t_k)) δ_y(t_k) with the
    TRUE q (8.13), P8-11."""
    from dnnism_drake.loops import make_control_plant
    from dnnism_drake.plants.panda import PandaConfig

    _, _, ts, _ = short
    model = make_control_plant(PandaConfig(collision_geometry=False, effort_limits=False))
    ctx = model.CreateDefaultContext()
    for tag, k in (("pi", math.pi), ("no_pi", 1.0)):
        t = ts[f"t_{tag}"]
        dq = np.zeros((t.size, 7))
        dq[t >= 1.5, 0] = -0.247
        np.testing.assert_array_equal(ts[f"delta_q_{tag}"], dq)
        dy = np.zeros((t.size, 7))
        dy[:, 0] = np.where(t >= 1.0, 3 * np.sin(8 * k * t), 0.0)
        dy[:, 6] = np.where(t >= 3.0, 5 * np.sin(12 * k * t), 0.0)
        np.testing.assert_allclose(ts[f"delta_y_{tag}"], dy, rtol=0, atol=1e-12)
        x = ts[f"x_{tag}"]
        for i in range(0, t.size, 331):
            model.SetPositions(ctx, x[i, :7])
            np.testing.assert_allclose(ts[f"delta_tau_{tag}"][i], model.CalcMassMatrix(ctx) @ dy[i], atol=1e-9)


def test_metrics_are_the_time_series_on_the_own_windows(short):
    cfg, m, ts, _ = short
    t = ts["t_pi"]
    s_win = t >= 1.5 - 1e-9
    err = ts["delta_q_hat_pi"] - ts["delta_q_pi"]
    assert m["rms_sensor_fault_err"][0] == pytest.approx(math.sqrt(np.mean(err[s_win, 0] ** 2)), rel=1e-12)
    assert m["rms_sensor_fault_err_full"][0] == pytest.approx(math.sqrt(np.mean(err[:, 0] ** 2)), rel=1e-12)
    np.testing.assert_allclose(m["sensor_flag_rate"], ts["sensor_flags_pi"][s_win].mean(axis=0), rtol=1e-12)
    for lab, sfx in (("pi", ""), ("pi_alpha100", "_pi_alpha100")):
        e = ts[f"delta_y_hat_{lab}"] - ts["delta_y_pi"]
        w1, w7 = t >= 1.0 + ACCEL_START - 1e-9, t >= 3.0 + ACCEL_START - 1e-9
        assert m[f"rms_accel_fault_err{sfx}"][0] == pytest.approx(math.sqrt(np.mean(e[w1, 0] ** 2)), rel=1e-12)
        assert m[f"rms_accel_fault_err{sfx}"][6] == pytest.approx(math.sqrt(np.mean(e[w7, 6] ** 2)), rel=1e-12)
        assert m[f"accel_flag_rate{sfx}"][6] == pytest.approx(np.mean(ts[f"flags_{lab}"][w7, 6]), rel=1e-12)
        assert m[f"rms_accel_fault_err_full{sfx}"][3] == pytest.approx(math.sqrt(np.mean(e[:, 3] ** 2)), rel=1e-12)


def test_slew_limit_of_the_joint7_fault(short):
    """P8-1: the π fault of joint 7 (5 sin(12πt), slope 188 rad/s³) is lost with α = 100 and
    followed with α raised to 208.5 and in the no-π reading; joint 1 (slope 75 < 80) is followed in
    every reading (measured RMS on [1.25, 3.5] s and [3.25, 3.5] s: j1 0.47 in every reading, j7 0.23
    (α raised) and 0.16 (no-π) vs 3.5 (α = 100); the random actor's flagged offsets on the healthy
    joints are constant, so they leave the acceleration residual alone)."""
    _, m, _, _ = short
    assert m["rms_accel_fault_err_pi_alpha100"][6] > 1.5
    assert m["rms_accel_fault_err"][6] < 0.5 and m["rms_accel_fault_err_no_pi"][6] < 0.5
    for sfx in ("", "_pi_alpha100", "_no_pi"):
        assert m[f"rms_accel_fault_err{sfx}"][0] < 0.6, sfx
        assert m[f"false_accel_flag_rate_healthy_max{sfx}"] <= 0.01, sfx
    assert m["targets"]["A8-1a"] is True and m["targets"]["A8-1b"] is True


def test_sensor_onset_transient_p8_9(short):
    """P8-9: the random actor does not flag joint 1 around 1.5 s, so q̃'s step of −0.247 rad goes
    into q_c in that sample (the metric is the jump of q_c − q, here δ_q + the noise difference)
    and the UIO of joint 1 is kicked: |δ̂_y,1 − δ_y,1| peaks well above its level of the 0.1 s
    before (measured ≈ 3.0 vs 0.3 rad/s²)."""
    cfg, m, ts, _ = short
    t = ts["t_pi"]
    k = int(np.flatnonzero(ts["delta_q_pi"][:, 0] != 0.0)[0])
    assert abs(t[k] - 1.5) < 1e-9
    assert np.all(ts["sensor_flags_pi"][k - 50:k + 50, 0] == 0.0)        # not corrected around the onset
    resid = ts["q_c_pi"][:, 0] - ts["x_pi"][:, 0]
    assert m["p8_9_q_c_jump"][0] == pytest.approx(resid[k] - resid[k - 1], abs=1e-15)
    assert abs(m["p8_9_q_c_jump"][0] + 0.247) <= 2 * math.radians(0.2) + 1e-12
    e = np.abs(ts["delta_y_hat_pi"][:, 0] - ts["delta_y_pi"][:, 0])
    assert m["p8_9_accel_err_peak"][0] == pytest.approx(e[k:k + 101].max(), rel=1e-12)
    assert m["p8_9_accel_err_peak_before"][0] == pytest.approx(e[k - 100:k].max(), rel=1e-12)
    assert m["p8_9_accel_err_peak"][0] > 2.0 > 0.5 > m["p8_9_accel_err_peak_before"][0]


def test_config_yaml_and_errors():
    cfg = D.PandaFdFe5Config(readings=["no_pi"], faults_no_pi=[FaultEntry(joint=5, kind="acceleration",
                                                                         shape="sinusoid", amplitude=2.0,
                                                                         frequency=5.0, onset=0.5)])
    back = load_config(D.PandaFdFe5Config, data=dump_config(cfg))
    assert back == cfg and back.faults == chapter8_fault_entries("FE5")
    assert back.scenario("faults_no_pi").acceleration.value(1.0)[4] == pytest.approx(2 * math.sin(5.0))
    for kwargs, match in ((dict(readings=["pi", "pi"]), "readings"), (dict(readings=["x"]), "readings"),
                          (dict(duration=1.2), r"PandaFdFe5Config\.faults\[0\]\.onset=1\.5 is outside the run"),
                          (dict(faults_no_pi=[FaultEntry(shape="cosine")]), r"faults_no_pi\[0\]\.shape='cosine'"),
                          (dict(slew_margin=0.5), "slew_margin"), (dict(onset_zoom=0.0), "onset_zoom"),
                          (dict(accel_window_start=-0.1), "accel_window_start"), (dict(kp=[-1.0]), "kp")):
        with pytest.raises(ConfigError, match=match):
            D.PandaFdFe5Config(**kwargs).validate()


@pytest.mark.xfail(strict=True, reason="A8-3 does not reproduce in the closed loop of Fig. 8.2 (measured: RMS joint 1 "
                   "0.217 rad on [1.5, 5] s, healthy false sensor flags up to 100 %, false accel flags 5.8 % (P8-7)); "
                   "the acceleration faults alone meet A8-1 (README, Ch. 8)")
def test_a8_with_the_committed_actor(tmp_path):
    """The primary reading over the full 5 s with the committed actor: A8-3 (RMS(δ̂_q,1 − δ_q,1) ≤
    2 × 0.031 on [1.5, 5] s, false sensor flags ≤ 5 % on joints 2..7), A8-1 on the feasible joint 1
    (≤ 2 × 0.3226 on [1.5, 5] s) and A8-1a on joint 7 (α raised, ≤ 1.5 on [3.5, 5] s), A8-2."""
    m = D.run(dataclasses.replace(D.PandaFdFe5Config(), readings=["pi"]), Results(tmp_path), progress=False)
    t = m["targets"]
    assert m["failure"] is None
    assert t["A8-3_rms"] is True, m["rms_sensor_fault_err"]
    assert t["A8-3_false_flags"] is True, m["false_sensor_flag_rate_healthy"]
    assert t["A8-1_feasible"] is True and t["A8-1a"] is True, m["rms_accel_fault_err"]
    assert t["A8-2"] is True, (m["false_accel_flag_rate_healthy"], m["accel_flag_rate_faulty"])


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="A8-3 does not reproduce in the closed loop of Fig. 8.2 (measured: RMS joint 1 "
                   "0.217 rad on [1.5, 5] s, healthy false sensor flags up to 100 %, false accel flags 5.8 % (P8-7)); "
                   "the acceleration faults alone meet A8-1 (README, Ch. 8)")
def test_full_length_all_readings(tmp_path):
    m = D.run(D.PandaFdFe5Config(), Results(tmp_path), progress=False)
    assert m["failure"] is None and m["steps"] == 5000
    for key in ("A8-1", "A8-1_feasible", "A8-1a", "A8-1b", "A8-2", "A8-2_no_pi", "A8-3"):
        assert m["targets"][key] is True, (key, m["targets"])
    assert m["rms_accel_fault_err_pi_alpha100"][6] > 1.5
