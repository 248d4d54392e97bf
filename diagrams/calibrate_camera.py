"""``calibrate-camera``: experiment E1 of spec-ch10 §3.2, the markerless HE calibration (§10.2, Fig. 10.8).

The Panda stands at the world origin on a floor (the E1 scene,
:class:`~dnnism_drake.vision.calibration_data.CalibrationScene`, 640x480, ``fx = fy = 525``).
For each of ``num_poses`` seeded camera poses (horizontal distance 1.8-2.8 m, height 0.9-1.5 m,
azimuth +-60°; or the one pose of ``camera.pose``) the robot visits the three calibration
configurations ``q_hc,i`` and one RGB-D frame is rendered at each. Every tier of spec §5.4
(:func:`~dnnism_drake.vision.calibration.calibration_tier`) then calibrates from those frames:

* **T0** oracle: the box of the label image's robot pixels, the identity encoder on the mask;
* **T1** classical/linear: the depth-foreground box (empty-scene depth minus depth), a PCA
  encoder (L = 128) on the masked colour crop;
* **T2** the project's CNNs: the YOLO-style detector and the CDA encoder from the committed
  weights (:mod:`~dnnism_drake.vision.calibration_nets`).

The lookup tables of T0 and T1 come from orientation sets rendered at the start (``grid``).
T2 runs as shipped, with the committed tables (10 renders per cell), and, with ``t2_lookups:
both``, once more as ``T2_rebuilt`` with tables from the same sets as T0's, so that T2_rebuilt
against T0 isolates the networks' share of the error. ICP (open3d point-to-plane, coarse to fine) refines
each first guess against the twin at the measured ``q``.

Acceptance (issue 13, spec E1): ICP within 1 cm and 1° in >= 9 of 10 poses for T0 and T2; the
first guess in the ICP basin (<= 5 cm, <= 10°) in >= 9 of 10; the first guess measurably worse
than ICP. Robustness (``robustness``): the ICP success rate with a person standing in the
scene, and with the Kinect-like depth noise of part 1.

Metrics, per tier ``T0`` / ``T1`` / ``T2`` (a dict each): ``first_guess_err_cm``,
``first_guess_err_deg``, ``icp_err_cm``, ``icp_err_deg`` (each ``{"median", "max"}``),
``poses_within_1cm_1deg``, ``poses_in_icp_basin``, ``icp_fitness`` (median), ``runtime_s``
(median and max of one whole calibration, excluding the offline lookup build),
``first_guess_worse`` (poses whose first guess is worse than ICP in both translation and
rotation), ``box_iou_vs_label`` (the detector's boxes against the label image's, median and
min), ``vote_majority`` (poses whose vote found >= 2 agreeing frames), ``num_poses``; per robustness case ``robustness.<case>.<tier>`` the same figures;
``first_guess_err_cm_height_key`` / ``first_guess_err_cm_depth_key`` (the first guess's
translation error with each LT_z key, :attr:`~dnnism_drake.vision.calibration_math.PositionGuessConfig.lookup_key`);
``network_share`` (T2_rebuilt's, or T2's, median first-guess errors over T0's; ``network_share_from`` says which), ``lookup_build_s``,
``render_s``, ``wall_time_s``. Files: ``overlay.png`` (Fig. 10.8: depth points blue, robot
points green, first-guess model orange, ICP model red), ``errors.png``, ``poses.npz``.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import sys
import time

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.vision import calibration_math as cm
from dnnism_drake.vision.calibration_data import (CalibrationScene, CalibrationSceneConfig, OrientationGridConfig,
                                                  render_orientation_set)
from dnnism_drake.vision.calibration_pipeline import CalibrationFrame, MarkerlessCalibrator

#: Value of the ``duration`` property (the registry's contract: every config has a duration > 0).
ONE_SHOT_DURATION = 1.0
ROBUSTNESS_CASES = ("person", "depth_noise")


@dataclasses.dataclass
class CameraPoseConfig:
    """A user-given camera pose (``--set camera.pose=[...]``).

    Attributes:
        pose: ``[]`` (the seeded E1 poses), ``[x, y, z]`` (the camera position in world, m,
            aiming at the scene's ``look_at``) or ``[x, y, z, tx, ty, tz]`` (position and the
            world point it aims at). The camera is upright (image "up" = world +z), as the
            lookup grid assumes.
    """

    pose: list[float] = dataclasses.field(default_factory=list)

    def validate(self) -> None:
        if len(self.pose) not in (0, 3, 6) or not all(math.isfinite(float(v)) for v in self.pose):
            raise ConfigError(f"camera.pose={self.pose!r} must be [] (seeded E1 poses), [x, y, z] or "
                              "[x, y, z, tx, ty, tz] (finite, m, world frame)")


@dataclasses.dataclass
class CalibrateCameraConfig:
    """Config of ``calibrate-camera`` (spec-ch10 §3.2 E1).

    Attributes:
        scene: the E1 scene (640x480, the ``q_hc,i``, the camera ranges).
        num_poses: the number of seeded camera poses (E1: 10).
        seed: seed of the camera poses (pose ``k`` from ``default_rng([seed, k])``).
        camera: a user-given camera pose instead of the seeded ones.
        tiers: the tiers to run (spec §5.4: T0, T1, T2).
        grid: the orientation grid of the lookup tables. [NOT GIVEN] renders per cell: 3 here
            (the dissertation's 10 images per part are the CDA's training set; for the mean
            latent of a cell 3 suffice and the build stays ~2.5 min).
        t2_lookups: "committed" (T2 with the tables shipped with the weights, as
            ``calibration_tier("T2")`` runs), "rebuild" (T2's tables from this run's orientation
            sets, like T0's and T1's) or "both" (T2 committed, plus ``T2_rebuilt``: T2_rebuilt vs
            T0 is then the networks' share alone).
        calibration: the pipeline's parameters (lookups, vote, ICP, basin).
        robustness: the robustness cases to run: "person" (a person standing 0.96 m beside the
            robot) and "depth_noise" (the Kinect v1 model of part 1 on every frame).
        robustness_tiers: the tiers the robustness cases run with.
        depth_noise_seed: seed of the depth noise (frame k of pose p uses ``[seed, 3 p + k]``).
        overlay_pose: the pose drawn in ``overlay.png``.
        overlay_tier: the tier drawn there ("" = T2 if run, else the first tier).
    """

    scene: CalibrationSceneConfig = dataclasses.field(default_factory=CalibrationSceneConfig)
    num_poses: int = 10
    seed: int = 0
    camera: CameraPoseConfig = dataclasses.field(default_factory=CameraPoseConfig)
    tiers: list[str] = dataclasses.field(default_factory=lambda: ["T0", "T1", "T2"])
    grid: OrientationGridConfig = dataclasses.field(default_factory=lambda: OrientationGridConfig(renders_per_cell=3))
    t2_lookups: str = "both"
    calibration: cm.HandEyeCalibrationConfig = dataclasses.field(default_factory=cm.HandEyeCalibrationConfig)
    robustness: list[str] = dataclasses.field(default_factory=lambda: ["person", "depth_noise"])
    robustness_tiers: list[str] = dataclasses.field(default_factory=lambda: ["T0", "T1", "T2"])
    depth_noise_seed: int = 0
    overlay_pose: int = 0
    overlay_tier: str = ""

    @property
    def duration(self) -> float:
        """No simulated time (a one-shot calibration): a read-only constant that only satisfies
        the registry's "duration > 0" contract."""
        return ONE_SHOT_DURATION

    def validate(self) -> None:
        from dnnism_drake.vision.calibration import TIERS

        w = "CalibrateCameraConfig"
        self.scene.validate()
        self.camera.validate()
        self.grid.validate()
        self.calibration.validate()
        if not isinstance(self.num_poses, int) or isinstance(self.num_poses, bool) or self.num_poses < 1:
            raise ConfigError(f"{w}.num_poses={self.num_poses!r} must be an integer >= 1")
        for name in ("tiers", "robustness_tiers"):
            bad = [t for t in getattr(self, name) if t not in TIERS]
            if bad:
                raise ConfigError(f"{w}.{name}={getattr(self, name)!r}: {bad} not in {list(TIERS)}")
        if not self.tiers:
            raise ConfigError(f"{w}.tiers is empty; choose from {list(TIERS)}")
        bad = [c for c in self.robustness if c not in ROBUSTNESS_CASES]
        if bad:
            raise ConfigError(f"{w}.robustness={self.robustness!r}: {bad} not in {list(ROBUSTNESS_CASES)}")
        if self.t2_lookups not in ("rebuild", "committed", "both"):
            raise ConfigError(f"{w}.t2_lookups={self.t2_lookups!r} must be 'committed', 'rebuild' or 'both'")
        if self.overlay_tier not in ("",) + TIERS:
            raise ConfigError(f"{w}.overlay_tier={self.overlay_tier!r} must be '' or one of {list(TIERS)}")
        if not isinstance(self.overlay_pose, int) or self.overlay_pose < 0:
            raise ConfigError(f"{w}.overlay_pose={self.overlay_pose!r} must be an integer >= 0")


def camera_poses(config: CalibrateCameraConfig) -> list:
    """The ``(position, look_at)`` of every camera pose of the run (world, m)."""
    p = [float(v) for v in config.camera.pose]
    if len(p) == 3:
        return [(np.array(p), np.asarray(config.scene.look_at, float))]
    if len(p) == 6:
        return [(np.array(p[:3]), np.array(p[3:]))]
    return [config.scene.sample_camera_pose(np.random.default_rng([config.seed, k])) for k in range(config.num_poses)]


def render_frames(scene: CalibrationScene, position, look_at, *, noise=None, noise_index: int = 0):
    """One :class:`CalibrationFrame` per ``q_hc,i`` at the camera pose, and the true ``T_b^c``."""
    from dnnism_drake.vision.perception_math import kinect_noise

    frames, T_true = [], None
    for i, q in enumerate(scene.config.q_hc):
        s = scene.render(q, position, look_at, empty_depth=scene.empty_sensor is not None)
        depth = s["depth"] if noise is None else kinect_noise(s["depth"], noise, noise_index + i)
        frames.append(CalibrationFrame(rgb=s["rgb"], depth=depth, q=np.asarray(q, float), label=s["label"],
                                       empty_depth=s.get("empty_depth")))
        T_true = s["X_CB"]
    return frames, T_true


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "max": float(np.max(v))}


