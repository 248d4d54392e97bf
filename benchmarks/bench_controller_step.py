"""Per-step cost of the composite DNN-ISM controller in the Panda configuration (issue target).

Run: ``python benchmarks/bench_controller_step.py [--steps N] [--reps R]``.

Configuration (spec-ch5 §3.3): n = 14, m = 7, Phi_hat 14 -> 3x16 -> 7, Psi_hat 14 -> 3x16 -> 49,
phase 1 with adaptation (supervisor off), unit vector, constant gain, (5.73) with LU/pinv.
The states fed to the controller come from a closed loop with a synthetic Panda-like plant
(q'' = f2(q, q') + B(q) u + h, B = M(q)^-1 with eig in about [0.5, 4]; numpy, not timed), so
sigma, u_n and the weights evolve as in a real run (the projection stays inactive, as in
review-ch5 §2.2).

Reported (medians over repetitions, measured interleaved in one process because the
2-core machine is shared and noisy):

* ``core``: :meth:`DnnIsmCore.step` (backprop VJP, both networks as one block-diagonal
  :class:`~dnnism_drake.control.fused_pair.FusedPair`), the target is <= 50 µs;
* ``separate``: the same step with two :class:`~dnnism_drake.networks.MlpWorkspace`
  (``fuse=False``; the implementation before the fused pair), for the before/after ratio;
* ``explicit``: the same step with the explicit Kronecker Lambda_j (``vjp="explicit"``),
  quoted as a ratio to ``core``;
* ``reference`` (with ``--against REV``): the same step of the controller at git revision REV
  (e.g. ``--against HEAD`` for "before my change"), imported from a temporary export of that
  revision under the package name ``dnnism_drake_ref`` and timed interleaved with ``core`` on
  the same inputs (its own warm-up replay), so before/after is one run on one machine state;
* ``leaf``: the full Drake discrete update of :class:`DnnIsmController` (event dispatch,
  state copies, input evaluation), per simulated step of a diagram holding only the
  controller fed the same recorded inputs by C++ trajectory sources (wall time per step,
  the mean over the run, not a median).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

# single-threaded BLAS: the explicit-Lambda products are large enough for OpenBLAS to spawn
# threads, which on a shared 2-core machine makes them erratic (set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from dnnism_drake.control.dnn_ism_math import DnnIsmCore, panda_sim_config
from dnnism_drake.control.gains_math import SupervisorConfig


def bench_config(**kw):
    cfg = panda_sim_config(**kw)
    return dataclasses.replace(cfg, supervisor=SupervisorConfig(enabled=False))


def record_inputs(steps: int, seed: int = 0):
    """Closed loop with a synthetic plant; returns the (x, x_ref, xdot_ref, t) sequence."""
    cfg = bench_config()
    core = DnnIsmCore(cfg)
    s = core.initial_state()
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(7, 7))
    M0 = A @ A.T / 7 + 0.5 * np.eye(7)
    dt = cfg.period
    a = np.array([np.pi / 2, -np.pi / 4, 0.0, -5 * np.pi / 6, 0.0, np.pi / 2, -np.pi / 4])

    def ref(t):
        q = a + np.array([np.sin(t), 0.1 * np.cos(t), 0.1 * np.sin(2 * t), 0, 0, np.cos(2 * t), 0])
        qd = np.array([np.cos(t), -0.1 * np.sin(t), 0.2 * np.cos(2 * t), 0, 0, -2 * np.sin(2 * t), 0])
        qdd = np.array([-np.sin(t), -0.1 * np.cos(t), -0.4 * np.sin(2 * t), 0, 0, -4 * np.cos(2 * t), 0])
        return np.concatenate([q, qd]), np.concatenate([qd, qdd])

    x = ref(0.0)[0].copy()
    x[7:] = 0.0
    out = []
    for k in range(steps):
        t = k * dt
        xr, xdr = ref(t)
        out.append((x.copy(), xr, xdr, t))
        core.step(s, x, xr, xdr, t)
        u = s[core.layout.u]
        q, qd = x[:7], x[7:]
        M = M0 + 0.2 * np.diag(np.cos(q))
        h = np.array([0.1 * np.sin(5 * t), 0.05 + 0.05 * np.cos(8 * t), 0.2, 0, 0.075 * np.sin(2 * t), 0,
                      0.01 * np.cos(10 * t)])
        qdd = np.linalg.solve(M, u - 0.1 * qd * np.abs(qd)) + h
        x = np.concatenate([q + dt * (qd + dt * qdd), qd + dt * qdd])
    return out, s, core


def time_core(core, inputs, state0):
    s = core.buffer                      # the LeafSystem steps this array in place (no copies)
    s[:] = state0
    ts = np.empty(len(inputs))
    step = core.step
    pc = time.perf_counter
    for i, (x, xr, xdr, t) in enumerate(inputs):
        t0 = pc()
        step(s, x, xr, xdr, t)
        ts[i] = pc() - t0
    return float(np.median(ts)) * 1e6, s.copy()


def time_leaf(cfg, inputs, state0):
    """Wall time per simulated step of a diagram holding only the controller, fed the
    recorded inputs by C++ zero-order-hold trajectory sources (no Python outside the
    controller), starting from ``state0`` at the time of the first input."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    from dnnism_drake.control.dnn_ism import DnnIsmController

    b = DiagramBuilder()
    c = b.AddNamedSystem("controller", DnnIsmController(cfg))
    times = np.array([t for *_, t in inputs] + [inputs[-1][3] + cfg.period])
    for i, port in enumerate(("x", "x_ref", "xdot_ref")):
        data = np.array([inp[i] for inp in inputs] + [inputs[-1][i]]).T
        src = b.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, data)))
        b.Connect(src.get_output_port(), c.GetInputPort(port))
    diagram = b.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    ctx.SetTime(times[0])
    c.set_state_vector(c.GetMyContextFromRoot(ctx), state0)
    sim.Initialize()
    n = len(inputs) - 1
    t0 = time.perf_counter()
    sim.AdvanceTo(times[0] + (n - 0.5) * cfg.period)
    return (time.perf_counter() - t0) / n * 1e6


