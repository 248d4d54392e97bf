"""TD3 training, the supervised baseline and the export (spec-ch7-8 §5.4 steps 3, 5, 6): the numpy
actor equals SB3's torch actor to 1e-6, a smoke training (≤ 60 s) beats the random policy, the
baseline learns the fault, and the committed actor estimates the FE4 faults on the test motion."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.drl_math import DEFAULT_ACTOR, actor_forward, load_actor, save_actor
from dnnism_drake.rl.sensor_fault_env import SensorFaultEnvConfig, episode_returns, make_env, observation_normalisation
from dnnism_drake.rl.trajectory_bank import TrajectoryBankConfig, simulate_trajectory_bank
from dnnism_drake.rl.training import (
    SupervisedConfig,
    Td3Config,
    actor_mlp,
    actor_weights_from_torch,
    moving_average,
    torch_predict,
    train_supervised,
    train_td3,
)


@pytest.fixture(scope="module")
def bank():
    """The test motion only (the committed actor's training distribution), one Drake simulation."""
    return simulate_trajectory_bank(TrajectoryBankConfig(num_trajectories=4))


def test_numpy_actor_equals_the_sb3_torch_actor(bank, tmp_path):
    from stable_baselines3 import TD3

    env = make_env(bank, SensorFaultEnvConfig())
    model = TD3("MlpPolicy", env, policy_kwargs={"net_arch": [64, 64]}, seed=3, device="cpu", learning_starts=0)
    cfg = SensorFaultEnvConfig()
    mean, std = observation_normalisation(bank, cfg)
    w = actor_weights_from_torch(model.actor.mu, mean, std, cfg.fault_bound, seed=3)
    assert w.sizes == [10, 64, 64, 7] and w.num_parameters == 5319
    save_actor(tmp_path / "a.npz", w)
    w2 = load_actor(tmp_path / "a.npz")
    rng = np.random.default_rng(0)
    raw = np.hstack([bank.p_e[0], bank.q[0] + rng.uniform(-0.35, 0.35, 7)])[::37]
    raw = np.vstack([raw, rng.normal(size=(50, 10)) * 3])              # also far from the data
    obs_n = ((raw - mean) / std).astype(np.float32)
    with torch.no_grad():
        sb3 = model.actor(torch.as_tensor(obs_n)).numpy()              # SB3's actor, [−1, 1]
    pred, _ = model.predict(obs_n, deterministic=True)                  # SB3's rescaled action
    ours = np.array([actor_forward(w2, r) for r in raw])
    np.testing.assert_allclose(ours, 0.35 * sb3, atol=1e-6)
    np.testing.assert_allclose(ours, 0.35 * pred, atol=1e-6)
    assert np.abs(sb3).max() > 0.05                                     # not a trivially zero actor


def test_export_rejects_other_layers():
    from torch import nn

    with pytest.raises(ConfigError, match="not Linear"):
        actor_weights_from_torch(nn.Sequential(nn.Linear(10, 7), nn.Sigmoid()), np.zeros(10), np.ones(10), 0.35)
    with pytest.raises(ConfigError, match="activations"):
        actor_weights_from_torch(nn.Sequential(nn.Linear(10, 7), nn.ReLU()), np.zeros(10), np.ones(10), 0.35)


def test_smoke_training_beats_the_random_policy(bank):
    """The CI smoke training (≤ 60 s): 5 000 TD3 steps after a 1 000-step warm-up."""
    cfg = SensorFaultEnvConfig()
    r = train_td3(bank, cfg, Td3Config(total_timesteps=5000, learning_starts=1000, seed=1))
    assert r["steps"] == 5000 and len(r["episode_returns"]) == 4
    assert r["wall_time_s"] < 60
    td3 = episode_returns(bank, cfg, torch_predict(r["mu"]), 20, 7)
    rnd = episode_returns(bank, cfg, "random", 20, 7)
    assert td3.mean() > rnd.mean() + 100


def test_supervised_baseline_learns_the_fault(bank):
    cfg = SensorFaultEnvConfig()
    r = train_supervised(bank, cfg, SupervisedConfig(epochs=3, episodes_per_epoch=40))
    assert r["loss"][-1] < 0.5 * r["loss"][0]
    ret = episode_returns(bank, cfg, torch_predict(r["mu"]), 20, 7)
    zero = episode_returns(bank, cfg, "zero", 20, 7)
    assert ret.mean() > 0.5 * zero.mean()                              # less than half the error of δ̂ = 0


def test_moving_average():
    v = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    np.testing.assert_allclose(moving_average(v, 2), [1.0, 1.5, 2.5, 3.5, 7.0])
    np.testing.assert_allclose(moving_average(v, 100), np.cumsum(v) / np.arange(1, 6))


def test_actor_mlp_layout():
    from torch import nn

    mu = actor_mlp([10, 64, 64, 7])
    assert [type(m) for m in mu] == [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear, nn.Tanh]


@pytest.mark.skipif(not DEFAULT_ACTOR.exists(), reason="the committed actor is not in this checkout")
def test_committed_actor_estimates_fe4_on_the_test_motion(bank):
    """The committed TD3 actor on the training distribution with FE4's faults (Table 8.3): the
    estimator-only check (no closed loop; panda-fd-fe4 runs it in the loop)."""
    w = load_actor(DEFAULT_ACTOR)
    assert w.sizes == [10, 64, 64, 7]
    for key in ("seed", "command", "config", "steps", "trained_by"):
        assert key in w.metadata, key
    assert "train-sensor-fault-agent" in w.metadata["command"] and w.metadata["trained_by"] == "TD3"
    rng = np.random.default_rng(9)
    delta = np.array([0.0, -0.0309, 0.0, 0.0, 0.0, 0.1149, 0.0])
    q = bank.q[0] + delta + rng.uniform(-np.radians(0.2), np.radians(0.2), bank.q[0].shape)
    est = np.array([actor_forward(w, np.concatenate([p, qq])) for p, qq in zip(bank.p_e[0], q)])
    rms = np.sqrt(np.mean((est - delta) ** 2, axis=0))
    assert rms[1] <= 2 * 0.021 and rms[5] <= 2 * 0.032                  # A8-3: ≤ 2× Table 8.3
    healthy = [0, 2, 3, 4, 6]
    assert np.mean(np.abs(est[:, healthy]) > 0.026) <= 0.05             # A8-3: false flags ≤ 5 %
