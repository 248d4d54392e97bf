"""``panda-joint-limit-cbf`` (issue 8, beyond the dissertation): the CBF safety filter keeps the 7-DoF
Panda inside its Table C.1 joint limits while q* is pushed 0.2 rad past the joint-4/6 limits."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_joint_limit_cbf as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN, TAU_MAX
from dnnism_drake.plants.panda.references import panda_sim_reference

KEYS = ("max_violation_rad", "rms_q_err_inside_limits", "filter_active_fraction", "qp_solve_ms_median",
        "qp_failures")


def test_config_round_trip_and_errors():
    cfg = D.PandaJointLimitCbfConfig()
    cfg.validate()
    assert load_config(D.PandaJointLimitCbfConfig, data=dump_config(cfg)) == cfg
    with pytest.raises(ConfigError, match="barrier_rate"):
        load_config(D.PandaJointLimitCbfConfig, data="barrier_rate: 0.0\n").validate()
    with pytest.raises(ConfigError, match="filter_solver"):
        dataclasses.replace(cfg, filter_solver="osqp").validate()
    with pytest.raises(ConfigError, match="controller.model"):
        dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, model="dnn")).validate()
    with pytest.raises(ConfigError, match="rho1"):
        bad_gain = dataclasses.replace(cfg.controller.gain, rho1=12.0)
        dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, gain=bad_gain)).validate()


def test_pushed_reference_exceeds_the_limits_by_the_overshoot():
    """q4*, q6* reach q_min − 0.2 exactly at t = π/2 (+ kπ), stay below q_max, start inside;
    the other joints are the §5.5.2 reference; time_offset shifts the whole reference."""
    cfg = D.PandaJointLimitCbfConfig()
    tr = cfg.trajectory()
    t = np.linspace(0.0, math.pi, 20001)
    q = tr.value(t).reshape(t.size, 7)
    for j in D.PUSHED_JOINTS:
        i = j - 1
        assert q[:, i].min() == pytest.approx(Q_MIN[i] - 0.2, abs=1e-9)
        assert t[np.argmin(q[:, i])] == pytest.approx(math.pi / 2, abs=1e-3)
        assert q[:, i].max() < Q_MAX[i]
    assert np.all((q[0] > Q_MIN) & (q[0] < Q_MAX))              # q(0) = q*(0) is admissible
    base = panda_sim_reference().value(t).reshape(t.size, 7)
    others = [i for i in range(7) if i + 1 not in D.PUSHED_JOINTS]
    np.testing.assert_allclose(q[:, others], base[:, others], atol=1e-12)
    shifted = dataclasses.replace(cfg, time_offset=1.0).trajectory()
    np.testing.assert_allclose(shifted.value(t), tr.value(t + 1.0), atol=1e-12)
    bars = D.joint_limit_barriers(10.0, 5e-3)
    assert len(bars) == 14 and bars[7].bound == pytest.approx(Q_MIN[3] + 5e-3)


#: the short run: q*(t + 0.9 s), so the filter is idle for the first samples, q4* leaves its range at
#: t = 0.27 s and q6* at 0.35 s, both are back inside by 1.07 s; 1.8 s leaves 0.5 s of settling and
#: ~0.2 s of tracking (the set S of the metrics).
SHORT = dict(duration=1.8, time_offset=0.9, replay=False, save_every=50)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    cfg = dataclasses.replace(D.PandaJointLimitCbfConfig(), **SHORT)
    tr = cfg.trajectory()
    x0 = np.concatenate([tr.value(0.0).reshape(-1), tr.derivative(0.0).reshape(-1)])  # start on q*, q̇*
    r = D.simulate(cfg, x0=x0)
    out = tmp_path_factory.mktemp("jl_cbf")
    res = Results(out)
    D.plot_run(cfg, r, res)
    return cfg, r, D.run_metrics(cfg, r), out


def test_short_run_never_violates_a_limit(short_run):
    """Zero violation of Table C.1 at EVERY 1e-4 s sample despite h(t), while q* is 0.2 rad outside."""
    cfg, r, m, _ = short_run
    for k in KEYS:
        assert k in m
    assert r["failure"] is None and abs(m["steps"] - 18000) <= 1   # the last publish may round past t_end
    q, qr = r["x"][:, :7], r["q_ref"]
    assert np.min(qr[:, 3] - Q_MIN[3]) < -0.19 and np.min(qr[:, 5] - Q_MIN[5]) < -0.19   # q* pushed past
    assert np.all(q >= Q_MIN) and np.all(q <= Q_MAX)
    assert m["max_violation_rad"] == 0.0
    # the filter did it: active where q4*, q6* are deepest outside (there the nominal PD pushes
    # past the limit: q̇* = 0); not necessarily all the time q* is outside (on the way back in, the
    # PD's damping term already pulls the joint away from the limit), no fallback, no failed solve
    active = r["filter_active"][:, 0] > 0.5
    for j in D.PUSHED_JOINTS:
        assert active[int(np.argmin(qr[:, j - 1]))]
    outside = np.any((qr < Q_MIN) | (qr > Q_MAX), axis=1)
    assert np.mean(active[outside]) > 0.5
    assert m["qp_failures"] == 0 and m["fallback_samples"] == 0
    # joints 4 and 6 are held close to (not far from) the barrier bound while braked
    assert min(m["min_margin_rad"][3], m["min_margin_rad"][5]) < 0.02


def test_short_run_tracks_where_the_reference_is_inside(short_run):
    """On the set S (q* inside by 0.05 rad, filter off for 0.5 s) the ISM tracks q*; before the
    filter first acts, started on q*, the error is at the sliding band's level."""
    cfg, r, m, _ = short_run
    assert m["inside_set_fraction"] > 0.05
    assert m["rms_q_err_inside_limits"] < 1e-2
    active = r["filter_active"][:, 0] > 0.5
    first = int(np.argmax(active))
    assert first > 0
    e = np.linalg.norm(r["x"][:first, :7] - r["q_ref"][:first], axis=1)
    assert e.max() < 1e-3


