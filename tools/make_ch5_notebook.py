"""Writes notebooks/ch5_dnn_ism.ipynb (cleared outputs) with nbformat.

Run: python tools/make_ch5_notebook.py [OUT]. The notebook is generated so that its cells stay
reviewable as plain Python; edit this script, not the .ipynb."""
import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "notebooks" / "ch5_dnn_ism.ipynb"

cells = []
md = lambda s: cells.append(new_markdown_cell(s.strip("\n")))  # noqa: E731
code = lambda s: cells.append(new_code_cell(s.strip("\n")))  # noqa: E731

md(r"""
# Chapter 5 — the DNN-ISM framework, in Drake

This notebook builds the closed loops of Chapter 5 **by hand** from the library's blocks
(`DiagramBuilder` + plant + `DnnIsmController` + sources + loggers) and plots the equivalents
of Figs. 5.2–5.9:

| section | dissertation | here |
|---|---|---|
| 1 | §5.5.1, Fig. 5.3: Duffing oscillator, DNN-ISM | `DuffingPlant` + `DnnIsmController(duffing_config())` |
| 2 | §5.5.1, Fig. 5.4: conventional SMC comparison | `diagrams.duffing_smc.simulate_smc` |
| 3 | §5.5.2, Figs. 5.5–5.7: simulated Panda | `add_panda` + `DnnIsmController(panda_sim_config())` |
| 4 | §5.6, Figs. 5.8–5.9: real-robot experiment | its emulation, `panda-hardware-emulation` |
| 5 | §5.4.1, Fig. 5.2: deep vs shallow update time | `dnn-timing` |
| 6 | beyond the thesis | model-based IDC with a wrong model vs model-free DNN-ISM |

The full-length runs (and their metrics) are `dnnism-drake run panda-dnn-ism`, `panda-hardware-emulation`,
`dnn-timing`, `panda-model-mismatch`, `duffing-smc`. With `DNNISM_TEST_MODE=1` (the test suite) every
simulation here is a few simulated seconds at most; otherwise the dissertation's durations are used.
""")

code(r"""
import os
import tempfile
from pathlib import Path

import numpy as np
import matplotlib.pyplot as plt
from IPython.display import Image, display

from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Sine

from dnnism_drake.control.dnn_ism import DnnIsmController
from dnnism_drake.control.dnn_ism_math import duffing_config, panda_sim_config
from dnnism_drake.plants.duffing import DuffingPlant
from dnnism_drake.plants.panda import PandaConfig, add_panda
from dnnism_drake.plants.panda.disturbance import add_disturbance_injection
from dnnism_drake.experiments import Results
from diagrams import _ch5_panda as ch5

TEST = os.environ.get("DNNISM_TEST_MODE") == "1"
T_DUFFING = 2.0 if TEST else 40.0     # §5.5.1: 40 s (set-point jump at 20 s)
T_SMC = 2.0 if TEST else 20.0         # Fig. 5.4 shows [6, 20] s
T_PANDA = 1.0 if TEST else 15.0       # §5.5.2: 15 s at 1e-4 s
T_HW = 0.5 if TEST else 60.0          # §5.6: 60 s at 800 Hz
T_TIMING = 0.002 if TEST else 0.1     # 20 / 1000 timed rounds
T_MISMATCH = 0.5 if TEST else 15.0
OUT = Path(tempfile.mkdtemp(prefix="ch5_"))
print("test mode" if TEST else "full length", "- results in", OUT)
""")

md(r"""
## 1. Duffing oscillator (§5.5.1, Fig. 5.3)

Plant (2.3) with η_d = 1, disturbance h(t) = 0.1 sin t, x* = [1.25, 0] up to 20 s and [−0.25, 0] after.
Controller: two 2×16 tanh networks (Γ_Φ = 10, Γ_Ψ = 5), nominal law (5.71), ρ = 0.11 + 0.01 |u_n|,
ς = 1e-3, sampled at Ts = 1e-4 s (`duffing_config()`; every unreported choice is a documented field).
The values come from the `duffing-dnn-ism` experiment's config; the set point is a piecewise-constant
`TrajectorySource`, and σ = C x − w (identity I1) makes its jump harmless. The full run with its A1
figures is `dnnism-drake run duffing-dnn-ism`.
""")

