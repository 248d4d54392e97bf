"""The gymnasium environment of the DRL sensor-fault estimator's training (Sec. 8.3.1, 8.4; spec-ch7-8 §5.4 step 2).

One episode replays one trajectory of a :class:`~dnnism_drake.rl.trajectory_bank.TrajectoryBank`
with a vector of random constant sensor faults (Sec. 8.4 "a vector of random constant bounded
sensor faults"):

    δ_q ~ U(−δ̄, δ̄)^n                               (per episode; δ̄ = fault_bound = 0.35 rad (8.16))
    s_k = [p_e(t_k); q(t_k) + δ_q + ν_k]            (8.14), ν_k ~ U(±0.2°) i.i.d. (Sec. 8.4 noise)
    a_k ∈ [−1, 1]^n,  δ̂_q,k = δ̄ a_k               (8.15)-(8.16), SB3's normalised action space
    r_k = −‖δ̂_q,k − δ_q‖₂                          (8.17) (non-squared 2-norm, spec §2.6 (8.7))

and the episode is truncated (never terminated) after the bank's 1200 steps (5 s at 1/240 s). The
agent sees the normalised observation s̄ = (s − mean)/std with fixed (mean, std) from the bank
(:meth:`TrajectoryBank.observation_stats`); they are stored with the exported actor, so the run-
time block :class:`~dnnism_drake.observers.drl.DrlSensorFaultEstimator` applies the same map.

Everything is numpy (one episode's observations are drawn at reset), so a step costs a few µs.
:func:`draw_episode` and :func:`episode_returns` are the same sampling and return used by the
environment, the supervised baseline and the evaluation (one place for the law).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses
import functools
import math

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive


@dataclasses.dataclass
class SensorFaultEnvConfig:
    """The training environment (module docstring).

    Attributes:
        fault_bound: δ̄: δ_q ~ U(±δ̄) per joint and the action bound a_low = −δ̄, a_high = δ̄ of
            (8.16) [rad]; 0.35 (spec §2.8 default).
        noise_amplitude: ν ~ U(±this) on q̃ per joint and step [rad]; 0.2° (Sec. 8.4 "white noise
            with amplitude 0.2 degrees"; [UNSURE] distribution → uniform).
        p_e_noise: σ of an optional Gaussian noise on p_e [m]; 0 (Ass. 8.5: p_e fault-free; spec
            §5.4 mentions 1 mm as an option).
        fault_mask_prob: the probability that a joint's fault is zeroed in an episode; 0
            [NOT IN DISSERTATION: spec §5.4 offers it against healthy-joint false alarms].
        normalize: give the agent s̄ = (s − mean)/std (True) or the raw s.
    """

    fault_bound: float = 0.35
    noise_amplitude: float = math.radians(0.2)
    p_e_noise: float = 0.0
    fault_mask_prob: float = 0.0
    normalize: bool = True

    def validate(self) -> None:
        where = "SensorFaultEnvConfig"
        check_positive(where, "fault_bound", self.fault_bound)
        check_positive(where, "noise_amplitude", self.noise_amplitude, allow_zero=True)
        check_positive(where, "p_e_noise", self.p_e_noise, allow_zero=True)
        if not 0.0 <= float(self.fault_mask_prob) <= 1.0:
            raise ConfigError(f"{where}.fault_mask_prob={self.fault_mask_prob!r} must be in [0, 1]")


def observation_normalisation(bank, config: SensorFaultEnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) of the observation (identity when ``config.normalize`` is False)."""
    n_obs = 3 + bank.q.shape[-1]
    if not config.normalize:
        return np.zeros(n_obs), np.ones(n_obs)
    return bank.observation_stats(config.fault_bound, config.noise_amplitude, config.p_e_noise)


def draw_episode(bank, config: SensorFaultEnvConfig, rng: np.random.Generator, index: int | None = None):
    """One episode: (trajectory index, δ_q (n,), raw observations s (T, 3 + n)) drawn with ``rng``."""
    n = bank.q.shape[-1]
    i = int(rng.integers(bank.num_trajectories)) if index is None else int(index)
    delta = rng.uniform(-config.fault_bound, config.fault_bound, n)
    if config.fault_mask_prob > 0.0:
        delta[rng.random(n) < config.fault_mask_prob] = 0.0
    q_meas = bank.q[i] + delta + rng.uniform(-config.noise_amplitude, config.noise_amplitude, bank.q[i].shape)
    p_e = bank.p_e[i]
    if config.p_e_noise > 0.0:
        p_e = p_e + rng.normal(0.0, config.p_e_noise, p_e.shape)
    return i, delta, np.hstack([p_e, q_meas])


def step_rewards(actions, delta, fault_bound: float) -> np.ndarray:
    """r_k = −‖δ̄ a_k − δ_q‖₂ (8.17) for actions (T, n) in [−1, 1] (clipped, as the env does)."""
    a = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)
    return -np.linalg.norm(fault_bound * a - np.asarray(delta, dtype=float), axis=-1)


