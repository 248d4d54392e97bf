"""Simulated RGB-D camera (Kinect v1-like) on Drake's ``RgbdSensor`` + ``RenderEngineVtk``.

Ch. 10 (§10.4) uses one fixed Microsoft Kinect v1 looking at the Panda and the human
(eye-to-hand), RGB and depth at 640x480 and 30 fps. :func:`add_rgbd_camera` adds such a camera
to a diagram: Drake's ``RgbdSensor`` looking from a world-fixed pose whose colour, depth and
label images are sampled by ``ZeroOrderHold`` blocks at ``rate_hz`` (rendering is a periodic
event; the images are held in between), a headless VTK renderer (EGL + Mesa's software
rasteriser on a CPU-only machine) added once per SceneGraph, and a :class:`DepthToPointCloud`
block giving the cloud ``K^c`` of (10.1) in the camera frame and in the world frame.

Why not ``RgbdSensorDiscrete``: in Drake 1.51 it also holds the 16-bit depth image, so every
frame renders depth twice (``depth_image_16u`` is rendered as 32F and converted), and its
``image_time`` port exports the body-pose hold (it returns a ``RigidTransform``). The holds
here sample exactly colour, 32F depth, label (if enabled) and the image time.

Rendering is expensive on a CPU. Measured on the 2-core CI machine (Mesa swrast, idle; the
panda-station scene of primitives): 640x480 colour 67-73 ms, depth 37-39 ms, label 40-43 ms
per image; 160x120 colour ~56 ms, depth ~31 ms (a fixed per-render cost dominates); the first
frame of a process 0.14-0.17 s (landscape §3.6 reports 80/30 ms and 2-4 s with mesh models).
A 30 Hz camera therefore costs several seconds of wall time per simulated second, so
experiments that do not need images leave it off (``RgbdCameraConfig.enabled = False``), and
tests use :meth:`RgbdCameraConfig.low_res` (160x120).
"""


import dataclasses
import math
import time
from pathlib import Path
from typing import Optional

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.geometry import (ClippingRange, ColorRenderCamera, DepthRange, DepthRenderCamera,
                              LightParameter, MakeRenderEngineVtk, RenderCameraCore, RenderEngineVtkParams, SceneGraph)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageLabel16I, ImageRgba8U, RgbdSensor

from dnnism_drake.errors import ConfigError, as_vector
from dnnism_drake.vision import camera_math

#: Half-pixel shift of Drake 1.51's ``RenderEngineVtk``: its images put the principal point at
#: ``(cx - 0.5, cy - 0.5)`` in the pixel-centre coordinates that ``CameraInfo`` documents (as
#: if ``(cx, cy)`` were measured from the image corner). Measured in
#: ``tests/vision/test_camera.py`` (a box centred on the optical axis is imaged symmetric
#: about column ``cx - 0.5``; floor depths match rows shifted by exactly 0.5 px). Drake's own
#: ``DepthImageToPointCloud`` ignores it; :class:`DepthToPointCloud` corrects for it, so its
#: points lie on the rendered surfaces. Back-project rendered images with
#: :func:`render_intrinsics`.
RENDER_PRINCIPAL_POINT_SHIFT = 0.5

#: Drake's reserved ``RenderLabel`` values (``kEmpty`` is what background pixels carry).
LABEL_EMPTY = 32766
LABEL_DO_NOT_RENDER = 32765
LABEL_DONT_CARE = 32764
LABEL_UNSPECIFIED = 32767