def import_reference(rev: str):
    """``dnnism_drake_ref.control.dnn_ism_math`` of git revision ``rev`` (a temporary export)."""
    import importlib
    import io
    import subprocess
    import sys
    import tarfile
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    data = subprocess.run(["git", "archive", rev, "dnnism_drake"], cwd=root, check=True, capture_output=True).stdout
    tmp = Path(tempfile.mkdtemp(prefix="bench_ref_"))
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(tmp, filter="data")
    (tmp / "dnnism_drake").rename(tmp / "dnnism_drake_ref")
    for f in (tmp / "dnnism_drake_ref").rglob("*.py"):
        f.write_text(f.read_text().replace("dnnism_drake", "dnnism_drake_ref"))
    sys.path.insert(0, str(tmp))
    return importlib.import_module("dnnism_drake_ref.control.dnn_ism_math")


def reference_core(mod):
    cfg = mod.panda_sim_config()
    sup = type(cfg.supervisor)(enabled=False)
    return mod.DnnIsmCore(dataclasses.replace(cfg, supervisor=sup))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="timed steps per repetition")
    ap.add_argument("--reps", type=int, default=7, help="repetitions (medians of the medians)")
    ap.add_argument("--against", default=None, help="git revision to time interleaved as 'reference' (before/after)")
    args = ap.parse_args()
    inputs, _, _ = record_inputs(5000 + args.steps)
    warm, timed = inputs[:5000], inputs[5000:]
    cores = {"core": DnnIsmCore(bench_config()), "explicit": DnnIsmCore(bench_config(vjp="explicit")),
             "separate": DnnIsmCore(bench_config(), fuse=False)}
    # warm state: replay the warm-up through the backprop core (identical maths)
    s = cores["core"].initial_state()
    for x, xr, xdr, t in warm:
        cores["core"].step(s, x, xr, xdr, t)
    state0 = s
    res = {k: [] for k in ("core", "separate", "explicit", "leaf")}
    sep0 = cores["separate"].initial_state()
    cores["separate"].set_weights(sep0, *cores["core"].weights(state0))
    L, Ls = cores["core"].layout, cores["separate"].layout
    sep0[: L.block_norms2.start] = state0[: L.block_norms2.start]
    sep0[Ls.initialized.start:Ls.theta.start] = state0[L.initialized.start:L.theta.start]
    leaf_cfg = bench_config()
    ref_core = ref0 = None
    if args.against:
        ref_core = reference_core(import_reference(args.against))
        ref0 = ref_core.initial_state()
        for x, xr, xdr, t in warm:
            ref_core.step(ref0, x, xr, xdr, t)
        res["reference"] = []
    for _ in range(args.reps):
        if ref_core is not None:
            res["reference"].append(time_core(ref_core, timed, ref0)[0])
        res["core"].append(time_core(cores["core"], timed, state0)[0])
        res["separate"].append(time_core(cores["separate"], timed, sep0)[0])
        res["explicit"].append(time_core(cores["explicit"], timed[: max(200, args.steps // 10)], state0)[0])
        res["leaf"].append(time_leaf(leaf_cfg, timed, state0))
    med = {k: float(np.median(v)) for k, v in res.items()}
    best = {k: float(np.min(v)) for k, v in res.items()}
    L = cores["core"].layout
    print("DnnIsmController per-step cost, Panda configuration (n=14, m=7, 3x16 nets, phase 1)")
    print(f"  norm ratio max||theta_b||/(Vbar+alpha) at the timed state: {state0[L.i_norm_ratio]:.3f}")
    print(f"  core (DnnIsmCore.step, backprop)   median {med['core']:8.1f} µs   (target <= 50 µs)")
    print(f"  same step, two MlpWorkspace        median {med['separate']:8.1f} µs   "
          f"(before the fused pair; ratio {med['separate'] / med['core']:.2f})")
    print(f"  explicit Lambda (same step)        median {med['explicit']:8.1f} µs   "
          f"ratio explicit/core = {med['explicit'] / med['core']:.1f}")
    print(f"  LeafSystem update (with Drake)     median {med['leaf']:8.1f} µs   "
          f"Drake overhead = {med['leaf'] - med['core']:.1f} µs")
    if ref_core is not None:
        print(f"  reference ({args.against})             median {med['reference']:8.1f} µs   "
              f"ratio core/reference = {med['core'] / med['reference']:.2f}")
    print(f"  least-disturbed repetition: core {best['core']:.1f} µs, separate {best['separate']:.1f} µs, "
          f"explicit {best['explicit']:.1f} µs, leaf {best['leaf']:.1f} µs")
    print("  per-repetition medians:", {k: [round(v, 1) for v in vs] for k, vs in res.items()})


if __name__ == "__main__":
    main()
