"""The potential-field avoidance law (10.10)-(10.14): closed forms, the spec's table, finite
differences of the DH kinematics, and the mapping properties."""

import math

import numpy as np
import pytest

from dnnism_drake.control import avoidance_math as am
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda.parameters import EE_OFFSET, Q_MAX, Q_MIN, Q_READY

ETA, LAMBDA0 = 0.025, 0.3
RNG_Q = np.array([0.3, -0.5, 0.4, -2.0, 0.6, 1.9, -0.3])   # a generic configuration


# ----------------------------------------------------------------------------- (10.10), (10.11)
@pytest.mark.parametrize("Lambda, speed", [(0.29, 0.034), (0.25, 0.267), (0.20, 1.04), (0.15, 3.70),
                                           (0.12, 8.68), (0.10, 16.7), (0.05, 167.0)])
def test_velocity_magnitude_matches_the_spec_table(Lambda, speed):
    """spec-ch10 §2.5: |v| vs Λ for η = 0.025, λ0 = 0.3 (the printed values, 3 digits)."""
    p_o = np.array([0.1, -0.2, 0.4])
    u = np.array([2.0, -1.0, 2.0]) / 3.0
    v = am.repulsive_velocity(p_o + Lambda * u, p_o, ETA, LAMBDA0)
    assert np.linalg.norm(v) == pytest.approx(speed, rel=6e-3)
    # closed form, exactly
    assert np.linalg.norm(v) == pytest.approx(ETA * (1 / Lambda - 1 / LAMBDA0) / Lambda**2, rel=1e-12)


def test_velocity_points_away_from_the_obstacle_and_vanishes_beyond_lambda0():
    p_o = np.array([0.3, 0.1, 0.5])
    u = np.array([0.0, 0.6, -0.8])
    for lam in (0.02, 0.1, 0.2999):
        v = am.repulsive_velocity(p_o + lam * u, p_o, ETA, LAMBDA0)
        assert np.dot(v, u) > 0.0
        np.testing.assert_allclose(v / np.linalg.norm(v), u, atol=1e-12)
    for lam in (0.3, 0.31, 2.0):
        np.testing.assert_array_equal(am.repulsive_velocity(p_o + lam * u, p_o, ETA, LAMBDA0), 0.0)
        assert am.repulsive_potential(lam + 1e-9, ETA, LAMBDA0) == 0.0
    np.testing.assert_array_equal(am.repulsive_velocity(p_o, p_o, ETA, LAMBDA0, Lambda=math.inf), 0.0)


def test_velocity_is_minus_the_gradient_of_the_potential():
    """(10.11) = -∇_{p_r} V_o of (10.10), by central differences."""
    p_o = np.array([0.2, 0.0, 0.45])
    p_r = p_o + np.array([0.05, -0.08, 0.1])
    h = 1e-7
    grad = np.zeros(3)
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        grad[i] = (am.repulsive_potential(np.linalg.norm(p_r + e - p_o), ETA, LAMBDA0)
                   - am.repulsive_potential(np.linalg.norm(p_r - e - p_o), ETA, LAMBDA0)) / (2 * h)
    np.testing.assert_allclose(am.repulsive_velocity(p_r, p_o, ETA, LAMBDA0), -grad, rtol=1e-6)
    lam = float(np.linalg.norm(p_r - p_o))
    assert am.repulsive_potential(lam, ETA, LAMBDA0) == pytest.approx(0.5 * ETA * (1 / lam - 1 / LAMBDA0) ** 2)


