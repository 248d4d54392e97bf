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
# # Chapter 9 — ergonomic human-to-robot handover with the adaptive DNN-ISM, in Drake
#
# In Chapter 9 a 7-joint Franka Emika Panda takes objects of unknown mass from an operator's
# hand. The handover point p_h* is fixed beforehand (Assumption 9.2, p_h* = [0.47, 0.18, 0.47] m).
# The end effector adopts the orientation of the operator's hand, which an IMU on the back of the
# hand measures (9.10). That is what "ergonomic" means in this chapter: the operator does not
# have to twist the wrist to meet the gripper. The reference is the Jacobian-transpose step
# (9.13) on the pose error (9.11)–(9.12), with the axis-angle of Algorithm 4. A two-phase
# supervisor (§9.2.1) grasps once ‖e‖ < ε_e and places the object at q_place. The joints are
# driven by the adaptive DNN-ISM of Theorem 9.1. A 2 × 16 tanh network learns τ_h − v, M(q) is
# known, and the discontinuous gain ρ̂ adapts with leakage below ε_σ = 0.3 (9.22). The object's
# weight is the unknown τ_h that the controller has to reject.
#
# | section | dissertation | here |
# |---|---|---|
# | 1 | §9.2.1: (9.10)–(9.13), Algorithm 4, (4.1) | the equations on the Panda's kinematics, without a simulator: the pose error from the ready pose, Algorithm 4 against Rodrigues, the Jacobian against finite differences, one step of (9.13), and the CLIK iteration of the integrated reading (spec §2.7) with its predicted convergence rate |
# | 2 | §9.3, Fig. 9.4, Theorem 9.1 | the packaged experiment `panda-handover` (`run`): Fig. 9.4, the metrics, and the physics in its logs (the payload in the plant, the command against the object's true weight, the grasp and release conditions, the gain law (9.22) sample by sample) |
# | 3 | §9.3 ("four different objects … up to 1.5 kg"; the list is not reported) | the objects, their order and the IMU profile as YAML: dump, edit, load, and a bad entry with its `ConfigError` |
# | 4 | Fig. 9.3 (photos of the handover) | frames of the scene rendered by Drake's `RenderEngineVtk`: robot, operator, object |
# | 5 | — | the figures beside the targets of the issue |
#
# Everything the dissertation leaves open is a named field of the configs, with its reason
# (spec-ch9 §3.2). That covers the four objects and their IMU targets, the presentation timing,
# the sway of the hand, ε_e = 0.03, ε_p = 0.05 rad, q_place, the gripper times (0.5 s), the
# calibration R_h^b(t0) := R_e^b(q_ready), and the integrated reading of (9.13). The literal
# reading needs about 55 s for the first reach (`panda-handover-literal`).
#
# With `DNNISM_TEST_MODE=1` (the test suite) section 2 runs one handover of the heaviest object,
# the 1.5 kg tool, for 7.8 s. Otherwise it runs the 90 s scenario of §9.3 with its four
# objects, which takes several minutes, and section 3 also simulates its YAML list for 20 s.
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `ch9_handover.ipynb`: edit either, then `jupytext --sync notebooks/ch9_handover.py`.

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
T_SHORT = 7.8                         # test mode: one handover of the tool (grasp ~3.2 s, release ~7.4 s)
T_YAML = 20.0                         # full mode: the YAML scenario of section 3 (two handovers)
OUT = Path(tempfile.mkdtemp(prefix="ch9_"))
ch9 = {}                              # the figures this notebook computes (summary at the end)
ch9["test_mode"] = TEST
print("test mode" if TEST else "full length", "- results in", OUT)


from dnnism_drake.analysis.tables import md_table  # noqa: E402  (Markdown tables for display)


def rotation_angle(R):
    """The angle of a rotation matrix, arccos((tr R - 1)/2) (the closed form, not Algorithm 4)."""
    return float(math.acos(min(1.0, max(-1.0, 0.5 * (np.trace(R) - 1.0)))))


# %% [markdown]
# ## 1. The equations at work, without a simulator
#
# **Kinematics** (Table C.2, (9.9)): `panda_tcp_kinematics()` maps q to (p_e, R_e, J) of the
# Franka Hand TCP in the base frame, using the library's modified-DH model. The Jacobian is
# stacked J = [J_p; J_o] with the linear rows first (4.8). Drake stacks [J_ω; J_v]; P2 in the
# spec covers the swap.
#
# **Hand orientation** (9.10): R_h^b(t) = R_h^b(t0) Rx(a_x) Ry(a_y) Rz(a_z), with the IMU angles
# relative to the calibration. The calibration is R_h^b(t0) := R_e^b(q_ready) (spec §2.4), so
# the orientation error is zero at the ready pose while the hand holds its calibration attitude.
#
# **Pose error** (9.11)–(9.12): e_pos = p_h* − p_e and e_or = α R_e ω, where (α, ω) is the
# axis-angle (Algorithm 4) of R_e^T R_h. Both parts are desired − current. The OCR's signs
# would make (9.13) diverge (spec §2.6).
#
# **Reference** (9.13): q* = q + κ J(q)^T e with κ = 0.6. The integrated reading [ASSUMPTION,
# spec §2.7] iterates the same step on a reference state,
# r_{k+1} = clip(r_k + κ_int J(r_k)^T e(r_k), q_min, q_max) with κ_int = 0.3, once per 1 ms sample.
#
# Two exact properties are checked below. First, along the step direction d = J^T e,
# d‖e‖²/ds = −2‖J^T e‖² at s = 0. This holds for the orientation part too, because
# e_or · (d e_or/ds) = −e_or · ω_e for the axis-angle vector (α < π). So a small enough step
# of (9.13) always reduces ‖e‖ (U3). Second, near the solution the CLIK error obeys
# e_{k+1} ≈ (I − κ_int J J^T) e_k. It therefore converges linearly at the rate
# max_i |1 − κ_int λ_i(J J^T)| if κ_int λ_max < 2, and the slowest mode sets the rate.

# %%
from dnnism_drake.hri import handover_math as hm
from dnnism_drake.hri.handover import P_H_STAR, panda_tcp_kinematics
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN, Q_READY

kin = panda_tcp_kinematics()
P_STAR = np.asarray(P_H_STAR)
OBJECTS = hm.chapter9_objects()
TOOL = OBJECTS[3]                                       # 1.5 kg, IMU target (10, 20, 30) deg
EPS_E = hm.HandoverSupervisorConfig().eps_e
q_r = Q_READY.copy()
p_r, R_cal, J_r = kin(q_r)                              # R_h^b(t0) := R_e^b(q_ready)
R_rel_tool = hm.rot_x(math.radians(10)) @ hm.rot_y(math.radians(20)) @ hm.rot_z(math.radians(30))
R_tool = hm.imu_rotation(R_cal, np.deg2rad(TOOL.imu_target_deg))       # (9.10)


