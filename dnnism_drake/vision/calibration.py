"""The markerless camera-to-robot (HE) calibration of Ch. 10 (§10.2, Fig. 10.1) as Drake blocks.

The numerics are :mod:`~dnnism_drake.vision.calibration_math` and
:mod:`~dnnism_drake.vision.calibration_pipeline`; this module only declares ports and state.

* :class:`IcpRefinement` (§10.2.3): depth image + ``q`` + a first guess ``T̂_b^c`` -> the refined
  ``T_b^c`` / ``X_BC`` with the ICP fitness and inlier RMSE; computed once per input change (a
  cache entry that the four outputs share).
* :class:`MarkerlessCalibration`: the whole Fig. 10.1 pipeline. While the robot visits the
  calibration configurations ``q_hc,i`` (in any order), it captures one RGB-D frame at each
  (periodic update, ``||q - q_hc,i||_inf <= q_tolerance``); after the last one it calibrates
  once and latches ``T_b^c``. Its ``X_BC`` output (a ``RigidTransform``, the camera in the base
  frame) plugs into :class:`~dnnism_drake.vision.perception.ObstaclePointCloud`'s ``X_BC`` port
  (part 1's collision avoidance); before the calibration it carries ``X_BC_prior``.
* :func:`calibration_tier`: the tiers of spec §5.4 as ready :class:`MarkerlessCalibrator`\\ s:
  T0 oracle (label-image box, identity encoder on the mask), T1 classical/linear (depth
  foreground box, PCA on the masked colour crop), T2 CNNs (the project's YOLO-style detector
  and CDA encoder from committed ``.npz`` weights, :mod:`~dnnism_drake.vision.calibration_nets`).
"""

import dataclasses
from pathlib import Path
from typing import Optional

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.vision import calibration_math as cm
from dnnism_drake.vision.calibration_pipeline import (CalibrationFrame, CalibrationResult, MarkerlessCalibrator,
                                                      build_lookup, load_lookups, lookup_latents)
from dnnism_drake.vision.perception_math import invert_transform

__all__ = ["IcpRefinement", "MarkerlessCalibration", "calibration_tier", "calibrate_camera_pose", "TIERS",
           "DEFAULT_LOOKUPS", "rigid_transform"]

#: The tiers of spec §5.4.
TIERS = ("T0", "T1", "T2")
#: The committed lookup tables of tier T2 (built by ``dnnism-drake run train-calibration-networks``
#: with the committed CDA; see ``dnnism_drake/vision/data/README.md``).
DEFAULT_LOOKUPS = Path(__file__).resolve().parent / "data" / "calibration_lookups.npz"


def rigid_transform(T) -> RigidTransform:
    """4x4 array -> ``RigidTransform`` (the rotation re-orthonormalised to 1e-12)."""
    T = np.asarray(T, dtype=float)
    U, _, Vt = np.linalg.svd(T[:3, :3])
    return RigidTransform(RotationMatrix(U @ Vt), T[:3, 3])


def _frame_from_ports(system, context, q) -> CalibrationFrame:
    rgb = np.array(system.get_input_port(system._color).Eval(context).data, copy=True)[:, :, :3]
    depth = np.array(system.get_input_port(system._depth).Eval(context).data, copy=True)[:, :, 0]
    label = None
    if system.get_input_port(system._label).HasValue(context):
        label = np.array(system.get_input_port(system._label).Eval(context).data, copy=True)[:, :, 0]
    return CalibrationFrame(rgb=rgb, depth=depth, q=np.asarray(q, float).copy(), label=label)


