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
# # Chapter 7 — ISM and DNN-ISM unknown-input observers, in Drake
#
# Chapter 7 turns the integral sliding mode around: instead of rejecting an unknown input, an
# observer slides on σ = 0 and its equivalent output injection v̂_eq *is* the unknown input (an
# actuator fault). This notebook builds the observer loop of §7.4 by hand in a `DiagramBuilder` from
# the library's **public** blocks, checks it against the packaged experiment, and compares the
# sliding-mode family on the Duffing oscillator:
#
# | section | dissertation | here |
# |---|---|---|
# | 1 | §7.2–7.4, Fig. 7.2: model-based ISM-UIO and DNN-ISM UIO, actuator fault on the Duffing oscillator | built by hand: `DuffingPlant`, the §7.4 PI controller, `ActuatorFaultInjector`, `UnknownInputObserver` (`model="known"` and `model="dnn"`, reading A of (7.8)) |
# | 2 | §7.4 as a packaged experiment, readings A and B (T7-6) | `dnnism_drake.diagrams.duffing_uio` (`run`), compared sample for sample |
# | 3 | beyond the thesis: relay, boundary-layer, super-twisting SMC and DNN-ISM on the Duffing | `dnnism_drake.diagrams.duffing_smc_family` |
#
# The full-length runs, with their metrics and plots, are `dnnism-drake run duffing-uio` and
# `duffing-smc-family`. With `DNNISM_TEST_MODE=1` (the test suite) the observer runs are cut to 3 s
# (and 0.3 s for the module cross-check) and the SMC family to 6.5 s (the super-twisting's reaching
# phase ends near 5.1 s: a shorter run would show no 2-sliding mode on its last second); otherwise the 20 s of §7.4 and
# of the family experiment are used.
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `ch7_observers.ipynb`: edit either, then `jupytext --sync notebooks/ch7_observers.py`.

# %%
import dataclasses
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

TEST = os.environ.get("DNNISM_TEST_MODE") == "1"
T_UIO = 3.0 if TEST else 20.0         # §7.4: 20 s at 1e-4 s (the fault's second term stops at 15 s)
T_MODULE = 0.3 if TEST else 2.0       # the packaged experiment, compared with the hand-built diagram
T_SMC = 6.5 if TEST else 20.0         # duffing-smc-family: 20 s (window [6, 20] s); the STA slides from ~5.1 s
OUT = Path(tempfile.mkdtemp(prefix="ch7_"))
ch7 = {}                              # the figures this notebook computes (summary at the end)
print("test mode" if TEST else "full length", "- results in", OUT)

# %% [markdown]
# ## 1. The ISM / DNN-ISM unknown-input observer by hand (§7.2–7.4, Fig. 7.2)
#
# **Plant** (2.3): the Duffing oscillator ẋ1 = x2, ẋ2 = f2(x) + B (u + Δu), f2 = x1 − x1³ − η_d x2,
# η_d = 1, B = 1, x(0) = 0.
#
# **Controller**: the "simple PI controller" of §7.4, u = −3 (x1 − 1.5) − 3 x2 − 2 ∫(x1 − 1.5) dt (gains
# not reported; the experiment's choice): Drake's `PidController` on x = [x1, x2] against [x1*, 0],
# its integral a continuous state integrated with the plant. Its output is a feedthrough of x, so
# the observers read at t_k the control the plant receives at t_k.
#
# **Fault** (`chapter7_actuator_fault()`): Δu(t) = 0.1 sin 2πt + 0.05 cos πt on [0, 15) s, 0.1 sin 2πt
# after, bound δ̄ = 0.15. The `ActuatorFaultInjector` sits between the controller and the plant:
# the plant receives u + Δu, the observers the NOMINAL u (they must not see the fault).
#
# **Observers** (`UnknownInputObserver`, Ts = 1e-4 s, C1 = C2 = 1, v_n = [2 2] e + [0.5 0.5] ∫e,
# ρ = 0.175 > δ̄, low-pass (7.7) with μ = 0.01):
#
# * `model="known"` (§7.2, (7.2)–(7.7)): f2 known. On the sliding surface the equivalent injection
#   equals the fault, v_eq = Δu, and v̂_eq is v_eq through the filter (7.7);
# * `model="dnn"` (§7.3, (7.8)–(7.15)): f2 unknown, estimated by a 2×16 tanh network Φ̂ (Γ = 10).
#   What the observer then reconstructs is the *lumped* unknown input Δu + B⁻¹(f2(x) − Φ̂(x)): the
#   fault plus the drift the network has not learned yet. (7.8) is lost in the OCR (spec P7-1):
#   reading A (`dnn_at_x`, built here) uses Φ̂(x) in x̂'s dynamics, reading B (`dnn_at_xhat`) Φ̂(x̂);
#   σ, the weights and v̂_eq do not depend on the reading (T7-6), only x̂ does (section 2 runs both).
#
# Wiring: the observers' outputs are discrete state (the values of the last sample), so the diagram
# has no algebraic loop; `log_sampled_output` re-times the `signals` port to the samples t_k.

