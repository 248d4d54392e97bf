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
# # Chapter 10 (part 2) — the markerless camera-to-robot calibration, in Drake
#
# The camera of Chapter 10 is fixed (eye-to-hand). Before the perception loop of part 1 can
# remove the robot from the point cloud, it needs the pose of the robot base in the camera frame
# (10.4):
#
# T_b^c = [[R_b^c, p_b^c], [0, 1]],   x^c = R_b^c x^b + p_b^c.
#
# The calibration is markerless (§10.2, Fig. 10.1): no chessboard, no ArUco tag. The robot stands
# still at n_hc configurations q_hc,i, and the camera takes one RGB-D frame at each. Then:
#
# 1. a **detector** (YOLOv3 in the dissertation) finds the robot's box in the RGB image; the box
#    indexes a lookup table LT_z that returns the depth ẑ, and the pinhole model gives
#    p̂_b^c (10.5);
# 2. an **encoder** (the CDA's encoder half) maps the 128 × 128 crop of the box to a latent
#    z ∈ R^L; the nearest latent of the table LT_R gives Euler angles (10.6) and R̂_b^c (10.7);
#    the n_hc estimates vote (Fig. 10.5) against the robot's near-symmetric silhouettes;
# 3. **ICP** [152] aligns the twin's surface points R^b(q) with the depth points K^c, starting
#    from T̂_b^c = [R̂, p̂; 0, 1] (§10.2.3, Fig. 10.8).
#
# The CNNs of Chapter 10 are used only here, once (spec-ch10 §0). The library has three tiers of
# the two learnt blocks (spec §5.4): **T0**, an oracle (the box of the render's robot labels, an
# identity encoder on the 32 × 32 mask crop), which tests the lookups, the vote and ICP apart from
# any learning; T1, classical (a depth-foreground box and a PCA); and **T2**, the project's own
# CNNs (a single-class YOLO-style detector and a reduced-width CDA, numpy forward passes from the
# committed weights).
#
# | section | dissertation | here |
# |---|---|---|
# | 1 | §10.2, §10.4 | the E1 scene (640 × 480, fx = fy = 525) and the three calibration frames, one per q_hc,i; the true T_b^c |
# | 2 | §10.2.1, (10.5) | the detector's box (T0 oracle and T2 CNN, their IoU); the exact pinhole back-projection; the scale law of LT_z on renders at three distances |
# | 3 | §10.2.2, (10.6)–(10.7), Table 10.1, Figs. 10.3–10.5 | the encoder's crop and the CDA's reconstruction, the nearest LT_R cells, the three estimates R̂_i and the vote, against the truth |
# | 4 | §10.2.3, Fig. 10.8 | ICP: the overlay, first-guess error against ICP error, fitness and RMSE of the coarse-to-fine stages, the ICP basin |
# | 5 | §10.4 ("almost perfect overlap"), spec-ch10 §3.2 E1 | the packaged experiment `calibrate-camera`, and the figures beside the targets of the issue |
#
# With `DNNISM_TEST_MODE=1` (the test suite) the lookup tables of sections 2–4 come from a small
# orientation grid around the camera's azimuth (5 azimuths × 2 elevations, one render per cell),
# and section 5 runs E1 on 2 camera poses with a reduced grid (the CI run of
# `tests/diagrams/test_calibrate_camera.py`). Otherwise sections 2–4 use the 15 × 2 grid over E1's
# azimuths with 2 renders per cell and section 5 runs the full E1 (10 poses, the 144-cell grid,
# the robustness cases), which takes several minutes.
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent script paired with
# `ch10_calibration.ipynb`: edit either, then `jupytext --sync notebooks/ch10_calibration.py`.

# %%
import math
import os
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

TEST_MODE = os.environ.get("DNNISM_TEST_MODE") == "1"
OUT = Path(tempfile.mkdtemp(prefix="ch10c_"))
T_START = time.perf_counter()
ch10c = {}                            # the figures this notebook computes (summary at the end)
ch10c["test_mode"] = TEST_MODE
print("test mode" if TEST_MODE else "full length", "- results in", OUT)


from dnnism_drake.analysis.tables import md_table  # noqa: E402  (Markdown tables for display)


def deg(R_a, R_b):
    """Geodesic angle between two rotations, in degrees."""
    return math.degrees(cm.rotation_angle(R_a, R_b))