def test_guard_and_velocity_cap():
    p_o = np.zeros(3)
    u = np.array([1.0, 0.0, 0.0])
    # Λ below the guard uses Λ = 1e-3
    v = am.repulsive_velocity(1e-5 * u, p_o, ETA, LAMBDA0)
    assert np.linalg.norm(v) == pytest.approx(ETA * (1e3 - 1 / LAMBDA0) * 1e6)
    assert am.repulsive_potential(0.0, ETA, LAMBDA0) == pytest.approx(0.5 * ETA * (1e3 - 1 / LAMBDA0) ** 2)
    # the |v| cap keeps the direction
    v = am.repulsive_velocity(0.05 * u, p_o, ETA, LAMBDA0, v_max=2.0)
    np.testing.assert_allclose(v, 2.0 * u)
    # the perceived Λ sets the magnitude, the points the direction
    v = am.repulsive_velocity(0.5 * u, p_o, ETA, LAMBDA0, Lambda=0.1)
    np.testing.assert_allclose(v, ETA * (10 - 1 / LAMBDA0) / 0.01 * u)


def test_flag_is_one_exactly_while_lambda_below_lambda0():
    assert am.avoidance_flag(0.2999999, LAMBDA0)
    assert not am.avoidance_flag(0.3, LAMBDA0)
    assert not am.avoidance_flag(math.inf, LAMBDA0)
    assert not am.avoidance_flag(0.1, LAMBDA0, valid=False)
    assert not am.avoidance_flag(math.nan, LAMBDA0)
    # optional hysteresis (off by default)
    assert am.avoidance_flag(0.32, LAMBDA0, previous=True, hysteresis=0.05)
    assert not am.avoidance_flag(0.32, LAMBDA0, previous=False, hysteresis=0.05)
    assert not am.avoidance_flag(0.32, LAMBDA0, previous=True, hysteresis=0.0)


# ----------------------------------------------------------------------------- (10.12), (10.13)
def _numeric_point_jacobian(q, link, p_local, h=1e-6):
    """[dp/dq; ω/q̇] of a point fixed in a link from central differences of the DH FK."""
    J = np.zeros((6, 7))
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        Tp, Tm = am.link_transform(q + e, link), am.link_transform(q - e, link)
        pp = Tp[:3, :3] @ p_local + Tp[:3, 3]
        pm = Tm[:3, :3] @ p_local + Tm[:3, 3]
        J[:3, i] = (pp - pm) / (2 * h)
        W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ am.link_transform(q, link)[:3, :3].T
        J[3:, i] = [W[2, 1], W[0, 2], W[1, 0]]
    return J


@pytest.mark.parametrize("link", range(len(am.LINK_NAMES)))
def test_point_jacobian_matches_finite_differences_with_zero_columns_after_k(link):
    p_local = np.array([0.03, -0.05, 0.07])
    for q in (Q_READY, RNG_Q):
        J = am.point_jacobian(q, link, p_local)
        np.testing.assert_allclose(J, _numeric_point_jacobian(q, link, p_local), atol=1e-7)
        k = am.joints_moving_link(link)
        assert k == (min(link, 7))
        np.testing.assert_array_equal(J[:, k:], 0.0)
        if k:
            assert np.all(np.linalg.norm(J[3:, :k], axis=0) == pytest.approx(1.0))   # z_i are unit axes


