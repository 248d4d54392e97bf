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
# # Chapter 8 — fault diagnosis on the Panda: DRL sensor-fault estimator and a bank of SOSM UIOs, in Drake
#
# Chapter 8 diagnoses two kinds of faults on the 7-joint Franka Emika Panda under inverse-dynamics
# PD control (8.20). A **sensor fault** δ_q corrupts the measured joint positions, q̃ = q + δ_q (8.5a).
# An **acceleration fault** δ_y = M⁻¹(q) δ_τ enters through the torque (8.13). The scheme of Fig. 8.2
# has two parts. A memoryless DRL actor reads s = [p_e; q̃] (8.14) and estimates δ_q. Joints whose
# estimate leaves ±0.026 rad are flagged (8.18) and corrected, q_c = q̃ − f_s ⊙ δ̂_q (8.19). A bank of
# second-order sliding-mode unknown-input observers (one per joint) then runs on the corrected
# signals. Each observer's integrated injection is the estimate δ̂_y (8.28), flagged outside
# ±0.5 rad/s² (8.29), and δ̂_τ = M(q_c) δ̂_y (8.30).
#
# | section | dissertation | here |
# |---|---|---|
# | 1 | Fig. 8.2, §8.2–8.3: the loop, with FE4 (sensor faults on joints 2, 6) | built by hand in a `DiagramBuilder` from public blocks (`add_panda`, `SensorFaultInjector`, `SampledTcpPosition`, `DrlSensorFaultEstimator`, `InverseDynamicsPd`, `add_acceleration_fault`, `SosmUioBank`), compared sample by sample with `simulate_fault_diagnosis` |
# | 2 | §8.4, FE3 / FE4 / FE5, Tables 8.2–8.4, Figs. 8.4–8.6 | the packaged experiments `panda-fd-fe3`, `panda-fd-fe4`, `panda-fd-fe5` (`run`), our numbers joint by joint beside the tables |
# | 3 | beyond the thesis: a fault scenario of your own | a YAML list of `FaultEntry` loaded with `pydrake.common.yaml`, run, and a bad entry with its `ConfigError` |
# | 4 | §8.3.1, Alg. 3, Fig. 8.3: the TD3 sensor-fault estimator | the committed actor (metadata, estimate on the test motion, P8-5), and a tiny TD3 training against the random policy |
#
# The settings the dissertation does not state are documented in the configs (spec-ch7-8 §3.2).
# They are T = 5 s at Ts = 1 ms; q* = q_ready + [0.3, 0.2, −0.3, 0.3, 0.2, −0.2, 0.3]; K_p = 31,
# K_d = 2; noise uniform in ±0.2° on q̃; α = 100, α_r = 20, β = 1; and the estimator's p_e is the
# TCP `panda_ee` from the true q (the camera's ideal stand-in).
#
# With `DNNISM_TEST_MODE=1` (the test suite) the runs are shortened. FE3, FE4 and the scenario of
# section 3 run 2 s. FE5 runs 4 s, since its joint-7 fault starts at 3 s and is measured from
# 3.5 s, and only in its π readings (one simulation). The TD3 training is cut to 3000 steps.
# Otherwise the 5 s of §8.4 are used, and section 4 reports the committed actor's training numbers
# instead of training.
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `ch8_fault_diagnosis.ipynb`: edit either, then `jupytext --sync notebooks/ch8_fault_diagnosis.py`.

# %%
import dataclasses
import math
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

TEST = os.environ.get("DNNISM_TEST_MODE") == "1"
T_FE = 2.0 if TEST else 5.0           # FE3, FE4, the hand-built loop and section 3 (§8.4: 5 s [UNSURE])
T_FE5 = 4.0 if TEST else 5.0          # FE5: joint 7 from 3 s, its metric window from 3.5 s
TRAIN_STEPS = 3000                    # the tiny TD3 run (test mode only; the committed actor used 800 000)
#: the DRL actor of every run: "default" = the committed TD3 actor (DEFAULT_ACTOR), or the path of an .npz
ACTOR = "default"
OUT = Path(tempfile.mkdtemp(prefix="ch8_"))
ch8 = {}                              # the figures this notebook computes (summary at the end)
print("test mode" if TEST else "full length", "- results in", OUT)


from dnnism_drake.analysis.tables import md_table  # noqa: E402  (Markdown tables for display)


# %% [markdown]
# ## 1. The loop of Fig. 8.2 by hand (FE4: sensor faults on joints 2 and 6)
#
# **Plant** (App. C.3, (8.4)): the Panda as a continuous `MultibodyPlant` from q_ready. Gravity and
# friction are off and there is no torque clamp, so M(q) q̈ + C(q, q̇) q̇ = τ + δ_τ.
#
# **Sensors** (`SensorFaultInjector`, period Ts = 1 ms): the positions q̃_k = q(t_k) + δ_q(t_k) + ν_k
# (8.5a) with FE4's δ_q,2 = −0.0309 and δ_q,6 = 0.1149 rad from t = 0, and ν uniform in ±0.2°
# (seeded). The velocities are read noiselessly (q̇_c := q̇_meas, spec §2.7).
#
# **p_e** (`SampledTcpPosition`): the fault-free TCP position from the TRUE q (Ass. 8.5), sampled at Ts.
#
# **Estimator** (`DrlSensorFaultEstimator`, the committed TD3 actor 10 → 64 → 64 → 7): δ̂_q = π(s̄), the
# flags f_s (8.18) and q_c (8.19). It is memoryless and acts in the same sample.
#
# **Controller** (`InverseDynamicsPd`, the same model, Ass. 8.1): y = K_p(q* − q_c) − K_d q̇_c and
# τ = M(q_c) y + n(q_c, q̇_c) (8.20).
#
# **Acceleration fault** (`add_acceleration_fault`): δ_τ = M(q) δ_y(t) with the TRUE q (8.13), P8-11.
# FE4 has none, so δ_y = 0.
#
# **Bank** (`SosmUioBank`): one SOSM UIO per joint on (q_c, q̇_c, y), q̂̈_c = y + v with
# w = α sign(σ1 + σ2|σ2|/(2α_r)) (8.22)–(8.28). Every acceleration flag in FE4 is a false alarm. Such
# alarms measure how much of the sensor-estimation error passes through (8.19) into the observers
# (P8-7).
#
# Timing: the sensors and p_e are discrete states, sampled at t_k. The estimator and the PD are
# direct feedthrough from those samples, so there is no algebraic loop. The bank reads at t_k the
# held sample of t_(k−1) and the y applied after it (`y_timing="applied_after"`), so δ̂_y lags by
# one sample. `log_sampled_output` puts every sampled signal back on the sample time of the x(t_k)
# that produced it.

# %%
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LogVectorOutput

from dnnism_drake.faults import FaultProfile, SensorFaultInjector, chapter8_fault_entries, scenario_from_entries
from dnnism_drake.loops import log_sampled_output, make_control_plant
from dnnism_drake.loops.fault_diagnosis import (Q_STEP, FaultDiagnosisLoopConfig, SampledTcpPosition,
                                                resolve_actor, simulate_fault_diagnosis)
