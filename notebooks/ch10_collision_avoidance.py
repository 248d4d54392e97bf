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
# # Chapter 10 (part 1) — collision avoidance around a moving human with an RGB-D camera and ISM, in Drake
#
# In Chapter 10 one fixed RGB-D camera (a Kinect v1) watches a 7-joint Franka Emika Panda and a
# person who moves freely near it. The robot has to reach and hold q_d (the ready pose) and keep
# away from the person. At every camera frame the depth image becomes a point cloud K^c. The
# points that the robot's digital twin R^b(q) explains are removed, and so is the manipulation
# volume M^b (empty in §10.4). What is left is the obstacle set, O^c = K^c \ (R^c ∪ M^c) (10.8).
# **No network detects the person** (spec-ch10 §0): the CNNs of the chapter only initialise the
# hand-eye calibration, which is part 2. The closest robot–obstacle pair gives Λ (10.9). A
# potential field (10.10)–(10.11) pushes the robot point p_r away from the obstacle point. Its
# velocity goes through the point Jacobian (10.12)–(10.13) into a joint reference q_av (10.14),
# used while Λ < λ0. Otherwise the reference is q* = q_d. A model-based integral sliding-mode
# controller tracks q* at 1 kHz.
#
# | section | dissertation | here |
# |---|---|---|
# | 1 | §10.3, (10.10)–(10.14); §10.4 (the Kinect's sampling distance) | the equations without a simulator: the \|v\| table of (10.10)–(10.11) for η = 0.025, λ0 = 0.3 (spec §2.5), v = −∇V_o, the point Jacobian against finite differences, one step of (10.14) through the pseudoinverse, the step cap, and the Kinect depth model's step and σ at a few depths |
# | 2 | §10.3, Fig. 10.6, (10.1), (10.8)–(10.9) | one frame of the loop's scene, with the person near the robot: the RGB, depth and label images, the cloud K^c, the twin R^b, O^c in red, the point counts after each stage, O^c against the human pixels, Λ against the true distance, the reference of that frame, and an empty O^c without the person |
# | 3 | §10.4, Figs. 10.9–10.10 | the packaged experiment `panda-collision-avoidance` (`run`): Fig. 10.10 (EE-to-target distance, perceived and true robot–human distance, flag) and Fig. 10.9 (snapshots with O^c in red), the metrics, and the physics in the logs |
# | 4 | §10.4 ("unplanned movements"; no trajectory is reported) | the person's script as YAML: dump, edit (a faster approach and one more waypoint), load, the hand path, and bad entries with their `ConfigError` |
# | 5 | §10.4 ("never ... smaller than 0.12 m") | the figures beside the targets of the issue |
#
# Everything the dissertation leaves open is a named field of the configs, with its reason
# (spec-ch10 §2–§3). That covers the camera pose and resolution, the Kinect noise, the
# self-filter radius r_f = 3 cm, the floor crop and DBSCAN, γ = 0.5 s, the step cap Δq_max = 1
# rad, the ISM gains, and the person's script (scenarios (a)–(d) of spec §3.2, on a floor 0.75 m
# below the robot's base: the Panda stands on a bench).
#
# With `DNNISM_TEST_MODE=1` (the test suite) section 3 runs a short piece of scenario (a). The
# hand comes at 0.3 m/s head-on to 4 cm of where the end effector should be, dwells 1 s and
# retreats at 0.4 m/s: 8 s at 160 × 120. Otherwise it runs the 40 s E2 of spec §3.2 (scenarios
# (a)–(d), 320 × 240, plus the run with a perturbed camera pose), which takes several minutes, and
# section 4 also simulates the edited script for 12 s.
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `ch10_collision_avoidance.ipynb`: edit either, then
# `jupytext --sync notebooks/ch10_collision_avoidance.py`.

# %%
import dataclasses
import math
import os
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

TEST = os.environ.get("DNNISM_TEST_MODE") == "1"
T_SHORT = 8.0                         # test mode: scenario (a) at 0.3 m/s, dwell 1 s, retreat 0.4 m/s
T_YAML = 12.0                         # full mode: the edited script of section 4 in the loop
OUT = Path(tempfile.mkdtemp(prefix="ch10_"))
ch10 = {}                             # the figures this notebook computes (summary at the end)
ch10["test_mode"] = TEST
print("test mode" if TEST else "full length", "- results in", OUT)


from dnnism_drake.analysis.tables import md_table  # noqa: E402  (Markdown tables for display)


# %% [markdown]
# ## 1. The equations at work, without a simulator
#
# **Potential field** (10.10): V_o = ½ η (1/Λ − 1/λ0)² for Λ ≤ λ0, else 0, with
# Λ = ‖p_r − p_o‖. **Repulsive velocity** (10.11): v = −∇_{p_r} V_o
# = η (1/Λ − 1/λ0) (1/Λ²) (p_r − p_o)/Λ. It points from the obstacle to the robot point. η is in
# m³/s, so v is in m/s. The §10.4 values are η = 0.025 and λ0 = 0.3 m. The spec's table (§2.5)
# gives |v| at seven distances. Below, `repulsive_velocity` is compared with it, and with the
# gradient of `repulsive_potential` by central differences.
#
# **Point Jacobian** (10.12)–(10.13): J_k(q, p_r) = [J^(1) … J^(k) 0 … 0] with
# J^(i) = [z_i × (p_r − p_i); z_i] for the k joints that move the link. Rows are
# [linear; angular] as in (4.6)–(4.8). `point_jacobian` is checked against central differences
# of `point_position` (linear rows) and of the link's rotation, ω = vee(Ṙ Rᵀ) (angular rows),
# on every link of the model at a random configuration.
#
# **Reference** (10.14): q_av = q + γ J_k^† [v; 0_3], with the SVD pseudoinverse ([UNSURE] the
# OCR's "I}", spec §2.6). J_k of a link moved by all 7 joints has rank 6, so J J^† = I_6, and the
# joint step reproduces [v; 0] exactly: J (q_av − q)/γ = [v; 0]. A link moved by k < 6 joints
# cannot follow an arbitrary 6-D twist. Then the step is the least-squares one, and only part
# of v is realised. The cap ‖q_av − q‖_∞ ≤ Δq_max scales the whole step, so its direction is
# kept.

# %%
from dnnism_drake.control import avoidance_math as am
from dnnism_drake.hri.handover_math import vee
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN, Q_READY, V_MAX

PF = am.PotentialFieldConfig()                          # η = 0.025, λ0 = 0.3, γ = 0.5, Δq_max = 1 (§10.4, spec)
ETA, LAM0, GAMMA = PF.eta, PF.lambda0, PF.gamma
LAMBDAS = [0.29, 0.25, 0.20, 0.15, 0.12, 0.10, 0.05]
SPEC_V = [0.034, 0.267, 1.04, 3.70, 8.68, 16.7, 167.0]  # spec-ch10 §2.5
rng = np.random.default_rng(0)
p_o = np.array([0.6, -0.1, 0.5])
ch10["v_table"], v_dir_err, grad_err = [], 0.0, 0.0
for lam in LAMBDAS:
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    p_r = p_o + lam * u
    v = am.repulsive_velocity(p_r, p_o, ETA, LAM0)
    closed = ETA * (1.0 / lam - 1.0 / LAM0) / lam**2
    v_dir_err = max(v_dir_err, float(np.linalg.norm(v / np.linalg.norm(v) - u)))
    h = 1e-7 * lam                                      # -grad V_o by central differences in p_r
    g = np.array([(am.repulsive_potential(np.linalg.norm(p_r + h * e - p_o), ETA, LAM0)
                   - am.repulsive_potential(np.linalg.norm(p_r - h * e - p_o), ETA, LAM0)) / (2 * h) for e in np.eye(3)])
    grad_err = max(grad_err, float(np.linalg.norm(v + g) / np.linalg.norm(v)))
    ch10["v_table"].append({"Lambda": lam, "norm_v": float(np.linalg.norm(v)), "closed_form": closed})