# %%
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.controllers import PidController
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dnnism_drake.diagrams.duffing_uio import settle_time
from dnnism_drake.faults import ActuatorFaultInjector, chapter7_actuator_fault
from dnnism_drake.loops import log_sampled_output
from dnnism_drake.observers import UnknownInputObserver, connect_uio, duffing_model, duffing_uio_config
from dnnism_drake.plants.duffing import DuffingConfig, DuffingPlant, duffing_f2

TS = 1e-4
X1_REF, KP, KD, KI = 1.5, 3.0, 3.0, 2.0
FAULT = chapter7_actuator_fault()
OBSERVERS = {"model": duffing_uio_config("known"),                              # S7a: f2 known
             "A": duffing_uio_config("dnn", observer_drift="dnn_at_x")}         # S7b, reading A of (7.8)
LOGGED = ("x_hat", "sigma", "v_eq_hat", "fault_hat", "phi_hat")


def uio_loop(duration):
    """Builds and simulates the §7.4 diagram; returns the signals on the sample times t_k."""
    b = DiagramBuilder()
    plant = b.AddNamedSystem("plant", DuffingPlant(DuffingConfig()))
    pi = b.AddNamedSystem("pi_controller", PidController(kp=[KP], ki=[KI], kd=[KD]))
    ref = b.AddNamedSystem("x_ref", ConstantVectorSource(np.array([X1_REF, 0.0])))
    inj = b.AddNamedSystem("actuator_fault", ActuatorFaultInjector(FAULT))
    b.Connect(plant.GetOutputPort("x"), pi.get_input_port_estimated_state())
    b.Connect(ref.get_output_port(), pi.get_input_port_desired_state())
    u_port = pi.get_output_port_control()
    b.Connect(u_port, inj.GetInputPort("u_cmd"))                             # u -> u + Δu -> plant
    b.Connect(inj.GetOutputPort("u_applied"), plant.GetInputPort("u"))
    logs = {}
    for label, cfg in OBSERVERS.items():
        uio = b.AddNamedSystem(f"uio_{label}", UnknownInputObserver(
            cfg, duffing_model(1.0, known_f2=cfg.model == "known"), name=f"uio_{label}"))
        # x from the plant, the NOMINAL u from the controller (before the injector)
        connect_uio(b, uio, state_port=plant.GetOutputPort("x"), control_port=u_port)
        slices = uio.signal_slices()
        logs[label] = log_sampled_output(b, uio.GetOutputPort("signals"), TS,
                                         columns={k: slices[k] for k in LOGGED}, name=f"log_{label}")
    xlog = LogVectorOutput(plant.GetOutputPort("x"), b, TS)
    flog = LogVectorOutput(inj.GetOutputPort("fault"), b, TS)
    ulog = LogVectorOutput(u_port, b, TS)
    simulator = Simulator(b.Build())
    ResetIntegratorFromFlags(simulator, "runge_kutta2", TS).set_fixed_step_mode(True)
    simulator.AdvanceTo(duration)
    ctx = simulator.get_context()
    obs = {label: lg.read(ctx)[1] for label, lg in logs.items()}
    n = min(a["sigma"].shape[0] for a in obs.values())            # the last update is never logged
    r = {"t": xlog.FindLog(ctx).sample_times()[:n], "x": xlog.FindLog(ctx).data().T[:n],
         "fault": flog.FindLog(ctx).data().T[:n, 0], "u": ulog.FindLog(ctx).data().T[:n, 0]}
    r["obs"] = {label: {k: v[:n] for k, v in o.items()} for label, o in obs.items()}
    return r


