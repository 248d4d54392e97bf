# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Chapter 5 — the DNN-ISM framework, in Drake
#
# This notebook builds the closed loops of Chapter 5 from the library's **public** blocks
# (plants, `DnnIsmController` presets, reference sources, the loop builders and simulator of
# `dnnism_drake.loops`) and plots the equivalents of Figs. 5.2–5.9:
#
# | section | dissertation | here |
# |---|---|---|
# | 1 | §5.5.1, Fig. 5.3: Duffing oscillator, DNN-ISM | `build_dnn_ism_loop(DuffingPlant(), duffing_config(), ...)` |
# | 2 | §5.5.1, Fig. 5.4: conventional SMC comparison | `SmcBaseline` in a `DiagramBuilder` |
# | 3 | §5.5.2, Figs. 5.5–5.7: simulated Panda | `build_panda_dnn_ism(panda_sim_config(), ...)` |
# | 4 | §5.6, Figs. 5.8–5.9: real-robot experiment | its emulation, filtered vs unfiltered u_r |
# | 5 | §5.4.1, Fig. 5.2: deep vs shallow update time | the `dnn-timing` experiment |
# | 6 | beyond the thesis | computed torque / model-based ISM with a wrong model vs model-free DNN-ISM |
#
# The full-length runs, with their metrics and plots, are `dnnism-drake run duffing-dnn-ism`,
# `duffing-smc`, `panda-dnn-ism`, `panda-hardware-emulation`, `dnn-timing`, `panda-model-mismatch`.
# With `DNNISM_TEST_MODE=1` (the test suite) every simulation here is a few simulated seconds at
# most; otherwise the dissertation's durations are used.
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `ch5_dnn_ism.ipynb`: edit either, then `jupytext --sync notebooks/ch5_dnn_ism.py`.

# %%
import dataclasses
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

from dnnism_drake.analysis.metrics import row_norms, window_rms_norm
from dnnism_drake.control.dnn_ism_math import duffing_config, panda_sim_config
from dnnism_drake.control.sources import PiecewiseConstant, SinusoidalTrajectory
from dnnism_drake.experiments import Results, find_experiment
from dnnism_drake.loops import SimulationConfig, build_dnn_ism_loop, build_panda_dnn_ism, build_panda_idc, simulate_loop
from dnnism_drake.plants.duffing import DuffingPlant
from dnnism_drake.plants.panda import PandaConfig
from dnnism_drake.plants.panda.references import panda_disturbance, panda_sim_reference

TEST = os.environ.get("DNNISM_TEST_MODE") == "1"
T_DUFFING = 2.0 if TEST else 40.0     # §5.5.1: 40 s (set-point jump at 20 s)
T_SMC = 2.0 if TEST else 20.0         # Fig. 5.4 shows [6, 20] s
T_PANDA = 1.0 if TEST else 15.0       # §5.5.2: 15 s at 1e-4 s
T_HW = 0.5 if TEST else 60.0          # §5.6: 60 s at 800 Hz
T_TIMING = 0.002 if TEST else 0.1     # 20 / 1000 timed rounds
T_MISMATCH = 0.5 if TEST else 15.0
OUT = Path(tempfile.mkdtemp(prefix="ch5_"))
ch5 = {}                              # the figures this notebook computes (summary at the end)
print("test mode" if TEST else "full length", "- results in", OUT)

# %% [markdown]
# ## 1. Duffing oscillator (§5.5.1, Fig. 5.3)
#
# Plant (2.3) with η_d = 1, disturbance h(t) = 0.1 sin t, x* = [1.25, 0] up to 20 s and [−0.25, 0] after.
# Controller: two 2×16 tanh networks (Γ_Φ = 10, Γ_Ψ = 5), nominal law (5.71), ρ = 0.11 + 0.01 |u_n|,
# ς = 1e-3, sampled at Ts = 1e-4 s (`duffing_config()`; every unreported choice is a documented field).
# The reference is y* = x1* (a `PiecewiseConstant`); the builder feeds x* = [y*, ẏ*] and ẋ* to the
# controller. The integral sliding variable σ = C x − w starts at σ(t0) = 0 although the plant
# starts off the reference: the conventional σ0 = C(x − x*) is −1.25 there. So there is no reaching
# phase: from t0 on, the sliding mode imposes the nominal law's error dynamics, with (5.71) and
# K = [1, 2] ë1 + 2 ė1 + e1 = 0, i.e. e1(t) = e1(0) (1 + t) e^(−t) from e1(0) = −1.25, ė1(0) = 0,
# whatever the (unknown) drift and the disturbance. The full run with its A1 figures is
# `dnnism-drake run duffing-dnn-ism`.

