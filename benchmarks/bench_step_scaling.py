"""Cost of one DNN-ISM step by size: network width and depth, and the plant's (n, m) (issue 15).

Run: python benchmarks/bench_step_scaling.py [--steps 300] [--reps 7] [--plot benchmarks/step_scaling.png]

The step is :meth:`DnnIsmCore.step` in phase 1 (weights adapting, supervisor off), the
§5.5.2 controller (:func:`panda_sim_config`: (5.73) nominal, unit vector, Γ_Φ = 50, Γ_Ψ = 250)
resized, on inputs recorded once per size (x near a sinusoidal reference, numpy, not timed):

* width: Φ̂ and Ψ̂ with 3 hidden layers of w = 4 .. 64, m = 7 (n = 14);
* depth: d = 1 .. 8 hidden layers of 16, m = 7;
* plant: m = 1 .. 12 (n = 2m), 3 x 16.

For each size: p, the size of θ (the weights of both networks, the controller state's ``theta``), and the median µs of one step with
the backprop VJP (``vjp="backprop"``, the default: O(p) per step) and with the explicit
Kronecker Λ_j (``vjp="explicit"``, (5.26): O(p · outputs) memory traffic, quoted up to
``--explicit-max-p``). Repetitions are interleaved (VJP, explicit, VJP, ...) so the machine's
load hits both alike. The slopes of log(µs) against log(p) over the width sweep are printed;
``--plot`` writes the figure (µs vs p, both paths, the three sweeps).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # single-threaded BLAS, set before numpy
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from dnnism_drake.control.dnn_ism_math import DnnIsmCore, panda_sim_config
from dnnism_drake.control.estimator_math import NetworkConfig
from dnnism_drake.control.gains_math import SupervisorConfig


def make_config(m: int, hidden: list[int], vjp: str):
    return panda_sim_config(num_states=2 * m, num_inputs=m, vjp=vjp,
                            phi=NetworkConfig(hidden=list(hidden), learning_rate=50.0),
                            psi=NetworkConfig(hidden=list(hidden), learning_rate=250.0),
                            supervisor=SupervisorConfig(enabled=False))


def inputs(m: int, steps: int, period: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    a, w = rng.uniform(-1, 1, m), rng.uniform(0.5, 2.0, m)
    out = []
    for k in range(steps):
        t = k * period
        q, qd, qdd = a + 0.3 * np.sin(w * t), 0.3 * w * np.cos(w * t), -0.3 * w * w * np.sin(w * t)
        xr, xdr = np.concatenate([q, qd]), np.concatenate([qd, qdd])
        x = xr + 1e-3 * rng.normal(size=2 * m)
        out.append((x, xr, xdr, t))
    return out


def time_steps(core, recorded) -> float:
    """µs per step over the recorded inputs, from a fresh state each time."""
    s = core.initial_state()
    for x, xr, xdr, t in recorded[:20]:   # warm-up (caches, first-call allocations)
        core.step(s, x, xr, xdr, t)
    s = core.initial_state()
    t0 = time.perf_counter()
    for x, xr, xdr, t in recorded:
        core.step(s, x, xr, xdr, t)
    return (time.perf_counter() - t0) / len(recorded) * 1e6


def measure(m, hidden, steps, reps, explicit_max_p):
    cores = {"vjp": DnnIsmCore(make_config(m, hidden, "backprop"))}
    p = cores["vjp"].layout.theta.stop - cores["vjp"].layout.theta.start
    if p <= explicit_max_p:
        cores["explicit"] = DnnIsmCore(make_config(m, hidden, "explicit"))
    rec = inputs(m, steps, cores["vjp"].config.period)
    times = {k: [] for k in cores}
    for _ in range(reps):
        for k, c in cores.items():
            times[k].append(time_steps(c, rec))
    return p, {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--explicit-max-p", type=int, default=25000)
    ap.add_argument("--plot", default="")
    args = ap.parse_args()
    sweeps = {
        "width (3 layers, m = 7)": [(7, [w] * 3, f"w={w}") for w in (4, 8, 16, 32, 64)],
        "depth (width 16, m = 7)": [(7, [16] * d, f"d={d}") for d in (1, 2, 3, 5, 8)],
        "plant (3 x 16, n = 2m)": [(m, [16] * 3, f"m={m}") for m in (1, 2, 4, 7, 12)],
    }
    results = {}
    measure(7, [16] * 3, args.steps, 2, 0)   # warm-up, discarded (the first size measured was ~1.5x slow)
    print(f"machine: {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}; {args.steps} steps x {args.reps} reps")
    print()
    print("| sweep | size | p | VJP µs | explicit Λ µs | explicit / VJP |")
    print("|---|---|---|---|---|---|")
    for name, sizes in sweeps.items():
        results[name] = []
        for m, hidden, label in sizes:
            p, t = measure(m, hidden, args.steps, args.reps, args.explicit_max_p)
            results[name].append((label, p, t))
            ex, vj = t.get("explicit"), t["vjp"]
            ex_s = "-" if ex is None else f"{ex:.1f}"
            ratio = "-" if ex is None else f"{ex / vj:.1f}"
            print(f"| {name} | {label} | {p} | {vj:.1f} | {ex_s} | {ratio} |", flush=True)
    w = results["width (3 layers, m = 7)"]
    for key in ("vjp", "explicit"):
        pts = [(p, t[key]) for _, p, t in w if key in t]
        if len(pts) >= 3:   # the asymptotic slope: the three largest sizes
            lp, lt = np.log([q for q, _ in pts[-3:]]), np.log([s for _, s in pts[-3:]])
            print(f"slope d log(µs) / d log(p), width sweep, {key}: {np.polyfit(lp, lt, 1)[0]:.2f}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
        for ax, (name, rows) in zip(axes, results.items()):
            p = [r[1] for r in rows]
            ax.loglog(p, [r[2]["vjp"] for r in rows], "o-", label="backprop VJP")
            pe = [(r[1], r[2]["explicit"]) for r in rows if "explicit" in r[2]]
            if pe:
                ax.loglog([a for a, _ in pe], [b for _, b in pe], "s--", label="explicit Λ (5.26)")
            for label, q, t in rows:
                ax.annotate(label, (q, t["vjp"]), fontsize=7, xytext=(3, -10), textcoords="offset points")
            ax.set_title(name, fontsize=9)
            ax.set_xlabel("adapted parameters p")
            ax.set_ylabel("µs per step")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle("DNN-ISM step cost by size (DnnIsmCore.step, phase 1, median)", fontsize=10)
        fig.savefig(args.plot, dpi=110)
        print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
