"""``train-sensor-fault-agent``: TD3 training of the DRL sensor-fault estimator (Sec. 8.3.1, Alg. 3, Fig. 8.3).

spec-ch7-8 §2.8, §3.2, §5.4, P8-5, P8-12..P8-14. The pieces are library code
(:mod:`dnnism_drake.rl`): the Drake trajectory bank, the gymnasium environment with reward (8.17),
stable-baselines3 TD3 and the supervised baseline. The run

1. simulates the trajectory bank (``bank``; 300 × 5 s at 1/240 s ≈ 1 min);
2. trains TD3 for ``td3.total_timesteps`` steps (short by default; the committed actor used
   ``--set td3.total_timesteps=800000``, see :data:`COMMAND`);
3. trains the supervised baseline on the same environment (the oracle that TD3 can at best reach);
4. evaluates, on the same ``eval_episodes`` episodes (seed ``eval_seed``; trajectories and faults
   drawn like the training ones): the deterministic TD3 actor, the supervised actor, the uniform
   random policy of A8-4 (≈ −890, spec §2.6) and δ̂_q = 0; and per trajectory family (the test motion
   is in-distribution, P8-5);
5. exports the TD3 actor to ``actor.npz`` (and the baseline to ``supervised_actor.npz``) in the
   layout of :mod:`dnnism_drake.observers.drl_math`, with the normalisation, the seed, the config
   and the command; ``export`` copies it to a second path (the committed file).

Metrics: ``final_mean_return`` (the mean of the last ``moving_average_window`` = 100 training
episodes, with exploration noise, as Fig. 8.3 plots), ``td3_return`` (the deterministic actor on
the evaluation episodes), ``random_policy_return``, ``zero_policy_return``, ``supervised_return``,
``td3_to_supervised_ratio``, ``family_returns`` ({family: {td3, supervised}}), ``steps``,
``episodes``, ``wall_time_s`` (TD3 training), ``steps_per_second``, ``bank_wall_time_s``,
``supervised_wall_time_s``, ``targets`` (A8-4: ``A8-4_rise`` final_mean_return ≥ −450 and above
the random policy; ``A8-4_supervised`` |td3_return − supervised_return| ≤ 25 % |supervised_return|).
"""

import dataclasses
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment
from dnnism_drake.experiments.registry import summary_row
from dnnism_drake.rl.sensor_fault_env import SensorFaultEnvConfig
from dnnism_drake.rl.trajectory_bank import TrajectoryBankConfig
from dnnism_drake.rl.training import SupervisedConfig, Td3Config

#: the command that made the committed actor dnnism_drake/observers/data/drl_sensor_fault_actor.npz
COMMAND = ("dnnism-drake run train-sensor-fault-agent --out results/train-sensor-fault-agent-full "
           "--set td3.total_timesteps=800000 --set export=dnnism_drake/observers/data/drl_sensor_fault_actor.npz")
#: A8-4 (spec §4.2): the moving-average return after the budget.
RETURN_TARGET = -450.0
#: A8-4 (issue): TD3 within this fraction of the supervised baseline's return.
SUPERVISED_TOLERANCE = 0.25


