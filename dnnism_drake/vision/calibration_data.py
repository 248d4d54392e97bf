"""Synthetic Drake renders for the markerless camera-to-robot (HE) calibration of Ch. 10 (§10.2).

The chapter's CNNs are used once, to initialise the eye-to-hand calibration ``T_b^c`` (10.4)
(spec-ch10 §0, §2.2): a robot detector gives the box of (10.5) and a denoising autoencoder the
orientation of (10.6)-(10.7). This module is the rendering side of that pipeline:

* :class:`CalibrationSceneConfig`: the E1 scene (spec-ch10 §3.2): the library's Panda
  (:func:`~dnnism_drake.plants.panda.add_panda`, generated URDF, no network) welded at the
  world origin on a floor, one on-demand RGB-D camera (Kinect-like, ``fx = fy = 525`` at
  640x480), the calibration configurations ``q_hc,i`` and the camera-pose randomisation.
* :class:`CalibrationScene`: the diagram, built **once**; :meth:`CalibrationScene.render` sets
  the robot's ``q`` and the camera pose (``RgbdSensor.SetX_PB`` on the sensor's context: the
  pose is a parameter, so no rebuild) and returns RGB, depth, labels, the robot mask, its box,
  ``X_WC``, ``X_BC`` and ``T_b^c = X_CB``.
* :class:`RobotDetector` (spec §5.3 item 16) with the tiers of spec §5.4:
  :class:`OracleRobotDetector` (T0: the box of the robot-label pixels) and
  :class:`DepthForegroundDetector` (T1: empty-scene depth minus current depth, largest blob).
* :class:`CalibrationDatasetConfig` and :func:`generate_dataset` (spec §5.3 item 21): seeded,
  deterministic samples with procedural backgrounds (:func:`procedural_background`) composited
  behind the robot through the label mask, plus the backgrounds themselves as negatives.

Box convention everywhere: ``(u_min, v_min, u_max, v_max)`` in pixel indices, inclusive
(``u`` = column, ``v`` = row), the pixel-centre convention of :func:`camera.render_intrinsics`.
"""

import dataclasses
import math
import time
from typing import Optional, Protocol, runtime_checkable

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN, Q_READY

#: Spec-ch10 §2.2.2 proposal for the ``n_hc = 3`` symmetry-breaking configurations (rad).
Q_HC_DEFAULT = [
    [float(v) for v in Q_READY],
    [float(v) for v in Q_READY + np.array([0.6, 0.0, 0.0, 0.0, 0.8, 0.0, 0.0])],
    [float(v) for v in Q_READY + np.array([-0.6, 0.2, 0.0, 0.3, -0.8, 0.0, 0.0])],
]