@dataclasses.dataclass
class RgbdCameraConfig:
    """A world-fixed pinhole RGB-D camera; co-registered colour, depth and label images.

    Defaults model a Kinect v1 (§10.4 of the dissertation; spec-ch10 §2.1): 640x480 at 30 Hz,
    vertical FOV 43 deg, depth 0.5-4.5 m. Frames follow Drake/OpenCV: camera ``x`` right, ``y``
    down, ``z`` along the optical axis; the sensor body frame equals the camera frame
    (``X_BS = I``).

    The pose is ``position`` plus either ``look_at`` (the default; ``up`` is world ``+z``) or,
    when given, ``rpy`` = the roll-pitch-yaw (rad) of ``R_WC``.

    Intrinsics: square pixels from ``fov_y_deg`` with the principal point at the image centre
    (Drake's ``CameraInfo(w, h, fov_y)``), unless all four of ``fx, fy, cx, cy`` are given
    (e.g. the ROS/OpenNI default 525, 525, 319.5, 239.5 of spec-ch10 §2.1).

    Notes:
        [NOT GIVEN] in the dissertation: the camera pose, the intrinsics and the depth range.
        The pose follows spec-ch10 §2.1 (about 2.0-2.5 m from the base, 1.0-1.4 m high). The
        FOV is Microsoft's published Kinect v1 figure (57 x 43 deg); the depth range is the
        one quoted in the task (0.5-4.5 m; spec-ch10 proposes 0.5-5.0 m).
        Drake 1.51's VTK renderer images the principal point half a pixel up-left of
        ``(cx, cy)`` (:data:`RENDER_PRINCIPAL_POINT_SHIFT`); back-project rendered depth with
        :func:`render_intrinsics`, as :class:`DepthToPointCloud` does.
    """

    enabled: bool = False
    """Build the camera in experiments that can run without it. Off by default: rendering
    costs ~0.1 s per 640x480 frame on a CPU; experiments that need images turn it on."""
    width: int = 640
    """Image width in pixels (Kinect v1 RGB and depth: 640)."""
    height: int = 480
    """Image height in pixels (Kinect v1: 480). ``low_res()`` uses 160x120 for tests."""
    fov_y_deg: float = 43.0
    """Vertical field of view in degrees (Kinect v1 spec sheet: 43 deg; not in the dissertation)."""
    fx: Optional[float] = None
    """Focal length in pixels along x; with fy, cx, cy overrides ``fov_y_deg``."""
    fy: Optional[float] = None
    """Focal length in pixels along y."""
    cx: Optional[float] = None
    """Principal point x in pixels (pixel-centre convention, centre = width/2 - 0.5)."""
    cy: Optional[float] = None
    """Principal point y in pixels."""
    rate_hz: float = 30.0
    """Render rate (Kinect v1: 30 fps). 0 = on demand: a plain ``RgbdSensor`` that renders only
    when an image port is evaluated (one-off snapshots; no cost inside the simulation loop)."""
    depth_min_m: float = 0.5
    """Nearest valid depth; nearer pixels read 0 (Kinect v1 near limit about 0.4-0.8 m)."""
    depth_max_m: float = 4.5
    """Farthest valid depth; farther pixels read +inf (Kinect v1 default mode: about 4 m)."""
    clip_near_m: float = 0.01
    """Near clipping plane of the colour/label render (no physical meaning; below depth_min)."""
    clip_far_m: float = 10.0
    """Far clipping plane of the colour/label render (the room is smaller than 10 m)."""
    position: list[float] = dataclasses.field(default_factory=lambda: [2.4, 0.9, 1.4])
    """Camera optical centre in world, m (2.6 m from the base, 1.4 m high; spec-ch10 §2.1)."""
    look_at: list[float] = dataclasses.field(default_factory=lambda: [0.1, -0.5, 0.85])
    """World point on the optical axis: between the robot workspace and the human's area."""
    rpy: Optional[list[float]] = None
    """If given, ``R_WC`` as roll-pitch-yaw (rad), and ``look_at`` is ignored."""
    render_label: bool = True
    """Also render the label image (one more render per frame; needed for oracles/evaluation)."""
    renderer_name: str = "vtk"
    """Name of the SceneGraph renderer (one RenderEngineVtk shared by all cameras)."""

    @classmethod
    def low_res(cls, **overrides) -> "RgbdCameraConfig":
        """The test configuration: 160x120 at 30 Hz, same FOV (about 16x fewer pixels)."""
        kw = dict(enabled=True, width=160, height=120)
        kw.update(overrides)
        return cls(**kw)

    def intrinsics(self) -> tuple[float, float, float, float]:
        """Returns ``(fx, fy, cx, cy)`` in pixels."""
        given = [self.fx, self.fy, self.cx, self.cy]
        if all(v is not None for v in given):
            return tuple(float(v) for v in given)  # type: ignore[return-value]
        return camera_math.intrinsics_from_fov(self.width, self.height, math.radians(self.fov_y_deg))

    def X_WC_matrix(self) -> np.ndarray:
        """Returns the 4x4 pose of the camera frame in world."""
        p = np.asarray(self.position, dtype=float)
        T = np.eye(4)
        if self.rpy is not None:
            T[:3, :3] = RollPitchYaw(np.asarray(self.rpy, dtype=float)).ToRotationMatrix().matrix()
        else:
            T[:3, :3] = camera_math.look_at_rotation(p, self.look_at)
        T[:3, 3] = p
        return T

    def validate(self) -> None:
        where = "RgbdCameraConfig"
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not (1 <= v <= 8192):
                raise ConfigError(f"{where}.{name}={v!r} must be an integer in [1, 8192] pixels")
        if not (0.0 < float(self.fov_y_deg) < 180.0):
            raise ConfigError(f"{where}.fov_y_deg={self.fov_y_deg!r} must be in (0, 180) degrees")
        given = [self.fx, self.fy, self.cx, self.cy]
        if any(v is not None for v in given) and not all(v is not None for v in given):
            raise ConfigError(f"{where}: fx, fy, cx, cy = {given!r}: give all four or none")
        if self.fx is not None:
            for name in ("fx", "fy"):
                v = getattr(self, name)
                if not (math.isfinite(v) and v > 0):
                    raise ConfigError(f"{where}.{name}={v!r} must be finite and > 0 pixels")
            if not (-0.5 <= self.cx <= self.width - 0.5 and -0.5 <= self.cy <= self.height - 0.5):
                raise ConfigError(f"{where}: principal point (cx, cy)=({self.cx!r}, {self.cy!r}) must lie "
                                  f"inside the {self.width}x{self.height} image")
        if not (math.isfinite(self.rate_hz) and self.rate_hz >= 0.0):
            raise ConfigError(f"{where}.rate_hz={self.rate_hz!r} must be >= 0 (0 = render on demand)")
        if not (0.0 < self.depth_min_m < self.depth_max_m and math.isfinite(self.depth_max_m)):
            raise ConfigError(f"{where}: depth range [{self.depth_min_m!r}, {self.depth_max_m!r}] m must "
                              "satisfy 0 < depth_min_m < depth_max_m < inf")
        if not (0.0 < self.clip_near_m < self.clip_far_m and math.isfinite(self.clip_far_m)):
            raise ConfigError(f"{where}: clipping [{self.clip_near_m!r}, {self.clip_far_m!r}] m must "
                              "satisfy 0 < clip_near_m < clip_far_m < inf")
        if self.clip_near_m > self.depth_min_m or self.clip_far_m < self.depth_max_m:
            raise ConfigError(f"{where}: clipping [{self.clip_near_m!r}, {self.clip_far_m!r}] m must contain "
                              f"the depth range [{self.depth_min_m!r}, {self.depth_max_m!r}] m")
        as_vector(where, "position", self.position, size=3)
        if self.rpy is not None:
            as_vector(where, "rpy", self.rpy, size=3)
        else:
            as_vector(where, "look_at", self.look_at, size=3)
            try:
                camera_math.look_at_rotation(self.position, self.look_at)
            except ConfigError as err:
                raise ConfigError(f"{where}: position={list(self.position)!r}, look_at={list(self.look_at)!r}: "
                                  f"{err}") from None
        if not self.renderer_name:
            raise ConfigError(f"{where}.renderer_name={self.renderer_name!r} must be a non-empty string")


