"""The markerless camera-to-robot (HE) calibration of Fig. 10.1 as one pipeline (pure numpy/open3d).

No pydrake: the pieces of :mod:`~dnnism_drake.vision.calibration_math` put together, usable on
real images as well as on renders. The Drake blocks are in :mod:`~dnnism_drake.vision.calibration`.

For each calibration configuration ``q_hc,i`` (§10.2.2) the robot is held still and one RGB-D
frame is taken (:class:`CalibrationFrame`). Then (Fig. 10.1, spec-ch10 §2.2):

1. **Detector** (YOLOv3's role; any :class:`~dnnism_drake.vision.calibration_data.RobotDetector`):
   the robot's box ``b_i`` in frame ``i``.
2. **Encoder** (the CDA's role; any :class:`~dnnism_drake.vision.calibration_math.Encoder`): the
   crop of ``b_i`` (:func:`~dnnism_drake.vision.calibration_math.crop_box`) -> ``z_i``.
3. **Lookups** (:class:`ConfigurationLookup`, one per ``q_hc,i``): (10.6) the nearest latent of
   LT_R gives the cell ``j_i`` and (10.7) ``R̂_i``; LT_z gives ``ẑ_i`` and (10.5) ``p̂_i``.
4. **Voting** (Fig. 10.5, :func:`~dnnism_drake.vision.calibration_math.vote_rotations`): ``R̂``
   from the ``R̂_i`` that agree; ``p̂`` = the mean of the same frames' ``p̂_i`` (the base is
   fixed, so every frame estimates the same ``T_b^c``) [UNSURE: the dissertation votes on the
   orientation only].
5. **ICP** (§10.2.3, :func:`~dnnism_drake.vision.calibration_math.icp_refine`): from
   ``T̂ = [R̂ p̂; 0 1]``, the twin's surface points ``R^b(q_i)`` onto the depth points inside the
   (dilated) box of frame ``i``.

The result (:class:`CalibrationResult`) is ``T_b^c`` of (10.4) (the base in the camera frame),
its inverse ``X_BC`` (the camera in the base frame, what part 1's perception takes), the first
guess, the per-frame estimates, the vote and the ICP figures.

The lookup tables are built offline (:func:`build_lookup`) from an orientation set rendered
for that configuration (:func:`~dnnism_drake.vision.calibration_data.render_orientation_set`)
and the encoder; :func:`save_lookups` / :func:`load_lookups` store them (small: the latents of
k cells, the LT_z entries).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Optional

import numpy as np

from dnnism_drake.errors import ConfigError, as_matrix, check_positive
from dnnism_drake.vision import calibration_math as cm
from dnnism_drake.vision import camera_math

__all__ = ["ENCODER_INPUTS", "CalibrationFrame", "ConfigurationLookup", "build_lookup", "save_lookups",
           "load_lookups", "FrameEstimate", "CalibrationResult", "MarkerlessCalibrator", "lookup_latents"]

#: What an encoder reads from a frame: ``"rgb"`` the crop of the colour image (the CDA, which
#: removes the background itself), ``"masked_rgb"`` the colour crop with the detector's
#: non-robot pixels zeroed (T1's PCA: a linear map cannot denoise), ``"mask"`` the crop of the
#: robot mask (T0's identity encoder).
ENCODER_INPUTS = ("rgb", "masked_rgb", "mask")


@dataclasses.dataclass
class CalibrationFrame:
    """One frame of the calibration: the robot held at ``q`` (rad), its colour image ``rgb``
    (H, W, 3) uint8, ``depth`` (H, W) m (0/inf/NaN invalid), and for the T0 oracle the render
    ``label`` image; ``empty_depth`` is the robot-free depth for the T1 detector (optional: the
    detector may hold it)."""

    rgb: np.ndarray
    depth: np.ndarray
    q: np.ndarray
    label: Optional[np.ndarray] = None
    empty_depth: Optional[np.ndarray] = None


# =============================================================================== lookups
@dataclasses.dataclass(eq=False)
class ConfigurationLookup:
    """The two lookup tables of one calibration configuration ``q_hc,i``: ``LT_R``
    (:class:`~dnnism_drake.vision.calibration_math.OrientationLookupTable`; its angles are of
    ``R_b^v``, the ray frame, when ``ray_correction``) and ``LT_z``
    (:class:`~dnnism_drake.vision.calibration_math.DepthLookupTable` with the cells)."""

    q: np.ndarray
    orientation: cm.OrientationLookupTable
    depth: cm.DepthLookupTable
    ray_correction: bool = True
    cells_deg: Optional[np.ndarray] = None
    """``(k, 2)`` the (azimuth, elevation) in deg of each LT_R row (the grid it was built on)."""


def lookup_latents(encoder, data: dict, encoder_input: str, *, crop_size: Optional[int] = None) -> np.ndarray:
    """The latents ``(N, L)`` of an orientation set's crops for ``encoder_input``: ``"rgb"`` the
    ``input`` crops, ``"masked_rgb"`` the robot-only ``target`` crops, ``"mask"`` the mask crops;
    resized to ``crop_size`` if given (e.g. a 64-px PCA on 128-px crops)."""
    if encoder_input not in ENCODER_INPUTS:
        raise ConfigError(f"encoder_input={encoder_input!r} must be one of {ENCODER_INPUTS}")
    X = {"rgb": data["input"], "masked_rgb": data["target"], "mask": data["mask"]}[encoder_input]
    if crop_size is not None and X.shape[1] != crop_size:
        import cv2

        X = np.stack([cv2.resize(x, (crop_size, crop_size), interpolation=cv2.INTER_AREA) for x in X])
    if hasattr(encoder, "encode_batch"):
        return np.asarray(encoder.encode_batch(X), dtype=float)
    return np.stack([np.asarray(encoder.encode(x), dtype=float) for x in X])


def build_lookup(data: dict, latents, *, convention: str = "xyz", ray_correction: bool = True,
                 reference_point: str = "bottom_center") -> ConfigurationLookup:
    """Builds the tables of one configuration from its orientation set (the output of
    :func:`~dnnism_drake.vision.calibration_data.render_orientation_set`) and the encoder's
    latents of its crops (:func:`lookup_latents`).

    * LT_R (Table 10.1): ``z_j`` = the mean latent of cell ``j`` [UNSURE, spec §2.2.2]; its
      Euler triple = the chordal mean of the renders' true ``R_b^v = (R_c^v)^T R_b^c``
      (:func:`~dnnism_drake.vision.calibration_math.ray_rotation` of each render's box), or of
      ``R_b^c`` without ray correction, in ``convention``.
    * LT_z: every render's box, the depth of the true base origin and the pixel offset of its
      projection from the box reference pixel, with the render's cell.
    """
    fx, fy, cx, cy = (float(v) for v in np.asarray(data["intrinsics"]).reshape(4))
    boxes = np.asarray(data["bbox"], dtype=float)
    X_CB = np.asarray(data["X_CB"], dtype=float)
    cells = np.asarray(data["cell_index"], dtype=np.int64)
    k = int(np.asarray(data["cells"]).shape[0])
    Z = as_matrix("build_lookup", "latents", latents, rows=boxes.shape[0])
    R = X_CB[:, :3, :3]
    if ray_correction:
        R = np.stack([cm.ray_rotation(b, fx, fy, cx, cy).T @ Rn for b, Rn in zip(boxes, R)])
    angles = np.zeros((k, 3))
    for j in range(k):
        sel = cells == j
        if not np.any(sel):
            raise ConfigError(f"build_lookup: cell {j} has no render")
        angles[j] = cm.matrix_to_euler(cm.rotation_mean(R[sel]), convention)
    ltr = cm.OrientationLookupTable.build(Z, cells, angles, convention)
    ltz = cm.DepthLookupTable.from_projections(boxes, X_CB[:, :3, 3], fx, fy, cx, cy,
                                               reference_point=reference_point, cells=cells,
                                               box_depths=data.get("box_depth"))
    return ConfigurationLookup(q=np.asarray(data["q"], float).reshape(7), orientation=ltr, depth=ltz,
                               ray_correction=bool(ray_correction), cells_deg=np.asarray(data["cells"], float))


def save_lookups(path, lookups, **metadata) -> Path:
    """Writes the tables of every configuration to one ``.npz`` (``metadata``: JSON-able, e.g. the
    encoder, the grid and the command that built it)."""
    arrays = {"num_configurations": np.array(len(lookups)), "metadata": np.array(json.dumps(metadata))}
    for i, lk in enumerate(lookups):
        d = lk.depth
        arrays.update({f"c{i}_q": lk.q, f"c{i}_latents": lk.orientation.latents, f"c{i}_angles": lk.orientation.angles,
                       f"c{i}_convention": np.array(lk.orientation.convention),
                       f"c{i}_ray_correction": np.array(lk.ray_correction),
                       f"c{i}_boxes": d.boxes, f"c{i}_depths": d.depths,
                       f"c{i}_offsets": d.offsets if d.offsets is not None else np.zeros((len(d), 2)),
                       f"c{i}_cells": d.cells if d.cells is not None else np.full(len(d), -1),
                       f"c{i}_box_depths": d.box_depths if d.box_depths is not None else np.zeros((0, 21)),
                       f"c{i}_cells_deg": lk.cells_deg if lk.cells_deg is not None else np.zeros((0, 2))})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    return path


def load_lookups(path) -> tuple[list, dict]:
    """Reads :func:`save_lookups`' file: ``(lookups, metadata)``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"load_lookups: {str(path)!r} is not a file")
    try:
        with np.load(path, allow_pickle=False) as f:
            n = int(f["num_configurations"])
            meta = json.loads(str(f["metadata"]))
            out = []
            for i in range(n):
                cells = f[f"c{i}_cells"]
                bd = f[f"c{i}_box_depths"] if f"c{i}_box_depths" in f.files else np.zeros((0, 21))
                ltz = cm.DepthLookupTable(f[f"c{i}_boxes"], f[f"c{i}_depths"], f[f"c{i}_offsets"],
                                          None if np.any(cells < 0) else cells, bd if len(bd) else None)
                ltr = cm.OrientationLookupTable(f[f"c{i}_latents"], f[f"c{i}_angles"], str(f[f"c{i}_convention"]))
                cdeg = f[f"c{i}_cells_deg"] if f"c{i}_cells_deg" in f.files else np.zeros((0, 2))
                out.append(ConfigurationLookup(q=np.asarray(f[f"c{i}_q"], float), orientation=ltr, depth=ltz,
                                               ray_correction=bool(f[f"c{i}_ray_correction"]),
                                               cells_deg=cdeg if len(cdeg) else None))
    except KeyError as e:
        raise ConfigError(f"load_lookups: {str(path)!r} lacks the entry {e}; not a save_lookups file") from None
    return out, meta


# =============================================================================== the pipeline
@dataclasses.dataclass(frozen=True, eq=False)
class FrameEstimate:
    """The first guess of one frame: the box ``(u_min, v_min, u_max, v_max)`` and score, the LT_R
    cell ``j*`` (10.6), ``R̂_i`` (10.7) in the camera frame, ``ẑ_i`` and ``p̂_i`` (10.5)."""

    box: tuple
    score: float
    cell: int
    rotation: np.ndarray
    depth_m: float
    position: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class CalibrationResult:
    """The calibration: ``T_bc`` (4x4 ``T_b^c`` of (10.4), base in camera), ``X_BC`` (its
    inverse, the camera in the base), ``T_first_guess``, the per-frame estimates, the vote, the
    ICP result (fitness = inlier share of the twin points, inlier RMSE in m) and the run times
    (``first_guess_s``, ``icp_s``, ``total_s``)."""

    T_bc: np.ndarray
    X_BC: np.ndarray
    T_first_guess: np.ndarray
    frames: list
    vote: cm.VoteResult
    icp: Optional[cm.IcpResult]
    icp_frame: int
    runtime: dict

    @property
    def converged(self) -> bool:
        """True if ICP refined the first guess (some twin points have a correspondence); False:
        ``T_bc`` is the first guess."""
        return self.icp is not None

    @property
    def fitness(self) -> float:
        return float(self.icp.fitness) if self.icp is not None else float("nan")

    @property
    def inlier_rmse_m(self) -> float:
        return float(self.icp.inlier_rmse_m) if self.icp is not None else float("nan")


class MarkerlessCalibrator:
    """The whole markerless calibration of Fig. 10.1 (module docstring), one object per tier.

    Args:
        detector: a ``RobotDetector`` (``detect(rgb, label=None, depth=None)``); with
            ``encoder_input`` ``"mask"``/``"masked_rgb"`` it must also give the robot pixels
            (``robot_mask(rgb, label, depth)``: the T0 and T1 detectors do).
        encoder: an ``Encoder`` (``encode(crop) -> z``), the one the lookups were built with.
        lookups: one :class:`ConfigurationLookup` per calibration configuration; frame ``i`` is
            read with ``lookups[i]``.
        intrinsics: ``(fx, fy, cx, cy)`` of the images (the "camera parameters" of Fig. 10.1).
        twin: the robot's digital twin (:class:`~dnnism_drake.vision.perception_math.RobotTwin`)
            and ``link_transforms(q)`` -> its link poses in the base; default the Panda's
            (:func:`~dnnism_drake.vision.perception_math.panda_twin` at ``config.model_spacing_m``).
        encoder_input: see :data:`ENCODER_INPUTS`.
        config: :class:`~dnnism_drake.vision.calibration_math.HandEyeCalibrationConfig`.
        crop_size: side of the encoder's input crop (default ``config.encoder.crop_size_px``;
            the mask crop uses ``config.mask_crop_px``).
    """

    def __init__(self, detector, encoder, lookups, intrinsics, *, twin=None, link_transforms=None,
                 encoder_input: str = "rgb", config: Optional[cm.HandEyeCalibrationConfig] = None,
                 crop_size: Optional[int] = None):
        self.config = cfg = config or cm.HandEyeCalibrationConfig()
        cfg.validate()
        if encoder_input not in ENCODER_INPUTS:
            raise ConfigError(f"MarkerlessCalibrator: encoder_input={encoder_input!r} must be one of {ENCODER_INPUTS}")
        if encoder_input != "rgb" and not hasattr(detector, "robot_mask"):
            raise ConfigError(f"MarkerlessCalibrator: encoder_input={encoder_input!r} needs a detector with "
                              f"robot_mask(); {type(detector).__name__} has none")
        self.detector, self.encoder, self.encoder_input = detector, encoder, encoder_input
        self.lookups = list(lookups)
        if not self.lookups:
            raise ConfigError("MarkerlessCalibrator: lookups is empty (one ConfigurationLookup per q_hc,i)")
        intr = np.asarray(intrinsics, dtype=float).reshape(-1)
        if intr.shape != (4,) or not np.all(np.isfinite(intr)) or intr[0] <= 0 or intr[1] <= 0:
            raise ConfigError(f"MarkerlessCalibrator: intrinsics={intr.tolist()!r} must be (fx > 0, fy > 0, cx, cy)")
        self.intrinsics = tuple(float(v) for v in intr)
        if crop_size is None:
            crop_size = cfg.mask_crop_px if encoder_input == "mask" else cfg.encoder.crop_size_px
        self.crop_size = int(crop_size)
        if twin is None:
            from dnnism_drake.vision.perception_math import panda_link_transforms, panda_twin

            twin = panda_twin(spacing=cfg.model_spacing_m)
            link_transforms = panda_link_transforms if link_transforms is None else link_transforms
        if link_transforms is None:
            raise ConfigError("MarkerlessCalibrator: a custom twin needs link_transforms(q)")
        self.twin, self.link_transforms = twin, link_transforms

    # ------------------------------------------------------------------ pieces
    def encoder_crop(self, frame: CalibrationFrame, box) -> np.ndarray:
        """The encoder's input for ``frame`` in ``box`` (see :data:`ENCODER_INPUTS`)."""
        m = self.config.encoder.crop_margin
        if self.encoder_input == "rgb":
            return cm.crop_box(frame.rgb, box, self.crop_size, m)
        mask = np.asarray(self.detector.robot_mask(rgb=frame.rgb, label=frame.label, depth=frame.depth), bool)
        if self.encoder_input == "mask":
            return cm.crop_box(mask.astype(np.float32), box, self.crop_size, m)
        return cm.crop_box(np.where(mask[..., None], frame.rgb, 0).astype(np.uint8), box, self.crop_size, m)

    def _detect(self, frame: CalibrationFrame):
        if frame.empty_depth is not None and hasattr(self.detector, "empty_depth"):
            self.detector.empty_depth = np.asarray(frame.empty_depth, dtype=np.float32)
        return self.detector.detect(frame.rgb, label=frame.label, depth=frame.depth)

    def estimate_frame(self, frame: CalibrationFrame, index: int) -> Optional[FrameEstimate]:
        """Steps 1-3 on frame ``index`` (read with ``lookups[index]``); None if no robot is found."""
        det = self._detect(frame)
        if det is None:
            return None
        box, score = tuple(int(v) for v in det[:4]), float(det[4])
        lk = self.lookups[index]
        z = np.asarray(self.encoder.encode(self.encoder_crop(frame, box)), dtype=float)
        j = lk.orientation.nearest(z)
        R = cm.euler_to_matrix(lk.orientation.angles[j], lk.orientation.convention)
        if lk.ray_correction:
            R = cm.ray_rotation(box, *self.intrinsics) @ R
        pc = self.config.position
        bd = None
        if pc.lookup_key == "depth":
            k = int(np.flatnonzero(cm.BOX_DEPTH_PERCENTILES == float(pc.depth_percentile))[0])
            bd = float(cm.box_depth_percentiles(frame.depth, box)[k])
            bd = bd if np.isfinite(bd) else None
        p = lk.depth.first_guess(box, *self.intrinsics, pc, cell=j, box_depth=bd)
        return FrameEstimate(box=box, score=score, cell=int(j), rotation=R, depth_m=float(p[2]), position=p)

    def first_guess(self, frames) -> tuple[np.ndarray, list, cm.VoteResult]:
        """Steps 1-4: ``(T̂_b^c, estimates, vote)``."""
        frames = list(frames)
        if len(frames) != len(self.lookups):
            raise ConfigError(f"MarkerlessCalibrator: {len(frames)} frames for {len(self.lookups)} calibration "
                              "configurations (one frame per q_hc,i, in the lookups' order)")
        ests = [self.estimate_frame(f, i) for i, f in enumerate(frames)]
        found = [i for i, e in enumerate(ests) if e is not None]
        if not found:
            raise ConfigError("MarkerlessCalibrator: the detector found the robot in none of the frames")
        vote = cm.vote_rotations([ests[i].rotation for i in found],
                                 math.radians(self.config.orientation.vote_threshold_deg))
        members = [found[m] for m in vote.members]
        vote = cm.VoteResult(vote.rotation, members, vote.majority)
        p = np.mean([ests[i].position for i in members], axis=0)
        return cm.make_transform(vote.rotation, p), ests, vote

    def scene_points(self, frame: CalibrationFrame, box) -> np.ndarray:
        """``K^c``: the valid depth pixels inside ``box`` dilated by ``config.target_margin_px``,
        back-projected (camera frame)."""
        H, W = np.asarray(frame.depth).shape[:2]
        m = int(self.config.target_margin_px)
        u0, v0 = max(int(box[0]) - m, 0), max(int(box[1]) - m, 0)
        u1, v1 = min(int(box[2]) + m, W - 1), min(int(box[3]) + m, H - 1)
        fx, fy, cx, cy = self.intrinsics
        sub = np.asarray(frame.depth, dtype=float)[v0:v1 + 1, u0:u1 + 1]
        P = camera_math.depth_to_points(sub, fx, fy, cx - u0, cy - v0)
        return P[np.isfinite(P).all(axis=1)]

    def model_points(self, q, T_init=None) -> np.ndarray:
        """``R^b(q)``: the twin's surface points at ``q`` (base frame); with
        ``config.visible_model_only`` and a ``T_init``, only those open3d's hidden-point removal
        keeps as seen from the camera centre that ``T_init`` implies."""
        P = self.twin.pose(self.link_transforms(np.asarray(q, float))).points
        if not self.config.visible_model_only or T_init is None:
            return P
        import open3d as o3d

        T = np.asarray(T_init, float)
        Pc = P @ T[:3, :3].T + T[:3, 3]
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Pc))
        radius = 100.0 * float(np.max(np.linalg.norm(Pc, axis=1)))
        _, idx = pc.hidden_point_removal(np.zeros(3), radius)
        return P[np.asarray(idx, dtype=np.int64)]

    def refine(self, frames, estimates, T_init) -> tuple[Optional[cm.IcpResult], int]:
        """Step 5: ICP from ``T_init`` on the frame(s) of ``config.icp_frames``: ``"first"`` the
        first frame with a detection; ``"best"`` every such frame, keeping the result of the
        highest fitness. A result without any inlier (fitness 0: the first guess was outside the
        basin and ICP drifted away) is discarded; ``(None, -1)`` if none is left."""
        idx = [i for i, e in enumerate(estimates) if e is not None]
        if self.config.icp_frames == "first":
            idx = idx[:1]
        best, best_i = None, -1
        for i in idx:
            K = self.scene_points(frames[i], estimates[i].box)
            Rb = self.model_points(frames[i].q, T_init)
            if K.shape[0] < 3:
                continue
            r = cm.icp_refine(K, Rb, T_init, self.config.icp)
            if not r.fitness > 0.0:  # no correspondence left: ICP has wandered off, keep the first guess
                continue
            if best is None or r.fitness > best.fitness:
                best, best_i = r, i
        return best, best_i

    def calibrate(self, frames) -> CalibrationResult:
        """The whole pipeline on one frame per calibration configuration."""
        t0 = time.perf_counter()
        frames = list(frames)
        T0, ests, vote = self.first_guess(frames)
        t1 = time.perf_counter()
        icp, icp_i = self.refine(frames, ests, T0)
        t2 = time.perf_counter()
        T = icp.T if icp is not None else T0
        from dnnism_drake.vision.perception_math import invert_transform

        return CalibrationResult(T_bc=T, X_BC=invert_transform(T), T_first_guess=T0, frames=ests, vote=vote, icp=icp,
                                 icp_frame=icp_i, runtime=dict(first_guess_s=t1 - t0, icp_s=t2 - t1, total_s=t2 - t0))