# %% [markdown]
# ## 1. The scene and the three calibration frames
#
# The E1 scene (spec-ch10 §3.2): the Panda welded at the world origin on a floor, one Kinect-like
# RGB-D camera, 640 × 480, fx = fy = 525 px, depth 0.5–5 m. The camera pose is the first of E1's
# seeded poses (horizontal distance 1.8–2.8 m, height 0.9–1.5 m, azimuth ±60°), the same pose
# that section 5's experiment calls pose 0. The robot visits the three calibration
# configurations of spec §2.2.2 (the dissertation gives neither n_hc nor the q_hc,i):
# q_ready, q_ready with joint 1 +0.6 and joint 5 +0.8 rad, and joint 1 −0.6, 2 +0.2, 4 +0.3,
# 5 −0.8 rad. The base does not move, so every frame has the same T_b^c. The ground truth is
# T_b^c = X_CB = X_WC⁻¹ X_WB.
#
# Drake renders pixel (u, v) at the ray of the pixel's corner, so the intrinsics the images follow
# are c_x = 319, c_y = 239 (`CalibrationScene.render_intrinsics`), half a pixel off the nominal
# 319.5, 239.5 of the `CameraInfo`. All the back-projections below use the render intrinsics.

# %%
from dnnism_drake.errors import ConfigError
from dnnism_drake.vision import calibration_math as cm
from dnnism_drake.vision.calibration_data import (CalibrationScene, CalibrationSceneConfig, OracleRobotDetector,
                                                  OrientationGridConfig, box_iou, render_orientation_set)
from dnnism_drake.vision.calibration_pipeline import CalibrationFrame
from dnnism_drake.vision.camera_math import project_points

scene = CalibrationScene(CalibrationSceneConfig())
FX, FY, CX, CY = scene.render_intrinsics()
POSITION, LOOK_AT = scene.config.sample_camera_pose(np.random.default_rng([0, 0]))   # E1 pose 0
frames, renders = [], []
for q in scene.config.q_hc:
    s = scene.render(q, POSITION, LOOK_AT, empty_depth=True)
    renders.append(s)
    frames.append(CalibrationFrame(rgb=s["rgb"], depth=s["depth"], q=np.asarray(q, float), label=s["label"],
                                   empty_depth=s["empty_depth"]))
T_TRUE = renders[0]["X_CB"]
line_of_sight = POSITION - LOOK_AT
VIEW_AZ = math.degrees(math.atan2(line_of_sight[1], line_of_sight[0]))
VIEW_EL = math.degrees(math.atan2(line_of_sight[2], math.hypot(line_of_sight[0], line_of_sight[1])))
ch10c["intrinsics"] = [FX, FY, CX, CY]
ch10c["camera_position"] = POSITION.tolist()
ch10c["camera_look_at"] = LOOK_AT.tolist()
ch10c["view_azimuth_deg"], ch10c["view_elevation_deg"] = VIEW_AZ, VIEW_EL
ch10c["T_true"] = T_TRUE.tolist()
ch10c["T_true_same_in_every_frame"] = float(max(np.max(np.abs(s["X_CB"] - T_TRUE)) for s in renders))
ch10c["T_true_is_rigid"] = float(np.max(np.abs(T_TRUE[:3, :3].T @ T_TRUE[:3, :3] - np.eye(3))))
ch10c["frame_robot_pixels"] = [int(s["robot_mask"].sum()) for s in renders]
ch10c["frame_oracle_boxes"] = [list(s["bbox"]) for s in renders]

fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
for i, (ax, s) in enumerate(zip(axes, renders)):
    ax.imshow(s["rgb"])
    ax.set_title(f"q_hc,{i + 1}: {ch10c['frame_robot_pixels'][i]} robot pixels")
    ax.axis("off")
fig.suptitle(f"E1 pose 0: camera at {np.round(POSITION, 2).tolist()} m, line of sight azimuth {VIEW_AZ:.1f}°, "
             f"elevation {VIEW_EL:.1f}°, {np.linalg.norm(line_of_sight):.2f} m")
fig.tight_layout()
plt.show()
np.set_printoptions(precision=4, suppress=True)
print("true T_b^c (base in camera):\n", T_TRUE)
print(f"same T_b^c in the three frames to {ch10c['T_true_same_in_every_frame']:.1e}; "
      f"|R^T R - I| = {ch10c['T_true_is_rigid']:.1e}")

# %% [markdown]
# **The lookup tables and the tiers.** LT_z and LT_R are built offline from an orientation set:
# renders of the robot at each q_hc,i from the cells of a grid of viewing directions
# (azimuth about the base's vertical axis × elevation of the line of sight, Table 10.1's 10°
# step; spec §2.2.2 proposes 36 × 4 = 144 cells). Each render stores its box, the crops, and the
# true T_b^c; LT_R keeps the mean latent of a cell and the mean orientation of its renders
# (relative to the ray through the box centre, `ray_rotation`, so the table does not depend on
# where in the image the robot is), LT_z every render's box, base depth and pixel offset.
#
# T0 is built here from that set. T2 reads the committed weights and the committed tables
# (`dnnism_drake/vision/data/`, made by `train-calibration-networks` on the full grid), the way a
# user would run it: `calibration_tier("T2")`.

# %%
from dnnism_drake.vision import calibration_nets as cn
from dnnism_drake.vision.calibration import DEFAULT_LOOKUPS, calibration_tier