ch10["v_table_spec"] = SPEC_V
ch10["v_table_max_rel_err_vs_spec"] = max(abs(r["norm_v"] - s) / s for r, s in zip(ch10["v_table"], SPEC_V))
ch10["v_table_max_rel_err_vs_closed_form"] = max(abs(r["norm_v"] - r["closed_form"]) / r["closed_form"]
                                                 for r in ch10["v_table"])
ch10["v_direction_err"] = v_dir_err
ch10["v_minus_grad_rel_err"] = grad_err
ch10["v_outside_lambda0"] = [float(np.linalg.norm(am.repulsive_velocity(p_o + [d, 0, 0], p_o, ETA, LAM0)))
                             for d in (0.3, 0.3 + 1e-9, 0.5)]
display(md_table(["Λ [m]"] + [f"{v:g}" for v in LAMBDAS], [
    ["|v| [m/s], `repulsive_velocity`"] + [r["norm_v"] for r in ch10["v_table"]],
    ["η (1/Λ − 1/λ0)/Λ² [m/s]"] + [r["closed_form"] for r in ch10["v_table"]],
    ["spec-ch10 §2.5 [m/s]"] + SPEC_V], digits=3))
print(f"max relative difference from the spec's table: {ch10['v_table_max_rel_err_vs_spec']:.1e} (it has 3 digits); "
      f"direction vs (p_r - p_o)/Λ: {v_dir_err:.1e}; ‖v + ∇V_o‖/‖v‖ by central differences: {grad_err:.1e}; "
      f"|v| at Λ = λ0, λ0 + 1e-9, 0.5 m: {ch10['v_outside_lambda0']}")

# %% [markdown]
# The table is the spec's to its three digits. |v| grows like Λ⁻³ near the obstacle: 0.27 m/s
# at 25 cm, 8.7 m/s at 12 cm (the safety distance of §10.4) and 167 m/s at 5 cm. It is zero at
# λ0 and beyond, continuously. Without the cap of (10.14), a close obstacle would ask for an
# enormous joint step. Next come the Jacobian and one step of (10.14).

# %%
q = np.clip(Q_READY + rng.uniform(-0.4, 0.4, 7), Q_MIN + 0.1, Q_MAX - 0.1)
ch10["jacobian"] = {}
for li, name in enumerate(am.LINK_NAMES):
    p_loc = rng.uniform(-0.08, 0.08, 3)
    J = am.point_jacobian(q, li, p_loc)
    R0 = am.link_transform(q, li)[:3, :3]
    J_fd = np.zeros((6, 7))
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = 1e-6
        J_fd[:3, i] = (am.point_position(q + dq, li, p_loc) - am.point_position(q - dq, li, p_loc)) / 2e-6
        dR = (am.link_transform(q + dq, li)[:3, :3] - am.link_transform(q - dq, li)[:3, :3]) / 2e-6
        J_fd[3:, i] = vee(dR @ R0.T)
    k = am.joints_moving_link(li)
    ch10["jacobian"][name] = {"k": k, "max_err_vs_fd": float(np.max(np.abs(J - J_fd))),
                              "zero_columns_after_k": bool(np.all(J[:, k:] == 0.0)), "rank": int(np.linalg.matrix_rank(J))}
display(md_table(["link", "k (joints moving it)", "rank J_k", "max |J_k − J_fd|", "columns k+1..7 zero"],
                 [[n, v["k"], v["rank"], v["max_err_vs_fd"], v["zero_columns_after_k"]]
                  for n, v in ch10["jacobian"].items()], digits=3))

# one step of (10.14) on link 7 (k = 7, rank 6) and on link 4 (k = 4), an obstacle 0.25 m away
ch10["step"] = {}
for li in (7, 4):
    p_loc = np.array([0.0, 0.05, 0.02])
    p_r = am.point_position(q, li, p_loc)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    v = am.repulsive_velocity(p_r, p_r - 0.25 * u, ETA, LAM0)
    J = am.point_jacobian(q, li, p_loc)
    q_av = am.avoidance_reference(q, v, J, GAMMA, dq_max=PF.dq_max)
    twist = J @ (q_av - q) / GAMMA                                      # what the step induces: [ṗ_r; ω]
    q_pos = am.avoidance_reference(q, v, J, GAMMA, dq_max=math.inf, position_rows_only=True)   # uncapped
    ch10["step"][am.LINK_NAMES[li]] = {
        "norm_v": float(np.linalg.norm(v)), "max_abs_dq": float(np.max(np.abs(q_av - q))),
        "twist_err": float(np.linalg.norm(twist - np.r_[v, 0, 0, 0])),
        "realised_fraction_of_v": float(twist[:3] @ v / (v @ v)),
        "position_rows_only_max_abs_dq": float(np.max(np.abs(q_pos - q))),
        "position_rows_only_err": float(np.linalg.norm(J[:3] @ (q_pos - q) / GAMMA - v)),
        "min_singular_value_J_p": float(np.linalg.svd(J[:3], compute_uv=False)[-1])}
# the cap: an obstacle 5 cm away asks for |v| = 167 m/s; the step is scaled to ||dq||_inf = 1 rad
v5 = am.repulsive_velocity(p_r, p_r - 0.05 * u, ETA, LAM0)
J4 = am.point_jacobian(q, 4, p_loc)
raw = GAMMA * np.linalg.pinv(J4, rcond=PF.rcond) @ np.r_[v5, 0, 0, 0]
capped = am.avoidance_reference(q, v5, J4, GAMMA, dq_max=PF.dq_max) - q
ch10["cap_uncapped_max_abs_dq"] = float(np.max(np.abs(raw)))
ch10["cap_capped_max_abs_dq"] = float(np.max(np.abs(capped)))
ch10["cap_direction_err"] = float(np.linalg.norm(capped / np.linalg.norm(capped) - raw / np.linalg.norm(raw)))
display(md_table(["link", "|v| [m/s]", "max |q_av − q| [rad]", "‖J (q_av − q)/γ − [v; 0]‖",
                  "share of v realised by ṗ_r", "position rows only, uncapped: max |Δq| [rad]",
                  "… ‖J_p Δq/γ − v‖", "σ_min(J_p)"],
                 [[n, s["norm_v"], s["max_abs_dq"], s["twist_err"], s["realised_fraction_of_v"],
                   s["position_rows_only_max_abs_dq"], s["position_rows_only_err"], s["min_singular_value_J_p"]]
                  for n, s in ch10["step"].items()], digits=3))
print(f"cap (Λ = 5 cm, link 4): uncapped max |Δq| = {ch10['cap_uncapped_max_abs_dq']:.2f} rad -> "
      f"{ch10['cap_capped_max_abs_dq']:.3f} rad, direction change {ch10['cap_direction_err']:.1e}")