@dataclasses.dataclass
class CalibrationSceneConfig:
    """The E1 calibration scene (spec-ch10 §3.2): Panda at the origin, floor, one camera.

    Notes:
        [NOT GIVEN] in the dissertation: the camera pose, the intrinsics, ``n_hc`` and the
        ``q_hc,i``; the defaults follow spec-ch10 §2.1, §2.2.2 and §3.2 E1.
    """

    width: int = 640
    """Image width, px (Kinect v1: 640x480, §10.4). ``ci()`` uses 160x120."""
    height: int = 480
    """Image height, px."""
    focal_px_at_640: float = 525.0
    """Focal length in px for a 640-wide image; scaled by ``width / 640`` for other sizes
    (same FOV). [NOT GIVEN]: the ROS/OpenNI Kinect default 525 (spec-ch10 §2.1)."""
    depth_min_m: float = 0.5
    """Nearest valid depth (spec-ch10 §2.1 proposes DepthRange(0.5, 5.0))."""
    depth_max_m: float = 5.0
    """Farthest valid depth (matches the 5 cm at 5 m sampling figure of §10.4)."""
    q_hc: list[list[float]] = dataclasses.field(default_factory=lambda: [list(q) for q in Q_HC_DEFAULT])
    """The calibration configurations ``q_hc,i`` (rad), one row of 7 each. [NOT GIVEN]
    (§10.2.2 only says they break the axial symmetry). Default (spec §2.2.2): ``q_ready`` (the
    regulation target of §10.4), ``q_ready`` with joint 1 +0.6 and joint 5 +0.8 (the arm turned
    left, the wrist twisted), and joint 1 -0.6, 2 +0.2, 4 +0.3, 5 -0.8 (turned right, reaching
    further): three distinct silhouettes, all inside Table C.1 and all above the floor."""
    base_xyz: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Position of ``panda_link0`` in world, m (spec E1: welded at the origin). The camera ranges
    and ``look_at`` are in world, so a moved base also moves the robot in the image."""
    base_yaw: float = 0.0
    """Yaw of the base about world z, rad (spec E1: 0)."""
    look_at: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.45])
    """World point the camera aims at: the middle of the robot's workspace (spec E1)."""
    look_at_jitter_m: float = 0.05
    """Half-width of a uniform per-axis jitter of ``look_at`` (m) so that the robot is not always
    centred. [NOT GIVEN]; 5 cm keeps the whole arm in view at 1.8 m."""
    distance_range_m: list[float] = dataclasses.field(default_factory=lambda: [1.8, 2.8])
    """Horizontal distance of the camera from the base axis, m (spec E1 1.8-2.8 m). [UNSURE]
    whether E1 means horizontal or 3-D distance: horizontal is used (the height is separate)."""
    height_range_m: list[float] = dataclasses.field(default_factory=lambda: [0.9, 1.5])
    """Camera height above the floor, m (spec E1: 0.9-1.5 m)."""
    azimuth_range_deg: list[float] = dataclasses.field(default_factory=lambda: [-60.0, 60.0])
    """Camera azimuth about the world z axis, measured from +x (the robot's front), deg (spec E1:
    +-60 deg; the example eye (2.2, -0.3, 1.2) is at -7.8 deg)."""
    floor_rgba: list[float] = dataclasses.field(default_factory=lambda: [0.82, 0.82, 0.78, 1.0])
    """Floor colour (the library's default floor)."""
    floor_z: float = 0.0
    """Height of the floor's top face in world, m (E1: 0, the base on the floor). A robot on a
    bench (the collision-avoidance scene of part 1: -0.75) has ``floor_z < 0`` and a bench."""
    bench_size_m: list[float] = dataclasses.field(default_factory=list)
    """``[x, y]`` of a bench under the base, from the floor up to z = 0 (empty: none)."""
    person: bool = False
    """Put a standing person (:class:`~dnnism_drake.hri.human.HumanBody`, label 100) in the
    scene: the robustness case of issue 13 (calibration normally happens in an empty
    workspace, spec §3.2 E1). The empty scene of the T1 detector has no person (a background
    captured before the person walked in)."""
    person_position: list[float] = dataclasses.field(default_factory=lambda: [0.35, -0.9, 0.0])
    """The person's floor point in world, m [NOT GIVEN]: beside the robot, 0.96 m from the base,
    in the view of the E1 cameras (which look at the base from +x within +-60°)."""
    person_yaw: float = 1.5707963267948966
    """The person's heading about world z, rad (pi/2: facing +y, i.e. towards the robot's side)."""
    empty_scene_renderer: bool = True
    """Also build the robot-free scene (floor + the same camera) whose depth is the empty-scene
    depth of :class:`DepthForegroundDetector` (T1). Costs one more depth render when asked for."""

    @classmethod
    def ci(cls, **overrides) -> "CalibrationSceneConfig":
        """The CI/test scene: 160x120 (same FOV, 16x fewer pixels)."""
        kw = dict(width=160, height=120)
        kw.update(overrides)
        return cls(**kw)

    def intrinsics(self) -> tuple[float, float, float, float]:
        """Nominal ``(fx, fy, cx, cy)`` of the ``CameraInfo`` (centre = size/2 - 0.5). Back-project
        rendered images with :meth:`CalibrationScene.render_intrinsics` instead (Drake's renders
        are half a pixel off this centre)."""
        f = self.focal_px_at_640 * self.width / 640.0
        return f, f, 0.5 * self.width - 0.5, 0.5 * self.height - 0.5

    def camera_config(self, position=None, look_at=None):
        """The :class:`~dnnism_drake.vision.camera.RgbdCameraConfig` (on demand, labels on)."""
        from dnnism_drake.vision.camera import RgbdCameraConfig

        fx, fy, cx, cy = self.intrinsics()
        return RgbdCameraConfig(enabled=True, width=self.width, height=self.height, fx=fx, fy=fy, cx=cx, cy=cy,
                                rate_hz=0.0, depth_min_m=self.depth_min_m, depth_max_m=self.depth_max_m,
                                position=list(position) if position is not None else [2.2, -0.3, 1.2],
                                look_at=list(look_at) if look_at is not None else list(self.look_at),
                                render_label=True)

    def sample_camera_pose(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draws ``(position, look_at)`` in world from the E1 ranges (uniform in each)."""
        d = rng.uniform(*self.distance_range_m)
        h = rng.uniform(*self.height_range_m)
        az = math.radians(rng.uniform(*self.azimuth_range_deg))
        position = np.array([d * math.cos(az), d * math.sin(az), h])
        target = np.asarray(self.look_at, float) + rng.uniform(-1.0, 1.0, 3) * self.look_at_jitter_m
        return position, target

    def validate(self) -> None:
        w = "CalibrationSceneConfig"
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not (8 <= v <= 4096):
                raise ConfigError(f"{w}.{name}={v!r} must be an integer in [8, 4096] px")
        if not (math.isfinite(self.focal_px_at_640) and self.focal_px_at_640 > 0):
            raise ConfigError(f"{w}.focal_px_at_640={self.focal_px_at_640!r} must be finite and > 0")
        if not (0.0 < self.depth_min_m < self.depth_max_m < 10.0):
            raise ConfigError(f"{w}: depth range [{self.depth_min_m!r}, {self.depth_max_m!r}] m must satisfy "
                              "0 < depth_min_m < depth_max_m < 10")
        q = np.asarray(self.q_hc, dtype=float) if len(self.q_hc) else np.zeros((0, 7))
        if q.ndim != 2 or q.shape[1] != 7 or q.shape[0] < 1:
            raise ConfigError(f"{w}.q_hc={self.q_hc!r} must be >= 1 rows of 7 joint angles")
        if np.any(~np.isfinite(q)) or np.any(q < Q_MIN) or np.any(q > Q_MAX):
            raise ConfigError(f"{w}.q_hc={self.q_hc!r} must lie within the Table C.1 limits "
                              f"{Q_MIN.tolist()} .. {Q_MAX.tolist()}")
        as_vector(w, "look_at", self.look_at, size=3)
        as_vector(w, "base_xyz", self.base_xyz, size=3)
        if not math.isfinite(self.base_yaw):
            raise ConfigError(f"{w}.base_yaw={self.base_yaw!r} must be finite (rad)")
        if not (0.0 <= self.look_at_jitter_m <= 0.5):
            raise ConfigError(f"{w}.look_at_jitter_m={self.look_at_jitter_m!r} must be in [0, 0.5] m")
        for name, lo_ok in (("distance_range_m", 0.6), ("height_range_m", 0.05), ("azimuth_range_deg", -180.0)):
            r = as_vector(w, name, getattr(self, name), size=2)
            if not (lo_ok <= r[0] <= r[1]) or (name == "azimuth_range_deg" and r[1] > 180.0):
                raise ConfigError(f"{w}.{name}={list(getattr(self, name))!r} must be [lo, hi] with "
                                  f"{lo_ok} <= lo <= hi" + (" <= 180" if name == "azimuth_range_deg" else ""))
        as_vector(w, "floor_rgba", self.floor_rgba, size=4)
        if not (math.isfinite(self.floor_z) and -2.0 < self.floor_z <= 0.0):
            raise ConfigError(f"{w}.floor_z={self.floor_z!r} must be in (-2, 0] m")
        if self.bench_size_m:
            b = as_vector(w, "bench_size_m", self.bench_size_m, size=2)
            if np.any(b <= 0) or self.floor_z >= 0.0:
                raise ConfigError(f"{w}.bench_size_m={list(self.bench_size_m)!r} must be two sizes > 0 m, with "
                                  "floor_z < 0 (the bench fills the gap up to the base)")
        if not isinstance(self.person, bool):
            raise ConfigError(f"{w}.person={self.person!r} must be true or false")
        as_vector(w, "person_position", self.person_position, size=3)
        if not math.isfinite(self.person_yaw):
            raise ConfigError(f"{w}.person_yaw={self.person_yaw!r} must be finite (rad)")


@dataclasses.dataclass
class CalibrationDatasetConfig:
    """A synthetic detector/encoder data set (spec-ch10 §3.1 sizes, §5.3 item 21).

    Notes:
        [NOT GIVEN] beyond the sizes: the dissertation's renders use photographed textures and
        three light types; here backgrounds are procedural (no downloads) and lighting is a cheap
        per-sample photometric jitter of the robot pixels (see ``light_gain_range``).
    """

    scene: CalibrationSceneConfig = dataclasses.field(default_factory=CalibrationSceneConfig)
    """The scene (image size, intrinsics, q_hc, camera ranges)."""
    num_samples: int = 2400
    """Number of positive images (§10.4: 2400 YOLOv3 images at 640x480). ``ci()``: 12."""
    num_backgrounds: int = 50
    """Size of the background pool (§10.4: 50 background images, also used as negatives)."""
    q_jitter_rad: float = 0.1
    """Half-width of a uniform per-joint perturbation of the chosen ``q_hc,i`` (rad), clipped to
    Table C.1, so a detector sees more than three silhouettes. [NOT GIVEN]; 0 = exact q_hc."""
    composite_background: bool = True
    """Replace every non-robot pixel (floor included) by a procedural background (§10.2.1: the
    twin is overlaid on random backgrounds). False keeps the rendered floor."""
    keep_floor_fraction: float = 0.0
    """Share of the samples that keep the rendered floor instead of a composited background
    (drawn after every other draw of the sample, so 0 leaves the data set unchanged) [NOT GIVEN;
    §10.2.1 composites every image; a calibration sees the floor, so the training experiment
    keeps it in 20 %]."""
    light_gain_range: list[float] = dataclasses.field(default_factory=lambda: [0.7, 1.3])
    """Per-sample brightness gain of the robot pixels (stand-in for the intermittent sun/sphere/
    area lights of §10.4; cheaper than several RenderEngineVtk light sets). [1, 1] = off."""
    light_tint: float = 0.1
    """Half-width of a per-channel colour-cast factor on the robot pixels (0 = none)."""
    seed: int = 0
    """Seed of every random draw (camera poses, q, backgrounds, lighting)."""

    @classmethod
    def ci(cls, **overrides) -> "CalibrationDatasetConfig":
        """CI size: 160x120, 12 samples, 4 backgrounds."""
        kw = dict(scene=CalibrationSceneConfig.ci(), num_samples=12, num_backgrounds=4)
        kw.update(overrides)
        return cls(**kw)

    def validate(self) -> None:
        w = "CalibrationDatasetConfig"
        self.scene.validate()
        for name, lo in (("num_samples", 1), ("num_backgrounds", 1)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ConfigError(f"{w}.{name}={v!r} must be an integer >= {lo}")
        if not (0.0 <= self.q_jitter_rad <= 1.0):
            raise ConfigError(f"{w}.q_jitter_rad={self.q_jitter_rad!r} must be in [0, 1] rad")
        g = as_vector(w, "light_gain_range", self.light_gain_range, size=2)
        if not (0.0 < g[0] <= g[1] <= 3.0):
            raise ConfigError(f"{w}.light_gain_range={list(self.light_gain_range)!r} must satisfy 0 < lo <= hi <= 3")
        if not (0.0 <= self.light_tint < 1.0):
            raise ConfigError(f"{w}.light_tint={self.light_tint!r} must be in [0, 1)")
        if not (0.0 <= self.keep_floor_fraction <= 1.0):
            raise ConfigError(f"{w}.keep_floor_fraction={self.keep_floor_fraction!r} must be in [0, 1]")


# ------------------------------------------------------------------------------ pure numpy


def bbox_from_mask(mask) -> Optional[tuple[int, int, int, int]]:
    """``(u_min, v_min, u_max, v_max)`` (inclusive pixel indices) of the True pixels, or None."""
    m = np.asarray(mask, dtype=bool)
    rows = np.flatnonzero(m.any(axis=1))
    cols = np.flatnonzero(m.any(axis=0))
    if rows.size == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]), int(rows[-1])


def box_iou(a, b) -> float:
    """IoU of two inclusive pixel boxes ``(u_min, v_min, u_max, v_max)`` (0 if either is None)."""
    if a is None or b is None:
        return 0.0
    iw = min(a[2], b[2]) - max(a[0], b[0]) + 1
    ih = min(a[3], b[3]) - max(a[1], b[1]) + 1
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    area = lambda r: (r[2] - r[0] + 1) * (r[3] - r[1] + 1)  # noqa: E731
    return float(inter / (area(a) + area(b) - inter))


def procedural_background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A random ``(H, W, 3)`` uint8 background: a linear colour gradient, smooth value noise and
    2-8 random filled rectangles/circles/lines (OpenCV), then mild pixel noise. No files."""
    import cv2

    H, W = int(height), int(width)
    c0, c1 = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
    ang = rng.uniform(0, 2 * math.pi)
    uu, vv = np.meshgrid(np.linspace(0, 1, W), np.linspace(0, 1, H))
    t = (math.cos(ang) * uu + math.sin(ang) * vv)
    t = (t - t.min()) / max(t.max() - t.min(), 1e-9)
    img = (1 - t)[..., None] * c0 + t[..., None] * c1
    cells = int(rng.integers(3, 12))
    coarse = rng.uniform(-60, 60, (cells, cells, 3)).astype(np.float32)
    img += cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
    img = np.clip(img, 0, 255).astype(np.uint8)
    scale = max(W, H)
    for _ in range(int(rng.integers(2, 9))):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        kind = int(rng.integers(0, 3))
        p1 = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        if kind == 0:
            p2 = (int(rng.integers(0, W)), int(rng.integers(0, H)))
            cv2.rectangle(img, p1, p2, colour, -1)
        elif kind == 1:
            cv2.circle(img, p1, int(rng.integers(2, max(3, scale // 4))), colour, -1)
        else:
            p2 = (int(rng.integers(0, W)), int(rng.integers(0, H)))
            cv2.line(img, p1, p2, colour, int(rng.integers(1, max(2, scale // 40))))
    noise = rng.normal(0.0, 6.0, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def composite(rgb, robot_mask, background) -> np.ndarray:
    """Robot pixels from ``rgb``, all others from ``background`` (both ``(H, W, 3)`` uint8)."""
    m = np.asarray(robot_mask, dtype=bool)[..., None]
    return np.where(m, np.asarray(rgb), np.asarray(background)).astype(np.uint8)


def relight(rgb, robot_mask, gain: float, tint) -> np.ndarray:
    """Scales the robot pixels by ``gain * (1 + tint_c)`` per channel (photometric jitter)."""
    out = np.asarray(rgb).astype(np.float32)
    m = np.asarray(robot_mask, dtype=bool)
    out[m] *= gain * (1.0 + np.asarray(tint, dtype=np.float32))
    return np.clip(out, 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------ detectors


@runtime_checkable
class RobotDetector(Protocol):
    """Spec-ch10 §5.3 item 16: ``detect(rgb[, label][, depth]) -> (u_min, v_min, u_max, v_max,
    score)`` or None when no robot is found. Boxes are inclusive pixel indices (u = column)."""

    def detect(self, rgb, label=None, depth=None) -> Optional[tuple[int, int, int, int, float]]:
        ...


class OracleRobotDetector:
    """Tier T0 (spec §5.4): the box of the pixels whose render label is a robot body label.

    Args:
        robot_labels: the Panda's body labels (:attr:`CalibrationScene.robot_labels`).
        min_pixels: fewer robot pixels than this count as "no robot" (returns None).
    """

    def __init__(self, robot_labels, *, min_pixels: int = 1):
        self.robot_labels = np.asarray(sorted(int(v) for v in robot_labels), dtype=np.int64)
        if self.robot_labels.size == 0:
            raise ConfigError("OracleRobotDetector: robot_labels is empty")
        self.min_pixels = int(min_pixels)

    def mask(self, label) -> np.ndarray:
        return np.isin(np.asarray(label), self.robot_labels)

    def robot_mask(self, rgb=None, label=None, depth=None) -> np.ndarray:
        """The robot pixels (the label image's robot bodies): the T0 mask of the encoder input."""
        if label is None:
            raise ConfigError("OracleRobotDetector.robot_mask: the label image is required (T0 oracle)")
        return self.mask(label)

    def detect(self, rgb, label=None, depth=None):
        if label is None:
            raise ConfigError("OracleRobotDetector.detect: the label image is required (T0 oracle)")
        m = self.mask(label)
        if int(m.sum()) < self.min_pixels:
            return None
        u0, v0, u1, v1 = bbox_from_mask(m)
        return u0, v0, u1, v1, 1.0


class DepthForegroundDetector:
    """Tier T1 (spec §5.4): foreground = pixels nearer than the empty scene by ``min_diff_m``;
    the box of the largest 8-connected blob (``cv2.connectedComponentsWithStats``).

    Args:
        empty_depth: ``(H, W)`` depth (m) of the scene without the robot, same camera pose
            (:meth:`CalibrationScene.render` with ``empty_depth=True`` gives it; on a real
            set-up, a capture of the empty workspace). Invalid pixels (0, inf) are allowed.
        min_diff_m: foreground threshold in m. [NOT GIVEN]; 2 cm is above the Kinect
            quantisation at 2 m (1.2 cm, spec §2.1) and far below the robot's thickness.
        open_px: side of a square morphological opening that removes speckle (0/1 = none, the
            default: the renders are noiseless, and at 160x120 a 3x3 opening erodes the 3-4 px
            wide forearm and flange; measured over 20 E1 poses at 160x120, IoU with the T0 box
            min 0.94 / median 0.98 without opening vs 0.81 / 0.95 with 3x3). Use 3 at 640x480
            with a depth-noise model.
        min_pixels: a largest blob smaller than this gives None.

    Score: the blob's share of all foreground pixels.
    """

    def __init__(self, empty_depth, *, min_diff_m: float = 0.02, open_px: int = 1, min_pixels: int = 20):
        self.empty_depth = np.asarray(empty_depth, dtype=np.float32)
        if self.empty_depth.ndim != 2:
            raise ConfigError(f"DepthForegroundDetector: empty_depth has shape {self.empty_depth.shape}, "
                              "expected (H, W)")
        if not (min_diff_m > 0):
            raise ConfigError(f"DepthForegroundDetector: min_diff_m={min_diff_m!r} must be > 0 m")
        self.min_diff_m = float(min_diff_m)
        self.open_px = int(open_px)
        self.min_pixels = int(min_pixels)

    def foreground(self, depth) -> np.ndarray:
        z = np.asarray(depth, dtype=np.float32)
        if z.shape != self.empty_depth.shape:
            raise ConfigError(f"DepthForegroundDetector: depth shape {z.shape} != empty_depth shape "
                              f"{self.empty_depth.shape}")
        valid = np.isfinite(z) & (z > 0)
        bg = np.where(np.isfinite(self.empty_depth) & (self.empty_depth > 0), self.empty_depth, np.inf)
        with np.errstate(invalid="ignore"):
            return valid & (bg - z > self.min_diff_m)

    def _components(self, depth):
        import cv2

        if depth is None:
            raise ConfigError("DepthForegroundDetector.detect: the depth image is required (T1)")
        fg = self.foreground(depth).astype(np.uint8)
        if self.open_px > 1:
            fg = cv2.morphologyEx(fg, cv2.MORPH_OPEN, np.ones((self.open_px, self.open_px), np.uint8))
        return cv2.connectedComponentsWithStats(fg, connectivity=8)

    def robot_mask(self, rgb=None, label=None, depth=None) -> np.ndarray:
        """The pixels of the largest foreground blob (the T1 robot mask; all False if none)."""
        n, labels, stats, _ = self._components(depth)
        if n <= 1:
            return np.zeros(self.empty_depth.shape, dtype=bool)
        return labels == 1 + int(np.argmax(stats[1:, 4]))

    def detect(self, rgb=None, label=None, depth=None):
        import cv2

        n, _, stats, _ = self._components(depth)
        if n <= 1:
            return None
        areas = stats[1:, cv2.CC_STAT_AREA]
        k = 1 + int(np.argmax(areas))
        if stats[k, cv2.CC_STAT_AREA] < self.min_pixels:
            return None
        u0, v0 = int(stats[k, cv2.CC_STAT_LEFT]), int(stats[k, cv2.CC_STAT_TOP])
        u1 = u0 + int(stats[k, cv2.CC_STAT_WIDTH]) - 1
        v1 = v0 + int(stats[k, cv2.CC_STAT_HEIGHT]) - 1
        return u0, v0, u1, v1, float(stats[k, cv2.CC_STAT_AREA] / max(int(areas.sum()), 1))


# ------------------------------------------------------------------------------ scene


def _rt(T):
    from pydrake.math import RigidTransform, RotationMatrix

    T = np.asarray(T, dtype=float)
    return RigidTransform(RotationMatrix(T[:3, :3]), T[:3, 3])


def _add_bench(scene_graph, config: "CalibrationSceneConfig") -> None:
    from dnnism_drake.vision.scene import add_floor

    if config.bench_size_m:
        add_floor(scene_graph, size=tuple(float(v) for v in config.bench_size_m), thickness=-float(config.floor_z),
                  top_z=0.0, rgba=(0.45, 0.45, 0.5, 1.0), label=201, name="bench")


class CalibrationScene:
    """The E1 scene built once; :meth:`render` changes ``q`` and the camera pose per sample.

    The camera pose is a parameter of Drake's ``RgbdSensor`` (``SetX_PB`` on its context, parent
    = world), so moving the camera does not rebuild the diagram; the image ports' caches depend
    on it and re-render. With ``empty_scene_renderer`` a second, robot-free diagram (same floor and
    camera) gives the empty-scene depth at the same pose.
    """

    def __init__(self, config: Optional[CalibrationSceneConfig] = None):
        from pydrake.geometry import SceneGraph
        from pydrake.systems.framework import DiagramBuilder

        from dnnism_drake.plants.panda import PandaConfig, add_panda
        from dnnism_drake.vision.camera import add_rgbd_camera
        from dnnism_drake.vision.scene import add_floor

        self.config = config = CalibrationSceneConfig() if config is None else config
        config.validate()
        builder = DiagramBuilder()
        self.panda = add_panda(builder, PandaConfig(collision_geometry=False, base_xyz=list(config.base_xyz),
                                                       base_rpy=[0.0, 0.0, float(config.base_yaw)]))
        plant, sg = self.panda.plant, self.panda.scene_graph
        self.plant, self.scene_graph = plant, sg
        self.floor = add_floor(sg, rgba=list(config.floor_rgba), top_z=float(config.floor_z))
        _add_bench(sg, config)
        self.person = None
        if config.person:
            from dnnism_drake.hri.human import HumanConfig, add_human

            self.person = add_human(builder, sg, HumanConfig(position=list(config.person_position),
                                                             yaw=float(config.person_yaw), proximity=False))
        cam_cfg = config.camera_config()
        self.camera = add_rgbd_camera(builder, sg, cam_cfg, name="calib_camera")
        self.robot_labels = sorted(int(b) for b in plant.GetBodyIndices(self.panda.model_instance))
        self.empty_sensor = None
        self._empty = None
        if config.empty_scene_renderer:
            # The empty scene is a second, robot-free diagram with the same floor and camera
            # (pydrake 1.51 cannot bind the ("renderer", "accepting") set that would hide the
            # robot from a second renderer of the same SceneGraph).
            eb = DiagramBuilder()
            esg = eb.AddSystem(SceneGraph())
            add_floor(esg, rgba=list(config.floor_rgba), top_z=float(config.floor_z))
            _add_bench(esg, config)
            ecam = add_rgbd_camera(eb, esg, dataclasses.replace(cam_cfg, render_label=False), name="calib_camera_empty")
            self.empty_sensor = ecam.sensor
            self._empty_camera = ecam
            self._empty = eb.Build()
            self._empty_context = self._empty.CreateDefaultContext()
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self._plant_ctx = plant.GetMyMutableContextFromRoot(self.context)
        self._sensor_ctx = self.camera.sensor.GetMyMutableContextFromRoot(self.context)
        self._empty_ctx = (self.empty_sensor.GetMyMutableContextFromRoot(self._empty_context)
                           if self.empty_sensor is not None else None)
        self.X_WB = plant.GetFrameByName("panda_link0", self.panda.model_instance).CalcPoseInWorld(
            self._plant_ctx).GetAsMatrix4()

    def render_intrinsics(self) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` the rendered images follow (Drake's half-pixel shift applied)."""
        from dnnism_drake.vision.camera import render_intrinsics

        return render_intrinsics(self.config.camera_config())

    def set_state(self, q, X_WC) -> None:
        """Sets the Panda's joint angles and the camera pose (4x4 ``X_WC``) in the context."""
        q = np.asarray(q, dtype=float).reshape(7)
        self.plant.SetPositions(self._plant_ctx, self.panda.model_instance, q)
        X = _rt(X_WC)
        self.camera.sensor.SetX_PB(self._sensor_ctx, X)
        if self.empty_sensor is not None:
            self.empty_sensor.SetX_PB(self._empty_ctx, X)

    def frame_positions_W(self, names) -> np.ndarray:
        """World positions of named Panda frames at the current ``q`` (e.g. panda_link0, panda_ee)."""
        mi = self.panda.model_instance
        return np.array([self.plant.GetFrameByName(n, mi).CalcPoseInWorld(self._plant_ctx).translation()
                         for n in names])

    def render(self, q, position, look_at, *, empty_depth: bool = False) -> dict:
        """Renders one sample with the robot at ``q`` and the camera at ``position`` aiming at
        ``look_at`` (world; image "up" = world +z).

        Returns:
            dict with ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 m (0 too near, inf too
            far), ``label`` (H, W) int16, ``robot_mask`` (H, W) bool, ``bbox`` (u_min, v_min,
            u_max, v_max) inclusive or None, ``X_WC``, ``X_BC`` (camera in the robot base),
            ``X_CB`` (= ``T_b^c`` of (10.4), base in camera) as 4x4 arrays, ``q`` (7), and
            ``empty_depth`` (H, W) when requested.
        """
        from dnnism_drake.vision import camera_math
        from dnnism_drake.vision.camera import depth_array

        p = np.asarray(position, dtype=float).reshape(3)
        X_WC = np.eye(4)
        X_WC[:3, :3] = camera_math.look_at_rotation(p, look_at)
        X_WC[:3, 3] = p
        self.set_state(q, X_WC)
        cam = self.camera
        sc = self._sensor_ctx
        rgb = np.array(cam.color_image.Eval(sc).data, copy=True)[:, :, :3]
        depth = np.array(cam.depth_image.Eval(sc).data, copy=True)[:, :, 0]
        label = np.array(cam.label_image.Eval(sc).data, copy=True)[:, :, 0]
        mask = np.isin(label, self.robot_labels)
        X_BC = np.linalg.solve(self.X_WB, X_WC)
        out = dict(rgb=rgb, depth=depth, label=label, robot_mask=mask, bbox=bbox_from_mask(mask),
                   X_WC=X_WC, X_BC=X_BC, X_CB=np.linalg.inv(X_BC), q=np.asarray(q, float).copy())
        if empty_depth:
            if self.empty_sensor is None:
                raise ConfigError("CalibrationScene.render: empty_depth=True needs "
                                  "CalibrationSceneConfig.empty_scene_renderer=True")
            out["empty_depth"] = depth_array(self.empty_sensor.depth_image_32F_output_port().Eval(self._empty_ctx))
        return out


# ------------------------------------------------------------------------------ dataset


def _dataset_scene(config: "CalibrationDatasetConfig", scene):
    sc = config.scene
    if scene is None:
        return CalibrationScene(dataclasses.replace(sc, empty_scene_renderer=False))
    if (scene.config.width, scene.config.height) != (sc.width, sc.height):
        raise ConfigError(f"generate_dataset: scene is {scene.config.width}x{scene.config.height}, config "
                          f"asks {sc.width}x{sc.height}")
    return scene


def dataset_backgrounds(config: "CalibrationDatasetConfig") -> np.ndarray:
    """The seeded background pool ``(B, H, W, 3)`` of a data set (also its negatives)."""
    rng = np.random.default_rng([config.seed, 1_000_003])
    sc = config.scene
    return np.stack([procedural_background(rng, sc.width, sc.height) for _ in range(config.num_backgrounds)])


def iter_samples(config: Optional["CalibrationDatasetConfig"] = None, *, scene: Optional["CalibrationScene"] = None,
                 start: int = 0, stop: Optional[int] = None, backgrounds=None):
    """Yields the samples ``start .. stop-1`` of :func:`generate_dataset` one at a time (a dict
    per sample with the keys of :func:`generate_dataset` without the leading N axis, plus
    ``index``), so a large data set can be resized or cropped on the fly instead of being held
    at full resolution (2400 samples at 640x480 are ~7 GB). Sample ``i`` is the same whatever
    ``start`` is."""
    config = CalibrationDatasetConfig() if config is None else config
    config.validate()
    scene = _dataset_scene(config, scene)
    backgrounds = dataset_backgrounds(config) if backgrounds is None else backgrounds
    q_hc = np.asarray(config.scene.q_hc, dtype=float)
    stop = config.num_samples if stop is None else min(int(stop), config.num_samples)
    for i in range(int(start), stop):
        rng = np.random.default_rng([config.seed, i])
        k = i % len(q_hc)
        q = np.clip(q_hc[k] + rng.uniform(-1, 1, 7) * config.q_jitter_rad, Q_MIN, Q_MAX)
        position, target = config.scene.sample_camera_pose(rng)
        b = int(rng.integers(0, config.num_backgrounds))
        gain = rng.uniform(*config.light_gain_range)
        tint = rng.uniform(-1, 1, 3) * config.light_tint
        keep_floor = config.keep_floor_fraction > 0.0 and rng.uniform() < config.keep_floor_fraction
        t1 = time.perf_counter()
        s = scene.render(q, position, target)
        render_s = time.perf_counter() - t1
        mask = s["robot_mask"]
        lit = relight(s["rgb"], mask, gain, tint)
        use_bg = config.composite_background and not keep_floor
        out = dict(index=i, rgb=composite(lit, mask, backgrounds[b]) if use_bg else lit,
                   rgb_clean=s["rgb"], robot_only=np.where(mask[..., None], lit, 0).astype(np.uint8),
                   bbox=np.asarray(list(s["bbox"]) if s["bbox"] is not None else [-1, -1, -1, -1], np.int64),
                   q_hc_index=k, background_index=b, render_s=render_s)
        for key in ("depth", "label", "robot_mask", "X_WC", "X_BC", "X_CB", "q"):
            out[key] = s[key]
        yield out


def generate_dataset(config: Optional[CalibrationDatasetConfig] = None, *, scene: Optional[CalibrationScene] = None,
                     progress=None) -> dict:
    """Renders ``config.num_samples`` seeded samples (spec §5.3 item 21). Deterministic per seed.

    Sample ``i`` uses configuration ``q_hc[i % n_hc]`` plus a uniform jitter, a camera pose drawn
    by :meth:`CalibrationSceneConfig.sample_camera_pose`, a background from the pool and a
    lighting gain/tint; the draws of sample ``i`` come from ``default_rng([seed, i])``, so a
    sample does not depend on how many samples precede it (:func:`iter_samples` streams them).

    Returns:
        dict of arrays: ``rgb`` (N, H, W, 3) uint8 (composited), ``rgb_clean`` (N, H, W, 3) the
        raw render, ``robot_only`` (N, H, W, 3) robot pixels on black (the CDA target of
        §10.2.2), ``depth`` (N, H, W) float32, ``label`` (N, H, W) int16, ``robot_mask`` (N, H, W)
        bool, ``bbox`` (N, 4) int (-1 rows when the robot is not in view), ``X_WC``, ``X_BC``,
        ``X_CB`` (N, 4, 4), ``q`` (N, 7), ``q_hc_index`` (N,), ``background_index`` (N,),
        ``backgrounds`` (B, H, W, 3) (the negatives), ``intrinsics`` (4,) (render intrinsics),
        ``robot_labels``, and ``timing`` = {"build_s", "render_ms_per_sample", "total_s"}.
    """
    config = CalibrationDatasetConfig() if config is None else config
    config.validate()
    t0 = time.perf_counter()
    scene = _dataset_scene(config, scene)
    build_s = time.perf_counter() - t0
    N = config.num_samples
    backgrounds = dataset_backgrounds(config)
    keys = ("rgb", "rgb_clean", "robot_only", "depth", "label", "robot_mask", "bbox", "X_WC", "X_BC", "X_CB", "q",
            "q_hc_index", "background_index")
    out = {k: [] for k in keys}
    render_s = 0.0
    for s in iter_samples(config, scene=scene, backgrounds=backgrounds):
        for key in keys:
            out[key].append(s[key])
        render_s += s["render_s"]
        if progress is not None:
            progress(s["index"], N)
    data = {key: np.asarray(v) for key, v in out.items()}
    data["bbox"] = data["bbox"].astype(np.int64)
    data["backgrounds"] = backgrounds
    data["intrinsics"] = np.asarray(scene.render_intrinsics())
    data["robot_labels"] = np.asarray(scene.robot_labels)
    data["timing"] = dict(build_s=build_s, render_ms_per_sample=1e3 * render_s / N,
                          total_s=time.perf_counter() - t0)
    return data


# ------------------------------------------------------------------------------ orientation grid


@dataclasses.dataclass
class OrientationGridConfig:
    """The orientation grid of the lookup tables LT_R (Table 10.1) and of the CDA's training set
    (§10.2.2: k = 144 parts, 10 images each, 128x128) [UNSURE, spec §2.2.2].

    A cell is a viewing direction of the camera onto the robot: azimuth ``a`` about the base's
    vertical axis (from the robot's +x) and elevation ``e`` of the line of sight above the
    horizontal; the camera is upright (no roll: image "up" = world +z). Each render of a cell
    draws a horizontal distance from the scene's ``distance_range_m``, a look-at jitter, a
    background and a lighting gain, and puts the camera at
    ``target + d (cos a, sin a, tan e)``. The default 36 x 4 = 144 cells are spec §2.2.2's
    proposal (Table 10.1's 10° step in azimuth; the elevations span E1's 9-30°).
    """

    azimuth_deg: list[float] = dataclasses.field(default_factory=lambda: [float(a) for a in range(-180, 180, 10)])
    """Cell azimuths, deg [UNSURE: spec §2.2.2 proposes 36 yaw values at 10°]. The full circle,
    so a camera anywhere around the robot is covered (E1 only uses +-60°)."""
    elevation_deg: list[float] = dataclasses.field(default_factory=lambda: [8.0, 16.0, 24.0, 32.0])
    """Cell elevations of the line of sight, deg [UNSURE: spec §2.2.2 proposes 4 camera tilts].
    E1's cameras (0.9-1.5 m high, 1.8-2.8 m away, aiming at 0.45 m) see the robot at 9-30°."""
    renders_per_cell: int = 10
    """Images per cell (§10.2.2: 10 synthetic images per part)."""
    composite_fraction: float = 0.8
    """Share of the renders whose non-robot pixels are replaced by a procedural background; the
    rest keep the rendered floor, the background a calibration actually sees [NOT GIVEN]."""
    num_backgrounds: int = 50
    """Size of the background pool (§10.4: 50 backgrounds)."""
    light_gain_range: list[float] = dataclasses.field(default_factory=lambda: [0.7, 1.3])
    """Per-render brightness gain of the robot pixels (as :class:`CalibrationDatasetConfig`)."""
    light_tint: float = 0.1
    """Per-channel colour-cast half-width (as :class:`CalibrationDatasetConfig`)."""
    seed: int = 0
    """Seed of every draw (distances, jitters, backgrounds, lighting)."""

    @classmethod
    def ci(cls, **overrides) -> "OrientationGridConfig":
        """A CI grid: azimuths -80..80 at 20° (E1's range), 2 elevations, 2 renders per cell."""
        kw = dict(azimuth_deg=[float(a) for a in range(-80, 81, 20)], elevation_deg=[12.0, 26.0], renders_per_cell=2,
                  num_backgrounds=4)
        kw.update(overrides)
        return cls(**kw)

    @property
    def num_cells(self) -> int:
        return len(self.azimuth_deg) * len(self.elevation_deg)

    def cells(self) -> np.ndarray:
        """``(k, 2)`` the (azimuth, elevation) of each cell in deg (elevation varies fastest)."""
        return np.array([(float(a), float(e)) for a in self.azimuth_deg for e in self.elevation_deg])

    def validate(self) -> None:
        w = "OrientationGridConfig"
        if not self.azimuth_deg or any(not (math.isfinite(a) and -360.0 <= a <= 360.0) for a in self.azimuth_deg):
            raise ConfigError(f"{w}.azimuth_deg={self.azimuth_deg!r} must list >= 1 finite angle in [-360, 360] deg")
        if not self.elevation_deg or any(not (math.isfinite(e) and -80.0 < e < 80.0) for e in self.elevation_deg):
            raise ConfigError(f"{w}.elevation_deg={self.elevation_deg!r} must list >= 1 angle in (-80, 80) deg")
        for name in ("renders_per_cell", "num_backgrounds"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"{w}.{name}={v!r} must be an integer >= 1")
        if not (0.0 <= self.composite_fraction <= 1.0):
            raise ConfigError(f"{w}.composite_fraction={self.composite_fraction!r} must be in [0, 1]")
        g = as_vector(w, "light_gain_range", self.light_gain_range, size=2)
        if not (0.0 < g[0] <= g[1] <= 3.0):
            raise ConfigError(f"{w}.light_gain_range={list(self.light_gain_range)!r} must satisfy 0 < lo <= hi <= 3")
        if not (0.0 <= self.light_tint < 1.0):
            raise ConfigError(f"{w}.light_tint={self.light_tint!r} must be in [0, 1)")


def render_orientation_set(scene: "CalibrationScene", grid: Optional[OrientationGridConfig] = None, q=None, *,
                           crop_size: int = 128, crop_margin: float = 0.1, mask_size: int = 32,
                           q_index: int = 0, progress=None) -> dict:
    """Renders the orientation set of one configuration ``q`` (spec §2.2.2): every grid cell
    ``renders_per_cell`` times, and returns only the crops (a 1440-render set at 640x480 would
    be 1.3 GB per image kind).

    The draws of render ``r`` of cell ``j`` come from ``default_rng([seed, q_index, j, r])``.

    Returns:
        dict with ``input`` (N, n, n, 3) uint8 (the crop of the composited or floor image: the
        encoder input), ``target`` (N, n, n, 3) (the robot-only crop: the denoising target),
        ``mask`` (N, m, m) float32 (the robot-mask crop, area-averaged: the T0 encoder input),
        ``bbox`` (N, 4), ``X_CB`` (N, 4, 4) (the true ``T_b^c``), ``cell_index`` (N,),
        ``box_depth`` (N, 21) (the depth percentiles 0, 5, ..., 100 inside the box, m),
        ``cells`` (k, 2) deg, ``q`` (7,), ``intrinsics`` (4,), ``render_s`` (total).
        Renders where the robot leaves the image (box touching the border) are skipped;
        a cell left empty raises.
    """
    from dnnism_drake.vision.calibration_math import box_depth_percentiles, crop_box

    grid = OrientationGridConfig() if grid is None else grid
    grid.validate()
    sc = scene.config
    q = np.asarray(sc.q_hc[0] if q is None else q, dtype=float).reshape(7)
    W, H = sc.width, sc.height
    bg_rng = np.random.default_rng([grid.seed, 1_000_003])
    backgrounds = [procedural_background(bg_rng, W, H) for _ in range(grid.num_backgrounds)]
    out = {k: [] for k in ("input", "target", "mask", "bbox", "X_CB", "cell_index", "box_depth")}
    render_s = 0.0
    cells = grid.cells()
    base = np.asarray(scene.X_WB)[:3, 3]
    yaw = float(sc.base_yaw)
    total = len(cells) * grid.renders_per_cell
    for j, (a_deg, e_deg) in enumerate(cells):
        a = math.radians(a_deg) + yaw
        t_e = math.tan(math.radians(e_deg))
        for r in range(grid.renders_per_cell):
            rng = np.random.default_rng([grid.seed, int(q_index), j, r])
            d = rng.uniform(*sc.distance_range_m)
            target = np.asarray(sc.look_at, float) + rng.uniform(-1.0, 1.0, 3) * sc.look_at_jitter_m
            target = target - np.asarray(sc.base_xyz, float) + base
            position = target + d * np.array([math.cos(a), math.sin(a), t_e])
            use_bg = rng.uniform() < grid.composite_fraction
            b = int(rng.integers(0, grid.num_backgrounds))
            gain = rng.uniform(*grid.light_gain_range)
            tint = rng.uniform(-1, 1, 3) * grid.light_tint
            t1 = time.perf_counter()
            s = scene.render(q, position, target)
            render_s += time.perf_counter() - t1
            box = s["bbox"]
            if progress is not None:
                progress(j * grid.renders_per_cell + r, total)
            if box is None or box[0] <= 0 or box[1] <= 0 or box[2] >= W - 1 or box[3] >= H - 1:
                continue
            mask = s["robot_mask"]
            lit = relight(s["rgb"], mask, gain, tint)
            img = composite(lit, mask, backgrounds[b]) if use_bg else lit
            out["input"].append(crop_box(img, box, crop_size, crop_margin))
            out["target"].append(crop_box(np.where(mask[..., None], lit, 0).astype(np.uint8), box, crop_size,
                                          crop_margin))
            out["mask"].append(crop_box(mask.astype(np.float32), box, mask_size, crop_margin))
            out["bbox"].append(list(box))
            out["X_CB"].append(s["X_CB"])
            out["cell_index"].append(j)
            out["box_depth"].append(box_depth_percentiles(s["depth"], box))
    counts = np.bincount(np.asarray(out["cell_index"], dtype=np.int64), minlength=len(cells))
    if np.any(counts == 0):
        raise ConfigError(f"render_orientation_set: cells {cells[counts == 0].tolist()} (azimuth, elevation deg) never "
                          "show the whole robot; narrow OrientationGridConfig or the scene's distance_range_m")
    data = {k: np.asarray(v) for k, v in out.items()}
    data["bbox"] = data["bbox"].astype(np.int64)
    data["cell_index"] = data["cell_index"].astype(np.int64)
    data.update(cells=cells, q=q, intrinsics=np.asarray(scene.render_intrinsics()), render_s=render_s)
    return data


def save_dataset(path, data: dict) -> None:
    """Writes :func:`generate_dataset` output to a compressed ``.npz`` (timing as 3 floats)."""
    arrays = {k: v for k, v in data.items() if k != "timing"}
    t = data.get("timing", {})
    arrays["timing"] = np.array([t.get("build_s", np.nan), t.get("render_ms_per_sample", np.nan),
                                 t.get("total_s", np.nan)])
    np.savez_compressed(path, **arrays)