if TEST_MODE:
    a0 = 10.0 * round(VIEW_AZ / 10.0)
    GRID = OrientationGridConfig(azimuth_deg=[a0 + d for d in (-20.0, -10.0, 0.0, 10.0, 20.0)],
                                 elevation_deg=[12.0, 20.0], renders_per_cell=1, num_backgrounds=2)
else:
    GRID = OrientationGridConfig(azimuth_deg=[float(a) for a in range(-70, 71, 10)], elevation_deg=[12.0, 26.0],
                                 renders_per_cell=2, num_backgrounds=4)
t0 = time.perf_counter()
sets = [render_orientation_set(scene, GRID, q, q_index=i) for i, q in enumerate(scene.config.q_hc)]
ch10c["lookup_render_s"] = time.perf_counter() - t0
ch10c["grid_cells"] = GRID.num_cells
cal0 = calibration_tier("T0", sets=sets, robot_labels=scene.robot_labels)

W_DET, W_CDA, W_LK = cn.DEFAULT_DETECTOR, cn.DEFAULT_CDA, DEFAULT_LOOKUPS
T2_SOURCE = "committed"
HAVE_T2 = all(Path(p).is_file() for p in (W_DET, W_CDA, W_LK))
ch10c["t2_source"] = T2_SOURCE if HAVE_T2 else None
if HAVE_T2:
    cal2 = calibration_tier("T2")
    det2, enc2 = cal2.detector, cal2.encoder
    T2_CELLS = cal2.lookups[0].cells_deg
    ch10c["t2_lookup_cells"] = len(cal2.lookups[0].orientation)
    ch10c["t2_detector_parameters"] = det2.net.num_parameters
    ch10c["t2_cda_parameters"] = enc2.net.num_parameters
else:
    cal2 = None
print(f"T0 tables: {GRID.num_cells} cells x {GRID.renders_per_cell} render(s) x {len(sets)} configurations, "
      f"rendered in {ch10c['lookup_render_s']:.1f} s")
print("T2:", f"{T2_SOURCE} weights, {ch10c['t2_lookup_cells']} LT_R cells, detector "
      f"{ch10c['t2_detector_parameters']} / CDA {ch10c['t2_cda_parameters']} parameters"
      if HAVE_T2 else "weights not found, T2 skipped")

# %% [markdown]
# ## 2. The position first guess (10.5)
#
# The detector returns the robot's box b = (u_min, v_min, u_max, v_max). Its reference pixel
# (u_ref, v_ref) = ((u_min + u_max)/2, v_max), the bottom centre (spec §2.2.1 [UNSURE]: the base
# origin O_b is at the bottom of link 0), plus the offset o that LT_z stores (the projected base
# origin minus the reference pixel, so the ~0.1 m between the box bottom and O_b is absorbed), is
# back-projected at the depth ẑ of the table (10.5):
#
# p̂ = [(u_ref + o_u − c_x) ẑ / f_x, (v_ref + o_v − c_y) ẑ / f_y, ẑ].
#
# **The detector's box.** T0's box is the box of the label image's robot pixels (exact by
# construction). T2's comes from the CNN on the RGB image alone (resized to the net's input,
# scaled back). The IoU of the two measures the detector.

# %%
fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
ch10c["det_boxes_T2"], ch10c["det_iou_T2"], ch10c["det_score_T2"] = [], [], []
for i, (ax, f, s) in enumerate(zip(axes, frames, renders)):
    ax.imshow(f.rgb)
    b0 = cal0.detector.detect(f.rgb, label=f.label)[:4]
    ax.add_patch(plt.Rectangle((b0[0], b0[1]), b0[2] - b0[0], b0[3] - b0[1], fill=False, ec="yellow", lw=1.2,
                               label="T0 oracle box"))
    title = f"q_hc,{i + 1}"
    if HAVE_T2:
        d2 = det2.detect(f.rgb)
        ch10c["det_boxes_T2"].append(None if d2 is None else list(d2[:4]))
        ch10c["det_score_T2"].append(None if d2 is None else float(d2[4]))
        iou = box_iou(tuple(b0), None if d2 is None else tuple(d2[:4]))
        ch10c["det_iou_T2"].append(iou)
        if d2 is not None:
            ax.add_patch(plt.Rectangle((d2[0], d2[1]), d2[2] - d2[0], d2[3] - d2[1], fill=False, ec="red", lw=1.2,
                                       label="T2 CNN box"))
        title += f": IoU {iou:.3f}"
    ax.set_title(title)
    ax.axis("off")
axes[0].legend(loc="lower left", fontsize=7)
fig.tight_layout()
plt.show()
if HAVE_T2:
    display(md_table(["frame", "T0 box", "T2 box", "T2 score", "IoU"],
                     [[i + 1, ch10c["frame_oracle_boxes"][i], ch10c["det_boxes_T2"][i], ch10c["det_score_T2"][i],
                       ch10c["det_iou_T2"][i]] for i in range(3)], digits=3))

