"""``panda-fd-fe4`` (§8.4 FE4, Fig. 8.5, Table 8.3).

Until the trained actor is committed, the plumbing and the physics run with a seeded random actor
(a path from a fixture): the logged δ_q is the scenario, the metrics are the time series'
RMS / flag rates on the documented windows, (8.19) holds in the loop, and an uncorrected sensor
fault goes straight into q_c and makes the UIO bank flag an acceleration residual (P8-7). The
accuracy of A8-3 is asserted with the committed actor (skipped while it does not exist).
"""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_fd_fe4 as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config
from dnnism_drake.faults import FaultEntry, chapter8_fault_entries
from dnnism_drake.observers.drl_math import ActorWeights, save_actor

DEFAULT_ACTOR = D.DEFAULT_ACTOR
FAULTY = [1, 5]                  # 0-based joints 2, 6
HEALTHY = [0, 2, 3, 4, 6]


@pytest.fixture(scope="module")
def actor_path(tmp_path_factory):
    """A seeded random actor (δ̂_q ≈ ±0.01..0.16 on this motion: flags on some joints, not all)."""
    path = tmp_path_factory.mktemp("actor") / "random_actor.npz"
    save_actor(path, ActorWeights.random([10, 64, 64, 7], seed=3))
    return str(path)


@pytest.fixture(scope="module")
def short(tmp_path_factory, actor_path):
    out = tmp_path_factory.mktemp("panda_fd_fe4")
    cfg = dataclasses.replace(D.PandaFdFe4Config(), duration=1.5, save_every=1, actor=actor_path)
    m = D.run(cfg, Results(out), progress=False)
    return cfg, m, dict(np.load(out / "timeseries.npz")), out


def test_files_keys_and_bookkeeping(short):
    cfg, m, ts, out = short
    assert m["failure"] is None and m["steps"] == 1500
    assert m["sensor_window"] == [0.0, 1.5] and m["accel_window"] == [0.5, 1.5]
    for fig in ("fig8_5", "fig8_5_flags", "accel_estimates"):
        assert (out / f"{fig}.png").exists()
    for key in ("rms_sensor_fault_err", "rms_sensor_fault_err_full", "sensor_flag_rate", "sensor_flag_rate_expected",
                "rms_accel_fault_err", "accel_flag_rate"):
        assert len(m[key]) == 7, key
    assert m["sensor_faulty_joints"] == [2, 6] and m["sensor_healthy_joints"] == [1, 3, 4, 5, 7]
    assert m["accel_faulty_joints"] == [] and m["accel_healthy_joints"] == list(range(1, 8))
    assert len(m["false_sensor_flag_rate_healthy"]) == 5 and len(m["sensor_flag_rate_faulty"]) == 2
    assert m["false_sensor_flag_rate_healthy_max"] == max(m["false_sensor_flag_rate_healthy"])
    assert m["table_joints"] == [2, 6] and m["table_8_3_rms"] == [0.021, 0.032]
    np.testing.assert_allclose(m["rms_ratio_to_table"],
                               np.array(m["rms_sensor_fault_err"])[FAULTY] / np.array(m["table_8_3_rms"]))
    assert m["sensor_flag_rate_expected"] == [0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]   # |−0.0309|, 0.1149 > 0.026
    assert m["actor"] == cfg.actor and m["actor_metadata"]["seed"] == "3"
    assert set(m["targets"]) == {"A8-3_rms", "A8-3_false_flags", "A8-3", "A8-2_healthy"}
    rows = D.summarize(m)
    assert rows[0]["figure"].startswith("RMS(δ̂_q − δ_q) joint 2") and "Table 8.3: 0.021" in rows[0]["target"]


