"""[EXTENSION] Ergonomic handover-point optimizer (spec-ch9 §5.10): the arm model, the cost,
the program and its solution, each checked independently (closed forms, Drake rotations,
finite differences, KKT conditions, perturbations, Drake FK of the IK solution)."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.hri import ergonomics_math as em
from dnnism_drake.hri.ergonomics import (ErgonomicHandoverPointOptimizer, ErgonomicOptimizerConfig,
                                         handover_point, tcp_inverse_kinematics)

H = 1.75
L_U, L_F, L_P = 0.186 * H, 0.146 * H, 0.05 * H
SHOULDER = np.array([0.47, 0.18, 0.47]) + np.array([0.40, 0.0, 0.30])   # spec §3.2
P_DEFAULT = np.array([0.47, 0.18, 0.47])
DEG = math.pi / 180.0


def _arm(shoulder=SHOULDER, yaw=math.pi):
    return em.HumanArmModel.from_stature(shoulder, H, yaw)


def _fk_drake(theta, shoulder, yaw):
    """An independent FK: Drake's RotationMatrix chain of the module docstring's model."""
    from pydrake.math import RotationMatrix as R

    Rbh = R.MakeZRotation(yaw)
    Ru = Rbh @ R.MakeYRotation(-theta[0]) @ R.MakeXRotation(-theta[1]) @ R.MakeZRotation(theta[2])
    Rf = Ru @ R.MakeYRotation(-theta[3])
    Rp = Rf @ R.MakeYRotation(-theta[4]) @ R.MakeXRotation(theta[5])
    down = np.array([0.0, 0.0, -1.0])
    return (np.asarray(shoulder) + L_U * Ru.matrix() @ down + L_F * Rf.matrix() @ down + L_P * Rp.matrix() @ down)


def _torso_vector(cfg, p):
    """p minus its nearest point on the torso segment: vertical, from the shoulder height down
    0.288 H, through the shoulder moved by torso_offset (forward, left) of the person facing yaw."""
    c, s = math.cos(cfg.facing_yaw), math.sin(cfg.facing_yaw)
    f, l = cfg.torso_offset
    ax = cfg.shoulder[0] + c * f - s * l
    ay = cfg.shoulder[1] + s * f + c * l
    top_z, bot_z = cfg.shoulder[2], cfg.shoulder[2] - 0.288 * cfg.stature
    return np.array([p[0] - ax, p[1] - ay, p[2] - min(max(p[2], bot_z), top_z)])


def _check_feasible(cfg, theta, p, tol=1e-6):
    """Every constraint of §5.10, written out here (not with the module's helpers); returns
    the distance to the torso."""
    lo, hi = np.radians(cfg.theta_lower_deg), np.radians(cfg.theta_upper_deg)
    assert np.all(theta >= lo - tol) and np.all(theta <= hi + tol)
    np.testing.assert_allclose(p, _fk_drake(theta, cfg.shoulder, cfg.facing_yaw), atol=tol)
    assert np.linalg.norm(p - np.asarray(cfg.reach_center)) <= cfg.reach_radius + tol
    assert p[2] >= cfg.min_height - tol
    dist = float(np.linalg.norm(_torso_vector(cfg, p)))
    assert dist >= cfg.torso_clearance - tol
    return dist


def _cost(theta):
    n = np.array([0, 0, 0, 80, 0, 0]) * DEG
    s = np.array([45, 30, 45, 20, 15, 15]) * DEG
    return float(np.sum(((theta - n) / s) ** 2))


# ------------------------------------------------------------------ arm model (numpy)
def test_fk_closed_forms_and_joint_senses():
    arm = _arm()
    reach = L_U + L_F + L_P
    np.testing.assert_allclose(em.hand_position(np.zeros(6), arm), SHOULDER - [0, 0, reach], atol=1e-12)
    # shoulder flexion 90°: the straight arm points forward, i.e. towards the robot (-x_b)
    np.testing.assert_allclose(em.hand_position([90 * DEG, 0, 0, 0, 0, 0], arm), SHOULDER + [-reach, 0, 0], atol=1e-12)
    # abduction 90°: sideways, away from the body = the person's right = +y_b (the person faces -x)
    np.testing.assert_allclose(em.hand_position([0, 90 * DEG, 0, 0, 0, 0], arm), SHOULDER + [0, reach, 0], atol=1e-12)
    # internal rotation 90° with the elbow at 90°: the forearm swings towards the body (-y_b)
    np.testing.assert_allclose(em.hand_position([0, 0, 90 * DEG, 90 * DEG, 0, 0], arm),
                               SHOULDER + [0, -(L_F + L_P), -L_U], atol=1e-12)
    # wrist flexion 90° with the forearm forward: the palm turns up
    np.testing.assert_allclose(em.hand_position([0, 0, 0, 90 * DEG, 90 * DEG, 0], arm),
                               SHOULDER + [-L_F, 0, -L_U + L_P], atol=1e-12)
    # neutral posture (elbow 80°): by hand
    e = 80 * DEG
    p_neutral = SHOULDER + np.array([-(L_F + L_P) * math.sin(e), 0.0, -L_U - (L_F + L_P) * math.cos(e)])
    np.testing.assert_allclose(em.hand_position(np.radians(em.THETA_NEUTRAL_DEG), arm), p_neutral, atol=1e-12)
    # facing +x instead (yaw 0): mirrored forward direction
    np.testing.assert_allclose(em.hand_position([90 * DEG, 0, 0, 0, 0, 0], _arm(yaw=0.0)),
                               SHOULDER + [reach, 0, 0], atol=1e-12)


def test_fk_matches_an_independent_drake_rotation_chain():
    rng = np.random.default_rng(3)
    arm = _arm()
    for _ in range(20):
        th = rng.uniform(np.radians(em.THETA_LOWER_DEG), np.radians(em.THETA_UPPER_DEG))
        np.testing.assert_allclose(em.hand_position(th, arm), _fk_drake(th, SHOULDER, math.pi), atol=1e-12)
        pts = em.arm_points(th, arm)
        assert np.linalg.norm(pts["elbow"] - SHOULDER) == pytest.approx(L_U)
        assert np.linalg.norm(pts["wrist"] - pts["elbow"]) == pytest.approx(L_F)
        assert np.linalg.norm(pts["palm"] - pts["wrist"]) == pytest.approx(L_P)
        # the hand frame's -z axis points from the wrist to the palm
        np.testing.assert_allclose(pts["R_palm"] @ [0, 0, -L_P], pts["palm"] - pts["wrist"], atol=1e-12)


def test_cost_is_the_spec_formula_with_its_minimum_at_the_neutral_posture():
    n, s = np.radians(em.THETA_NEUTRAL_DEG), np.radians(em.THETA_SCALE_DEG)
    assert em.ergonomic_cost(n, n, s) == 0.0
    for i, step in enumerate([45, 30, 45, 20, 15, 15]):    # one scale away on one joint: J = 1
        th = n.copy()
        th[i] += step * DEG
        assert em.ergonomic_cost(th, n, s) == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        th = rng.uniform(np.radians(em.THETA_LOWER_DEG), np.radians(em.THETA_UPPER_DEG))
        assert em.ergonomic_cost(th, n, s) == pytest.approx(_cost(th))
        assert em.ergonomic_cost(th, n, s) > 0.0
    # stationary at the neutral posture (central differences) and convex around it
    h = 1e-5
    g = [(em.ergonomic_cost(n + h * e, n, s) - em.ergonomic_cost(n - h * e, n, s)) / (2 * h) for e in np.eye(6)]
    np.testing.assert_allclose(g, 0.0, atol=1e-9)


# ------------------------------------------------------------------ the program
@pytest.fixture(scope="module")
def optimizer():
    return ErgonomicHandoverPointOptimizer(ErgonomicOptimizerConfig())


def test_program_cost_is_j_and_constraint_gradients_match_finite_differences(optimizer):
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

    opt = optimizer
    rng = np.random.default_rng(1)
    for _ in range(5):
        th = rng.uniform(opt.lower, opt.upper)
        p = rng.uniform([0.2, -0.2, 0.2], [0.7, 0.4, 0.8])
        x = np.r_[th, p]
        assert opt.prog.EvalBinding(opt.cost_binding, x)[0] == pytest.approx(_cost(th), rel=1e-12)
        # p = p_hand(theta): value and AutoDiff Jacobian against central differences of the FK
        ad = opt.hand_constraint.evaluator().Eval(InitializeAutoDiff(x))
        np.testing.assert_allclose(ExtractValue(ad).ravel(), p - _fk_drake(th, SHOULDER, math.pi), atol=1e-12)
        J_fd = np.zeros((3, 9))
        for i in range(9):
            e = np.zeros(9)
            e[i] = 1e-6
            J_fd[:, i] = ((x + e)[6:] - _fk_drake((x + e)[:6], SHOULDER, math.pi)
                          - (x - e)[6:] + _fk_drake((x - e)[:6], SHOULDER, math.pi)) / 2e-6
        np.testing.assert_allclose(ExtractGradient(ad), J_fd, atol=1e-8)
        # torso clearance (squared distance >= 0.25^2) and reach (||p - c||^2 <= 0.75^2): the value
        # minus the bound (Drake may move constants of a quadratic into the bound) and the gradient
        for binding, f, bound in (
                (opt.torso_constraint, lambda q: np.sum(_torso_vector(opt.config, q) ** 2) - 0.25 ** 2, "lower"),
                (opt.reach_constraint, lambda q: np.sum((q - [0, 0, 0.333]) ** 2) - 0.75 ** 2, "upper")):
            ev = binding.evaluator()
            ad = ev.Eval(InitializeAutoDiff(p))
            b = (ev.lower_bound() if bound == "lower" else ev.upper_bound())[0]
            g_fd = [(f(p + 1e-6 * e) - f(p - 1e-6 * e)) / 2e-6 for e in np.eye(3)]
            assert ExtractValue(ad).ravel()[0] - b == pytest.approx(f(p), abs=1e-12)
            np.testing.assert_allclose(ExtractGradient(ad).ravel(), g_fd, atol=1e-7)
    np.testing.assert_allclose(opt.joint_range_constraint.evaluator().lower_bound(), np.radians(em.THETA_LOWER_DEG))


@pytest.fixture(scope="module")
def default_result(optimizer):
    return optimizer.solve()


def test_default_solution_is_feasible_and_no_worse_than_the_default_point(default_result, optimizer):
    r, cfg = default_result, optimizer.config
    assert r.feasible and r.n_feasible >= 8 and r.restarts == 10
    _check_feasible(cfg, r.theta, r.p_h_star)
    # With the §3.2 stance the comfort optimum (the neutral posture, J = 0) is feasible.
    e = 80 * DEG
    p_neutral = SHOULDER + np.array([-(L_F + L_P) * math.sin(e), 0.0, -L_U - (L_F + L_P) * math.cos(e)])
    np.testing.assert_allclose(r.p_h_star, p_neutral, atol=1e-6)
    assert r.cost == pytest.approx(_cost(r.theta), abs=1e-12) and r.cost < 1e-9
    # the reference: the best posture reaching the default point (same program, p fixed)
    assert r.feasible_default
    _check_feasible(cfg, r.theta_default, P_DEFAULT)
    assert r.cost_default == pytest.approx(_cost(r.theta_default), abs=1e-12)
    assert 0.05 < r.cost_default < 0.1          # measured 0.0762 (sh_flex 10.2°, el_flex 83.1°)
    assert r.cost <= r.cost_default + 1e-9
    # the best of the restarts is kept (exactly the smallest feasible cost)
    assert r.cost == min(c for c in r.restart_costs if np.isfinite(c))
    assert r.cost_default == min(c for c in r.restart_costs_default if np.isfinite(c))


def _project_to_point(theta, arm, p, iters=12):
    """Gauss-Newton back onto p_hand(theta) = p (minimum-norm steps)."""
    th = np.array(theta, dtype=float)
    for _ in range(iters):
        r = em.hand_position(th, arm) - p
        J = em.hand_position_jacobian_fd(th, arm)
        th = th - np.linalg.pinv(J) @ r
    return th


def test_cost_default_is_a_local_minimum_on_the_self_motion_manifold(default_result, optimizer):
    """Postures near theta_default that still reach the default point all cost more."""
    r, arm = default_result, optimizer.arm
    rng = np.random.default_rng(7)
    worse = 0
    for _ in range(30):
        th = _project_to_point(r.theta_default + rng.normal(0.0, 0.05, 6), arm, P_DEFAULT)
        assert np.linalg.norm(em.hand_position(th, arm) - P_DEFAULT) < 1e-9
        assert _cost(th) >= r.cost_default - 1e-9
        worse += _cost(th) > r.cost_default + 1e-6
    assert worse >= 25


def test_tcp_ik_reaches_the_point_by_drake_fk(default_result, optimizer):
    from dnnism_drake.hri.ergonomics import make_panda_plant

    r = default_result
    assert r.ik_ok and r.ik is not None
    plant = make_panda_plant()   # a fresh plant: an independent FK
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, r.ik.q)
    X = plant.GetFrameByName("panda_ee").CalcPoseInWorld(ctx)
    err = np.linalg.norm(X.translation() - r.p_h_star)
    assert err < 1e-3 and err == pytest.approx(r.ik.position_error, abs=1e-12)
    tilt = math.degrees(math.acos(-X.rotation().matrix()[2, 2]))
    assert tilt <= 5.0 + 1e-6
    assert np.all(r.ik.q >= plant.GetPositionLowerLimits()) and np.all(r.ik.q <= plant.GetPositionUpperLimits())


def test_tcp_ik_fails_out_of_reach(optimizer):
    ik = tcp_inverse_kinematics(optimizer.plant, [1.3, 0.0, 0.3], restarts=1)
    assert not ik.ok and ik.position_error > 0.1


def _kkt_single_active(theta, grad_h):
    """Least-squares multiplier of grad J + mu grad h = 0 and the relative residual."""
    n, s = np.radians(em.THETA_NEUTRAL_DEG), np.radians(em.THETA_SCALE_DEG)
    grad_J = 2.0 * (theta - n) / s ** 2
    mu = -float(grad_h @ grad_J) / float(grad_h @ grad_h)
    return mu, np.linalg.norm(grad_J + mu * grad_h) / np.linalg.norm(grad_J)


def _local_perturbations_cost_more(cfg, r, arm, n=60, sd=0.03, seed=11):
    rng = np.random.default_rng(seed)
    tried = 0
    for _ in range(n):
        th = np.clip(r.theta + rng.normal(0.0, sd, 6), np.radians(cfg.theta_lower_deg), np.radians(cfg.theta_upper_deg))
        p = em.hand_position(th, arm)
        if em.constraint_violations(th, p, arm, cfg.constraints())["max"] > 0.0:
            continue
        tried += 1
        assert _cost(th) >= r.cost - 1e-9
    assert tried >= 10


def _grad_h_reach(cfg, r, J):      # h = ||p - c||^2 - r^2 <= 0
    return 2.0 * J.T @ (r.p_h_star - np.asarray(cfg.reach_center))


def _grad_h_torso(cfg, r, J):      # h = clearance^2 - ||p - torso||^2 <= 0
    return -2.0 * J.T @ _torso_vector(cfg, r.p_h_star)


def _grad_h_height(cfg, r, J):     # h = p_min - p_z <= 0
    return -J[2]


ACTIVE_CASES = {
    # 0.38 m further back: the neutral palm would be 0.93 m from the Panda's shoulder (> 0.75)
    "reach": (dict(shoulder=[1.25, 0.18, 0.77]), _grad_h_reach,
              lambda cfg, p: np.linalg.norm(p - np.asarray(cfg.reach_center)) - 0.75),
    # the neutral palm is 0.338 m in front of the shoulder axis, the default point 0.40 m
    "torso_below_shoulder": (dict(torso_clearance=0.39), _grad_h_torso,
                             lambda cfg, p: np.linalg.norm(_torso_vector(cfg, p)) - 0.39),
    # the torso axis at the body midline (0.1295 H to the person's left): neutral 0.41 m, default 0.46 m
    "torso_midline": (dict(torso_offset=[0.0, 0.1295 * H], torso_clearance=0.44), _grad_h_torso,
                      lambda cfg, p: np.linalg.norm(_torso_vector(cfg, p)) - 0.44),
    # the neutral palm is at z = 0.385 m, the default point at 0.47 m
    "height": (dict(min_height=0.45), _grad_h_height, lambda cfg, p: p[2] - 0.45),
}


@pytest.mark.parametrize("case", list(ACTIVE_CASES))
def test_an_active_constraint_gives_a_kkt_point_no_perturbation_improves(case):
    overrides, grad_h, gap = ACTIVE_CASES[case]
    cfg = ErgonomicOptimizerConfig(restarts=4, ik_check=False, **overrides)
    opt = ErgonomicHandoverPointOptimizer(cfg)
    r = opt.solve()
    assert r.feasible and r.ik is None and not r.ik_ok
    _check_feasible(cfg, r.theta, r.p_h_star)
    assert gap(cfg, r.p_h_star) == pytest.approx(0.0, abs=1e-6)           # the constraint is active
    assert r.cost > 0.01
    # KKT: grad J + mu grad h = 0 with mu > 0 (no joint limit active)
    lo, hi = np.radians(cfg.theta_lower_deg), np.radians(cfg.theta_upper_deg)
    assert np.all(r.theta > lo + 1e-3) and np.all(r.theta < hi - 1e-3)
    mu, res = _kkt_single_active(r.theta, grad_h(cfg, r, em.hand_position_jacobian_fd(r.theta, opt.arm)))
    assert mu > 0.0 and res < 1e-4
    _local_perturbations_cost_more(cfg, r, opt.arm)
    assert r.cost == min(c for c in r.restart_costs if np.isfinite(c))
    if case == "reach":
        # the default point is 0.78 m from this shoulder, beyond the stretched arm (0.67 m)
        assert not r.feasible_default and math.isnan(r.cost_default) and r.n_feasible_default == 0
    else:
        assert r.feasible_default and r.cost <= r.cost_default + 1e-9


def test_a_fixed_point_inside_the_torso_clearance_has_no_feasible_posture(optimizer):
    # 0.12 m in front of the shoulder axis (< 0.25) but within the arm's reach: every restart fails
    costs, best = optimizer.solve_fixed([0.75, 0.18, 0.55])
    assert best is None and all(math.isnan(c) for c in costs) and len(costs) == 10


def test_solver_snopt_finds_the_same_default_point():
    cfg = ErgonomicOptimizerConfig(solver="snopt", restarts=3, ik_check=False)
    r = ErgonomicHandoverPointOptimizer(cfg).solve()
    assert r.solver == "SNOPT" and r.feasible
    assert r.cost_default == pytest.approx(0.0762, abs=5e-4)


# ------------------------------------------------------------------ scenario hook and config
def test_handover_point_is_the_dissertations_point_unless_enabled():
    np.testing.assert_array_equal(handover_point(), P_DEFAULT)          # off by default (Assumption 9.2)
    assert ErgonomicOptimizerConfig().enabled is False
    p = handover_point(ErgonomicOptimizerConfig(enabled=True, restarts=2))
    assert np.linalg.norm(p - P_DEFAULT) > 0.05
    with pytest.raises(ConfigError, match="no feasible handover point"):
        handover_point(ErgonomicOptimizerConfig(enabled=True, restarts=2, shoulder=[3.0, 0.18, 0.77], ik_check=False))


def test_config_round_trips_through_yaml():
    from dnnism_drake.experiments import dump_config, load_config

    cfg = ErgonomicOptimizerConfig(enabled=True, torso_offset=[0.0, 0.2266], solver="snopt")
    text = dump_config(cfg)
    assert load_config(ErgonomicOptimizerConfig, data=text) == cfg


@pytest.mark.parametrize("field, value, match", [
    ("solver", "cplex", r"ErgonomicOptimizerConfig\.solver='cplex' must be one of 'ipopt', 'snopt'"),
    ("restarts", 0, r"ErgonomicOptimizerConfig\.restarts=0 must be an integer >= 1"),
    ("shoulder", [0.8, 0.2], r"ErgonomicOptimizerConfig: shoulder has size 2; expected 3"),
    ("stature", 3.0, r"ErgonomicOptimizerConfig\.stature=3\.0 must be in \[0\.5, 2\.5\]"),
    ("theta_lower_deg", [0, 0, 0, 150, 0, 0], r"theta_lower_deg=\[0, 0, 0, 150, 0, 0\] must be below"),
    ("theta_neutral_deg", [0, 0, 0, 160, 0, 0], r"theta_neutral_deg=\[0, 0, 0, 160, 0, 0\] must lie within"),
    ("theta_scale_deg", [45, 30, 45, 0, 15, 15], r"theta_scale_deg=.* must have every entry > 0"),
    ("reach_radius", -0.1, r"reach_radius=-0\.1 must be finite and > 0"),
    ("ik_q_seed", [0.0] * 6, r"ik_q_seed has size 6; expected 7"),
    ("ik_max_tilt_deg", 200.0, r"ik_max_tilt_deg=200\.0 must be < 180"),
])
def test_bad_config_names_the_field(field, value, match):
    cfg = ErgonomicOptimizerConfig(**{field: value})
    with pytest.raises(ConfigError, match=match):
        cfg.validate()
    with pytest.raises(ConfigError, match=match):
        ErgonomicHandoverPointOptimizer(cfg)