def err(q, R_h):
    p, R, _ = kin(q)
    return hm.pose_error(P_STAR, p, R, R_h)


e_cal, e_tool = err(q_r, R_cal), err(q_r, R_tool)
ch9["ready_tcp"] = p_r.tolist()
ch9["ready_norm_e_pos"] = float(np.linalg.norm(e_cal[:3]))
ch9["ready_norm_e_or_calibration"] = float(np.linalg.norm(e_cal[3:]))
ch9["ready_norm_e_or_tool"] = float(np.linalg.norm(e_tool[3:]))
ch9["tool_rotation_angle_closed_form"] = rotation_angle(R_rel_tool)
ch9["tool_imu_rotation_vs_elementary"] = float(np.max(np.abs(R_tool - R_cal @ R_rel_tool)))

# Algorithm 4 against Rodrigues (4.1): random axes, angles in (0, pi) and at both branches' edges
rng = np.random.default_rng(0)
test_angles = np.r_[rng.uniform(0.0, math.pi, 300), 1e-10, 1e-7, 1e-3, math.pi - 1e-4, math.pi - 1e-7, math.pi]
aa_R_err, aa_R_err_pi, aa_alpha_err, eor_err = 0.0, 0.0, 0.0, 0.0
for a in test_angles:
    w = rng.normal(size=3)
    w /= np.linalg.norm(w)
    R = hm.rodrigues(a, w)
    alpha, omega = hm.axis_angle(R)
    R_err = float(np.linalg.norm(hm.rodrigues(alpha, omega) - R))
    if math.pi - a < 1e-6:             # the alpha = pi branch: the axis from a column of R + I
        aa_R_err_pi = max(aa_R_err_pi, R_err)
    else:
        aa_R_err = max(aa_R_err, R_err)
    aa_alpha_err = max(aa_alpha_err, abs(alpha - a))
    if a < math.pi - 1e-3:             # U2: R_h = R_e Rot(w, a) gives e_or = a R_e w
        eor_err = max(eor_err, float(np.linalg.norm(hm.orientation_error(R_cal, R_cal @ R) - a * (R_cal @ w))))
ch9["alg4_roundtrip_max_R_err"] = aa_R_err
ch9["alg4_roundtrip_max_R_err_pi_branch"] = aa_R_err_pi
ch9["alg4_max_angle_err"] = aa_alpha_err
ch9["e_or_vs_angle_axis_max_err"] = eor_err

# J = [J_p; J_o] against central differences of p_e and of R_e (omega = vee(dR R^T))
h = 1e-6
J_fd = np.zeros((6, 7))
for i in range(7):
    dq = np.zeros(7)
    dq[i] = h
    (pp, Rp, _), (pm, Rm, _) = kin(q_r + dq), kin(q_r - dq)
    J_fd[:3, i] = (pp - pm) / (2 * h)
    J_fd[3:, i] = hm.vee((Rp - Rm) / (2 * h) @ R_cal.T)
ch9["jacobian_max_err_vs_fd"] = float(np.max(np.abs(J_fd - J_r)))

# d||e||^2/ds along d = J^T e is -2 ||J^T e||^2, for the calibration hand and for the tool's
ch9["descent_rel_err"], ch9["step_0p6_norm_e"], ch9["step_0p05_norm_e"] = {}, {}, {}
for label, R_h, e in (("calibration", R_cal, e_cal), ("tool", R_tool, e_tool)):
    d = J_r.T @ e
    f = lambda s: float(np.linalg.norm(err(q_r + s * d, R_h)) ** 2)   # noqa: E731
    slope = (f(1e-6) - f(-1e-6)) / 2e-6
    ch9["descent_rel_err"][label] = float(abs(slope + 2 * d @ d) / (2 * d @ d))
    for kappa, key in ((0.6, "step_0p6_norm_e"), (0.05, "step_0p05_norm_e")):
        q1 = hm.jacobian_transpose_reference(q_r, J_r, e, kappa)          # (9.13), literal
        ch9[key][label] = [float(np.linalg.norm(e)), float(np.linalg.norm(err(q1, R_h)))]
ch9["ready_eig_JJt"] = np.linalg.eigvalsh(J_r @ J_r.T).tolist()

display(md_table(["quantity", "value"], [
    ["TCP at q_ready [m]", str(np.round(p_r, 4).tolist())],
    ["‖e_pos‖ at q_ready [m] (spec §3.2: 0.243)", ch9["ready_norm_e_pos"]],
    ["‖e_or‖ at q_ready, hand at the calibration [rad]", ch9["ready_norm_e_or_calibration"]],
    ["‖e_or‖ at q_ready, hand at the tool's (10, 20, 30)° [rad]", ch9["ready_norm_e_or_tool"]],
    ["angle of Rx(10°) Ry(20°) Rz(30°), arccos((tr − 1)/2) [rad]", ch9["tool_rotation_angle_closed_form"]],
    ["Algorithm 4 → (4.1) round trip, max ‖R' − R‖ (304 rotations, α ∈ [1e-10, π − 1e-4])",
     ch9["alg4_roundtrip_max_R_err"]],
    ["the same on the α = π branch (π − α < 1e-6: α = π − 1e-7, π)", ch9["alg4_roundtrip_max_R_err_pi_branch"]],
    ["Algorithm 4, max |α' − α|", ch9["alg4_max_angle_err"]],
    ["max ‖e_or − α R_e ω‖ for R_h = R_e Rot(ω, α)", ch9["e_or_vs_angle_axis_max_err"]],
    ["max |J − J_fd| (J = [J_p; J_o], central differences)", ch9["jacobian_max_err_vs_fd"]],
    ["d‖e‖²/ds vs −2‖Jᵀe‖², rel. error (calibration / tool)",
     f"{ch9['descent_rel_err']['calibration']:.1e} / {ch9['descent_rel_err']['tool']:.1e}"],
    ["one step (9.13), κ = 0.6: ‖e‖ before → after (calibration)",
     str(np.round(ch9["step_0p6_norm_e"]["calibration"], 4).tolist())],
    ["one step (9.13), κ = 0.6: ‖e‖ before → after (tool)", str(np.round(ch9["step_0p6_norm_e"]["tool"], 4).tolist())],
    ["one step (9.13), κ = 0.05: ‖e‖ before → after (tool)",
     str(np.round(ch9["step_0p05_norm_e"]["tool"], 4).tolist())],
    ["eigenvalues of J Jᵀ at q_ready", str(np.round(ch9["ready_eig_JJt"], 3).tolist())],
]))

