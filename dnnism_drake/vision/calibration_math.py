"""Markerless camera-to-robot ("HE") calibration of Ch. 10 (§10.2, Fig. 10.1): the pure maths.

Pure numpy / scipy / open3d / cv2; never imports pydrake. The calibration estimates the pose of
the robot base ``O_b`` in the camera frame ``O_c`` (10.4)::

    T_b^c = [[R_b^c, p_b^c], [0, 1]],      x^c = R_b^c x^b + p_b^c.

Pipeline (Fig. 10.1; spec-ch10 §2.2):

1. **Position first guess (10.5)** (:func:`position_first_guess`): the robot's bounding box
   ``b = (u_min, v_min, u_max, v_max)`` indexes a lookup table ``LT_z`` (:class:`DepthLookupTable`)
   that returns the depth ``ẑ``; a reference pixel of the box is back-projected with the pinhole
   intrinsics: ``p̂ = [(u_ref - c_x) ẑ / f_x, (v_ref - c_y) ẑ / f_y, ẑ]``.
2. **Orientation first guess (10.6)-(10.7), Table 10.1** (:class:`OrientationLookupTable`): the
   encoder maps the ``n_h x n_h`` robot crop (:func:`crop_box`) to ``z ∈ R^L``; (10.6)
   ``j* = argmin_j ||z - z_j||``; (10.7) ``R̂ = R_x(φ_j*) R_y(θ_j*) R_z(ψ_j*)`` (the convention is
   a parameter, spec P12). The ``n_hc`` estimates of the calibration configurations ``q_hc,i``
   are combined by :func:`vote_rotations` (Fig. 10.5).
3. **Encoder** (the CDA's role): the :class:`Encoder` protocol and the tier-T1
   :class:`PcaEncoder` (spec §5.4: PCA is the optimal linear autoencoder).
4. **Refinement** (§10.2.3): :func:`icp_refine`, coarse-to-fine point-to-plane ICP (open3d)
   from ``T̂_b^c`` of the twin's points ``R^b`` (source) onto the camera cloud ``K^c`` (target).
5. **Pose errors** (:func:`pose_error`, :func:`in_icp_basin`) for experiment E1 (spec §3.2).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
from typing import Optional, Protocol, runtime_checkable

import numpy as np

from dnnism_drake.errors import ConfigError, as_matrix, as_vector, check_positive

__all__ = [
    "PositionGuessConfig", "OrientationGuessConfig", "PcaEncoderConfig", "IcpConfig", "HandEyeCalibrationConfig",
    "box_reference_pixel", "position_first_guess", "DepthLookupTable", "ray_rotation", "box_depth_percentiles",
    "BOX_DEPTH_PERCENTILES",
    "elementary_rotation", "euler_to_matrix", "matrix_to_euler", "euler_grid", "rotation_angle", "rotation_mean",
    "OrientationLookupTable", "VoteResult", "vote_rotations",
    "Encoder", "PcaEncoder", "MaskEncoder", "crop_box",
    "IcpStage", "IcpResult", "icp_refine",
    "PoseError", "pose_error", "in_icp_basin", "make_transform",
]

_REFERENCE_POINTS = ("bottom_center", "center")
_LOOKUP_KEYS = ("height", "box", "depth")
#: The percentiles of the box's depths stored per LT_z entry (the "depth" key reads one of them).
BOX_DEPTH_PERCENTILES = np.arange(0.0, 101.0, 5.0)


# =============================================================================== configs
@dataclasses.dataclass
class PositionGuessConfig:
    """The position first guess (10.5) (§10.2.1; spec-ch10 §2.2.1).

    Notes:
        [UNSURE] The dissertation says only that the box's "UV coordinates" index a predefined
        lookup table that returns ``ẑ`` and that ``x̂, ŷ`` follow from the camera parameters.
        Which pixel is back-projected, the table's key and its interpolation are this
        reconstruction (spec §2.2.1).
    """

    reference_point: str = "bottom_center"
    """Box pixel back-projected in (10.5) [UNSURE, spec §2.2.1]: "bottom_center" =
    ((u_min+u_max)/2, v_max), because the base origin O_b is at the bottom of link 0; "center"
    = the box centre."""
    lookup_neighbors: int = 1
    """k of the LT_z query [NOT GIVEN]: 1 = nearest box (ẑ = z_j*), k > 1 = inverse-distance
    weighted mean over the k nearest boxes (spec §2.2.1 allows both)."""
    lookup_key: str = "depth"
    """How the box indexes LT_z [UNSURE, spec §2.2.1: the dissertation says only that the box's
    "UV coordinates" index the table]. "box": the literal reading, ``ẑ = z_j*`` of the nearest
    stored box ``j* = argmin_j ||b - b_j||`` (4-D; depends on where the robot is in the image);
    "height": the pinhole scale law ``h ≈ f_y H / z`` over the entries of the same orientation
    cell (the LT_R match of the same crop), ``ẑ = mean_j z_j h_j / h`` and offsets
    ``o = mean_j o_j z_j / ẑ`` (position- and range-invariant). Measured with T0 boxes at
    640x480, 10 E1 poses, q_hc,1, a 76-cell table with 2 renders per cell: "box" 1.7-21.6 cm,
    "height" 0.6-3.7 cm. Falls back to "box" when no cell is given. "depth" (the default) [NOT IN
    DISS.; spec §2.2.1's engineering alternative for an RGB-D camera, whose depth ICP needs anyway]:
    ``ẑ`` = the ``depth_percentile``-th percentile of the valid depths inside the box plus the
    cell's mean offset from that percentile to the base origin's depth; robust to a box a few
    pixels off, which the "height" key turns into a proportional depth error. Measured on the 10
    E1 poses (144-cell grid, 3 renders per cell): first-guess translation error median / max
    1.0 / 2.8 cm (T0) and 1.8 / 5.5 cm (T1) against 3.2 / 5.3 and 5.6 / 9.4 cm with "height";
    ``calibrate-camera`` reports both. Without a box depth it falls back to "height"."""
    depth_percentile: float = 30.0
    """The box-depth percentile of the "depth" key [NOT GIVEN]: low enough to be on the robot
    (the nearest object in its box), high enough to ignore a few floor pixels in front of the base
    that a loose box takes in; measured over 10 E1 poses, the offset to the base depth varies by
    2-3 cm (std) at 30 against 6-12 cm at 5-10. Any multiple of 5 in [0, 100]
    (:data:`BOX_DEPTH_PERCENTILES`)."""
    use_offsets: bool = True
    """Add the stored pixel offset (projected base origin minus the box reference pixel) of the
    LT_z entry to the reference pixel [NOT IN DISS.; spec §2.2.1 "better"]: absorbs the ~0.1 m
    bias between the box bottom and O_b. No effect if the table stores no offsets."""

    def validate(self, where: str = "PositionGuessConfig") -> None:
        if self.reference_point not in _REFERENCE_POINTS:
            raise ConfigError(f"{where}.reference_point={self.reference_point!r} must be one of {_REFERENCE_POINTS}")
        _check_int(where, "lookup_neighbors", self.lookup_neighbors, 1)
        if self.lookup_key not in _LOOKUP_KEYS:
            raise ConfigError(f"{where}.lookup_key={self.lookup_key!r} must be one of {_LOOKUP_KEYS}")
        if float(self.depth_percentile) not in BOX_DEPTH_PERCENTILES.tolist():
            raise ConfigError(f"{where}.depth_percentile={self.depth_percentile!r} must be one of "
                              f"{BOX_DEPTH_PERCENTILES.tolist()}")
        _check_bool(where, "use_offsets", self.use_offsets)


@dataclasses.dataclass
class OrientationGuessConfig:
    """The orientation first guess (10.6)-(10.7) and the voting of Fig. 10.5 (spec §2.2.2)."""

    convention: str = "xyz"
    """Euler convention of (10.7) [UNSURE, spec P12]: the letters a, b, c of R = R_a(φ) R_b(θ)
    R_c(ψ), rotations about the camera-frame axes (the OCR could also read "zyz"). It does
    not matter as long as the LT is built and read with the same convention."""
    vote_threshold_deg: float = 10.0
    """Two estimates are "similar" when their geodesic angle is <= this [NOT GIVEN; spec
    §2.2.2 proposes the LT granularity ε = 10°, the Table 10.1 step]."""
    n_hc: int = 3
    """Number of calibration configurations q_hc,i [NOT GIVEN; spec §2.2.2 proposes 3]."""
    ray_correction: bool = True
    """Store and read the orientations relative to the ray through the box centre
    (:func:`ray_rotation`) [NOT IN DISS.]: makes the lookup independent of where the robot is in
    the image (E1's look-at jitter turns the camera by up to ~2°; a user's camera may see the
    robot 20-30° off-axis). False = the literal table of ``R_b^c``."""

    def validate(self, where: str = "OrientationGuessConfig") -> None:
        _check_convention(where, self.convention)
        check_positive(where, "vote_threshold_deg", self.vote_threshold_deg)
        if self.vote_threshold_deg > 180.0:
            raise ConfigError(f"{where}.vote_threshold_deg={self.vote_threshold_deg!r} must be in (0, 180]")
        _check_int(where, "n_hc", self.n_hc, 1)
        _check_bool(where, "ray_correction", self.ray_correction)


@dataclasses.dataclass
class PcaEncoderConfig:
    """The tier-T1 encoder (spec §5.4) in the CDA's place (Fig. 10.3) and its input crop."""

    latent_dim: int = 128
    """L, the latent size of (10.6) (§10.2.2: L = 128)."""
    crop_size_px: int = 128
    """n_h, the square encoder input side (§10.2.2: n_h = 128)."""
    crop_margin: float = 0.1
    """Relative margin added around the box before the square crop [UNSURE, spec §2.2.2: the
    crop is not described; proposal 10 %]."""

    def validate(self, where: str = "PcaEncoderConfig") -> None:
        _check_int(where, "latent_dim", self.latent_dim, 1)
        _check_int(where, "crop_size_px", self.crop_size_px, 1)
        check_positive(where, "crop_margin", self.crop_margin, allow_zero=True)


@dataclasses.dataclass
class IcpConfig:
    """The ICP refinement of §10.2.3 (spec §2.2.3); every number is [NOT GIVEN] by the dissertation."""

    max_correspondence_m: list[float] = dataclasses.field(default_factory=lambda: [0.05, 0.02, 0.01])
    """Coarse-to-fine max correspondence distances, one ICP stage each [NOT GIVEN]. 5 cm first
    (the ICP basin of a ≤ 5 cm / 10° first guess, spec P20), then 2 cm and 1 cm, which drop
    the floor and clutter points as the fit tightens. spec §2.2.3 verified 0.10 -> 0.05 -> 0.02
    on rendered depth; use that when the first guess is poorer."""
    max_iterations: int = 50
    """Iterations per stage [NOT GIVEN; spec §2.2.3: 50]."""
    relative_fitness: float = 1e-9
    """open3d convergence criterion on the fitness change (open3d default 1e-6; tighter so that
    the noise-free case converges to sub-mm)."""
    relative_rmse: float = 1e-9
    """open3d convergence criterion on the inlier-RMSE change (as relative_fitness)."""
    method: str = "point_to_plane"
    """"point_to_plane" [spec §2.2.3, VERIFIED-HERE there] or "point_to_point" (Besl-McKay [152])."""
    normal_radius_m: float = 0.04
    """Radius of the KD-tree hybrid search of the target normals (spec §2.2.3: 0.04 m)."""
    normal_max_nn: int = 30
    """Max neighbours of that search (spec §2.2.3: 30)."""
    target_voxel_m: float = 0.0
    """Voxel down-sampling of the target K^c before ICP (spec §2.2.3: 0.01 m on depth frames);
    0 = none (the caller may down-sample already)."""
    source_voxel_m: float = 0.0
    """Voxel down-sampling of the source R^b; 0 = none."""

    def validate(self, where: str = "IcpConfig") -> None:
        if not self.max_correspondence_m:
            raise ConfigError(f"{where}.max_correspondence_m={self.max_correspondence_m!r} must list >= 1 distance")
        for d in self.max_correspondence_m:
            check_positive(where, "max_correspondence_m", d)
        _check_int(where, "max_iterations", self.max_iterations, 1)
        check_positive(where, "relative_fitness", self.relative_fitness, allow_zero=True)
        check_positive(where, "relative_rmse", self.relative_rmse, allow_zero=True)
        if self.method not in ("point_to_plane", "point_to_point"):
            raise ConfigError(f"{where}.method={self.method!r} must be 'point_to_plane' or 'point_to_point'")
        check_positive(where, "normal_radius_m", self.normal_radius_m)
        _check_int(where, "normal_max_nn", self.normal_max_nn, 3)
        check_positive(where, "target_voxel_m", self.target_voxel_m, allow_zero=True)
        check_positive(where, "source_voxel_m", self.source_voxel_m, allow_zero=True)


@dataclasses.dataclass
class HandEyeCalibrationConfig:
    """All the maths parameters of the markerless calibration (Fig. 10.1) and the E1 basin test."""

    position: PositionGuessConfig = dataclasses.field(default_factory=PositionGuessConfig)
    """The position first guess (10.5)."""
    orientation: OrientationGuessConfig = dataclasses.field(default_factory=OrientationGuessConfig)
    """The orientation first guess (10.6)-(10.7) and voting."""
    encoder: PcaEncoderConfig = dataclasses.field(default_factory=PcaEncoderConfig)
    """The encoder and its crop."""
    icp: IcpConfig = dataclasses.field(default_factory=IcpConfig)
    """The refinement."""
    basin_translation_cm: float = 5.0
    """First guess "in the ICP basin" if its translation error is <= this [NOT GIVEN; spec §3.2
    E1 / P20: 5 cm, VERIFIED-HERE in the spec's prototype]."""
    basin_rotation_deg: float = 10.0
    """... and its rotation error is <= this [NOT GIVEN; spec §3.2 E1: 10°]."""
    mask_crop_px: int = 32
    """Side of the mask crop the T0 encoder reads (spec §5.4: "downsampled to 32x32")."""
    target_margin_px: int = 10
    """ICP target ``K^c`` = the depth pixels in the detector's box dilated by this many pixels
    (spec §2.2.3 "restrict the target to the depth pixels inside the (dilated) YOLO box"): the
    margin absorbs a detector box a few pixels short; the floor and clutter inside the box are
    dropped by the coarse-to-fine distances [NOT GIVEN]."""
    model_spacing_m: float = 0.01
    """Sample spacing of the twin's surface points ``R^b`` (spec §2.2.3: surface samples voxelised
    at 0.01 m)."""
    visible_model_only: bool = False
    """Keep only the twin points open3d's hidden-point removal sees from the camera centre that
    the first guess implies (spec §2.2.3 optional improvement against the bias of matching the
    hidden side) [NOT IN DISS.]."""
    icp_frames: str = "first"
    """Frames ICP runs on: "first" (the first configuration's frame, as Fig. 10.8's single
    registration) or "best" (every frame from the same first guess, the result of the highest
    fitness kept) [NOT GIVEN]."""

    def validate(self, where: str = "HandEyeCalibrationConfig") -> None:
        self.position.validate(f"{where}.position")
        self.orientation.validate(f"{where}.orientation")
        self.encoder.validate(f"{where}.encoder")
        self.icp.validate(f"{where}.icp")
        check_positive(where, "basin_translation_cm", self.basin_translation_cm)
        check_positive(where, "basin_rotation_deg", self.basin_rotation_deg)
        _check_int(where, "mask_crop_px", self.mask_crop_px, 1)
        _check_int(where, "target_margin_px", self.target_margin_px, 0)
        check_positive(where, "model_spacing_m", self.model_spacing_m)
        _check_bool(where, "visible_model_only", self.visible_model_only)
        if self.icp_frames not in ("first", "best"):
            raise ConfigError(f"{where}.icp_frames={self.icp_frames!r} must be 'first' or 'best'")


def _check_int(where: str, name: str, v, lo: int) -> int:
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
        raise ConfigError(f"{where}.{name}={v!r} must be an integer >= {lo}")
    return int(v)


def _check_bool(where: str, name: str, v) -> None:
    if not isinstance(v, bool):
        raise ConfigError(f"{where}.{name}={v!r} must be true or false")


def _check_convention(where: str, convention) -> str:
    if not (isinstance(convention, str) and len(convention) == 3 and set(convention) <= set("xyz")
            and convention[0] != convention[1] and convention[1] != convention[2]):
        raise ConfigError(f"{where}: convention={convention!r} must be three axis letters of 'xyz' with no two "
                          "consecutive equal, e.g. 'xyz' or 'zyz'")
    return convention


# =============================================================================== position (10.5)
def _as_box(where: str, box) -> np.ndarray:
    b = as_vector(where, "box", box, size=4)
    if not (b[2] > b[0] and b[3] > b[1]):
        raise ConfigError(f"{where}: box={b.tolist()!r} must be (u_min, v_min, u_max, v_max) with u_max > u_min, "
                          "v_max > v_min")
    return b


def box_reference_pixel(box, reference_point: str = "bottom_center") -> np.ndarray:
    """The box pixel ``(u_ref, v_ref)`` back-projected by (10.5) [UNSURE, spec §2.2.1].

    ``"bottom_center"``: ``((u_min + u_max)/2, v_max)`` (the base origin is at the bottom of
    link 0); ``"center"``: the box centre.
    """
    b = _as_box("box_reference_pixel", box)
    uc = 0.5 * (b[0] + b[2])
    if reference_point == "bottom_center":
        return np.array([uc, b[3]])
    if reference_point == "center":
        return np.array([uc, 0.5 * (b[1] + b[3])])
    raise ConfigError(f"box_reference_pixel: reference_point={reference_point!r} must be one of {_REFERENCE_POINTS}")


def position_first_guess(box, fx: float, fy: float, cx: float, cy: float, z_hat: float, *,
                         reference_point: str = "bottom_center", offset_px=(0.0, 0.0)) -> np.ndarray:
    """The position first guess ``p̂_b^c`` of eq. (10.5).

    ``p̂ = [(u - c_x) ẑ / f_x, (v - c_y) ẑ / f_y, ẑ]`` with ``(u, v)`` = the box's reference
    pixel (:func:`box_reference_pixel`) plus ``offset_px`` (the LT_z offset, if any): the
    pinhole back-projection of that pixel at depth ``ẑ``.

    Args:
        box: ``(u_min, v_min, u_max, v_max)`` in pixels (the detector's box).
        fx, fy, cx, cy: pinhole intrinsics in pixels ("camera parameters" of Fig. 10.1).
        z_hat: the depth estimate ẑ (m, > 0), from :class:`DepthLookupTable` or given.
        reference_point: see :func:`box_reference_pixel`.
        offset_px: ``(du, dv)`` added to the reference pixel.
    """
    check_positive("position_first_guess", "fx", fx)
    check_positive("position_first_guess", "fy", fy)
    z = check_positive("position_first_guess", "z_hat", z_hat)
    u, v = box_reference_pixel(box, reference_point) + as_vector("position_first_guess", "offset_px", offset_px,
                                                                 size=2)
    return np.array([(u - cx) * z / fx, (v - cy) * z / fy, z])


class DepthLookupTable:
    """The lookup table ``LT_z = {(b_j, z_j[, o_j][, c_j])}`` of §10.2.1 (spec §2.2.1) [UNSURE].

    Built offline from renders of the robot (in one calibration configuration) at known
    camera-frame positions: ``b_j`` the box, ``z_j`` the depth of the base origin, optionally
    ``o_j`` = (projected base origin) - (box reference pixel) in pixels, and ``c_j`` the
    orientation cell of the render (the LT_R row it belongs to). Two queries
    (:attr:`PositionGuessConfig.lookup_key`):

    * ``"box"`` (:meth:`query`): the nearest box ``j* = argmin_j ||b - b_j||`` (k = 1) or the
      inverse-distance-weighted mean of the k nearest; the literal reading.
    * ``"height"`` (:meth:`query_scaled`): the entries of one orientation cell ``c``; by the
      pinhole scale law (box height ``h ∝ 1/z`` at a fixed view), ``ẑ = mean_{c_j = c} z_j h_j / h``
      and ``o = mean_{c_j = c} o_j z_j / ẑ`` (pixel offsets also scale with ``1/z``). Box
      heights count pixels, ``h = v_max - v_min + 1`` (inclusive indices).

    Args:
        boxes: ``(n, 4)`` boxes ``(u_min, v_min, u_max, v_max)``.
        depths: ``(n,)`` depths ``z_j`` (m, > 0).
        offsets: optional ``(n, 2)`` pixel offsets ``o_j``.
        cells: optional ``(n,)`` integer orientation cells ``c_j``.
    """

    def __init__(self, boxes, depths, offsets=None, cells=None, box_depths=None):
        self.boxes = as_matrix("DepthLookupTable", "boxes", boxes, cols=4)
        n = self.boxes.shape[0]
        if n < 1:
            raise ConfigError("DepthLookupTable: boxes must hold at least one entry")
        self.depths = as_vector("DepthLookupTable", "depths", depths, size=n)
        if np.any(~(self.depths > 0)):
            raise ConfigError(f"DepthLookupTable: depths={self.depths.tolist()!r} must all be > 0")
        self.offsets = None if offsets is None else as_matrix("DepthLookupTable", "offsets", offsets, rows=n, cols=2)
        self.cells = None
        if cells is not None:
            c = np.asarray(cells).reshape(-1)
            if c.shape[0] != n or not np.issubdtype(c.dtype, np.integer):
                raise ConfigError(f"DepthLookupTable: cells must be {n} integers (one per box)")
            self.cells = c.astype(np.int64)
        self.box_depths = None
        if box_depths is not None:
            self.box_depths = as_matrix("DepthLookupTable", "box_depths", box_depths, rows=n,
                                        cols=BOX_DEPTH_PERCENTILES.size)
        heights = self.boxes[:, 3] - self.boxes[:, 1] + 1.0
        if np.any(~(heights > 0)):
            raise ConfigError("DepthLookupTable: every box needs v_max >= v_min")
        self._zh = self.depths * heights
        self._oz = None if self.offsets is None else self.offsets * self.depths[:, None]

    @classmethod
    def from_projections(cls, boxes, base_origins_C, fx: float, fy: float, cx: float, cy: float, *,
                         reference_point: str = "bottom_center", cells=None, box_depths=None) -> "DepthLookupTable":
        """Builds ``LT_z`` from the boxes and the true base origins ``p_b^c`` (``(n, 3)``, camera
        frame) of the renders: ``z_j`` = their depth, ``o_j`` = projected origin - reference pixel."""
        B = as_matrix("DepthLookupTable", "boxes", boxes, cols=4)
        P = as_matrix("DepthLookupTable", "base_origins_C", base_origins_C, rows=B.shape[0], cols=3)
        if np.any(~(P[:, 2] > 0)):
            raise ConfigError("DepthLookupTable.from_projections: base_origins_C must lie in front of the camera "
                              "(z > 0)")
        uv = np.column_stack([fx * P[:, 0] / P[:, 2] + cx, fy * P[:, 1] / P[:, 2] + cy])
        ref = np.array([box_reference_pixel(b, reference_point) for b in B])
        return cls(B, P[:, 2], uv - ref, cells, box_depths)

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    def query(self, box, k: int = 1) -> tuple[float, np.ndarray]:
        """The ``"box"`` key: ``(ẑ, offset_px)`` of the nearest box(es) (offset zero when the table
        stores none)."""
        b = _as_box("DepthLookupTable.query", box)
        k = min(_check_int("DepthLookupTable.query", "k", k, 1), len(self))
        d = np.linalg.norm(self.boxes - b, axis=1)
        idx = np.argsort(d, kind="stable")[:k]
        if d[idx[0]] == 0.0 or k == 1:
            w = np.zeros(k)
            w[0] = 1.0
        else:
            w = 1.0 / d[idx]
            w /= w.sum()
        z = float(w @ self.depths[idx])
        off = np.zeros(2) if self.offsets is None else w @ self.offsets[idx]
        return z, off

    def _cell_offsets(self, sel, z: float) -> np.ndarray:
        """The cell's pixel offsets rescaled to the depth ``z`` (offsets scale with 1/z)."""
        return np.zeros(2) if self._oz is None else np.mean(self._oz[sel], axis=0) / z

    def query_scaled(self, box, cell: int) -> tuple[float, np.ndarray]:
        """The ``"height"`` key: ``(ẑ, offset_px)`` by the scale law over the entries of ``cell``."""
        if self.cells is None:
            raise ConfigError("DepthLookupTable.query_scaled: the table stores no cells (build it with cells=)")
        b = _as_box("DepthLookupTable.query_scaled", box)
        sel = self.cells == int(cell)
        if not np.any(sel):
            raise ConfigError(f"DepthLookupTable.query_scaled: cell={cell!r} has no entry")
        h = b[3] - b[1] + 1.0
        z = float(np.mean(self._zh[sel]) / h)
        off = self._cell_offsets(sel, z)
        return z, off

    def query_depth(self, box_depth: float, cell: int, percentile: float = 30.0) -> tuple[float, np.ndarray]:
        """The ``"depth"`` key: ``ẑ = d + mean_{c_j = c} (z_j - d_j)`` with ``d`` the query box's
        depth percentile and ``d_j`` the entries' (same percentile), and the offsets rescaled to
        ``ẑ`` as in :meth:`query_scaled`."""
        if self.cells is None or self.box_depths is None:
            raise ConfigError("DepthLookupTable.query_depth: the table stores no cells or box depths (build it "
                              "with cells= and box_depths=)")
        k = int(np.flatnonzero(BOX_DEPTH_PERCENTILES == float(percentile))[0]) if float(percentile) in \
            BOX_DEPTH_PERCENTILES.tolist() else None
        if k is None:
            raise ConfigError(f"DepthLookupTable.query_depth: percentile={percentile!r} must be one of "
                              f"{BOX_DEPTH_PERCENTILES.tolist()}")
        sel = self.cells == int(cell)
        if not np.any(sel):
            raise ConfigError(f"DepthLookupTable.query_depth: cell={cell!r} has no entry")
        d = float(box_depth)
        if not (math.isfinite(d) and d > 0):
            raise ConfigError(f"DepthLookupTable.query_depth: box_depth={box_depth!r} must be a depth > 0 m")
        z = d + float(np.mean(self.depths[sel] - self.box_depths[sel, k]))
        off = self._cell_offsets(sel, z)
        return z, off

    def first_guess(self, box, fx: float, fy: float, cx: float, cy: float,
                    config: Optional[PositionGuessConfig] = None, cell: Optional[int] = None,
                    box_depth: Optional[float] = None) -> np.ndarray:
        """``p̂_b^c`` (10.5) with ``ẑ`` and the offset from this table. The ``"height"`` key needs
        the orientation ``cell`` of the same crop, the ``"depth"`` key also the query's box depth
        percentile ``box_depth`` (:func:`box_depth_percentiles`); without them (or without stored
        cells / box depths) the ``"box"`` key is used."""
        c = config or PositionGuessConfig()
        c.validate()
        if (c.lookup_key == "depth" and cell is not None and box_depth is not None and self.cells is not None
                and self.box_depths is not None):
            z, off = self.query_depth(box_depth, cell, c.depth_percentile)
        elif c.lookup_key in ("height", "depth") and cell is not None and self.cells is not None:
            z, off = self.query_scaled(box, cell)
        else:
            z, off = self.query(box, c.lookup_neighbors)
        if not c.use_offsets:
            off = np.zeros(2)
        return position_first_guess(box, fx, fy, cx, cy, z, reference_point=c.reference_point, offset_px=off)


def box_depth_percentiles(depth, box) -> np.ndarray:
    """The :data:`BOX_DEPTH_PERCENTILES` of the valid depths (finite, > 0) inside ``box``
    (inclusive pixel indices); NaN where the box holds no valid depth."""
    b = [int(round(v)) for v in _as_box("box_depth_percentiles", box)]
    z = np.asarray(depth, dtype=float)
    z = z[max(b[1], 0):b[3] + 1, max(b[0], 0):b[2] + 1]
    z = z[np.isfinite(z) & (z > 0)]
    if z.size == 0:
        return np.full(BOX_DEPTH_PERCENTILES.size, np.nan)
    return np.percentile(z, BOX_DEPTH_PERCENTILES)


def ray_rotation(box, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """``R_c^v``: the smallest rotation taking the optical axis ``e_z`` to the ray through the box
    centre ``d ∝ [(u_c - c_x)/f_x, (v_c - c_y)/f_y, 1]`` (Rodrigues about ``e_z x d``).

    A crop of an off-centre object looks (to first order) like the image of a camera turned by
    ``R_c^v`` to face it, so the orientation a crop encodes is ``R_b^v = (R_c^v)^T R_b^c``, not
    ``R_b^c``. The lookup tables store ``R_b^v`` and the query returns ``R_c^v R̂_b^v``
    (:attr:`OrientationGuessConfig.ray_correction`; not in the dissertation, whose LT
    implicitly assumes the robot near the image centre).
    """
    b = _as_box("ray_rotation", box)
    d = np.array([(0.5 * (b[0] + b[2]) - cx) / fx, (0.5 * (b[1] + b[3]) - cy) / fy, 1.0])
    d /= np.linalg.norm(d)
    axis = np.array([-d[1], d[0], 0.0])  # e_z x d
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - float(d[2])) * (K @ K)


# =============================================================================== orientation (10.6)-(10.7)
def elementary_rotation(axis: str, angle: float) -> np.ndarray:
    """``R_x``, ``R_y`` or ``R_z`` (right-handed, active) of ``angle`` rad."""
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    if axis == "z":
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    raise ConfigError(f"elementary_rotation: axis={axis!r} must be 'x', 'y' or 'z'")


def euler_to_matrix(angles, convention: str = "xyz") -> np.ndarray:
    """(10.7): ``R = R_a(φ) R_b(θ) R_c(ψ)`` for ``convention = "abc"`` (default ``R_x R_y R_z``)."""
    _check_convention("euler_to_matrix", convention)
    a = as_vector("euler_to_matrix", "angles", angles, size=3)
    return (elementary_rotation(convention[0], a[0]) @ elementary_rotation(convention[1], a[1])
            @ elementary_rotation(convention[2], a[2]))


def matrix_to_euler(R, convention: str = "xyz") -> np.ndarray:
    """The inverse of :func:`euler_to_matrix` (scipy's intrinsic sequence ``"ABC"`` is the same
    product ``R_a R_b R_c``)."""
    from scipy.spatial.transform import Rotation

    _check_convention("matrix_to_euler", convention)
    return Rotation.from_matrix(as_matrix("matrix_to_euler", "R", R, rows=3, cols=3)).as_euler(convention.upper())


def euler_grid(phis, thetas, psis) -> np.ndarray:
    """The orientation grid of Table 10.1: every ``(φ, θ, ψ)`` of the three lists, ``(k, 3)``
    with ``k = len(phis) len(thetas) len(psis)`` (ψ varies fastest).

    The k = 144 cells of §10.2.2 are not defined [UNSURE, spec §2.2.2]: e.g. 36 values of the
    robot's yaw (10° steps) x 4 camera tilts.
    """
    P, T, S = np.meshgrid(np.asarray(phis, float), np.asarray(thetas, float), np.asarray(psis, float),
                          indexing="ij")
    return np.column_stack([P.ravel(), T.ravel(), S.ravel()])


def rotation_angle(R_a, R_b) -> float:
    """Geodesic angle (rad) between two rotations: ``arccos((tr(R_a^T R_b) - 1) / 2)``."""
    Ra = np.asarray(R_a, dtype=float)[:3, :3]
    Rb = np.asarray(R_b, dtype=float)[:3, :3]
    c = 0.5 * (np.trace(Ra.T @ Rb) - 1.0)
    return float(math.acos(min(1.0, max(-1.0, c))))


def rotation_mean(rotations) -> np.ndarray:
    """Chordal L2 mean: the rotation nearest (Frobenius) to ``sum_i R_i`` (SVD projection onto SO(3))."""
    Rs = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    if Rs.shape[0] == 0:
        raise ConfigError("rotation_mean: needs at least one rotation")
    U, _, Vt = np.linalg.svd(Rs.sum(axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


class OrientationLookupTable:
    """The lookup table ``LT_R = {(z_j, φ_j, θ_j, ψ_j)}``, j = 1..k, of §10.2.2 (Table 10.1).

    (10.6) ``j* = argmin_j ||z - z_j||`` (Euclidean); (10.7) ``R̂ = euler_to_matrix(angles_j*)``.
    One table per calibration configuration ``q_hc,i`` (spec §2.2.2: the image depends on q).

    Args:
        latents: ``(k, L)`` the ``z_j``.
        angles: ``(k, 3)`` the Euler triples (rad) of the cells.
        convention: Euler convention of (10.7) (spec P12).
    """

    def __init__(self, latents, angles, convention: str = "xyz"):
        self.latents = as_matrix("OrientationLookupTable", "latents", latents)
        k = self.latents.shape[0]
        if k < 1:
            raise ConfigError("OrientationLookupTable: latents must hold at least one row")
        self.angles = as_matrix("OrientationLookupTable", "angles", angles, rows=k, cols=3)
        self.convention = _check_convention("OrientationLookupTable", convention)

    @classmethod
    def build(cls, latents, cell_index, angles, convention: str = "xyz") -> "OrientationLookupTable":
        """Builds the table from encoded training crops: ``latents`` ``(N, L)`` with their grid
        cell ``cell_index`` ``(N,)`` in ``0..k-1``; ``z_j`` = mean latent of cell j [UNSURE, spec
        §2.2.2: clean render or mean over the cell's renders is not said]. ``angles`` ``(k, 3)``."""
        Z = as_matrix("OrientationLookupTable.build", "latents", latents)
        A = as_matrix("OrientationLookupTable.build", "angles", angles, cols=3)
        idx = np.asarray(cell_index).reshape(-1)
        if idx.shape[0] != Z.shape[0] or not np.issubdtype(idx.dtype, np.integer):
            raise ConfigError(f"OrientationLookupTable.build: cell_index must be {Z.shape[0]} integers")
        k = A.shape[0]
        if idx.size and (idx.min() < 0 or idx.max() >= k):
            raise ConfigError(f"OrientationLookupTable.build: cell_index must lie in 0..{k - 1}")
        counts = np.bincount(idx, minlength=k)
        if np.any(counts == 0):
            raise ConfigError(f"OrientationLookupTable.build: cells {np.flatnonzero(counts == 0).tolist()} have no "
                              "training crop")
        sums = np.zeros((k, Z.shape[1]))
        np.add.at(sums, idx, Z)
        return cls(sums / counts[:, None], A, convention)

    def __len__(self) -> int:
        return int(self.latents.shape[0])

    def nearest(self, z) -> int:
        """(10.6): the index ``j*`` of the nearest stored latent."""
        zz = as_vector("OrientationLookupTable.nearest", "z", z, size=self.latents.shape[1])
        return int(np.argmin(np.sum((self.latents - zz) ** 2, axis=1)))

    def query(self, z) -> tuple[np.ndarray, np.ndarray]:
        """Returns ``((φ̂, θ̂, ψ̂), R̂)`` of (10.6)-(10.7)."""
        a = self.angles[self.nearest(z)].copy()
        return a, euler_to_matrix(a, self.convention)


@dataclasses.dataclass(frozen=True, eq=False)
class VoteResult:
    """The result of :func:`vote_rotations`: the voted rotation, the indices of the estimates
    it averages, and whether it came from a majority (False: the average of all, the tie rule)."""

    rotation: np.ndarray
    members: list
    majority: bool


def vote_rotations(rotations, threshold_rad: float) -> VoteResult:
    """The symmetry-breaking vote of Fig. 10.5 over the ``n_hc`` estimates ``R̂_i`` [UNSURE].

    The dissertation: choose a candidate on which at least two predictions agree; in the case
    of a tie, the average of the predictions. Reconstruction (spec §2.2.2):

    * ``C_i = {j : angle(R̂_i, R̂_j) <= threshold_rad}`` (the estimates similar to i, i included);
    * if one largest ``C_i`` has ``>= 2`` members (all the largest ones being the same set), the
      result is the chordal mean (:func:`rotation_mean`) of that set;
    * otherwise (no two agree, or two different sets of equal size: a tie) the chordal mean
      of all the estimates.
    """
    Rs = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    n = Rs.shape[0]
    if n == 0:
        raise ConfigError("vote_rotations: needs at least one rotation")
    check_positive("vote_rotations", "threshold_rad", threshold_rad)
    sets = [frozenset(j for j in range(n) if rotation_angle(Rs[i], Rs[j]) <= threshold_rad) for i in range(n)]
    best = max(len(s) for s in sets)
    largest = {s for s in sets if len(s) == best}
    if best >= 2 and len(largest) == 1:
        members = sorted(next(iter(largest)))
        return VoteResult(rotation_mean(Rs[members]), members, True)
    return VoteResult(rotation_mean(Rs), list(range(n)), False)


# =============================================================================== encoder (CDA role)
@runtime_checkable
class Encoder(Protocol):
    """The encoder of Fig. 10.1 (the CDA's encoder half): ``n_h x n_h (x 3)`` crop -> ``z ∈ R^L``."""

    latent_dim: int

    def fit(self, images) -> "Encoder":
        """Fits on a stack ``(N, n_h, n_h[, 3])`` of training crops; returns self."""
        ...

    def encode(self, image) -> np.ndarray:
        """The latent ``z`` (length ``latent_dim``) of one crop."""
        ...


def _flatten_images(images) -> np.ndarray:
    X = np.asarray(images)
    scale = 1.0 / 255.0 if X.dtype == np.uint8 else 1.0
    return X.reshape(X.shape[0], -1).astype(float) * scale


class PcaEncoder:
    """Tier-T1 encoder (spec §5.4): PCA, the optimal linear autoencoder, in the CDA's place.

    ``fit``: ``x_n`` = the flattened crop scaled to [0, 1] (uint8 / 255), ``μ`` = the mean,
    ``X - μ = U S V^T`` (numpy SVD); ``W`` = the first ``L`` rows of ``V^T`` (orthonormal).
    ``encode(x) = W (x - μ)``, ``decode(z) = W^T z + μ``: the rank-L reconstruction of least
    squared error (Eckart-Young), i.e. the optimum of a linear autoencoder with a pixel-MSE loss.

    Notes:
        [UNSURE] The CDA is trained as a denoiser (robot on a random background -> robot only).
        The PCA here is fitted on the crops it is given; fit it on the clean (background-free)
        targets and encode the noisy inputs to mimic the denoising set-up.
    """

    def __init__(self, latent_dim: int = 128):
        self.latent_dim = _check_int("PcaEncoder", "latent_dim", latent_dim, 1)
        self.mean: Optional[np.ndarray] = None
        self.components: Optional[np.ndarray] = None
        self.singular_values: Optional[np.ndarray] = None
        self.image_shape: Optional[tuple] = None

    def fit(self, images) -> "PcaEncoder":
        X = _flatten_images(images)
        n, d = X.shape
        if self.latent_dim > min(n, d):
            raise ConfigError(f"PcaEncoder.fit: latent_dim={self.latent_dim!r} must be <= min(N, D) = {min(n, d)} "
                              f"(N={n} images, D={d} pixels)")
        self.image_shape = tuple(np.asarray(images).shape[1:])
        self.mean = X.mean(axis=0)
        _, s, Vt = np.linalg.svd(X - self.mean, full_matrices=False)
        self.components = Vt[: self.latent_dim].copy()
        self.singular_values = s[: self.latent_dim].copy()
        return self

    def _check_fitted(self, where: str) -> None:
        if self.components is None:
            raise ConfigError(f"PcaEncoder.{where}: call fit() first")

    def encode(self, image) -> np.ndarray:
        self._check_fitted("encode")
        x = _flatten_images(np.asarray(image)[None])[0]
        if x.shape[0] != self.mean.shape[0]:
            raise ConfigError(f"PcaEncoder.encode: image of shape {np.asarray(image).shape}; "
                              f"expected {self.image_shape}")
        return self.components @ (x - self.mean)

    def encode_batch(self, images) -> np.ndarray:
        """``(N, L)`` latents of a stack of crops."""
        self._check_fitted("encode_batch")
        return (_flatten_images(images) - self.mean) @ self.components.T

    def decode(self, z) -> np.ndarray:
        """The reconstruction ``W^T z + μ`` (scaled to [0, 1]) in the training image shape."""
        self._check_fitted("decode")
        return (np.asarray(z, dtype=float) @ self.components + self.mean).reshape(
            np.asarray(z).shape[:-1] + self.image_shape)


class MaskEncoder:
    """Tier-T0 encoder (spec §5.4 "identity on the ground-truth robot mask, downsampled"): ``z`` =
    the ``n x n`` crop of the robot mask (area-averaged to [0, 1] by :func:`crop_box`), flattened
    (``latent_dim = n²``). Nothing is learnt (``fit`` only checks the crop shape), so the LT +
    (10.6) + voting logic can be tested apart from any learning.

    Args:
        size: ``n``, the side of the mask crop it expects (32 by default: 1024 latents).
    """

    def __init__(self, size: int = 32):
        self.size = _check_int("MaskEncoder", "size", size, 1)
        self.latent_dim = self.size * self.size

    def _check(self, where: str, image) -> np.ndarray:
        x = np.asarray(image, dtype=float)
        if x.ndim == 3 and x.shape[2] == 1:
            x = x[..., 0]
        if x.shape[-2:] != (self.size, self.size) or x.ndim not in (2, 3):
            raise ConfigError(f"MaskEncoder.{where}: mask crop of shape {np.asarray(image).shape}; expected "
                              f"({self.size}, {self.size}) (or a stack of them)")
        return x

    def fit(self, images) -> "MaskEncoder":
        self._check("fit", np.asarray(images)[0] if np.asarray(images).ndim >= 3 else images)
        return self

    def encode(self, image) -> np.ndarray:
        return self._check("encode", image).reshape(-1).copy()

    def encode_batch(self, images) -> np.ndarray:
        X = np.asarray(images, dtype=float)
        if X.ndim == 4 and X.shape[3] == 1:
            X = X[..., 0]
        if X.ndim != 3:
            raise ConfigError(f"MaskEncoder.encode_batch: shape {X.shape}; expected (N, {self.size}, {self.size})")
        self._check("encode_batch", X[0])
        return X.reshape(X.shape[0], -1).copy()


def crop_box(image, box, size: int = 128, margin: float = 0.1) -> np.ndarray:
    """The encoder input: the box padded to a square with a relative ``margin``, cut out of the
    image (zero outside it) and resized to ``size x size`` (cv2 INTER_AREA when shrinking,
    INTER_LINEAR when enlarging) [UNSURE, spec §2.2.2: the crop is not described].

    The square has side ``(1 + 2 margin) max(w, h)`` about the box centre. Returns ``(size,
    size)`` for an ``(H, W)`` image and ``(size, size, C)`` for ``(H, W, C)``, same dtype.
    """
    import cv2

    img = np.asarray(image)
    b = _as_box("crop_box", box)
    size = _check_int("crop_box", "size", size, 1)
    check_positive("crop_box", "margin", margin, allow_zero=True)
    side = (1.0 + 2.0 * margin) * max(b[2] - b[0], b[3] - b[1])
    uc, vc = 0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])
    u0 = int(math.floor(uc - 0.5 * side))
    v0 = int(math.floor(vc - 0.5 * side))
    n = max(1, int(math.ceil(side)))
    out = np.zeros((n, n) + img.shape[2:], dtype=img.dtype)
    h, w = img.shape[:2]
    su0, sv0 = max(u0, 0), max(v0, 0)
    su1, sv1 = min(u0 + n, w), min(v0 + n, h)
    if su1 > su0 and sv1 > sv0:
        out[sv0 - v0:sv1 - v0, su0 - u0:su1 - u0] = img[sv0:sv1, su0:su1]
    interp = cv2.INTER_AREA if n >= size else cv2.INTER_LINEAR
    res = cv2.resize(out, (size, size), interpolation=interp)
    if res.ndim < out.ndim:
        res = res[..., None]
    return res


# =============================================================================== ICP (§10.2.3)
@dataclasses.dataclass(frozen=True)
class IcpStage:
    """One coarse-to-fine stage: its max correspondence distance, fitness, inlier RMSE."""

    max_correspondence_m: float
    fitness: float
    inlier_rmse_m: float


@dataclasses.dataclass(frozen=True, eq=False)
class IcpResult:
    """The refined ``T_b^c`` (4x4, base -> camera, (10.4)) and the last stage's fitness (inlier
    fraction of the source) and inlier RMSE (m)."""

    T: np.ndarray
    fitness: float
    inlier_rmse_m: float
    stages: list


def _cloud(points, voxel: float):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=float)))
    if voxel > 0.0:
        pc = pc.voxel_down_sample(voxel)
    return pc