# %% [markdown]
# The Jacobian of every link matches the finite differences to better than 1e-9, and its columns
# after joint k are exactly zero (link 0 has none, the flange, hand and TCP have seven). On link 7
# the pseudoinverse step reproduces [v; 0] to round-off. On link 4 (rank 4) the literal [v; 0_3] of
# (10.14) also asks the link not to rotate, which four joints cannot do together with an arbitrary
# v. The least-squares step then realises only part of v (the column "share"). With the position
# rows alone (`position_rows_only=True`, off by default for fidelity) the four joints can give
# ṗ_r = v exactly, but here J_p is close to singular (σ_min ≈ 0.03 m), so that step needs several
# radians, and the cap Δq_max = 1 rad would scale it down. The cap keeps the direction: it scales a
# 5 cm obstacle's demand of 150 rad down to 1 rad.
#
# **The Kinect v1 depth model** (§10.4: a sampling distance of about 1.5 mm at 0.5 m and 5 cm at
# 5 m). Depths are rounded to a ladder whose local step is s(z) = 1.5 mm (z/0.5 m)^1.523 (the
# exponent fits both figures, spec §2.1). Before that they get axial Gaussian noise with
# σ(z) = 1.2 mm + 1.9 mm/m² (z − 0.4 m)² (Nguyen et al. 2012 [EXTERNAL], not in the
# dissertation). Both are checked on a flat, constant-depth image through `kinect_noise`: the
# spacing of the output levels is s(z), and the error's standard deviation is
# √(σ² + s²/12) (the noise plus the rounding).

# %%
from dnnism_drake.vision import perception_math as pm

KN = pm.KinectNoiseConfig()
DEPTHS, SPEC_STEP_MM = [0.5, 1.0, 2.0, 3.0, 5.0], [1.5, 4.3, 12.4, 23.0, 50.0]      # spec-ch10 §2.1
ch10["kinect"] = []
for z, spec_mm in zip(DEPTHS, SPEC_STEP_MM):
    img = np.full((120, 160), z, dtype=np.float32)
    out = pm.kinect_noise(img, KN, frame_index=3).astype(float)
    levels = np.unique(out)
    near = levels[np.abs(levels - z) < 2.5 * float(pm.axial_sigma(z, KN))]
    s, sig = float(pm.quantization_step(z, KN)), float(pm.axial_sigma(z, KN))
    ch10["kinect"].append({"z": z, "step_mm": 1e3 * s, "spec_step_mm": spec_mm,
                           "level_spacing_mm": 1e3 * float(np.median(np.diff(near))), "sigma_mm": 1e3 * sig,
                           "std_mm": 1e3 * float(np.std(out - z)), "predicted_std_mm": 1e3 * math.hypot(sig, s / math.sqrt(12)),
                           "dropped": int(np.sum(out == 0.0))})
same = np.array_equal(pm.kinect_noise(img, KN, 3), pm.kinect_noise(img, KN, 3))
other = not np.array_equal(pm.kinect_noise(img, KN, 3), pm.kinect_noise(img, KN, 4))
ch10["kinect_frame_reproducible"] = bool(same and other)
display(md_table(["z [m]", "s(z) [mm]", "spec §2.1 [mm]", "output level spacing [mm]", "σ(z) [mm]",
                  "std of z' − z [mm]", "√(σ² + s²/12) [mm]"],
                 [[k["z"], k["step_mm"], k["spec_step_mm"], k["level_spacing_mm"], k["sigma_mm"], k["std_mm"],
                   k["predicted_std_mm"]] for k in ch10["kinect"]], digits=3))
print("frame k reproduces itself and differs from frame k + 1:", ch10["kinect_frame_reproducible"])

# %% [markdown]
# The step is 1.5 mm at 0.5 m and 50 mm at 5 m, the two figures of §10.4. Between them it
# follows the power law. The noisy depths fall on levels exactly s(z) apart. At 5 m the step is
# larger than σ, so a flat wall would read as a few terraces. The camera of section 2 sees the
# person and the robot at 1.5–2.6 m, where s ≈ 0.8–1.9 cm and σ ≈ 0.4–1 cm. That is why the
# self-filter radius r_f is 3 cm and DBSCAN cleans the isolated survivors. Each frame's noise depends only on
# (seed, k), so a frame can be reproduced on its own.

# %% [markdown]
# ## 2. One frame: K^c, the twin R^b and O^c
#
# `build_collision_avoidance_loop` builds the scene of the experiment. It contains the Panda at
# the origin on a 0.75 m bench, the floor, the scripted person (`HumanBody`, render label 100),
# and the camera: 320 × 240, 2.1 m from the workspace at 1.1 m, on demand, with the Kinect model
# on. The person follows scenario (a). Here the context is put at t = 3.0 s of the script, when
# the right hand is 0.30 m in front of the TCP, and the robot at q_d (not simulated). Then the
# perception block's own numerics run on the rendered depth, exactly as its periodic update does
# (`ObstaclePointCloud.process_frame`):
#
# 1. the Kinect model, then K^c by back-projection (valid depths 0.5–4.5 m);
# 2. K^b = X_BC K^c, with the crop: z_b > 5 cm (the floor and the bench), ‖p_xy‖ < 1.5 m;
# 3. 1 cm voxels;
# 4. (10.8): drop every point within r_f = 3 cm of the twin R^b(q), posed by the DH kinematics
#    at the frame's q;
# 5. DBSCAN (eps 3 cm, 8 points) drops isolated survivors of the noise.
#
# `NearestRobotObstacle.compute` then finds the closest pair (10.9) over the links other than
# link 0. The label image is the ground truth of which pixel is whose, and it is never used by
# the perception.

# %%
from dnnism_drake.diagrams import panda_collision_avoidance as D
from dnnism_drake.hri import human_math
from dnnism_drake.hri.script import scenario_a
from dnnism_drake.loops.collision_avoidance import (CollisionAvoidanceConfig, build_collision_avoidance_loop,
                                                    snapshot_image)
from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.vision import camera_math
from dnnism_drake.vision.camera import capture, render_intrinsics

T_FRAME = 3.0
frame_cfg = CollisionAvoidanceConfig(duration=10.0, script=scenario_a())      # 320 x 240, the true camera pose
loop = build_collision_avoidance_loop(frame_cfg, replay=False)
ctx = loop.diagram.CreateDefaultContext()
ctx.SetTime(T_FRAME)
plant = loop.panda.plant
q_d = np.asarray(frame_cfg.avoidance.q_d)
plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), loop.panda.model_instance, q_d)
x = np.r_[q_d, np.zeros(7)]
images = capture(loop.camera, ctx)
depth, color, label = images["depth"], images["color"], images["label"]
cloud, nearest = loop.perception.cloud, loop.perception.nearest
X_BC = loop.X_BC_used
k = cloud.frame_index(T_FRAME)
frame = cloud.process_frame(depth, x, k, X_BC, time=T_FRAME)
pair = nearest.compute(frame.obstacles, x)
O = frame.obstacles
ch10["frame_counts"] = dict(frame.counts)
ch10["frame_twin_points"] = int(frame.robot.points.shape[0])
ch10["frame_hand_to_tcp_m"] = float(np.linalg.norm(frame_cfg.script.hand_positions([T_FRAME])[0] - K.fk_ee(q_d)[:3, 3]))