# %% [markdown]
# The ready pose is 0.243 m from p_h*. With the hand at the calibration the orientation error
# is zero. With the tool's orientation, ‖e_or‖ is the angle of Rx Ry Rz (closed form).
# Algorithm 4 inverts Rodrigues' formula to round-off, α → 0 included. It uses atan2 for the
# angle, which stays accurate near both ends where the arccos of the algorithm loses digits. On
# the α = π branch the axis comes from a column of R + I, which is exact at α = π and off by
# O(π − α) just below it (still 1e-7). The descent identity holds to finite-difference accuracy,
# for the position error and for a 0.67 rad orientation error alike. So one literal step reduces
# ‖e‖, with κ = 0.05 and with κ = 0.6. That does not make the iteration of the step converge
# for every κ: J Jᵀ has eigenvalues up to about 3.3 here, so κ = 0.6 puts κ λ_max close to 2.
#
# The same iteration, repeated, is the integrated reference. It starts at q_ready with the hand
# at the tool's orientation, once with κ_int = 0.3 (the default) and once with 0.6.

# %%
def clik(R_h, kappa_int, steps):
    """The integrated reading of (9.13) from q_ready with a still hand: r and ||e(r_k)|| for k < steps."""
    r, norms = q_r.copy(), np.empty(steps)
    for k in range(steps):
        p, R, J = kin(r)
        e = hm.pose_error(P_STAR, p, R, R_h)
        norms[k] = np.linalg.norm(e)
        r = hm.clik_step(r, J, e, kappa_int, Q_MIN, Q_MAX)
    return r, norms


ch9["clik"] = {}
clik_norms = {}
for kappa_int, steps in ((0.3, 1000), (0.6, 2300)):
    r_end, en = clik(R_tool, kappa_int, steps)
    lam = np.linalg.eigvalsh(kin(r_end)[2] @ kin(r_end)[2].T)       # at the solution r*
    tail = np.flatnonzero((en > 1e-6) & (en < 1e-4))                  # the linear regime
    rate = float((en[tail[-1]] / en[tail[0]]) ** (1.0 / (tail[-1] - tail[0]))) if tail.size > 1 else None
    clik_norms[kappa_int] = en
    ch9["clik"][str(kappa_int)] = {
        "steps_below_eps_e": int(np.argmax(en < EPS_E)) if np.any(en < EPS_E) else None,
        "steps_below_1e-6": int(np.argmax(en < 1e-6)) if np.any(en < 1e-6) else None,
        "max_norm_e": float(en.max()), "norm_e_0": float(en[0]), "final_norm_e": float(en[-1]),
        "monotone": bool(np.all(np.diff(en) <= 0.0)), "measured_rate": rate,
        "predicted_rate": float(np.max(np.abs(1.0 - kappa_int * lam))), "kappa_lambda_max": float(kappa_int * lam[-1]),
        "r_within_limits": bool(np.all(r_end > Q_MIN) and np.all(r_end < Q_MAX))}
display(md_table(["κ_int", "‖e‖ < ε_e after [steps = ms]", "‖e‖ < 1e-6 after", "max ‖e‖", "monotone",
                  "κ_int λ_max(J Jᵀ) at r*", "rate, measured", "rate, max|1 − κ_int λ_i|"],
                 [[k, v["steps_below_eps_e"], v["steps_below_1e-6"], v["max_norm_e"], v["monotone"],
                   v["kappa_lambda_max"], v["measured_rate"], v["predicted_rate"]] for k, v in ch9["clik"].items()],
                 digits=7))
fig, ax = plt.subplots(figsize=(7, 3.5), constrained_layout=True)
for (kappa_int, en), c in zip(clik_norms.items(), ("C0", "C3")):
    ax.semilogy(en, color=c, label=f"κ_int = {kappa_int}")
    k0 = ch9["clik"][str(kappa_int)]["steps_below_1e-6"]
    if k0 is not None:
        kk = np.arange(k0 - 400, min(k0 + 300, en.size))
        ax.semilogy(kk, 1e-6 * ch9["clik"][str(kappa_int)]["predicted_rate"] ** (kk - k0), "k:", lw=1)
ax.axhline(EPS_E, color="g", ls="--", lw=0.8, label="ε_e = 0.03 (grasp)")
ax.set_xlabel("CLIK step k (1 step = 1 ms of the reference)"); ax.set_ylabel("‖e(r_k)‖")
ax.set_title("The integrated reading of (9.13), hand at the tool's orientation; dotted: predicted rate")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# With κ_int = 0.3 the reference reaches the grasp tolerance in under 0.1 s of controller samples
# and then converges linearly. The rate in the tail agrees with max_i |1 − κ_int λ_i(J Jᵀ)| to
# about 1e-6. Here the slowest task direction sets it: 1 − κ_int λ_min, with λ_min about 0.04.
# With κ_int = 0.6, κ_int λ_max is close to 2. The error first grows (a transient divergence,
# spec §2.7), and the tail is set by the LARGEST eigenvalue instead: 1 − κ_int λ_max ≈ −0.994,
# a component that flips sign at every step and barely shrinks. That is why the scenario uses
# 0.3. In the closed loop the robot does not follow r instantly. The nominal dynamics
# (Kp = Kd = 5) set how fast q follows q* = r, and the grasp test uses the MEASURED pose.

# %% [markdown]
# ## 2. A handover: Fig. 9.4 and the physics in the logs
#
# `panda-handover` simulates the loop of Figs. 9.1–9.2 at 1 ms: operator, IMU, reference,
# supervisor, DNN-ISM, and the Panda with gravity ON. The station adds the robot-only gravity
# torque, as libfranka does (App. C.2). So neither the object's weight nor its inertia is known
# to the controller: they are τ_h. `HandoverPayload` attaches the grasped object's mass, CoM and
# inertia to the plant's payload body, at the sample after the grasp. In test mode the one object
# is the 1.5 kg tool. The Fig. 9.4 plot comes from the library's `plot_handover`.

# %%
from dnnism_drake.diagrams import panda_handover
from dnnism_drake.experiments import Results

if TEST:
    cfg = panda_handover.PandaHandoverConfig(duration=T_SHORT, objects=[TOOL], replay=False, save_every=1)
else:
    cfg = panda_handover.PandaHandoverConfig(save_every=1)            # the 90 s scenario, replay.html on