# %%
duffing = DuffingPlant()
duffing_ref = PiecewiseConstant([0.0, 20.0], [[1.25], [-0.25]])
h_duffing = SinusoidalTrajectory(offset=[0.0], amplitude=[0.1], frequency=[1.0], phase=[0.0])
loop = build_dnn_ism_loop(duffing, duffing_config(), duffing_ref, disturbance=h_duffing,
                          disturbance_port=duffing.GetInputPort("h"))
duff = simulate_loop(loop, T_DUFFING, SimulationConfig(integrator="runge_kutta2"))

sigma = duff.sig["sigma"][:, 0]                          # on the sample times t_k (duff.tc)
sigma0 = (duff.x[:, 0] - duff.q_ref[:, 0]) + (duff.x[:, 1] - duff.qd_ref[:, 0])   # C (x − x*), C = [1 1]
ch5["duffing_sigma_t0"] = float(sigma[0])
ch5["duffing_sigma0_t0"] = float(sigma0[0])
ch5["duffing_max_abs_sigma"] = float(np.max(np.abs(sigma)))
ch5["duffing_max_abs_sigma_last_1s"] = float(np.max(np.abs(sigma[duff.tc >= T_DUFFING - 1.0])))
before_jump = duff.t < 20.0
e1 = duff.x[:, 0] - duff.q_ref[:, 0]
e1_nominal = e1[0] * (1.0 + duff.t) * np.exp(-duff.t)           # ë1 + 2 ė1 + e1 = 0
ch5["duffing_max_dev_from_nominal"] = float(np.max(np.abs(e1 - e1_nominal)[before_jump]))
print(f"σ(t0) = {sigma[0]:g} while σ0(t0) = C (x(t0) − x*(t0)) = {sigma0[0]:g}; "
      f"max |σ| over the last second = {ch5['duffing_max_abs_sigma_last_1s']:.2e}; "
      f"max |e1 − e1,nominal| before 20 s = {ch5['duffing_max_dev_from_nominal']:.2e}")