code(r"""
from diagrams import duffing_dnn_ism
from dnnism_drake.control.sources import piecewise_constant_source, piecewise_constant_value

def duffing_loop(duration):
    # the Fig. 5.1 loop on the Duffing oscillator, with the values of the duffing-dnn-ism config
    exp = duffing_dnn_ism.DuffingDnnIsmConfig()
    cfg = exp.controller                                  # = duffing_config(): §5.5.1
    b = DiagramBuilder()
    plant = b.AddNamedSystem("duffing", DuffingPlant(exp.plant))
    ctrl = b.AddNamedSystem("dnn_ism", DnnIsmController(cfg))
    ref = b.AddNamedSystem("x_ref", piecewise_constant_source(exp.reference_times, exp.reference_values))
    h = b.AddNamedSystem("h", Sine(np.array([exp.h_amplitude]), np.array([exp.h_frequency]),
                                   np.array([exp.h_phase])))
    b.Connect(plant.GetOutputPort("x"), ctrl.GetInputPort("x"))
    b.Connect(ref.get_output_port(), ctrl.GetInputPort("x_ref"))      # xdot_ref left at 0
    b.Connect(ctrl.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
    log_x = LogVectorOutput(plant.GetOutputPort("x"), b, 1e-3)
    log_s = LogVectorOutput(ctrl.GetOutputPort("signals"), b, 1e-3)
    diagram = b.Build()
    sim = Simulator(diagram)
    ResetIntegratorFromFlags(sim, exp.integrator, exp.max_step).set_fixed_step_mode(True)
    sim.AdvanceTo(duration)
    ctx = sim.get_context()
    L = ctrl.core.layout
    lx, ls = log_x.FindLog(ctx), log_s.FindLog(ctx)
    S = ls.data().T
    t = lx.sample_times()
    return dict(t=t, x=lx.data().T, sigma=S[:, L.sigma][:, 0], u=S[:, L.u][:, 0],
                u_n=S[:, L.u_n][:, 0], rho=S[:, L.rho][:, 0], phase=S[:, L.phase][:, 0],
                t1=S[-1, L.t1][0],
                x_ref=np.array([piecewise_constant_value(exp.reference_times, exp.reference_values, tk)[0]
                                for tk in t]))

duff = duffing_loop(T_DUFFING)
print(f"t1 = {duff['t1']:.3f} s, max |sigma| over the last second = "
      f"{np.max(np.abs(duff['sigma'][duff['t'] > T_DUFFING - 1])):.2e}")
""")

code(r"""
fig, ax = plt.subplots(4, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
ax[0].plot(duff["t"], duff["sigma"]); ax[0].set_ylabel("σ"); ax[0].set_ylim(-0.05, 0.05)
ax[1].plot(duff["t"], duff["x"][:, 0], label="x1"); ax[1].plot(duff["t"], duff["x_ref"], "--", label="x1*")
ax[1].plot(duff["t"], duff["x"][:, 1], label="x2"); ax[1].legend(); ax[1].set_ylabel("x")
ax[2].plot(duff["t"], duff["rho"]); ax[2].set_ylabel("ρ")
ax[3].plot(duff["t"], duff["u"], label="u"); ax[3].plot(duff["t"], duff["u_n"], label="u_n"); ax[3].legend()
ax[3].set_ylabel("u"); ax[3].set_xlabel("t [s]")
fig.suptitle("Fig. 5.3: Duffing oscillator under DNN-ISM")
plt.show()
""")

md(r"""
## 2. Conventional SMC comparison (§5.5.1, Fig. 5.4)

u = −ρ sign(σ), σ = (x1 − x1*) + (x2 − x2*), ρ ∈ {0.15, 0.25, 0.5, 0.75}. A sliding mode at x1* = 1.25 needs
ρ > 0.803, so none of these gains keeps σ at zero; the DNN-ISM σ of section 1 is drawn beside.
""")

code(r"""
import dataclasses
from diagrams import duffing_smc

smc_cfg = dataclasses.replace(duffing_smc.DuffingSmcConfig(), duration=T_SMC)
smc_logs = [duffing_smc.simulate_smc(smc_cfg, rho) for rho in smc_cfg.rhos]
fig, ax = plt.subplots(figsize=(7, 3), constrained_layout=True)
t0 = 0.0 if TEST else 6.0
for log in smc_logs:
    m = log.t >= t0
    ax.plot(log.t[m], log.sigma[m], lw=0.8, label=log.label)
m = (duff["t"] >= t0) & (duff["t"] <= T_SMC)
ax.plot(duff["t"][m], duff["sigma"][m], "k", lw=1.2, label="DNN-ISM")
ax.set_xlabel("t [s]"); ax.set_ylabel("σ"); ax.legend(fontsize=7, ncol=3)
ax.set_title("Fig. 5.4: σ of the conventional SMC vs DNN-ISM")
plt.show()
""")

