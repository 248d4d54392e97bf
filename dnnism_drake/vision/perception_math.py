"""Run-time perception of Ch. 10 (§10.3, Fig. 10.6): depth frame -> obstacle set -> closest pair.

Pure numpy / scipy / open3d; never imports pydrake. The LeafSystems of
:mod:`dnnism_drake.vision.perception` call these functions once per camera frame.

The camera cloud splits as ``K^c = R^c ∪ M^c ∪ O^c`` (10.1): robot, manipulation volume and
obstacles. The safety requirement is on ``d = min_{a in R, b in O} ||a - b||`` (10.2), attained
at the closest pair (10.3). The pipeline of one frame ``t_k`` (spec-ch10 §2.4):

1. **Kinect v1 depth model** (§10.4; :func:`kinect_noise`): axial Gaussian noise whose standard
   deviation grows with ``z^2``, quantisation with the step ``s(z) = 1.5e-3 (z/0.5)^1.523`` m
   (1.5 mm at 0.5 m, 5 cm at 5 m, the two figures of §10.4) and dropouts at depth edges. The
   draw of frame ``k`` depends only on ``(seed, k)``.
2. ``K^c``: back-projection of the valid pixels (:func:`camera_math.depth_to_points`).
3. Frame conversion (the red blocks of Fig. 10.6): ``K^b = X_BC K^c``.
4. **Static-scene removal** [NOT IN DISSERTATION, required: spec P2]: a workspace crop in the
   base frame (:func:`crop_mask`) and optionally a RANSAC plane (:func:`remove_plane`).
5. Voxel down-sampling (:func:`voxel_downsample`).
6. **(10.8)** ``O = K \\ (R ∪ M)``, implemented as ``O = {p in K : dist(p, R ∪ M) >= r_f}``
   (:func:`remove_near`): an exact set difference never matches floating-point points. ``R^b``
   is the digital twin: the robot's own primitive geometry sampled at <= 1 cm
   (:class:`RobotTwin`) and posed by the forward kinematics at the measured ``q``. Distances
   are invariant under the rigid ``X_BC``, so the difference is taken in the base frame and
   ``O^b`` is returned directly (step 6 of §2.4, ``O^b = (T_b^c)^{-1} O^c``, is folded into 3).
7. Optionally DBSCAN (:func:`remove_small_clusters`, open3d ``cluster_dbscan``): drops the
   isolated survivors of the noise.
8. **(10.9)** the closest robot-obstacle pair ``(p_r, p_o) = argmin ||a - b||``, ``a in R^b``,
   ``b in O^b``, and ``Λ = ||p_r - p_o||`` (:func:`nearest_pair`, a ``cKDTree``), with the
   link of ``p_r`` and ``p_r`` in that link's frame (needed by the Jacobian (10.12)-(10.14)).
   It is the sampled version of the distance (10.2)-(10.3).

Frames: ``B`` is the robot base ``panda_link0`` (``O_b``, §10.1), ``C`` the camera (OpenCV:
x right, y down, z forward). ``X_BC`` maps camera coordinates to base coordinates:
``p_B = X_BC p_C``; it is the inverse of the hand-eye calibration's ``T_b^c`` (10.4), which maps
base to camera coordinates (``x^c = R_b^c x^b + p_b^c``).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
from typing import Optional

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector, check_positive

__all__ = [
    "KinectNoiseConfig", "ObstacleCloudConfig", "TwinShape", "RobotTwin", "RobotCloud", "ObstacleExtraction",
    "NearestPair", "PANDA_LINK_NAMES", "quantization_step", "quantize_depth", "axial_sigma", "depth_edges",
    "kinect_noise", "frame_rng", "sample_shape_surface", "shape_area", "shape_signed_distance", "panda_twin_shapes",
    "panda_twin", "panda_link_transforms", "crop_mask", "voxel_downsample", "remove_near", "remove_plane",
    "remove_small_clusters", "extract_obstacles", "nearest_pair", "invert_transform",
]


# =============================================================================== configs
@dataclasses.dataclass
class KinectNoiseConfig:
    """The Kinect v1 depth model of §10.4 (spec-ch10 §2.1, §5.3 item 4).

    Applied to a Drake ``depth_image_32f`` (metres; ``0`` too near, ``+inf`` too far): for
    every valid pixel ``z``,

        z' = Q( z + sigma(z) n ),   n ~ N(0, 1),
        sigma(z) = sigma_const_m + sigma_quad_per_m * (z - sigma_quad_offset_m)^2,

    where ``Q`` rounds to the nearest level of a ladder whose local spacing is
    ``s(z) = step_ref_m (z / step_ref_depth_m)^step_exponent`` (a structured-light sensor
    measures a quantised disparity, so its depth levels get sparser with range; the ladder
    ``u(z) = ∫ dz / s(z)`` rounded to integers has exactly that local step). Pixels on depth
    edges (a 4-neighbour that is invalid or farther/nearer by more than ``edge_jump_ratio z``,
    dilated to ``edge_width_px``) read 0 ("no data") with probability ``edge_dropout_prob``;
    any valid pixel with probability ``dropout_prob``. Invalid pixels stay as they are.

    The random draw of frame ``k`` uses ``numpy.random.default_rng([seed, k])`` only, so a
    frame is reproducible on its own (spec P16).

    Notes:
        §10.4 gives only the sampling distance: about 1.5 mm at 0.5 m and 5 cm at 5 m; the
        exponent 1.523 = log(50/1.5)/log(10) fits both (spec §2.1). The axial noise and the
        edge dropouts are [NOT GIVEN] in the dissertation: the noise is the published Kinect
        v1 model of Nguyen, Izadi and Lovell (3DIMPVT 2012) [EXTERNAL], sigma_z = 0.0012 +
        0.0019 (z - 0.4)^2 m for surfaces facing the camera; dropouts at depth discontinuities
        are the IR-shadow / mixed-pixel behaviour of structured light [EXTERNAL, qualitative];
        their rate is our choice.
    """

    enabled: bool = True
    """Apply the model. On by default in Ch. 10 (the dissertation runs on a real Kinect);
    False passes the rendered (exact) depth through."""
    seed: int = 0
    """Seed of the noise; the draw of frame k depends only on (seed, k)."""
    quantize: bool = True
    """Round to the depth ladder of step s(z) (§10.4: "sampling distance")."""
    step_ref_m: float = 1.5e-3
    """s(z) at the reference depth: 1.5 mm at 0.5 m (§10.4)."""
    step_ref_depth_m: float = 0.5
    """The reference depth of step_ref_m (§10.4: 0.5 m)."""
    step_exponent: float = 1.523
    """Exponent of s(z): 1.523 gives 5 cm at 5 m, the second figure of §10.4 (spec §2.1)."""
    sigma_const_m: float = 0.0012
    """Constant part of the axial noise std [NOT GIVEN; Nguyen et al. 2012, EXTERNAL]."""
    sigma_quad_per_m: float = 0.0019
    """Quadratic coefficient of the axial noise std, 1/m [NOT GIVEN; Nguyen et al. 2012]: the
    std grows with z^2 (~1 cm at 2.5 m)."""
    sigma_quad_offset_m: float = 0.4
    """Depth at which the quadratic term vanishes [NOT GIVEN; Nguyen et al. 2012]."""
    edge_jump_ratio: float = 0.05
    """A neighbour farther or nearer by more than this fraction of z marks a depth edge [NOT
    GIVEN]. 5 %: a floor seen at 20 deg grazing incidence steps by ~1 % per pixel at
    320x240, a person 0.5 m in front of the wall by 20 %."""
    edge_width_px: int = 1
    """Width of the edge band in pixels (1 = only the pixels at the discontinuity) [NOT GIVEN]."""
    edge_dropout_prob: float = 0.5
    """Probability that an edge pixel reads 0 (no data) [NOT GIVEN; Kinect v1 edges are
    ragged, about every other pixel missing]."""
    dropout_prob: float = 0.0
    """Probability that any valid pixel reads 0 [NOT GIVEN; off: Kinect v1 dropouts
    concentrate at edges and on dark/specular surfaces, which the scene does not have]."""

    def validate(self, where: str = "KinectNoiseConfig") -> None:
        if not isinstance(self.enabled, bool) or not isinstance(self.quantize, bool):
            raise ConfigError(f"{where}: enabled={self.enabled!r}, quantize={self.quantize!r} must be true or false")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer >= 0")
        check_positive(where, "step_ref_m", self.step_ref_m)
        check_positive(where, "step_ref_depth_m", self.step_ref_depth_m)
        check_positive(where, "step_exponent", self.step_exponent)
        check_positive(where, "sigma_const_m", self.sigma_const_m, allow_zero=True)
        check_positive(where, "sigma_quad_per_m", self.sigma_quad_per_m, allow_zero=True)
        if not math.isfinite(self.sigma_quad_offset_m):
            raise ConfigError(f"{where}.sigma_quad_offset_m={self.sigma_quad_offset_m!r} must be finite")
        check_positive(where, "edge_jump_ratio", self.edge_jump_ratio)
        if not isinstance(self.edge_width_px, int) or self.edge_width_px < 1:
            raise ConfigError(f"{where}.edge_width_px={self.edge_width_px!r} must be an integer >= 1")
        for name in ("edge_dropout_prob", "dropout_prob"):
            p = getattr(self, name)
            if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
                raise ConfigError(f"{where}.{name}={p!r} must be a probability in [0, 1]")


@dataclasses.dataclass
class ObstacleCloudConfig:
    """The obstacle-set extraction (10.8) and the closest-pair search (10.9) (§10.3, Fig. 10.6).

    ``O^b = {p in X_BC K^c : dist(p, R^b ∪ M^b) >= r_f} ∩ Crop``, voxel-downsampled, then the
    closest pair between ``R^b`` (without ``excluded_links``) and ``O^b``.

    Notes:
        The dissertation gives none of these numbers: it writes (10.8) as an exact set
        difference and is silent on the floor, the voxel size, the twin's sampling and the
        links searched. The defaults are spec-ch10 §2.4 / §5.3 items 9-10 unless marked
        otherwise. ``M^b = ∅`` in the experiment (§10.4), so the manipulation volume is an
        argument of :func:`extract_obstacles`, not a config field.
    """

    filter_radius_m: float = 0.03
    """r_f of (10.8) [NOT GIVEN; spec §2.4: 0.03]: camera points closer than r_f to the twin are
    the robot. It must exceed the twin's covering radius plus the depth noise (3 sigma ~ 2 cm at
    2 m) and stay well below the 0.12 m safety distance: the perceived distance can never be
    below ~r_f (spec P3)."""
    voxel_size_m: float = 0.01
    """Voxel edge of the down-sampling [NOT GIVEN; spec §2.4: 1 cm]; 0 = no down-sampling."""
    voxel_method: str = "numpy"
    """"numpy" (centroid per voxel, sort-based) or "open3d" (``voxel_down_sample``)."""
    crop_z_min_m: float = 0.05
    """Lowest kept point, base-frame z [NOT IN DISS.; spec §2.4(a) proposes floor + 0.02 m]:
    removes the floor. 5 cm because the Kinect noise at 3-4 m (sigma 1.5-2.5 cm along the ray,
    ~40 % of it vertical at the camera's depression angle) lifts floor points above 2 cm:
    measured at 320x240, ~117 floor voxels per frame survive z > 2 cm (before DBSCAN), ~4 z > 5 cm."""
    crop_z_max_m: float = 2.5
    """Highest kept point, base-frame z [NOT IN DISS.]: above any person's head."""
    crop_radius_m: float = 1.5
    """Keep points with ||p_xy|| < crop_radius_m about the base z axis [NOT IN DISS.; spec
    §2.4(a): 1.5 m, the Panda's 0.855 m reach plus the influence distance 0.3 m and margin];
    0 = no radial crop (walls and the far floor then stay in: spec P2)."""
    crop_box_min: list[float] = dataclasses.field(default_factory=list)
    """Optional axis-aligned box in the base frame, lower corner [x, y, z] m; empty = no box."""
    crop_box_max: list[float] = dataclasses.field(default_factory=list)
    """Upper corner of the optional box; empty = no box (give both or neither)."""
    plane_removal: bool = False
    """Also remove the dominant plane by RANSAC (open3d ``segment_plane``; spec §2.4(b)), e.g. a
    table the crop cannot cut. Off: the floor crop suffices in the default scene."""
    plane_distance_m: float = 0.01
    """RANSAC inlier distance (spec §2.4: 0.01 m)."""
    plane_iterations: int = 200
    """RANSAC iterations."""
    plane_min_points: int = 2000
    """Remove the plane only if it has at least this many inliers (a person's torso is no
    plane of that size at 1 cm voxels) [NOT GIVEN]."""
    plane_seed: int = 0
    """Seed of open3d's RANSAC (``o3d.utility.random.seed``)."""
    dbscan: bool = True
    """Drop DBSCAN noise points (open3d ``cluster_dbscan``; spec §2.4 "optional"). On by
    default here [NOT IN DISS.]: the depth noise leaves a few isolated robot and floor points
    beyond r_f and the crop, which would otherwise be obstacles (spec P3)."""
    dbscan_eps_m: float = 0.03
    """DBSCAN neighbourhood radius [NOT GIVEN; spec §2.4 suggests 0.05 m]. 3 cm: at 1 cm voxels
    a noisy surface has ~25 points within 3 cm, an isolated noise survivor none; measured on
    320x240 frames it keeps 99.5 % of the person at a third of the cost of 0.05 m (19 ms)."""
    dbscan_min_points: int = 8
    """DBSCAN core-point count [NOT GIVEN; spec §2.4 suggests 20 with eps 0.05]; clusters with
    fewer points vanish. 8 of the ~25 neighbours of a surface point (so surface borders stay)."""
    twin_spacing_m: float = 0.01
    """Side of the twin's surface-sampling cells (spec §2.4: <= 1 cm, below r_f); every
    surface point lies within sqrt(2) twin_spacing_m of a sample."""
    twin_jitter: float = 1.0
    """Jitter of the samples inside their cells: 1 = uniform in the cell (stratified random,
    seeded), 0 = cell centres (deterministic lattice)."""
    twin_seed: int = 0
    """Seed of the twin's surface sampling (spec P16)."""
    excluded_links: list[int] = dataclasses.field(default_factory=lambda: [0])
    """Links (twin indices) left out of the closest-pair search (10.9); link 0 (the base) has
    a zero Jacobian and cannot move away (spec §2.4(d), P7). They are still removed from K."""
    max_distance_m: float = 0.0
    """Optional bound of the closest-pair search (spec §5.3 item 10 suggests 1.0 m): beyond it
    Λ = +inf and valid = 0. 0 = unbounded (the default: Λ is also a logged figure)."""
    noise: KinectNoiseConfig = dataclasses.field(default_factory=KinectNoiseConfig)
    """The depth model applied to every frame before back-projection (on by default)."""
    pixel_stride: int = 1
    """Use every pixel_stride-th row and column of the depth image (1 = all)."""

    def validate(self, where: str = "ObstacleCloudConfig") -> None:
        check_positive(where, "filter_radius_m", self.filter_radius_m)
        check_positive(where, "voxel_size_m", self.voxel_size_m, allow_zero=True)
        if self.voxel_method not in ("numpy", "open3d"):
            raise ConfigError(f"{where}.voxel_method={self.voxel_method!r} must be 'numpy' or 'open3d'")
        for name in ("crop_z_min_m", "crop_z_max_m"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{where}.{name}={getattr(self, name)!r} must be finite")
        if not self.crop_z_min_m < self.crop_z_max_m:
            raise ConfigError(f"{where}: crop_z_min_m={self.crop_z_min_m!r} must be < crop_z_max_m="
                              f"{self.crop_z_max_m!r}")
        check_positive(where, "crop_radius_m", self.crop_radius_m, allow_zero=True)
        if bool(self.crop_box_min) != bool(self.crop_box_max):
            raise ConfigError(f"{where}: crop_box_min={self.crop_box_min!r}, crop_box_max={self.crop_box_max!r}: "
                              "give both corners or neither")
        if self.crop_box_min:
            lo = as_vector(where, "crop_box_min", self.crop_box_min, size=3)
            hi = as_vector(where, "crop_box_max", self.crop_box_max, size=3)
            if np.any(lo >= hi):
                raise ConfigError(f"{where}: crop_box_min={self.crop_box_min!r} must be < crop_box_max="
                                  f"{self.crop_box_max!r} in every coordinate")
        for name in ("plane_removal", "dbscan"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{where}.{name}={getattr(self, name)!r} must be true or false")
        check_positive(where, "plane_distance_m", self.plane_distance_m)
        check_positive(where, "dbscan_eps_m", self.dbscan_eps_m)
        for name, lo in (("plane_iterations", 1), ("plane_min_points", 3), ("dbscan_min_points", 1),
                         ("pixel_stride", 1), ("plane_seed", 0), ("twin_seed", 0)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ConfigError(f"{where}.{name}={v!r} must be an integer >= {lo}")
        check_positive(where, "twin_spacing_m", self.twin_spacing_m)
        if not 0.0 <= self.twin_jitter <= 1.0:
            raise ConfigError(f"{where}.twin_jitter={self.twin_jitter!r} must be in [0, 1]")
        if math.sqrt(2.0) * self.twin_spacing_m >= self.filter_radius_m:
            raise ConfigError(f"{where}: twin_spacing_m={self.twin_spacing_m!r} must be < filter_radius_m / sqrt(2) "
                              f"= {self.filter_radius_m / math.sqrt(2.0):.4g} (the twin must be denser than r_f)")
        if any(not isinstance(k, int) or isinstance(k, bool) or k < 0 for k in self.excluded_links):
            raise ConfigError(f"{where}.excluded_links={self.excluded_links!r} must be link indices >= 0")
        check_positive(where, "max_distance_m", self.max_distance_m, allow_zero=True)
        self.noise.validate(f"{where}.noise")


# =============================================================================== depth model
def frame_rng(seed: int, frame_index: int) -> np.random.Generator:
    """The generator of frame ``frame_index``: ``default_rng([seed, frame_index])`` (P16)."""
    if int(frame_index) != frame_index or frame_index < 0:
        raise ConfigError(f"frame_rng: frame_index={frame_index!r} must be an integer >= 0")
    return np.random.default_rng([int(seed), int(frame_index)])


def quantization_step(z, config: KinectNoiseConfig):
    """``s(z) = step_ref_m (z / step_ref_depth_m)^step_exponent`` (§10.4; spec §2.1)."""
    return config.step_ref_m * (np.asarray(z, dtype=float) / config.step_ref_depth_m) ** config.step_exponent


def _ladder(z, c: KinectNoiseConfig):
    # u(z) = ∫ dz / s(z): du/dz = 1/s(z), so consecutive integers of u are s(z) apart.
    p, z0, s0 = c.step_exponent, c.step_ref_depth_m, c.step_ref_m
    if abs(p - 1.0) < 1e-12:
        return (z0 / s0) * np.log(z / z0)
    return z0 / (s0 * (1.0 - p)) * (z / z0) ** (1.0 - p)


def _ladder_inverse(u, c: KinectNoiseConfig):
    p, z0, s0 = c.step_exponent, c.step_ref_depth_m, c.step_ref_m
    if abs(p - 1.0) < 1e-12:
        return z0 * np.exp(u * s0 / z0)
    return z0 * (u * s0 * (1.0 - p) / z0) ** (1.0 / (1.0 - p))


def quantize_depth(z, config: KinectNoiseConfig) -> np.ndarray:
    """Rounds depths ``z > 0`` to the nearest level of the ladder whose local step is ``s(z)``."""
    z = np.asarray(z, dtype=float)
    return _ladder_inverse(np.rint(_ladder(z, config)), config)


def axial_sigma(z, config: KinectNoiseConfig):
    """Axial noise std ``sigma(z) = sigma_const + sigma_quad (z - offset)^2`` (Nguyen et al. 2012)."""
    z = np.asarray(z, dtype=float)
    return config.sigma_const_m + config.sigma_quad_per_m * (z - config.sigma_quad_offset_m) ** 2


def depth_edges(depth, jump_ratio: float, width_px: int = 1) -> np.ndarray:
    """Boolean mask of valid pixels on a depth edge.

    A valid pixel is on an edge when one of its 4 neighbours is invalid (0, inf or NaN) or
    differs from it by more than ``jump_ratio * z``. The mask is then dilated by
    ``width_px - 1`` pixels (4-connected) and restricted to valid pixels. The image border is
    not an edge.
    """
    z = np.asarray(depth, dtype=float)
    if z.ndim == 3:
        z = z[:, :, 0]
    valid = np.isfinite(z) & (z > 0.0)
    zz = np.where(valid, z, np.nan)
    edge = np.zeros(z.shape, dtype=bool)
    thr = jump_ratio * np.where(valid, z, 0.0)
    with np.errstate(invalid="ignore"):
        # A NaN difference (an invalid neighbour) fails the <= test, so it counts as a jump.
        rows = ~(np.abs(zz[1:, :] - zz[:-1, :]) <= np.minimum(thr[1:, :], thr[:-1, :]))
        cols = ~(np.abs(zz[:, 1:] - zz[:, :-1]) <= np.minimum(thr[:, 1:], thr[:, :-1]))
    edge[1:, :] |= rows
    edge[:-1, :] |= rows
    edge[:, 1:] |= cols
    edge[:, :-1] |= cols
    if width_px > 1:
        from scipy.ndimage import binary_dilation

        edge = binary_dilation(edge, iterations=int(width_px) - 1)
    return edge & valid


def kinect_noise(depth, config: KinectNoiseConfig, frame_index: int) -> np.ndarray:
    """The Kinect v1 depth model (§10.4) applied to one frame; see :class:`KinectNoiseConfig`.

    Args:
        depth: ``(H, W)`` (or ``(H, W, 1)``) depth in metres; invalid pixels (0, +inf, NaN)
            are returned unchanged.
        config: the model.
        frame_index: ``k`` of the frame; the draw depends only on ``(config.seed, k)``.

    Returns:
        ``(H, W)`` float32 noisy depth; dropped pixels are 0.
    """
    z = np.asarray(depth, dtype=float)
    if z.ndim == 3:
        z = z[:, :, 0]
    if not config.enabled:
        return z.astype(np.float32)
    rng = frame_rng(config.seed, frame_index)
    # Fixed draw order and sizes: one normal and two uniforms per pixel, whatever the image.
    n = rng.standard_normal(z.shape, dtype=np.float32)
    u_edge = rng.random(z.shape, dtype=np.float32)
    u_any = rng.random(z.shape, dtype=np.float32)
    valid = np.isfinite(z) & (z > 0.0)
    out = z.copy()
    zv = z[valid]
    noisy = zv + axial_sigma(zv, config) * n[valid]
    noisy = np.maximum(noisy, 1e-6)
    if config.quantize:
        noisy = quantize_depth(noisy, config)
    out[valid] = noisy
    drop = np.zeros(z.shape, dtype=bool)
    if config.edge_dropout_prob > 0.0:
        drop |= depth_edges(z, config.edge_jump_ratio, config.edge_width_px) & (u_edge < config.edge_dropout_prob)
    if config.dropout_prob > 0.0:
        drop |= valid & (u_any < config.dropout_prob)
    out[drop] = 0.0
    return out.astype(np.float32)


# =============================================================================== twin sampling
_KINDS = ("sphere", "cylinder", "capsule", "box")


def _check_shape(kind: str, dims) -> tuple:
    d = tuple(float(v) for v in dims)
    want = {"sphere": 1, "cylinder": 2, "capsule": 2, "box": 3}
    if kind not in want:
        raise ConfigError(f"twin shape kind={kind!r} must be one of {_KINDS}")
    if len(d) != want[kind] or not all(math.isfinite(v) and v > 0 for v in d):
        raise ConfigError(f"twin shape {kind!r}: dims={list(dims)!r} must be {want[kind]} finite numbers > 0")
    return d


def shape_area(kind: str, dims) -> float:
    """Surface area of a primitive (Drake conventions: cylinder/capsule ``(radius, length)``
    along z, the capsule's length without its caps; box ``(x, y, z)`` full sizes)."""
    d = _check_shape(kind, dims)
    if kind == "sphere":
        return 4.0 * math.pi * d[0] ** 2
    if kind == "cylinder":
        r, L = d
        return 2.0 * math.pi * r * L + 2.0 * math.pi * r * r
    if kind == "capsule":
        r, L = d
        return 2.0 * math.pi * r * L + 4.0 * math.pi * r * r
    a, b, c = d
    return 2.0 * (a * b + b * c + a * c)


def _cells(length: float, h: float) -> int:
    return max(1, int(math.ceil(length / h - 1e-9)))


def _frac(rng, n: int, jitter: float) -> np.ndarray:
    """Positions inside n unit cells: 0.5 +- jitter/2."""
    if jitter == 0.0 or rng is None:
        return np.full(n, 0.5)
    return 0.5 + jitter * (rng.random(n) - 0.5)


def _rect(a: float, b: float, h: float, rng, jitter: float) -> np.ndarray:
    """Stratified samples of the rectangle [-a/2, a/2] x [-b/2, b/2]: (N, 2)."""
    na, nb = _cells(a, h), _cells(b, h)
    i, j = np.meshgrid(np.arange(na), np.arange(nb), indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
    s = (i + _frac(rng, i.size, jitter)) / na * a - 0.5 * a
    t = (j + _frac(rng, j.size, jitter)) / nb * b - 0.5 * b
    return np.column_stack([s, t])


def _lateral(r: float, L: float, h: float, rng, jitter: float) -> np.ndarray:
    """The side of a cylinder of radius r, z in [-L/2, L/2]; uniform in (phi, z) is uniform in area."""
    st = _rect(2.0 * math.pi * r, L, h, rng, jitter)
    phi = st[:, 0] / r
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), st[:, 1]])


def _disc(r: float, z0: float, h: float, rng, jitter: float) -> np.ndarray:
    """A disc of radius r in the plane z = z0: rings of width <= h, cells of arc <= h."""
    nr = _cells(r, h)
    pts = []
    for i in range(nr):
        lo, hi = r * i / nr, r * (i + 1) / nr
        nphi = _cells(2.0 * math.pi * hi, h)
        w = _frac(rng, nphi, jitter)
        rho = np.sqrt(lo * lo + w * (hi * hi - lo * lo))          # uniform in area within the ring
        phi = (np.arange(nphi) + _frac(rng, nphi, jitter)) * (2.0 * math.pi / nphi)
        pts.append(np.column_stack([rho * np.cos(phi), rho * np.sin(phi), np.full(nphi, z0)]))
    return np.vstack(pts)


def _sphere_zone(r: float, th0: float, th1: float, zc: float, h: float, rng, jitter: float) -> np.ndarray:
    """The zone th0 <= polar angle <= th1 of a sphere of radius r centred at (0, 0, zc):
    bands of polar arc <= h, cells of arc <= h; uniform in (cos th, phi) is uniform in area."""
    nb = _cells(r * (th1 - th0), h)
    pts = []
    for k in range(nb):
        a, b = th0 + (th1 - th0) * k / nb, th0 + (th1 - th0) * (k + 1) / nb
        s_max = 1.0 if a <= 0.5 * math.pi <= b else max(math.sin(a), math.sin(b))
        nphi = _cells(2.0 * math.pi * r * s_max, h)
        w = _frac(rng, nphi, jitter)
        c = math.cos(a) + w * (math.cos(b) - math.cos(a))
        s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
        phi = (np.arange(nphi) + _frac(rng, nphi, jitter)) * (2.0 * math.pi / nphi)
        pts.append(np.column_stack([r * s * np.cos(phi), r * s * np.sin(phi), zc + r * c]))
    return np.vstack(pts)


def sample_shape_surface(kind: str, dims, spacing: float, rng: Optional[np.random.Generator] = None,
                         jitter: float = 1.0) -> np.ndarray:
    """Stratified, area-uniform samples of a primitive's surface, in the primitive's frame.

    The surface is cut into cells whose sides (arc lengths) are at most ``spacing`` (the
    number of cells is ``area / spacing^2`` up to rounding up per row), and one point is drawn
    per cell, uniformly in area inside it (``jitter = 1``; ``jitter = 0``: the cell centre).
    So the sample count is proportional to the area, and every surface point lies within one
    cell diagonal, ``sqrt(2) spacing``, of a sample.

    Args:
        kind: ``"sphere"``, ``"cylinder"``, ``"capsule"`` or ``"box"`` (see :func:`shape_area`).
        dims: its dimensions in m.
        spacing: cell side in m (> 0).
        rng: the generator for the jitter (None = cell centres).
        jitter: in [0, 1].
    """
    d = _check_shape(kind, dims)
    h = check_positive("sample_shape_surface", "spacing", spacing)
    if kind == "sphere":
        return _sphere_zone(d[0], 0.0, math.pi, 0.0, h, rng, jitter)
    if kind in ("cylinder", "capsule"):
        r, L = d
        side = _lateral(r, L, h, rng, jitter)
        if kind == "cylinder":
            return np.vstack([side, _disc(r, 0.5 * L, h, rng, jitter), _disc(r, -0.5 * L, h, rng, jitter)])
        return np.vstack([side, _sphere_zone(r, 0.0, 0.5 * math.pi, 0.5 * L, h, rng, jitter),
                          _sphere_zone(r, 0.5 * math.pi, math.pi, -0.5 * L, h, rng, jitter)])
    a, b, c = d
    faces = []
    for axis, (u, v, w) in enumerate(((b, c, a), (a, c, b), (a, b, c))):
        for sgn in (1.0, -1.0):
            st = _rect(u, v, h, rng, jitter)
            p = np.empty((st.shape[0], 3))
            others = [k for k in range(3) if k != axis]
            p[:, others[0]], p[:, others[1]] = st[:, 0], st[:, 1]
            p[:, axis] = sgn * 0.5 * w
            faces.append(p)
    return np.vstack(faces)


def shape_signed_distance(points_G, kind: str, dims) -> np.ndarray:
    """Signed distance of ``(N, 3)`` points (in the primitive's frame) to a primitive (< 0 inside)."""
    d = _check_shape(kind, dims)
    P = np.atleast_2d(np.asarray(points_G, dtype=float))
    if kind == "sphere":
        return np.linalg.norm(P, axis=1) - d[0]
    if kind == "capsule":
        r, L = d
        z = np.clip(P[:, 2], -0.5 * L, 0.5 * L)
        return np.sqrt(P[:, 0] ** 2 + P[:, 1] ** 2 + (P[:, 2] - z) ** 2) - r
    if kind == "cylinder":
        r, L = d
        q = np.column_stack([np.hypot(P[:, 0], P[:, 1]) - r, np.abs(P[:, 2]) - 0.5 * L])
    else:
        q = np.abs(P) - 0.5 * np.asarray(d)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


@dataclasses.dataclass(frozen=True, eq=False)
class TwinShape:
    """One primitive of the digital twin, fixed to link ``link`` at ``X_LG`` (4x4)."""

    link: int
    kind: str
    dims: tuple
    X_LG: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class RobotCloud:
    """The posed twin ``R^b``: points in the base frame, their link indices and the same points
    in their link frames (the ``p_r^L`` the Jacobian of (10.12) needs)."""

    points: np.ndarray
    labels: np.ndarray
    points_local: np.ndarray

    @classmethod
    def empty(cls) -> "RobotCloud":
        return cls(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros((0, 3)))

    def __len__(self) -> int:
        return int(self.points.shape[0])


def invert_transform(X) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    T = np.asarray(X, dtype=float)
    if T.shape != (4, 4):
        raise ConfigError(f"invert_transform: shape {T.shape}; expected (4, 4)")
    R, p = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ p
    return out


class RobotTwin:
    """The robot's digital twin as surface samples per link (the "3D Model" of Fig. 10.6).

    ``R^b(q) = ∪_l X_BL_l(q) P_l`` (spec §5.3 item 7): ``P_l`` are samples of link ``l``'s
    primitives (:func:`sample_shape_surface`, seeded, stratified, area-uniform) in the link
    frame. Samples that lie deeper than ``cull_depth_m`` inside another primitive of the same
    link are dropped (they can never be seen and are never the closest point).

    Args:
        link_names: names of the links, index = link label.
        shapes: the primitives, each with its link index.
        spacing: cell side of the sampling (m).
        seed: seed of the jitter.
        jitter: in [0, 1] (see :func:`sample_shape_surface`).
        cull_depth_m: culling depth (m); negative = keep every sample.
    """

    def __init__(self, link_names, shapes, *, spacing: float = 0.01, seed: int = 0, jitter: float = 1.0,
                 cull_depth_m: float = 0.002):
        self.link_names = [str(n) for n in link_names]
        self.spacing = check_positive("RobotTwin", "spacing", spacing)
        if not 0.0 <= jitter <= 1.0:
            raise ConfigError(f"RobotTwin: jitter={jitter!r} must be in [0, 1]")
        nl = len(self.link_names)
        rng = np.random.default_rng(int(seed))
        self.shapes = list(shapes)
        per_link: list[list[np.ndarray]] = [[] for _ in range(nl)]
        for s in self.shapes:
            if not 0 <= s.link < nl:
                raise ConfigError(f"RobotTwin: shape link={s.link!r} must index link_names (0..{nl - 1})")
            T = np.asarray(s.X_LG, dtype=float)
            P = sample_shape_surface(s.kind, s.dims, spacing, rng, jitter) @ T[:3, :3].T + T[:3, 3]
            if cull_depth_m >= 0.0:
                keep = np.ones(P.shape[0], dtype=bool)
                for o in self.shapes:
                    if o is s or o.link != s.link:
                        continue
                    To = np.asarray(o.X_LG, dtype=float)
                    local = (P - To[:3, 3]) @ To[:3, :3]
                    keep &= shape_signed_distance(local, o.kind, o.dims) >= -cull_depth_m
                P = P[keep]
            per_link[s.link].append(P)
        pts, labels = [], []
        self.link_slices = []
        start = 0
        for link in range(nl):
            P = np.vstack(per_link[link]) if per_link[link] else np.zeros((0, 3))
            pts.append(P)
            labels.append(np.full(P.shape[0], link, dtype=np.int64))
            self.link_slices.append(slice(start, start + P.shape[0]))
            start += P.shape[0]
        self.points_local = np.vstack(pts)
        self.labels = np.concatenate(labels)

    @property
    def num_links(self) -> int:
        return len(self.link_names)

    def __len__(self) -> int:
        return int(self.points_local.shape[0])

    def pose(self, link_transforms) -> RobotCloud:
        """``R^b`` for the link poses ``X_BL`` (a sequence of ``num_links`` 4x4 matrices)."""
        X = list(link_transforms)
        if len(X) != self.num_links:
            raise ConfigError(f"RobotTwin.pose: {len(X)} link transforms; expected {self.num_links}")
        out = np.empty_like(self.points_local)
        for T, sl in zip(X, self.link_slices):
            T = np.asarray(T, dtype=float)
            np.matmul(self.points_local[sl], T[:3, :3].T, out=out[sl])
            out[sl] += T[:3, 3]
        return RobotCloud(points=out, labels=self.labels, points_local=self.points_local)


# ----------------------------------------------------------------------------- the Panda's twin
#: Twin link order of the Panda: label k = ``PANDA_LINK_NAMES[k]`` (link 0 = base ... link 8 =
#: flange); ``panda_hand`` (label 9) only with the hand.
PANDA_LINK_NAMES = tuple(f"panda_link{i}" for i in range(9))


def panda_twin_shapes(*, hand: bool = False, which: str = "visual") -> tuple[list[str], list[TwinShape]]:
    """The primitives of our Panda model (:data:`model.LINK_GEOMETRY`) as twin shapes.

    Args:
        hand: include the Franka Hand (fixed fingers) as link ``panda_hand`` (label 9).
        which: ``"visual"`` (default: every shape the camera renders, joint caps included, so
            the twin explains every robot pixel) or ``"collision"`` (the collision primitives).
    """
    from dnnism_drake.plants.panda import model
    from dnnism_drake.plants.panda.kinematics import rpy_to_matrix

    if which not in ("visual", "collision"):
        raise ConfigError(f"panda_twin_shapes: which={which!r} must be 'visual' or 'collision'")
    names = list(PANDA_LINK_NAMES) + (["panda_hand"] if hand else [])
    geometry = dict(model.LINK_GEOMETRY)
    if hand:
        geometry["panda_hand"] = model.HAND_GEOMETRY
    shapes = []
    for k, name in enumerate(names):
        for kind, dims, xyz, rpy, mat, collide in geometry[name]:
            if (which == "visual" and mat is None) or (which == "collision" and not collide):
                continue
            T = np.eye(4)
            T[:3, :3] = rpy_to_matrix(rpy)
            T[:3, 3] = xyz
            shapes.append(TwinShape(link=k, kind=kind, dims=tuple(dims), X_LG=T))
    return names, shapes


def panda_twin(*, spacing: float = 0.01, seed: int = 0, jitter: float = 1.0, hand: bool = False,
               which: str = "visual") -> RobotTwin:
    """The digital twin of our Panda (see :func:`panda_twin_shapes`)."""
    names, shapes = panda_twin_shapes(hand=hand, which=which)
    return RobotTwin(names, shapes, spacing=spacing, seed=seed, jitter=jitter)


def panda_link_transforms(q, *, hand: bool = False) -> list[np.ndarray]:
    """``X_B L_l(q)`` of the twin links (base = ``panda_link0``), from the modified-DH chain (4.3).

    ``q``: the 7 joint angles (locked joints at their angle). Returns 9 (10 with the hand)
    4x4 matrices in the order of :data:`PANDA_LINK_NAMES`.
    """
    from dnnism_drake.plants.panda.kinematics import forward_kinematics, rot_z
    from dnnism_drake.plants.panda.parameters import EE_YAW

    frames = [np.eye(4)] + forward_kinematics(q)
    if hand:
        T = np.eye(4)
        T[:3, :3] = rot_z(EE_YAW)
        frames.append(frames[-1] @ T)
    return frames


# =============================================================================== obstacle extraction
@dataclasses.dataclass(frozen=True, eq=False)
class ObstacleExtraction:
    """The result of :func:`extract_obstacles`: ``O^b`` and the point counts after each stage."""

    points: np.ndarray
    """``O^b`` (N, 3), base frame."""
    counts: dict
    """``input``, ``cropped``, ``voxels``, ``plane`` (after plane removal), ``filtered`` (after
    (10.8)), ``output`` (after DBSCAN)."""


def crop_mask(points_B, config: ObstacleCloudConfig) -> np.ndarray:
    """Workspace crop in the base frame (spec §2.4(a)): ``crop_z_min_m < z < crop_z_max_m``,
    ``||p_xy|| < crop_radius_m`` (if > 0) and inside the optional box."""
    P = np.asarray(points_B, dtype=float).reshape(-1, 3)
    z = P[:, 2]
    keep = (z > config.crop_z_min_m) & (z < config.crop_z_max_m)
    if config.crop_radius_m > 0.0:
        keep &= P[:, 0] ** 2 + P[:, 1] ** 2 < config.crop_radius_m ** 2
    if config.crop_box_min:
        lo = np.asarray(config.crop_box_min, dtype=float)
        hi = np.asarray(config.crop_box_max, dtype=float)
        keep &= np.all((P > lo) & (P < hi), axis=1)
    return keep


def voxel_downsample(points, voxel: float, method: str = "numpy") -> np.ndarray:
    """One point per occupied voxel of edge ``voxel``: the centroid of its points.

    ``"numpy"``: voxels ``floor(p / voxel)``, output sorted by voxel index (deterministic);
    ``"open3d"``: ``PointCloud.voxel_down_sample``. ``voxel = 0`` returns the points.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    if voxel <= 0.0 or P.shape[0] == 0:
        return P.copy()
    if method == "open3d":
        import open3d as o3d

        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
        return np.asarray(pc.voxel_down_sample(float(voxel)).points).copy()
    if method != "numpy":
        raise ConfigError(f"voxel_downsample: method={method!r} must be 'numpy' or 'open3d'")
    idx = np.floor(P / voxel).astype(np.int64)
    idx -= idx.min(axis=0)
    span = idx.max(axis=0) + 1
    key = (idx[:, 0] * span[1] + idx[:, 1]) * span[2] + idx[:, 2]
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    out = np.empty((counts.size, 3))
    for k in range(3):
        out[:, k] = np.bincount(inv, weights=P[:, k], minlength=counts.size) / counts
    return out


def remove_near(points, reference, radius: float) -> np.ndarray:
    """Mask of the points whose distance to the ``reference`` set is ``>= radius`` (10.8).

    A ``cKDTree`` on ``reference`` queried with ``distance_upper_bound = radius``; an empty
    reference keeps everything.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    R = np.asarray(reference, dtype=float).reshape(-1, 3)
    if P.shape[0] == 0 or R.shape[0] == 0:
        return np.ones(P.shape[0], dtype=bool)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(R, balanced_tree=False, compact_nodes=False).query(P, k=1, distance_upper_bound=float(radius))
    return d >= radius


def remove_plane(points, config: ObstacleCloudConfig) -> np.ndarray:
    """Mask of the points kept after removing the dominant RANSAC plane (open3d
    ``segment_plane``, seeded by ``plane_seed``), if it has ``>= plane_min_points`` inliers."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    keep = np.ones(P.shape[0], dtype=bool)
    if P.shape[0] < max(3, config.plane_min_points):
        return keep
    import open3d as o3d

    o3d.utility.random.seed(int(config.plane_seed))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    _, inliers = pc.segment_plane(distance_threshold=float(config.plane_distance_m), ransac_n=3,
                                  num_iterations=int(config.plane_iterations))
    if len(inliers) >= config.plane_min_points:
        keep[np.asarray(inliers, dtype=np.int64)] = False
    return keep


def remove_small_clusters(points, eps: float, min_points: int) -> np.ndarray:
    """Mask of the points DBSCAN assigns to a cluster (open3d ``cluster_dbscan``; noise = -1)."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    if P.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    labels = np.asarray(pc.cluster_dbscan(eps=float(eps), min_points=int(min_points), print_progress=False))
    return labels >= 0


def extract_obstacles(points_C, X_BC, robot_points_B, config: ObstacleCloudConfig,
                      manipulation_points_B=None) -> ObstacleExtraction:
    """The obstacle set ``O^b`` of one frame (10.8) with the static-scene removal of spec §2.4.

    ``O^b = DBSCAN( {p in Voxel(Crop(X_BC K^c)) : dist(p, R^b ∪ M^b) >= r_f} )``.

    Args:
        points_C: ``K^c`` (N, 3), camera frame.
        X_BC: 4x4 pose of the camera in the base frame.
        robot_points_B: ``R^b`` (M, 3), the posed twin (every link, link 0 included).
        config: the extraction parameters.
        manipulation_points_B: ``M^b`` (K, 3) or None (∅, as in §10.4).
    """
    T = np.asarray(X_BC, dtype=float)
    P = np.asarray(points_C, dtype=float).reshape(-1, 3)
    counts = {"input": int(P.shape[0])}
    P = P @ T[:3, :3].T + T[:3, 3]
    P = P[crop_mask(P, config)]
    counts["cropped"] = int(P.shape[0])
    P = voxel_downsample(P, config.voxel_size_m, config.voxel_method)
    counts["voxels"] = int(P.shape[0])
    if config.plane_removal:
        P = P[remove_plane(P, config)]
    counts["plane"] = int(P.shape[0])
    ref = np.asarray(robot_points_B, dtype=float).reshape(-1, 3)
    if manipulation_points_B is not None and len(manipulation_points_B):
        ref = np.vstack([ref, np.asarray(manipulation_points_B, dtype=float).reshape(-1, 3)])
    P = P[remove_near(P, ref, config.filter_radius_m)]
    counts["filtered"] = int(P.shape[0])
    if config.dbscan and P.shape[0]:
        P = P[remove_small_clusters(P, config.dbscan_eps_m, config.dbscan_min_points)]
    counts["output"] = int(P.shape[0])
    return ObstacleExtraction(points=np.ascontiguousarray(P), counts=counts)


# =============================================================================== closest pair
@dataclasses.dataclass(frozen=True, eq=False)
class NearestPair:
    """The closest robot-obstacle pair (10.3)/(10.9) and ``Λ`` (10.2).

    With no candidate (``valid = False``): ``distance = +inf``, points zero, ``link = -1``,
    indices -1.
    """

    distance: float
    p_robot: np.ndarray
    p_obstacle: np.ndarray
    link: int
    p_robot_local: np.ndarray
    robot_index: int
    obstacle_index: int
    valid: bool

    @classmethod
    def none(cls) -> "NearestPair":
        z = np.zeros(3)
        return cls(math.inf, z, z.copy(), -1, z.copy(), -1, -1, False)


def nearest_pair(robot: RobotCloud, obstacles, *, excluded_links=(0,), max_distance: float = 0.0) -> NearestPair:
    """``(p_r, p_o) = argmin_{a in R^b, b in O^b} ||a - b||`` (10.9), ``Λ = ||p_r - p_o||``.

    One ``cKDTree`` per call, on the smaller of the two sets, queried with every point of the
    other (nearest neighbour), then the argmin. Ties go to the lowest index.

    Args:
        robot: the posed twin ``R^b`` (its points of ``excluded_links`` are not candidates).
        obstacles: ``O^b`` (N, 3).
        excluded_links: link labels left out (default: link 0, spec P7).
        max_distance: > 0: only pairs closer than this count (else no pair).

    Returns:
        :class:`NearestPair`; ``robot_index`` indexes ``robot.points``, ``obstacle_index``
        indexes ``obstacles``.
    """
    O = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    cand = np.flatnonzero(~np.isin(robot.labels, np.asarray(list(excluded_links), dtype=np.int64)))
    if O.shape[0] == 0 or cand.size == 0:
        return NearestPair.none()
    from scipy.spatial import cKDTree

    R = robot.points[cand]
    bound = float(max_distance) if max_distance and max_distance > 0.0 else math.inf
    # The tree goes on the smaller set; the larger set queries it twice: a strided subset of
    # about 256 points gives an upper bound ub >= Λ, then every point queries with
    # distance_upper_bound just above ub. Most queries then stop at once (10x faster than one
    # unbounded pass at 14k x 5k points), and the minimum is exact: it is <= ub.
    if R.shape[0] <= O.shape[0]:
        small, large = R, O
    else:
        small, large = O, R
    tree = cKDTree(small, balanced_tree=False, compact_nodes=False)
    stride = max(1, large.shape[0] // 256)
    d0, _ = tree.query(large[::stride], k=1, distance_upper_bound=bound)
    ub = float(np.min(d0))
    if math.isfinite(ub):
        bound = min(bound, ub * (1.0 + 1e-9) + 1e-12)
    d, j = tree.query(large, k=1, distance_upper_bound=bound)
    i_large = int(np.argmin(d))
    i_small = int(j[i_large]) if math.isfinite(d[i_large]) else -1
    ir, io = (i_small, i_large) if small is R else (i_large, i_small)
    if i_small < 0:
        return NearestPair.none()
    k = int(cand[ir])
    return NearestPair(distance=float(np.linalg.norm(robot.points[k] - O[io])), p_robot=robot.points[k].copy(),
                       p_obstacle=O[io].copy(), link=int(robot.labels[k]),
                       p_robot_local=robot.points_local[k].copy(), robot_index=k, obstacle_index=io, valid=True)
