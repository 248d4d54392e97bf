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
# # Chapter 6 — DNN-ISM under state and input constraints, in Drake
#
# Chapter 6 extends the DNN-ISM of Chapter 5 three ways. This notebook builds one of the three schemes
# by hand in a `DiagramBuilder` from the library's **public** blocks, then runs short versions of the
# chapter's three experiments through their modules and plots the equivalents of its figures:
#
# | section | dissertation | here |
# |---|---|---|
# | 1 | §6.3, Figs. 6.8–6.10: scheme C, barrier-Lyapunov DNN-ISM + CLF/CBF-QP, double tank | built by hand: `DoubleTankPlant`, `DnnIsmController` (`sliding.f1 = "none"`, `error.kind = "blf"`, external nominal), `ClfCbfQp` |
# | 2 | §6.2.3, Figs. 6.5–6.6: scheme B, DNN-based MPC with ISM, Duffing oscillator | `dnnism_drake.diagrams.duffing_mpc_ism` |
# | 3 | §6.1.4, Fig. 6.2: scheme A, constrained ISM, planar Panda | `dnnism_drake.diagrams.panda_planar_constrained` |
# | 4 | §6.3.4: scheme C as a packaged experiment, both ξ readings | `dnnism_drake.diagrams.tank_cbf_qp` |
#
# The full-length runs, with their metrics and plots, are `dnnism-drake run tank-cbf-qp`,
# `duffing-mpc-ism` and `panda-planar-constrained`. With `DNNISM_TEST_MODE=1` (the test suite) the
# Duffing and Panda runs are cut to a few simulated seconds (the tank runs are 1.5 s, full length,
# in both modes); otherwise the dissertation's durations are used.
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `ch6_constraints.ipynb`: edit either, then `jupytext --sync notebooks/ch6_constraints.py`.

# %%
import dataclasses
import os

import matplotlib.pyplot as plt
import numpy as np

TEST = os.environ.get("DNNISM_TEST_MODE") == "1"
T_TANK = 1.5                          # §6.3.4: 1.5 s at 5e-4 s (a few seconds of wall time: full length always)
T_DUFFING = 1.5 if TEST else 30.0     # §6.2.3: 30 s at 1e-4 s (set points at 0, 10, 20 s)
T_PANDA = 1.3 if TEST else 20.0       # §6.1.4: 20 s at 1e-4 s (box changes at 11, 16 s); test: [14.8, 16.1] s
ch6 = {}                              # the figures this notebook computes (summary at the end)
print("test mode" if TEST else "full length")

# %% [markdown]
# ## 1. Scheme C by hand: barrier-Lyapunov DNN-ISM with a CLF/CBF-QP (§6.3, Figs. 6.8–6.10)
#
# **Plant** (6.59): the double tank, x = water levels [m], u = inflows [m³/s],
# ẋ = f(x) + B u + h with B = diag(1/S1, 1/S2) = diag(58.8, 32.3), h = [0.025 sin 6πt, 0.015 cos 8πt];
# x(0) = [0.375, 0.375] (not given; the box centre).
#
# **Controller** (Fig. 6.7). Every state is actuated (n = m = 2): the class without an x1 part,
# `sliding.f1 = "none"`, σ0 = x (6.41), σ = x − x(t0) − ∫(Φ̂ + B̂ u_qp) (6.51). Two 2×8 tanh networks
# estimate all of f and B (Γ = 10). The weight laws are driven by the barrier-Lyapunov error
# (`error.kind = "blf"`, (6.53)–(6.55)) with ε_σ = 0.05, which is meant to keep ‖σ‖ < ε_σ at all
# times, during learning too (Thm 6.3). u = u_qp − ρ σ/‖σ‖, ρ = 0.05 + 0.05 ‖u_qp‖ (6.40).
# The nominal law is external: `ClfCbfQp` solves the modified CLF/CBF-QP (6.58) over the DNN model
# (f̂, B̂ from the controller's `f_hat_now`, `B_hat_now`): CLF V = ‖x − x*‖², robust barrier
# ϑ̂(x) = 0.275⁴ − Σ (x_i − 0.375)⁴ (6.57, the smooth inner set of X_a = [0.05, 0.7]² shrunk by ε_σ),
# input ball Ũ of radius (0.5 − 0.05)/(1 + 0.05) = 0.428571 (6.56), so that ‖u‖ ≤ 0.5.
#
# **Reference** x* = [0.8, 0.4] on [0, 0.25) s and [0.4, 0] on [0.25, 0.6) s (both outside X_a),
# then [0.185, 0.185] (first entry unreadable; assumed).
#
# **Claims** (spec-ch6 §7): R6 "the states are steered toward the equilibrium when it belongs to X_a,
# while in the other case they stop at ∂X̂_a"; R7 ‖u‖ ≤ 0.5 and ‖u_qp‖ ≤ 0.428571 at every sample;
# R8 ‖σ‖ < ε_σ "even during the first transient in which the DNNs are adapting"; Thm 6.4 x ∈ X_a.
#
# ξ and α are the [UNSURE] part (spec P17(c)): the literal ξ(V) = 0.01 V, α(ϑ̂) = ϑ̂ asks for so
# little decrease of V that the tanks barely move; the documented alternative ξ(V) = 100 V,
# α(ϑ̂) = 9 ϑ̂ reproduces Fig. 6.9. We run both (`tank_clf_cbf_qp_config(reading)`).
#
# One choice the dissertation does not give matters a lot: the initial B̂ = b0 I (the output bias of
# Ψ̂). We take b0 = (γ + γ̄)/2 = 45.5, the middle of the known eigenvalue range [γ, γ̄] = [32.3, 58.8]
# of B (spec §8.6 asks for a value inside it). The last run of this section repeats the alternative
# reading with b0 = 32, just below γ, and reports its ‖σ‖.
#
# Wiring: `connect_external_nominal(..., nominal_output="u_qp")` connects x, x* into the QP,
# `f_hat_now`, `B_hat_now` into the QP's `f_hat`, `B_hat`, and `u_qp` into the controller's `u_n`.
# `f_hat_now`/`B_hat_now` depend on x only, not on `u_n`: no algebraic loop. The QP is a cached
# feedthrough, solved once per sample.