# --- which pixels the O^c points come from: project O^b back through the pose the perception used
HUMAN_LABEL = 100
ROBOT_LABELS = set(range(1, 12))                        # the plant's body indices
fxyc = render_intrinsics(frame_cfg.camera)
uv = camera_math.project_points(camera_math.transform_points(pm.invert_transform(X_BC), O), *fxyc)
u_px, v_px = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
H, W = label.shape
inside = (u_px >= 0) & (u_px < W) & (v_px >= 0) & (v_px < H)
lab_O = label[np.clip(v_px, 0, H - 1), np.clip(u_px, 0, W - 1)]
ch10["frame_oc_points"] = int(O.shape[0])
ch10["frame_oc_inside_image"] = bool(inside.all())
ch10["frame_oc_human_fraction"] = float(np.mean(lab_O == HUMAN_LABEL)) if O.size else None
ch10["frame_oc_robot_points"] = int(np.sum(np.isin(lab_O, list(ROBOT_LABELS))))

# --- the person's pixels in the cloud, and how many of them survive into O^c (the recall)
from scipy.spatial import cKDTree

z_noisy = pm.kinect_noise(depth, frame_cfg.perception.noise, k)
P_org = camera_math.depth_to_points(z_noisy, *fxyc, z_min=frame_cfg.camera.depth_min_m,
                                    z_max=frame_cfg.camera.depth_max_m, organized=True)
ok = ~np.isnan(P_org[:, 0])
K_b = camera_math.transform_points(X_BC, P_org[ok])                 # K^b, every valid pixel
lab_K = label.reshape(-1)[ok]
hum_b = K_b[lab_K == HUMAN_LABEL]
hum_b = hum_b[pm.crop_mask(hum_b, frame_cfg.perception)]
d_to_O, _ = cKDTree(O).query(hum_b) if O.size else (np.full(len(hum_b), np.inf), None)
ch10["frame_human_pixels_in_crop"] = int(hum_b.shape[0])
ch10["frame_human_recall_1p5cm"] = float(np.mean(d_to_O < 0.015)) if hum_b.size else None

# --- O^c lies on the person's surface; Λ against the true distance twin <-> human primitives
prims = loop.human.primitives_output.Eval(loop.human.primitives_output.get_system().GetMyContextFromRoot(ctx))
d_surf = human_math.distance_to_body(O, prims)
ch10["frame_oc_surface_dist_p99_m"] = float(np.percentile(np.abs(d_surf), 99))
keep = ~np.isin(frame.robot.labels, frame_cfg.perception.excluded_links)
d_gt_all = human_math.distance_to_body(frame.robot.points[keep], prims)
ch10["frame_d_gt_m"] = float(np.min(d_gt_all))
ch10["frame_Lambda_m"] = float(pair.distance)
ch10["frame_link"] = am.LINK_NAMES[pair.link]
ch10["frame_gt_link"] = am.LINK_NAMES[int(frame.robot.labels[keep][int(np.argmin(d_gt_all))])]
# p_r^L (in its link's frame) through the DH kinematics gives p_r back: the Jacobian uses that frame
ch10["frame_p_r_local_roundtrip_m"] = float(np.linalg.norm(
    am.point_position(q_d, pair.link, pair.p_robot_local) - pair.p_robot))

# --- the reference of this frame (10.10)-(10.14), as the PotentialFieldReference block computes it
q_star, flag = am.avoidance_step(PF, q_d, Lambda=pair.distance, p_r=pair.p_robot, p_o=pair.p_obstacle,
                                 link_index=pair.link, p_r_local=pair.p_robot_local, valid=pair.valid)
v_frame = am.repulsive_velocity(pair.p_robot, pair.p_obstacle, ETA, LAM0, Lambda=pair.distance)
J_frame = am.point_jacobian(q_d, pair.link, pair.p_robot_local)
ch10["frame_flag"] = bool(flag)
ch10["frame_norm_v"] = float(np.linalg.norm(v_frame))
ch10["frame_dq_max_abs"] = float(np.max(np.abs(q_star - q_d)))
ch10["frame_v_points_away"] = float(v_frame @ (pair.p_robot - pair.p_obstacle) / (np.linalg.norm(v_frame) * pair.distance))
ch10["frame_induced_twist_err"] = float(np.linalg.norm(J_frame @ (q_star - q_d) / GAMMA - np.r_[v_frame, 0, 0, 0]))

# --- perception time per frame at 320 x 240 (the same code the periodic update runs)
ms = []
for rep in range(5):
    r0 = time.perf_counter()
    f_rep = cloud.process_frame(depth, x, k + 1 + rep, X_BC)
    nearest.compute(f_rep.obstacles, x)
    ms.append(1e3 * (time.perf_counter() - r0))
ch10["frame_perception_ms_median"] = float(np.median(ms))

c = frame.counts
display(md_table(["stage", "points"], [
    ["valid depth pixels, K^c", c["input"]], ["after the crop (floor, bench, radius)", c["cropped"]],
    ["1 cm voxels", c["voxels"]], ["after (10.8): farther than r_f from the twin", c["filtered"]],
    ["after DBSCAN: O^c", c["output"]], ["twin R^b (surface samples at 1 cm)", ch10["frame_twin_points"]]]))
display(md_table(["figure", "value"], [
    ["hand centre to TCP at t = 3 s [m]", ch10["frame_hand_to_tcp_m"]],
    ["O^c points on human pixels of the label image", ch10["frame_oc_human_fraction"]],
    ["O^c points on robot pixels", ch10["frame_oc_robot_points"]],
    ["person's cropped pixels with an O^c point within 1.5 cm", ch10["frame_human_recall_1p5cm"]],
    ["99th percentile of |distance of O^c to the body surface| [m]", ch10["frame_oc_surface_dist_p99_m"]],
    ["perceived Λ [m] / link of p_r", f"{ch10['frame_Lambda_m']:.4f} / {ch10['frame_link']}"],
    ["true distance twin ↔ body primitives [m] / link", f"{ch10['frame_d_gt_m']:.4f} / {ch10['frame_gt_link']}"],
    ["‖FK(p_r^L) − p_r‖ [m]", ch10["frame_p_r_local_roundtrip_m"]],
    ["flag δ = [Λ < λ0]", ch10["frame_flag"]], ["|v| (10.11) [m/s]", ch10["frame_norm_v"]],
    ["cos ∠(v, p_r − p_o)", ch10["frame_v_points_away"]],
    ["max |q* − q_d| of this frame [rad]", ch10["frame_dq_max_abs"]],
    ["‖J (q* − q)/γ − [v; 0]‖", ch10["frame_induced_twist_err"]],
    ["perception per frame, 320 × 240 (median of 5) [ms]", ch10["frame_perception_ms_median"]]]))

# %%
fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
axes[0].imshow(color)
axes[0].set_title(f"RGB, t = {T_FRAME:g} s")
dz = np.where(np.isfinite(z_noisy) & (z_noisy > 0), z_noisy, np.nan)
cmap = plt.get_cmap("viridis").copy()
cmap.set_bad("k")
im = axes[1].imshow(dz, cmap=cmap)
fig.colorbar(im, ax=axes[1], label="depth (Kinect model) [m]")
axes[1].set_title("depth; black = no data (too far, edges)")
axes[2].imshow(snapshot_image({"color": color, "O_b": O, "X_BC": X_BC}, frame_cfg.camera))
axes[2].set_title(f"O^c in red ({O.shape[0]} points)")
for ax in axes:
    ax.axis("off")