def icp_refine(scene_points_C, model_points_B, T_init, config: Optional[IcpConfig] = None) -> IcpResult:
    """Refines ``T̂_b^c`` by ICP (§10.2.3, [152]): open3d ``registration_icp(source = R^b,
    target = K^c, init = T̂_b^c)``; the returned transformation maps the source to the target,
    which is ``T_b^c`` of (10.4): ``x^c = R x^b + p``.

    Coarse-to-fine: one ICP per ``config.max_correspondence_m`` (each from the previous
    stage's result). Point-to-plane uses the target's normals, estimated with a KD-tree hybrid
    search (``normal_radius_m``, ``normal_max_nn``). Deterministic: no random sampling; repeated
    calls agree to ~1e-15 (open3d's OpenMP reductions sum in a thread-dependent order).

    Args:
        scene_points_C: ``(N, 3)`` the camera cloud ``K^c`` (camera frame).
        model_points_B: ``(M, 3)`` the twin's points ``R^b(q)`` (base frame).
        T_init: 4x4 first guess ``T̂_b^c``.
        config: :class:`IcpConfig`.
    """
    import open3d as o3d

    c = config or IcpConfig()
    c.validate()
    K = as_matrix("icp_refine", "scene_points_C", scene_points_C, cols=3)
    Rb = as_matrix("icp_refine", "model_points_B", model_points_B, cols=3)
    T = as_matrix("icp_refine", "T_init", T_init, rows=4, cols=4).copy()
    if K.shape[0] < 3 or Rb.shape[0] < 3:
        raise ConfigError(f"icp_refine: need >= 3 points in each cloud (scene {K.shape[0]}, model {Rb.shape[0]})")
    reg = o3d.pipelines.registration
    target = _cloud(K, c.target_voxel_m)
    source = _cloud(Rb, c.source_voxel_m)
    if c.method == "point_to_plane":
        target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=c.normal_radius_m, max_nn=c.normal_max_nn))
        estimation = reg.TransformationEstimationPointToPlane()
    else:
        estimation = reg.TransformationEstimationPointToPoint()
    criteria = reg.ICPConvergenceCriteria(relative_fitness=c.relative_fitness, relative_rmse=c.relative_rmse,
                                          max_iteration=c.max_iterations)
    stages = []
    fitness, rmse = 0.0, 0.0
    for d in c.max_correspondence_m:
        r = reg.registration_icp(source, target, float(d), T, estimation, criteria)
        T = np.asarray(r.transformation).copy()
        fitness, rmse = float(r.fitness), float(r.inlier_rmse)
        stages.append(IcpStage(float(d), fitness, rmse))
    return IcpResult(T=T, fitness=fitness, inlier_rmse_m=rmse, stages=stages)