def rms(y, mask):
    y = np.asarray(y)[mask]
    return float(np.sqrt(np.mean(np.sum(y.reshape(y.shape[0], -1) ** 2, axis=1))))


uio = uio_loop(T_UIO)
t, x, du = uio["t"], uio["x"], uio["fault"]
om, oa = uio["obs"]["model"], uio["obs"]["A"]
after_1s = t >= 1.0 - 1e-9
last_1s = t >= T_UIO - 1.0 - 1e-9
f2 = np.array([duffing_f2(xk, 1.0) for xk in x])

ch7["uio_duration"] = T_UIO
ch7["uio_steps"] = int(t.size)
ch7["uio_u_t0"] = float(uio["u"][0])                          # PI: -kp (0 - 1.5) = 4.5 at x(0) = 0, xi(0) = 0
ch7["uio_max_fault_vs_profile"] = float(np.max(np.abs(du - FAULT.values(t)[:, 0])))    # the injected Δu
ch7["uio_sigma_t0"] = {k: float(o["sigma"][0, 0]) for k, o in uio["obs"].items()}      # P7-4: σ(t0) = 0
ch7["uio_xhat_t0_err"] = {k: float(np.max(np.abs(o["x_hat"][0] - x[0]))) for k, o in uio["obs"].items()}
# --- model-based (S7a): the sampled sliding band and the filter lag
rho, mu, dbar = OBSERVERS["model"].rho, OBSERVERS["model"].mu, FAULT.bound()
ch7["uio_sigma_band_Ts_rho_dbar"] = TS * (rho + dbar)
ch7["uio_max_abs_sigma_model"] = float(np.max(np.abs(om["sigma"][:, 0])))
ch7["uio_max_abs_sigma_model_1_T"] = float(np.max(np.abs(om["sigma"][after_1s, 0])))
ch7["uio_rms_fault_err_model_1_T"] = rms(om["fault_hat"][:, 0] - du, after_1s)
ch7["uio_rms_state_err_model_1_T"] = rms(x - om["x_hat"], after_1s)
# the lag of the first-order filter (7.7), 1/(mu s + 1), on each sinusoid a sin(w t + phi) of Δu:
# error amplitude a w mu / sqrt(1 + (w mu)^2), mean square a^2 (w mu)^2 / (2 (1 + (w mu)^2)) over the
# part of [1, T] where the term is on (whole periods of 1 Hz and 0.5 Hz); the relay's +-rho toggling
# leaves a ripple of amplitude <= rho Ts / mu after the filter
ms_lag = sum(a[0] ** 2 * (w * mu) ** 2 / (2 * (1 + (w * mu) ** 2)) * (min(tm.end, T_UIO) - max(tm.onset, 1.0))
             for tm, a, w in ((tm, tm.amplitude, tm.frequency) for tm in FAULT.terms)) / (T_UIO - 1.0)