def test_point_jacobian_of_the_tcp_is_the_geometric_jacobian():
    J = am.point_jacobian(RNG_Q, am.link_index_of("panda_ee"), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(J, K.geometric_jacobian(RNG_Q, point_in_flange=(0.0, 0.0, EE_OFFSET)), atol=1e-12)
    np.testing.assert_allclose(am.point_position(Q_READY, 10, [0, 0, 0]), [0.30689, 0.0, 0.48688], atol=1e-5)


def test_link_index_is_checked():
    with pytest.raises(ConfigError, match="link_index"):
        am.point_jacobian(Q_READY, 11, [0, 0, 0])
    with pytest.raises(ConfigError, match="not a Panda link"):
        am.link_index_of("panda_link9")


# ----------------------------------------------------------------------------- (10.14)
def _pair(q, link, p_local, lam, direction):
    """An obstacle at distance lam from the link point, along -direction."""
    p_r = am.point_position(q, link, p_local)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return p_r, p_r - lam * d


def test_pinv_reference_reproduces_the_requested_velocity_when_feasible():
    """J (q_av - q)/γ = [v; 0] for the full-rank 6 x 7 TCP Jacobian (no cap, no clamp)."""
    gamma = 0.5
    p_r, p_o = _pair(RNG_Q, 10, np.zeros(3), 0.29, [0.3, -0.2, 0.9])
    v = am.repulsive_velocity(p_r, p_o, ETA, LAMBDA0)
    J = am.point_jacobian(RNG_Q, 10, np.zeros(3))
    q_av = am.avoidance_reference(RNG_Q, v, J, gamma)
    assert np.max(np.abs(q_av - RNG_Q)) < 1.0
    np.testing.assert_allclose(J @ (q_av - RNG_Q) / gamma, np.r_[v, 0.0, 0.0, 0.0], atol=1e-10)
    # position rows only on link 4 (rank 3 with 4 joints): J_p (q_av - q)/γ = v
    p_local = np.array([0.0, 0.05, 0.05])
    p_r, p_o = _pair(RNG_Q, 4, p_local, 0.28, [0.0, 1.0, 0.3])
    v = am.repulsive_velocity(p_r, p_o, ETA, LAMBDA0)
    J4 = am.point_jacobian(RNG_Q, 4, p_local)
    q_av = am.avoidance_reference(RNG_Q, v, J4, gamma, position_rows_only=True)
    np.testing.assert_allclose(J4[:3] @ (q_av - RNG_Q) / gamma, v, atol=1e-10)
    np.testing.assert_array_equal(q_av[4:], RNG_Q[4:])   # joints after k do not move
    # DLS is close to the pseudoinverse for a well-conditioned J
    q_dls = am.avoidance_reference(RNG_Q, v, J4, gamma, mapping="dls", damping=1e-4, position_rows_only=True)
    np.testing.assert_allclose(q_dls, q_av, atol=1e-6)


def test_step_cap_scales_the_whole_step():
    J = am.point_jacobian(RNG_Q, 10, np.zeros(3))
    p_r, p_o = _pair(RNG_Q, 10, np.zeros(3), 0.05, [1.0, 0.0, 0.0])
    v = am.repulsive_velocity(p_r, p_o, ETA, LAMBDA0)
    free = am.avoidance_reference(RNG_Q, v, J, 0.5) - RNG_Q
    capped = am.avoidance_reference(RNG_Q, v, J, 0.5, dq_max=0.2) - RNG_Q
    assert np.max(np.abs(free)) > 0.2
    assert np.max(np.abs(capped)) == pytest.approx(0.2)
    np.testing.assert_allclose(capped, free * 0.2 / np.max(np.abs(free)))   # same direction
    np.testing.assert_allclose(am.cap_step([0.1, -0.4, 0.2], 0.2), [0.05, -0.2, 0.1])
    np.testing.assert_array_equal(am.cap_step([0.1, -0.15], 0.2), [0.1, -0.15])


def test_reference_is_clamped_to_the_joint_limits():
    q = Q_MAX - 1e-3
    J = am.point_jacobian(q, 10, np.zeros(3))
    for d in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1]):
        p_r, p_o = _pair(q, 10, np.zeros(3), 0.05, d)
        v = am.repulsive_velocity(p_r, p_o, ETA, LAMBDA0)
        raw = am.avoidance_reference(q, v, J, 0.5, dq_max=1.0)
        q_av = am.avoidance_reference(q, v, J, 0.5, dq_max=1.0, q_min=Q_MIN, q_max=Q_MAX)
        assert np.all(q_av <= Q_MAX) and np.all(q_av >= Q_MIN)
        np.testing.assert_array_equal(q_av, np.clip(raw, Q_MIN, Q_MAX))
    assert np.any(raw > Q_MAX)


@pytest.mark.parametrize("mapping, rows_only", [("transpose", False), ("transpose", True), ("pinv", False),
                                                ("dls", False)])