# =============================================================================== pose errors (E1)
def make_transform(R, p) -> np.ndarray:
    """The 4x4 ``[[R, p], [0, 1]]`` of (10.4)."""
    T = np.eye(4)
    T[:3, :3] = as_matrix("make_transform", "R", R, rows=3, cols=3)
    T[:3, 3] = as_vector("make_transform", "p", p, size=3)
    return T


@dataclasses.dataclass(frozen=True)
class PoseError:
    """Errors of an estimated ``T_b^c`` against the truth: ``||p_est - p_true||`` in cm (the base
    origin's position error, camera frame) and the geodesic angle of ``R_est^T R_true`` in deg."""

    translation_cm: float
    rotation_deg: float


def pose_error(T_est, T_true) -> PoseError:
    """Translation [cm] and rotation-angle [deg] errors between two 4x4 transforms (spec §3.2 E1).

    ``e_p = 100 ||p_est - p_true||``, ``e_R = (180/π) arccos((tr(R_est^T R_true) - 1)/2)``.
    For ``T_b^c`` this is the error of the base origin in camera coordinates; the error of the
    camera position in base coordinates (of the inverse) differs by the rotation error times the
    distance, so always compare the same direction.
    """
    A = as_matrix("pose_error", "T_est", T_est, rows=4, cols=4)
    B = as_matrix("pose_error", "T_true", T_true, rows=4, cols=4)
    return PoseError(translation_cm=100.0 * float(np.linalg.norm(A[:3, 3] - B[:3, 3])),
                     rotation_deg=math.degrees(rotation_angle(A[:3, :3], B[:3, :3])))


def in_icp_basin(error: PoseError, max_translation_cm: float = 5.0, max_rotation_deg: float = 10.0) -> bool:
    """True if the first guess is inside the ICP basin: ``e_p <= 5 cm`` and ``e_R <= 10°`` (spec P20, E1)."""
    return bool(error.translation_cm <= max_translation_cm and error.rotation_deg <= max_rotation_deg)
