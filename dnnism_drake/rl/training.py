"""TD3 training of the DRL sensor-fault estimator (Sec. 8.3.1, Alg. 3), the supervised baseline and the export.

spec-ch7-8 §5.4 steps 3, 5, 6. Needs the ``rl`` extra (torch==2.13.0 CPU, gymnasium,
stable-baselines3).

* :func:`train_td3`: stable-baselines3 ``TD3("MlpPolicy")`` on
  :class:`~dnnism_drake.rl.sensor_fault_env.PandaSensorFaultEnv`, actor 10 → 64 → 64 → 7 (ReLU,
  tanh output) and twin critics 17 → 64 → 64 → 1 (Sec. 8.4's "10, 64, 64, 7 for both actor and
  critic" is impossible for a critic Q(s, a) ∈ R, P8-12), Gaussian exploration noise (SB3's
  default is none, P8-13), one torch thread, seeded. The soft update of (3.41),
  θ' ← τ₁θ' + (1 − τ₁)θ with τ₁ ≈ 0.995, is SB3's θ' ← τθ + (1 − τ)θ' with τ = 1 − τ₁ = 0.005.
* :func:`train_supervised`: the same actor trained by Adam on E‖δ̄ π(s̄) − δ_q‖₂ over episodes of
  the same environment [NOT IN DISSERTATION]: the γ = 0 optimum that TD3 can at best reach, a test
  oracle for A8-4.
* :func:`actor_weights_from_torch`: the actor's ``nn.Sequential`` (SB3's ``model.actor.mu``) →
  :class:`~dnnism_drake.observers.drl_math.ActorWeights` (torch layout, no transpose), with the
  observation normalisation and the bounds ±δ̄ of (8.16).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses
import time

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.rl.sensor_fault_env import (
    SensorFaultEnvConfig,
    draw_episode,
    make_env,
    observation_normalisation,
)


@dataclasses.dataclass
class Td3Config:
    """stable-baselines3 TD3 settings (spec-ch7-8 §5.4 step 3). The dissertation states none of
    γ, the learning rates, the batch and buffer sizes, the noises, the warm-up or the budget
    [UNSURE]; the defaults are the TD3 paper's / SB3's except where noted.

    Attributes:
        total_timesteps: the step budget. The experiment's default is short; the committed actor
            used 800 000 (Fig. 8.3's axis "×10^?" with ticks 0..8 read as ×10⁵, spec §3.2).
        learning_rate: Adam's rate of actor and critics; 1e-3.
        buffer_size: the replay buffer; 1 000 000.
        batch_size: 256.
        tau: SB3's soft-update τ (= 1 − the τ of (3.41)); 0.005.
        gamma: the discount; 0 [UNSURE: not stated. The action never changes the next state (the
            controller uses true signals in training), so each step is a contextual bandit and
            γ = 0 has the same optimal policy as γ = 0.99 with O(1) instead of O(−50) critic
            targets (P8-14); 0.99 is the literal TD3 default and is slower].
        policy_delay: critic updates per actor update; 2 (Alg. 3).
        target_policy_noise, target_noise_clip: σ and c of (3.42); 0.2, 0.5.
        action_noise_sigma: σ of the Gaussian exploration noise in the normalised action space;
            0.1 (mandatory: SB3's default is no noise, P8-13).
        learning_starts: random-action warm-up steps before learning; 10 000.
        train_freq, gradient_steps: 1, 1 (one update per environment step, Alg. 3).
        net_arch: the hidden layers of actor and critics; [64, 64] (Sec. 8.4).
        seed: the seed of torch, numpy and the environment.
        torch_threads: torch.set_num_threads; 1 (a 64×64 Adam step is 1.1 ms with 1 thread and
            60 ms with 2 on this machine, spec §6.4).
    """

    total_timesteps: int = 30_000
    learning_rate: float = 1e-3
    buffer_size: int = 1_000_000
    batch_size: int = 256
    tau: float = 0.005
    gamma: float = 0.0
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    action_noise_sigma: float = 0.1
    learning_starts: int = 10_000
    train_freq: int = 1
    gradient_steps: int = 1
    net_arch: list[int] = dataclasses.field(default_factory=lambda: [64, 64])
    seed: int = 0
    torch_threads: int = 1

    def validate(self) -> None:
        where = "Td3Config"
        for name in ("total_timesteps", "buffer_size", "batch_size", "policy_delay", "train_freq",
                     "gradient_steps", "torch_threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}.{name}={v!r} must be an integer >= 1")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise ConfigError(f"{where}.learning_starts={self.learning_starts!r} must be an integer >= 0")
        check_positive(where, "learning_rate", self.learning_rate)
        if not 0.0 < float(self.tau) <= 1.0:
            raise ConfigError(f"{where}.tau={self.tau!r} must be in (0, 1] (SB3 convention: 0.005)")
        if not 0.0 <= float(self.gamma) <= 1.0:
            raise ConfigError(f"{where}.gamma={self.gamma!r} must be in [0, 1]")
        for name in ("target_policy_noise", "target_noise_clip", "action_noise_sigma"):
            check_positive(where, name, getattr(self, name), allow_zero=True)
        if not self.net_arch or any(not isinstance(h, int) or h < 1 for h in self.net_arch):
            raise ConfigError(f"{where}.net_arch={self.net_arch!r} must list integer layer widths >= 1")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer >= 0")


@dataclasses.dataclass
class SupervisedConfig:
    """The supervised baseline [NOT IN DISSERTATION] (spec-ch7-8 §5.4 step 5).

    Attributes:
        epochs: passes; 15 (spec §5.4).
        episodes_per_epoch: fresh episodes (trajectory + fault vector) drawn per epoch; 150
            (150 × 1200 = 180 000 samples, spec §5.4).
        batch_size: 256.
        learning_rate: Adam's rate; 1e-3.
        seed: the seed of the draws and of the initial weights.
    """

    epochs: int = 15
    episodes_per_epoch: int = 150
    batch_size: int = 256
    learning_rate: float = 1e-3
    seed: int = 0

    def validate(self) -> None:
        where = "SupervisedConfig"
        for name in ("epochs", "episodes_per_epoch", "batch_size"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}.{name}={v!r} must be an integer >= 1")
        check_positive(where, "learning_rate", self.learning_rate)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer >= 0")


def actor_mlp(sizes):
    """The actor's torch ``nn.Sequential``: Linear, ReLU, ..., Linear, Tanh (SB3's ``mu``)."""
    from torch import nn

    layers = []
    for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        layers.append(nn.ReLU() if k < len(sizes) - 2 else nn.Tanh())
    return nn.Sequential(*layers)


def actor_weights_from_torch(mu, obs_mean, obs_std, fault_bound: float, **metadata):
    """ActorWeights from an actor ``nn.Sequential`` of Linear / ReLU / Tanh layers (SB3's
    ``model.actor.mu``): W_k = ``linear.weight`` (out, in), b_k = ``linear.bias``, the bounds
    ±fault_bound of (8.16). Raises ConfigError on any other layer type."""
    from torch import nn

    from dnnism_drake.observers.drl_math import ActorWeights

    layers, acts = [], []
    for m in mu:
        if isinstance(m, nn.Linear):
            layers.append((m.weight.detach().cpu().double().numpy().copy(),
                           m.bias.detach().cpu().double().numpy().copy()))
        elif isinstance(m, (nn.ReLU, nn.Tanh)):
            acts.append(type(m).__name__)
        else:
            raise ConfigError(f"actor_weights_from_torch: layer {m!r} is not Linear, ReLU or Tanh")
    expected = ["ReLU"] * (len(layers) - 1) + ["Tanh"]
    if acts != expected:
        raise ConfigError(f"actor_weights_from_torch: activations {acts} must be {expected} "
                          "(ReLU hidden layers, tanh output)")
    n_act = layers[-1][0].shape[0]
    return ActorWeights(layers, np.asarray(obs_mean, float), np.asarray(obs_std, float),
                        np.full(n_act, -float(fault_bound)), np.full(n_act, float(fault_bound)),
                        metadata={str(k): str(v) for k, v in metadata.items()})


def torch_predict(mu):
    """obs (T, n_obs) normalised → actions (T, n) in [−1, 1] with the torch actor (float32,
    as SB3 runs it)."""
    import torch

    def predict(obs):
        with torch.no_grad():
            return mu(torch.as_tensor(np.asarray(obs), dtype=torch.float32)).numpy().astype(float)

    return predict


def _progress_callback(total: int):
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Progress(BaseCallback):
        def _on_training_start(self):
            self.bar = tqdm(total=total, desc="TD3", unit="step", mininterval=1.0)

        def _on_step(self):
            self.bar.update(1)
            return True

        def _on_training_end(self):
            self.bar.close()

    return Progress()


def train_td3(bank, env_config: SensorFaultEnvConfig, config: Td3Config, *, progress: bool = False) -> dict:
    """Trains TD3 (module docstring). Returns {"model" (the SB3 TD3), "mu" (its actor
    nn.Sequential), "episode_returns" (every finished training episode, with the exploration
    noise), "episode_steps" (the step count at the end of each), "steps", "wall_time_s"}."""
    import torch
    from stable_baselines3 import TD3
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.noise import NormalActionNoise
    from torch import nn

    config.validate()
    env_config.validate()
    torch.set_num_threads(config.torch_threads)
    env = Monitor(make_env(bank, env_config))
    n = bank.q.shape[-1]
    model = TD3("MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
                learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
                gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.gradient_steps,
                action_noise=NormalActionNoise(np.zeros(n), np.full(n, config.action_noise_sigma)),
                policy_delay=config.policy_delay, target_policy_noise=config.target_policy_noise,
                target_noise_clip=config.target_noise_clip,
                policy_kwargs={"net_arch": {"pi": list(config.net_arch), "qf": list(config.net_arch)},
                               "activation_fn": nn.ReLU},
                seed=config.seed, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=config.total_timesteps,
                callback=_progress_callback(config.total_timesteps) if progress else None)
    wall = time.perf_counter() - t0
    returns = [float(r) for r in env.get_episode_rewards()]
    return {"model": model, "mu": model.actor.mu, "episode_returns": returns,
            "episode_steps": [int(s) for s in np.cumsum(env.get_episode_lengths())],
            "steps": int(model.num_timesteps), "wall_time_s": wall}


def train_supervised(bank, env_config: SensorFaultEnvConfig, config: SupervisedConfig, net_arch=(64, 64)) -> dict:
    """Trains the actor by Adam on the mean of ‖δ̄ π(s̄) − δ_q‖₂ (the negated reward (8.17)) over
    fresh episodes of the environment's distribution (:func:`draw_episode`). Returns {"mu",
    "loss" (per epoch), "wall_time_s"}."""
    import torch

    config.validate()
    env_config.validate()
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    n = bank.q.shape[-1]
    mean, std = observation_normalisation(bank, env_config)
    mu = actor_mlp([3 + n, *net_arch, n])
    opt = torch.optim.Adam(mu.parameters(), lr=config.learning_rate)
    losses = []
    t0 = time.perf_counter()
    for _ in range(config.epochs):
        obs, target = [], []
        for _ in range(config.episodes_per_epoch):
            _, delta, raw = draw_episode(bank, env_config, rng)
            obs.append((raw - mean) / std)
            target.append(np.broadcast_to(delta, (raw.shape[0], n)))
        X = torch.as_tensor(np.concatenate(obs), dtype=torch.float32)
        Y = torch.as_tensor(np.concatenate(target), dtype=torch.float32)
        perm = torch.as_tensor(rng.permutation(X.shape[0]))
        total = 0.0
        for start in range(0, X.shape[0], config.batch_size):
            idx = perm[start:start + config.batch_size]
            loss = torch.linalg.vector_norm(env_config.fault_bound * mu(X[idx]) - Y[idx], dim=1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        losses.append(total / X.shape[0])
    return {"mu": mu, "loss": losses, "wall_time_s": time.perf_counter() - t0}


def moving_average(values, window: int = 100) -> np.ndarray:
    """The trailing mean over the last ``window`` values at each index (fewer at the start)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return v
    c = np.cumsum(np.insert(v, 0, 0.0))
    idx = np.arange(1, v.size + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)