ch7["uio_fault_err_lag_prediction"] = float(np.sqrt(ms_lag))
ch7["uio_relay_ripple_bound"] = rho * TS / mu
# --- DNN-ISM (S7b), reading A
sa = oa["sigma"][:, 0]
ch7["uio_varsigma"] = OBSERVERS["A"].varsigma
ch7["uio_max_abs_sigma_A"] = float(np.max(np.abs(sa)))
ch7["uio_max_abs_sigma_A_1_T"] = float(np.max(np.abs(sa[after_1s])))
ch7["uio_max_abs_sigma_A_last_1s"] = float(np.max(np.abs(sa[last_1s])))
ch7["uio_t1_A"] = settle_time(t, sa, ch7["uio_varsigma"])              # |σ| < ς from t1 to the end
ch7["uio_max_abs_sigma_A_last_0p5s"] = float(np.max(np.abs(sa[t >= T_UIO - 0.5 - 1e-9])))
ch7["uio_rms_state_err_A_1_T"] = rms(x - oa["x_hat"], after_1s)
ch7["uio_rms_state_err_A_last_1s"] = rms(x - oa["x_hat"], last_1s)
ch7["uio_rms_fault_err_A_1_T"] = rms(oa["fault_hat"][:, 0] - du, after_1s)
ch7["uio_rms_fault_err_A_last_1s"] = rms(oa["fault_hat"][:, 0] - du, last_1s)
ch7["uio_corr_fault_A_last_1s"] = float(np.corrcoef(oa["fault_hat"][last_1s, 0], du[last_1s])[0, 1])
# what the DNN observer does estimate: the lumped unknown input Δu + (f2(x) - Phi_hat(x)) (B = 1)
lumped = du + f2 - oa["phi_hat"][:, 0]
ch7["uio_rms_dnn_drift_err_last_1s"] = rms(f2 - oa["phi_hat"][:, 0], last_1s)
ch7["uio_rms_lumped_err_A_last_1s"] = rms(oa["v_eq_hat"][:, 0] - lumped, last_1s)
# the §7.4 window [5, T] (full length only)
w5 = t >= 5.0 - 1e-9
ch7["uio_max_abs_sigma_A_5_T"] = float(np.max(np.abs(sa[w5]))) if w5.any() else None
ch7["uio_rms_fault_err_A_5_T"] = rms(oa["fault_hat"][:, 0] - du, w5) if w5.any() else None
ch7["uio_corr_fault_A_5_T"] = float(np.corrcoef(oa["fault_hat"][w5, 0], du[w5])[0, 1]) if w5.any() else None
ch7["uio_rms_state_err_A_5_T"] = rms(x - oa["x_hat"], w5) if w5.any() else None
ch7["uio_x_end"] = x[-1].tolist()
for k, v in ch7.items():
    print(f"{k:34s} {v}")
print(f"model-based: max |σ| = {ch7['uio_max_abs_sigma_model']:.3e} <= Ts (ρ + δ̄) = "
      f"{ch7['uio_sigma_band_Ts_rho_dbar']:.3e}; RMS(v̂_eq − Δu) on [1, {T_UIO:g}] s = "
      f"{ch7['uio_rms_fault_err_model_1_T']:.4f} (filter lag alone: {ch7['uio_fault_err_lag_prediction']}); "
      f"DNN-ISM: max |σ| = {ch7['uio_max_abs_sigma_A']:.3e}, on the last second {ch7['uio_max_abs_sigma_A_last_1s']:.3e}; "
      f"on the last second RMS(v̂_eq − Δu − (f2 − Φ̂)) = {ch7['uio_rms_lumped_err_A_last_1s']:.4f} against "
      f"RMS(v̂_eq − Δu) = {ch7['uio_rms_fault_err_A_last_1s']:.4f} "
      f"(network error RMS(f2 − Φ̂) = {ch7['uio_rms_dnn_drift_err_last_1s']:.4f})")

# %%
fig, ax = plt.subplots(5, 1, figsize=(7, 11), sharex=True, constrained_layout=True)
for i in range(2):
    ax[i].plot(t, x[:, i], "k", lw=1.4, label=f"x{i + 1}")
    ax[i].plot(t, om["x_hat"][:, i], ":", color="C0", label=f"x̂{i + 1} (model-based)")
    ax[i].plot(t, oa["x_hat"][:, i], "--", color="C1", label=f"x̂{i + 1} (DNN, A)")
    ax[i].set_ylabel(f"x{i + 1}"); ax[i].legend(fontsize=7, ncol=2)
