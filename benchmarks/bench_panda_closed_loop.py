"""Closed-loop realtime factor on the Panda: DNN-ISM (Python) vs Drake's C++ IDC, 1 kHz.

Run: ``python benchmarks/bench_panda_closed_loop.py [--duration 2] [--reps 5] [--plant both]``.

Both loops are the same Diagram except for the controller: the project's Panda station
(reflected inertia on, gravity off, effort limits off, no collision geometry), the §5.5.2
reference q*(t) and disturbance h(t) (τ_d = M(q) h through a C++ ``InverseDynamics``), and

* ``dnn_ism``: :class:`~dnnism_drake.control.dnn_ism.DnnIsmController` with the §5.5.2
  configuration (3 x 16 nets, all layers adapted, two-phase supervisor) at Ts = 1 ms;
* ``idc``: Drake's C++ ``InverseDynamicsController`` (Kp = Kd = 5, the DNN-ISM's nominal
  loop) behind a 1 ms ``ZeroOrderHold``.

Two plants (``--plant``): ``discrete`` = MultibodyPlant with time_step 1 ms (landscape §3.1's
set-up), ``continuous`` = time_step 0 with fixed-step semi-implicit Euler at 0.1 ms (the
plant of ``panda-dnn-ism``). RTF = simulated time / wall time of ``Initialize`` + ``AdvanceTo``;
each repetition builds a fresh Simulator; the controllers alternate within each repetition
(order swapped every repetition) because the 2-core machine is shared and noisy. Reported:
medians, the ratio of the medians (target >= 0.5) and the median of the per-repetition
ratios. The final ||q − q*|| is printed as a sanity check (a diverging loop would be
meaningless to time).
"""

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dnnism_drake.control.dnn_ism_math import panda_sim_config  # noqa: E402
from dnnism_drake.loops import SimulationConfig, build_panda_dnn_ism, build_panda_idc, time_loop  # noqa: E402
from dnnism_drake.plants.panda.references import panda_disturbance, panda_sim_reference  # noqa: E402
from dnnism_drake.plants.panda.station import PandaConfig  # noqa: E402

RATE_PERIOD = 1e-3


def build(kind: str, plant_mode: str):
    traj = panda_sim_reference()
    dist = panda_disturbance()
    ts = RATE_PERIOD if plant_mode == "discrete" else 0.0
    pc = PandaConfig(effort_limits=False, collision_geometry=False, time_step=ts)
    if kind == "dnn_ism":
        loop = build_panda_dnn_ism(panda_sim_config(period=RATE_PERIOD), pc, traj, disturbance=dist,
                                   full_logs=False, log_period=0.1)
    else:
        loop = build_panda_idc(pc, pc, traj, kp=5.0, kd=5.0, period=RATE_PERIOD, disturbance=dist,
                               full_logs=False, log_period=0.1)
    sim = SimulationConfig(step=1e-4 if plant_mode == "continuous" else RATE_PERIOD)
    return loop, sim, traj


def bench(plant_mode: str, duration: float, reps: int) -> dict:
    kinds = ("dnn_ism", "idc")
    rtf = {k: [] for k in kinds}
    err = {}
    for r in range(reps):
        order = kinds if r % 2 == 0 else kinds[::-1]
        for k in order:
            loop, sim, traj = build(k, plant_mode)
            wall, x = time_loop(loop, duration, sim)
            rtf[k].append(duration / wall)
            err[k] = float(np.linalg.norm(x[:7] - traj.value(duration)))
    med = {k: statistics.median(v) for k, v in rtf.items()}
    paired = [a / b for a, b in zip(rtf["dnn_ism"], rtf["idc"])]
    return {"rtf": rtf, "median": med, "ratio_of_medians": med["dnn_ism"] / med["idc"],
            "median_paired_ratio": statistics.median(paired), "final_q_err": err}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per repetition")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--plant", choices=("discrete", "continuous", "both"), default="both")
    args = ap.parse_args(argv)
    modes = ("discrete", "continuous") if args.plant == "both" else (args.plant,)
    print(f"closed-loop RTF at 1 kHz, {args.duration:g} s simulated x {args.reps} repetitions (medians)")
    print(f"{'plant':<11} {'RTF dnn_ism':>12} {'RTF idc':>9} {'ratio':>7} {'paired':>7}  "
          f"{'ms/step dnn':>11} {'ms/step idc':>11}  final ||q-q*|| dnn / idc [rad]")
    for mode in modes:
        res = bench(mode, args.duration, args.reps)
        m = res["median"]
        print(f"{mode:<11} {m['dnn_ism']:>12.2f} {m['idc']:>9.2f} {res['ratio_of_medians']:>7.3f} "
              f"{res['median_paired_ratio']:>7.3f}  {RATE_PERIOD * 1e3 / m['dnn_ism']:>11.3f} "
              f"{RATE_PERIOD * 1e3 / m['idc']:>11.3f}  {res['final_q_err']['dnn_ism']:.2e} / "
              f"{res['final_q_err']['idc']:.2e}")
        print(f"{'':<11} all RTF dnn_ism {[round(v, 2) for v in res['rtf']['dnn_ism']]}, "
              f"idc {[round(v, 2) for v in res['rtf']['idc']]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