def tier_metrics(rows: list, config: CalibrateCameraConfig) -> dict:
    """The per-tier figures of the module docstring from the per-pose rows."""
    c = config.calibration
    fg_cm = [r["first_guess_err_cm"] for r in rows]
    fg_deg = [r["first_guess_err_deg"] for r in rows]
    ic_cm = [r["icp_err_cm"] for r in rows]
    ic_deg = [r["icp_err_deg"] for r in rows]
    return {
        "first_guess_err_cm": _stats(fg_cm), "first_guess_err_deg": _stats(fg_deg),
        "icp_err_cm": _stats(ic_cm), "icp_err_deg": _stats(ic_deg),
        "poses_within_1cm_1deg": int(sum(a <= 1.0 and b <= 1.0 for a, b in zip(ic_cm, ic_deg))),
        "poses_in_icp_basin": int(sum(a <= c.basin_translation_cm and b <= c.basin_rotation_deg
                                      for a, b in zip(fg_cm, fg_deg))),
        "first_guess_worse": int(sum(a > x and b > y for a, b, x, y in zip(fg_cm, fg_deg, ic_cm, ic_deg))),
        "icp_fitness": float(np.median([r["icp_fitness"] for r in rows])),
        "icp_inlier_rmse_m": float(np.nanmedian([r["icp_inlier_rmse_m"] for r in rows]))
        if any(math.isfinite(r["icp_inlier_rmse_m"]) for r in rows) else math.nan,
        "icp_converged": int(sum(r["result"] is not None and r["result"].converged for r in rows)),
        "runtime_s": _stats([r["runtime_s"] for r in rows]),
        "vote_majority": int(sum(r["vote_majority"] for r in rows)),
        "box_iou_vs_label": {"median": float(np.median([v for r in rows for v in r["box_iou"]] or [math.nan])),
                             "min": float(np.min([v for r in rows for v in r["box_iou"]] or [math.nan]))},
        "num_poses": len(rows),
    }