class IcpRefinement(LeafSystem):
    """ICP refinement of a first guess (§10.2.3): open3d point-to-plane ICP of the twin's
    surface points ``R^b(q)`` onto the depth points ``K^c`` of the robot's pixels.

    Ports:

    .. pydrake_system::

        name: IcpRefinement
        input_ports:
        - depth_image
        - q
        - T_init
        - robot_box (optional)
        output_ports:
        - T_bc
        - X_BC
        - fitness
        - inlier_rmse

    * ``depth_image``: ``ImageDepth32F`` (m); ``q``: the robot's joint angles (rad, size of the
      calibrator's twin, 7 for the Panda); ``T_init``: abstract ``RigidTransform``, the first guess
      ``T̂_b^c`` (base in camera); ``robot_box``: optional 4-vector ``(u_min, v_min, u_max,
      v_max)``; unconnected = the whole image (then the floor must be far from the robot
      relative to the correspondence distances).
    * ``T_bc`` / ``X_BC``: abstract ``RigidTransform``\\ s, ``T_b^c`` and its inverse (the camera
      in the base); ``fitness`` (1): inlier share of the twin points; ``inlier_rmse`` (1), m.

    The four outputs share one cache entry: ICP runs once per change of the inputs, when an
    output is evaluated (not per time step).

    Args:
        calibrator: the :class:`MarkerlessCalibrator` whose intrinsics, twin and
            ``config.icp`` / ``target_margin_px`` / ``visible_model_only`` are used.
        nq: size of ``q`` (7).
    """

    def __init__(self, calibrator: MarkerlessCalibrator, *, nq: int = 7):
        super().__init__()
        self._cal = calibrator
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F())).get_index()
        self._q = self.DeclareVectorInputPort("q", int(nq)).get_index()
        self._init = self.DeclareAbstractInputPort("T_init", AbstractValue.Make(RigidTransform())).get_index()
        self._box = self.DeclareVectorInputPort("robot_box", 4).get_index()
        self._cache = self.DeclareCacheEntry(
            "icp", ValueProducer(allocate=lambda: AbstractValue.Make((RigidTransform(), 0.0, 0.0)), calc=self._calc),
            {self.all_input_ports_ticket()})
        dep = {self._cache.ticket()}
        self.DeclareAbstractOutputPort("T_bc", lambda: AbstractValue.Make(RigidTransform()),
                                       lambda c, v: v.set_value(self._cache.Eval(c)[0]), prerequisites_of_calc=dep)
        self.DeclareAbstractOutputPort("X_BC", lambda: AbstractValue.Make(RigidTransform()),
                                       lambda c, v: v.set_value(self._cache.Eval(c)[0].inverse()),
                                       prerequisites_of_calc=dep)
        self.DeclareVectorOutputPort("fitness", 1, lambda c, v: v.SetAtIndex(0, self._cache.Eval(c)[1]),
                                     prerequisites_of_calc=dep)
        self.DeclareVectorOutputPort("inlier_rmse", 1, lambda c, v: v.SetAtIndex(0, self._cache.Eval(c)[2]),
                                     prerequisites_of_calc=dep)

    def _calc(self, context, value) -> None:
        depth = np.array(self.get_input_port(self._depth).Eval(context).data, copy=True)[:, :, 0]
        q = self.get_input_port(self._q).Eval(context)
        T0 = self.get_input_port(self._init).Eval(context).GetAsMatrix4()
        bp = self.get_input_port(self._box)
        box = (tuple(int(round(v)) for v in bp.Eval(context)) if bp.HasValue(context)
               else (0, 0, depth.shape[1] - 1, depth.shape[0] - 1))
        frame = CalibrationFrame(rgb=np.zeros(depth.shape + (3,), np.uint8), depth=depth, q=np.asarray(q))
        K = self._cal.scene_points(frame, box)
        if K.shape[0] < 3:
            raise ConfigError(f"{self.get_name()}: fewer than 3 valid depth points in the box {box} at "
                              f"t = {context.get_time():.4f} s")
        r = cm.icp_refine(K, self._cal.model_points(q, T0), T0, self._cal.config.icp)
        value.set_value((rigid_transform(r.T), float(r.fitness), float(r.inlier_rmse_m)))


