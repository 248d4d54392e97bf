"""``train-sensor-fault-agent`` (Sec. 8.3.1, Alg. 3, Fig. 8.3): a tiny run through the CLI path,
its metrics, files and determinism (the smoke training of CI is in tests/rl/test_training.py)."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from dnnism_drake.cli import run_experiment
from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.drl_math import load_actor

TINY = ["td3.total_timesteps=2400", "td3.learning_starts=600", "supervised.epochs=1",
        "supervised.episodes_per_epoch=10", "eval_episodes=5", "bank.num_trajectories=3"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = []
    for k in range(2):
        d = tmp_path_factory.mktemp(f"tsa{k}")
        metrics, _ = run_experiment("train-sensor-fault-agent", out=d, overrides=TINY, progress=False)
        out.append((d, metrics))
    return out


def test_metrics_and_files(runs):
    d, m = runs[0]
    for key in ("final_mean_return", "random_policy_return", "supervised_return", "steps", "wall_time_s",
                "td3_return", "zero_policy_return", "steps_per_second", "targets", "family_returns"):
        assert key in m, key
    assert m["steps"] == 2400 and m["episodes"] == 2
    assert -1040 < m["random_policy_return"] < -740                   # spec §2.6: ≈ −890
    on_disk = json.loads((d / "metrics.json").read_text())
    assert on_disk["final_mean_return"] == pytest.approx(m["final_mean_return"])
    w = load_actor(d / "actor.npz")
    assert w.sizes == [10, 64, 64, 7] and w.metadata["trained_by"] == "TD3"
    assert "td3:" in w.metadata["config"] and w.metadata["steps"] == "2400"
    assert (d / "supervised_actor.npz").exists() and (d / "fig8_3_training_return.png").exists()
    ts = np.load(d / "timeseries.npz")
    np.testing.assert_allclose(ts["episode_returns"].mean(), m["final_mean_return"])   # window > episodes


def test_same_seed_same_actor(runs):
    (d0, m0), (d1, m1) = runs
    a, b = load_actor(d0 / "actor.npz"), load_actor(d1 / "actor.npz")
    for (Wa, ba), (Wb, bb) in zip(a.layers, b.layers):
        np.testing.assert_array_equal(Wa, Wb)
        np.testing.assert_array_equal(ba, bb)
    assert m0["td3_return"] == m1["td3_return"]


def test_bad_export_path():
    from dnnism_drake.diagrams.train_sensor_fault_agent import TrainSensorFaultAgentConfig

    with pytest.raises(ConfigError, match="export"):
        TrainSensorFaultAgentConfig(export="actor.pt").validate()