# %% [markdown]
# **The back-projection is exact.** Project the true base origin p_b^c to its pixel
# (u, v) = (f_x x/z + c_x, f_y y/z + c_y); with that pixel (as reference pixel + offset) and
# the true depth, (10.5) must return p_b^c to rounding. So any position error of the first guess
# comes from ẑ and from the offset, not from (10.5).

# %%
p_true = T_TRUE[:3, 3]
uv_true = project_points(p_true[None], FX, FY, CX, CY)[0]
box0 = tuple(ch10c["frame_oracle_boxes"][0])
ref0 = cm.box_reference_pixel(box0)
p_back = cm.position_first_guess(box0, FX, FY, CX, CY, float(p_true[2]), offset_px=uv_true - ref0)
ch10c["backproj_residual_m"] = float(np.linalg.norm(p_back - p_true))
ch10c["base_origin_pixel"] = uv_true.tolist()
ch10c["base_origin_offset_from_box_bottom_px"] = (uv_true - ref0).tolist()
# the same formula written out
x_hat = (uv_true[0] - CX) * p_true[2] / FX
y_hat = (uv_true[1] - CY) * p_true[2] / FY
ch10c["backproj_written_out_residual_m"] = float(np.linalg.norm([x_hat, y_hat, p_true[2]] - p_back))
print(f"base origin at pixel {np.round(uv_true, 2)}; box bottom centre {ref0}; offset {np.round(uv_true - ref0, 2)} px")
print(f"|p(10.5) - p_true| = {ch10c['backproj_residual_m']:.1e} m; written out: "
      f"{ch10c['backproj_written_out_residual_m']:.1e} m")

# %% [markdown]
# **LT_z and the scale law.** At a fixed view the pinhole camera shrinks the robot as 1/z: the
# box height h ≈ f_y H / z, so z h is a constant of the view. The table's `"height"` key
# (`query_scaled`, [UNSURE] reconstruction of "the UV coordinates index a lookup table") uses
# it: ẑ = mean_j z_j h_j / h over the entries of the orientation cell that LT_R matched, and the
# offsets scale as o_j z_j / ẑ. Below, the camera moves along the line of sight of pose 0 to
# three horizontal distances, the robot at q_hc,1; each render is read through T0's tables.

# %%
lk0 = cal0.lookups[0]
look = np.asarray(LOOK_AT, float)
u_dir = line_of_sight / np.linalg.norm(line_of_sight[:2])           # unit horizontal length
ch10c["scale_law"] = []
for d in (1.9, 2.3, 2.7):
    s = scene.render(scene.config.q_hc[0], look + d * u_dir, look)
    b = s["bbox"]
    fr = CalibrationFrame(rgb=s["rgb"], depth=s["depth"], q=np.asarray(scene.config.q_hc[0]), label=s["label"])
    est = cal0.estimate_frame(fr, 0)
    z_hat, off = lk0.depth.query_scaled(b, est.cell)
    z = float(s["X_CB"][2, 3])
    h = b[3] - b[1] + 1
    ch10c["scale_law"].append(dict(distance_m=d, z_true_m=z, box_height_px=int(h), z_times_h=z * h, z_hat_m=z_hat,
                                   z_rel_err=abs(z_hat - z) / z, cell=est.cell,
                                   p_err_cm=100 * float(np.linalg.norm(est.position - s["X_CB"][:3, 3]))))
zh = np.array([r["z_times_h"] for r in ch10c["scale_law"]])
ch10c["scale_law_zh_rel_spread"] = float((zh.max() - zh.min()) / zh.mean())
ch10c["scale_law_max_z_rel_err"] = max(r["z_rel_err"] for r in ch10c["scale_law"])
ch10c["scale_law_box_heights_decrease"] = all(a["box_height_px"] > b["box_height_px"]
                                              for a, b in zip(ch10c["scale_law"], ch10c["scale_law"][1:]))
display(md_table(["horizontal distance [m]", "true z [m]", "box height h [px]", "z·h [m px]", "ẑ (LT_z) [m]",
                  "|ẑ − z|/z", "LT_R cell", "‖p̂ − p‖ [cm]"],
                 [[r["distance_m"], r["z_true_m"], r["box_height_px"], r["z_times_h"], r["z_hat_m"], r["z_rel_err"],
                   r["cell"], r["p_err_cm"]] for r in ch10c["scale_law"]], digits=4))
print(f"z·h varies by {100 * ch10c['scale_law_zh_rel_spread']:.2f} % over the three distances; "
      f"max |ẑ − z|/z = {100 * ch10c['scale_law_max_z_rel_err']:.2f} %")