def _true_boxes(frames, robot_labels) -> list:
    from dnnism_drake.vision.calibration_data import bbox_from_mask

    return [bbox_from_mask(np.isin(f.label, robot_labels)) for f in frames]


def _calibrate_all(cal, cases: list, progress_bar=None, true_boxes=None) -> list:
    """Calibrates every case; ``true_boxes`` (one list of label-image boxes per case) gives the
    detector's IoU."""
    from dnnism_drake.vision.calibration_data import box_iou

    rows = []
    for k, (frames, T_true) in enumerate(cases):
        try:
            r = cal.calibrate(frames)
        except ConfigError as e:  # e.g. the detector found no robot: a failed pose, not a crash
            rows.append(dict(first_guess_err_cm=math.inf, first_guess_err_deg=math.inf, icp_err_cm=math.inf,
                             icp_err_deg=math.inf, icp_fitness=0.0, icp_inlier_rmse_m=math.nan, runtime_s=math.nan,
                             vote_majority=False, error=str(e), result=None, box_iou=[]))
            continue
        e0, e1 = cm.pose_error(r.T_first_guess, T_true), cm.pose_error(r.T_bc, T_true)
        ious = []
        if true_boxes is not None:
            for est, tb in zip(r.frames, true_boxes[k]):
                ious.append(0.0 if (est is None or tb is None) else box_iou(est.box, tb))
        rows.append(dict(box_iou=ious, first_guess_err_cm=e0.translation_cm, first_guess_err_deg=e0.rotation_deg,
                         icp_err_cm=e1.translation_cm, icp_err_deg=e1.rotation_deg,
                         icp_fitness=r.fitness if r.converged else 0.0,
                         icp_inlier_rmse_m=r.inlier_rmse_m, runtime_s=r.runtime["total_s"],
                         vote_majority=bool(r.vote.majority), error="", result=r))
        if progress_bar is not None:
            progress_bar.update(1)
    return rows


