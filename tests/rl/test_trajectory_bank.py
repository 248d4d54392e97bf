"""The Drake trajectory bank of the DRL training (spec-ch7-8 §5.4 step 1): the sampled loop it
simulates, the families, the limits, p_e and determinism."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.panda.kinematics import fk_ee
from dnnism_drake.rl.trajectory_bank import (
    TrajectoryBank,
    TrajectoryBankConfig,
    draw_motion,
    simulate_trajectory_bank,
)

Q_READY = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])


@pytest.fixture(scope="module")
def mixed():
    cfg = TrajectoryBankConfig(num_trajectories=3, fractions=[1 / 3, 1 / 3, 1 / 3], seed=3)
    return cfg, simulate_trajectory_bank(cfg)


def sampled_linear_loop(cfg, motion):
    """Independent recursion of the sampled loop with an exact model: on [t_k, t_k+1) every joint
    has q̈ = q̈*_k + K_d(q̇*_k − q̇_k) + K_p(q*_k − q_k) (τ held, M cancelled at t_k)."""
    T, Ts = cfg.steps, cfg.period
    qd, vd, ad = motion.reference(Q_READY, np.arange(T) * Ts)
    q = np.zeros((T, 7))
    q[0], v = Q_READY, np.zeros(7)
    for k in range(T - 1):
        y = ad[k] + cfg.kd * (vd[k] - v) + cfg.kp * (qd[k] - q[k])
        q[k + 1] = q[k] + Ts * v + 0.5 * Ts * Ts * y
        v = v + Ts * y
    return q


def test_bank_follows_the_sampled_pd_loop(mixed):
    cfg, bank = mixed
    assert bank.q.shape == (3, 1200, 7) and bank.p_e.shape == (3, 1200, 3)
    assert list(bank.families) == ["regulation", "sinusoid", "test_motion"]
    rng = np.random.default_rng(cfg.seed)
    for i, fam in enumerate(bank.families):
        q_ref = sampled_linear_loop(cfg, draw_motion(cfg, fam, rng))
        # the first samples agree to the integrator; over 5 s the only difference is M(q(t)) varying
        # inside a 4.2 ms sample (τ is computed at t_k): < 1e-3 rad on an underdamped loop
        assert np.abs(q_ref[:10] - bank.q[i, :10]).max() < 1e-5
        assert np.abs(q_ref - bank.q[i]).max() < 1e-3
    test = bank.q[2]
    np.testing.assert_allclose(test[-1] - Q_READY, cfg.test_q_step, atol=5e-3)   # settled at q*


def test_p_e_is_the_tcp_of_the_dh_model(mixed):
    _, bank = mixed
    for i, k in ((0, 0), (1, 600), (2, 1199)):
        np.testing.assert_allclose(bank.p_e[i, k], fk_ee(bank.q[i, k])[:3, 3], atol=1e-12)


def test_limits_and_speeds(mixed):
    from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN

    cfg, bank = mixed
    assert np.all(bank.q >= Q_MIN + cfg.limit_margin) and np.all(bank.q <= Q_MAX - cfg.limit_margin)
    assert np.abs(np.diff(bank.q, axis=1)).max() / cfg.period < 2.175      # Table C.1 speed


def test_deterministic_and_round_trip(tmp_path):
    cfg = TrajectoryBankConfig(num_trajectories=2, fractions=[1.0, 0.0, 0.0], seed=11)
    a, b = simulate_trajectory_bank(cfg), simulate_trajectory_bank(cfg)
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.q[0], a.q[1])          # two different draws
    a.save(tmp_path / "bank.npz")
    c = TrajectoryBank.load(tmp_path / "bank.npz")
    np.testing.assert_array_equal(c.q, a.q)
    assert c.period == pytest.approx(1 / 240) and list(c.families) == list(a.families)


def test_family_counts_and_observation_stats():
    cfg = TrajectoryBankConfig(num_trajectories=7, fractions=[0.6, 0.3, 0.1])
    assert cfg.family_counts() == {"regulation": 4, "sinusoid": 2, "test_motion": 1}
    rng = np.random.default_rng(0)
    q = rng.normal(size=(4, 50, 7))
    bank = TrajectoryBank(q, rng.normal(size=(4, 50, 3)), np.array(["regulation"] * 4), 0.1)
    mean, std = bank.observation_stats(0.35, 0.01)
    # Monte Carlo check of the exact moments of q + U(±0.35) + U(±0.01)
    big = q.reshape(-1, 7)[rng.integers(200, size=400_000)] + rng.uniform(-0.35, 0.35, (400_000, 7)) \
        + rng.uniform(-0.01, 0.01, (400_000, 7))
    np.testing.assert_allclose(std[3:], big.std(axis=0), rtol=5e-3)
    np.testing.assert_allclose(mean[3:], big.mean(axis=0), atol=5e-3)


@pytest.mark.parametrize("field, value, match", [
    ("fractions", [0.5, 0.3, 0.1], "sum to 1"),
    ("families", ["regulation", "circle", "test_motion"], "families"),
    ("test_q_step", [0.1] * 6, "test_q_step"),
    ("num_trajectories", 0, "num_trajectories"),
    ("frequency_max", 0.1, "frequency_max"),
])
def test_bad_config_names_the_field(field, value, match):
    cfg = TrajectoryBankConfig(**{field: value})
    with pytest.raises(ConfigError, match=match):
        cfg.validate()


def test_test_motion_outside_the_limits_is_an_error():
    cfg = TrajectoryBankConfig(num_trajectories=1, test_q_step=[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="test_q_step"):
        simulate_trajectory_bank(cfg)


def test_sinusoid_reference_derivatives_are_exact():
    """q̇*, q̈* of the sinusoid family against central differences of q* (and q*(0) = q_ready)."""
    cfg = TrajectoryBankConfig()
    m = draw_motion(cfg, "sinusoid", np.random.default_rng(5))
    assert m.amplitude.shape == (2, 7) and np.all(np.abs(m.amplitude).sum(axis=0) <= cfg.sinusoid_amplitude)
    t, h = np.linspace(0.1, 4.9, 40), 1e-5
    q, v, a = m.reference(Q_READY, t)
    qp, vp, _ = m.reference(Q_READY, t + h)
    qm, vm, _ = m.reference(Q_READY, t - h)
    np.testing.assert_allclose(v, (qp - qm) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(m.reference(Q_READY, [0.0])[0][0], Q_READY, atol=1e-15)
