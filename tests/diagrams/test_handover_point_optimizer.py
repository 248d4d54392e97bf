"""``handover-point-optimizer`` ([EXTENSION], spec-ch9 §5.10) end to end: the acceptance of
issue 11 (feasible, J(p_h*) <= J(default p_h*), TCP IK ok), checked from the metrics with
independent numpy / Drake computations, plus the files and the config contract of the registry.

The module is called directly (its registry entry in diagrams/__init__.py is added separately).
"""

import json
import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config, validate_config

from dnnism_drake.diagrams import handover_point_optimizer as D

KEYS = ("cost_optimized", "cost_default", "feasible", "ik_ok", "p_h_star", "theta_deg", "restarts", "solver",
        "wall_time_s")


@pytest.fixture(scope="module")
def hpo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("handover-point-optimizer")
    config = D.HandoverPointOptimizerConfig()
    metrics = D.run(config, Results(out), progress=False)
    return config, metrics, out


def _rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _palm(cfg, theta_deg):
    """The palm of the arm model (spec §5.10 chain, written out here)."""
    t = np.radians(theta_deg)
    H = cfg.stature
    down = np.array([0.0, 0.0, -1.0])
    Ru = _rot("z", cfg.facing_yaw) @ _rot("y", -t[0]) @ _rot("x", -t[1]) @ _rot("z", t[2])
    Rf = Ru @ _rot("y", -t[3])
    Rp = Rf @ _rot("y", -t[4]) @ _rot("x", t[5])
    return np.asarray(cfg.shoulder) + H * (0.186 * Ru @ down + 0.146 * Rf @ down + 0.05 * Rp @ down)


def _cost(theta_deg):
    return float(np.sum(((np.asarray(theta_deg) - [0, 0, 0, 80, 0, 0]) / np.array([45, 30, 45, 20, 15, 15])) ** 2))


def test_experiment_object():
    exp = D.EXPERIMENT
    assert exp.name == "handover-point-optimizer" and exp.config_type is D.HandoverPointOptimizerConfig
    assert "[EXTENSION]" in exp.summary and "5.10" in exp.summary and exp.summarize is D.summarize


def test_acceptance_of_issue_11(hpo_run):
    config, m, _ = hpo_run
    cfg = config.optimizer
    for k in KEYS:
        assert k in m, k
    assert m["feasible"] is True and m["ik_ok"] is True
    assert m["cost_optimized"] <= m["cost_default"] + 1e-9
    assert m["cost_default"] == pytest.approx(0.0762, abs=5e-4)          # measured (IPOPT and SNOPT agree)
    assert m["solver"] == "Ipopt" and m["restarts"] == 10 and m["n_feasible"] >= 8
    # the costs are J of the reported postures, and the postures reach the reported points
    assert m["cost_optimized"] == pytest.approx(_cost(m["theta_deg"]), abs=1e-12)
    assert m["cost_default"] == pytest.approx(_cost(m["theta_default_deg"]), abs=1e-12)
    p = np.asarray(m["p_h_star"])
    np.testing.assert_allclose(_palm(cfg, m["theta_deg"]), p, atol=1e-6)
    np.testing.assert_allclose(_palm(cfg, m["theta_default_deg"]), [0.47, 0.18, 0.47], atol=1e-6)
    # the robot-side constraints of §5.10
    assert np.linalg.norm(p - [0.0, 0.0, 0.333]) <= 0.75 + 1e-6
    assert p[2] >= 0.15 - 1e-6
    assert math.hypot(p[0] - cfg.shoulder[0], p[1] - cfg.shoulder[1]) >= 0.25 - 1e-6   # palm below the shoulder
    assert p[2] < cfg.shoulder[2]
    lo, hi = np.asarray(cfg.theta_lower_deg), np.asarray(cfg.theta_upper_deg)
    assert np.all(np.asarray(m["theta_deg"]) >= lo - 1e-6) and np.all(np.asarray(m["theta_deg"]) <= hi + 1e-6)
    assert m["shift_from_default_m"] == pytest.approx(np.linalg.norm(p - [0.47, 0.18, 0.47]))