def plot_overlay(cal, frames, result, T_true, title: str):
    """Fig. 10.8: the camera cloud (blue), its robot points (green), the twin at the first guess
    (orange) and at the ICP result (red), in the image plane and seen from above (camera frame)."""
    from dnnism_drake.analysis.plots import figure_grid, finish
    from dnnism_drake.vision import camera_math

    i = max(result.icp_frame, 0)
    f = frames[i]
    fx, fy, cx, cy = cal.intrinsics
    K_all = camera_math.depth_to_points(f.depth, fx, fy, cx, cy, z_min=0.3, z_max=6.0)
    box = result.frames[i].box
    K_rob = cal.scene_points(f, box)
    # robot points = box points near the ICP-registered model (what ICP matched)
    Rb = cal.model_points(f.q)
    P_fg = Rb @ result.T_first_guess[:3, :3].T + result.T_first_guess[:3, 3]
    P_icp = Rb @ result.T_bc[:3, :3].T + result.T_bc[:3, 3]
    from scipy.spatial import cKDTree

    d, _ = cKDTree(P_icp).query(K_rob, k=1)
    K_rob = K_rob[d < 0.01]
    rng = np.random.default_rng(0)

    def sub(P, n):
        return P if len(P) <= n else P[rng.choice(len(P), n, replace=False)]

    fig, (ax_img, ax_top) = figure_grid(1, 2, sharex=False, width=11.0, row_height=4.6, title=title)
    ax_img.imshow(f.rgb)
    for P, col, lab in ((P_fg, "tab:orange", "model at the first guess"), (P_icp, "red", "model after ICP")):
        uv = camera_math.project_points(sub(P, 3000), fx, fy, cx, cy)
        ax_img.plot(uv[:, 0], uv[:, 1], ".", ms=0.8, color=col, label=lab)
    ax_img.plot([box[0], box[2], box[2], box[0], box[0]], [box[1], box[1], box[3], box[3], box[1]], "-",
                color="yellow", lw=1.0, label="detector box")
    ax_img.set_xlim(0, f.rgb.shape[1])
    ax_img.set_ylim(f.rgb.shape[0], 0)
    ax_img.set_title("image plane")
    ax_img.legend(loc="lower left", fontsize=7, markerscale=10)
    for P, col, lab, ms in ((sub(K_all, 20000), "tab:blue", "depth points K^c", 0.3),
                            (sub(K_rob, 4000), "tab:green", "robot points", 0.6),
                            (sub(P_fg, 2500), "tab:orange", "3D model, first guess", 0.5),
                            (sub(P_icp, 2500), "red", "3D model, ICP", 0.5)):
        ax_top.plot(P[:, 0], P[:, 2], ".", ms=ms, color=col, label=lab)
    c = np.mean(P_icp, axis=0)
    ax_top.set_xlim(c[0] - 0.7, c[0] + 0.7)
    ax_top.set_ylim(c[2] - 0.7, c[2] + 0.7)
    ax_top.set_xlabel("x_c [m]")
    ax_top.set_ylabel("z_c (depth) [m]")
    ax_top.set_title("camera frame, seen from above")
    ax_top.set_aspect("equal", adjustable="box")
    ax_top.legend(loc="upper right", fontsize=7, markerscale=10)
    return finish(fig, [ax_img, ax_top], legend=False)