plt.show()

sub = np.random.default_rng(1)
Kd = K_b[pm.crop_mask(K_b, dataclasses.replace(frame_cfg.perception, crop_z_min_m=-1.0, crop_radius_m=2.5))]
Kd = Kd[sub.choice(len(Kd), min(len(Kd), 6000), replace=False)]
Rd = frame.robot.points[sub.choice(len(frame.robot.points), 3000, replace=False)]
fig, axes = plt.subplots(1, 2, figsize=(13, 5), constrained_layout=True)
for ax, (i, j, lab) in zip(axes, ((0, 1, "top view: x_b, y_b"), (0, 2, "side view: x_b, z_b"))):
    ax.scatter(Kd[:, i], Kd[:, j], s=1, c="0.7", label="K^b (every valid pixel, downsampled)")
    ax.scatter(Rd[:, i], Rd[:, j], s=1, c="C0", label="twin R^b(q)")
    ax.scatter(O[:, i], O[:, j], s=2, c="r", label="O^b")
    ax.plot([pair.p_robot[i], pair.p_obstacle[i]], [pair.p_robot[j], pair.p_obstacle[j]], "k-", lw=2,
            label=f"closest pair, Λ = {pair.distance:.3f} m")
    ax.set_aspect("equal")
    ax.set_title(lab)
    ax.set_xlabel(f"{'xyz'[i]}_b [m]")
    ax.set_ylabel(f"{'xyz'[j]}_b [m]")
axes[0].legend(fontsize=8, markerscale=6, loc="upper left")
plt.show()

# %% [markdown]
# Of the robot's, the floor's, the bench's and the person's points only the person's are left
# in O^c. They are on human pixels of the label image, and they lie on the body's surface
# within the depth noise. The person's points that do not survive are mostly those within r_f
# of the twin, plus dropped edge pixels and the few that DBSCAN removes. The perceived Λ is
# close to the true distance between the twin's samples and the body primitives. It can be a
# little larger (one camera sees only the near side of the hand, spec P5) or a little smaller
# (the noise). The closest robot point is on the flange, `panda_link8` (the simulated Panda has no
# hand, as in the dissertation's experiments). Its point in the link's frame gives p_r back
# through the DH kinematics, so the Jacobian of (10.12) is taken at the right point. With Λ < λ0
# the frame sets the flag, and the reference moves the flange away from the hand: the induced
# twist is [v; 0], and v points from the hand to the robot point.
#
# **Without the person** the obstacle set must be empty (spec P3): any residue of the robot
# or the floor would repel the robot from itself. The same scene without the `HumanBody` is built
# by hand from the public blocks, and the robot is put at q_d and at one other pose, with three
# noise draws each.

# %%
from pydrake.systems.framework import DiagramBuilder

from dnnism_drake.plants.panda import add_panda
from dnnism_drake.vision.camera import add_rgbd_camera
from dnnism_drake.vision.perception import ObstaclePointCloud
from dnnism_drake.vision.scene import add_floor

b = DiagramBuilder()
empty_panda = add_panda(b, frame_cfg.panda)
add_floor(empty_panda.scene_graph, top_z=frame_cfg.floor_z)
add_floor(empty_panda.scene_graph, size=(0.5, 0.5), thickness=-frame_cfg.floor_z, top_z=0.0,
          rgba=(0.45, 0.45, 0.5, 1.0), label=201, name="bench")
empty_cam = add_rgbd_camera(b, empty_panda.scene_graph, frame_cfg.camera, name="camera", point_cloud=False)
empty_diagram = b.Build()
ectx = empty_diagram.CreateDefaultContext()
empty_cloud = ObstaclePointCloud(frame_cfg.camera, frame_cfg.perception, panda=frame_cfg.panda, X_BC=X_BC)
ch10["empty_scene"] = []
for qe in (q_d, np.array([0.6, 0.3, -0.4, -1.6, 0.5, 1.9, 0.2])):
    empty_panda.plant.SetPositions(empty_panda.plant.GetMyMutableContextFromRoot(ectx), empty_panda.model_instance, qe)
    im_e = capture(empty_cam, ectx)
    for ke in range(3):
        fe = empty_cloud.process_frame(im_e["depth"], np.r_[qe, np.zeros(7)], ke)
        ch10["empty_scene"].append({"q": np.round(qe, 3).tolist(), "frame": ke, "oc_points": int(fe.obstacles.shape[0]),
                                    "robot_pixels": int(np.isin(im_e["label"], list(ROBOT_LABELS)).sum()),
                                    "cropped": fe.counts["cropped"], "filtered": fe.counts["filtered"]})
# and the floor without the crop: the static scene would be an obstacle (spec P2)
loose = ObstaclePointCloud(frame_cfg.camera, dataclasses.replace(frame_cfg.perception, crop_z_min_m=-1.0,
                                                                 crop_radius_m=0.0),
                           panda=frame_cfg.panda, X_BC=X_BC).process_frame(im_e["depth"], np.r_[qe, np.zeros(7)], 0)
ch10["empty_no_crop_oc_points"] = int(loose.obstacles.shape[0])
display(md_table(["robot q", "noise frame", "robot pixels", "after the crop", "after (10.8)", "O^c points"],
                 [[str(e["q"]), e["frame"], e["robot_pixels"], e["cropped"], e["filtered"], e["oc_points"]]
                  for e in ch10["empty_scene"]]))
print(f"without the crop (floor and bench kept): {ch10['empty_no_crop_oc_points']} O^c points")

# %% [markdown]
# Thousands of robot points enter each frame. The twin (1 cm samples of the model's visual
# primitives) explains every robot pixel within r_f, also with the depth noise: (10.8) leaves at
# most a stray point, and DBSCAN removes it.
# Without the crop the floor and the bench would be the obstacle, touching link 0, and Λ would
# stay near r_f for ever (spec P2). That is why the static-scene removal is required, although
# the dissertation does not mention it.

# %% [markdown]
# ## 3. The closed loop: Figs. 10.10 and 10.9
#
# `panda-collision-avoidance` simulates the loop of Fig. 10.6 at 1 ms. The person follows the
# script, and the camera renders on demand at 30 Hz. The perception (section 2) runs at each
# frame t_k with the q of t_k. The reference block switches between q_d and q_av of (10.14) at
# t_k + 0.2 ms (δ = [Λ < λ0]). The model-based ISM (spec §2.7: K_p = 25, K_d = 10, ρ = 1.5,
# filtered unit vector) re-anchors σ at every jump of q*. The plant is the Panda with gravity
# off, as the dissertation's (compensated by the robot, App. C.3). The ground truth d_gt is the
# distance of the twin at the true state to the body primitives, at 60 Hz. Fig. 10.10 and the
# snapshots of Fig. 10.9 come from the library's `plot_avoidance` and `plot_snapshots`.

# %%
from dnnism_drake.experiments import Results
from dnnism_drake.hri.script import chapter10_script

if TEST:
    base = D.PandaCollisionAvoidanceConfig()
    cfg = dataclasses.replace(base, duration=T_SHORT, script=scenario_a(speed=0.3, dwell=1.0, retreat_speed=0.4),
                              camera=dataclasses.replace(base.camera, width=160, height=120), perturbed_run=False,
                              replay=False, timing_frames=5, save_every=1)