# %%
fig, ax = plt.subplots(4, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
ax[0].plot(duff.tc, sigma); ax[0].set_ylabel("σ"); ax[0].set_ylim(-0.05, 0.05)
ax[1].plot(duff.t, duff.x[:, 0], label="x1"); ax[1].plot(duff.t, duff.q_ref[:, 0], "--", label="x1*")
ax[1].plot(duff.t[before_jump], duff.q_ref[before_jump, 0] + e1_nominal[before_jump], ":", label="nominal x1")
ax[1].plot(duff.t, duff.x[:, 1], label="x2"); ax[1].legend(); ax[1].set_ylabel("x")
ax[2].plot(duff.tc, duff.sig["rho"][:, 0]); ax[2].set_ylabel("ρ")
ax[3].plot(duff.t_log, duff.log["u"][:, 0], label="u"); ax[3].plot(duff.t_log, duff.log["u_n"][:, 0], label="u_n")
ax[3].legend(); ax[3].set_ylabel("u"); ax[3].set_xlabel("t [s]")
fig.suptitle("Fig. 5.3: Duffing oscillator under DNN-ISM")
plt.show()

# %% [markdown]
# ## 2. Conventional SMC comparison (§5.5.1, Fig. 5.4)
#
# u = −ρ sign(σ), σ = (x1 − x1*) + (x2 − x2*), ρ ∈ {0.15, 0.25, 0.5, 0.75}, sampled at Ts = 1e-4 s
# (`SmcBaseline`, a discrete update with zero-order hold). A sliding mode at x1* = 1.25 needs
# ρ > 0.803, so none of these gains keeps σ at zero; unlike the integral σ, the conventional σ
# starts at σ(t0) = −1.25. `log_sampled_output` logs σ on its sample times.

# %%
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Sine

from dnnism_drake.control.smc import SmcBaseline
from dnnism_drake.loops import log_sampled_output

TS = 1e-4


def smc_run(rho, duration):
    b = DiagramBuilder()
    plant = b.AddNamedSystem("duffing", DuffingPlant())
    smc = b.AddNamedSystem("smc", SmcBaseline([1.0, 1.0], rho, TS, num_states=2))
    x_ref = b.AddSystem(ConstantVectorSource([1.25, 0.0]))
    h = b.AddSystem(Sine(amplitude=0.1, frequency=1.0, phase=0.0, size=1))
    b.Connect(plant.GetOutputPort("x"), smc.GetInputPort("x"))
    b.Connect(x_ref.get_output_port(), smc.GetInputPort("x_ref"))
    b.Connect(smc.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
    log = log_sampled_output(b, smc.GetOutputPort("sigma"), TS)     # read back on the sample times
    simulator = Simulator(b.Build())
    ResetIntegratorFromFlags(simulator, "runge_kutta2", TS).set_fixed_step_mode(True)
    simulator.AdvanceTo(duration)
    t, sig = log.read(simulator.get_context())
    return t, sig["value"][:, 0]


smc_runs = {rho: smc_run(rho, T_SMC) for rho in (0.15, 0.25, 0.5, 0.75)}
ch5["smc_sigma_t0"] = [float(s[0]) for _, s in smc_runs.values()]
ch5["smc_max_abs_sigma_last_1s"] = [float(np.max(np.abs(s[t >= T_SMC - 1.0]))) for t, s in smc_runs.values()]
t0 = 0.0 if TEST else 6.0
fig, ax = plt.subplots(figsize=(7, 3), constrained_layout=True)
for rho, (t, s) in smc_runs.items():
    m = t >= t0
    ax.plot(t[m], s[m], lw=0.8, label=f"SMC ρ = {rho:g}")
m = (duff.tc >= t0) & (duff.tc <= T_SMC)
ax.plot(duff.tc[m], sigma[m], "k", lw=1.2, label="DNN-ISM")
ax.set_xlabel("t [s]"); ax.set_ylabel("σ"); ax.legend(fontsize=7, ncol=3)
ax.set_title("Fig. 5.4: σ of the conventional SMC vs DNN-ISM")
plt.show()
for rho, v in zip(smc_runs, ch5["smc_max_abs_sigma_last_1s"]):
    print(f"SMC ρ = {rho:4g}: max |σ| over the last second = {v:.3e}")

# %% [markdown]
# ## 3. Simulated Panda (§5.5.2, Figs. 5.5–5.7)
#
# The project's Panda model (Gaz et al. inertials, reflected rotor inertia on, gravity compensated), the
# reference q*(t) of §5.5.2 (the [UNSURE] constants a1 = π/2, a2 = −π/4, a4 = −5π/6, a6 = π/2, a7 = −π/4)
# and the disturbance h(t) at acceleration level, τ_d = M(q) h. Controller `panda_sim_config()`: 3×16
# nets (Γ_Φ = 50, Γ_Ψ = 250), (5.73) with Kp = Kd = 5 I, ρ = 0.5 + 1.5 ‖u_n‖, Ts = 1e-4 s. The plant is
# continuous, integrated with fixed-step semi-implicit Euler at Ts; q(0) = q*(0), q̇(0) = 0.
# The same loop with your own reference: pass any `pydrake.trajectories.Trajectory` instead of
# `panda_sim_reference()`.
#
# As for the Duffing oscillator, σ(t0) = 0 and the sliding mode imposes the error dynamics of the
# nominal law from t0: with (5.73), ë + Kd ė + Kp e = 0 per joint, e = q − q*. The run starts on
# the reference but at rest, e(0) = 0 and ė(0) = −q̇*(0), so the nominal error is
# e(t) = −q̇*(0) (e^(s1 t) − e^(s2 t)) / (s1 − s2), s1,2 the roots of s² + Kd s + Kp; the measured error
# follows it although the networks start untrained and h(t) acts on the plant.

# %%
traj = panda_sim_reference()
panda_loop = build_panda_dnn_ism(panda_sim_config(), PandaConfig(effort_limits=False, collision_geometry=False),
                                 traj, disturbance=panda_disturbance())
panda = simulate_loop(panda_loop, T_PANDA, SimulationConfig())
sig_norm = row_norms(panda.sig["sigma"])
q_err = panda.q_err_norm


def nominal_error(t, kp, kd):
    """e(t) of ë + kd ė + kp e = 0 from e(0) = 0, ė(0) = −q̇*(0) (kd² > 4 kp: two real roots)."""
    s1, s2 = np.roots([1.0, kd, kp])
    return np.outer((np.exp(s1 * t) - np.exp(s2 * t)) / (s1 - s2), -traj.evaluate(0.0)[1])


KP, KD = panda_sim_config().nominal.kp, panda_sim_config().nominal.kd
e_panda = panda.x[:, :7] - panda.q_ref
e_nominal = nominal_error(panda.t, KP, KD)
ch5["panda_max_norm_e_nominal"] = float(np.max(row_norms(e_nominal)))
ch5["panda_max_dev_from_nominal"] = float(np.max(row_norms(e_panda - e_nominal)))
ch5["panda_failure"] = panda.failure
ch5["panda_norm_sigma_t0"] = float(sig_norm[0])
ch5["panda_max_norm_sigma_after_0p5s"] = float(np.max(sig_norm[panda.tc >= 0.5]))
ch5["panda_max_q_err_after_0p5s"] = float(np.max(q_err[panda.t >= 0.5]))
ch5["panda_max_abs_tau"] = float(np.max(np.abs(panda.sig["u"])))
print(f"||σ(t0)|| = {sig_norm[0]:g}; max ||σ|| after 0.5 s = {ch5['panda_max_norm_sigma_after_0p5s']:.2e}; "
      f"max ||q − q*|| after 0.5 s = {ch5['panda_max_q_err_after_0p5s']:.2e} rad; "
      f"max ||e − e_nominal|| = {ch5['panda_max_dev_from_nominal']:.2e} rad "
      f"(max ||e_nominal|| = {ch5['panda_max_norm_e_nominal']:.2e} rad)")

# %%
t, X, L = panda.t_x_log, panda.x_log, panda.log
q_ref, qd_ref, _ = traj.evaluate(t)
fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
for i in range(7):
    ax[0].plot(t, X[:, i], color=f"C{i}"); ax[0].plot(t, q_ref[:, i], "--", color=f"C{i}", lw=0.8)
    ax[1].plot(t, X[:, 7 + i], color=f"C{i}"); ax[1].plot(t, qd_ref[:, i], "--", color=f"C{i}", lw=0.8)
    ax[2].plot(panda.t_log, L["sigma"][:, i], color=f"C{i}", label=f"σ{i + 1}")
ax[0].set_ylabel("q, q* [rad]"); ax[1].set_ylabel("q̇, q̇* [rad/s]"); ax[2].set_ylabel("σ")
ax[2].set_ylim(-6e-3, 6e-3); ax[2].legend(ncol=7, fontsize=6); ax[2].set_xlabel("t [s]")
fig.suptitle("Fig. 5.5: Panda, tracking and sliding variable")
plt.show()

fig, ax = plt.subplots(4, 1, figsize=(7, 8), sharex=True, constrained_layout=True)
for a, key in zip(ax[:3], ("u_n", "u_r", "u")):
    a.plot(panda.t_log, L[key]); a.set_ylabel(f"{key} [N m]"); a.set_ylim(-20, 20)
ax[3].plot(panda.t_log, L["rho"][:, 0]); ax[3].set_ylabel("ρ"); ax[3].set_xlabel("t [s]")
fig.suptitle("Figs. 5.6–5.7: torques (axes clipped) and the discontinuous gain")
plt.show()

# %% [markdown]
# ## 4. Real-robot experiment, emulated (§5.6, Figs. 5.8–5.9)
#
# Controller at 800 Hz with zero-order hold, Φ̂ 2×16 and Ψ̂ 5×16, Kp = Kd = I, ρ = 1.5 + 0.75 ‖u_n‖, the
# average control (5.67)–(5.68) with μ = 0.01 s on u_r, effort limits on (the plant clamps at 87 / 12 N m).
# The settings are the `panda-hardware-emulation` experiment's default config (read through the
# registry); the loop is built here twice, with and without the filter, to show what it buys: the
# filtered torque changes far less from one sample to the next.

# %%
hw = find_experiment("panda-hardware-emulation").config_type()
hw_runs = {}
for name, ctrl in (("filtered", hw.controller),
                   ("unfiltered", dataclasses.replace(hw.controller, switching=dataclasses.replace(
                       hw.controller.switching, filtered=False)))):
    loop = build_panda_dnn_ism(ctrl, hw.panda, hw.reference.trajectory(), disturbance=hw.disturbance.trajectory(),
                               injection=hw.disturbance.injection)
    hw_runs[name] = simulate_loop(loop, T_HW, hw.simulation)
for name, r in hw_runs.items():
    du_dt = np.abs(np.diff(r.sig["u"], axis=0)) / hw.controller.period
    ch5[f"hw_max_abs_du_dt_{name}"] = float(np.max(du_dt))
    ch5[f"hw_rms_norm_sigma_{name}"] = window_rms_norm(r.tc, r.sig["sigma"], 0.0, duration=T_HW)
    ch5[f"hw_failure_{name}"] = r.failure
    print(f"{name:10s}: max |du/dt| = {ch5[f'hw_max_abs_du_dt_{name}']:.3e} N m/s, "
          f"RMS ||σ|| = {ch5[f'hw_rms_norm_sigma_{name}']:.3e}")

r = hw_runs["filtered"]
fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
for a, key in zip(ax, ("u_n", "u_av", "u")):
    a.plot(r.t_log, r.log[key]); a.set_ylabel(f"{key} [N m]")
ax[2].set_xlabel("t [s]")
fig.suptitle("Fig. 5.9: u_n, the filtered u_r (μ = 0.01 s) and u")
plt.show()

# %% [markdown]
# ## 5. Deep vs shallow update time (§5.4.1, Fig. 5.2)
#
# One full weight update of Φ̂ (v ∈ R^7) and Ψ̂ (A ∈ R^{7×7}) from x ∈ R^15, deep 8×18 vs shallow 1×64,
# with the explicit Λ and dense Γ of Sec. 5.4.1 and with backprop: the `dnn-timing` experiment, run
# through the registry as `dnnism-drake run dnn-timing` does.

# %%
timing = find_experiment("dnn-timing")
res = Results(OUT / "dnn-timing")
cfg = dataclasses.replace(timing.config_type(), duration=T_TIMING, warmup=2 if TEST else 20)
m = timing.run(cfg, res, progress=False)
for k in ("median_us_deep_explicit", "median_us_shallow_explicit", "median_us_deep_backprop",
          "median_us_shallow_backprop"):
    print(f"{k:28s} {m[k]:10.1f}")
display(Image(str(res.path("fig5_2_update_times.png"))))

# %% [markdown]
# ## 6. Beyond the thesis: a wrong model
#
# The plant carries an unknown 2 kg payload and link masses 30 % off. Four controllers track q*(t)
# under the same disturbance: Drake's C++ `InverseDynamicsController` (computed torque, Kp = Kd = 5)
# with the exact model of that plant and with the nominal (wrong) model; the model-based ISM (the
# oracle structure S0: the same sliding mode, f2 and B from the wrong model, no learning); and the
# model-free DNN-ISM. Below: the RMS of ‖q − q*‖ over the second half of the run, and the largest
# distance of e = q − q* from the nominal error dynamics of section 3 (which an exact model with no
# disturbance would follow). Computed torque is only as good as its model and does not reject h;
# both integral sliding modes follow the nominal dynamics, with the wrong model or with none.

# %%
nominal = PandaConfig(effort_limits=False, collision_geometry=False)
wrong = dataclasses.replace(nominal, payload_mass=2.0, mass_scale=[1.3] * 7)
h = panda_disturbance()
mismatch_loops = {
    "IDC, exact model": build_panda_idc(wrong, wrong, traj, kp=5.0, kd=5.0, period=1e-4, disturbance=h),
    "IDC, wrong model": build_panda_idc(nominal, wrong, traj, kp=5.0, kd=5.0, period=1e-4, disturbance=h),
    "ISM, wrong model (S0)": build_panda_dnn_ism(panda_sim_config(model="oracle"), wrong, traj, disturbance=h,
                                                 oracle_model=nominal),
    "DNN-ISM, no model": build_panda_dnn_ism(panda_sim_config(), wrong, traj, disturbance=h),
}
rms_mismatch, dev_mismatch = {}, {}
for name, loop in mismatch_loops.items():
    r = simulate_loop(loop, T_MISMATCH, SimulationConfig())
    e = r.x[:, :7] - r.q_ref
    rms_mismatch[name] = window_rms_norm(r.t, e, T_MISMATCH / 2, duration=T_MISMATCH)
    dev_mismatch[name] = float(np.max(row_norms(e - nominal_error(r.t, KP, KD))))
    print(f"{name:24s} RMS ||q − q*|| = {rms_mismatch[name]:.3e} rad, max ||e − e_nominal|| = "
          f"{dev_mismatch[name]:.3e} rad" + (f"  ({r.failure})" if r.failure else ""))
ch5["mismatch_rms_q_err"] = rms_mismatch
ch5["mismatch_max_dev_from_nominal"] = dev_mismatch

fig, ax = plt.subplots(figsize=(6, 2.5), constrained_layout=True)
ax.barh(list(rms_mismatch), list(rms_mismatch.values())); ax.set_xscale("log")
ax.set_xlabel("RMS ||q − q*|| [rad], second half of the run")
plt.show()

# %% [markdown]
# ## Summary
#
# The figures computed above (the test suite runs this notebook in test mode and checks them).

# %%
for k, v in ch5.items():
    print(f"{k:36s} {v}")