def plot_errors(per_tier: dict, config: CalibrateCameraConfig):
    from dnnism_drake.analysis.plots import COLORS, figure_grid, finish

    fig, (ax_t, ax_r) = figure_grid(1, 2, width=10.0, row_height=3.8,
                                    title="calibrate-camera (E1): first guess (open) and ICP (filled) per pose")
    for k, (tier, rows) in enumerate(per_tier.items()):
        x = np.arange(len(rows)) + 0.12 * (k - 1)
        col = COLORS[k % len(COLORS)]
        for ax, key0, key1 in ((ax_t, "first_guess_err_cm", "icp_err_cm"), (ax_r, "first_guess_err_deg", "icp_err_deg")):
            ax.plot(x, [r[key0] for r in rows], "o", mfc="none", color=col, label=f"{tier} first guess")
            ax.plot(x, [r[key1] for r in rows], "o", color=col, label=f"{tier} ICP")
    c = config.calibration
    for ax, basin, ok, unit in ((ax_t, c.basin_translation_cm, 1.0, "cm"), (ax_r, c.basin_rotation_deg, 1.0, "deg")):
        ax.axhline(basin, color="0.5", ls="--", lw=0.8, label=f"ICP basin ({basin:g} {unit})")
        ax.axhline(ok, color="0.3", ls=":", lw=0.8, label=f"target ({ok:g} {unit})")
        ax.set_yscale("log")
        ax.set_xlabel("camera pose")
    ax_t.set_ylabel("translation error [cm]")
    ax_r.set_ylabel("rotation error [deg]")
    ax_r.legend(fontsize=7, ncol=2, frameon=False)
    return finish(fig, [ax_t, ax_r], legend=False)