@dataclasses.dataclass
class CameraHandles:
    """What :func:`add_rgbd_camera` added. Output ports belong to the builder's diagram."""

    config: RgbdCameraConfig
    scene_graph: object
    sensor: object
    """The ``RgbdSensor`` (renders whenever one of its ports is evaluated)."""
    rgbd: object
    """Same as ``sensor`` (kept for readability at call sites)."""
    color_camera: object
    depth_camera: object
    camera_info: object
    X_WC: object
    """``RigidTransform``: camera (= sensor body) frame in world."""
    color_image: object
    """Output port, ``ImageRgba8U``."""
    depth_image: object
    """Output port, ``ImageDepth32F`` (metres; 0 = too near, +inf = too far)."""
    label_image: object
    """Output port, ``ImageLabel16I``, or None when ``render_label`` is False."""
    image_time: object = None
    """Output port (1): the time at which the held images were rendered, s."""
    holds: dict = dataclasses.field(default_factory=dict)
    """The ``ZeroOrderHold`` systems by image name (empty in on-demand mode)."""
    point_cloud: object = None
    """The :class:`DepthToPointCloud` system, or None."""
    points_C: object = None
    """Output port: ``(N, 3)`` float64 points in the camera frame (abstract)."""
    points_W: object = None
    """Output port: ``(N, 3)`` float64 points in the world frame (abstract)."""

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """Nominal ``(fx, fy, cx, cy)`` as given to ``CameraInfo``."""
        return self.config.intrinsics()

    @property
    def render_intrinsics(self) -> tuple[float, float, float, float]:
        """``(fx, fy, cx, cy)`` that the rendered images actually follow (see
        :data:`RENDER_PRINCIPAL_POINT_SHIFT`)."""
        return render_intrinsics(self.config)