from dnnism_drake.observers import (DrlSensorFaultEstimator, InverseDynamicsPd, InverseDynamicsPdConfig,
                                    SosmUioBank, SosmUioBankConfig, actor_forward, actor_observation)
from dnnism_drake.plants.panda import PandaConfig, add_panda
from dnnism_drake.plants.panda.disturbance import add_acceleration_fault
from dnnism_drake.plants.panda.kinematics import fk_ee

TS = 1e-3
NOISE = math.radians(0.2)             # ±0.2° (Sec. 8.4)
SEED = 7                              # the loop config's noise_seed (velocity sensor: SEED + 1)
LAMBDA_S = 0.026                      # ±Λ_s of (8.18) [rad]
FE4 = chapter8_fault_entries("FE4")
WEIGHTS = resolve_actor(ACTOR)        # ActorWeights of the committed actor (or of the path in ACTOR)
PANDA = PandaConfig(collision_geometry=False, effort_limits=False)
print("FE4 entries:", FE4)


def fd_loop_by_hand(entries, duration, weights):
    """The loop of Fig. 8.2 from public blocks; returns its signals on the sample times t_k."""
    scenario = scenario_from_entries(entries, num_joints=7, duration=duration, name="by hand")
    b = DiagramBuilder()
    panda = add_panda(b, PANDA)
    model = make_control_plant(PANDA)                             # the controller's and the bank's model
    q_star = np.asarray(panda.q_ready) + np.asarray(Q_STEP)
    ctrl = b.AddNamedSystem("controller", InverseDynamicsPd(
        model, InverseDynamicsPdConfig(kp=[31.0], kd=[2.0], q_des=q_star.tolist())))
    split = b.AddNamedSystem("state_split", Demultiplexer([7, 7]))
    b.Connect(panda.state_output, split.get_input_port(0))
    q_sens = b.AddNamedSystem("position_sensor", SensorFaultInjector(
        scenario.sensor, period=TS, size=7, noise_amplitude=NOISE, seed=SEED, name="position_sensor"))
    v_sens = b.AddNamedSystem("velocity_sensor", SensorFaultInjector(
        FaultProfile(), period=TS, size=7, noise_amplitude=0.0, seed=SEED + 1, name="velocity_sensor"))
    b.Connect(split.get_output_port(0), q_sens.get_input_port(0))
    b.Connect(split.get_output_port(1), v_sens.get_input_port(0))
    p_e = b.AddNamedSystem("p_e_sensor", SampledTcpPosition(TS))
    b.Connect(split.get_output_port(0), p_e.get_input_port(0))                 # the TRUE q (Ass. 8.5)
    est = b.AddNamedSystem("drl_estimator", DrlSensorFaultEstimator(
        weights, thresholds_low=-LAMBDA_S, thresholds_high=LAMBDA_S))
    b.Connect(p_e.GetOutputPort("p_e"), est.GetInputPort("p_e"))
    b.Connect(q_sens.GetOutputPort("y_meas"), est.GetInputPort("q_meas"))
    q_c, v_c = est.GetOutputPort("q_corrected"), v_sens.GetOutputPort("y_meas")
    b.Connect(q_c, ctrl.GetInputPort("q"))                                      # (8.20) on q_c, q̇_c
    b.Connect(v_c, ctrl.GetInputPort("v"))
    b.Connect(ctrl.GetOutputPort("tau"), panda.actuation_input)
    _, tau_fault = add_acceleration_fault(b, panda, scenario.acceleration)      # δ_τ = M(q) δ_y (8.13)
    bank = b.AddNamedSystem("bank", SosmUioBank(model, SosmUioBankConfig()))
    b.Connect(q_c, bank.GetInputPort("q_c"))
    b.Connect(v_c, bank.GetInputPort("v_c"))
    b.Connect(ctrl.GetOutputPort("y"), bank.GetInputPort("y"))
    sampled = {"q_meas": q_sens.GetOutputPort("y_meas"), "delta_q": q_sens.GetOutputPort("fault"),
               "p_e": p_e.GetOutputPort("p_e"), "delta_q_hat": est.GetOutputPort("delta_q_hat"),
               "sensor_flags": est.GetOutputPort("flags"), "q_c": q_c,
               "delta_y_hat": bank.GetOutputPort("delta_y_hat"), "accel_flags": bank.GetOutputPort("flags"),
               "delta_tau_hat": bank.GetOutputPort("delta_tau_hat")}
    logs = {k: log_sampled_output(b, port, TS, name=f"log_{k}") for k, port in sampled.items()}
    xlog = LogVectorOutput(panda.state_output, b, TS)
    tlog = LogVectorOutput(tau_fault.get_output_port_generalized_force(), b, TS)
    sim = Simulator(b.Build())
    ResetIntegratorFromFlags(sim, "runge_kutta3", 1e-3).set_target_accuracy(1e-6)
    sim.Initialize()
    sim.AdvanceTo(duration)
    ctx = sim.get_context()
    out = {k: lg.read(ctx)[1]["value"] for k, lg in logs.items()}
    n = min([a.shape[0] for a in out.values()] + [xlog.FindLog(ctx).sample_times().size])
    out = {k: a[:n] for k, a in out.items()}
    out["t"] = xlog.FindLog(ctx).sample_times()[:n]
    out["x"] = xlog.FindLog(ctx).data().T[:n]
    out["delta_tau"] = tlog.FindLog(ctx).data().T[:n]
    out["q"] = out["x"][:, :7]
    return out


hand = fd_loop_by_hand(FE4, T_FE, WEIGHTS)
t = hand["t"]
# the same loop, packaged (same seeds, same integrator)
lib = simulate_fault_diagnosis(FaultDiagnosisLoopConfig(duration=T_FE, actor=ACTOR), FE4)
pairs = {"x": lib.x, "q_meas": lib.q_meas, "delta_q": lib.delta_q, "p_e": lib.p_e, "delta_q_hat": lib.delta_q_hat,
         "sensor_flags": lib.sensor_flags, "q_c": lib.q_c, "delta_tau": lib.delta_tau,
         "delta_y_hat": lib.banks["bank"]["delta_y_hat"], "accel_flags": lib.banks["bank"]["flags"],
         "delta_tau_hat": lib.banks["bank"]["delta_tau_hat"]}
n = min(t.size, lib.t.size)
ch8["hand_duration"] = T_FE
ch8["hand_steps"] = int(t.size)
ch8["lib_steps"] = int(lib.t.size)
ch8["lib_failure"] = lib.failure
ch8["hand_max_dt_vs_lib"] = float(np.max(np.abs(t[:n] - lib.t[:n])))
ch8["hand_max_diff_vs_lib"] = {k: float(np.max(np.abs(hand[k][:n] - v[:n]))) for k, v in pairs.items()}
ch8["hand_max_diff_vs_lib_all"] = max(ch8["hand_max_diff_vs_lib"].values())