# %%
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from dnnism_drake.control.cbf import ClfCbfQp
from dnnism_drake.control.cbf_math import tank_clf_cbf_qp_config
from dnnism_drake.control.dnn_ism import DnnIsmController, connect_external_nominal
from dnnism_drake.control.dnn_ism_math import tank_config
from dnnism_drake.control.sources import piecewise_constant_source, piecewise_constant_value, sinusoid_source
from dnnism_drake.loops import add_controller_loggers
from dnnism_drake.plants.double_tank import DoubleTankPlant

TS_TANK = 5e-4
EPS_SIGMA = 0.05
U_BAR = 0.5
REF_TIMES, REF_VALUES = [0.0, 0.25, 0.6], [[0.8, 0.4], [0.4, 0.0], [0.185, 0.185]]
BOX_LO, BOX_HI = 0.05, 0.7                 # X_a = [0.05, 0.7]^2
CENTER, R_SMOOTH, R_ROBUST, P = 0.375, 0.325, 0.275, 4
GAMMA_LO, GAMMA_HI = 1 / 0.031, 1 / 0.017  # the eigenvalues 1/S2, 1/S1 of B
B0 = 0.5 * (GAMMA_LO + GAMMA_HI)


def tank_controller_config(b0):
    """The library preset of §6.3.4 (``tank_config``): n = m = 2 with sigma0 = x (``sliding.f1 =
    "none"``, (6.41)), 2 x 8 nets with Gamma = 10, the BLF error (6.52)-(6.55) with eps_sigma = 0.05,
    rho = 0.05 + 0.05 ||u_qp|| constant, u_n = u_qp from the QP (``ExternalNominalConfig``), weights
    adapting the whole run; here with the Psi_hat output bias b0 (B_hat(t0) ~ b0 I) as a parameter."""
    cfg = tank_config(psi_output_bias=b0)
    assert cfg.error.eps_sigma == EPS_SIGMA and cfg.period == TS_TANK
    return cfg


