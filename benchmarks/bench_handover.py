"""Cost of the Chapter 9 handover (issue 11): the controller step, the reference and the 90-s run.

Run: python benchmarks/bench_handover.py [--calls 20000] [--blocks 20] [--duration 10] [--full]

Medians over interleaved blocks, µs unless named otherwise:

* the DNN-ISM step of Theorem 9.1 (``DnnIsmCore.step`` with ``panda_handover_config()``: the
  2 x 16 torque-level network, the known M(q) by Cholesky, the leaky gain), with M(q) given
  (the pure numerics) and with the robot-only Drake model plant's CalcMassMatrix in the loop;
* the reference's pieces: the TCP kinematics (pose + Jacobian; numpy DH and the Drake model
  plant the loop uses) and one CLIK step;
* the whole LeafSystem diagram: wall time per simulated second of ``simulate_handover`` over
  ``--duration`` s (default 10), and with ``--full`` the 90-s scenario (issue target: <= 5 min).
"""

import argparse
import time

import numpy as np
from timing import median_us as _median_us


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--blocks", type=int, default=20)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--full", action="store_true")
    args = ap.parse_args()

    from dnnism_drake.control.dnn_ism_math import DnnIsmCore, panda_handover_config
    from dnnism_drake.hri import handover_math as hm
    from dnnism_drake.hri.handover import panda_handover_reference_config, panda_tcp_kinematics
    from dnnism_drake.loops.handover import HandoverLoopConfig, robot_mass_matrix, simulate_handover
    from dnnism_drake.plants.panda.parameters import Q_READY
    from dnnism_drake.plants.panda.station import PandaConfig

    cfg = panda_handover_config()
    M_of = robot_mass_matrix(PandaConfig())
    x = np.r_[Q_READY + 0.1, 0.05 * np.ones(7)]
    M_fixed = M_of(x)
    core_fixed = DnnIsmCore(cfg, known_B=lambda _x: M_fixed)
    core_drake = DnnIsmCore(cfg, known_B=M_of)
    xr, xdr = np.r_[Q_READY, np.zeros(7)], np.zeros(14)
    states = []
    for core in (core_fixed, core_drake):
        s = core.initial_state()
        core.step(s, x, xr, xdr, 0.0)
        states.append(s)
    t = [0.0]

    def step(core, s):
        t[0] += 1e-3
        core.step(s, x, xr, xdr, t[0])

    rows = [("DNN-ISM step, Thm 9.1 (M given)", *_median_us(lambda: step(core_fixed, states[0]), args.calls, args.blocks)),
            ("DNN-ISM step + Drake CalcMassMatrix", *_median_us(lambda: step(core_drake, states[1]), args.calls,
                                                               args.blocks))]
    from dnnism_drake.hri.handover import drake_frame_kinematics
    from dnnism_drake.loops.builders import make_control_plant

    dh = panda_tcp_kinematics()
    kin = drake_frame_kinematics(make_control_plant(PandaConfig(collision_geometry=False)), "panda_ee")
    ref = panda_handover_reference_config()
    R_h = kin(Q_READY)[1]
    r = Q_READY.copy()

    def clik():
        p, R, J = kin(r)
        hm.clik_step(r, J, hm.pose_error(ref.p_star, p, R, R_h), 0.3, ref.q_min, ref.q_max)

    rows.append(("TCP kinematics, numpy DH (pose + Jacobian)", *_median_us(lambda: dh(r), args.calls // 4, args.blocks)))
    rows.append(("TCP kinematics, Drake model plant (used by the loop)", *_median_us(lambda: kin(r), args.calls // 4,
                                                                                    args.blocks)))
    rows.append(("reference: kinematics + pose error + CLIK step", *_median_us(clik, args.calls // 4, args.blocks)))
    print("| piece | median µs | min µs |\n|---|---|---|")
    for name, med, mn in rows:
        print(f"| {name} | {med:.1f} | {mn:.1f} |")

    runs = [("handover loop", args.duration)] + ([("90-s scenario", 90.0)] if args.full else [])
    print("\n| run | simulated s | wall s | wall s per simulated s |\n|---|---|---|---|")
    for name, T in runs:
        c = HandoverLoopConfig(duration=T)
        t0 = time.perf_counter()
        run = simulate_handover(c)
        wall = time.perf_counter() - t0
        print(f"| {name} | {T:g} | {wall:.1f} | {wall / T:.2f} |" + ("" if run.failure is None else f" {run.failure}"))


if __name__ == "__main__":
    main()