# --- the sensor (8.5a): the logged δ_q is FE4, and q̃ − q − δ_q is the ±0.2° noise
q, qm, dq = hand["q"], hand["q_meas"], hand["delta_q"]
dq_entries = np.zeros(7)
for e in FE4:
    dq_entries[e.joint - 1] += e.amplitude
ch8["fe4_max_delta_q_vs_entries"] = float(np.max(np.abs(dq - dq_entries)))
nu = qm - q - dq
ch8["noise_amplitude"] = NOISE
ch8["fe4_max_abs_noise"] = float(np.max(np.abs(nu)))
ch8["fe4_noise_std_over_uniform_std"] = float(np.std(nu) / (NOISE / math.sqrt(3.0)))   # 1 for U(±a)
# --- p_e is the fault-free TCP of the TRUE q (Ass. 8.5)
ch8["fe4_max_p_e_vs_fk_true_q"] = float(np.max(np.abs(hand["p_e"] - np.array([fk_ee(qk)[:3, 3] for qk in q]))))
# --- the estimator in the loop is the numpy actor (8.15), the threshold flags (8.18) and (8.19)
dq_hat_offline = np.array([actor_forward(WEIGHTS, actor_observation(p, qk)) for p, qk in zip(hand["p_e"], qm)])
flags_offline = ((dq_hat_offline < -LAMBDA_S) | (dq_hat_offline > LAMBDA_S)).astype(float)
ch8["fe4_max_dq_hat_vs_actor_forward"] = float(np.max(np.abs(hand["delta_q_hat"] - dq_hat_offline)))
ch8["fe4_flags_equal_threshold_law"] = bool(np.array_equal(hand["sensor_flags"], flags_offline))
ch8["fe4_max_q_c_vs_correction_law"] = float(np.max(np.abs(hand["q_c"] - (qm - flags_offline * dq_hat_offline))))
# --- what the correction buys: q̃ − q carries the fault, q_c − q what the estimate leaves of it
rms = lambda a, axis=0: np.sqrt(np.mean(np.square(a), axis=axis))
ch8["fe4_rms_q_meas_err"] = rms(qm - q).tolist()
ch8["fe4_rms_q_c_err"] = rms(hand["q_c"] - q).tolist()
ch8["fe4_rms_dq_hat_err"] = rms(hand["delta_q_hat"] - dq).tolist()
ch8["fe4_sensor_flag_rate"] = hand["sensor_flags"].mean(axis=0).tolist()
# --- P8-5 in the loop: the actor was trained on the fault-free test motion. With a perfect
# estimate q_c = q + ν and the FE4 run IS that motion (same noise seed); how far it is from it:
nominal = simulate_fault_diagnosis(FaultDiagnosisLoopConfig(duration=T_FE, actor="none"), [])
dist = np.max(np.abs(q - nominal.q[:t.size]), axis=1)
ON_MOTION = 0.01                      # rad: ≈ 3× the ±0.2° noise the actor was trained with
on = dist <= ON_MOTION
healthy = [0, 2, 3, 4, 6]
flag_t = [t[np.argmax(hand["sensor_flags"][:, j] > 0.5)] if np.any(hand["sensor_flags"][:, j] > 0.5) else None
          for j in range(7)]
ch8["fe4_on_motion_bound"] = ON_MOTION
ch8["fe4_t_leaves_motion"] = float(t[np.argmax(~on)]) if np.any(~on) else None
ch8["fe4_joint_leaving_first"] = int(np.argmax(np.abs(q - nominal.q[:t.size])[np.argmax(~on)]) + 1) \
    if np.any(~on) else None
ch8["fe4_first_healthy_flag_t"] = min((flag_t[j] for j in healthy if flag_t[j] is not None), default=None)
ch8["fe4_rms_q_c_err_on_motion"] = rms(hand["q_c"][on] - q[on]).tolist()
ch8["fe4_rms_dq_hat_err_on_motion"] = rms(hand["delta_q_hat"][on] - dq[on]).tolist()
ch8["fe4_sensor_flag_rate_on_motion"] = hand["sensor_flags"][on].mean(axis=0).tolist()
ch8["fe4_max_dist_from_motion"] = float(dist.max())
for k, v in ch8.items():
    print(f"{k:34s} {v}")

# %%
fig, ax = plt.subplots(4, 2, figsize=(9, 9), sharex=True, constrained_layout=True)
for col, j in enumerate((2, 6)):
    a = ax[0, col]
    a.plot(t, dq[:, j - 1], "k", lw=1.4, label="δ_q")
    a.plot(t, hand["delta_q_hat"][:, j - 1], color="C1", lw=0.7, label="δ̂_q (DRL)")
    a.axhline(LAMBDA_S, color="r", ls="--", lw=0.7); a.axhline(-LAMBDA_S, color="r", ls="--", lw=0.7)
    a.set_title(f"joint {j} (faulty)"); a.set_ylabel("δ_q [rad]"); a.legend(fontsize=7)
    a = ax[1, col]
    a.plot(t, qm[:, j - 1] - q[:, j - 1], color="C0", lw=0.7, label="q̃ − q (measured)")
    a.plot(t, hand["q_c"][:, j - 1] - q[:, j - 1], color="C2", lw=0.7, label="q_c − q (corrected (8.19))")
    a.set_ylabel("sensor error [rad]"); a.legend(fontsize=7)
    a = ax[2, col]
    a.plot(t, hand["delta_y_hat"][:, j - 1], color="C3", lw=0.7, label="δ̂_y (UIO), δ_y = 0")
    a.axhline(0.5, color="r", ls="--", lw=0.7); a.axhline(-0.5, color="r", ls="--", lw=0.7)
    a.set_ylabel("δ̂_y [rad/s²]"); a.legend(fontsize=7)
for j, c in zip(healthy, ("C0", "C4", "C5", "C6", "C8")):
    ax[3, 0].plot(t, hand["delta_q_hat"][:, j], color=c, lw=0.6, label=f"δ̂_q,{j + 1}")
ax[3, 0].axhline(LAMBDA_S, color="r", ls="--", lw=0.7); ax[3, 0].axhline(-LAMBDA_S, color="r", ls="--", lw=0.7)
ax[3, 0].set_ylabel("healthy joints [rad]"); ax[3, 0].legend(fontsize=6, ncol=3); ax[3, 0].set_xlabel("t [s]")
ax[3, 1].semilogy(t, np.maximum(dist, 1e-6), "k", lw=0.8, label="max_i |q_i − q_i,nominal|")
ax[3, 1].axhline(ON_MOTION, color="g", ls="--", lw=0.7, label="0.01 rad")
ax[3, 1].set_ylabel("off the training motion [rad]"); ax[3, 1].legend(fontsize=7); ax[3, 1].set_xlabel("t [s]")
for a in ax.ravel():
    if ch8["fe4_t_leaves_motion"] is not None:
        a.axvspan(0.0, ch8["fe4_t_leaves_motion"], color="g", alpha=0.07)
fig.suptitle(f"The hand-built loop of Fig. 8.2, FE4 ({T_FE:g} s); shaded: on the training motion")
plt.show()
print("hand-built vs simulate_fault_diagnosis: max difference over every signal =",
      f"{ch8['hand_max_diff_vs_lib_all']:.3e}")