ax[2].plot(t, sa, color="C1", label="σ (DNN)")
ax[2].plot(t, om["sigma"][:, 0], color="C0", lw=0.8, label="σ (model-based)")
ax[2].set_ylabel("σ"); ax[2].legend(fontsize=7)
ax[3].plot(t, du, "k", lw=1.4, label="Δu")
ax[3].plot(t, om["v_eq_hat"][:, 0], ":", color="C0", label="v̂_eq (model-based)")
ax[3].plot(t, oa["v_eq_hat"][:, 0], color="C1", lw=0.8, label="v̂_eq (DNN)")
ax[3].set_ylim(-0.4, 0.4); ax[3].set_ylabel("Δu, v̂_eq"); ax[3].legend(fontsize=7, ncol=3)
ax[4].plot(t, lumped, "k", lw=1.4, label="Δu + f2(x) − Φ̂(x)")
ax[4].plot(t, oa["v_eq_hat"][:, 0], color="C1", lw=0.8, label="v̂_eq (DNN)")
ax[4].set_ylim(-1.0, 1.0); ax[4].set_ylabel("lumped input"); ax[4].set_xlabel("t [s]"); ax[4].legend(fontsize=7)
fig.suptitle(f"Fig. 7.2: ISM / DNN-ISM UIO on the Duffing oscillator ({T_UIO:g} s)")
plt.show()

fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True, constrained_layout=True)
for lab, o in uio["obs"].items():
    ax[0].semilogy(t, np.maximum(np.abs(o["sigma"][:, 0]), 1e-12), lw=0.5, label=lab)
ax[0].axhline(ch7["uio_sigma_band_Ts_rho_dbar"], color="r", ls="--", lw=0.8, label="Ts (ρ + δ̄)")
ax[0].axhline(OBSERVERS["A"].varsigma, color="g", ls=":", lw=0.8, label="ς = 1e-3")
ax[0].set_ylabel("|σ|"); ax[0].legend(fontsize=7, ncol=3)
ax[1].plot(t, f2, "k", lw=1.4, label="f2(x)"); ax[1].plot(t, oa["phi_hat"][:, 0], color="C1", label="Φ̂(x)")
ax[1].set_ylabel("drift"); ax[1].set_xlabel("t [s]"); ax[1].legend(fontsize=7)
fig.suptitle("|σ| of each observer; the DNN's drift estimate at the plant state")
plt.show()

# %% [markdown]
# The model-based observer is on the surface from t0 (σ(t0) = 0, x̂(t0) = x(t0): no reaching phase)
# and stays in the sampled sliding band |σ| ≤ Ts(ρ + δ̄) = 3.25e-5 (one sample of the worst-case
# injection plus disturbance). Its v̂_eq follows Δu with the lag of the filter (7.7) alone: the
# printed RMS error matches the first-order-lag prediction a ωμ/√(1 + ω²μ²) of the two sinusoids,
# plus at most the filtered ripple ρ Ts/μ of the relay toggling.
#
# The DNN observer starts with an untrained Φ̂: the network error f2 − Φ̂ is larger than the margin
# ρ − δ̄, σ leaves the band, and the weight law (driven by σ) learns until |σ| comes back below ς.
# Its v̂_eq is therefore not Δu yet but the lumped input Δu + f2 − Φ̂ (bottom panel of Fig. 7.2
# above): the observer separates "what x does" from "what the model says" exactly, and Δu is read
# off only once Φ̂ ≈ f2 along the trajectory (§7.4 reports it over [5, 20] s; the 20 s run,
# `dnnism-drake run duffing-uio`, checks T7-2..T7-4 there). Once σ is back in the band, x̂ → x too.