md(r"""
## 3. Simulated Panda (§5.5.2, Figs. 5.5–5.7)

The project's Panda model (Gaz et al. inertials, reflected rotor inertia on, gravity compensated), the
reference q*(t) of §5.5.2 (the [UNSURE] constants a1 = π/2, a2 = −π/4, a4 = −5π/6, a6 = π/2, a7 = −π/4) and
the disturbance h(t) at acceleration level, τ_d = M(q) h. Controller: 3×16 nets (Γ_Φ = 50, Γ_Ψ = 250),
(5.73) with Kp = Kd = 5 I, ρ = 0.5 + 1.5 ‖u_n‖, Ts = 1e-4 s. The plant is continuous, integrated with
fixed-step semi-implicit Euler at Ts; q(0) = q*(0), q̇(0) = 0.
""")

code(r"""
cfg = panda_sim_config()
traj = ch5.panda_sim_reference()
b = DiagramBuilder()
panda = add_panda(b, PandaConfig(effort_limits=False, collision_geometry=False))
ctrl = b.AddNamedSystem("dnn_ism", DnnIsmController(cfg))
x_ref, xdot_ref = ch5.add_reference_source(b, traj)                  # Sine + offset, C++ blocks
h, _, _ = ch5.add_trajectory_source(b, ch5.panda_disturbance(), "h")
add_disturbance_injection(b, panda, h, "acceleration")               # τ_d = M(q) h (C++ blocks)
b.Connect(panda.state_output, ctrl.GetInputPort("x"))
b.Connect(x_ref, ctrl.GetInputPort("x_ref"))
b.Connect(xdot_ref, ctrl.GetInputPort("xdot_ref"))
b.Connect(ctrl.GetOutputPort("u"), panda.actuation_input)
log_x = LogVectorOutput(panda.state_output, b, 1e-3)
log_s = LogVectorOutput(ctrl.GetOutputPort("signals"), b, 1e-3)
diagram = b.Build()

sim = Simulator(diagram)
ctx = sim.get_mutable_context()
pc = panda.plant.GetMyMutableContextFromRoot(ctx)
panda.plant.SetPositions(pc, traj.value(0.0))                       # q(0) = q*(0), q̇(0) = 0
ResetIntegratorFromFlags(sim, "semi_explicit_euler", cfg.period).set_fixed_step_mode(True)
sim.AdvanceTo(T_PANDA)

L = ctrl.core.layout
lx, ls = log_x.FindLog(ctx), log_s.FindLog(ctx)
t, X, S = lx.sample_times(), lx.data().T, ls.data().T
q_ref, qd_ref, _ = traj.evaluate(t)
sig = S[:, L.sigma]
print(f"t1 = {S[-1, L.t1][0]:.3f} s; max ||σ|| after 0.5 s = {np.max(np.linalg.norm(sig[t > 0.5], axis=1)):.2e}; "
      f"||q − q*|| at the end = {np.linalg.norm(X[-1, :7] - q_ref[-1]):.2e} rad")
""")

code(r"""
fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
for i in range(7):
    ax[0].plot(t, X[:, i], color=f"C{i}"); ax[0].plot(t, q_ref[:, i], "--", color=f"C{i}", lw=0.8)
    ax[1].plot(t, X[:, 7 + i], color=f"C{i}"); ax[1].plot(t, qd_ref[:, i], "--", color=f"C{i}", lw=0.8)
    ax[2].plot(t, sig[:, i], color=f"C{i}", label=f"σ{i + 1}")
ax[0].set_ylabel("q, q* [rad]"); ax[1].set_ylabel("q̇, q̇* [rad/s]"); ax[2].set_ylabel("σ")
ax[2].set_ylim(-6e-3, 6e-3); ax[2].legend(ncol=7, fontsize=6); ax[2].set_xlabel("t [s]")
fig.suptitle("Fig. 5.5: Panda, tracking and sliding variable")
plt.show()

fig, ax = plt.subplots(4, 1, figsize=(7, 8), sharex=True, constrained_layout=True)
for a, key in zip(ax[:3], ("u_n", "u_r", "u")):
    a.plot(t, S[:, getattr(L, key)]); a.set_ylabel(f"{key} [N m]"); a.set_ylim(-20, 20)
ax[3].plot(t, S[:, L.rho][:, 0]); ax[3].set_ylabel("ρ"); ax[3].set_xlabel("t [s]")
fig.suptitle("Figs. 5.6–5.7: torques (axes clipped) and the discontinuous gain")
plt.show()
""")