else:
    cfg = D.PandaCollisionAvoidanceConfig(save_every=1)         # E2: (a)-(d), 40 s, 320 x 240, + the perturbed pose
res = Results(OUT / "panda-collision-avoidance")
res.save_config(cfg)
m = D.run(cfg, res, progress=not TEST)
res.save_metrics(m)
ts = dict(np.load(res.path("timeseries.npz")))
ch10["run_duration"] = cfg.duration
ch10["run_resolution"] = [cfg.camera.width, cfg.camera.height]
ch10["run_script_labels"] = [w.label for w in cfg.script.waypoints]
for key in ("failure", "t_end", "min_distance_gt_m", "min_distance_perceived_m", "flag_matches_threshold",
            "flag_mismatches", "flag_on_fraction", "intrusions", "ee_err_after_intrusions_m", "ee_err_after_intrusion_m",
            "ee_err_final_m", "max_abs_qdot", "max_qdot_ratio", "max_norm_sigma_between_jumps", "reference_jumps",
            "max_abs_tau", "perception_ms_median", "perception_ms_p95", "render_ms_median", "timed_frames",
            "oc_human_fraction", "snapshot_times", "camera_pose_source", "max_obstacle_points", "wall_time_s"):
    ch10[f"run_{key}"] = m[key]
ch10["run_targets"] = m["targets"]
for key in [k for k in m if k.startswith("perturbed_")]:
    ch10[f"run_{key}"] = m[key]
display(md_table(["figure", "value"], [
    ["script", ", ".join(ch10["run_script_labels"][:6]) + (" …" if len(ch10["run_script_labels"]) > 6 else "")],
    ["duration [s] / camera", f"{cfg.duration:g} / {cfg.camera.width} × {cfg.camera.height}"],
    ["failure", m["failure"]],
    ["min ground-truth distance, whole robot (link 0 excluded) [m]", m["min_distance_gt_m"]],
    ["min perceived Λ [m]", m["min_distance_perceived_m"]],
    ["flag = [Λ < λ0] on every logged sample (mismatches)", f"{m['flag_matches_threshold']} ({m['flag_mismatches']})"],
    ["share of the run in avoidance", m["flag_on_fraction"]],
    ["intrusions (δ = 1 intervals) [s]", str(np.round(m["intrusions"], 2).tolist())],
    ["‖p_e − p_e,d‖ 3 s after each intrusion that ends [m]", str([f"{e:.1e}" for e in m["ee_err_after_intrusions_m"]])],
    ["final ‖p_e − p_e,d‖ [m]", m["ee_err_final_m"]],
    ["max |q̇_i| [rad/s] / max |q̇_i| / Table C.1", f"{m['max_abs_qdot']:.3f} / {m['max_qdot_ratio']:.3f}"],
    ["max ‖σ‖ (re-anchored at each jump of q*) / jumps", f"{m['max_norm_sigma_between_jumps']:.2e} / {m['reference_jumps']}"],
    ["max |τ_i| [N m]", m["max_abs_tau"]],
    ["O^c points of the snapshots on human pixels", m["oc_human_fraction"]],
    ["perception / render per frame, median [ms]", f"{m['perception_ms_median']:.1f} / {m['render_ms_median']:.1f}"],
    ["wall time [s]", m["wall_time_s"]]]))
display(Image(filename=str(res.path("fig10_10.png"))))
display(Image(filename=str(res.path("fig10_9.png"))))
if res.path("fig10_10_perturbed.png").is_file():
    display(Image(filename=str(res.path("fig10_10_perturbed.png"))))

# %% [markdown]
# The top plot of Fig. 10.10 is the distance of the TCP from its target p_e,d = FK(q_d). It is
# zero until the hand comes within λ0 of the robot. It then grows while the robot gives way,
# and it returns to zero once the hand has gone. The middle plot has the perceived Λ (red) and
# the ground truth (black) above 0.12 m, and the bottom plot the flag. The flag chatters near
# Λ ≈ λ0, as spec P9 expects without hysteresis (each chatter is an intrusion in the list).
#
# The logs carry more than the plots. The next cell checks them:
#
# * δ is exactly [Λ < λ0] on the logged samples with a valid pair, recomputed from the logs;
# * q* = q_d whenever δ = 0, and q* ≠ q_d (a jump) only with δ = 1;
# * the perceived Λ is never far below the truth (the r_f filter and the noise), and where it is
#   larger, the camera sees only the near side of the body (spec P5);
# * **the counterfactual**: the same script against a robot that stays at q_d (the distance
#   from the body primitives to the twin) comes well below 0.12 m: the hand stops 4 cm in front
#   of where the TCP should be;
# * the TCP left its target only while avoiding, and the joints stayed within Table C.1.

# %%
t_log, lam, flag_log, valid = ts["t_log"], ts["Lambda"], ts["flag"] > 0.5, ts["valid"] > 0.5
d_gt, q_ref, ee = ts["d_gt"], ts["q_ref"], ts["ee_err"]
ch10["log_flag_recomputed_equal"] = bool(np.array_equal(flag_log, valid & (lam < LAM0)))
off = ~flag_log
ch10["log_qref_is_qd_when_flag_off_max_dev"] = float(np.max(np.abs(q_ref[off] - q_d))) if off.any() else 0.0
ch10["log_qref_moved_when_flag_on"] = bool(np.all(np.max(np.abs(q_ref[flag_log] - q_d), axis=1) > 0)) \
    if flag_log.any() else None
both = valid & np.isfinite(d_gt)
gap = lam[both] - d_gt[both]
ch10["log_min_Lambda_minus_d_gt_m"] = float(np.min(gap)) if gap.size else None
ch10["log_median_Lambda_minus_d_gt_in_lambda0_m"] = float(np.median(gap[lam[both] < LAM0])) \
    if np.any(lam[both] < LAM0) else None
ch10["log_max_ee_err_in_avoidance_m"] = float(np.max(ee[flag_log])) if flag_log.any() else 0.0
ch10["log_max_ee_err_before_first_intrusion_m"] = float(np.max(ee[t_log < m["intrusions"][0][0]])) \
    if m["intrusions"] else float(np.max(ee))
ch10["log_qdot_within_limits"] = bool(np.all(np.abs(ts["x"][:, 7:]) <= V_MAX))

# the counterfactual: the body of the script against the twin frozen at q_d (no avoidance)
twin_qd = nearest.twin.pose(pm.panda_link_transforms(q_d))
keep_qd = ~np.isin(twin_qd.labels, cfg.perception.excluded_links)
R_qd = twin_qd.points[keep_qd]
H_M = cfg.script.height_m
t_cf = np.arange(0.0, cfg.duration, 0.05)
bases, arms = cfg.script.sample(t_cf)
d_cf = np.array([np.min(human_math.distance_to_body(R_qd, human_math.primitives_in_world(
    human_math.body_primitives(H_M), human_math.frame_poses(H_M, bb, aa)))) for bb, aa in zip(bases, arms)])
ch10["counterfactual_min_distance_m"] = float(np.min(d_cf))
ch10["counterfactual_time_below_0p12_s"] = float(0.05 * np.sum(d_cf < 0.12))
print(f"δ recomputed = logged: {ch10['log_flag_recomputed_equal']}; max |q* - q_d| with δ = 0: "
      f"{ch10['log_qref_is_qd_when_flag_off_max_dev']}; q* ≠ q_d on every δ = 1 sample: {ch10['log_qref_moved_when_flag_on']}")
