"""Solve time of the scheme-B MPC QP (§6.2, spec-ch6 §4.3) at the Duffing horizon N = 20:
the persistent MathematicalProgram (built once, UpdateCoefficients + warm start) vs a program
rebuilt at every solve, interleaved in the same run on the same problems.

Run: python benchmarks/bench_mpc.py [--solves 600] [--solver osqp|clarabel]

The problems are the 600 MPC instants of a 30 s Duffing run (§6.2.3 set points 0.5 / 1.95 /
0.35, h = 0 here) closed by the MPC itself, with the exact model standing in for the DNN
(f2 = x1(1 - x1^2) - x2, B = 1), so both paths see the same, realistic sequence of QPs,
including the stretch where the tightened state bound 1.79525 is active. Times are wall
times of ``MpcQpSolver.solve`` (model linearisation, row assembly, coefficient update or
rebuild, solver call). ``persistent+kkt`` is the persistent program with ``kkt_shortcut``
(closed-form equality-only solution when no bound is active, the solver otherwise). The target (issue 8) is median <= 1 ms and p99 <= 3 ms for the
persistent program.
"""

import argparse
import dataclasses

import numpy as np

from dnnism_drake.control.mpc import STATUS_FAILED, STATUS_KKT, MpcQpSolver
from dnnism_drake.control.mpc_math import duffing_mpc_config


def _f2(x):
    return x[0] * (1.0 - x[0] ** 2) - x[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solves", type=int, default=600)
    ap.add_argument("--solver", default="clarabel", choices=("osqp", "clarabel"),
                    help="the primary solver (the preset's is clarabel; osqp = spec §4.3 default)")
    args = ap.parse_args()
    cfg = dataclasses.replace(duffing_mpc_config(), solver=args.solver)
    persistent, rebuilt = MpcQpSolver(cfg), MpcQpSolver(cfg, rebuild=True)
    shortcut = MpcQpSolver(dataclasses.replace(cfg, kkt_shortcut=True))
    qp = persistent.qp
    x = np.zeros(2)
    warm = None
    names = ("persistent", "rebuilt", "persistent+kkt")
    times = {k: [] for k in names}
    status = {k: [] for k in names}
    du, dk = [], []
    for k in range(args.solves):
        t = k * cfg.period
        xr = np.array([0.5 if t < 10 else (1.95 if t < 20 else 0.35), 0.0])
        f, B = [_f2(x)], [1.0]
        order = [("persistent", persistent), ("rebuilt", rebuilt), ("persistent+kkt", shortcut)]
        order = order[k % 3:] + order[:k % 3]  # rotate who goes first
        sol = {}
        for name, solver in order:
            z, st, sec = solver.solve(x, xr, f, B, None if name == "rebuilt" else warm)
            times[name].append(sec)
            status[name].append(st)
            sol[name] = z
        z = sol["persistent"]
        if sol["rebuilt"] is not None and z is not None:
            du.append(abs(z[0] - sol["rebuilt"][0]))
        if sol["persistent+kkt"] is not None and z is not None:
            dk.append(abs(z[0] - sol["persistent+kkt"][0]))
        warm = qp.shifted(z) if z is not None else None
        u = z[0] if z is not None else 0.0
        for _ in range(int(round(cfg.period / 1e-4))):  # the plant over one MPC period, Euler 1e-4 s
            x = x + 1e-4 * np.array([x[1], _f2(x) + u])
    print(f"MPC QP, N = {cfg.horizon}, {qp.nz} variables, solver {args.solver}, {args.solves} solves")
    print(f"{'program':15s} {'median ms':>10s} {'p99 ms':>8s} {'max ms':>8s} {'failed':>7s} {'fallback':>9s} {'kkt':>5s}")
    med = {}
    for name in names:
        a = np.array(times[name]) * 1e3
        s = np.array(status[name])
        med[name] = np.median(a)
        print(f"{name:15s} {np.median(a):10.3f} {np.percentile(a, 99):8.3f} {a.max():8.3f} "
              f"{int(np.sum(s == STATUS_FAILED)):7d} {int(np.sum(s == 2.0)):9d} {int(np.sum(s == STATUS_KKT)):5d}")
    print(f"ratio rebuilt/persistent (median): {med['rebuilt'] / med['persistent']:.2f}")
    print(f"max |u0 persistent - u0 rebuilt|: {max(du) if du else float('nan'):.2e}")
    print(f"max |u0 persistent - u0 persistent+kkt|: {max(dk) if dk else float('nan'):.2e}")


if __name__ == "__main__":
    main()