print(f"on the training motion (t < {ch8['fe4_t_leaves_motion']} s): RMS(q_c − q) = "
      f"{np.round(ch8['fe4_rms_q_c_err_on_motion'], 4).tolist()} vs RMS(q̃ − q) = "
      f"{np.round(ch8['fe4_rms_q_meas_err'], 4).tolist()}; over [0, {T_FE:g}] s RMS(q_c − q) = "
      f"{np.round(ch8['fe4_rms_q_c_err'], 4).tolist()}")

# %% [markdown]
# The hand-built diagram is the library's `build_fault_diagnosis_loop`, sample for sample: same
# blocks, same seeds, same integrator, so the difference above is zero (or round-off).
#
# Inside the loop the estimator block computes exactly the numpy actor on the logged (p_e, q̃),
# the threshold flags and the correction. The sensor adds FE4 plus a noise that fills ±0.2°
# (the printed std ratio is 1 for a uniform law).
#
# The correction is the physics to look at. On the faulty joints q̃ − q is the fault, while
# q_c − q is only what the estimate leaves of it. That holds as long as the robot stays on the
# motion the actor was trained on (the shaded start; the reference is the same loop without faults
# and estimator, with the same noise). There, joint 6's 0.115 rad fault is removed to a few mrad.
# It does not hold for the whole run. The correction (8.19) closes a loop through the estimator:
#
# * an estimate error ε on a flagged joint is injected into q_c, and the PD, which regulates q_c
#   to q*, moves the robot to q* + ε;
# * the memoryless actor cannot tell a displaced robot from a fault in the directions its snapshot
#   [p_e; q̃] does not observe (P8-5: 3 equations for 7 faults). It was trained on the exact test
#   motion only, so it carries the error on instead of removing it, and the loop drifts off the
#   motion.
#
# Joint 2 starts it. Its −0.0309 rad fault is only 19 % above the threshold (P8-8), so δ̂_q,2
# stays inside ±0.026, joint 2 is not corrected, and the PD regulates q_2 to q*_2 − δ_q,2. Later the
# healthy joints' estimates cross ±0.026, and their false flags inject their errors too (P8-7).
# Section 4 isolates the loop on joint 6 alone, where it drifts as well. The UIO bank reads the
# corrupted q_c as acceleration faults, hence the false alarms on δ̂_y.

# %% [markdown]
# ## 2. FE3, FE4 and FE5: the packaged experiments beside Tables 8.2–8.4
#
# * `panda-fd-fe3` (Fig. 8.4, Table 8.2): acceleration faults (8.31) δ_y = [4 sin 6πt, 0, 7 sin 10πt,
#   3 sin 2πt, 0, 8 sin 4πt, 0] with no sensor faults and no estimator. P8-1: with α = 100 the
#   observer's injection slews at most 100 rad/s³. Joint 3 (slope 220) and joint 6 (100.5) are then
#   infeasible in the π reading. The experiment therefore runs three readings: π with α raised on
#   those joints (`raise_alpha_for_slew`: α_3 = 240, α_6 = 120.5; primary), π with α = 100, and the
#   no-π faults 7 sin 10t etc. with α = 100.
# * `panda-fd-fe4` (Fig. 8.5, Table 8.3): the loop of section 1.
# * `panda-fd-fe5` (Fig. 8.6, Table 8.4): joint 1 gets 3 sin 8πt from 1 s plus a sensor step of
#   −0.247 rad from 1.5 s (a mixed fault); joint 7 gets 5 sin 12πt from 3 s (α_7 = 208.5 when raised).
#
# Each joint is measured from its own onset: the acceleration errors and flags from onset + 0.5 s
# (A8-2), the sensor errors from the onset. The tables are the dissertation's 5 s runs. In test
# mode our windows are shorter, so the numbers are indicative.

# %%
from dnnism_drake.diagrams import panda_fd_fe3 as fe3
from dnnism_drake.diagrams import panda_fd_fe4 as fe4
from dnnism_drake.diagrams import panda_fd_fe5 as fe5
from dnnism_drake.experiments import Results

fe3_cfg = dataclasses.replace(fe3.PandaFdFe3Config(), duration=T_FE, save_every=5)   # every 5th sample saved
m3 = fe3.run(fe3_cfg, Results(OUT / "panda-fd-fe3"), progress=False)
ts3 = dict(np.load(OUT / "panda-fd-fe3" / "timeseries.npz"))
ch8["fe3_duration"] = T_FE
ch8["fe3_failure"] = m3["failure"]
ch8["fe3_window"] = m3["window"]
for sfx in ("", "_pi_alpha100", "_no_pi"):
    for key in ("rms_accel_fault_err", "flag_rate", "alpha"):
        ch8[f"fe3_{key}{sfx}"] = m3[f"{key}{sfx}"]
ch8["fe3_slew_rate_bound"] = m3["slew_rate_bound"]
ch8["fe3_targets"] = m3["targets"]
# (8.13): the injected torque is M(q) δ_y with the TRUE q, on every logged sample
model = make_control_plant(PANDA)
mctx = model.CreateDefaultContext()


def mass_matrix(qk):
    model.SetPositions(mctx, qk)
    return model.CalcMassMatrix(mctx)


x3, dy3, dtau3 = ts3["x_pi"], ts3["delta_y_pi"], ts3["delta_tau_pi"]
m_dy = np.array([mass_matrix(xk[:7]) @ d for xk, d in zip(x3, dy3)])
ch8["fe3_max_abs_delta_tau"] = float(np.max(np.abs(dtau3)))
ch8["fe3_max_delta_tau_vs_M_q_delta_y"] = float(np.max(np.abs(dtau3 - m_dy)))
# (8.30): the bank's torque estimate is M(q_c) δ̂_y
qc3, dyh3, dtauh3 = ts3["q_c_pi"], ts3["delta_y_hat_pi"], ts3["delta_tau_hat_pi"]
ch8["fe3_max_delta_tau_hat_vs_M_qc_dy_hat"] = float(np.max(np.abs(
    dtauh3 - np.array([mass_matrix(qk) @ d for qk, d in zip(qc3, dyh3)]))))
# no sensor fault and no estimator in FE3: q_c = q̃ (the sensor error is the noise alone)
ch8["fe3_max_abs_q_c_minus_q"] = float(np.max(np.abs(qc3 - x3[:, :7])))

display(md_table(["joint", "Table 8.2", "π, α raised", "π, α = 100", "no-π, α = 100", "max|δ̇_y|", "α (raised)",
                  "flag rate (π, α raised)"],
                 [[j, fe3.TABLE_8_2.get(j), m3["rms_accel_fault_err"][j - 1],
                   m3["rms_accel_fault_err_pi_alpha100"][j - 1], m3["rms_accel_fault_err_no_pi"][j - 1],
                   m3["slew_rate_bound"][j - 1], m3["alpha"][j - 1], m3["flag_rate"][j - 1]] for j in range(1, 8)]))