print(f"Λ - d_gt: min {ch10['log_min_Lambda_minus_d_gt_m']:.3f} m, median inside λ0 "
      f"{ch10['log_median_Lambda_minus_d_gt_in_lambda0_m']:.3f} m")
print(f"‖p_e - p_e,d‖: max {ch10['log_max_ee_err_in_avoidance_m']:.3f} m while avoiding, "
      f"{ch10['log_max_ee_err_before_first_intrusion_m']:.1e} m before the first intrusion")
print(f"without avoidance (robot frozen at q_d): min distance {ch10['counterfactual_min_distance_m']:.3f} m, "
      f"{ch10['counterfactual_time_below_0p12_s']:.2f} s below 0.12 m")
fig, ax = plt.subplots(figsize=(9, 3), constrained_layout=True)
ax.plot(t_cf, d_cf, "C7", label="robot frozen at q_d (no avoidance)")
ax.plot(t_log, d_gt, "k", lw=0.8, label="closed loop, ground truth")
ax.plot(t_log, np.where(valid, lam, np.nan), "C3", lw=0.8, label="closed loop, perceived Λ")
ax.axhline(0.12, ls=":", color="k")
ax.axhline(LAM0, ls="--", color="C3", lw=0.8)
ax.set_ylim(0, 1.0)
ax.set_xlabel("t [s]")
ax.set_ylabel("robot–human distance [m]")
ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# Frozen at q_d, the robot would have the hand about 5 cm from its flange for the whole dwell.
# In the loop the distance stays above 0.12 m. The potential field is purely reactive, so
# that depends on the hand's speed (spec P10, and the `speed_sweep` option of the experiment).
# The flag and the reference switch exactly as spec §2.6 says. The perceived distance tracks the
# truth from above by a few centimetres inside λ0: the camera sees the near side of the hand
# and samples it at 1 cm voxels.

# %% [markdown]
# ## 4. The person's script as YAML
#
# The dissertation only says the operator "performs unplanned movements". Here the person is a
# list of waypoints (`HumanScriptConfig`, `HumanWaypoint`). Each waypoint has a pose (the base
# [x, y, z, yaw] and six arm angles) reached at a `speed` of a tracked body point (or in a
# `duration`), then held for `dwell` s. Below is scenario (a) as `dump_config` writes it. The edit
# is done as text, as a user would do it in a file: the approach `speed` of `a:approach` goes
# from 0.2 to 0.4 m/s, and a waypoint `a:side` is added after it, which steps 0.2 m to the left
# at 0.1 m/s (a pure base translation, so it takes exactly 2 s). `load_human_script` reads it
# back and validates it. A bad entry raises one `ConfigError` that names the entry by its index
# and label.

# %%
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.hri.script import load_human_script

orig = scenario_a()
text = dump_config(orig)
print(text)
blocks = text.split("\n- ")                              # "waypoints:", a:start, a:approach, a:retreat
assert blocks[2].startswith("label: a:approach") and blocks[3].startswith("label: a:retreat")
approach = blocks[2].replace("speed: 0.2\n", "speed: 0.4\n")
base_line = [ln for ln in approach.splitlines() if ln.strip().startswith("base:")][0]
bx = [float(v) for v in base_line.split("[")[1].split("]")[0].split(",")]
side = (f"label: a:side\n  base: [{bx[0]!r}, {bx[1] + 0.2!r}, {bx[2]!r}, {bx[3]!r}]\n  speed: 0.1\n"
        f"  track: base\n  dwell: 1.0\n")
MY_YAML = "\n- ".join([blocks[0], blocks[1], approach, side, blocks[3]])
print("--- the edited script (a:approach at 0.4 m/s, a:side added) ---")
print(MY_YAML[MY_YAML.index("label: a:approach") - 2:MY_YAML.index("label: a:retreat") - 2])
mine = load_human_script(data=MY_YAML)
ch10["yaml_labels"] = [w.label for w in mine.waypoints]
ch10["yaml_speeds"] = [w.speed for w in mine.waypoints]
arr_o, arr_m = orig.arrival_times(), mine.arrival_times()
p_e_d = K.fk_ee(q_d)[:3, 3]
ch10["yaml_arrival_times"] = arr_m
ch10["yaml_orig_arrival_times"] = arr_o
ch10["yaml_approach_time_expected"] = 1.0 + 0.66 / 0.4                     # lead-in 1 s, 0.70 -> 0.04 m at 0.4 m/s
ch10["yaml_side_move_time"] = arr_m[2] - (arr_m[1] + mine.waypoints[1].dwell)
h_side = mine.hand_positions([arr_m[1] + mine.waypoints[1].dwell, arr_m[2]])
ch10["yaml_side_hand_displacement"] = (h_side[1] - h_side[0]).tolist()
ch10["yaml_end_times"] = [orig.end_time(), mine.end_time()]
ch10["yaml_hand_at_approach_to_tcp_m"] = float(np.linalg.norm(mine.hand_positions([arr_m[1]])[0] - p_e_d))
# the same script inside the experiment's config (what `dnnism-drake run ... --config my.yaml` reads)
nested = "duration: 12.0\nperturbed_run: false\nscript:\n" + "\n".join("  " + ln for ln in MY_YAML.splitlines())
exp_cfg = load_config(D.PandaCollisionAvoidanceConfig, data=nested)
ch10["yaml_nested_equal"] = bool(exp_cfg.script == mine and exp_cfg.duration == 12.0)
display(md_table(["waypoint", "speed [m/s]", "arrival, scenario (a) [s]", "arrival, edited [s]"],
                 [[w.label, w.speed, (arr_o[[o.label for o in orig.waypoints].index(w.label)]
                                      if w.label in [o.label for o in orig.waypoints] else None), a]
                  for w, a in zip(mine.waypoints, arr_m)], digits=4))
print(f"a:side takes {ch10['yaml_side_move_time']:.4f} s and moves the hand by "
      f"{np.round(ch10['yaml_side_hand_displacement'], 6).tolist()} m; in the experiment's config: "
      f"{ch10['yaml_nested_equal']}")

# bad entries: one clear ConfigError each, naming the entry
BAD = {"negative speed": MY_YAML.replace("speed: 0.4\n", "speed: -0.4\n"),
       "base with 3 numbers": MY_YAML.replace(base_line.strip(), "base: [" + ", ".join(repr(v) for v in bx[:3]) + "]"),
       "misspelt field": MY_YAML.replace("speed: 0.1\n", "sped: 0.1\n"),
       "unknown track": MY_YAML.replace("track: base", "track: knee"),
       "no speed nor duration": MY_YAML.replace("speed: 0.1\n", "speed: 0.0\n")}
ch10["yaml_errors"] = {}
for lbl, bad in BAD.items():
    try:
        load_human_script(data=bad)
        ch10["yaml_errors"][lbl] = None
    except ConfigError as error:
        ch10["yaml_errors"][lbl] = str(error)
display(md_table(["bad entry", "ConfigError"], [[k, v] for k, v in ch10["yaml_errors"].items()]))

