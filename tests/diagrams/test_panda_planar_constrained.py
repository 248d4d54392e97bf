"""``panda-planar-constrained`` (§6.1.4, scheme A): config checks, a short tracking run, a short run
whose box tightens so that the avoidance mode turns on, and the full 20 s reproduction (slow)."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.control.constraints_math import JointBoxConfig, planar_panda_box_config
from dnnism_drake.diagrams import panda_planar_constrained as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config

KEYS = ("max_violation_rad", "max_violation_rad_after_learning", "avoidance_windows", "max_norm_sigma_after_2s",
        "rms_q_err_admissible", "threshold_reading")


def test_config_round_trip_and_errors():
    cfg = D.PandaPlanarConstrainedConfig()
    cfg.validate()
    assert load_config(D.PandaPlanarConstrainedConfig, data=dump_config(cfg)) == cfg
    sq = load_config(D.PandaPlanarConstrainedConfig, data="nominal: {threshold_reading: squared}\n")
    assert sq.nominal.threshold_reading == "squared" and sq.nominal.d_star == cfg.nominal.d_star
    with pytest.raises(ConfigError, match="threshold_reading"):
        load_config(D.PandaPlanarConstrainedConfig, data="nominal: {threshold_reading: cubic}\n").validate()
    with pytest.raises(ConfigError, match="injection"):
        dataclasses.replace(cfg, injection="force").validate()
    with pytest.raises(ConfigError, match="reset_on_mode"):
        ctrl = cfg.controller
        dataclasses.replace(cfg, controller=dataclasses.replace(
            ctrl, sliding=dataclasses.replace(ctrl.sliding, reset_on_mode=False))).validate()
    with pytest.raises(ConfigError, match=r"box.lower\[1\]\[1\]"):
        box = planar_panda_box_config()
        box.lower[1][1] = box.upper[1][1]
        dataclasses.replace(cfg, nominal=dataclasses.replace(cfg.nominal, box=box)).validate()


def test_reference_and_disturbance_of_section_6_1_4():
    """q*(t), its derivatives and h(t) are the printed ones (c = π/2)."""
    t = np.array([0.0, 0.7, 3.1])
    y, yd, ydd = D.planar_reference().evaluate(t)
    c = math.pi / 2
    np.testing.assert_allclose(y, np.stack([0.25 * np.sin(2 * t), -c + 0.75 * np.cos(t), c + 0.9 * np.cos(t)], 1),
                               atol=1e-12)
    np.testing.assert_allclose(yd, np.stack([0.5 * np.cos(2 * t), -0.75 * np.sin(t), -0.9 * np.sin(t)], 1), atol=1e-12)
    np.testing.assert_allclose(ydd, np.stack([-np.sin(2 * t), -0.75 * np.cos(t), -0.9 * np.cos(t)], 1), atol=1e-12)
    h = D.planar_disturbance().value(t)
    np.testing.assert_allclose(h, np.stack([0.05 + 0.05 * np.cos(8 * t), 0.075 * np.sin(2 * t),
                                            0.01 * np.cos(10 * t)], 1), atol=1e-12)
    np.testing.assert_allclose(D.PandaPlanarConstrainedConfig().initial_state(),
                               [0.0, -c + 0.75, c + 0.9, 0.5, 0.0, 0.0], atol=1e-12)


def test_short_run_tracks_inside_the_box(tmp_path):
    """1 s, Euclidean reading: the reference is deep inside the box (no avoidance), the box holds,
    the tracking error stays small from x(0) = x*(0), the latch fires after its arming time."""
    cfg = dataclasses.replace(D.PandaPlanarConstrainedConfig(), duration=1.0, replay=False)
    m = D.run(cfg, Results(tmp_path), progress=False)
    for k in KEYS:
        assert k in m
    assert m["failure"] is None and m["steps"] == 10001
    assert m["threshold_reading"] == "euclidean"
    assert m["avoidance_windows"] == [] and m["mode_switches"] == 0 and m["sigma_resets"] == 0
    assert m["max_violation_rad"] == 0.0 and m["min_slack_rad"] > 0.5
    assert m["rms_q_err_admissible"] < 2e-3
    assert m["fraction_admissible_tracking"] == pytest.approx(1 - 1 / m["steps"])   # all but t = T
    assert m["max_norm_sigma_after_2s"] is None               # not reached in 1 s
    assert m["t1"] is not None and m["t1"] >= cfg.controller.supervisor.t_arm - 1e-12
    assert m["max_violation_rad_after_learning"] == 0.0
    for name in ("fig6_2_positions.png", "fig6_2_signals.png", "timeseries.npz"):
        assert (tmp_path / name).exists()
    assert not (tmp_path / "replay.html").exists()


T_BOX = 0.3        # the box tightens here
SLACK0 = 0.15      # joint 4's new upper slack to q*(T_BOX) (< d* = 0.2236: avoidance turns on)


def _tight_box_config(duration: float) -> D.PandaPlanarConstrainedConfig:
    cfg = D.PandaPlanarConstrainedConfig(duration=duration)
    q4 = float(cfg.reference().value(T_BOX)[1])
    base = planar_panda_box_config()
    upper = [list(base.upper[0]), list(base.upper[0])]
    upper[1][1] = q4 + SLACK0
    box = JointBoxConfig(times=[0.0, T_BOX], lower=[list(base.lower[0])] * 2, upper=upper)
    return dataclasses.replace(cfg, nominal=dataclasses.replace(cfg.nominal, box=box))


def test_box_step_triggers_avoidance_and_anchor_reset(tmp_path):
    """At 0.3 s joint 4's upper bound drops to 0.15 rad above q4: delta_a turns on at the first
    sample of the new box, sigma is re-anchored (sigma = 0 at the controller sample that sees the
    new mode, one sample later), the avoidance law pushes q4 back toward the safe state 0.2 rad
    inside, the box is never violated, and the mode turns off again once the slack exceeds d*."""
    cfg = _tight_box_config(1.0)
    r = D.simulate(cfg, progress=False, replay_path=tmp_path / "replay.html")
    m = D.run_metrics(cfg, r)
    assert (tmp_path / "replay.html").exists()
    Ts = cfg.controller.period
    mode = r["mode"][:, 0]
    on = np.flatnonzero(np.diff(mode) != 0) + 1             # nominal samples where delta_a changed
    assert on.size >= 2 and mode[on[0]] == 1.0 and mode[on[1]] == 0.0
    assert abs(r["tn"][on[0]] - T_BOX) < 0.5 * Ts            # on at the first sample of the new box
    assert m["avoidance_windows"][0][0] == pytest.approx(T_BOX, abs=0.5 * Ts)
    # the controller applies the mode one sample later; sigma = 0 exactly there, nonzero before
    s = np.linalg.norm(r["sigma"], axis=1)
    k_c = np.rint(r["tc"] / Ts).astype(int)
    for j in on:
        kk = int(np.flatnonzero(k_c == int(round(r["tn"][j] / Ts)) + 1)[0])
        assert s[kk] < 1e-12
        assert s[kk - 1] > 1e-6
    assert m["sigma_resets"] == m["mode_switches"] == on.size
    # during avoidance joint 4 is the critical joint and its slack grows from 0.15 toward 0.2
    win = (r["tn"] >= m["avoidance_windows"][0][0]) & (r["tn"] <= m["avoidance_windows"][0][1])
    assert np.all(r["critical_index"][win, 0] == 1)
    assert np.all(r["slack"][win, 0] > SLACK0 - 0.01) and r["slack"][win, 0].max() >= cfg.nominal.d_star - 1e-3
    assert m["max_violation_rad"] == 0.0
    assert m["min_slack_rad"] > 0.1


@pytest.mark.slow
@pytest.mark.parametrize("reading", ["euclidean", "squared"])
def test_full_run_r1_r3(tmp_path, reading):
    """The 20 s run of §6.1.4 (2-4 min each on a loaded machine).

    Euclidean (default): R1 and R3: the box holds at every sample after the latch t1 (and in fact
    over the whole run); one avoidance window, near the derived [14.88, 16.0) s, for joint 4;
    tracking before it as good as from t0. R2: ||σ|| leaves the 10 ς band only early (a loss of
    sliding at 4-6.5 s after the weights froze at t1 = 0.05 s, until the adaptive gain (6.19) has
    grown) and stays below it from then on, through the mode switches.

    Squared: the avoidance onset is the derived 12.02 s. R1 is NOT met with the literal law:
    the mode never turns off (the safe state 0.2 rad inside is below the 0.473 rad threshold) and
    the undamped, coasting joint 6 leaves the box (measured 0.137 rad); asserted as measured
    (joint 6 only), not loosened into a pass.
    """
    cfg = D.PandaPlanarConstrainedConfig()
    cfg = dataclasses.replace(cfg, replay=False,
                              nominal=dataclasses.replace(cfg.nominal, threshold_reading=reading))
    m = D.run(cfg, Results(tmp_path), progress=False)
    assert m["failure"] is None and m["t1"] is not None and m["threshold_reading"] == reading
    aw = m["avoidance_windows"]
    assert m["rms_q_err_before_avoidance"] < 1e-2
    assert m["sigma_settle_time"] is not None and m["sigma_settle_time"] < 10.0
    if reading == "euclidean":
        assert m["max_violation_rad_after_learning"] == 0.0 and m["max_violation_rad"] == 0.0
        assert len(aw) == 1 and 14.7 < aw[0][0] < 15.0 and 15.8 < aw[0][1] < 16.0 + 1e-3
        assert m["mode_switches"] == m["sigma_resets"] == 2
        assert m["max_norm_sigma_after_2s"] < 0.2
        assert m["q_err_end"] < 0.05                             # recovered after the window
    else:
        assert 11.95 < aw[0][0] < 12.1
        per_joint = m["max_violation_rad_per_joint"]
        assert per_joint[0] == 0.0 and per_joint[1] == 0.0 and per_joint[2] > 0.0