md(r"""
The full 15 s run with its A3 figures (and the same seed with the weights frozen at t0, and the
rotor-inertia-off variant) is the experiment `panda-dnn-ism`; here is a short version of it:
""")

code(r"""
from diagrams import panda_dnn_ism

res = Results(OUT / "panda-dnn-ism")
m = panda_dnn_ism.run(dataclasses.replace(panda_dnn_ism.PandaDnnIsmConfig(), duration=T_PANDA,
                                          rotor_off_variant=False), res, progress=False)
for k in ("t1", "max_norm_sigma_after_2s", "max_norm_q_err_after_5s", "mean_rho_5_15", "mean_rho_5_15_frozen",
          "max_abs_tau", "diverged", "wall_time_s"):
    print(f"{k:28s} {m[k]}")
display(Image(str(res.path("fig5_7_rho.png"))))
""")

md(r"""
## 4. Real-robot experiment, emulated (§5.6, Figs. 5.8–5.9)

Controller at 800 Hz with zero-order hold, Φ̂ 2×16 and Ψ̂ 5×16, Kp = Kd = I, ρ = 1.5 + 0.75 ‖u_n‖, the
average control (5.67)–(5.68) with μ = 0.01 s on u_r, effort limits on (the plant clamps at 87 / 12 N m).
A second run without the filter shows what it buys (A4).
""")

code(r"""
from diagrams import panda_hardware_emulation as hw

res = Results(OUT / "panda-hardware-emulation")
m = hw.run(dataclasses.replace(hw.PandaHardwareEmulationConfig(), duration=T_HW), res, progress=False)
for k in ("rms_norm_sigma_40_60", "rms_norm_sigma_40_60_unfiltered", "max_norm_q_err_40_60",
          "max_abs_tau", "max_abs_du_dt", "max_abs_du_dt_unfiltered", "phase2_reached"):
    print(f"{k:34s} {m[k]}")
display(Image(str(res.path("fig5_8_tracking.png"))))
display(Image(str(res.path("fig5_9_control.png"))))
""")

md(r"""
## 5. Deep vs shallow update time (§5.4.1, Fig. 5.2)

One full weight update of Φ̂ (v ∈ R^7) and Ψ̂ (A ∈ R^{7×7}) from x ∈ R^15, deep 8×18 vs shallow 1×64,
with the explicit Λ and dense Γ of Sec. 5.4.1 and with backprop.
""")

code(r"""
from diagrams import dnn_timing

res = Results(OUT / "dnn-timing")
m = dnn_timing.run(dataclasses.replace(dnn_timing.DnnTimingConfig(), duration=T_TIMING,
                                       warmup=2 if TEST else 20), res, progress=False)
for k in ("median_us_deep_explicit", "median_us_shallow_explicit", "median_us_deep_backprop",
          "median_us_shallow_backprop"):
    print(f"{k:28s} {m[k]:10.1f}")
display(Image(str(res.path("fig5_2_update_times.png"))))
""")

md(r"""
## 6. Beyond the thesis: a wrong model

Drake's C++ `InverseDynamicsController` with the exact model, the same controller on a plant with an
unknown 2 kg payload and link masses 30 % off, and the model-free DNN-ISM on that plant.
""")

code(r"""
from diagrams import panda_model_mismatch as mm

res = Results(OUT / "panda-model-mismatch")
cfg_mm = dataclasses.replace(mm.PandaModelMismatchConfig(), duration=T_MISMATCH, stiff_variant=not TEST,
                             rms_window_start=0.25 if TEST else 5.0)
m = mm.run(cfg_mm, res, progress=False)
for k in ("rms_q_err_idc_exact", "rms_q_err_idc_mismatch", "rms_q_err_dnn_ism_mismatch"):
    print(f"{k:30s} {m[k]:.3e} rad")
display(Image(str(res.path("model_mismatch.png"))))
""")

nb = new_notebook(cells=cells)
nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
nb.metadata["language_info"] = {"name": "python"}
OUT.parent.mkdir(parents=True, exist_ok=True)
nbformat.write(nb, OUT)
print("wrote", OUT)