# the hand paths
tt = np.arange(0.0, max(ch10["yaml_end_times"]) + 1.0, 0.02)
fig, axes = plt.subplots(1, 2, figsize=(12, 3.6), constrained_layout=True)
for s, lbl, col, lw in ((orig, "scenario (a)", "C0", 4), (mine, "edited", "C3", 1.5)):
    hp = s.hand_positions(tt)
    axes[0].plot(tt, np.linalg.norm(hp - p_e_d, axis=1), col, lw=lw, label=lbl)
    axes[1].plot(hp[:, 0], hp[:, 1], col, lw=lw, label=lbl)
axes[0].axhline(LAM0, ls="--", color="k", lw=0.8, label="λ0")
axes[0].set_xlabel("t [s]")
axes[0].set_ylabel("right hand centre to p_e,d [m]")
axes[0].legend(fontsize=8)
axes[1].plot(*p_e_d[:2], "k+", ms=12, label="p_e,d (TCP at q_d)")
axes[1].set_aspect("equal")
axes[1].set_xlabel("x_b [m]")
axes[1].set_ylabel("y_b [m]")
axes[1].set_title("hand path, top view")
axes[1].legend(fontsize=8)
plt.show()

if not TEST:                       # the edited script in the loop: 12 s at 320 x 240
    from dnnism_drake.loops.collision_avoidance import avoidance_metrics, simulate_collision_avoidance

    yaml_cfg = dataclasses.replace(CollisionAvoidanceConfig(), duration=T_YAML, script=mine, timing_frames=0)
    yr = simulate_collision_avoidance(yaml_cfg, progress=True, desc="the edited script")
    ym = avoidance_metrics(yr, yaml_cfg)
    ch10["yaml_run"] = {k: ym[k] for k in ("failure", "min_distance_gt_m", "min_distance_perceived_m",
                                            "flag_matches_threshold", "ee_err_after_intrusion_m", "ee_err_final_m",
                                            "max_abs_qdot", "max_norm_sigma_between_jumps")}
    print("the edited script in the loop:", ch10["yaml_run"])

# %% [markdown]
# The faster approach reaches its waypoint 1.65 s after the lead-in instead of 3.3 s, and the
# added step moves the hand by exactly 0.2 m along y_b in 2 s. The later waypoints shift
# accordingly. `load_config` is the typed YAML reader of the command line, so the same text
# works under `script:` in a config for `dnnism-drake run panda-collision-avoidance --config
# my.yaml`. The numbers of a bad entry are rejected with the entry's index and label. A misspelt
# key is caught by `pydrake.common.yaml`, and `load_human_script` adds the entry it is in. The
# presets (`scenario_a` … `scenario_d`, `chapter10_script`) are functions of their parameters.
# `with_speed(script, "a:approach", v)` makes the same edit as the text above, in Python.

# %% [markdown]
# ## 5. Summary: the figures beside the targets of the issue
#
# The targets are those of issue 12 (spec-ch10 §3.2 E2 and §4). Only the 0.12 m comes from the
# dissertation ("the minimum distance ... never reaches a value smaller than 0.12 m", §10.4). We
# apply it to the whole robot and to both the true and the perceived distance. The others are
# derived. In test mode the closed-loop figures come from the short piece of scenario (a) at
# 160 × 120, so they are marked with what they were measured on. The perception time is also
# measured at 320 × 240 on the frame of section 2. The perception target is the median of
# 30 ms at 320 × 240. At 160 × 120 the time per frame is lower, and only the full run checks
# the target. Measured on this machine (2 cores, other jobs running) with scenario (a) alone at
# 0.2 m/s, 12 s at 320 × 240 with the true camera pose: min ground-truth distance 0.253 m, min
# perceived 0.257 m, the flag exactly [Λ < λ0], EE error after the intrusion 5e-7 m, max |q̇|
# 1.28 rad/s, max ‖σ‖ 0.0026, perception 23–26 ms and rendering 25–30 ms per frame.

# %%
where = f"scenario (a) piece, {cfg.duration:g} s at {cfg.camera.width}×{cfg.camera.height}" if TEST \
    else f"E2, {cfg.duration:g} s at {cfg.camera.width}×{cfg.camera.height}"
full_only = "full length only"


def verdict(v, ok):
    return "–" if v is None else ("yes" if ok else "NO")


errs = m["ee_err_after_intrusions_m"]
rows = [
    ["min ground-truth distance, whole robot", "≥ 0.12 m", m["min_distance_gt_m"],
     verdict(m["min_distance_gt_m"], (m["min_distance_gt_m"] or 0) >= 0.12), where],
    ["min perceived distance Λ", "≥ 0.12 m", m["min_distance_perceived_m"],
     verdict(m["min_distance_perceived_m"], (m["min_distance_perceived_m"] or 0) >= 0.12), where],
    ["flag", "exactly Λ < λ0", f"{m['flag_mismatches']} mismatches",
     verdict(1, m["flag_matches_threshold"] and ch10["log_flag_recomputed_equal"]), where],
    ["EE error 3 s after each intrusion", "≤ 1 cm", None if not errs else max(errs),
     verdict(m["ee_err_after_intrusion_m"], (m["ee_err_after_intrusion_m"] or 1) <= 0.01),
     f"{where} ({len(errs)} intrusion(s) with 3 s after)"],
    ["max |q̇_i| / Table C.1", "≤ 1", m["max_qdot_ratio"], verdict(m["max_qdot_ratio"], m["max_qdot_ratio"] <= 1.0),
     where],
    ["max ‖σ‖ between reference jumps", "≤ 0.05", m["max_norm_sigma_between_jumps"],
     verdict(m["max_norm_sigma_between_jumps"], m["max_norm_sigma_between_jumps"] <= 0.05), where],
    ["only the human in O^c: snapshots' points on human pixels", "≥ 99 %", m["oc_human_fraction"],
     verdict(m["oc_human_fraction"], (m["oc_human_fraction"] or 0) >= 0.99), where],
    ["only the human in O^c: the frame of section 2 / no person", "≥ 99 % / empty",
     f"{ch10['frame_oc_human_fraction']:.4f} / {max(e['oc_points'] for e in ch10['empty_scene'])} points",
     verdict(1, ch10["frame_oc_human_fraction"] >= 0.99 and all(e["oc_points"] == 0 for e in ch10["empty_scene"])),
     "section 2, 320×240"],
    ["perception per frame, median (320×240)", "≤ 30 ms", ch10["frame_perception_ms_median"],
     verdict(ch10["frame_perception_ms_median"], ch10["frame_perception_ms_median"] <= 30.0),
     "section 2, 320×240 (5 frames)"],
    ["perception per frame, median, in the run", "≤ 30 ms at 320×240", m["perception_ms_median"],
     "–" if TEST else verdict(m["perception_ms_median"], m["perception_ms_median"] <= 30.0),
     f"{full_only} (here {where})" if TEST else where],
    ["all of (a)-(d) and 40 s", "E2", f"{cfg.duration:g} s", "–" if TEST else "yes",
     f"{full_only} (here {where})" if TEST else where],
]
ch10["summary"] = {r[0]: {"target": r[1], "value": r[2], "met": r[3], "measured_on": r[4]} for r in rows}
display(md_table(["figure", "target", "ours", "met", "measured on"], rows))

# %%
for key, val in ch10.items():
    if key not in ("summary", "jacobian", "v_table", "kinect", "empty_scene", "yaml_errors"):
        print(f"{key:48s} {val}")