def render_intrinsics(config: "RgbdCameraConfig") -> tuple[float, float, float, float]:
    """The pinhole parameters of images rendered for ``config`` by RenderEngineVtk.

    Equal to ``config.intrinsics()`` with the principal point moved by
    ``-RENDER_PRINCIPAL_POINT_SHIFT`` pixels in u and v.
    """
    fx, fy, cx, cy = config.intrinsics()
    return fx, fy, cx - RENDER_PRINCIPAL_POINT_SHIFT, cy - RENDER_PRINCIPAL_POINT_SHIFT


def ensure_renderer(scene_graph, name: str = "vtk") -> None:
    """Adds a headless ``RenderEngineVtk`` called ``name`` unless the SceneGraph has one.

    On Linux, VTK uses EGL by default; on a machine without a GPU Mesa's software driver
    ("swrast", Debian packages ``libegl1``, ``libgl1-mesa-dri``) renders. Geometry registered
    before or after this call is rendered alike.
    """
    if not scene_graph.HasRenderer(name):
        scene_graph.AddRenderer(name, MakeRenderEngineVtk(default_render_params()))


def default_render_params() -> RenderEngineVtkParams:
    """VTK parameters: a camera headlight (0.7) plus a world-fixed light from above (0.6).

    VTK's default (one headlight) leaves a floor seen at a grazing angle nearly black; an
    overhead light makes the colour images look like a lit room. Depth and label images do
    not depend on lights.
    """
    return RenderEngineVtkParams(lights=[
        LightParameter(type="directional", frame="camera", direction=[0.0, 0.0, 1.0], intensity=0.7),
        LightParameter(type="directional", frame="world", direction=[0.3, 0.2, -1.0], intensity=0.6),
    ])


def _rigid_transform(T):
    T = np.asarray(T, dtype=float)
    return RigidTransform(RotationMatrix(T[:3, :3]), T[:3, 3])


def make_render_cameras(config: RgbdCameraConfig):
    """Returns ``(ColorRenderCamera, DepthRenderCamera, CameraInfo)`` for ``config``."""
    fx, fy, cx, cy = config.intrinsics()
    info = CameraInfo(config.width, config.height, fx, fy, cx, cy)
    core = RenderCameraCore(config.renderer_name, info, ClippingRange(config.clip_near_m, config.clip_far_m),
                            RigidTransform())
    color = ColorRenderCamera(core, False)
    depth = DepthRenderCamera(core, DepthRange(config.depth_min_m, config.depth_max_m))
    return color, depth, info