def test_the_step_decreases_the_potential_to_first_order(mapping, rows_only):
    """Moving q along the (10.14) step moves p_r so that V_o falls: dV = -γ v^T J_p qdot < 0."""
    for link, p_local in ((10, np.zeros(3)), (4, np.array([0.0, 0.04, 0.06])), (6, np.array([0.05, 0.0, 0.0]))):
        p_r, p_o = _pair(RNG_Q, link, p_local, 0.15, [0.2, 0.5, -0.4])
        v = am.repulsive_velocity(p_r, p_o, ETA, LAMBDA0)
        J = am.point_jacobian(RNG_Q, link, p_local)
        dq = am.avoidance_reference(RNG_Q, v, J, 1.0, mapping=mapping, position_rows_only=rows_only) - RNG_Q
        V0 = am.repulsive_potential(np.linalg.norm(p_r - p_o), ETA, LAMBDA0)
        eps = 1e-6 / max(np.max(np.abs(dq)), 1e-12)
        p1 = am.point_position(RNG_Q + eps * dq, link, p_local)
        dV = (am.repulsive_potential(np.linalg.norm(p1 - p_o), ETA, LAMBDA0) - V0) / eps
        assert dV < 0.0
        assert dV == pytest.approx(-v @ (J[:3] @ dq), rel=1e-3)


def test_avoidance_step_switches_between_q_d_and_q_av():
    cfg = am.PotentialFieldConfig()
    p_local = np.zeros(3)
    p_r, p_o = _pair(Q_READY, 10, p_local, 0.1, [-1.0, 0.0, 0.0])   # obstacle in front (+x) of the TCP
    q_star, flag = am.avoidance_step(cfg, Q_READY, Lambda=0.1, p_r=p_r, p_o=p_o, link_index=10, p_r_local=p_local)
    assert flag
    dq = q_star - Q_READY
    assert np.max(np.abs(dq)) <= cfg.dq_max + 1e-12
    p_new = am.point_position(q_star, 10, p_local)
    assert p_new[0] < p_r[0] - 0.05   # the TCP is sent away from the obstacle (-x)
    for kwargs in (dict(Lambda=0.3), dict(Lambda=math.inf), dict(Lambda=0.1, valid=False)):
        q_star, flag = am.avoidance_step(cfg, RNG_Q, p_r=p_r, p_o=p_o, link_index=10, p_r_local=p_local,
                                         **{"valid": True, **kwargs})
        assert not flag
        np.testing.assert_array_equal(q_star, Q_READY)


def test_config_yaml_round_trip_and_validation():
    cfg = am.PotentialFieldConfig(gamma=0.3, mapping="transpose")
    back = load_config(am.PotentialFieldConfig, data=dump_config(cfg))
    assert back == cfg and back.v_max == math.inf
    assert cfg.eta == 0.025 and cfg.lambda0 == 0.3 and cfg.dq_max == 1.0
    for bad, field in ((dict(mapping="inverse"), "mapping"), (dict(eta=0.0), "eta"), (dict(dq_max=-1.0), "dq_max"),
                       (dict(q_d=[0.0] * 6), "q_d"), (dict(q_d=[0.0] * 7), "q_d"), (dict(lambda_min=0.5), "lambda_min")):
        with pytest.raises(ConfigError, match=field):
            am.PotentialFieldConfig(**bad).validate()


def test_math_modules_do_not_import_pydrake():
    import subprocess
    import sys

    code = ("import sys; import numpy as np; from dnnism_drake.control import avoidance_math as am; "
            "from dnnism_drake.hri import script_math as sm; sm.panda_shell(np.array(am.Q_READY)); "
            "am.avoidance_step(am.PotentialFieldConfig(), am.Q_READY, Lambda=0.1, p_r=[0.3, 0, 0.5], "
            "p_o=[0.4, 0, 0.5], link_index=10, p_r_local=[0, 0, 0]); print('pydrake' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