# %% [markdown]
# ## 2. The packaged experiment (`duffing-uio`)
#
# `dnnism_drake.diagrams.duffing_uio` is section 1 as a module (`build`, `simulate`, `run_metrics`,
# `run` writing `timeseries.npz` and the figures into a results folder). Run with readings A and B of
# (7.8) in the same diagram (same plant, control and fault), it must reproduce the hand-built
# diagram sample for sample (model-based and A), and B must give the same σ and v̂_eq as A to
# round-off (T7-6) but a different x̂.

# %%
from IPython.display import Image, display

from dnnism_drake.diagrams import duffing_uio
from dnnism_drake.experiments import Results

mod_cfg = dataclasses.replace(duffing_uio.DuffingUioConfig(), duration=T_MODULE, save_every=1,
                              readings=["dnn_at_x", "dnn_at_xhat"])
mod_m = duffing_uio.run(mod_cfg, Results(OUT / "duffing-uio"), progress=False)
ts = dict(np.load(OUT / "duffing-uio" / "timeseries.npz"))
n = min(ts["t"].size, t.size)
ch7["module_steps"] = int(ts["t"].size)
ch7["module_failure"] = mod_m["failure"]
ch7["module_max_dx_vs_hand"] = float(np.max(np.abs(ts["x"][:n] - x[:n])))
ch7["module_max_dsigma_vs_hand"] = max(float(np.max(np.abs(ts[f"sigma_{k}"][:n, 0] - uio["obs"][k]["sigma"][:n, 0])))
                                       for k in ("model", "A"))
ch7["module_max_dveq_vs_hand"] = max(float(np.max(np.abs(ts[f"v_eq_hat_{k}"][:n, 0] - uio["obs"][k]["v_eq_hat"][:n, 0])))
                                     for k in ("model", "A"))
ch7["module_max_abs_sigma_model"] = mod_m["max_abs_sigma_model"]
ch7["module_max_abs_sigma_A"] = float(np.max(np.abs(ts["sigma_A"])))
ch7["module_max_diff_sigma_AB"] = mod_m["max_diff_sigma_ABD"]                  # T7-6
ch7["module_max_diff_veq_AB"] = mod_m["max_diff_veq_ABD"]
ch7["module_max_diff_weights_AB"] = mod_m["max_diff_weights_ABD"]
ch7["module_max_diff_xhat_AB"] = float(np.max(np.abs(ts["x_hat_A"] - ts["x_hat_B"])))   # the readings differ here
for k in [k for k in ch7 if k.startswith("module_")]:
    print(f"{k:34s} {ch7[k]}")
display(Image(filename=str(OUT / "duffing-uio" / "fig7_2.png")))

# %% [markdown]
# ## 3. The sliding-mode family on the Duffing oscillator (beyond the thesis)
#
# `duffing-smc-family`: the §5.5.1 loop (h = 0.1 sin t, x* = [1.25, 0], σ = (x1 − x1*) + x2, Ts = 1e-4 s)
# under four sampled controllers with the same gain budget: the relay u = −ρ sign σ (ρ = 0.25), the
# boundary layer u = −ρ σ/(|σ| + ε) (ε = 1e-3), the super-twisting algorithm (STA) with the standard
# gains of L = 0.25 (k1 = 1.5√L, k2 = 1.1 L), and the §5.5.1 DNN-ISM.
#
# Physics: σ̇ = x1 − x1³ + h + u = d + u. A first-order sliding mode needs |u| > |d| ≈
# |x1*(1 − x1*²)| + 0.1 = 0.80 near x*, so the relay and the boundary layer with |u| ≤ 0.25 cannot
# slide. The STA needs only |ḋ| ≤ L, and its integral term builds the missing −d (|u| then exceeds
# ρ: the same L is not the same amplitude). Once it has reached σ = 0 (about 5 s here) it holds σ
# in the sampled 2-sliding band O(Ts²). The DNN-ISM has its own integral sliding variable, zero from
# t0 (no reaching phase), while C(x − x*) follows the nominal dynamics.

# %%
from dnnism_drake.diagrams import duffing_smc_family as fam