# %% [markdown]
# ## 3. The orientation first guess (10.6)–(10.7) and the vote (Fig. 10.5)
#
# The encoder reads the box padded to a square with a 10 % margin and resized to n_h × n_h
# (spec §2.2.2 [UNSURE]: the crop is not described). T0 reads the 32 × 32 crop of the robot mask;
# T2's CDA reads the 128 × 128 colour crop and, trained as a denoiser (robot on a random
# background → robot only), removes the floor itself: its decoder's reconstruction shows what
# the latent z keeps. (10.6) j* = argmin_j ‖z − z_j‖ over LT_R, (10.7)
# R̂ = R_x(φ_j*) R_y(θ_j*) R_z(ψ_j*), turned back by the ray rotation of the box.

# %%
from dnnism_drake.vision.calibration_math import crop_box

f0, s0 = frames[0], renders[0]
panels = [("T0 input: mask crop 32×32", cal0.encoder_crop(f0, box0), "gray"),
          ("robot-only crop (the CDA's target)",
           crop_box(np.where(s0["robot_mask"][..., None], s0["rgb"], 0).astype(np.uint8), box0, 128, 0.1), None)]
if HAVE_T2:
    box2 = tuple(ch10c["det_boxes_T2"][0]) if ch10c["det_boxes_T2"][0] is not None else box0
    crop2 = cal2.encoder_crop(f0, box2)
    panels.insert(1, ("T2 input: RGB crop of the CNN box", crop2, None))
    if enc2.net.has_decoder:
        rec = enc2.decode(enc2.encode(crop2))
        panels.insert(2, ("CDA reconstruction", rec, None))
        target = crop_box(np.where(s0["robot_mask"][..., None], s0["rgb"], 0).astype(np.uint8), box2, 128, 0.1)
        ch10c["cda_recon_mse_vs_target"] = float(np.mean((rec - target / 255.0) ** 2))
        ch10c["cda_input_mse_vs_target"] = float(np.mean((crop2 / 255.0 - target / 255.0) ** 2))
fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.3))
for ax, (title, img, cmap) in zip(axes, panels):
    ax.imshow(img, cmap=cmap)
    ax.set_title(title, fontsize=9)
    ax.axis("off")
fig.tight_layout()
plt.show()
if "cda_recon_mse_vs_target" in ch10c:
    print(f"pixel MSE to the robot-only crop: CDA reconstruction {ch10c['cda_recon_mse_vs_target']:.4f}, "
          f"the noisy input itself {ch10c['cda_input_mse_vs_target']:.4f}")

# %% [markdown]
# **The estimates and the vote.** Each frame i gives a cell j*_i and R̂_i. The vote
# ([UNSURE] reconstruction of "a candidate on which at least two predictions agree; in the case
# of a tie, the average"): the estimates within ε = 10° of one another form a set; the largest
# set with ≥ 2 members gives the chordal mean of its rotations; otherwise (a tie) all are
# averaged. p̂ is the mean of the same frames' p̂_i. The cell's viewing direction
# (azimuth, elevation) is compared with the camera's true line of sight; every frame has the
# same true view.

# %%
def orientation_report(tier, cal, cells):
    T_fg, ests, vote = cal.first_guess(frames)
    R_true = T_TRUE[:3, :3]
    rows, out = [], {"frames": []}
    for i, e in enumerate(ests):
        if e is None:
            out["frames"].append(None)
            rows.append([i + 1, "no robot", None, None, None, None])
            continue
        a, el = (cells[e.cell] if len(cells) else (math.nan, math.nan))
        fr = dict(cell=e.cell, cell_azimuth_deg=float(a), cell_elevation_deg=float(el), rot_err_deg=deg(e.rotation, R_true),
                  pos_err_cm=100 * float(np.linalg.norm(e.position - T_TRUE[:3, 3])), z_hat_m=e.depth_m)
        out["frames"].append(fr)
        rows.append([i + 1, e.cell, f"{a:g}° / {el:g}°", fr["rot_err_deg"], fr["pos_err_cm"], e.depth_m])
    found = [i for i, e in enumerate(ests) if e is not None]
    out["pairwise_deg"] = {f"{i + 1}-{j + 1}": deg(ests[i].rotation, ests[j].rotation)
                           for k, i in enumerate(found) for j in found[k + 1:]}
    out["vote_members"] = [int(m) for m in vote.members]
    out["vote_majority"] = bool(vote.majority)
    out["vote_err_deg"] = deg(vote.rotation, R_true)
    out["vote_mean_residual"] = float(np.max(np.abs(vote.rotation - cm.rotation_mean([ests[m].rotation
                                                                                       for m in vote.members]))))
    out["vote_members_max_err_deg"] = max(out["frames"][m]["rot_err_deg"] for m in vote.members)
    e0 = cm.pose_error(T_fg, T_TRUE)
    out["first_guess_err_cm"], out["first_guess_err_deg"] = e0.translation_cm, e0.rotation_deg
    out["first_guess_position_is_member_mean"] = float(np.linalg.norm(
        T_fg[:3, 3] - np.mean([ests[m].position for m in vote.members], axis=0)))
    display(Markdown(f"**{tier}** (true view: azimuth {VIEW_AZ:.1f}°, elevation {VIEW_EL:.1f}°)"))
    display(md_table(["frame", "LT_R cell j*", "cell azimuth / elevation", "angle(R̂_i, R) [deg]", "‖p̂_i − p‖ [cm]",
                      "ẑ_i [m]"], rows, digits=3))
    print(f"pairwise angles [deg]: { {k: round(v, 2) for k, v in out['pairwise_deg'].items()} }; vote: frames "
          f"{[m + 1 for m in vote.members]} ({'majority' if vote.majority else 'tie: all averaged'}), "
          f"angle(R̂, R) = {out['vote_err_deg']:.2f}°; first guess {e0.translation_cm:.2f} cm / {e0.rotation_deg:.2f}°")
    return out