def test_short_run_torques_and_composition(short_run):
    """u = u_n + u_r with u_n the FILTERED nominal: |u − u_n| <= ρ = ρ1 (the switching term only),
    and the torque box |u_n,i| <= τ_max,i − ρ1 keeps |u_i| <= τ_max,i (Table C.1)."""
    cfg, r, m, out = short_run
    rho1 = cfg.controller.gain.rho1
    du = np.linalg.norm(r["u"] - r["filter_u"], axis=1)
    assert du.max() <= rho1 * (1 + 1e-9)
    assert np.all(np.abs(r["filter_u"]) <= TAU_MAX - rho1 + 1e-6)
    assert m["max_tau_ratio"] <= 1.0
    # where the filter is inactive it passes u_nom through unchanged
    inactive = r["filter_active"][:, 0] < 0.5
    np.testing.assert_allclose(r["filter_u"][inactive], r["u_nom"][inactive], atol=1e-9)
    for name in ("fig_joints_4_6", "fig_filter", "fig_torques"):
        assert (out / f"{name}.png").exists()


@pytest.mark.slow
def test_full_run_targets(tmp_path):
    """The 15 s experiment (issue 8 targets): no violation at any sample, tracking on S, no failure."""
    cfg = D.PandaJointLimitCbfConfig(replay=False)
    m = D.run(cfg, Results(tmp_path), progress=False)
    assert abs(m["steps"] - 150000) <= 1 and m["failure"] is None
    assert m["max_violation_rad"] == 0.0
    assert m["qp_failures"] == 0
    assert m["rms_q_err_inside_limits"] < 1e-2
    assert 0.1 < m["filter_active_fraction"] < 0.6
    assert m["max_tau_ratio"] <= 1.0