res = Results(OUT / "panda-handover")
res.save_config(cfg)
m = panda_handover.run(cfg, res, progress=not TEST)
res.save_metrics(m)
ts = dict(np.load(res.path("timeseries.npz")))
ch9["run_duration"] = cfg.duration
ch9["run_object_names"] = [o.name for o in cfg.objects]
for key in ("failure", "handovers_completed", "objects", "grasp_times", "release_times", "available_times",
            "time_to_reach_after_available", "max_time_to_reach_after_available", "final_pos_err_m",
            "final_or_err_rad", "fraction_sigma_below_eps_outside_events", "fraction_sigma_below_eps_overall",
            "sigma_t0", "max_sigma", "sigma_spikes", "max_sigma_return_time_s", "rho_hat_t0", "min_rho_hat",
            "max_rho_hat", "final_rho_hat", "max_abs_tau", "max_abs_tau_component", "max_weight_norm_ratio",
            "joint_limit_violations", "min_pose_error_norm", "eps_sigma", "reference_mode", "wall_time_s"):
    ch9[f"run_{key}"] = m[key]
ch9["run_targets"] = m["targets"]
display(md_table(["figure", "value"], [
    ["objects", ", ".join(ch9["run_object_names"])], ["failure", m["failure"]],
    ["handovers completed", m["handovers_completed"]],
    ["available / grasp / release times [s]", f"{np.round(m['available_times'], 3).tolist()} / "
     f"{np.round(m['grasp_times'], 3).tolist()} / {np.round(m['release_times'], 3).tolist()}"],
    ["max time to reach after availability [s]", m["max_time_to_reach_after_available"]],
    ["final ‖e_pos‖ [m] / ‖e_or‖ [rad] (from 5 s after the last release)",
     "– (needs all 4 objects)" if m["final_pos_err_m"] is None
     else f"{m['final_pos_err_m']:.4f} / {m['final_or_err_rad']:.4f}"],
    ["‖σ(t0)‖", m["sigma_t0"]], ["max ‖σ‖", m["max_sigma"]],
    ["fraction ‖σ‖ ≤ ε_σ outside 3 s after grasp/release", m["fraction_sigma_below_eps_outside_events"]],
    ["spikes above ε_σ / longest [s]", f"{m['sigma_spikes']} / {m['max_sigma_return_time_s']:.3f}"],
    ["ρ̂(t0) / min ρ̂ / max ρ̂ / final ρ̂", f"{m['rho_hat_t0']} / {m['min_rho_hat']} / {m['max_rho_hat']:.3f} / "
                                        f"{m['final_rho_hat']:.3f}"],
    ["max ‖τ‖ [N m]", m["max_abs_tau"]], ["max ‖vec V_j‖ / (V̄_j + α_j)", m["max_weight_norm_ratio"]],
    ["joint-limit violations (samples)", m["joint_limit_violations"]], ["wall time [s]", m["wall_time_s"]],
]))
display(Image(filename=str(res.path("fig9_4.png"))))
display(Image(filename=str(res.path("imu.png"))))

# %% [markdown]
# The top plot of Fig. 9.4 shows the pose error, with yellow spans while an object is held.
# During REACH the error goes to zero, and the end effector follows the sway of the hand. While
# placing, the error is the distance from q_place's pose to the hand. The middle plot is ‖σ‖. It
# is exactly 0 at t0 (integral sliding mode: no reaching phase). It stays below ε_σ except after
# a grasp or release, when the dynamics jump (C3), and for brief moments in the first seconds,
# while the network learns v from its random initial weights. The bottom plot is ρ̂. It starts
# at 0 and grows only while ‖σ‖ > ε_σ. Below ε_σ it leaks back.
#
# The logs carry more than the plots show. The next cell checks them against the model:
#
# * the payload in the plant equals the object's mass between grasp and release, and 0 otherwise;
# * at the release, the robot holds the object still at q_place while the gripper opens
#   (`open_time`). The average command there must supply the object's weight, u ≈ −τ_g,payload(q).
#   Here τ_g,payload is the difference of the plant's gravity generalized forces with and without
#   the payload, and also J_p(q)ᵀ m g at the object's CoM from the DH model. The chattering unit
#   vector term averages to the equivalent control. The station's gravity compensation is
#   robot-only, so this is what the DNN-ISM rejects;
# * each grasp starts at a sample where the MEASURED pose is within ε_e of (p_h*, R_h). R_h is
#   rebuilt here from the IMU profile and (9.10). Each release starts once ‖q − q_place‖ < ε_p;
# * the gain law (9.22), ρ̂_{k+1} = ρ̂_k + T_s μ ‖σ_k‖ ‖C2 M(q_k)⁻¹‖ sign(‖σ_k‖ − ε_σ), clamped at
#   0. The sign is checked on every logged sample and the magnitude on up to 3000 of them, with
#   M(q) from a separate robot-only model plant.

# %%
from dnnism_drake.hri.handover import HandoverPayload
from dnnism_drake.loops import make_control_plant
from dnnism_drake.loops.handover import sigma_spikes
from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda.dynamics import get_payload_body
from dnnism_drake.plants.panda.parameters import EE_OFFSET

t, x, u, rho = ts["t"], ts["x"], ts["u"], ts["rho"]
sn = np.linalg.norm(ts["sigma"], axis=1)
grasps, releases = ts["grasp_times"].tolist(), ts["release_times"].tolist()
n_done = min(len(grasps), len(releases))
close_t, open_t = cfg.supervisor.close_time, cfg.supervisor.open_time
q_place = np.asarray(cfg.reference.q_place)

# --- the payload in the plant: the object's mass while held, 0 otherwise
held_any = np.zeros(t.size, dtype=bool)
ch9["payload_mass_held"], ch9["object_masses"] = [], [o.mass for o in cfg.objects[:n_done]]
for i in range(n_done):
    held = (t > grasps[i] + 0.002) & (t < releases[i] - 0.002)
    ch9["payload_mass_held"].append(sorted(set(ts["payload_mass"][held].tolist())))
    held_any |= (t > grasps[i] - 0.002) & (t < releases[i] + 0.002)
ch9["payload_mass_max_when_free"] = float(np.max(ts["payload_mass"][~held_any]))

# --- the still window before the release of the heaviest object handed over
plant = make_control_plant(cfg.panda)
pctx = plant.CreateDefaultContext()
payload = HandoverPayload(plant, get_payload_body(plant), tcp_offset=EE_OFFSET)
g_vec = plant.gravity_field().gravity_vector()
i_heavy = max(range(n_done), key=lambda i: cfg.objects[i].mass)
obj = cfg.objects[i_heavy]
win = (t > releases[i_heavy] - open_t) & (t < releases[i_heavy] - 0.01)
tau_pay, tau_pay_dh = [], []
for k in np.flatnonzero(win):
    plant.SetPositions(pctx, x[k, :7])
    payload.attach(pctx, obj, i_heavy)
    g_with = plant.CalcGravityGeneralizedForces(pctx)
    payload.detach(pctx)
    tau_pay.append(g_with - plant.CalcGravityGeneralizedForces(pctx))      # the object's weight, joint space
    J_com = K.geometric_jacobian(x[k, :7], point_in_flange=(0.0, 0.0, EE_OFFSET + obj.com_offset))[:3]
    tau_pay_dh.append(J_com.T @ (obj.mass * g_vec))