print(f"RMS(δ̂_y − δ_y) [rad/s²] on [{m3['window'][0]:g}, {m3['window'][1]:g}] s (healthy joints: RMS of δ̂_y); "
      f"targets {m3['targets']}")
print(f"max |δ_τ − M(q) δ_y| = {ch8['fe3_max_delta_tau_vs_M_q_delta_y']:.2e} (max |δ_τ| = "
      f"{ch8['fe3_max_abs_delta_tau']:.3g} N m); max |δ̂_τ − M(q_c) δ̂_y| = "
      f"{ch8['fe3_max_delta_tau_hat_vs_M_qc_dy_hat']:.2e}")
display(Image(filename=str(OUT / "panda-fd-fe3" / "fig8_4_pi.png")))
display(Image(filename=str(OUT / "panda-fd-fe3" / "flags_pi.png")))

# %% [markdown]
# FE3 (Fig. 8.4). The faulty joints 1, 3, 4, 6 raise their flags and the healthy joints 2, 5, 7 stay
# below ±0.5 (A8-2). With α = 100 joint 3 cannot follow 7 sin 10πt (its slope 220 exceeds what
# v can slew), and its error is an order of magnitude above the others. Raising α to 240 makes it
# trackable again, close to Table 8.2's 0.27. The no-π reading is trackable everywhere with α = 100.
# The torque the plant receives is exactly M(q) δ_y, and the bank's δ̂_τ is exactly M(q_c) δ̂_y.

# %%
fe4_cfg = dataclasses.replace(fe4.PandaFdFe4Config(), duration=T_FE, save_every=1, actor=ACTOR)
m4 = fe4.run(fe4_cfg, Results(OUT / "panda-fd-fe4"), progress=False)
ts4 = dict(np.load(OUT / "panda-fd-fe4" / "timeseries.npz"))
n4 = min(ts4["t"].size, t.size)
ch8["fe4_failure"] = m4["failure"]
ch8["fe4_module_max_diff_vs_hand"] = max(float(np.max(np.abs(ts4[k][:n4] - hand[h][:n4]))) for k, h in (
    ("x", "x"), ("q_meas", "q_meas"), ("delta_q_hat", "delta_q_hat"), ("sensor_flags", "sensor_flags"),
    ("q_c", "q_c"), ("delta_y_hat", "delta_y_hat"), ("flags", "accel_flags")))
for key in ("rms_sensor_fault_err", "sensor_flag_rate", "sensor_flag_rate_expected", "rms_accel_fault_err",
            "accel_flag_rate", "false_sensor_flag_rate_healthy_max", "false_accel_flag_rate_healthy_max",
            "rms_ratio_to_table", "targets", "actor_metadata"):
    ch8[f"fe4_{key}"] = m4[key]
ch8["fe4_actor"] = m4["actor"]
display(md_table(["joint", "δ_q [rad]", "Table 8.3", "RMS(δ̂_q − δ_q)", "f_s rate", "expected f_s rate",
                  "RMS δ̂_y (UIO)", "f_a rate (false)"],
                 [[j, float(dq_entries[j - 1]), fe4.TABLE_8_3.get(j), m4["rms_sensor_fault_err"][j - 1],
                   m4["sensor_flag_rate"][j - 1], m4["sensor_flag_rate_expected"][j - 1],
                   m4["rms_accel_fault_err"][j - 1], m4["accel_flag_rate"][j - 1]] for j in range(1, 8)]))
print(f"packaged panda-fd-fe4 vs the hand-built loop: max difference {ch8['fe4_module_max_diff_vs_hand']:.3e}; "
      f"targets {m4['targets']}")
display(Image(filename=str(OUT / "panda-fd-fe4" / "fig8_5.png")))
display(Image(filename=str(OUT / "panda-fd-fe4" / "fig8_5_flags.png")))

# %% [markdown]
# FE4 (Fig. 8.5). On a healthy joint the RMS column is the RMS of δ̂_q itself, an estimation error.
# The "expected" flag rate is the fraction of samples with |δ_q| above the threshold, the best a
# threshold flag can do. The UIO columns show how much of the estimation error leaks into the
# observers (P8-7).
#
# The experiment is section 1's loop over the whole window. Once the loop has left the training
# motion (section 1: the undetected joint-2 fault, then false flags), δ̂_q wanders on every joint.
# The joint-6 RMS is then well above Table 8.3, the healthy joints flag, and the `targets` line
# reports A8-3 as failed. This is a property of the committed actor, not of the loop.

# %%
# test mode: the π faults only (α raised and α = 100 share one simulation); full: the no-π run as well
fe5_cfg = dataclasses.replace(fe5.PandaFdFe5Config(), duration=T_FE5, save_every=5, actor=ACTOR,
                              readings=["pi", "pi_alpha100"] if TEST else list(fe5.READINGS))
m5 = fe5.run(fe5_cfg, Results(OUT / "panda-fd-fe5"), progress=False)
ch8["fe5_duration"] = T_FE5
ch8["fe5_failure"] = m5["failure"]
for sfx in ("", "_pi_alpha100", "_no_pi"):
    for key in ("rms_accel_fault_err", "accel_flag_rate", "accel_window_start", "alpha"):
        ch8[f"fe5_{key}{sfx}"] = m5.get(f"{key}{sfx}")
for key in ("rms_sensor_fault_err", "sensor_flag_rate", "sensor_flag_rate_expected",
            "false_sensor_flag_rate_healthy_max", "false_accel_flag_rate_healthy_max", "accel_flag_rate_faulty",
            "p8_9_q_c_jump", "p8_9_accel_err_peak", "p8_9_accel_err_peak_before", "slew_rate_bound", "targets"):
    ch8[f"fe5_{key}"] = m5[key]
display(md_table(["joint", "Table 8.4 δ_q", "RMS(δ̂_q − δ_q)", "Table 8.4 δ_y", "π, α raised", "π, α = 100",
                  "no-π, α = 100", "f_a rate (π, α raised)", "window from [s]"],
                 [[j, fe5.TABLE_8_4_SENSOR.get(j), m5["rms_sensor_fault_err"][j - 1], fe5.TABLE_8_4_ACCEL.get(j),
                   m5["rms_accel_fault_err"][j - 1], m5["rms_accel_fault_err_pi_alpha100"][j - 1],
                   (m5.get("rms_accel_fault_err_no_pi") or [None] * 7)[j - 1], m5["accel_flag_rate"][j - 1],
                   m5["accel_window_start"][j - 1]] for j in range(1, 8)]))
print(f"P8-9: jump of q_c,1 − q_1 at the 1.5 s sensor onset = {m5['p8_9_q_c_jump'][0]:.4f} rad (−0.247 uncorrected); "
      f"targets {m5['targets']}")
for name in ("fig8_6_sensor_pi", "fig8_6_accel_pi", "flags_pi", "p8_9_onset_joint1_pi"):
    if (OUT / "panda-fd-fe5" / f"{name}.png").is_file():      # the P8-9 zoom only with a sensor onset after 0
        display(Image(filename=str(OUT / "panda-fd-fe5" / f"{name}.png")))