def run(config: CalibrateCameraConfig, results, progress: bool = True) -> dict:
    """Renders the frames and the orientation sets, calibrates every pose with every tier."""
    from tqdm import tqdm

    from dnnism_drake.vision.calibration import calibration_tier
    from dnnism_drake.vision.perception_math import KinectNoiseConfig

    t_start = time.perf_counter()
    config.validate()
    scene = CalibrationScene(config.scene)
    poses = camera_poses(config)
    t0 = time.perf_counter()
    base_cases = [render_frames(scene, p, t) for p, t in poses]
    extra = {}
    if "person" in config.robustness:
        pscene = CalibrationScene(dataclasses.replace(config.scene, person=True))
        extra["person"] = [render_frames(pscene, p, t) for p, t in poses]
    if "depth_noise" in config.robustness:
        noise = KinectNoiseConfig(enabled=True, seed=int(config.depth_noise_seed))
        extra["depth_noise"] = [render_frames(scene, p, t, noise=noise, noise_index=3 * k)
                                for k, (p, t) in enumerate(poses)]
    render_s = time.perf_counter() - t0

    need_sets = any(t in ("T0", "T1") for t in config.tiers + config.robustness_tiers) or (
        "T2" in config.tiers and config.t2_lookups in ("rebuild", "both"))
    t0 = time.perf_counter()
    sets = None
    if need_sets:
        n = len(config.scene.q_hc) * config.grid.num_cells * config.grid.renders_per_cell
        bar = tqdm(total=n, desc="calibrate-camera: lookup renders", unit="render", file=sys.stderr,
                   disable=not progress, mininterval=0.5)
        sets = []
        for i, q in enumerate(config.scene.q_hc):
            sets.append(render_orientation_set(scene, config.grid, q, q_index=i,
                                               crop_size=config.calibration.encoder.crop_size_px,
                                               crop_margin=config.calibration.encoder.crop_margin,
                                               mask_size=config.calibration.mask_crop_px,
                                               progress=lambda *_: bar.update(1)))
        bar.close()
    lookup_render_s = time.perf_counter() - t0

    tiers = list(dict.fromkeys(config.tiers + [t for t in config.robustness_tiers if config.robustness]))
    cals, build_s = {}, {}
    for tier in tiers:
        t0 = time.perf_counter()
        use_sets = sets if (tier != "T2" or config.t2_lookups == "rebuild") else None
        cals[tier] = calibration_tier(tier, sets=use_sets, robot_labels=scene.robot_labels, config=config.calibration,
                                      intrinsics=scene.render_intrinsics())
        build_s[tier] = time.perf_counter() - t0
    if "T2" in config.tiers and config.t2_lookups == "both":
        t0 = time.perf_counter()
        cals["T2_rebuilt"] = calibration_tier("T2", sets=sets, config=config.calibration,
                                              intrinsics=scene.render_intrinsics())
        build_s["T2_rebuilt"] = time.perf_counter() - t0

    n_cal = len(poses) * (len(config.tiers) + len(config.robustness) * len(config.robustness_tiers))
    bar = tqdm(total=n_cal, desc="calibrate-camera: calibrations", unit="pose", file=sys.stderr,
               disable=not progress, mininterval=0.5)
    lab = scene.robot_labels
    boxes = [_true_boxes(frames, lab) for frames, _ in base_cases]     # once, not per tier
    extra_boxes = {case: [_true_boxes(frames, lab) for frames, _ in cases] for case, cases in extra.items()}
    main_tiers = config.tiers + (["T2_rebuilt"] if "T2_rebuilt" in cals else [])
    bar.total += len(poses) * (len(main_tiers) - len(config.tiers))
    per_tier = {tier: _calibrate_all(cals[tier], base_cases, bar, boxes) for tier in main_tiers}
    robust = {case: {tier: _calibrate_all(cals[tier], extra[case], bar, extra_boxes[case])
                     for tier in config.robustness_tiers} for case in config.robustness}
    bar.close()

    metrics = {tier: tier_metrics(rows, config) for tier, rows in per_tier.items()}
    # the other position keys of LT_z (the dissertation's RGB-only "height" reading vs the RGB-D
    # "depth" one), first guesses only: same detector, encoder, lookups and vote
    for tier in main_tiers:
        cal = cals[tier]
        for key in ("height", "depth"):
            alt_cfg = dataclasses.replace(config.calibration,
                                          position=dataclasses.replace(config.calibration.position, lookup_key=key))
            alt = MarkerlessCalibrator(cal.detector, cal.encoder, cal.lookups, cal.intrinsics, twin=cal.twin,
                                       link_transforms=cal.link_transforms, encoder_input=cal.encoder_input,
                                       config=alt_cfg, crop_size=cal.crop_size)
            errs = []
            for frames, T_true in base_cases:
                try:
                    errs.append(cm.pose_error(alt.first_guess(frames)[0], T_true).translation_cm)
                except ConfigError:
                    errs.append(math.inf)
            metrics[tier][f"first_guess_err_cm_{key}_key"] = _stats(errs)
    metrics["robustness"] = {case: {tier: tier_metrics(rows, config) for tier, rows in d.items()}
                             for case, d in robust.items()}
    t2 = "T2_rebuilt" if "T2_rebuilt" in metrics else "T2"
    if "T0" in metrics and t2 in metrics:
        m0, m2 = metrics["T0"], metrics[t2]
        metrics["network_share_from"] = t2
        metrics["network_share"] = {
            "first_guess_err_cm_ratio": m2["first_guess_err_cm"]["median"] / max(m0["first_guess_err_cm"]["median"], 1e-9),
            "first_guess_err_deg_ratio": m2["first_guess_err_deg"]["median"] / max(m0["first_guess_err_deg"]["median"],
                                                                                    1e-9)}
    metrics["lookup_build_s"] = lookup_render_s + sum(build_s.values())
    metrics["lookup_render_s"] = lookup_render_s
    metrics["tier_build_s"] = build_s
    metrics["render_s"] = render_s
    metrics["camera_poses"] = [np.concatenate([p, t]).tolist() for p, t in poses]
    metrics["errors"] = {tier: [r["error"] for r in rows if r["error"]] for tier, rows in per_tier.items()}

    series = {}
    for tier, rows in per_tier.items():
        for key in ("first_guess_err_cm", "first_guess_err_deg", "icp_err_cm", "icp_err_deg", "icp_fitness",
                    "runtime_s"):
            series[f"{tier}_{key}"] = np.array([r[key] for r in rows], float)
        series[f"{tier}_T_bc"] = np.array([r["result"].T_bc if r["result"] is not None else np.full((4, 4), np.nan)
                                           for r in rows])
    series["T_true"] = np.array([T for _, T in base_cases])
    results.save_timeseries("poses", **series)
    results.save_figure(plot_errors(per_tier, config), "errors")
    tier = config.overlay_tier or ("T2" if "T2" in per_tier else config.tiers[0])
    if tier in per_tier:
        k = min(config.overlay_pose, len(poses) - 1)
        r = per_tier[tier][k]["result"]
        if r is not None:
            e = cm.pose_error(r.T_bc, base_cases[k][1])
            results.save_figure(plot_overlay(cals[tier], base_cases[k][0], r, base_cases[k][1],
                                             f"calibrate-camera, Fig. 10.8 ({tier}, pose {k}): ICP error "
                                             f"{e.translation_cm:.2f} cm / {e.rotation_deg:.2f} deg"), "overlay")
    metrics["wall_time_s"] = time.perf_counter() - t_start
    return metrics