tau_pay, u_mean = np.mean(tau_pay, axis=0), np.mean(u[win], axis=0)
ch9["still_object"] = obj.name
ch9["still_window"] = [float(t[win][0]), float(t[win][-1])]
ch9["still_max_abs_qdot"] = float(np.max(np.abs(x[win, 7:])))
ch9["still_tau_payload"] = tau_pay.tolist()
ch9["still_u_mean"] = u_mean.tolist()
ch9["still_norm_tau_payload"] = float(np.linalg.norm(tau_pay))
ch9["still_rel_err_u_vs_payload_weight"] = float(np.linalg.norm(u_mean + tau_pay) / np.linalg.norm(tau_pay))
ch9["payload_gravity_drake_vs_dh_max_diff"] = float(np.max(np.abs(np.array(tau_pay_dh).mean(axis=0) - tau_pay)))

# --- the grasp and release conditions, recomputed from the logged joint positions
A, f_sway, w_sway = math.radians(cfg.imu.sway_amplitude_deg), cfg.imu.sway_frequency, np.asarray(cfg.imu.sway_weights)
assert not any(cfg.imu.noise_std_deg) and cfg.imu.heading_drift_deg_per_s == 0.0   # the profile below is exact
ch9["grasp_norm_e"], ch9["grasp_ee_turn_rad"], ch9["grasp_hand_turn_rad"], ch9["grasp_ee_vs_hand_rad"] = [], [], [], []
ch9["grasp_target_turn_rad"] = [rotation_angle(hm.imu_rotation(np.eye(3), np.deg2rad(o.imu_target_deg)))
                                for o in cfg.objects[:n_done]]        # the IMU target alone, without the sway
ch9["release_place_dist"] = []
for i in range(n_done):
    k = int(np.argmin(np.abs(t - (grasps[i] - close_t)))) - 1          # the sample the supervisor read
    # object i is presented after its hand transition has ended: the IMU reads its target + the sway
    a = np.deg2rad(cfg.objects[i].imu_target_deg) + A * math.sin(2 * math.pi * f_sway * t[k]) * w_sway
    R_h = hm.imu_rotation(R_cal, a)                                     # (9.10)
    p, R_e, _ = kin(x[k, :7])
    ch9["grasp_norm_e"].append(float(np.linalg.norm(hm.pose_error(P_STAR, p, R_e, R_h))))
    ch9["grasp_ee_turn_rad"].append(rotation_angle(R_cal.T @ R_e))     # how far the EE turned from t0
    ch9["grasp_hand_turn_rad"].append(rotation_angle(R_cal.T @ R_h))
    ch9["grasp_ee_vs_hand_rad"].append(rotation_angle(R_e.T @ R_h))
    k = int(np.argmin(np.abs(t - (releases[i] - open_t)))) - 1
    ch9["release_place_dist"].append(float(np.linalg.norm(x[k, :7] - q_place)))