def add_rgbd_camera(builder, scene_graph, config: RgbdCameraConfig | None = None, *, name: str = "camera",
                    point_cloud: bool = True, point_stride: int = 1) -> CameraHandles:
    """Adds a world-fixed RGB-D camera looking at the scene of ``scene_graph``.

    Args:
        builder: the ``DiagramBuilder`` that holds ``scene_graph``.
        scene_graph: the SceneGraph (shared with the MultibodyPlant and the human source).
        config: camera parameters (default: Kinect v1-like 640x480 at 30 Hz). The camera is
            built whatever ``config.enabled`` says; ``enabled`` is for experiments to decide.
        name: system name prefix (``name`` for the sensor, ``name + "_cloud"`` for the cloud).
        point_cloud: also add a :class:`DepthToPointCloud` fed by the depth image.
        point_stride: keep every ``point_stride``-th pixel row/column in the cloud.

    Returns:
        :class:`CameraHandles`. With ``rate_hz > 0`` the image ports are ``ZeroOrderHold``
        outputs (updated at ``t = k / rate_hz``; the initial value before the first update is
        an all-zero image); with ``rate_hz = 0`` they are the sensor's own ports.

    Raises:
        ConfigError: on an invalid config.
    """
    config = config if config is not None else RgbdCameraConfig(enabled=True)
    config.validate()
    ensure_renderer(scene_graph, config.renderer_name)
    color, depth, info = make_render_cameras(config)
    X_WC = _rigid_transform(config.X_WC_matrix())
    sensor = builder.AddSystem(RgbdSensor(SceneGraph.world_frame_id(), X_WC, color, depth))
    sensor.set_name(name)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    ports = {"color": sensor.color_image_output_port(), "depth": sensor.depth_image_32F_output_port(),
             "label": sensor.label_image_output_port() if config.render_label else None,
             "image_time": sensor.image_time_output_port()}
    holds = {}
    if config.rate_hz > 0.0:
        period = 1.0 / config.rate_hz
        w, h = config.width, config.height
        models = {"color": ImageRgba8U(w, h), "depth": ImageDepth32F(w, h), "label": ImageLabel16I(w, h)}
        for key in ("color", "depth", "label", "image_time"):
            if ports[key] is None:
                continue
            zoh = ZeroOrderHold(period, 1) if key == "image_time" else \
                ZeroOrderHold(period, AbstractValue.Make(models[key]))
            zoh = builder.AddSystem(zoh)
            zoh.set_name(f"{name}_{key}_hold")
            builder.Connect(ports[key], zoh.get_input_port())
            holds[key] = zoh
            ports[key] = zoh.get_output_port()
    handles = CameraHandles(config=config, scene_graph=scene_graph, sensor=sensor, rgbd=sensor,
                            color_camera=color, depth_camera=depth, camera_info=info, X_WC=X_WC,
                            color_image=ports["color"], depth_image=ports["depth"], label_image=ports["label"],
                            image_time=ports["image_time"], holds=holds)
    if point_cloud:
        cloud = builder.AddSystem(DepthToPointCloud(config, stride=point_stride))
        cloud.set_name(f"{name}_cloud")
        builder.Connect(handles.depth_image, cloud.get_input_port(0))
        handles.point_cloud = cloud
        handles.points_C = cloud.GetOutputPort("points_C")
        handles.points_W = cloud.GetOutputPort("points_W")
    return handles


class DepthToPointCloud(LeafSystem):
    """Back-projects a depth image into points in the camera frame and in the world frame.

    The numerics are :func:`camera_math.depth_to_points` and
    :func:`camera_math.transform_points`, with the intrinsics the renderer actually uses
    (:func:`render_intrinsics`, i.e. corrected by :data:`RENDER_PRINCIPAL_POINT_SHIFT`).
    Invalid pixels (0, +inf, outside ``[depth_min_m, depth_max_m]``) are dropped. The outputs
    are cached and depend only on
    the depth input, so behind the camera's image hold they are recomputed once per frame
    (when the held image changes), not at every evaluation.

    .. pydrake_system::

        name: DepthToPointCloud
        input_ports:
        - depth_image
        output_ports:
        - points_C
        - points_W

    Args:
        config: the camera whose intrinsics, pose ``X_WC`` and depth range are used.
        stride: keep pixels whose row and column are multiples of ``stride`` (>= 1).
    """

    def __init__(self, config: RgbdCameraConfig, *, stride: int = 1):
        super().__init__()
        config.validate()
        if not isinstance(stride, int) or stride < 1:
            raise ConfigError(f"DepthToPointCloud: stride={stride!r} must be an integer >= 1")
        self._K = render_intrinsics(config)
        self._X_WC = config.X_WC_matrix()
        self._zr = (config.depth_min_m, config.depth_max_m)
        self._stride = stride
        self._in = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        empty = np.zeros((0, 3))
        deps = {self.input_port_ticket(self._in.get_index())}
        self.DeclareAbstractOutputPort("points_C", lambda: AbstractValue.Make(empty.copy()),
                                       self._calc_C, prerequisites_of_calc=deps)
        self.DeclareAbstractOutputPort("points_W", lambda: AbstractValue.Make(empty.copy()),
                                       self._calc_W, prerequisites_of_calc=deps)

    def points_camera(self, depth: np.ndarray) -> np.ndarray:
        """The numpy back-projection used by the ports (depth ``(H, W)`` in metres)."""
        fx, fy, cx, cy = self._K
        s = self._stride
        z = np.asarray(depth, dtype=float)
        if z.ndim == 3:
            z = z[:, :, 0]
        if s > 1:
            # Sub-sampling pixel (s i, s j) keeps its pixel coordinates: scale the intrinsics.
            z = z[::s, ::s]
            fx, fy, cx, cy = fx / s, fy / s, cx / s, cy / s
        return camera_math.depth_to_points(z, fx, fy, cx, cy, z_min=self._zr[0], z_max=self._zr[1])

    def _calc_C(self, context, output):
        image = self._in.Eval(context)
        output.set_value(self.points_camera(np.asarray(image.data)))

    def _calc_W(self, context, output):
        P = self.get_output_port(0).Eval(context)
        output.set_value(camera_math.transform_points(self._X_WC, P))


