"""Solve time per sample of the CLF/CBF-QP (6.58) and of the CBF safety filter: closed form vs Drake.

Run: python benchmarks/bench_cbf.py [--samples N] [--joint-limit-run RESULTS_FOLDER]. The rows of each QP are recorded first
(the tank: along an exact-model closed loop of 0.25 s at 5e-4 s toward x* = [0.8, 0.4], both
xi readings; the filter: random states), then every path solves the same rows, timed one
solve at a time and interleaved in one process; medians and p99 in microseconds.
Target (issue 8): median <= 100 us per solve.
"""

import argparse
import dataclasses
import time

import numpy as np

from dnnism_drake.control import cbf_math as cm
from dnnism_drake.control.cbf import CbfSafetyFilter, ClfCbfQp
from dnnism_drake.plants.double_tank import double_tank_drift, double_tank_input_matrix


def _tank_rows(reading, samples, dt=5e-4):
    cfg = cm.tank_clf_cbf_qp_config(reading)
    B = double_tank_input_matrix()
    x, xr, rows = np.array([0.375, 0.375]), np.array([0.8, 0.4]), []
    for _ in range(samples):
        A, b, _, _ = cm.clf_cbf_rows(x, xr, double_tank_drift(x), B, cfg)
        u, _, ok = cm.solve_clf_cbf_qp(A, b, cfg)
        rows.append((A, b))
        x = x + dt * (double_tank_drift(x) + B @ u)  # explicit Euler of the exact model (bench only)
    return cfg, rows


def _time(fn, args_list):
    out = np.empty(len(args_list))
    for i, args in enumerate(args_list):
        t = time.perf_counter()
        fn(*args)
        out[i] = time.perf_counter() - t
    return out * 1e6


def _report(label, times):
    print(f"| {label} | {np.median(times):8.1f} | {np.percentile(times, 99):8.1f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--joint-limit-run", default="",
                    help="a results folder of `dnnism-drake run panda-joint-limit-cbf`: also time its filter")
    args = ap.parse_args()
    n = args.samples
    print("| case | median us | p99 us |")
    print("|---|---|---|")
    for reading in cm.XI_READINGS:
        cfg, rows = _tank_rows(reading, n)
        closed = ClfCbfQp(cfg, num_states=2, period=5e-4)
        drake = ClfCbfQp(cm.tank_clf_cbf_qp_config(reading, solver="drake"), num_states=2, period=5e-4)
        x = np.array([0.5, 0.4])
        t_rows = _time(lambda: cm.clf_cbf_rows(x, [0.8, 0.4], double_tank_drift(x), double_tank_input_matrix(), cfg),
                       [()] * n)
        t_c, t_d = [], []
        for k in range(0, n, 50):  # interleave blocks
            t_c.append(_time(closed.solve_rows, rows[k:k + 50]))
            t_d.append(_time(drake.solve_rows, rows[k:k + 50]))
        dev = max(np.max(np.abs(closed.solve_rows(A, b)[0] - drake.solve_rows(A, b)[0])) for A, b in rows[::10])
        _report(f"tank (6.58), xi {reading}: rows (V, th^, Lie derivatives)", t_rows)
        _report(f"tank (6.58), xi {reading}: closed form / active set", np.concatenate(t_c))
        _report(f"tank (6.58), xi {reading}: Drake Clarabel, persistent program", np.concatenate(t_d))
        print(f"|   max abs difference of u_qp, closed form vs Clarabel: {dev:.1e} | | |")

    rng = np.random.default_rng(0)
    for q, input_set in ((1, "ball"), (2, "ball"), (1, "box")):
        bars = [cm.StateBoundBarrier(index=i, bound=1.0, alpha=5.0) for i in range(q)]
        kw = dict(input_set=input_set, radius=1.0, lower=[-1.0] * 3, upper=[1.0] * 3)
        fc = CbfSafetyFilter(bars, cm.CbfFilterConfig(**kw), num_states=3, num_inputs=3, period=1e-3)
        fd = CbfSafetyFilter(bars, cm.CbfFilterConfig(solver="drake", **kw), num_states=3, num_inputs=3, period=1e-3)
        cases = []
        for _ in range(n):
            x, un, B = rng.uniform(0.5, 1.0, 3), rng.normal(0, 1, 3), np.eye(3) + 0.2 * rng.normal(size=(3, 3))
            G, g, _ = cm.barrier_rows(bars, x, np.zeros(3), B)
            cases.append((un, G, g))
        _report(f"filter m=3, {q} barrier(s), {input_set}: closed form", _time(fc.solve, cases))
        _report(f"filter m=3, {q} barrier(s), {input_set}: Drake Clarabel", _time(fd.solve, cases))
    # Panda-like: 7 joints x 2 position limits (ECBF), torque box, m = 7: random states and
    # nominal torques (most samples active): the dual active set vs the Drake path
    bars = [cm.PositionLimitBarrier(q_index=i, v_index=7 + i, accel_row=i, bound=b * 2.5, side=s, rate=10.0)
            for i in range(7) for b, s in ((1.0, "upper"), (-1.0, "lower"))]
    kw = dict(input_set="box", lower=[-80.0] * 7, upper=[80.0] * 7)
    fp = CbfSafetyFilter(bars, cm.CbfFilterConfig(**kw), num_states=14, num_inputs=7, num_model_rows=7, period=1e-3)
    fpd = CbfSafetyFilter(bars, cm.CbfFilterConfig(solver="drake", **kw), num_states=14, num_inputs=7,
                          num_model_rows=7, period=1e-3)
    cases = []
    for _ in range(n):
        x = np.concatenate([rng.uniform(-2.4, 2.4, 7), rng.normal(0, 1, 7)])
        f, B = rng.normal(0, 1, 7), np.eye(7) * 2.0 + 0.1 * rng.normal(size=(7, 7))
        G, g, _ = cm.barrier_rows(bars, x, f, B)
        cases.append((rng.normal(0, 20, 7), G, g))
    _report("filter Panda-like m=7, 14 ECBF rows, box: dual active set", _time(fp.solve, cases))
    _report("filter Panda-like m=7, 14 ECBF rows, box: Drake Clarabel", _time(fpd.solve, cases))
    _diff(fp.solve, fpd.solve, cases)
    if args.joint_limit_run:
        _joint_limit_cases(args.joint_limit_run, n)


