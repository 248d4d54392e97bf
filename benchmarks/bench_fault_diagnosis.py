"""Cost of the Chapter 8 pieces (issue 10): the DRL actor, the training loop and the FE scenarios.

Run: python benchmarks/bench_fault_diagnosis.py [--calls 20000] [--blocks 20] [--td3-steps 3000] [--no-scenarios]

Medians over interleaved blocks, µs unless named otherwise:

* the numpy actor forward pass (8.14)-(8.16) of the committed actor (10 → 64 → 64 → 7; target
  ≤ 20 µs) and the full estimator law (forward, flags (8.18), correction (8.19));
* the gymnasium environment's step (numpy, reward (8.17));
* stable-baselines3 TD3 on one torch thread: steps per second after the warm-up (the
  committed training's rate is in its metrics.json);
* wall time of a 5-s run of FE3, FE4, FE5 (the primary readings only, one simulation each) at
  Ts = 1 ms.
"""

import argparse
import time

import numpy as np
from timing import median_us as _median_us


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--blocks", type=int, default=20)
    ap.add_argument("--td3-steps", type=int, default=3000)
    ap.add_argument("--no-scenarios", action="store_true")
    args = ap.parse_args()

    from dnnism_drake.observers.drl_math import (DEFAULT_ACTOR, ActorWeights, actor_forward, correct_positions,
                                                 load_actor, sensor_fault_flags)

    w = load_actor(DEFAULT_ACTOR) if DEFAULT_ACTOR.exists() else ActorWeights.random([10, 64, 64, 7])
    rng = np.random.default_rng(0)
    obs = np.concatenate([[0.3, 0.0, 0.5], rng.uniform(-1, 1, 7)])
    out, flags, qc = np.empty(7), np.empty(7), np.empty(7)
    low, high = np.full(7, -0.026), np.full(7, 0.026)

    def law():
        dq = actor_forward(w, obs, out)
        flags[:] = sensor_fault_flags(dq, low, high)
        correct_positions(obs[3:], dq, flags, qc)

    rows = [("actor forward 10-64-64-7", *_median_us(lambda: actor_forward(w, obs, out), args.calls, args.blocks)),
            ("estimator law (forward + flags + correction)", *_median_us(law, args.calls, args.blocks))]

    try:
        from dnnism_drake.rl.sensor_fault_env import SensorFaultEnvConfig, make_env
        from dnnism_drake.rl.trajectory_bank import TrajectoryBankConfig, simulate_trajectory_bank
        from dnnism_drake.rl.training import Td3Config, train_td3
    except ImportError:
        make_env = None
    if make_env is not None:
        bank = simulate_trajectory_bank(TrajectoryBankConfig(num_trajectories=4))
        env = make_env(bank, SensorFaultEnvConfig())
        env.reset(seed=0)
        a = np.zeros(7, dtype=np.float32)

        def step():
            _, _, _, trunc, _ = env.step(a)
            if trunc:
                env.reset()

        rows.append(("env step (numpy, reward (8.17))", *_median_us(step, args.calls, args.blocks)))
        if args.td3_steps > 0:
            warm = 1000
            r = train_td3(bank, SensorFaultEnvConfig(), Td3Config(total_timesteps=warm, learning_starts=warm))
            t_warm = r["wall_time_s"]
            r = train_td3(bank, SensorFaultEnvConfig(),
                          Td3Config(total_timesteps=warm + args.td3_steps, learning_starts=warm))
            rate = args.td3_steps / (r["wall_time_s"] - t_warm)
            rows.append((f"TD3 learning steps per second (1 thread, {args.td3_steps} steps)", rate, float("nan")))

    print(f"{'what':58s} {'median':>10s} {'min':>10s}")
    for name, med, mn in rows:
        print(f"{name:58s} {med:10.2f} {mn:10.2f}")

    if not args.no_scenarios:
        from dnnism_drake.diagrams import panda_fd_fe3, panda_fd_fe4, panda_fd_fe5

        print("\n5-s scenario wall times (simulation only, primary reading) [s]:")
        r3 = panda_fd_fe3.simulate(panda_fd_fe3.PandaFdFe3Config(readings=["pi"]))
        print(f"  FE3 {sum(v['wall_time_s'] for v in r3['runs'].values()):.2f}")
        for name, mod, cfg in (("FE4", panda_fd_fe4, panda_fd_fe4.PandaFdFe4Config()),
                               ("FE5", panda_fd_fe5, panda_fd_fe5.PandaFdFe5Config(readings=["pi"]))):
            t0 = time.perf_counter()
            mod.simulate(cfg)
            print(f"  {name} {time.perf_counter() - t0:.2f}")


if __name__ == "__main__":
    main()