# --------------------------------------------------------------------------------- images


def color_array(image) -> np.ndarray:
    """``ImageRgba8U`` -> ``(H, W, 3)`` uint8 RGB copy."""
    return np.array(image.data, copy=True)[:, :, :3]


def depth_array(image) -> np.ndarray:
    """``ImageDepth32F`` -> ``(H, W)`` float32 copy, metres (0 too near, +inf too far)."""
    return np.array(image.data, copy=True)[:, :, 0]


def label_array(image) -> np.ndarray:
    """``ImageLabel16I`` -> ``(H, W)`` int16 copy; background pixels are ``LABEL_EMPTY``."""
    return np.array(image.data, copy=True)[:, :, 0]


def _save_png(path: str | Path, array: np.ndarray) -> Path:
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    a = np.ascontiguousarray(array)
    if a.dtype == np.uint16:
        img = Image.fromarray(a)  # mode I;16 -> 16-bit greyscale PNG
    else:
        img = Image.fromarray(a.astype(np.uint8))
    img.save(path, format="PNG")
    return path


def save_color_png(path, color) -> Path:
    """Writes an RGB(A) image (``ImageRgba8U`` or an array) as an 8-bit RGB PNG."""
    a = color_array(color) if not isinstance(color, np.ndarray) else np.asarray(color)[:, :, :3]
    return _save_png(path, a.astype(np.uint8))


def save_depth_png(path, depth, *, mode: str = "mm16", z_min: float = 0.5, z_max: float = 4.5) -> Path:
    """Writes a depth image (metres) as PNG.

    Args:
        mode: ``"mm16"`` (default): 16-bit greyscale, depth in millimetres, 0 = invalid (the
            ROS/OpenNI ``16UC1`` convention; lossless to 1 mm, read back with
            ``np.asarray(PIL.Image.open(p)) / 1000``). ``"colormap"``: 8-bit RGB, viridis from
            ``z_min`` (dark) to ``z_max`` (bright), invalid = black (for looking at).
        z_min, z_max: valid depth interval in metres.
    """
    z = depth_array(depth) if not isinstance(depth, np.ndarray) else np.asarray(depth)
    if mode == "mm16":
        return _save_png(path, camera_math.depth_to_uint16_mm(z, z_min=z_min, z_max=z_max))
    if mode == "colormap":
        return _save_png(path, camera_math.colorize_depth(z, z_min=z_min, z_max=z_max))
    raise ConfigError(f"save_depth_png: mode={mode!r} must be 'mm16' or 'colormap'")


def save_label_png(path, labels, *, mode: str = "color") -> Path:
    """Writes a label image: ``"color"`` (8-bit RGB, one colour per label, background black)
    or ``"raw16"`` (16-bit greyscale of the raw label values)."""
    L = label_array(labels) if not isinstance(labels, np.ndarray) else np.asarray(labels)
    if mode == "color":
        return _save_png(path, camera_math.colorize_labels(L))
    if mode == "raw16":
        return _save_png(path, L.astype(np.int32).clip(0, 65535).astype(np.uint16))
    raise ConfigError(f"save_label_png: mode={mode!r} must be 'color' or 'raw16'")