# %% [markdown]
# FE5 (Fig. 8.6). The acceleration fault on joint 1 (slope 75 < α − α_r = 80) is tracked with
# α = 100, within 2× Table 8.4 (A8-1). The sensor step of −0.247 rad at 1.5 s is estimated by the
# memoryless actor in the same sample and flagged at once. q_c,1 − q_1 therefore jumps by only what
# the estimate misses (printed above; −0.247 uncorrected), and the UIO on joint 1 sees no large
# position step (P8-9). Joint 7's 5 sin 12πt (slope 188) needs α raised (P8-1); with α = 100 its
# error is an order of magnitude larger. Joint 7 is also unobservable from a TCP on its axis
# (P8-6), but FE5 puts no sensor fault there. The sensor side suffers from the same drift as FE4:
# the healthy joints' false sensor flags exceed A8-3's 5 %.

# %% [markdown]
# ## 3. A fault scenario of your own, in YAML
#
# A scenario is a list of `FaultEntry` (joint 1..7, kind `sensor` / `acceleration`, shape `step` /
# `ramp` / `sinusoid`, onset, end, amplitude, frequency, phase). That list is the `faults` field of
# `panda-fd-fe4` / `panda-fd-fe5`. It loads with `pydrake.common.yaml.yaml_load_typed`. The motion
# stays the test motion: the committed actor is memoryless and valid only on the motion it was
# trained on (P8-5).

# %%
from pydrake.common.yaml import yaml_load_typed

from dnnism_drake.errors import ConfigError
from dnnism_drake.faults import FaultEntry


@dataclasses.dataclass
class MyScenario:
    faults: list[FaultEntry] = dataclasses.field(default_factory=list)


MY_YAML = """
faults:
# a sensor step on joint 4 and a sensor drift on joint 3 that stops
- {joint: 4, kind: sensor, shape: step, onset: 0.5, amplitude: 0.08}
- {joint: 3, kind: sensor, shape: ramp, onset: 1.0, end: 1.5, amplitude: 0.1}
# a slow acceleration fault on joint 2 (slope 12 rad/s^3, well below alpha - alpha_r = 80)
- {joint: 2, kind: acceleration, shape: sinusoid, onset: 0.8, amplitude: 2.0, frequency: 6.0}
"""
mine = yaml_load_typed(schema=MyScenario, data=MY_YAML)
own_cfg = FaultDiagnosisLoopConfig(duration=T_FE, actor=ACTOR)
own = simulate_fault_diagnosis(own_cfg, mine.faults)
to = own.t


def entry_value(e, tk):
    """The entry's value at the times tk, from its fields (the FaultEntry docstring)."""
    on = (tk >= e.onset) & (tk < e.end)
    v = {"step": np.full(tk.shape, e.amplitude), "ramp": e.amplitude * (tk - e.onset),
         "sinusoid": e.amplitude * np.sin(e.frequency * tk + e.phase)}[e.shape]
    return np.where(on, v, 0.0)


want = {"sensor": np.zeros((to.size, 7)), "acceleration": np.zeros((to.size, 7))}
for e in mine.faults:
    want[e.kind][:, e.joint - 1] += entry_value(e, to)
ch8["own_entries"] = len(mine.faults)
ch8["own_failure"] = own.failure
ch8["own_max_delta_q_vs_entries"] = float(np.max(np.abs(own.delta_q - want["sensor"])))
ch8["own_max_delta_y_vs_entries"] = float(np.max(np.abs(own.delta_y - want["acceleration"])))
ch8["own_max_abs_delta_q"] = float(np.max(np.abs(own.delta_q)))
ch8["own_max_abs_noise"] = float(np.max(np.abs(own.q_meas - own.q - own.delta_q)))
ch8["own_max_delta_tau_vs_M_q_delta_y"] = float(np.max(np.abs(
    own.delta_tau - np.array([mass_matrix(qk) @ d for qk, d in zip(own.q, own.delta_y)]))))
after = to >= 0.8 + 0.5 - 1e-9                                     # joint 2's onset + 0.5 s (A8-2)
accel_flags = own.banks["bank"]["flags"]
ch8["own_accel_flag_rate_j2_after"] = float(np.mean(accel_flags[after, 1]))
ch8["own_rms_accel_err_j2_after"] = float(rms(own.banks["bank"]["delta_y_hat"][after, 1] - own.delta_y[after, 1]))
first = (to >= 0.5 - 1e-9) & (to < 1.0 - 1e-9)                     # joint 4's first 0.5 s after its onset
ch8["own_rms_dq_hat_err_j4_first_0p5s"] = float(rms(own.delta_q_hat[first, 3] - own.delta_q[first, 3]))
ch8["own_sensor_flag_rate_j4_first_0p5s"] = float(np.mean(own.sensor_flags[first, 3]))
ch8["own_rms_dq_hat_err_j4_after"] = float(rms(own.delta_q_hat[to >= 0.5, 3] - own.delta_q[to >= 0.5, 3]))
for k in [k for k in ch8 if k.startswith("own_")]:
    print(f"{k:34s} {ch8[k]}")

# a bad entry: one clear ConfigError naming the entry, the field, the value and what is allowed
bad = yaml_load_typed(schema=MyScenario, data=MY_YAML.replace("joint: 3,", "joint: 8,"))
try:
    simulate_fault_diagnosis(own_cfg, bad.faults)
    ch8["own_bad_entry_error"] = None
except ConfigError as err:
    ch8["own_bad_entry_error"] = str(err)
print("bad entry ->", ch8["own_bad_entry_error"])

# %%
fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
for j, c in ((3, "C0"), (4, "C2")):
    ax[0].plot(to, own.delta_q[:, j - 1], color=c, lw=1.4, label=f"δ_q,{j}")
    ax[0].plot(to, own.delta_q_hat[:, j - 1], color=c, lw=0.6, alpha=0.8, label=f"δ̂_q,{j} (DRL)")
ax[0].axhline(LAMBDA_S, color="r", ls="--", lw=0.7); ax[0].axhline(-LAMBDA_S, color="r", ls="--", lw=0.7)
ax[0].set_ylabel("sensor fault [rad]"); ax[0].legend(fontsize=7, ncol=2)
for j, c in ((3, "C0"), (4, "C2")):
    ax[1].plot(to, own.q_c[:, j - 1] - own.q[:, j - 1], color=c, lw=0.7, label=f"q_c,{j} − q_{j}")
ax[1].set_ylabel("q_c − q [rad]"); ax[1].legend(fontsize=7)
ax[2].plot(to, own.delta_y[:, 1], "k", lw=1.4, label="δ_y,2")
ax[2].plot(to, own.banks["bank"]["delta_y_hat"][:, 1], color="C1", lw=0.7, label="δ̂_y,2 (UIO)")
ax[2].axhline(0.5, color="r", ls="--", lw=0.7); ax[2].axhline(-0.5, color="r", ls="--", lw=0.7)
ax[2].set_ylabel("acceleration fault [rad/s²]"); ax[2].set_xlabel("t [s]"); ax[2].legend(fontsize=7)
fig.suptitle("A scenario of your own (YAML): sensor step j4, sensor ramp j3, acceleration sinusoid j2")
plt.show()

