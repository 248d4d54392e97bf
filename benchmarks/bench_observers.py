"""Per-step cost of the Chapter 7-8 observers and of the sliding-mode family (issue 9).

Run: python benchmarks/bench_observers.py [--steps 20000] [--blocks 20]

Each numpy core is stepped on a recorded-like input sequence (a Duffing trajectory under the
§7.4 PI controller with the §7.4 fault, sampled at Ts = 1e-4 s for the UIOs; a 7-channel
double-integrator signal for the SOSM bank), in interleaved blocks of ``steps / blocks``
samples; medians over the blocks of the mean per-step time, in µs:

* S7a: the model-based ISM-UIO (7.2)-(7.7) (:class:`~dnnism_drake.observers.uio_math.UioCore`,
  ``model="known"``);
* S7b: the DNN-ISM UIO (7.8)-(7.15) (2 x 16 tanh, backprop VJP, projection), target <= 50 µs;
* the SOSM UIO bank (8.21)-(8.29), n = 7 channels;
* the super-twisting step and Levant's second-order differentiator, one channel;
* the Drake discrete update of the S7b LeafSystem (the core plus the port and state plumbing).
"""

import argparse
import time

import numpy as np


def _duffing_inputs(n, Ts=1e-4):
    from dnnism_drake.faults import chapter7_actuator_fault
    from dnnism_drake.plants.duffing import duffing_rhs

    fault = chapter7_actuator_fault()
    x, xi, xs, us = np.zeros(2), 0.0, np.empty((n, 2)), np.empty(n)
    for k in range(n):
        u = -3.0 * (x[0] - 1.5) - 3.0 * x[1] - 2.0 * xi
        xs[k], us[k] = x, u
        xi += Ts * (x[0] - 1.5)
        x = x + Ts * duffing_rhs(x, u + float(fault.value(k * Ts)[0]))
    return xs, us


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--blocks", type=int, default=20)
    args = ap.parse_args()
    n, nb = args.steps, args.blocks

    from dnnism_drake.control.differentiator_math import LevantDifferentiatorConfig, levant_initial_state, levant_step
    from dnnism_drake.control.super_twisting_math import sta_step, standard_gains
    from dnnism_drake.observers.sosm_math import SosmUioConfig, SosmUioLaw
    from dnnism_drake.observers.uio_math import UioCore, duffing_model, duffing_uio_config

    Ts = 1e-4
    xs, us = _duffing_inputs(n, Ts)
    cores = {
        "S7a model-based ISM-UIO": (UioCore(duffing_uio_config("known"), duffing_model(known_f2=True)), None),
        "S7b DNN-ISM UIO (2x16 tanh)": (UioCore(duffing_uio_config("dnn"), duffing_model(known_f2=False)), None),
    }
    states = {k: c.initial_state() for k, (c, _) in cores.items()}

    def uio_runner(name):
        core, state = cores[name][0], states[name]

        def run(k0, m):
            for k in range(k0, k0 + m):
                core.step(state, xs[k], us[k:k + 1], k * Ts)
        return run

    sosm = SosmUioLaw(SosmUioConfig(period=1e-3), 7)
    s_state = sosm.initial_state()
    tt = 1e-3 * np.arange(n)
    q = 0.1 * np.sin(np.outer(tt, np.arange(1, 8)))
    qd = 0.1 * np.arange(1, 8) * np.cos(np.outer(tt, np.arange(1, 8)))

    def sosm_run(k0, m):
        for k in range(k0, k0 + m):
            sosm.step(s_state, q[k], qd[k], np.zeros(7), time=k * 1e-3)

    k1, k2 = standard_gains(0.25)
    sig = (xs[:, 0] - 1.5) + xs[:, 1]
    v = np.zeros(1)

    def sta_run(k0, m):
        nonlocal v
        for k in range(k0, k0 + m):
            _, v = sta_step(sig[k:k + 1], v, k1, k2, Ts)

    dcfg = LevantDifferentiatorConfig(order=2, L=1.0, period=Ts, size=1)
    lam = dcfg.resolved_lambdas()
    z = levant_initial_state(np.array([np.sin(0.0)]), 2)

    def lev_run(k0, m):
        nonlocal z
        for k in range(k0, k0 + m):
            z = levant_step(z, np.array([np.sin(k * Ts)]), 1.0, Ts, lam)

    # the Drake update of the S7b block (core + plumbing)
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dnnism_drake.observers.uio import UnknownInputObserver

    builder = DiagramBuilder()
    uio = builder.AddSystem(UnknownInputObserver(duffing_uio_config("dnn"), duffing_model(known_f2=False)))
    sx = builder.AddSystem(ConstantVectorSource(np.array([0.3, 0.1])))
    su = builder.AddSystem(ConstantVectorSource(np.array([0.2])))
    builder.Connect(sx.get_output_port(), uio.GetInputPort("x"))
    builder.Connect(su.get_output_port(), uio.GetInputPort("u"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    uctx = uio.GetMyContextFromRoot(ctx)

    def drake_run(k0, m):
        for k in range(k0, k0 + m):
            ctx.SetTime(k * Ts)
            new = uio.EvalUniquePeriodicDiscreteUpdate(uctx)
            for g in range(new.num_groups()):
                uctx.SetDiscreteState(g, new.get_vector(g).value())

    paths = {**{k: uio_runner(k) for k in cores}, "SOSM UIO bank, n = 7": sosm_run,
             "super-twisting step, m = 1": sta_run, "Levant differentiator, order 2, m = 1": lev_run,
             "S7b LeafSystem discrete update (Drake)": drake_run}
    res = {k: [] for k in paths}
    per = max(1, n // nb)
    for b in range(nb):                               # interleaved blocks: the paths see the same load
        for k, fn in paths.items():
            t0 = time.perf_counter()
            fn(b * per, per)
            res[k].append((time.perf_counter() - t0) / per * 1e6)
    print("| step | median µs | min µs |\n|---|---|---|")
    for k, v_ in res.items():
        print(f"| {k} | {np.median(v_):8.1f} | {np.min(v_):8.1f} |")


if __name__ == "__main__":
    main()