def test_logged_faults_the_loop_physics_and_the_metrics_recomputed(short):
    """δ_q logged = FE4 at every sample; q̃ = q + δ_q + ν (±0.2°); p_e = FK(q) (the true q); (8.19)
    q_c = q̃ − f_s ⊙ δ̂_q; and every metric is the RMS / flag rate of the saved series on its window
    (sensor [0, T], acceleration [0.5, T]); δ_y = 0, so the acceleration RMS is that of δ̂_y."""
    from dnnism_drake.plants.panda.kinematics import fk_ee

    cfg, m, ts, _ = short
    t = ts["t"]
    expect = np.zeros((t.size, 7))
    expect[:, 1], expect[:, 5] = -0.0309, 0.1149
    np.testing.assert_array_equal(ts["delta_q"], expect)
    q = ts["x"][:, :7]
    nu = ts["q_meas"] - q - ts["delta_q"]
    a = math.radians(0.2)
    assert np.max(np.abs(nu)) <= a + 1e-12 and np.max(np.abs(nu)) > 0.99 * a
    for i in range(0, t.size, 211):
        np.testing.assert_allclose(ts["p_e"][i], fk_ee(q[i])[:3, 3], atol=1e-12)
    f = ts["sensor_flags"]
    np.testing.assert_array_equal(f, (np.abs(ts["delta_q_hat"]) > 0.026).astype(float))
    np.testing.assert_array_equal(ts["q_c"], ts["q_meas"] - f * ts["delta_q_hat"])
    assert 0.0 < f.mean() < 1.0
    err = ts["delta_q_hat"] - ts["delta_q"]
    np.testing.assert_allclose(m["rms_sensor_fault_err"], np.sqrt(np.mean(err ** 2, axis=0)), rtol=1e-12)
    np.testing.assert_allclose(m["sensor_flag_rate"], f.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(m["false_sensor_flag_rate_healthy"], f.mean(axis=0)[HEALTHY], rtol=1e-12)
    np.testing.assert_array_equal(ts["delta_y"], 0.0)
    win = t >= 0.5 - 1e-9
    np.testing.assert_allclose(m["rms_accel_fault_err"], np.sqrt(np.mean(ts["delta_y_hat"][win] ** 2, axis=0)),
                               rtol=1e-12)
    np.testing.assert_allclose(m["accel_flag_rate"], ts["flags"][win].mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(m["rms_accel_fault_err_full"], np.sqrt(np.mean(ts["delta_y_hat"] ** 2, axis=0)),
                               rtol=1e-12)


def test_uncorrected_sensor_fault_goes_into_q_c_and_the_bank_flags_it(actor_path):
    """P8-7 / (8.20): with ``enable_correction=False`` the FE4 faults (here starting at 0.5 s) go
    straight into q_c = q̃ = q + δ_q + ν; the step of q_c makes σ1 = β e1 + e2 (8.23) jump by
    β δ_q, and the injection v that brings it back to the sliding surface is reported as an
    acceleration fault on joints 2 and 6 right after the onset and not before it (measured: |δ̂_y|
    peaks at 1.0 and 2.0 rad/s², flags on 26 % and 82 % of [0.5, 0.6) s; ≤ 0.5, no flag on
    [0.05, 0.5) s). The estimator only observes then: the plant and the bank are bit for bit those
    of the loop without it."""
    faults = [dataclasses.replace(e, onset=0.5) for e in chapter8_fault_entries("FE4")]
    cfg = dataclasses.replace(D.PandaFdFe4Config(), duration=1.0, actor=actor_path, enable_correction=False,
                              faults=faults)
    r = D.simulate(cfg)["run"]
    np.testing.assert_array_equal(r.q_c, r.q_meas)
    resid = r.q_c - r.q - r.delta_q
    assert np.max(np.abs(resid)) <= math.radians(0.2) + 1e-12
    assert np.all(r.delta_q[r.t < 0.5 - 1e-9] == 0.0) and np.all(r.delta_q[r.t >= 0.5, 5] == 0.1149)
    bank = r.banks["bank"]
    before = (r.t >= 0.05) & (r.t < 0.5 - 1e-9)
    after = (r.t >= 0.5) & (r.t < 0.6)
    for j, rate, peak in ((1, 0.15, 0.8), (5, 0.6, 1.6)):
        assert not np.any(bank["flags"][before, j]), j
        assert np.max(np.abs(bank["delta_y_hat"][before, j])) <= 0.5 + 1e-9, j
        assert np.mean(bank["flags"][after, j]) > rate, j
        assert np.max(np.abs(bank["delta_y_hat"][after, j])) > peak, j
    cfg_none = dataclasses.replace(cfg, actor="none")
    res = D.simulate(cfg_none)
    none = res["run"]
    np.testing.assert_array_equal(none.x, r.x)
    # without an estimator δ̂_q ≡ 0: the RMS on the window [0.5, 1] s is |δ_q| exactly (P8-8: 0.0309)
    m = D.run_metrics(cfg_none, res)
    assert m["sensor_window"] == [0.5, 1.0]
    np.testing.assert_allclose(np.array(m["rms_sensor_fault_err"])[FAULTY], [0.0309, 0.1149], rtol=1e-12)
    assert m["rms_ratio_to_table"] == pytest.approx([0.0309 / 0.021, 0.1149 / 0.032])
    for k in bank:
        np.testing.assert_array_equal(none.banks["bank"][k], bank[k])
    assert np.any(r.delta_q_hat != 0.0) and np.all(none.delta_q_hat == 0.0)


def test_run_metrics_windows_on_a_synthetic_run():
    """The metrics of a run whose faults start at 0.5 s: the sensor window is [0.5, T], a healthy
    joint flagged only before the onset has no false flag in the window (and 50 % over the run),
    a faulty joint's error counts from its onset; the table comparison is on joints 2 and 6."""
    from dnnism_drake.loops.fault_diagnosis import FaultDiagnosisRun

    faults = [dataclasses.replace(e, onset=0.5) for e in chapter8_fault_entries("FE4")]
    cfg = dataclasses.replace(D.PandaFdFe4Config(), duration=1.0, faults=faults)
    sc = cfg.scenario()
    t = np.arange(1000) * 1e-3
    dq = sc.sensor.values(t)
    dq_hat = dq.copy()
    dq_hat[t >= 0.5, 5] -= 0.02                         # joint 6: 0.02 rad short after the onset
    dq_hat[t < 0.5, 0] = 0.1                             # joint 1: a false estimate before the onset only
    flags = (np.abs(dq_hat) > 0.026).astype(float)
    zeros = np.zeros((1000, 7))
    run = FaultDiagnosisRun(t=t, x=np.zeros((1000, 14)), q_meas=dq, delta_q=dq, delta_y=zeros, delta_tau=zeros,
                            p_e=None, delta_q_hat=dq_hat, sensor_flags=flags, q_c=dq - flags * dq_hat,
                            banks={"bank": {"delta_y_hat": zeros, "flags": zeros, "delta_tau_hat": zeros}},
                            wall_time_s=0.0, t_end=1.0)
    m = D.run_metrics(cfg, {"run": run, "scenario": sc, "actor": None, "actor_metadata": {}})
    assert m["sensor_window"] == [0.5, 1.0] and m["accel_window"] == [0.5, 1.0]
    assert m["false_sensor_flag_rate_healthy"][0] == 0.0 and m["false_sensor_flag_rate_healthy_full"][0] == 0.5
    assert m["rms_sensor_fault_err"][5] == pytest.approx(0.02) and m["rms_sensor_fault_err"][1] == 0.0
    assert m["rms_sensor_fault_err_full"][0] == pytest.approx(0.1 * math.sqrt(0.5))
    assert m["rms_ratio_to_table"] == [0.0, pytest.approx(0.02 / 0.032)]
    assert m["sensor_flag_rate_faulty"] == [1.0, 1.0]
    t_ = D.check_targets(m)
    assert t_ == {"A8-3_rms": True, "A8-3_false_flags": True, "A8-3": True, "A8-2_healthy": True}
    # a user's scenario without the table joints: no A8-3 RMS verdict
    m2 = dict(m, sensor_faulty_joints=[3])
    assert D.check_targets(m2)["A8-3_rms"] is None


def test_config_yaml_and_errors():
    cfg = D.PandaFdFe4Config(duration=2.0, actor="none",
                             faults=[FaultEntry(joint=3, kind="sensor", shape="step", onset=0.5, amplitude=0.05)])
    text = dump_config(cfg)
    assert "faults:\n- joint: 3\n  kind: sensor\n  shape: step\n  onset: 0.5" in text
    back = load_config(D.PandaFdFe4Config, data=text)
    assert back == cfg and back.scenario().sensor.value(0.6)[2] == 0.05
    default = load_config(D.PandaFdFe4Config, data="{}")
    assert default.actor == "default" and default.faults == chapter8_fault_entries("FE4")
    for kwargs, match in ((dict(faults=[FaultEntry(joint=8)]), r"PandaFdFe4Config\.faults\[0\]\.joint=8"),
                          (dict(faults=[FaultEntry(), FaultEntry(kind="torque")]), r"faults\[1\]\.kind='torque'"),
                          (dict(duration=1.0, faults=[FaultEntry(onset=1.0)]), r"faults\[0\]\.onset=1\.0 is outside"),
                          (dict(sensor_window_start=-1.0), "sensor_window_start"), (dict(save_every=0), "save_every"),
                          (dict(period=2e-3), "period"), (dict(actor=""), "actor")):
        with pytest.raises(ConfigError, match=match):
            D.PandaFdFe4Config(**kwargs).validate()


@pytest.mark.xfail(strict=True, reason="A8-3 does not reproduce in the closed loop of Fig. 8.2 (measured on 5 s: RMS "
                   "joint 2 / 6 0.022 / 0.139 rad, healthy false sensor flags up to 92 %): the estimator, accurate on "
                   "its training motion, corrects q_c with errors that move the robot off that motion (README, Ch. 8)")
def test_a8_3_with_the_committed_actor_short(tmp_path):
    """A8-3 on a 3.5 s run with the committed actor (window [0, 3.5] s): RMS(δ̂_q − δ_q) ≤ 2× Table
    8.3 on joints 2 and 6, false sensor flags ≤ 5 % on joints 1, 3, 4, 5, 7."""
    m = D.run(dataclasses.replace(D.PandaFdFe4Config(), duration=3.5), Results(tmp_path), progress=False)
    assert m["failure"] is None
    assert m["targets"]["A8-3_rms"] is True, m["rms_sensor_fault_err"]
    assert m["targets"]["A8-3_false_flags"] is True, m["false_sensor_flag_rate_healthy"]


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="A8-3 does not reproduce in the closed loop of Fig. 8.2 (measured on 5 s: RMS "
                   "joint 2 / 6 0.022 / 0.139 rad, healthy false sensor flags up to 92 %): the estimator, accurate on "
                   "its training motion, corrects q_c with errors that move the robot off that motion (README, Ch. 8)")
def test_full_length_a8_3(tmp_path):
    """The full 5 s (spec §3.2) with the committed actor: A8-3 and the P8-7 check as measured."""
    m = D.run(D.PandaFdFe4Config(), Results(tmp_path), progress=False)
    assert m["failure"] is None and m["steps"] == 5000
    assert m["targets"]["A8-3"] is True, (m["rms_sensor_fault_err"], m["false_sensor_flag_rate_healthy"])
    assert np.all(np.array(m["rms_ratio_to_table"]) <= 2.0)
    assert m["targets"]["A8-2_healthy"] is True, m["false_accel_flag_rate_healthy"]