def summarize(m: dict) -> list:
    rows = []
    for tier in ("T0", "T1", "T2", "T2_rebuilt"):
        if tier not in m:
            continue
        t = m[tier]
        n = t["num_poses"]
        need = math.ceil(0.9 * n)
        target = tier in ("T0", "T2")
        rows.append(summary_row(f"{tier}: poses with ICP <= 1 cm and <= 1 deg", t["poses_within_1cm_1deg"],
                                f">= {need} of {n}" if target else f"reported (of {n})",
                                (t["poses_within_1cm_1deg"] >= need) if target else None))
        rows.append(summary_row(f"{tier}: first guess in the ICP basin (<= 5 cm, 10 deg)", t["poses_in_icp_basin"],
                                f">= {need} of {n}" if target else f"reported (of {n})",
                                (t["poses_in_icp_basin"] >= need) if target else None))
        rows.append(summary_row(f"{tier}: first guess worse than ICP", t["first_guess_worse"], f"{n} of {n}",
                                t["first_guess_worse"] == n))
        rows.append(summary_row(f"{tier}: median ICP error [cm / deg]", t["icp_err_cm"]["median"],
                                f"{t['icp_err_deg']['median']:.3f} deg"))
        rows.append(summary_row(f"{tier}: max calibration time [s]", t["runtime_s"]["max"], at_most=10.0))
    for case, d in m.get("robustness", {}).items():
        for tier, t in d.items():
            rows.append(summary_row(f"{case}: {tier} ICP success (1 cm, 1 deg)", t["poses_within_1cm_1deg"],
                                    f"reported (of {t['num_poses']})"))
    return rows


EXPERIMENT = Experiment(
    name="calibrate-camera",
    summary="§10.2 / Fig. 10.8 / spec-ch10 E1: markerless camera-to-robot calibration (detector box -> LT_z, "
            "encoder -> LT_R with voting, ICP on the twin) over 10 seeded camera poses, tiers T0 oracle, T1 "
            "classical, T2 the project's CNNs; robustness with a person and with depth noise",
    config_type=CalibrateCameraConfig,
    run=run,
    summarize=summarize,
)