ch10c["orientation"] = {"T0": orientation_report("T0", cal0, sets[0]["cells"])}
ch10c["t2_errors"] = []
if HAVE_T2:
    try:
        ch10c["orientation"]["T2"] = orientation_report("T2", cal2, T2_CELLS)
    except ConfigError as e:                              # e.g. the detector found no robot
        ch10c["t2_errors"].append(f"orientation: {e}")
        print("T2 failed:", e)

# %% [markdown]
# ## 4. ICP refinement (§10.2.3, Fig. 10.8)
#
# ICP (open3d, point-to-plane, coarse to fine with maximal correspondence distances 5, 2 and
# 1 cm, 50 iterations each; [NOT GIVEN] in the dissertation) moves the twin's surface points
# R^b(q_hc,1) (1 cm spacing, base frame) onto the depth points K^c of the detector's box dilated
# by 10 px (camera frame). open3d's result maps source to target: it is T_b^c itself. The
# overlay is Fig. 10.8's: depth points blue, the robot points ICP matched green, the twin at the
# first guess orange and after ICP red.

# %%
from dnnism_drake.diagrams.calibrate_camera import plot_overlay


def icp_report(cal, tier):
    t0 = time.perf_counter()
    r = cal.calibrate(frames)
    wall = time.perf_counter() - t0
    e0, e1 = cm.pose_error(r.T_first_guess, T_TRUE), cm.pose_error(r.T_bc, T_TRUE)
    out = dict(first_guess_err_cm=e0.translation_cm, first_guess_err_deg=e0.rotation_deg,
               icp_err_cm=e1.translation_cm, icp_err_deg=e1.rotation_deg, fitness=r.fitness,
               inlier_rmse_m=r.inlier_rmse_m, runtime_s=wall, icp_s=r.runtime["icp_s"],
               stages=[dict(max_correspondence_m=st.max_correspondence_m, fitness=st.fitness,
                            inlier_rmse_m=st.inlier_rmse_m) for st in r.icp.stages],
               X_BC_inverse_residual=float(np.max(np.abs(r.X_BC @ r.T_bc - np.eye(4)))),
               in_basin=cm.in_icp_basin(e0))
    fig = plot_overlay(cal, frames, r, T_TRUE, f"Fig. 10.8 ({tier}, E1 pose 0): first guess {e0.translation_cm:.2f} cm"
                       f" / {e0.rotation_deg:.2f}°, ICP {e1.translation_cm:.2f} cm / {e1.rotation_deg:.2f}°")
    plt.show()
    display(md_table(["stage: max correspondence [m]", "fitness (inlier share of R^b)", "inlier RMSE [mm]"],
                     [[st["max_correspondence_m"], st["fitness"], 1e3 * st["inlier_rmse_m"]] for st in out["stages"]]))
    return r, out


ch10c["icp"] = {}
res0, ch10c["icp"]["T0"] = icp_report(cal0, "T0")
if HAVE_T2:
    try:
        res2, ch10c["icp"]["T2"] = icp_report(cal2, "T2")
    except ConfigError as e:
        ch10c["t2_errors"].append(f"icp: {e}")
        print("T2 failed:", e)
display(md_table(["tier", "first guess [cm / deg]", "ICP [cm / deg]", "fitness", "RMSE [mm]", "calibration [s]"],
                 [[t, f"{v['first_guess_err_cm']:.2f} / {v['first_guess_err_deg']:.2f}",
                   f"{v['icp_err_cm']:.3f} / {v['icp_err_deg']:.3f}", v["fitness"], 1e3 * v["inlier_rmse_m"],
                   v["runtime_s"]] for t, v in ch10c["icp"].items()], digits=3))