# --- the gain law (9.22), 'proof' norm: rho_{k+1} - rho_k = Ts mu ||sigma_k|| ||C2 M^-1(q_k)|| sign(||sigma_k|| - eps)
gain, Ts = cfg.controller.gain, cfg.controller.period
assert gain.leaky_norm == "proof" and cfg.controller.sliding.c2 == 1.0 and not cfg.controller.sliding.C2  # C2 = I
model = make_control_plant(dataclasses.replace(cfg.panda, payload_mass=0.0))    # the robot-only M(q)
mctx = model.CreateDefaultContext()
d_rho = np.diff(rho)
up = sn[:-1] > gain.eps_sigma
ch9["gain_sign_law_fraction"] = float(np.mean(np.where(up, d_rho > 0, (d_rho < 0) | ((rho[1:] == 0) & (d_rho <= 0)))))
ks = np.flatnonzero((rho[:-1] > 0) & (rho[1:] > 0))
ks = ks[::max(1, ks.size // 3000)]
inv_norm = []
for k in ks:
    model.SetPositions(mctx, x[k, :7])
    inv_norm.append(np.linalg.norm(np.linalg.inv(model.CalcMassMatrix(mctx)), 2))
pred = Ts * gain.mu * sn[ks] * np.array(inv_norm) * np.sign(sn[ks] - gain.eps_sigma)
ch9["gain_law_samples"] = int(ks.size)
ch9["gain_law_max_rel_err"] = float(np.max(np.abs(d_rho[ks] - pred) / np.abs(pred)))
ch9["rho_hat_before_first_grasp_max"] = float(np.max(rho[t < grasps[0]])) if n_done else None
ch9["rho_hat_at_still_release"] = float(rho[win][-1])

# --- the sigma spikes: the largest starts right after a grasp or a release
spikes = sigma_spikes(t, sn, gain.eps_sigma)
peaks = [float(np.max(sn[(t >= a) & (t < (b if math.isfinite(b) else np.inf))])) for a, b in spikes]
big = spikes[int(np.argmax(peaks))] if spikes else None
events = sorted(grasps + releases)
before = [e for e in events if big is not None and e <= big[0]]
ch9["largest_spike"] = list(big) if big else None
ch9["largest_spike_peak"] = max(peaks) if peaks else None
ch9["largest_spike_start_after_event_s"] = float(big[0] - before[-1]) if before else None

display(md_table(["handover", "object", "mass [kg]", "payload in the plant while held [kg]",
                  "‖e‖ at grasp start (≤ ε_e = 0.03)", "IMU target's turn [rad]", "hand turned [rad]", "EE turned [rad]",
                  "∠(R_e, R_h) at grasp [rad]", "‖q − q_place‖ at release start (≤ ε_p = 0.05)"],
                 [[i + 1, cfg.objects[i].name, cfg.objects[i].mass, ch9["payload_mass_held"][i],
                   ch9["grasp_norm_e"][i], ch9["grasp_target_turn_rad"][i], ch9["grasp_hand_turn_rad"][i],
                   ch9["grasp_ee_turn_rad"][i],
                   ch9["grasp_ee_vs_hand_rad"][i], ch9["release_place_dist"][i]] for i in range(n_done)]))
display(md_table(["joint", "−τ_g,payload(q) [N m] (the object's weight)", "mean u [N m]"],
                 [[j + 1, -tau_pay[j], u_mean[j]] for j in range(7)]))
print(f"still window before the release of the {obj.name} "
      f"({ch9['still_window'][0]:.3f}-{ch9['still_window'][1]:.3f} s, "
      f"max |q̇| = {ch9['still_max_abs_qdot']:.3f} rad/s): ‖u_mean + τ_g,payload‖ / ‖τ_g,payload‖ = "
      f"{ch9['still_rel_err_u_vs_payload_weight']:.3f} of {ch9['still_norm_tau_payload']:.2f} N m; "
      f"Drake vs J_pᵀ m g (DH): {ch9['payload_gravity_drake_vs_dh_max_diff']:.1e} N m")
print(f"payload when no object is held: max {ch9['payload_mass_max_when_free']} kg; ρ̂ at the {obj.name}'s release "
      f"{ch9['rho_hat_at_still_release']:.2f} (‖τ_g,payload‖ = {ch9['still_norm_tau_payload']:.2f} N m)")
print(f"gain law (9.22): sign(Δρ̂) = sign(‖σ‖ − ε_σ) (or clamped at 0) on "
      f"{100 * ch9['gain_sign_law_fraction']:.2f} % "
      f"of the samples; |Δρ̂ − T_s μ ‖σ‖ ‖M⁻¹‖ sign(·)| / |·| ≤ {ch9['gain_law_max_rel_err']:.1e} on "
      f"{ch9['gain_law_samples']} samples with ρ̂ > 0")
print(f"largest ‖σ‖ spike: {np.round(ch9['largest_spike'], 3).tolist()} s, peak {ch9['largest_spike_peak']:.2f}, "
      f"starting {ch9['largest_spike_start_after_event_s']:.3f} s after a grasp/release")

# %% [markdown]
# The controller is never told the object's mass: the plant carries it from the sample after the
# grasp to the release. At that sample the payload's torque appears at once, σ leaves the band,
# and the network starts re-learning τ_h − v. Meanwhile ρ̂ grows, exactly by the law (9.22),
# until the unit-vector term brings ‖σ‖ back below ε_σ, and then it leaks back. By the release the
# robot holds still, and the average command matches the object's weight torque to a few percent
# of its norm. The weight is the same whether Drake computes it or the DH Jacobian at the
# object's CoM does. That is the rejection of τ_h that the integral sliding mode promises
# (Theorem 9.1). In the short run ρ̂ settles near ‖τ_g,payload‖. That is consistent with the
# unit-vector term, whose average has a norm of at most ρ̂, carrying most of a load the network
# has had only seconds to learn. In the 90 s run the tool comes fourth and max ρ̂ is 6.7, so the
# network carries part of its weight there. Before each grasp the EE has turned by the hand's
# rotation (the object's IMU target plus the sway): this is the ergonomic part.

# %% [markdown]
# ## 3. The objects, their order and the IMU profile: a YAML list
#
# The dissertation does not list its four objects, so they are a config field: `objects`, a
# list of `HandoverObject` (name, mass, CoM offset, shape, size, IMU target), presented in that
# order. Below is the default list, as `dump_config` writes it. After it comes a scenario of our
# own: the tool first, then a mug, with a calmer hand (1° of sway). `load_config` reads it into
# the experiment's config. The fields it does not set keep their defaults, and the whole config
# is validated. A bad entry raises one `ConfigError` that names the entry, the field, the value
# and what is allowed.

# %%
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.hri.handover import SimulatedHumanImu

default_yaml = dump_config(panda_handover.PandaHandoverConfig())
objects_yaml = default_yaml[default_yaml.index("objects:"):default_yaml.index("presentation:")]
print(objects_yaml)

MY_YAML = """\
objects:
- name: tool
  mass: 1.5
  com_offset: 0.1
  shape: box
  size: [0.05, 0.05, 0.2]
  imu_target_deg: [10.0, 20.0, 30.0]
- {name: mug, mass: 0.35, com_offset: 0.06, shape: cylinder, size: [0.04, 0.10], imu_target_deg: [-15.0, 0.0, 40.0]}
imu:
  sway_amplitude_deg: 1.0
"""
mine = load_config(panda_handover.PandaHandoverConfig, data=MY_YAML)
ch9["yaml_objects"] = [[o.name, o.mass, o.imu_target_deg] for o in mine.objects]
ch9["yaml_sway_amplitude_deg"] = mine.imu.sway_amplitude_deg
ch9["yaml_defaults_kept"] = bool(mine.duration == 90.0 and mine.imu.sway_frequency == cfg.imu.sway_frequency
                                 and mine.reference == cfg.reference and mine.supervisor == cfg.supervisor)
print("loaded:", ch9["yaml_objects"], "| sway", mine.imu.sway_amplitude_deg, "deg | other fields at their defaults:",
      ch9["yaml_defaults_kept"])

# bad entries: one clear ConfigError each
BAD = {"negative mass": MY_YAML.replace("mass: 0.35", "mass: -0.35"),
       "orientation outside +-45 deg": MY_YAML.replace("[-15.0, 0.0, 40.0]", "[-15.0, 0.0, 60.0]"),
       "unknown shape": MY_YAML.replace("shape: cylinder", "shape: sphere"),
       "misspelt field": MY_YAML.replace("mass: 0.35", "mas: 0.35")}
ch9["yaml_errors"] = {}
for label, text in BAD.items():
    try:
        load_config(panda_handover.PandaHandoverConfig, data=text)
        ch9["yaml_errors"][label] = None
    except ConfigError as error:
        ch9["yaml_errors"][label] = str(error)
display(md_table(["bad entry", "ConfigError"], [[k, v] for k, v in ch9["yaml_errors"].items()]))

# the loaded list drives the operator: the IMU reads the first object's target plus the sway (spec §3.2)
op = SimulatedHumanImu(mine.objects, period=mine.controller.period, hand_position=mine.reference.p_star,
                       presentation=mine.presentation, profile=mine.imu)
octx = op.CreateDefaultContext()
ch9["yaml_operator"] = {}
for tq in (0.0, 0.8, 1.9, 2.1):
    octx.SetTime(tq)
    a = op.GetOutputPort("imu_angles").Eval(octx)
    want = np.deg2rad(mine.objects[0].imu_target_deg) + math.radians(mine.imu.sway_amplitude_deg) * \
        math.sin(2 * math.pi * mine.imu.sway_frequency * tq) * np.asarray(mine.imu.sway_weights)
    ch9["yaml_operator"][f"{tq:g}"] = {"imu_deg": np.rad2deg(a).tolist(),
                                       "max_err_vs_profile": float(np.max(np.abs(a - want))),
                                       "available": float(op.GetOutputPort("object_available").Eval(octx)[0])}
display(md_table(["t [s]", "IMU [a_x, a_y, a_z] [deg]", "vs target + sway", "object available"],
                 [[k, str(np.round(v["imu_deg"], 3).tolist()), v["max_err_vs_profile"], v["available"]]
                  for k, v in ch9["yaml_operator"].items()]))

if not TEST:                       # the YAML scenario itself: two handovers in 20 s
    from dnnism_drake.loops.handover import handover_metrics, simulate_handover

    mine_run_cfg = dataclasses.replace(mine, duration=T_YAML, replay=False)
    mine_run = simulate_handover(mine_run_cfg, progress=True, desc="YAML scenario")
    mm = handover_metrics(mine_run, mine_run_cfg)
    ch9["yaml_run"] = {k: mm[k] for k in ("failure", "handovers_completed", "grasp_times", "release_times",
                                           "fraction_sigma_below_eps_outside_events", "max_rho_hat", "max_abs_tau")}
    ch9["yaml_run"]["payload_mass_held"] = [
        sorted(set(mine_run.payload_mass[(mine_run.t > g + 0.002) & (mine_run.t < r - 0.002)].tolist()))
        for g, r in zip(mine_run.grasp_times, mine_run.release_times)]
    print("the YAML scenario:", ch9["yaml_run"])

# %% [markdown]
# `load_config` is the same typed YAML reader that the command line uses:
# `dnnism-drake run panda-handover --config my.yaml`. A misspelt key is caught by
# `pydrake.common.yaml` itself, and its message names the key but not the entry. The operator
# block built from the loaded list reads the first object's IMU target plus the 1° sway. It
# presents the object from t = 2 s. In full mode the YAML scenario runs for 20 s, and the payload
# logged while each object is held has that object's mass, in the YAML's order.

# %% [markdown]
# ## 4. A few frames of the scene
#
# These frames are rendered by Drake's `RenderEngineVtk` (headless: EGL with Mesa's software
# rasteriser) through an on-demand `RgbdSensor` (`add_rgbd_camera` with `rate_hz = 0`). The scene
# is built for rendering only. It has the Panda with its Franka Hand (drawn, not simulated: the
# simulated Panda has no hand model, the payload is the object), the operator of
# `dnnism_drake.hri.human` and the objects of `HandoverObjectsGeometry`. Each frame sets the
# logged q, and the object index, grasp flag and hand orientation (9.10) at that instant.
# `HandoverObjectsGeometry` gives its objects and the glove the perception role too, so the
# camera sees them.
#
# The operator is the one of the replay (`fit_human_arm`). He faces the robot with his right hand
# at p_h*, the shoulder 0.40 m in front of and 0.30 m above it (spec §3.2). So his floor is below
# the robot's base, and the robot stands on a table as in Fig. 9.3. The full animation of a run
# (robot, operator, objects, every 0.1 s) is the Meshcat file `replay.html` that
# `panda-handover` writes. In full mode it is in the results folder printed below.

# %%
from pydrake.systems.framework import DiagramBuilder

from dnnism_drake.hri import human_math
from dnnism_drake.hri.handover import HandoverObjectsGeometry
from dnnism_drake.hri.human import HumanConfig, add_human
from dnnism_drake.loops.handover import fit_human_arm
from dnnism_drake.plants.panda import add_panda
from dnnism_drake.vision.camera import RgbdCameraConfig, add_rgbd_camera, capture
from dnnism_drake.vision.scene import add_floor

base, arms = fit_human_arm(cfg.reference.p_star, cfg.human_height)     # the operator of replay.html
TABLE = -float(base[2])                                                 # the operator's floor below the robot's base
ch9["operator_hand_err_m"] = float(np.linalg.norm(human_math.hand_position(cfg.human_height, base, arms, "r") - P_STAR))
ch9["operator_floor_z"] = float(base[2])
print(f"operator: base [x, y, z, yaw] = {np.round(base, 3).tolist()}, arm angles {np.round(arms, 3).tolist()}; "
      f"right hand - p_h* = {ch9['operator_hand_err_m']:.1e} m")

b = DiagramBuilder()
scene = add_panda(b, dataclasses.replace(cfg.panda, hand=True))
sg = scene.scene_graph
add_human(b, sg, HumanConfig(name="operator", height_m=cfg.human_height, position=base[:3].tolist(),
                             yaw=float(base[3]), arm_angles=arms.tolist(), proximity=False))
geo = b.AddNamedSystem("objects", HandoverObjectsGeometry(
    sg, cfg.objects, kin, nq=7, hand_position=cfg.reference.p_star, place_position=kin(q_place)[0]))
b.Connect(geo.GetOutputPort("geometry_pose"), sg.get_source_pose_port(geo.source_id))
add_floor(sg, top_z=-TABLE)
add_floor(sg, size=(0.7, 0.9), thickness=TABLE, top_z=0.0, rgba=(0.55, 0.4, 0.3, 1.0), label=201, name="table")
wide = add_rgbd_camera(b, sg, RgbdCameraConfig(enabled=True, width=400, height=300, rate_hz=0.0, fov_y_deg=50.0,
                                               position=[-0.6, -1.5, 1.0], look_at=[0.45, 0.05, 0.3],
                                               render_label=False, depth_min_m=0.1), name="wide", point_cloud=False)
close_up = add_rgbd_camera(b, sg, RgbdCameraConfig(enabled=True, width=300, height=300, rate_hz=0.0, fov_y_deg=35.0,
                                                   position=(P_STAR + [0.05, -0.65, 0.05]).tolist(),
                                                   look_at=(P_STAR + [0.0, 0.0, 0.03]).tolist(), render_label=False,
                                                   depth_min_m=0.1),
                           name="close_up", point_cloud=False)
scene_diagram = b.Build()
sctx = scene_diagram.CreateDefaultContext()
t_slow = ts["t_slow"]


def show_at(tq):
    """Puts the scene in the logged state at time tq (q, object index, grasp flag, R_h^b (9.10))."""
    k = min(int(np.searchsorted(t, tq)), t.size - 1)
    ks = min(int(np.searchsorted(t_slow, tq)), t_slow.size - 1)
    scene.plant.SetPositions(scene.plant.GetMyMutableContextFromRoot(sctx), scene.model_instance, x[k, :7])
    gctx = geo.GetMyMutableContextFromRoot(sctx)
    geo.GetInputPort("x").FixValue(gctx, x[k])
    geo.GetInputPort("object_index").FixValue(gctx, [ts["object_index"][ks]])
    geo.GetInputPort("delta_g").FixValue(gctx, [ts["delta_g"][k]])
    geo.GetInputPort("R_hb").FixValue(gctx, hm.imu_rotation(R_cal, ts["imu"][ks]).reshape(-1))
    return float(t[k])


g0, r0, av0 = grasps[0], releases[0], ts["available_times"][0]
instants = {"start (ready pose)": 0.0, "reaching": 0.5 * (av0 + g0 - close_t), "grasp": g0,
            "carrying to q_place": 0.5 * (g0 + r0), "release": r0}
if TEST:
    instants["after the release"] = float(t[-1])
else:
    instants[f"grasp {n_done} ({cfg.objects[n_done - 1].name})"] = grasps[n_done - 1]
fig, axes = plt.subplots(2, 3, figsize=(12, 6.4), constrained_layout=True)
ch9["frames"] = {}
for ax, (label, tq) in zip(axes.ravel(), instants.items()):
    tk = show_at(tq)
    img = capture(wide, sctx)["color"]
    ch9["frames"][label] = {"t": tk, "mean_rgb": img.reshape(-1, 3).mean(axis=0).tolist(), "std": float(img.std())}
    ax.imshow(img)
    ax.set_title(f"{label}, t = {tk:.2f} s", fontsize=9)
    ax.axis("off")
fig.suptitle("The handover scene (Drake RenderEngineVtk)")
plt.show()
fig, axes = plt.subplots(1, n_done, figsize=(3.2 * n_done, 3.4), squeeze=False, constrained_layout=True)
for i, ax in enumerate(axes[0]):
    tk = show_at(grasps[i] - close_t)
    ax.imshow(capture(close_up, sctx)["color"])
    ax.set_title(f"{cfg.objects[i].name}: IMU target {cfg.objects[i].imu_target_deg}°\n"
                 f"grasp starts, t = {tk:.2f} s", fontsize=8)
    ax.axis("off")
fig.suptitle("At p_h*: the gripper takes the hand's orientation")
plt.show()
if (res.path("replay.html")).is_file():
    print("the Meshcat replay of the run:", res.path("replay.html"))

# %% [markdown]
# At t = 0 the Panda is in the ready pose, and the operator holds the tool at the handover point
# with the wrist turned by the tool's IMU target. The robot is already reaching, because REACH
# tracks the hand before an object is offered (the object is available from 2 s). At the grasp
# the gripper is at p_h* with the hand's orientation. The close-up shows this at the start of
# each grasp. The object rides in the gripper to q_place, where the release leaves it. The
# placed objects are drawn in a row next to the place pose. In full mode the last wide frame is
# the grasp of the fourth object, at a different orientation.

# %% [markdown]
# ## 5. Summary: the figures beside the targets of the issue
#
# The targets are those of issue 11, spec-ch9 §4.3 A1–A7. They are derived: the dissertation
# reports no numbers for Chapter 9, only Fig. 9.4 and photos. In test mode the scenario figures
# come from the short one-object run. The targets that need the whole 90 s scenario (all four
# objects, the final error from 5 s after the last release) are then marked "full length only".
# Measured on the full 90 s run on this machine: grasps at 3.23, 11.60, 21.55 and 31.51 s, all
# four objects handed over, the longest reach 2.7 s, final errors of 3.5 mm and 0.044 rad, a
# σ fraction of 0.9987, max ρ̂ = 6.7 and max ‖τ‖ = 20.2 N m.

# %%
where = f"short run (1 object, {cfg.duration:g} s)" if TEST else f"{cfg.duration:g} s scenario"
full_only = "full length only"


def verdict(v, ok):
    return "–" if v is None else ("yes" if ok else "NO")


fr, mr = m["fraction_sigma_below_eps_outside_events"], m["max_sigma_return_time_s"]
clik3 = ch9["clik"]["0.3"]
rows = [
    ["all 4 objects handed over in 90 s (A1)", "4 of 4", f"{m['handovers_completed']} of {m['objects']}",
     "–" if TEST else verdict(1, m["handovers_completed"] >= 4), f"{full_only} ({where})" if TEST else where],
    ["reach within 10 s of availability (A2)", "≤ 10 s", m["max_time_to_reach_after_available"],
     verdict(m["max_time_to_reach_after_available"], (m["max_time_to_reach_after_available"] or 99) <= 10.0), where],
    ["final ‖e_pos‖ (A2)", "≤ 5 mm", None if m["final_pos_err_m"] is None else 1e3 * m["final_pos_err_m"],
     verdict(m["final_pos_err_m"], (m["final_pos_err_m"] or 1) <= 0.005), full_only if TEST else where],
    ["final ‖e_or‖ (A2)", "≤ 0.06 rad", m["final_or_err_rad"],
     verdict(m["final_or_err_rad"], (m["final_or_err_rad"] or 1) <= 0.06), full_only if TEST else where],
    ["‖σ(t0)‖ (A3)", "= 0", m["sigma_t0"], verdict(m["sigma_t0"], m["sigma_t0"] == 0.0), where],
    ["fraction ‖σ‖ ≤ 0.3 outside 3 s after events (A3)", "≥ 95 %", fr,
     verdict(fr, fr is not None and fr >= 0.95), where],
    ["spikes back below ε_σ (A4)", "within 3 s", mr, verdict(mr, mr <= 3.0), where],
    ["ρ̂(t0) / min ρ̂ / max ρ̂ (A5)", "0 / ≥ 0 / ≤ 20",
     f"{m['rho_hat_t0']} / {m['min_rho_hat']} / {m['max_rho_hat']:.2f}", verdict(1, m["targets"]["A5_rho_hat"]), where],
    ["max ‖τ‖ (A5)", "≤ 40 N m", m["max_abs_tau"], verdict(m["max_abs_tau"], m["max_abs_tau"] <= 40.0), where],
    ["weights in their balls (A6)", "≤ 1", m["max_weight_norm_ratio"],
     verdict(1, m["targets"]["A6_weights_in_balls"]), where],
    ["joint-limit violations (A7)", "0", m["joint_limit_violations"],
     verdict(1, m["joint_limit_violations"] == 0), where],
    ["mean u + τ_g,payload at the release, relative (ours)", "small (ISM rejects τ_h)",
     ch9["still_rel_err_u_vs_payload_weight"], verdict(1, ch9["still_rel_err_u_vs_payload_weight"] < 0.1), where],
    ["CLIK rate vs max|1 − κ_int λ_i| (ours)", "equal",
     f"{clik3['measured_rate'] or float('nan'):.6f} vs {clik3['predicted_rate']:.6f}",
     verdict(clik3["measured_rate"], abs((clik3["measured_rate"] or 0.0) - clik3["predicted_rate"]) < 1e-5),
     "section 1"],
]
ch9["summary"] = {r[0]: {"target": r[1], "value": r[2], "met": r[3], "measured_on": r[4]} for r in rows}
display(md_table(["figure", "target", "ours", "met", "measured on"], rows))

# %%
for k, v in ch9.items():
    if k not in ("summary", "frames"):
        print(f"{k:40s} {v}")