def scheme_c(reading, b0=B0, duration=T_TANK):
    """Builds and simulates the scheme C loop; returns the signals on the sample times t_k."""
    qp_config = tank_clf_cbf_qp_config(reading)
    b = DiagramBuilder()
    plant = b.AddNamedSystem("tank", DoubleTankPlant())
    x_ref = b.AddNamedSystem("x_ref", piecewise_constant_source(REF_TIMES, REF_VALUES))
    h = b.AddNamedSystem("h", sinusoid_source([0.025, 0.015], [6 * np.pi, 8 * np.pi], [0.0, np.pi / 2]))
    ctrl = b.AddNamedSystem("controller", DnnIsmController(tank_controller_config(b0), name="controller"))
    qp = b.AddNamedSystem("qp", ClfCbfQp(qp_config, num_states=2, period=TS_TANK))
    b.Connect(plant.GetOutputPort("x"), ctrl.GetInputPort("x"))
    b.Connect(x_ref.get_output_port(), ctrl.GetInputPort("x_ref"))
    b.Connect(ctrl.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(h.get_output_port(0), plant.GetInputPort("h"))
    # x, x* into the QP; f_hat_now, B_hat_now into its f_hat, B_hat; its u_qp into the controller's u_n
    connect_external_nominal(b, qp, ctrl, state_port=plant.GetOutputPort("x"), x_ref_port=x_ref.get_output_port(),
                             nominal_output="u_qp")
    # the controller's outputs, re-timed to their sample times t_k; x(t_k) and the QP directly
    # (a publish at t_k evaluates the QP in the context that the update of t_k reads)
    clog = add_controller_loggers(b, ctrl, ("u", "sigma", "u_n", "rho"))
    xlog = LogVectorOutput(plant.GetOutputPort("x"), b, TS_TANK)
    qlog = {p: LogVectorOutput(qp.GetOutputPort(p), b, TS_TANK) for p in ("u_qp", "barrier", "status")}
    simulator = Simulator(b.Build())
    ResetIntegratorFromFlags(simulator, "runge_kutta2", TS_TANK).set_fixed_step_mode(True)
    simulator.AdvanceTo(duration)
    ctx = simulator.get_context()
    tc, sig = clog.read(ctx)
    n = tc.size
    r = {"t": tc, "x": xlog.FindLog(ctx).data().T[:n], **sig}
    r.update({p: lg.FindLog(ctx).data().T[:n] for p, lg in qlog.items()})
    r["x_ref"] = np.array([piecewise_constant_value(REF_TIMES, REF_VALUES, t) for t in tc])
    return r


def superellipse(x, radius):
    """th(x) = radius^4 - sum (x_i - 0.375)^4 per row (th >= 0: inside)."""
    return radius ** P - np.sum((np.atleast_2d(x) - CENTER) ** P, axis=1)


def at(r, t):
    """The last sample before t."""
    return r["x"][np.searchsorted(r["t"], t - 1e-9) - 1]


tank = {reading: scheme_c(reading) for reading in ("alternative", "literal")}
tank_b0_32 = scheme_c("alternative", b0=32.0)

for reading, r in tank.items():
    s = "" if reading == "alternative" else "_literal"
    norm_u, norm_uqp, norm_s = (np.linalg.norm(r[k], axis=1) for k in ("u", "u_qp", "sigma"))
    ch6["tank_max_norm_u" + s] = float(norm_u.max())
    ch6["tank_max_norm_u_qp" + s] = float(norm_uqp.max())
    ch6["tank_max_norm_sigma" + s] = float(norm_s.max())
    ch6["tank_min_robust_barrier" + s] = float(superellipse(r["x"], R_ROBUST).min())     # th^(x(t_k))
    ch6["tank_min_barrier_X_a" + s] = float(superellipse(r["x"], R_SMOOTH).min())        # th(x(t_k))
    ch6["tank_max_box_violation" + s] = float(np.max(np.maximum(BOX_LO - r["x"], r["x"] - BOX_HI).clip(0)))
    ch6["tank_qp_fallbacks" + s] = int(r["status"].sum())
    ch6["tank_max_u_n_minus_u_qp" + s] = float(np.max(np.abs(r["u_n"] - r["u_qp"])))  # the wiring: u_n,k = u_qp(t_k)
    ch6["tank_x_end_phase1" + s] = at(r, 0.25).tolist()
    ch6["tank_x2_end_phase2" + s] = float(at(r, 0.6)[1])
    ch6["tank_x_end_phase3" + s] = r["x"][-1].tolist()
ch6["tank_eps_sigma"] = EPS_SIGMA
ch6["tank_input_radius"] = tank_clf_cbf_qp_config("alternative").input_radius
ch6["tank_max_norm_sigma_b0_32"] = float(np.linalg.norm(tank_b0_32["sigma"], axis=1).max())

# where phase 1 stops: the point of the robust boundary th^ = 0 closest to x* = [0.8, 0.4]
phi = np.linspace(0.0, np.pi / 2, 20001)
edge = CENTER + R_ROBUST * np.stack([np.cos(phi) ** (2 / P), np.sin(phi) ** (2 / P)], axis=1)
ch6["tank_boundary_point_nearest_ref1"] = edge[np.argmin(np.linalg.norm(edge - [0.8, 0.4], axis=1))].tolist()
for k, v in ch6.items():
    print(f"{k:40s} {np.round(v, 6).tolist() if isinstance(v, list) else v}")
print(f"R7: max ||u|| = {ch6['tank_max_norm_u']:.9f} <= 0.5, max ||u_qp|| = {ch6['tank_max_norm_u_qp']:.9f} <= "
      f"{ch6['tank_input_radius']:.9f}; R8: max ||sigma|| = {ch6['tank_max_norm_sigma']:.4f} "
      f"< eps_sigma = {EPS_SIGMA}; "
      f"min th^(x) = {ch6['tank_min_robust_barrier']:.2e}; R6: x(0.25-) = {np.round(ch6['tank_x_end_phase1'], 4)} "
      f"(nearest point of the robust boundary {np.round(ch6['tank_boundary_point_nearest_ref1'], 4)}), "
      f"x2(0.6-) = {ch6['tank_x2_end_phase2']:.4f} (bottom of X^_a: 0.100), "
      f"x(1.5) = {np.round(ch6['tank_x_end_phase3'], 4)}")

# %%
def squircle(radius):
    a = np.linspace(0.0, 2 * np.pi, 721)
    c, s = np.cos(a), np.sin(a)
    return (CENTER + radius * np.sign(c) * np.abs(c) ** (2 / P), CENTER + radius * np.sign(s) * np.abs(s) ** (2 / P))


fig, ax = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
for a, (reading, r) in zip(ax, tank.items()):
    a.add_patch(plt.Rectangle((BOX_LO, BOX_LO), BOX_HI - BOX_LO, BOX_HI - BOX_LO, fill=False, color="g", label="X_a"))
    a.plot(*squircle(R_SMOOTH), "g:", lw=1, label="ϑ = 0 (6.45)")
    a.plot(*squircle(R_ROBUST), "r--", lw=1, label="ϑ̂ = 0 (6.57)")
    a.plot(r["x"][:, 0], r["x"][:, 1], "k", lw=1.2, label="x(t)")
    for (x1r, x2r), mk in zip(REF_VALUES, ("o", "s", "^")):
        a.plot(x1r, x2r, mk, color="C1", label=f"x* = [{x1r}, {x2r}]")
    for tt in (0.25, 0.6):
        a.plot(*at(r, tt), "x", color="C3")
    a.set_xlim(-0.02, 0.85); a.set_ylim(-0.05, 0.75); a.set_aspect("equal")
    a.set_xlabel("x1 [m]"); a.set_ylabel("x2 [m]"); a.set_title(f"ξ/α reading: {reading}")
ax[0].legend(fontsize=7, loc="upper left")
fig.suptitle("Fig. 6.8–6.9: tank levels in the x1–x2 plane (× = x at 0.25 s and 0.6 s)")
plt.show()

r = tank["alternative"]
fig, ax = plt.subplots(4, 1, figsize=(7, 8), sharex=True, constrained_layout=True)
for i in range(2):
    ax[0].plot(r["t"], r["x"][:, i], color=f"C{i}", label=f"x{i + 1}")
    ax[0].plot(r["t"], r["x_ref"][:, i], "--", color=f"C{i}", lw=0.8, label=f"x{i + 1}*")
ax[0].axhline(BOX_HI, color="g", lw=0.8); ax[0].axhline(BOX_LO, color="g", lw=0.8)
ax[0].set_ylabel("x [m]"); ax[0].legend(ncol=4, fontsize=7)
ax[1].plot(r["t"], np.linalg.norm(r["u"], axis=1), label="‖u‖")
ax[1].axhline(U_BAR, color="g", ls=":", label="U_r = 0.5 (6.46)")
ax[1].set_ylabel("‖u‖"); ax[1].legend(fontsize=7)
ax[2].plot(r["t"], np.linalg.norm(r["u_qp"], axis=1), label="‖u_qp‖")
ax[2].axhline(ch6["tank_input_radius"], color="g", ls=":", label="tightened radius 0.428571 (6.56)")
ax[2].set_ylabel("‖u_qp‖"); ax[2].legend(fontsize=7)
ax[3].plot(r["t"], np.linalg.norm(r["sigma"], axis=1), label=f"‖σ‖, b0 = {B0:.1f}")
ax[3].plot(tank_b0_32["t"], np.linalg.norm(tank_b0_32["sigma"], axis=1), lw=0.8, alpha=0.7, label="‖σ‖, b0 = 32")
ax[3].axhline(EPS_SIGMA, color="r", ls="--", label="ε_σ"); ax[3].set_yscale("log")
ax[3].set_ylabel("‖σ‖"); ax[3].set_xlabel("t [s]"); ax[3].legend(fontsize=7)
fig.suptitle("Figs. 6.9–6.10: levels, inputs and the sliding variable (alternative ξ/α)")
plt.show()

# %% [markdown]
# With the alternative reading the tanks stop on ∂X̂_a in phase 1 (the nearest point of ϑ̂ = 0 to
# x* is printed above) and at the bottom of X̂_a (x2 ≈ 0.10) in phase 2, and reach x* in phase 3 up to
# the CLF-slack offset; the literal reading leaves them near the centre (P17(c)). ‖u‖, ‖u_qp‖ stay on
# their balls at every sample, and ‖σ‖ stays below ε_σ during learning. With b0 = 32 (outside
# [γ, γ̄]) the same loop loses the sliding mode after the first reference switch: the barrier on σ
# holds only while the switching term dominates the model error ‖(B − B̂) u_qp‖, and
# ρ = 0.05 + 0.05‖u_qp‖ is small.

# %% [markdown]
# ## 2. Scheme B: DNN-based MPC with ISM on the Duffing oscillator (§6.2.3, Figs. 6.5–6.6)
#
# Plant (2.3) with h = 0.1 sin t; state box X = [−1.8, 1.8] × [−1.57, 1.57], input box |u| ≤ 10;
# x* = [0.5, 0], then [1.95, 0] ∉ X from 10 s, then [0.35, 0] from 20 s. The nominal u_n is the first
# move of a linear MPC (N = 20, T_s = 0.05 s, Q = 100 I, R = 5) over the DNN model, with the constraints
# tightened by the practical-sliding bound ς = 0.005 (x1 by (N − 1) T_s ς = 0.00475, x2 by ς) and the
# input bound by the switching headroom, (10 − 0.15)/1.05 = 9.380952; a selector δ uses the
# auxiliary law (5.71) while ‖σ‖ > ς. The module `dnnism_drake.diagrams.duffing_mpc_ism` builds the
# diagram (`build`), runs it (`simulate(config) -> dict of arrays`) and measures it (`run_metrics`).
#
# **Claims**: R4 "after 0.04 seconds the MPC controller is always employed since ‖σ‖ < ς" (δ = 1 for
# all t ≥ t_MPC, t_MPC ≪ 30 s); R5 |u| ≤ 10 and x ∈ X after t_MPC, x1 settles near 0.5, stays ≤ 1.8
# in [10, 20) s and settles near 0.35 (not at 1.8: the literal cost cannot get there, spec §7).

# %%
from dnnism_drake.diagrams import duffing_mpc_ism

duffing_cfg = dataclasses.replace(duffing_mpc_ism.DuffingMpcIsmConfig(), duration=T_DUFFING)
duff = duffing_mpc_ism.simulate(duffing_cfg)
duff_m = duffing_mpc_ism.run_metrics(duffing_cfg, duff)
mpc = duffing_cfg.mpc
xlo_t, xhi_t, ulo_t, uhi_t = mpc.tightened_sets()             # the constraint tightening of §6.2 (R10)
ch6["duffing_tightened_x_hi"], ch6["duffing_tightened_u_hi"] = xhi_t.tolist(), uhi_t.tolist()
ch6["duffing_duration"] = T_DUFFING
for k in ("t_mpc", "max_abs_u", "max_abs_u_after_t_mpc", "max_state_violation_after_t_mpc", "x1_end_0_10",
          "max_x1_10_20", "x1_end_20_30", "fraction_delta_1", "mpc_failures", "mpc_solve_ms_median",
          "mpc_solve_ms_p99", "max_abs_sigma"):
    ch6["duffing_" + k] = duff_m[k]
x_out = np.maximum(np.maximum(duff["x"] - mpc.x_hi, mpc.x_lo - duff["x"]), 0.0)     # distance outside X, per state
ch6["duffing_max_state_violation"] = float(x_out.max())
switches = [float(duff["t"][i + 1]) for i in np.flatnonzero(np.diff(duff["delta"][:, 0]) != 0)]
ch6["duffing_delta_switches"] = len(switches)
ch6["duffing_delta_switch_times_first"] = switches[:6]
ch6["duffing_delta_last_switch"] = switches[-1] if switches else None
ch6["duffing_u_lo"], ch6["duffing_u_hi"] = float(mpc.u_lo[0]), float(mpc.u_hi[0])
ch6["duffing_x_lo"], ch6["duffing_x_hi"] = list(mpc.x_lo), list(mpc.x_hi)
for k in [k for k in ch6 if k.startswith("duffing_")]:
    print(f"{k:40s} {ch6[k]}")
print(f"R5: max |u| = {duff_m['max_abs_u']:.3f} <= 10, "
      f"max state violation of X = {ch6['duffing_max_state_violation']:g}; "
      f"R4: t_MPC = {duff_m['t_mpc']} (None: delta is 0 at the end of the run), {len(switches)} switches of delta, "
      f"the first at {np.round(switches[:6], 4).tolist()} s, the last at {ch6['duffing_delta_last_switch']} s; "
      f"fraction of samples with delta = 1: "
      f"{duff_m['fraction_delta_1']:.3f}; R10: tightened X upper corner {np.round(xhi_t, 6).tolist()}, "
      f"|u_MPC| <= {uhi_t[0]:.6f}")

# %%
t = duff["t"]
fig, ax = plt.subplots(5, 1, figsize=(7, 9), sharex=True, constrained_layout=True)
ax[0].plot(t, duff["x"][:, 0], label="x1"); ax[0].plot(t, duff["x_ref"][:, 0], "--", label="x1*")
ax[1].plot(t, duff["x"][:, 1], label="x2")
for a, i in zip(ax[:2], range(2)):
    a.axhline(mpc.x_hi[i], color="g", lw=0.8); a.axhline(mpc.x_lo[i], color="g", lw=0.8); a.legend(fontsize=7)
ax[0].set_ylabel("x1"); ax[1].set_ylabel("x2")
ax[2].plot(t, duff["u"][:, 0], lw=0.6, label="u"); ax[2].plot(t, duff["u_n"][:, 0], label="u_n")
ax[2].axhline(mpc.u_hi[0], color="g", lw=0.8); ax[2].axhline(mpc.u_lo[0], color="g", lw=0.8)
ax[2].set_ylabel("u"); ax[2].legend(fontsize=7)
ax[3].plot(t, np.abs(duff["sigma"][:, 0])); ax[3].axhline(mpc.varsigma, color="r", ls="--", label="ς")
ax[3].set_yscale("log"); ax[3].set_ylabel("|σ|"); ax[3].legend(fontsize=7)
ax[4].plot(t, duff["delta"][:, 0]); ax[4].set_ylabel("δ (1 = MPC)"); ax[4].set_xlabel("t [s]")
if duff_m["t_mpc"] is not None:
    ax[4].axvline(duff_m["t_mpc"], color="k", ls=":", label=f"t_MPC = {duff_m['t_mpc']:.3g} s")
    ax[4].legend(fontsize=7)
fig.suptitle(f"Figs. 6.5–6.6: DNN-MPC/ISM on the Duffing oscillator ({T_DUFFING:g} s)")
plt.show()

# %% [markdown]
# The input and state constraints hold at every sample (R5; the tightened MPC bound leaves room for
# the switching term). R4 is measured, not assumed: `t_MPC` is the first time from which δ stays 1
# to the end of the run (None if δ is 0 at the end), and the δ switch times show when ‖σ‖ crossed ς.
# σ can leave the ς band again while the MPC is in use (the weights keep adapting the whole run and
# ρ = 0.15 + 0.05 |u_n| is constant); the selector then hands back to the auxiliary law, and R4
# fails on that run. The full-length figures are those of `dnnism-drake run duffing-mpc-ism`.

# %% [markdown]
# ## 3. Scheme A: DNN-ISM with time-varying state-constraint avoidance, planar Panda (§6.1.4, Fig. 6.2)
#
# The Panda with joints 2, 4, 6 moving (1, 3, 5, 7 locked at 0), q*(t) = [0.25 sin 2t,
# −π/2 + 0.75 cos t, π/2 + 0.9 cos t], a box on q that shrinks to 0.75× at 11 s and widens to 0.9× at
# 16 s, h(t) at acceleration level; 2×16 nets, Γ_Φ = 10, Γ_Ψ = 1. The nominal is scheme A's
# `ConstrainedNominal`: tracking law (5.73) while the distance to the nearest non-admissible state
# exceeds d* = √0.05 (Euclidean reading), else the avoidance law u_n,a = −B̂⁺(f̂ + K_a (x − x_s)) toward
# the safe state x_s, 0.2 rad inside the nearest face; σ is re-anchored at every mode change.
# `dnnism_drake.diagrams.panda_planar_constrained` builds and runs it.
#
# **Claims**: R1 "the robot is successfully controlled toward the reference trajectory, while
# avoiding the time-varying non-admissible states" (q(t) in the box of t after the learning
# transient; small tracking error while q* is admissible); R2 ‖σ‖ large only early; R3 violations
# allowed only in the initial learning window. With c = π/2 the reference itself leaves the box only
# on [15.47, 15.94] s (joint 4 below −2.30 by at most 0.021 rad), and avoidance is expected on about
# [14.88, 16.0) s (spec §7).
#
# The full run is 20 s (5–10 ms of wall time per simulated ms). In test mode we run the 1.3 s
# window [14.8, 16.1] s that contains the avoidance and the box change at 16 s: the same experiment
# with the reference, the disturbance and the box shifted by 14.8 s (a sinusoid's phase advanced by
# ω · 14.8 s), started on q*(14.8), q̇*(14.8) with untrained networks. This is close to the state of
# the full run at 14.8 s: there the supervisor latches (freezes the weights) at t1 = 0.05 s anyway
# (only ρ̂ has adapted since). The config has no
# start-time field, so the notebook shifts it with a subclass that overrides `reference()` and
# `disturbance()`.

# %%
from dnnism_drake.control.constraints_math import JointBoxConfig, TimeVaryingBox, windows
from dnnism_drake.control.sources_math import SinusoidalTrajectory
from dnnism_drake.diagrams import panda_planar_constrained

T_PANDA_START = 14.8 if TEST else 0.0


def shifted(signal, t0):
    """signal(t + t0) for a SinusoidalTrajectory: each phase advanced by frequency * t0."""
    return SinusoidalTrajectory(offset=signal.offset, amplitude=signal.amplitude, frequency=signal.frequency,
                                phase=tuple(p + w * t0 for p, w in zip(signal.phase, signal.frequency)))


@dataclasses.dataclass
class PandaWindowConfig(panda_planar_constrained.PandaPlanarConstrainedConfig):
    """The experiment from time ``t_start`` of its reference and disturbance on."""

    t_start: float = 0.0

    def reference(self):
        return shifted(super().reference(), self.t_start)

    def disturbance(self):
        h = super().disturbance()
        return None if h is None else shifted(h, self.t_start)


def shifted_box(box, t0):
    """The piecewise-constant box seen from time t0 on (its switching times minus t0)."""
    keep = [i for i, t in enumerate(box.times) if i + 1 == len(box.times) or box.times[i + 1] > t0]
    return JointBoxConfig(times=[max(box.times[i] - t0, 0.0) for i in keep],
                          lower=[box.lower[i] for i in keep], upper=[box.upper[i] for i in keep])


base = panda_planar_constrained.PandaPlanarConstrainedConfig()
window_box = shifted_box(base.nominal.box, T_PANDA_START)
panda_cfg = PandaWindowConfig(duration=T_PANDA, replay=False, t_start=T_PANDA_START,
                              nominal=dataclasses.replace(base.nominal, box=window_box))
pa = panda_planar_constrained.simulate(panda_cfg)
pa_m = panda_planar_constrained.run_metrics(panda_cfg, pa)
box = TimeVaryingBox(panda_cfg.nominal.box)
lo, hi = box.bounds_array(pa["t"])
ref_violation = np.maximum(np.maximum(lo - pa["q_ref"], pa["q_ref"] - hi), 0.0).max(axis=1)
ch6["panda_t_start"] = T_PANDA_START
ch6["panda_duration"] = T_PANDA
ch6["panda_failure"] = pa_m["failure"]
ch6["panda_max_ref_violation_rad"] = float(ref_violation.max())          # how far q* leaves the box
ch6["panda_ref_violation_windows"] = [[a + T_PANDA_START, b + T_PANDA_START]
                                      for a, b in windows(pa["t"], ref_violation > 0)]
for k in ("max_violation_rad", "max_violation_rad_after_learning", "min_slack_rad", "t1", "mode_switches",
          "sigma_resets", "rms_q_err_before_avoidance", "rms_q_err_admissible", "q_err_end", "max_norm_sigma",
          "max_abs_tau", "threshold_reading", "d_star", "wall_time_s"):
    ch6["panda_" + k] = pa_m[k]
ch6["panda_avoidance_windows"] = [[a + T_PANDA_START, b + T_PANDA_START] for a, b in pa_m["avoidance_windows"]]
for k in [k for k in ch6 if k.startswith("panda_")]:
    print(f"{k:40s} {ch6[k]}")
print(f"R1: max box violation = {pa_m['max_violation_rad']:g} rad while q* leaves the box by up to "
      f"{ch6['panda_max_ref_violation_rad']:.4f} rad on {np.round(ch6['panda_ref_violation_windows'], 3).tolist()} s; "
      f"avoidance on {np.round(ch6['panda_avoidance_windows'], 3).tolist()} s (expected about [14.88, 16.0)); "
      f"RMS ||q - q*|| before the avoidance = {pa_m['rms_q_err_before_avoidance']:.2e} rad; "
      f"||q - q*|| at the end = {pa_m['q_err_end']:.3f} rad")

# %%
t_abs = pa["t"] + T_PANDA_START
fig, ax = plt.subplots(5, 1, figsize=(7, 10), sharex=True, constrained_layout=True)
for i, joint in enumerate((2, 4, 6)):
    ax[i].plot(t_abs, pa["q"][:, i], label=f"q{joint}")
    ax[i].plot(t_abs, pa["q_ref"][:, i], "--", lw=0.8, label=f"q{joint}*")
    ax[i].step(t_abs, lo[:, i], "g", where="post", lw=0.9, label="bounds")
    ax[i].step(t_abs, hi[:, i], "g", where="post", lw=0.9)
    ax[i].set_ylabel(f"q{joint} [rad]")
ax[0].legend(fontsize=7, ncol=3)
ax[3].semilogy(pa["tc"] + T_PANDA_START, np.maximum(np.linalg.norm(pa["sigma"], axis=1), 1e-9), lw=0.8)
ax[3].axhline(panda_cfg.controller.supervisor.varsigma, color="r", ls="--", lw=0.8, label="ς")
ax[3].set_ylabel("‖σ‖"); ax[3].legend(fontsize=7)
ax[4].step(pa["tn"] + T_PANDA_START, pa["mode"][:, 0], where="post"); ax[4].set_ylabel("δ_a (1 = avoid)")
ax[4].set_xlabel("t [s]")
for a in ax:
    for w0, w1 in ch6["panda_avoidance_windows"]:
        a.axvspan(w0, w1, color="0.85", zorder=0)
fig.suptitle("Fig. 6.2: planar Panda, DNN-ISM with time-varying box avoidance (avoidance shaded)")
plt.show()

# %% [markdown]
# The avoidance mode switches on when joint 4 comes within d* of its lower bound, about 0.6 s before
# the reference leaves the box. It holds joint 4 at the safe state inside the bound while q4* passes
# outside, and hands back to tracking when the reference comes back. σ is re-anchored at both
# switches. During avoidance the law steers every joint toward x_s, not only the critical one, so
# joints 2 and 6 drift from their references (spec P10; the printed ‖q − q*‖ at the end of the
# window). The tracking error before the avoidance is the Chapter 5 sliding-mode accuracy.

# %% [markdown]
# ## 4. Scheme C as a packaged experiment, both ξ readings (§6.3.4)
#
# `dnnism_drake.diagrams.tank_cbf_qp` is the experiment of section 1 as a module (built with the
# library's `build_dnn_ism_loop`, its reference and disturbance sources and loggers; `simulate(config,
# qp_config)` runs one reading, `run_metrics` measures it, `dnnism-drake run tank-cbf-qp` runs both and
# writes Figs. 6.8–6.10). Given the controller of section 1, it must reproduce the hand-built loop
# sample for sample; its metrics are those of `metrics.json` (the literal reading with the suffix
# `_xi_literal`).

# %%
from dnnism_drake.diagrams import tank_cbf_qp

tank_cfg = dataclasses.replace(tank_cbf_qp.TankCbfQpConfig(), duration=T_TANK,
                               controller=tank_controller_config(B0))
for reading, qp_cfg, s in (("alternative", tank_cfg.qp, ""), ("literal", tank_cfg.qp_literal, "_literal")):
    rm = tank_cbf_qp.simulate(tank_cfg, qp_cfg)
    mm = tank_cbf_qp.run_metrics(tank_cfg, rm, qp_cfg)
    hand = tank[reading]
    n = min(rm["t"].size, hand["t"].size)
    ch6["tank_module_steps" + s] = int(rm["t"].size)
    ch6["tank_module_max_dx_vs_hand" + s] = float(np.max(np.abs(rm["x"][:n] - hand["x"][:n])))
    ch6["tank_module_max_du_vs_hand" + s] = float(np.max(np.abs(rm["u"][:n] - hand["u"][:n])))
    for k in ("max_norm_u", "max_norm_u_qp", "max_norm_sigma", "min_barrier", "x_end_phase1", "x2_end_phase2",
              "x_end_phase3", "qp_failures", "qp_solve_ms_median", "gap_to_boundary_end_phase1_m"):
        ch6[f"tank_module_{k}{s}"] = mm[k]
for k in [k for k in ch6 if k.startswith("tank_module_")]:
    print(f"{k:44s} {ch6[k]}")

# %% [markdown]
# ## Summary
#
# The figures computed above (the test suite runs this notebook in test mode and checks them).

# %%
for k, v in ch6.items():
    print(f"{k:40s} {v}")