# %% [markdown]
# **The basin.** ICP is a local method: it needs a first guess close enough (spec P20: about
# 5 cm / 10°, which is why E1 counts the first guesses "in the basin"). Starting from the truth,
# it must stay there, up to the bias of matching the twin's hidden side (a few mm: the twin's
# points on the far side of the links find no depth point of their own). Starting from the
# truth moved by 3 cm / 5° and 5 cm / 10° (about a fixed random axis, along a fixed random
# direction) it must come back within 1 cm / 1°. Beyond the basin it may still converge (here
# from 15 cm / 25°; the spec's prototype lost 1 of 5 trials there), but nothing guarantees it:
# from 30 cm / 45° it locks onto a wrong fit.

# %%
K0 = cal0.scene_points(frames[0], box0)
Rb0 = cal0.model_points(frames[0].q)
rng = np.random.default_rng(7)
axis = rng.normal(size=3)
axis /= np.linalg.norm(axis)
direction = rng.normal(size=3)
direction /= np.linalg.norm(direction)


def perturbed(cm_off, deg_off):
    from scipy.spatial.transform import Rotation

    T = T_TRUE.copy()
    T[:3, :3] = Rotation.from_rotvec(math.radians(deg_off) * axis).as_matrix() @ T_TRUE[:3, :3]
    T[:3, 3] = T_TRUE[:3, 3] + 0.01 * cm_off * direction
    return T


ch10c["basin"] = []
for off_cm, off_deg in ((0.0, 0.0), (3.0, 5.0), (5.0, 10.0), (15.0, 25.0), (30.0, 45.0)):
    Ti = perturbed(off_cm, off_deg)
    ei = cm.pose_error(Ti, T_TRUE)
    rr = cm.icp_refine(K0, Rb0, Ti, cal0.config.icp)
    ef = cm.pose_error(rr.T, T_TRUE)
    ch10c["basin"].append(dict(init_cm=ei.translation_cm, init_deg=ei.rotation_deg, final_cm=ef.translation_cm,
                               final_deg=ef.rotation_deg, fitness=rr.fitness))
display(md_table(["start [cm / deg]", "after ICP [cm / deg]", "fitness", "within 1 cm / 1°"],
                 [[f"{b['init_cm']:.1f} / {b['init_deg']:.1f}", f"{b['final_cm']:.3f} / {b['final_deg']:.3f}",
                   b["fitness"], "yes" if b["final_cm"] <= 1 and b["final_deg"] <= 1 else "no"]
                  for b in ch10c["basin"]], digits=3))

# %% [markdown]
# ## 5. E1: the packaged experiment, and the targets
#
# `calibrate-camera` (spec-ch10 §3.2 E1) renders the three frames at each seeded camera pose,
# builds the T0 and T1 tables from an orientation set, reads T2's committed tables, and
# calibrates every pose with every tier. In test mode: 2 poses, a 15 × 2 grid over E1's
# azimuths with one render per cell, no robustness cases. Otherwise: the default (10 poses, the
# 144-cell grid with 3 renders per cell, the person and depth-noise robustness cases).

# %%
from dnnism_drake.cli import run_experiment

E1_TIERS = ["T0", "T1", "T2"] if (HAVE_T2 and T2_SOURCE == "committed") else ["T0", "T1"]
if TEST_MODE:
    E1_OVERRIDES = ["num_poses=2", "grid.azimuth_deg=[-70,-60,-50,-40,-30,-20,-10,0,10,20,30,40,50,60,70]",
                    "grid.elevation_deg=[12,26]", "grid.renders_per_cell=1", "grid.num_backgrounds=4", "robustness=[]",
                    f"tiers=[{','.join(E1_TIERS)}]", "t2_lookups=committed"]
else:
    E1_OVERRIDES = [f"tiers=[{','.join(E1_TIERS)}]", f"robustness_tiers=[{','.join(E1_TIERS)}]"]
t0 = time.perf_counter()
m, e1_results = run_experiment("calibrate-camera", out=OUT / "e1", overrides=E1_OVERRIDES, progress=False)
ch10c["e1_wall_s"] = time.perf_counter() - t0
ch10c["e1_overrides"] = E1_OVERRIDES
ch10c["e1"] = {t: {k: m[t][k] for k in ("first_guess_err_cm", "first_guess_err_deg", "icp_err_cm", "icp_err_deg",
                                        "poses_within_1cm_1deg", "poses_in_icp_basin", "first_guess_worse",
                                        "icp_fitness", "icp_inlier_rmse_m", "runtime_s", "vote_majority",
                                        "num_poses")}
               for t in E1_TIERS}
ch10c["e1_errors"] = m["errors"]
ch10c["e1_robustness"] = {case: {t: v["poses_within_1cm_1deg"] for t, v in d.items()}
                          for case, d in m.get("robustness", {}).items()}