fam_cfg = dataclasses.replace(fam.DuffingSmcFamilyConfig(), duration=T_SMC)
runs = {c: fam.simulate_controller(fam_cfg, c) for c in fam.CONTROLLERS}
C, xr = np.asarray(fam_cfg.C, float), np.asarray(fam_cfg.x_ref, float)
sigma0 = {c: (lg.x - xr) @ C for c, lg in runs.items()}      # the same sigma for all four
ch7["smc_duration"] = T_SMC
ch7["smc_controllers"] = list(fam.CONTROLLERS)
ch7["smc_rho"] = fam_cfg.rho
ch7["smc_sliding_gain_bound"] = fam_cfg.sliding_gain_bound()
ch7["smc_sigma0_t0"] = {c: float(s[0]) for c, s in sigma0.items()}
ch7["smc_max_abs_sigma_last_1s"] = {c: float(np.max(np.abs(s[runs[c].t >= T_SMC - 1.0 - 1e-9])))
                                    for c, s in sigma0.items()}
ch7["smc_max_abs_u"] = {c: float(np.max(np.abs(lg.u))) for c, lg in runs.items()}
ch7["smc_max_abs_u_last_1s"] = {c: float(np.max(np.abs(lg.u[lg.t >= T_SMC - 1.0 - 1e-9]))) for c, lg in runs.items()}
lg_dnn = runs["dnn_ism"]
ch7["smc_dnn_ism_sigma_ism_t0"] = float(np.ravel(lg_dnn.sigma)[0])
ch7["smc_dnn_ism_max_abs_sigma_ism"] = float(np.max(np.abs(lg_dnn.sigma)))
ch7["smc_dnn_ism_max_abs_sigma_ism_last_1s"] = float(np.max(np.abs(np.ravel(lg_dnn.sigma)[lg_dnn.t >= T_SMC - 1.0 - 1e-9])))
for k in [k for k in ch7 if k.startswith("smc_")]:
    print(f"{k:38s} {ch7[k]}")

# %%
fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True, constrained_layout=True)
for c, lg in runs.items():
    ax[0].plot(lg.t, sigma0[c], lw=0.8, label=fam.LABELS[c])
    ax[1].semilogy(lg.t, np.maximum(np.abs(sigma0[c]), 1e-12), lw=0.6, label=fam.LABELS[c])
    ax[2].plot(lg.t, lg.u, lw=0.6, label=fam.LABELS[c])
ax[1].semilogy(lg_dnn.t, np.maximum(np.abs(np.ravel(lg_dnn.sigma)), 1e-12), "k", lw=0.5, alpha=0.6,
               label="DNN-ISM, its integral σ")
ax[0].set_ylabel("σ = C (x − x*)"); ax[0].legend(fontsize=7)
ax[1].set_ylabel("|σ|"); ax[1].legend(fontsize=7, ncol=2)
ax[2].axhline(fam_cfg.rho, color="k", ls=":", lw=0.8); ax[2].axhline(-fam_cfg.rho, color="k", ls=":", lw=0.8)
ax[2].set_ylabel("u"); ax[2].set_xlabel("t [s]")
fig.suptitle(f"Relay, boundary layer, super-twisting and DNN-ISM on the Duffing oscillator ({T_SMC:g} s)")
plt.show()

# %% [markdown]
# With |u| ≤ ρ = 0.25 below the 0.80 a first-order sliding mode needs, the relay and the boundary
# layer stay off the surface, with |σ| of order 0.1, and never slide. The super-twisting, given the same
# L, reaches σ = 0 in finite time and then keeps |σ| at the O(Ts²) level, about seven orders of
# magnitude below the relay, but with |u| ≈ 0.6–0.8 (its integral state is the missing −d). The
# DNN-ISM's own σ is zero at t0 and stays small while its network learns d; its C(x − x*) converges
# along the nominal dynamics (5.71), not in finite time.

# %% [markdown]
# ## Summary
#
# The figures computed above (the test suite runs this notebook in test mode and checks them).

# %%
for k, v in ch7.items():
    print(f"{k:38s} {v}")
