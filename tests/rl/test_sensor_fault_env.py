"""The training environment (spec-ch7-8 §5.4 step 2): the observation (8.14), the reward (8.17),
the episode's time limit, the random-policy return of A8-4 and the gymnasium API."""

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from dnnism_drake.errors import ConfigError
from dnnism_drake.rl.sensor_fault_env import (
    SensorFaultEnvConfig,
    draw_episode,
    episode_returns,
    make_env,
    observation_normalisation,
    step_rewards,
)
from dnnism_drake.rl.trajectory_bank import TrajectoryBank


@pytest.fixture(scope="module")
def bank():
    """A synthetic bank (no Drake): 3 trajectories of 1200 steps."""
    rng = np.random.default_rng(0)
    t = np.arange(1200) / 240.0
    q = np.stack([0.2 * np.sin(np.outer(t, rng.uniform(0.5, 2, 7))) + rng.normal(size=7) for _ in range(3)])
    p_e = np.stack([np.stack([np.cos(qq[:, 0]), np.sin(qq[:, 1]), qq[:, 2]], axis=1) for qq in q])
    return TrajectoryBank(q, p_e, np.array(["regulation"] * 3), 1 / 240)


def test_observation_is_position_plus_fault_plus_bounded_noise(bank):
    cfg = SensorFaultEnvConfig()
    i, delta, obs = draw_episode(bank, cfg, np.random.default_rng(1))
    assert obs.shape == (1200, 10) and np.all(np.abs(delta) <= 0.35)
    np.testing.assert_array_equal(obs[:, :3], bank.p_e[i])                     # p_e fault-free (Ass. 8.5)
    nu = obs[:, 3:] - bank.q[i] - delta                                         # q̃ = q + δ_q + ν (8.5a)
    assert np.abs(nu).max() <= math.radians(0.2) + 1e-15
    assert np.abs(nu).max() > 0.9 * math.radians(0.2)                           # uniform, not absent
    masked = SensorFaultEnvConfig(fault_mask_prob=1.0)
    assert np.all(draw_episode(bank, masked, np.random.default_rng(1))[1] == 0.0)


def test_reward_is_the_negative_two_norm(bank):
    delta = np.array([0.1, -0.2, 0.0, 0.3, 0.0, 0.0, -0.1])
    a = np.array([[0.5, 0.0, 1.0, 1.0, -0.2, 0.0, 0.0], [2.0, 0, 0, 0, 0, 0, 0]])
    r = step_rewards(a, delta, 0.35)
    assert r[0] == pytest.approx(-np.linalg.norm(0.35 * a[0] - delta))
    assert r[1] == pytest.approx(-np.linalg.norm(0.35 * np.array([1.0, 0, 0, 0, 0, 0, 0]) - delta))  # clipped
    assert step_rewards(delta[None] / 0.35, delta, 0.35)[0] == pytest.approx(0.0, abs=1e-15)


def test_random_policy_return_is_about_minus_890(bank):
    """spec §2.6: uniform faults in ±0.35 and uniform actions give E‖δ̂ − δ‖ ≈ 0.74 per step, ≈ −890
    per 1200-step episode (A8-4's starting point). The exact value is E‖0.35 (a − u)‖ with a, u ~ U(±1)^7."""
    rng = np.random.default_rng(3)
    mc = -1200 * np.linalg.norm(0.35 * (rng.uniform(-1, 1, (200_000, 7)) - rng.uniform(-1, 1, (200_000, 7))),
                                axis=1).mean()
    r = episode_returns(bank, SensorFaultEnvConfig(), "random", 30, 0)
    assert r.mean() == pytest.approx(mc, rel=0.02)
    assert -1040 < r.mean() < -740                                            # spec: −890 ± 150
    z = episode_returns(bank, SensorFaultEnvConfig(), "zero", 200, 0)       # δ̂ = 0: −1200 E‖δ‖
    mz = -1200 * np.linalg.norm(rng.uniform(-0.35, 0.35, (200_000, 7)), axis=1).mean()
    assert z.mean() == pytest.approx(mz, rel=0.03)


def test_an_oracle_policy_earns_only_the_noise(bank):
    """A policy that reads δ_q off the observation using the known trajectory gets r = −‖ν‖ only."""
    cfg = SensorFaultEnvConfig(noise_amplitude=0.0)
    mean, std = observation_normalisation(bank, cfg)

    def oracle(obs_n):
        raw = obs_n * std + mean
        i = int(np.argmin([np.abs(raw[:, :3] - pe).max() for pe in bank.p_e]))
        return (raw[:, 3:] - bank.q[i]) / 0.35

    assert np.abs(episode_returns(bank, cfg, oracle, 5, 2)).max() < 1e-9


def test_gymnasium_env(bank):
    from gymnasium.utils.env_checker import check_env

    env = make_env(bank, SensorFaultEnvConfig())
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=4)
    mean, std = env.mean, env.std
    assert obs.dtype == np.float32 and obs.shape == (10,)
    delta = info["delta_q"]
    total, steps, truncated = 0.0, 0, False
    while not truncated:
        o, r, terminated, truncated, info = env.step(np.zeros(7, dtype=np.float32))
        assert not terminated                                  # a time limit, never a terminal state
        total += r
        steps += 1
    assert steps == 1200
    assert total == pytest.approx(-1200 * np.linalg.norm(delta), rel=1e-12)
    # same seed -> same episode
    a, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, obs)
    raw = obs.astype(float) * std + mean
    np.testing.assert_allclose(raw[3:] - bank.q[info["trajectory"], 0] - delta, 0, atol=math.radians(0.2) + 1e-6)


def test_bad_config():
    with pytest.raises(ConfigError, match="fault_mask_prob"):
        SensorFaultEnvConfig(fault_mask_prob=1.5).validate()
    with pytest.raises(ConfigError, match="fault_bound"):
        SensorFaultEnvConfig(fault_bound=0.0).validate()