def episode_returns(bank, config: SensorFaultEnvConfig, predict, episodes: int, seed: int,
                    indices=None) -> np.ndarray:
    """The undiscounted return Σ_k r_k of ``episodes`` episodes drawn with ``seed``.

    Args:
        predict: maps normalised observations (T, 3 + n) to actions (T, n) in [−1, 1], or the
            string ``"random"`` (uniform actions, the random policy of A8-4) or ``"zero"`` (δ̂_q = 0).
        indices: optional trajectory indices (one per episode) instead of random ones.
    """
    rng = np.random.default_rng(seed)
    mean, std = observation_normalisation(bank, config)
    out = np.empty(episodes)
    for e in range(episodes):
        _, delta, obs = draw_episode(bank, config, rng, None if indices is None else indices[e])
        if isinstance(predict, str):
            if predict == "random":
                a = rng.uniform(-1.0, 1.0, (obs.shape[0], delta.size))
            elif predict == "zero":
                a = np.zeros((obs.shape[0], delta.size))
            else:
                raise ConfigError(f"episode_returns: predict={predict!r}; allowed: a callable, 'random', 'zero'")
        else:
            a = predict((obs - mean) / std)
        out[e] = step_rewards(a, delta, config.fault_bound).sum()
    return out


@functools.lru_cache(maxsize=None)
def _env_class():
    import gymnasium as gym

    class PandaSensorFaultEnv(gym.Env):
        """Gymnasium environment over a trajectory bank (module docstring).

        Observation: Box(10) s̄ (or s). Action: Box(−1, 1, (n,)); δ̂_q = δ̄ a. Reward (8.17).
        ``truncated`` after the bank's steps, ``terminated`` never (a time limit, not a terminal
        state: TD3 bootstraps through it). ``info`` has ``delta_q`` and ``trajectory``.
        """

        metadata = {"render_modes": []}

        def __init__(self, bank, config: SensorFaultEnvConfig | None = None):
            super().__init__()
            self.config = SensorFaultEnvConfig() if config is None else config
            self.config.validate()
            self.bank = bank
            n = bank.q.shape[-1]
            self.mean, self.std = observation_normalisation(bank, self.config)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3 + n,), dtype=np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
            self._obs = None
            self._delta = None
            self._k = 0
            self._index = -1

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            index = None if not options else options.get("trajectory")
            self._index, self._delta, raw = draw_episode(self.bank, self.config, self.np_random, index)
            self._obs = ((raw - self.mean) / self.std).astype(np.float32)
            self._k = 0
            return self._obs[0], {"delta_q": self._delta.copy(), "trajectory": self._index}

        def step(self, action):
            r = float(step_rewards(np.asarray(action, dtype=float)[None], self._delta, self.config.fault_bound)[0])
            self._k += 1
            truncated = self._k >= self._obs.shape[0]
            obs = self._obs[min(self._k, self._obs.shape[0] - 1)]
            return obs, r, False, truncated, {"delta_q": self._delta.copy(), "trajectory": self._index}

    return PandaSensorFaultEnv


def make_env(bank, config: SensorFaultEnvConfig | None = None):
    """A :class:`PandaSensorFaultEnv` (needs the ``rl`` extra: gymnasium)."""
    return _env_class()(bank, config)


def __getattr__(name):  # the class needs gymnasium: build it on first use
    if name == "PandaSensorFaultEnv":
        return _env_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