def capture(camera: CameraHandles, root_context) -> dict:
    """Evaluates the camera's image ports in the diagram context ``root_context``; returns arrays.

    Keys: ``color`` (H, W, 3) uint8, ``depth`` (H, W) float32 m, ``label`` (H, W) int16 if
    rendered, and ``time`` (s) when they were rendered. With ``rate_hz > 0`` these are the
    images held since the last render event.
    """
    def ev(port):
        return port.Eval(port.get_system().GetMyContextFromRoot(root_context))

    out = {"color": color_array(ev(camera.color_image)), "depth": depth_array(ev(camera.depth_image))}
    if camera.label_image is not None:
        out["label"] = label_array(ev(camera.label_image))
    out["time"] = float(ev(camera.image_time)[0])
    return out


def point_clouds(camera: CameraHandles, root_context) -> tuple[np.ndarray, np.ndarray]:
    """Returns ``(points_C, points_W)`` of the camera's :class:`DepthToPointCloud` block."""
    if camera.point_cloud is None:
        raise ConfigError("point_clouds: the camera was added with point_cloud=False")
    ctx = camera.point_cloud.GetMyContextFromRoot(root_context)
    return camera.points_C.Eval(ctx), camera.points_W.Eval(ctx)


def save_images(out_dir, images: dict, *, prefix: str = "camera", z_min: float = 0.5,
                z_max: float = 4.5) -> dict:
    """Writes ``prefix_color.png``, ``prefix_depth.png`` (16-bit mm), ``prefix_depth_colormap.png``
    and ``prefix_label.png`` (colour-coded) from :func:`capture` output; returns the paths."""
    out_dir = Path(out_dir)
    paths = {"color": save_color_png(out_dir / f"{prefix}_color.png", images["color"]),
             "depth": save_depth_png(out_dir / f"{prefix}_depth.png", images["depth"], z_min=z_min, z_max=z_max),
             "depth_colormap": save_depth_png(out_dir / f"{prefix}_depth_colormap.png", images["depth"],
                                              mode="colormap", z_min=z_min, z_max=z_max)}
    if "label" in images:
        paths["label"] = save_label_png(out_dir / f"{prefix}_label.png", images["label"])
    return paths


def measure_render_ms(camera: CameraHandles, root_context, *, repeats: int = 5) -> dict:
    """Times the renderer for this camera's scene at the current poses in ``root_context``.

    Calls ``QueryObject.RenderColorImage`` / ``RenderDepthImage`` / ``RenderLabelImage``
    directly (no caching), ``repeats`` times each after one warm-up frame per image type.

    Returns:
        ``{"first_frame_ms", "color_ms", "depth_ms", "label_ms"}``: the wall time of the
        warm-up colour frame (includes loading geometry into VTK if nothing was rendered
        before) and the medians of the timed repeats. ``label_ms`` is NaN if the camera has no
        label image.
    """
    if repeats < 1:
        raise ConfigError(f"measure_render_ms: repeats={repeats!r} must be >= 1")
    sg = camera.scene_graph
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(root_context))
    world = SceneGraph.world_frame_id()
    X = camera.X_WC

    def timed(fn):
        t0 = time.perf_counter()
        fn()
        return 1e3 * (time.perf_counter() - t0)

    color = lambda: query.RenderColorImage(camera.color_camera, world, X)  # noqa: E731
    depth = lambda: query.RenderDepthImage(camera.depth_camera, world, X)  # noqa: E731
    label = lambda: query.RenderLabelImage(camera.color_camera, world, X)  # noqa: E731
    out = {"first_frame_ms": timed(color)}
    timed(depth)
    out["color_ms"] = float(np.median([timed(color) for _ in range(repeats)]))
    out["depth_ms"] = float(np.median([timed(depth) for _ in range(repeats)]))
    if camera.label_image is not None:
        timed(label)
        out["label_ms"] = float(np.median([timed(label) for _ in range(repeats)]))
    else:
        out["label_ms"] = float("nan")
    return out