@dataclasses.dataclass
class _CalibrationState:
    frames: tuple
    result: Optional[CalibrationResult]
    times: tuple


class MarkerlessCalibration(LeafSystem):
    """The markerless HE calibration of Fig. 10.1 in a diagram (module docstring).

    Ports:

    .. pydrake_system::

        name: MarkerlessCalibration
        input_ports:
        - color_image
        - depth_image
        - label_image (optional)
        - q
        output_ports:
        - X_BC
        - T_bc
        - calibrated
        - quality

    * ``color_image`` ``ImageRgba8U``, ``depth_image`` ``ImageDepth32F``, ``label_image``
      ``ImageLabel16I`` (needed by the T0 oracle only), ``q`` the measured joint angles.
    * ``X_BC`` / ``T_bc``: abstract ``RigidTransform``\\ s (camera in base / base in camera);
      ``X_BC_prior`` (and its inverse) until calibrated. ``calibrated`` (1): 0 or 1.
      ``quality`` (4): ICP fitness, inlier RMSE (m), the number of frames whose estimates the
      vote kept, the calibration's wall time (s); NaN before.

    Every output reads the state (no direct feedthrough). The periodic update reads the images
    at its own instant, so a frame and its ``q`` belong to the same time; the calibration itself
    (one ICP, ~0.5-1.5 s of wall time) runs in the update that captures the last frame.

    Args:
        calibrator: the :class:`MarkerlessCalibrator` (its lookups fix the ``q_hc,i``).
        period_s: update period (s); 0.1 s.
        q_tolerance: a frame is captured when ``max_k |q_k - q_hc,i,k| <=`` this (rad); 1e-3.
        X_BC_prior: the output before the calibration (4x4 or ``RigidTransform``; identity).
        offset_s: first update time (s).
    """

    def __init__(self, calibrator: MarkerlessCalibrator, *, period_s: float = 0.1, q_tolerance: float = 1e-3,
                 X_BC_prior=None, offset_s: float = 0.0):
        super().__init__()
        self._cal = calibrator
        self._q_hc = np.array([lk.q for lk in calibrator.lookups])
        nq = self._q_hc.shape[1]
        check_positive("MarkerlessCalibration", "period_s", period_s)
        self._tol = check_positive("MarkerlessCalibration", "q_tolerance", q_tolerance)
        prior = np.eye(4) if X_BC_prior is None else (
            X_BC_prior.GetAsMatrix4() if isinstance(X_BC_prior, RigidTransform) else np.asarray(X_BC_prior, float))
        self._prior = rigid_transform(prior)
        self._color = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U())).get_index()
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F())).get_index()
        self._label = self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I())).get_index()
        self._q = self.DeclareVectorInputPort("q", nq).get_index()
        n = len(self._q_hc)
        self._state = self.DeclareAbstractState(AbstractValue.Make(_CalibrationState((None,) * n, None, (np.nan,) * n)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(float(period_s), float(offset_s), self._update)
        st = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("X_BC", lambda: AbstractValue.Make(RigidTransform()),
                                       lambda c, v: v.set_value(self._X_BC(c)), prerequisites_of_calc=st)
        self.DeclareAbstractOutputPort("T_bc", lambda: AbstractValue.Make(RigidTransform()),
                                       lambda c, v: v.set_value(self._X_BC(c).inverse()), prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("calibrated", 1, lambda c, v: v.SetAtIndex(0, float(self.result(c) is not None)),
                                     prerequisites_of_calc=st)
        self.DeclareVectorOutputPort("quality", 4, self._quality, prerequisites_of_calc=st)

    def state(self, context) -> _CalibrationState:
        return context.get_abstract_state(self._state).get_value()

    def result(self, context) -> Optional[CalibrationResult]:
        """The :class:`CalibrationResult` once calibrated, else None."""
        return self.state(context).result

    def capture_times(self, context) -> tuple:
        """When each configuration's frame was captured (NaN = not yet)."""
        return self.state(context).times

    def _X_BC(self, context) -> RigidTransform:
        r = self.result(context)
        return self._prior if r is None else rigid_transform(r.X_BC)

    def _quality(self, context, out: BasicVector) -> None:
        r = self.result(context)
        if r is None:
            out.SetFromVector(np.full(4, np.nan))
        else:
            out.SetFromVector([r.fitness, r.inlier_rmse_m, float(len(r.vote.members)), r.runtime["total_s"]])

    def _update(self, context, state) -> None:
        s = self.state(context)
        if s.result is not None:
            return
        q = np.asarray(self.get_input_port(self._q).Eval(context), float)
        frames, times = list(s.frames), list(s.times)
        changed = False
        for i, qi in enumerate(self._q_hc):
            if frames[i] is None and float(np.max(np.abs(q - qi))) <= self._tol:
                frames[i] = _frame_from_ports(self, context, q)
                times[i] = context.get_time()
                changed = True
        if not changed:
            return
        result = None
        if all(f is not None for f in frames):
            result = self._cal.calibrate(frames)
            if not np.all(np.isfinite(result.T_bc)):
                raise ConfigError(f"{self.get_name()}: the calibration at t = {context.get_time():.4f} s gave a "
                                  "non-finite T_b^c")
        state.get_mutable_abstract_state(self._state).set_value(_CalibrationState(tuple(frames), result, tuple(times)))


# =============================================================================== tiers (spec §5.4)
def calibration_tier(tier: str, *, sets=None, robot_labels=None, config: Optional[cm.HandEyeCalibrationConfig] = None,
                     intrinsics=None, pca_crop_px: int = 64, detector=None, encoder=None, lookups=None,
                     empty_depth=None) -> MarkerlessCalibrator:
    """A ready :class:`MarkerlessCalibrator` for one tier of spec §5.4.

    Args:
        tier: ``"T0"`` (oracle: :class:`~dnnism_drake.vision.calibration_data.OracleRobotDetector`
            on the label image, :class:`~dnnism_drake.vision.calibration_math.MaskEncoder` on the
            mask), ``"T1"`` (:class:`~dnnism_drake.vision.calibration_data.DepthForegroundDetector`,
            a :class:`~dnnism_drake.vision.calibration_math.PcaEncoder` of ``L =
            min(config.encoder.latent_dim, N crops)`` fitted on the sets' robot-only crops at ``pca_crop_px``,
            input the masked colour crop) or ``"T2"`` (the project's CNNs: ``detector`` /
            ``encoder`` default to :class:`~dnnism_drake.vision.calibration_nets.CnnRobotDetector`
            and :class:`~dnnism_drake.vision.calibration_nets.CdaEncoder` on the committed
            weights; ``lookups`` default to :data:`DEFAULT_LOOKUPS` unless ``sets`` are given).
        sets: the orientation sets, one per ``q_hc,i`` (:func:`~dnnism_drake.vision.calibration_data.
            render_orientation_set`); the lookups are built from them (required for T0/T1).
        robot_labels: the robot's render labels (T0).
        intrinsics: ``(fx, fy, cx, cy)``; default the sets' (or the lookups file's metadata).
        pca_crop_px: the T1 PCA's crop side [NOT IN DISS.: T1 is the spec's linear stand-in;
            64 px keeps the 128 x 12288 components at 6 MB instead of 25 MB at 128 px].
        empty_depth: T1's empty-scene depth (a frame's ``empty_depth`` replaces it per frame).
    """
    from dnnism_drake.vision import calibration_data as cd

    config = config or cm.HandEyeCalibrationConfig()
    config.validate()
    if tier not in TIERS:
        raise ConfigError(f"calibration_tier: tier={tier!r} must be one of {TIERS}")
    conv = config.orientation.convention
    ray = config.orientation.ray_correction
    ref = config.position.reference_point
    if sets is not None:
        sets = list(sets)
        intrinsics = sets[0]["intrinsics"] if intrinsics is None else intrinsics
    elif tier != "T2":
        raise ConfigError(f"calibration_tier: tier {tier} builds its lookups from rendered orientation sets; pass sets=")
    crop = None
    if tier == "T0":
        if robot_labels is None:
            raise ConfigError("calibration_tier: T0 needs robot_labels (CalibrationScene.robot_labels)")
        detector = detector or cd.OracleRobotDetector(robot_labels)
        encoder = encoder or cm.MaskEncoder(config.mask_crop_px)
        inp = "mask"
    elif tier == "T1":
        detector = detector or cd.DepthForegroundDetector(
            empty_depth if empty_depth is not None else np.zeros((1, 1), np.float32))
        if encoder is None:
            import cv2

            crops = np.concatenate([s["target"] for s in sets])
            crops = np.stack([cv2.resize(x, (pca_crop_px, pca_crop_px), interpolation=cv2.INTER_AREA) for x in crops])
            # L = min(latent_dim, N): a small (CI) grid has fewer crops than 128 latents
            encoder = cm.PcaEncoder(min(config.encoder.latent_dim, len(crops))).fit(crops)
        crop = pca_crop_px
        inp = "masked_rgb"
    else:
        from dnnism_drake.vision import calibration_nets as cn

        detector = detector or cn.CnnRobotDetector(cn.DEFAULT_DETECTOR)
        encoder = encoder or cn.CdaEncoder(cn.DEFAULT_CDA)
        inp = "rgb"
        crop = getattr(encoder, "crop_size", None)
        if sets is None:
            lookups, meta = load_lookups(lookups or DEFAULT_LOOKUPS)
            intrinsics = meta.get("intrinsics") if intrinsics is None else intrinsics
            if intrinsics is None:
                raise ConfigError("calibration_tier: the lookups file has no intrinsics; pass intrinsics=")
    if sets is not None:
        lookups = [build_lookup(s, lookup_latents(encoder, s, inp, crop_size=crop), convention=conv,
                                ray_correction=ray, reference_point=ref) for s in sets]
    return MarkerlessCalibrator(detector, encoder, lookups, intrinsics, encoder_input=inp, config=config,
                                crop_size=crop)


def calibrate_camera_pose(position, look_at, *, scene_config=None, calibrator: Optional[MarkerlessCalibrator] = None,
                          config: Optional[cm.HandEyeCalibrationConfig] = None) -> tuple:
    """Calibrates a camera at ``position`` aiming at ``look_at`` (world, m; upright) in simulation:
    renders one frame per ``q_hc,i`` of ``scene_config`` (a
    :class:`~dnnism_drake.vision.calibration_data.CalibrationSceneConfig`, 640x480 by default)
    and runs ``calibrator`` (default: tier T2 with the committed weights and lookups).

    The camera pose found applies to any camera at that pose (e.g. part 1's 320x240 camera):
    only the calibration frames are rendered at the calibration scene's resolution.

    Returns:
        ``(result, T_true)``: the :class:`CalibrationResult` and the true ``T_b^c``.
    """
    from dnnism_drake.vision.calibration_data import CalibrationScene, CalibrationSceneConfig

    scene = CalibrationScene(scene_config or CalibrationSceneConfig())
    cal = calibrator or calibration_tier("T2", config=config)
    frames, T_true = [], None
    for q in scene.config.q_hc:
        r = scene.render(q, position, look_at, empty_depth=scene.empty_sensor is not None)
        frames.append(CalibrationFrame(rgb=r["rgb"], depth=r["depth"], q=np.asarray(q, float), label=r["label"],
                                       empty_depth=r.get("empty_depth")))
        T_true = r["X_CB"]
    return cal.calibrate(frames), T_true