def _diff(a, b, cases):
    d = [np.abs(a(*c)[0] - b(*c)[0]).max() for c in cases if a(*c)[1] and b(*c)[1]]
    print(f"|   max abs difference of u, active set vs Clarabel: {max(d):.1e} | | |")


def _joint_limit_cases(folder, n):
    """The samples of a ``panda-joint-limit-cbf`` run (its timeseries.npz: x, u_nom) with the
    true model of our Panda: the filter of the experiment, both paths."""
    from pathlib import Path

    from dnnism_drake.diagrams import panda_joint_limit_cbf as D
    from dnnism_drake.loops import make_control_plant
    from dnnism_drake.plants.panda.station import PandaConfig

    d = np.load(Path(folder) / "timeseries.npz")
    cfg = D.PandaJointLimitCbfConfig()
    bars = D.joint_limit_barriers(cfg.barrier_rate, cfg.barrier_margin)
    plant = make_control_plant(PandaConfig(effort_limits=False, collision_geometry=False))
    pc = plant.CreateDefaultContext()
    cases = []
    for k in np.linspace(0, d["t"].size - 1, n).astype(int):
        plant.SetPositionsAndVelocities(pc, d["x"][k])
        B = np.linalg.inv(plant.CalcMassMatrix(pc))
        G, g, _ = cm.barrier_rows(bars, d["x"][k], -B @ plant.CalcBiasTerm(pc), B)
        cases.append((d["u_nom"][k], G, g))
    fc = cfg.filter_config()
    paths = {}
    for solver in ("closed_form", "drake"):
        c = dataclasses.replace(fc, solver=solver)
        paths[solver] = CbfSafetyFilter(bars, c, num_states=14, num_inputs=7, num_model_rows=7, period=1e-4)
    active = [c for c in cases if not np.array_equal(paths["closed_form"].solve(*c)[0], c[0])]
    print(f"| panda-joint-limit-cbf run: {len(cases)} samples, {len(active)} active | | |")
    for name, subset in (("all samples", cases), ("active samples", active)):
        _report(f"joint-limit filter, {name}: dual active set", _time(paths["closed_form"].solve, subset))
        _report(f"joint-limit filter, {name}: Drake Clarabel", _time(paths["drake"].solve, subset))
    _diff(paths["closed_form"].solve, paths["drake"].solve, cases)


if __name__ == "__main__":
    main()