display(Image(str(e1_results.path("errors.png"))))
display(Image(str(e1_results.path("overlay.png"))))
display(md_table(["tier", "poses", "first guess median [cm / deg]", "ICP median [cm / deg]", "ICP max [cm / deg]",
                  "≤ 1 cm & 1°", "in basin", "first guess worse", "max time [s]"],
                 [[t, v["num_poses"], f"{v['first_guess_err_cm']['median']:.2f} / {v['first_guess_err_deg']['median']:.2f}",
                   f"{v['icp_err_cm']['median']:.3f} / {v['icp_err_deg']['median']:.3f}",
                   f"{v['icp_err_cm']['max']:.3f} / {v['icp_err_deg']['max']:.3f}", v["poses_within_1cm_1deg"],
                   v["poses_in_icp_basin"], v["first_guess_worse"], v["runtime_s"]["max"]]
                  for t, v in ch10c["e1"].items()], digits=3))
print(f"E1 took {ch10c['e1_wall_s']:.1f} s; robustness (poses within 1 cm / 1°): {ch10c['e1_robustness']}")

# %% [markdown]
# **The targets.** They are those of the issue (spec-ch10 §3.2 E1); the dissertation says only
# that the ICP-registered model and the camera cloud overlap "almost perfectly" (Fig. 10.8).
# ICP within 1 cm and 1° and the first guess within the ICP basin (5 cm, 10°) in ≥ 90 % of the
# poses, for T0 and T2; the first guess measurably worse than ICP; one calibration ≤ 10 s. The
# detector's IoU ≥ 0.5 is the usual detection criterion (PASCAL VOC), not a number of the
# dissertation. T1 is reported only.

# %%
def verdict(ok):
    return "–" if ok is None else ("yes" if ok else "NO")


where_e1 = f"E1, {ch10c['e1'][E1_TIERS[0]]['num_poses']} poses" + (" (test mode)" if TEST_MODE else "")
rows = [["(10.5) back-projection of the true base pixel at the true depth", "= p_b^c to rounding",
         ch10c["backproj_residual_m"], verdict(ch10c["backproj_residual_m"] < 1e-12), "section 2"],
        ["LT_z scale law: max |ẑ − z|/z (T0 tables)", "≤ 5 %", ch10c["scale_law_max_z_rel_err"],
         verdict(ch10c["scale_law_max_z_rel_err"] <= 0.05), "section 2, 3 distances"]]
for t, v in ch10c["icp"].items():
    rows += [[f"{t}: ICP error, pose 0 [cm / deg]", "≤ 1 / ≤ 1", f"{v['icp_err_cm']:.3f} / {v['icp_err_deg']:.3f}",
              verdict(v["icp_err_cm"] <= 1 and v["icp_err_deg"] <= 1), "section 4"],
             [f"{t}: first guess, pose 0 [cm / deg]", "≤ 5 / ≤ 10 (basin)",
              f"{v['first_guess_err_cm']:.2f} / {v['first_guess_err_deg']:.2f}", verdict(v["in_basin"]), "section 4"],
             [f"{t}: ICP better than the first guess", "both errors", "",
              verdict(v["icp_err_cm"] < v["first_guess_err_cm"] and v["icp_err_deg"] < v["first_guess_err_deg"]),
              "section 4"]]
if HAVE_T2:
    rows.append(["T2: detector IoU with the oracle box (min of 3 frames)", "≥ 0.5", min(ch10c["det_iou_T2"]),
                 verdict(min(ch10c["det_iou_T2"]) >= 0.5), "section 2"])
for t, v in ch10c["e1"].items():
    n = v["num_poses"]
    need = math.ceil(0.9 * n)
    target = t != "T1"
    rows += [[f"{t}: poses with ICP ≤ 1 cm and ≤ 1°", f"≥ {need} of {n}" if target else "reported",
              v["poses_within_1cm_1deg"], verdict(v["poses_within_1cm_1deg"] >= need) if target else "–", where_e1],
             [f"{t}: first guess in the ICP basin", f"≥ {need} of {n}" if target else "reported",
              v["poses_in_icp_basin"], verdict(v["poses_in_icp_basin"] >= need) if target else "–", where_e1],
             [f"{t}: first guess worse than ICP", f"{n} of {n}", v["first_guess_worse"],
              verdict(v["first_guess_worse"] == n) if target else "–", where_e1],
             [f"{t}: max calibration time [s]", "≤ 10 s", v["runtime_s"]["max"],
              verdict(v["runtime_s"]["max"] <= 10.0), where_e1]]
ch10c["summary"] = {r[0]: {"target": r[1], "value": r[2], "met": r[3], "measured_on": r[4]} for r in rows}
ch10c["notebook_wall_s"] = time.perf_counter() - T_START
display(md_table(["figure", "target", "ours", "met", "measured on"], rows, digits=3))
print(f"notebook wall time {ch10c['notebook_wall_s']:.1f} s")