# %% [markdown]
# The logged faults are the entries, evaluated at the sample times from their fields. The torque
# the plant receives is M(q) δ_y. The SOSM UIO on joint 2 locks onto the slow sinusoid within
# half a second. The actor was trained with a random constant fault in U(±0.35) on every joint of
# the test motion, so joint 4's step is in its distribution: it is estimated and flagged in the
# sample it appears. Joint 3's ramp shows the limits. The estimate lags it, and it is flagged only
# once it exceeds 0.026 rad. When the ramp stops, the flagged joint's estimate does not come back:
# the correction has displaced the robot, and estimate and displacement grow together (the
# feedback that section 4 isolates). Over a longer run the other joints drift the same way as in
# section 1 (`own_rms_dq_hat_err_j4_after` covers the whole run after joint 4's onset).

# %% [markdown]
# ## 4. The DRL sensor-fault estimator (Sec. 8.3.1, Alg. 3, Fig. 8.3)
#
# The committed actor is `dnnism_drake/observers/data/drl_sensor_fault_actor.npz` (`DEFAULT_ACTOR`). It
# was trained by TD3 (stable-baselines3, one CPU thread, seed 0) on the fault-free Panda's test
# motion, simulated by Drake at 1/240 s, with random constant faults U(±0.35 rad)⁷ and ±0.2° noise
# per episode. The reward is −‖δ̂_q − δ_q‖₂ (8.17). Its metadata records the command, the seed, the
# steps and the full config.
#
# P8-5 is the limit of a memoryless estimator: one snapshot [p_e; q̃] gives 3 equations for 7
# unknown faults. The actor can only learn where q lies along the motions it was trained on. Below,
# its error on the test motion (in distribution) is compared with the error on other PD regulations
# q_ready → q_ready + U(±0.35)⁷ (out of distribution), with the same FE4 faults. This uses the
# training environment's sampling at 1/240 s.

# %%
from dnnism_drake.observers.drl_math import DEFAULT_ACTOR
from dnnism_drake.rl.sensor_fault_env import SensorFaultEnvConfig
from dnnism_drake.rl.trajectory_bank import TrajectoryBankConfig, simulate_trajectory_bank

meta = WEIGHTS.metadata
ch8["actor_is_default"] = ACTOR == "default"
ch8["actor_file"] = str(DEFAULT_ACTOR if ACTOR == "default" else ACTOR)
ch8["actor_sizes"] = WEIGHTS.sizes
ch8["actor_num_parameters"] = WEIGHTS.num_parameters
ch8["actor_bounds"] = [float(WEIGHTS.action_low.min()), float(WEIGHTS.action_high.max())]
ch8["actor_metadata"] = {k: meta.get(k) for k in ("trained_by", "command", "seed", "steps", "final_mean_return",
                                                  "td3_return", "torch_version", "p_e_frame")}
for k, v in ch8["actor_metadata"].items():
    print(f"{k:18s} {v}")

# in and out of distribution: FE4 faults on the bank's motions, the environment's noise
env_cfg = SensorFaultEnvConfig()
banks = {"test motion": simulate_trajectory_bank(TrajectoryBankConfig(
             num_trajectories=1, families=["test_motion"], fractions=[1.0])),
         "other regulations": simulate_trajectory_bank(TrajectoryBankConfig(
             num_trajectories=4, families=["regulation"], fractions=[1.0], seed=1))}
rng = np.random.default_rng(3)
ch8["p8_5_rms_err_fe4"], est_on = {}, {}
for label, bank in banks.items():
    errs = []
    for q_traj, p_traj in zip(bank.q, bank.p_e):                     # s = [p_e; q + δ_q + ν] (8.14)
        q_meas = q_traj + dq_entries + rng.uniform(-env_cfg.noise_amplitude, env_cfg.noise_amplitude, q_traj.shape)
        est = np.array([actor_forward(WEIGHTS, actor_observation(p, qk)) for p, qk in zip(p_traj, q_meas)])
        errs.append(est - dq_entries)
        est_on.setdefault(label, est)
    ch8["p8_5_rms_err_fe4"][label] = rms(np.concatenate(errs)).tolist()
labels = list(banks)
display(md_table(["joint", "δ_q (FE4)"] + [f"RMS err, {k}" for k in labels],
                 [[j, float(dq_entries[j - 1])] + [ch8["p8_5_rms_err_fe4"][k][j - 1] for k in labels]
                  for j in range(1, 8)]))
ch8["p8_5_mean_rms_err"] = {k: float(np.mean(v)) for k, v in ch8["p8_5_rms_err_fe4"].items()}
print("mean over the joints:", ch8["p8_5_mean_rms_err"])

# in the loop: joint 6's fault alone, and only joint 6 may flag (Λ_s = ±1 rad on the others, beyond
# the ±0.35 bound). With the exact model q̈ = G y + ν (8.12), G = M⁻¹(q) M(q_c): the joints are
# decoupled while q_c = q, so only joint 6's own estimate can move the robot off the nominal motion.
only6 = [-1.0] * 5 + [-LAMBDA_S, -1.0]
j6_fault = [e for e in FE4 if e.joint == 6]
loop6 = simulate_fault_diagnosis(FaultDiagnosisLoopConfig(duration=T_FE, actor=ACTOR, sensor_threshold_low=only6,
                                                          sensor_threshold_high=[-v for v in only6]), j6_fault)
dev6 = np.abs(loop6.q - nominal.q[:loop6.t.size])
err6 = loop6.delta_q_hat[:, 5] - loop6.delta_q[:, 5]
ch8["loop_only_j6_flag_rates"] = loop6.sensor_flags.mean(axis=0).tolist()
ch8["loop_only_j6_max_dev_other_joints"] = float(dev6[:, [0, 1, 2, 3, 4, 6]].max())
ch8["loop_only_j6_max_dev_j6"] = float(dev6[:, 5].max())
ch8["loop_only_j6_abs_err_j6"] = {f"{tk:g} s": float(abs(err6[min(int(round(tk / TS)), err6.size - 1)]))
                                  for tk in (0.1, 0.5, 1.0, T_FE)}
ch8["loop_only_j6_rms_q_c_err_j6"] = float(rms(loop6.q_c[:, 5] - loop6.q[:, 5]))

# %%
tb = np.arange(banks["test motion"].steps) * banks["test motion"].period
fig, ax = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
for j in range(7):
    ax[0].plot(tb, est_on["test motion"][:, j], color=f"C{j}", lw=0.6, label=f"δ̂_q,{j + 1}")
    ax[0].axhline(dq_entries[j], color=f"C{j}", ls="--", lw=1.0)