@dataclasses.dataclass
class TrainSensorFaultAgentConfig:
    """Config of ``train-sensor-fault-agent`` (module docstring; spec-ch7-8 §5.4).

    Attributes:
        bank: the trajectory bank (300 trajectories of 5 s at 1/240 s, three families [UNSURE]).
        env: the environment (δ̄ = 0.35 rad, 0.2° noise, reward (8.17)).
        td3: TD3's settings; ``total_timesteps`` = 30 000 by default (a short run, ≈ 1.5 min); the
            committed actor used 800 000 (Fig. 8.3's ×10⁵ reading).
        supervised: the supervised baseline's settings.
        run_supervised: train the baseline (needed for ``supervised_return`` and A8-4).
        eval_episodes: the evaluation episodes (the same for every policy); 100.
        eval_seed: their seed (different from the training seeds).
        moving_average_window: the window of ``final_mean_return``; 100 episodes (A8-4).
        export: a second path for the TD3 actor ``.npz`` (empty = only the results folder).
    """

    bank: TrajectoryBankConfig = dataclasses.field(default_factory=TrajectoryBankConfig)
    env: SensorFaultEnvConfig = dataclasses.field(default_factory=SensorFaultEnvConfig)
    td3: Td3Config = dataclasses.field(default_factory=Td3Config)
    supervised: SupervisedConfig = dataclasses.field(default_factory=SupervisedConfig)
    run_supervised: bool = True
    eval_episodes: int = 100
    eval_seed: int = 12345
    moving_average_window: int = 100
    export: str = ""

    @property
    def duration(self) -> float:
        """The simulated time of one episode [s] (``bank.duration``; set it there: a training run
        has no single simulated horizon, so ``--duration`` does not apply)."""
        return float(self.bank.duration)

    def validate(self) -> None:
        where = "TrainSensorFaultAgentConfig"
        for name in ("eval_episodes", "moving_average_window"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{where}.{name}={v!r} must be an integer >= 1")
        if not isinstance(self.eval_seed, int) or self.eval_seed < 0:
            raise ConfigError(f"{where}.eval_seed={self.eval_seed!r} must be an integer >= 0")
        if self.export and not str(self.export).endswith(".npz"):
            raise ConfigError(f"{where}.export={self.export!r} must be empty or a path ending in .npz")
        self.bank.validate()
        self.env.validate()
        self.td3.validate()
        self.supervised.validate()


def _require_rl():
    try:
        import gymnasium  # noqa: F401
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError as e:
        raise ConfigError(f"train-sensor-fault-agent needs the 'rl' extra (pip install -e '.[rl]'): {e}") from None


def train(config: TrainSensorFaultAgentConfig, *, progress: bool = False) -> dict:
    """Steps 1-4 of the module docstring. Returns {"bank", "td3", "supervised", "eval", "bank_wall_time_s"}."""
    from dnnism_drake.rl.sensor_fault_env import episode_returns
    from dnnism_drake.rl.trajectory_bank import simulate_trajectory_bank
    from dnnism_drake.rl.training import torch_predict, train_supervised, train_td3

    config.validate()
    _require_rl()
    t0 = time.perf_counter()
    bank = simulate_trajectory_bank(config.bank, progress=progress)
    bank_wall = time.perf_counter() - t0
    td3 = train_td3(bank, config.env, config.td3, progress=progress)
    sup = train_supervised(bank, config.env, config.supervised, tuple(config.td3.net_arch)) \
        if config.run_supervised else None
    rng = np.random.default_rng(config.eval_seed)
    indices = rng.integers(bank.num_trajectories, size=config.eval_episodes)
    ev = {"td3": episode_returns(bank, config.env, torch_predict(td3["mu"]), config.eval_episodes,
                                 config.eval_seed, indices),
          "random": episode_returns(bank, config.env, "random", config.eval_episodes, config.eval_seed, indices),
          "zero": episode_returns(bank, config.env, "zero", config.eval_episodes, config.eval_seed, indices)}
    if sup is not None:
        ev["supervised"] = episode_returns(bank, config.env, torch_predict(sup["mu"]), config.eval_episodes,
                                           config.eval_seed, indices)
    ev["family"] = bank.families[indices]
    return {"bank": bank, "td3": td3, "supervised": sup, "eval": ev, "bank_wall_time_s": bank_wall}


def export_actors(config: TrainSensorFaultAgentConfig, r: dict, results, metrics: dict) -> dict:
    """Writes actor.npz (TD3) and supervised_actor.npz; returns {name: path}."""
    from dnnism_drake.experiments.config import dump_config
    from dnnism_drake.observers.drl_math import save_actor
    from dnnism_drake.rl.sensor_fault_env import observation_normalisation
    from dnnism_drake.rl.training import actor_weights_from_torch

    mean, std = observation_normalisation(r["bank"], config.env)
    meta = {"seed": config.td3.seed, "command": _command(),
            "config": dump_config(config), "steps": r["td3"]["steps"],
            "final_mean_return": metrics["final_mean_return"], "td3_return": metrics["td3_return"],
            "torch_version": _torch_version(), "p_e_frame": "panda_ee in panda_link0 (Ass. 8.5)"}
    w = actor_weights_from_torch(r["td3"]["mu"], mean, std, config.env.fault_bound, trained_by="TD3", **meta)
    paths = {"actor": results.path("actor.npz")}
    save_actor(paths["actor"], w)
    if config.export:
        save_actor(config.export, w)
        paths["export"] = config.export
    if r["supervised"] is not None:
        ws = actor_weights_from_torch(r["supervised"]["mu"], mean, std, config.env.fault_bound,
                                      trained_by="supervised baseline", **{**meta, "seed": config.supervised.seed})
        paths["supervised_actor"] = results.path("supervised_actor.npz")
        save_actor(paths["supervised_actor"], ws)
    return {k: str(v) for k, v in paths.items()}


def _command() -> str:
    """The command line of this run (``dnnism-drake ...`` from the CLI; the Python API otherwise)."""
    if Path(sys.argv[0]).name == "dnnism-drake":
        return shlex.join(["dnnism-drake", *sys.argv[1:]])
    return "dnnism_drake.diagrams.train_sensor_fault_agent.run (Python API; config in 'config')"


def _torch_version() -> str:
    import torch

    return str(torch.__version__)


def run_metrics(config: TrainSensorFaultAgentConfig, r: dict) -> dict:
    from dnnism_drake.rl.training import moving_average

    td3, ev = r["td3"], r["eval"]
    rets = td3["episode_returns"]
    ma = moving_average(rets, config.moving_average_window)
    m = {"final_mean_return": float(ma[-1]) if ma.size else None,
         "final_mean_return_window": int(min(config.moving_average_window, len(rets))),
         "first_episode_return": float(rets[0]) if rets else None,
         "td3_return": float(ev["td3"].mean()),
         "random_policy_return": float(ev["random"].mean()),
         "zero_policy_return": float(ev["zero"].mean()),
         "supervised_return": float(ev["supervised"].mean()) if "supervised" in ev else None,
         "steps": int(td3["steps"]), "episodes": len(rets),
         "wall_time_s": float(td3["wall_time_s"]),
         "steps_per_second": float(td3["steps"] / td3["wall_time_s"]),
         "bank_wall_time_s": float(r["bank_wall_time_s"]),
         "bank_redrawn": int(r["bank"].redrawn),
         "supervised_wall_time_s": float(r["supervised"]["wall_time_s"]) if r["supervised"] else None,
         "supervised_final_loss": float(r["supervised"]["loss"][-1]) if r["supervised"] else None}
    m["td3_to_supervised_ratio"] = None if m["supervised_return"] is None else m["td3_return"] / m["supervised_return"]
    fams = {}
    for f in np.unique(ev["family"]):
        sel = ev["family"] == f
        fams[str(f)] = {k: float(ev[k][sel].mean()) for k in ("td3", "supervised", "random") if k in ev}
    m["family_returns"] = fams
    return m


def check_targets(m: dict) -> dict:
    """A8-4 (spec §4.2 and the issue)."""
    out = {"A8-4_rise": None if m["final_mean_return"] is None else bool(
        m["final_mean_return"] >= RETURN_TARGET and m["final_mean_return"] > m["random_policy_return"])}
    sup = m["supervised_return"]
    out["A8-4_supervised"] = None if sup is None else bool(
        abs(m["td3_return"] - sup) <= SUPERVISED_TOLERANCE * abs(sup))
    vals = [v for v in out.values() if v is not None]
    out["A8-4"] = None if len(vals) < 2 else bool(all(vals))
    return out


def plot_run(config: TrainSensorFaultAgentConfig, r: dict, m: dict, results) -> None:
    """Fig. 8.3: the training return per episode and its moving average against the time step,
    with the random policy, the supervised baseline and the −450 target."""
    import matplotlib.pyplot as plt

    from dnnism_drake.rl.training import moving_average

    td3 = r["td3"]
    x = np.asarray(td3["episode_steps"])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(x, td3["episode_returns"], ".", ms=3, alpha=0.4, label="episode return (with exploration noise)")
    ax.plot(x, moving_average(td3["episode_returns"], config.moving_average_window), lw=2,
            label=f"moving average ({config.moving_average_window} episodes)")
    ax.axhline(m["random_policy_return"], color="k", ls=":", label="random policy")
    if m["supervised_return"] is not None:
        ax.axhline(m["supervised_return"], color="g", ls="--", label="supervised baseline")
    ax.axhline(RETURN_TARGET, color="r", ls="-.", lw=0.8, label="A8-4 target −450")
    ax.set_xlabel("time step")
    ax.set_ylabel("average cumulative reward")
    ax.set_title("TD3 training of the sensor-fault estimator (cf. Fig. 8.3)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    results.save_figure(fig, "fig8_3_training_return")


def run(config: TrainSensorFaultAgentConfig, results, progress: bool = True) -> dict:
    """Runs the experiment (module docstring); returns the metrics."""
    r = train(config, progress=progress)
    m = run_metrics(config, r)
    m["targets"] = check_targets(m)
    m["actor_files"] = export_actors(config, r, results, m)
    results.save_timeseries("timeseries", episode_returns=np.asarray(r["td3"]["episode_returns"]),
                            episode_steps=np.asarray(r["td3"]["episode_steps"]),
                            eval_td3=r["eval"]["td3"], eval_random=r["eval"]["random"],
                            supervised_loss=np.asarray(r["supervised"]["loss"] if r["supervised"] else []))
    plot_run(config, r, m, results)
    return m


def summarize(m: dict) -> list:
    return [summary_row("moving-average training return (last 100 episodes)", m["final_mean_return"],
                        at_least=RETURN_TARGET),
            summary_row("random policy return", m["random_policy_return"], "spec §2.6: ≈ −890"),
            summary_row("TD3 actor return (evaluation)", m["td3_return"]),
            summary_row("supervised baseline return", m["supervised_return"]),
            summary_row("A8-4", None, "≥ −450 and within 25 % of supervised", m["targets"]["A8-4"]),
            summary_row("steps per second", m["steps_per_second"])]


EXPERIMENT = Experiment(
    name="train-sensor-fault-agent",
    summary="§8.3.1 / Alg. 3 / Fig. 8.3: TD3 (stable-baselines3) training of the DRL sensor-fault estimator over a "
            "Drake trajectory bank, with a supervised baseline; short by default (--set td3.total_timesteps=800000 "
            "for the committed actor)",
    config_type=TrainSensorFaultAgentConfig,
    run=run,
    summarize=summarize,
)