def test_tcp_ik_by_drake_fk(hpo_run):
    from dnnism_drake.loops.builders import make_control_plant
    from dnnism_drake.plants.panda.station import PandaConfig

    _, m, _ = hpo_run
    plant = make_control_plant(PandaConfig())
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.asarray(m["q_ik"]))
    X = plant.GetFrameByName("panda_ee").CalcPoseInWorld(ctx)
    err = np.linalg.norm(X.translation() - np.asarray(m["p_h_star"]))
    assert err < 1e-3 and err == pytest.approx(m["ik_tcp_error_m"], abs=1e-12)
    assert math.degrees(math.acos(-X.rotation().matrix()[2, 2])) <= 5.0 + 1e-6   # TCP z axis down
    q = np.asarray(m["q_ik"])
    assert np.all(q >= plant.GetPositionLowerLimits()) and np.all(q <= plant.GetPositionUpperLimits())


def test_summary_rows_pass(hpo_run):
    _, m, _ = hpo_run
    rows = D.summarize(m)
    assert [r["pass"] for r in rows if r["pass"] is not None] == [True, True, True]
    # and from the JSON text (nan -> null), as `dnnism-drake show` reads it
    Results(hpo_run[2]).save_metrics(m)
    loaded = json.loads((hpo_run[2] / "metrics.json").read_text())
    assert loaded["p_h_star"] == pytest.approx(m["p_h_star"]) and loaded["feasible"] is True
    assert all(r["pass"] in (True, None) for r in D.summarize(loaded))


def test_summary_fails_when_the_optimum_costs_more():
    m = dict(feasible=True, ik_ok=True, cost_optimized=0.2, cost_default=0.1, ik_tcp_error_m=1e-4,
             shift_from_default_m=0.1)
    assert [r["pass"] for r in D.summarize(m)][:2] == [True, False]
    m.update(cost_default=None, feasible=False, ik_ok=False)
    assert [r["pass"] for r in D.summarize(m) if r["pass"] is not None] == [False, False, False]


def test_files(hpo_run):
    _, m, out = hpo_run
    assert (out / "postures.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    sol = np.load(out / "solution.npz")
    np.testing.assert_allclose(sol["p_h_star"], m["p_h_star"])
    np.testing.assert_allclose(np.degrees(sol["theta"]), m["theta_deg"])
    assert sol["palm_rotation"].shape == (3, 3)
    np.testing.assert_allclose(sol["palm_rotation"].T @ sol["palm_rotation"], np.eye(3), atol=1e-12)


def test_config_contract_of_the_registry():
    from dnnism_drake.cli import commented_config, config_fields

    cfg = D.HandoverPointOptimizerConfig()
    assert cfg.duration > 0 and cfg.optimizer.enabled is True
    validate_config(cfg)
    text = dump_config(cfg)
    assert "duration" not in text                      # one-shot: not a field, --duration does not apply
    assert dump_config(load_config(D.HandoverPointOptimizerConfig, data=text)) == text
    assert load_config(D.HandoverPointOptimizerConfig, data=commented_config(cfg, header="h")) == cfg
    missing = [f.path for f in config_fields(cfg) if not f.doc]
    assert not missing


@pytest.mark.parametrize("path, value, match", [
    ("restarts", 0, r"ErgonomicOptimizerConfig\.restarts=0 must be an integer >= 1"),
    ("solver", "gurobi", r"ErgonomicOptimizerConfig\.solver='gurobi'"),
    ("reach_radius", 0.0, r"ErgonomicOptimizerConfig: reach_radius=0\.0 must be finite and > 0"),
])
def test_bad_optimizer_config_names_the_field(path, value, match):
    cfg = D.HandoverPointOptimizerConfig()
    setattr(cfg.optimizer, path, value)
    with pytest.raises(ConfigError, match=match):
        validate_config(cfg)
    with pytest.raises(ConfigError, match=match):
        D.run(cfg, None, progress=False)