ax[0].axhspan(-LAMBDA_S, LAMBDA_S, color="r", alpha=0.08)
ax[0].set_title("not in the loop: the test motion (1/240 s)"); ax[0].set_xlabel("t [s]")
ax[0].set_ylabel("δ̂_q [rad] (dashed: FE4's δ_q)"); ax[0].legend(fontsize=6, ncol=4)
ax[1].plot(t, dist, "k", lw=0.8, label="FE4, every joint may flag (section 1): max_i |q_i − q_i,nom|")
ax[1].plot(loop6.t, dev6[:, 5], color="C5", lw=0.8, label="joint 6's fault alone, only joint 6 flags: |q_6 − q_6,nom|")
ax[1].plot(loop6.t, np.abs(err6), color="C5", ls=":", lw=0.8, label="the same run: |δ̂_q,6 − δ_q,6|")
ax[1].axhline(ON_MOTION, color="g", ls="--", lw=0.7)
ax[1].set_title("in the loop: off the training motion [rad]"); ax[1].set_xlabel("t [s]"); ax[1].legend(fontsize=6)
fig.suptitle("The committed actor with FE4's faults")
plt.show()
print(f"joint 6's fault alone, only joint 6 may flag: |δ̂_q,6 − δ_q,6| at "
      f"{ {k: round(v, 4) for k, v in ch8['loop_only_j6_abs_err_j6'].items()} }, joint 6 off the motion by up to "
      f"{ch8['loop_only_j6_max_dev_j6']:.3f} rad, the other joints by {ch8['loop_only_j6_max_dev_other_joints']:.1e} rad")

# %% [markdown]
# On the test motion itself, not in the loop, the actor is accurate: joint 6's 0.115 rad to a few
# mrad, the healthy joints inside ±0.026 most of the time. Joint 2's −0.031 is not seen (P8-8). On
# other regulations the same actor is badly wrong on every joint, and its flags would fire on all of
# them (P8-5). Retrain it for other motions (`--set bank.fractions=[...]`, `bank.test_q_step`); the
# data README gives the command.
#
# In the loop, the correction feeds the estimate back into the motion (section 1). The right panel
# isolates that loop: joint 6's fault alone, and only joint 6 may flag. The other joints are
# coupled to joint 6 only through G = M⁻¹(q) M(q_c) (8.12) and stay within a few mrad of the nominal
# motion (printed above). Joint 6's few-mrad estimate error, injected by (8.19), displaces joint 6
# by the same amount. The actor, which never saw a displaced joint 6, answers with a larger error,
# and the two grow together: a positive feedback through the correction. A training set around the
# test motion (displaced robots, the remedy P8-5 suggests) did not help when we measured it: the
# supervised baseline trained on targets q* ± 0.05 rad had a 0.14 rad error per step (the
# displacement is a 7-dimensional unknown of its own) and spiralled the same way in FE4 (README,
# Chapter 8).
#
# **Training (Fig. 8.3).** `train_sensor_fault_agent.train` runs the whole experiment: the
# trajectory bank, TD3, the supervised baseline (the γ = 0 optimum TD3 can at best reach), and the
# evaluation on common episodes. The evaluation covers the deterministic actor, the uniform random
# policy of A8-4 (≈ −890 per 1200-step episode, spec §2.6) and δ̂_q = 0. In test mode it runs
# 3000 steps; the first 1000 are random warm-up actions (SB3's `learning_starts`). That budget is
# 2.5 episodes against the 666 of the committed run, enough to leave the random policy behind but
# far from Fig. 8.3's end. In full mode the committed run's numbers are shown instead.

# %%
from dnnism_drake.diagrams import train_sensor_fault_agent as tsa
from dnnism_drake.rl.training import moving_average

if TEST:
    base = tsa.TrainSensorFaultAgentConfig()
    tcfg = dataclasses.replace(
        base, bank=TrajectoryBankConfig(num_trajectories=4, families=["test_motion"], fractions=[1.0]),
        td3=dataclasses.replace(base.td3, total_timesteps=TRAIN_STEPS, learning_starts=1000),
        supervised=dataclasses.replace(base.supervised, epochs=1, episodes_per_epoch=50), eval_episodes=50)
    tr = tsa.train(tcfg)
    tm = tsa.run_metrics(tcfg, tr)
    ch8["train_steps"] = tm["steps"]
    ch8["train_episode_returns"] = [float(v) for v in tr["td3"]["episode_returns"]]
    for k in ("episodes", "first_episode_return", "final_mean_return", "td3_return", "random_policy_return",
              "zero_policy_return", "supervised_return", "steps_per_second"):
        ch8[f"train_{k}"] = tm[k]
    rets, steps = np.asarray(tr["td3"]["episode_returns"]), np.asarray(tr["td3"]["episode_steps"])
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    ax.plot(steps, rets, "o-", label="TD3 episode return (with exploration noise)")
    ax.axhline(tm["td3_return"], color="C1", label=f"TD3 deterministic actor ({tcfg.eval_episodes} fresh episodes)")
    ax.axhline(tm["random_policy_return"], color="k", ls=":", label="random policy")
    ax.axhline(tm["zero_policy_return"], color="0.5", ls="-.", label="δ̂_q = 0")
    ax.axhline(tm["supervised_return"], color="g", ls="--", label="supervised baseline (1 epoch)")
    ax.axvline(tcfg.td3.learning_starts, color="k", lw=0.5)
    ax.set_xlabel("time step"); ax.set_ylabel("return per 1200-step episode"); ax.grid(alpha=0.3)
    ax.set_title(f"A tiny TD3 training ({tm['steps']} steps; cf. Fig. 8.3)"); ax.legend(fontsize=7)
    plt.show()
else:
    committed = Path("..") / "results" / "train-sensor-fault-agent-full"
    for k in ("steps", "final_mean_return", "td3_return"):
        ch8[f"committed_{k}"] = meta.get(k)
    print("the committed run:", {k: meta.get(k) for k in ("command", "seed", "steps", "final_mean_return",
                                                         "td3_return")})
    if (committed / "fig8_3_training_return.png").is_file():
        display(Image(filename=str(committed / "fig8_3_training_return.png")))
for k in [k for k in ch8 if k.startswith(("train_", "committed_"))]:
    print(f"{k:28s} {ch8[k]}")

# %% [markdown]
# The random policy's return lands near the −890 that spec §2.6 derives from E‖δ − a‖ with both
# δ and a uniform in ±0.35 rad on 7 joints. That figure is the evidence that the reward (8.17) is
# the non-squared 2-norm. A few thousand steps already beat the random policy, though not yet the
# constant estimate δ̂_q = 0 (return −1200 E‖δ_q‖ ≈ −635). The episode returns
# with exploration noise, the curve Fig. 8.3 plots, rise from the warm-up level, and they overstate
# a tiny run. Within an episode the fault is constant, so the actor fits the episode it is in. The
# deterministic actor on fresh episodes is the honest figure, and it is still far from the
# supervised baseline. Reaching Fig. 8.3's ≈ −400 takes
# the committed run's 8×10⁵ steps (≈ 45 min on one thread).

# %% [markdown]
# ## Summary
#
# The figures computed above (the test suite runs this notebook in test mode and checks them).

# %%
for k, v in ch8.items():
    print(f"{k:38s} {v}")
