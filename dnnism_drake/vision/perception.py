"""Run-time perception of Ch. 10 as Drake blocks (§10.3, Fig. 10.6; spec-ch10 §5.3 items 4-10).

* :class:`KinectDepthNoise`: the Kinect v1 depth model of §10.4 on a depth image.
* :class:`RobotTwinCloud`: the digital twin ``R^b(q)`` with link labels (the "3D Model").
* :class:`ObstaclePointCloud`: depth frame + q -> the obstacle set ``O^b`` (10.8).
* :class:`NearestRobotObstacle`: ``O^b`` + q -> ``Λ``, ``p_r``, ``p_o``, the link (10.9).
* :func:`add_obstacle_perception`: wires the chain between a camera and the Panda station.

The numerics are :mod:`~dnnism_drake.vision.perception_math`.

**Once per camera frame.** Every block here computes in a periodic event at the camera
period and keeps the result in its state; output ports only read that state. Nothing is
recomputed when a 1 kHz controller evaluates an output.

**Time alignment** (spec P4). Blocks updated at the same instant see each other's
*previous* state, so a chain of periodic blocks would add one frame of delay per block and
pair an image with the wrong ``q``. Hence:

* :class:`ObstaclePointCloud` does the whole frame in one update -- the depth model, the
  back-projection, the twin at the measured ``q`` and (10.8) -- and reads the camera's *own*
  depth port (``CameraHandles.sensor.depth_image_32F_output_port()``), so the image it
  evaluates is rendered at the update instant ``t_k`` from the same context as the ``x`` it
  samples: image and ``q`` belong to the same instant. (Behind a ``ZeroOrderHold`` of the
  same period the image is the previous frame; then pass ``depth_is_held=True`` and the
  block pairs it with the ``x`` it sampled one period earlier.) It exports that ``x`` as
  ``x_image``.
* :class:`NearestRobotObstacle` takes ``O^b`` and ``x_image`` from it, updated a little later
  (``offset``; :func:`add_obstacle_perception` uses ``t_k + 1e-4 s``), so ``Λ`` of frame ``k``
  is ready before the next frame and uses the same ``q`` as ``O^b``.

Render labels of the scene: the plant's bodies carry their body index, the human 100
(:class:`~dnnism_drake.hri.human.HumanBody`), the floor 200.
"""

import dataclasses
from typing import Callable, Optional

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from dnnism_drake.errors import ConfigError, check_finite, check_positive
from dnnism_drake.vision import camera_math
from dnnism_drake.vision import perception_math as pm
from dnnism_drake.vision.camera import RgbdCameraConfig, render_intrinsics
from dnnism_drake.vision.perception_math import KinectNoiseConfig, ObstacleCloudConfig, RobotCloud

__all__ = ["KinectDepthNoise", "RobotTwinCloud", "ObstaclePointCloud", "NearestRobotObstacle", "PerceptionFrame",
           "PerceptionHandles", "PandaTwinKinematics", "add_obstacle_perception", "camera_pose_in_base",
           "CAMERA_PERIOD", "NEAREST_DELAY"]

#: The Kinect frame period, 30 fps (§10.4).
CAMERA_PERIOD = 1.0 / 30.0
#: Offset of :class:`NearestRobotObstacle` behind the frame instant in
#: :func:`add_obstacle_perception` [s] (it must follow :class:`ObstaclePointCloud`'s update).
NEAREST_DELAY = 1e-4


def _frame_index(t: float, period: float, offset: float) -> int:
    return max(0, int(round((t - offset) / period)))


def _as_matrix(X) -> np.ndarray:
    if isinstance(X, RigidTransform):
        return X.GetAsMatrix4()
    T = np.asarray(X, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ConfigError(f"X_BC has shape {T.shape}; expected a finite 4x4 matrix or a RigidTransform")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ConfigError("X_BC must be a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)")
    return T


def camera_pose_in_base(camera: RgbdCameraConfig, panda=None) -> np.ndarray:
    """``X_BC = X_WB^{-1} X_WC`` (4x4): the camera in the robot base frame ``panda_link0``.

    Args:
        camera: the camera (its ``X_WC``).
        panda: a :class:`~dnnism_drake.plants.panda.station.PandaConfig` (its ``base_xyz``,
            ``base_rpy``); None = the base at the world origin.
    """
    X_WB = np.eye(4)
    if panda is not None:
        X_WB = RigidTransform(RollPitchYaw(np.asarray(panda.base_rpy, float)),
                              np.asarray(panda.base_xyz, float)).GetAsMatrix4()
    return pm.invert_transform(X_WB) @ camera.X_WC_matrix()


class PandaTwinKinematics:
    """Maps the Panda station's state ``x = [q; q̇]`` (free joints) to the twin's link poses.

    The 7 joint angles are the free ones of ``x`` with the locked joints at their angle; the
    poses are the modified-DH chain (:func:`perception_math.panda_link_transforms`), which
    equals Drake's kinematics of our URDF to round-off (``diagrams/panda_station`` checks it).

    Args:
        panda: the station's :class:`~dnnism_drake.plants.panda.station.PandaConfig`
            (default ``PandaConfig()``).
    """

    def __init__(self, panda=None):
        from dnnism_drake.plants.panda.station import PandaConfig

        panda = panda if panda is not None else PandaConfig()
        panda.validate()
        self.panda = panda
        self.hand = bool(panda.hand)
        self.nq = panda.nq
        self._free = np.array(panda.free_joints) - 1
        self._q = np.zeros(7)
        for j, v in panda.locked_map().items():
            self._q[j - 1] = v

    @property
    def state_size(self) -> int:
        return 2 * self.nq

    def q_full(self, x) -> np.ndarray:
        q = self._q.copy()
        q[self._free] = np.asarray(x, dtype=float)[:self.nq]
        return q

    def __call__(self, x) -> list:
        return pm.panda_link_transforms(self.q_full(x), hand=self.hand)

    def twin(self, config: ObstacleCloudConfig) -> pm.RobotTwin:
        """The Panda twin sampled as ``config`` says (visual primitives, seeded)."""
        return pm.panda_twin(spacing=config.twin_spacing_m, seed=config.twin_seed, jitter=config.twin_jitter,
                             hand=self.hand)


def _kinematics(panda, twin, link_transforms, state_size, config, where):
    """(twin, link_transforms, state_size) from the Panda defaults or the given ones."""
    if link_transforms is None:
        kin = PandaTwinKinematics(panda)
        return (twin if twin is not None else kin.twin(config)), kin, kin.state_size
    if twin is None or state_size is None:
        raise ConfigError(f"{where}: with link_transforms, also give twin and state_size")
    if not isinstance(state_size, int) or state_size < 1:
        raise ConfigError(f"{where}: state_size={state_size!r} must be an integer >= 1")
    return twin, link_transforms, state_size


# ====================================================================================== noise
class KinectDepthNoise(LeafSystem):
    """The Kinect v1 depth model of §10.4 applied to each camera frame (spec §5.3 item 4).

    At ``t_k = offset + k period`` the block reads ``depth_image`` and stores
    :func:`perception_math.kinect_noise` of it with frame index ``k`` (the draw depends only on
    ``(seed, k)``); ``noisy_depth_image`` outputs the stored image (held between frames).

    .. pydrake_system::

        name: KinectDepthNoise
        input_ports:
        - depth_image
        output_ports:
        - noisy_depth_image

    :class:`ObstaclePointCloud` applies the same model itself (same seed and frame index give
    the same image), so this block is for looking at or logging the noisy images. Fed by a
    held image of the same period, it sees the previous frame (and labels it ``k``).

    Args:
        config: the model (``enabled = False`` passes the image through).
        width, height: the image size (the output's model value).
        period, offset: the frame period and phase [s].
    """

    def __init__(self, config: Optional[KinectNoiseConfig] = None, *, width: int, height: int,
                 period: float = CAMERA_PERIOD, offset: float = 0.0):
        super().__init__()
        config = config if config is not None else KinectNoiseConfig()
        config.validate()
        self._config = config
        self._period = check_positive("KinectDepthNoise", "period", period)
        self._offset = check_positive("KinectDepthNoise", "offset", offset, allow_zero=True)
        model = ImageDepth32F(int(width), int(height))
        self._in = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(model))
        self.DeclareAbstractOutputPort("noisy_depth_image",
                                       lambda: AbstractValue.Make(ImageDepth32F(int(width), int(height))),
                                       self._calc, prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._offset, self._update)

    @property
    def config(self) -> KinectNoiseConfig:
        return self._config

    def frame_index(self, t: float) -> int:
        return _frame_index(t, self._period, self._offset)

    def _update(self, context, state):
        image = self._in.Eval(context)
        noisy = pm.kinect_noise(np.asarray(image.data)[:, :, 0], self._config, self.frame_index(context.get_time()))
        out = ImageDepth32F(image.width(), image.height())
        out.mutable_data[:, :, 0] = noisy
        state.get_mutable_abstract_state(self._state).set_value(out)

    def _calc(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value())


# ====================================================================================== twin
class RobotTwinCloud(LeafSystem):
    """The digital twin ``R^b(q) = ∪_l X_BL_l(q) P_l`` (the "3D Model" of Fig. 10.6; spec §5.3
    item 7), posed once per period at the sampled ``x`` and held.

    .. pydrake_system::

        name: RobotTwinCloud
        input_ports:
        - x
        output_ports:
        - robot_cloud
        - robot_points

    * ``x`` (2 nq): the robot state ``[q; q̇]`` (only q is used).
    * ``robot_cloud``: abstract :class:`~dnnism_drake.vision.perception_math.RobotCloud` (points
      in the base frame, link labels, points in their link frames).
    * ``robot_points``: abstract ``(M, 3)`` float array, ``R^b`` alone.

    Args:
        config: the sampling parameters (``twin_spacing_m``, ``twin_seed``, ``twin_jitter``).
        panda: the Panda's config (default ``PandaConfig()``).
        twin, link_transforms, state_size: another robot: its :class:`RobotTwin`, a function
            ``x -> [X_BL]`` and the size of ``x`` (all three, or none for the Panda).
        period, offset: [s].
    """

    def __init__(self, config: Optional[ObstacleCloudConfig] = None, *, panda=None, twin=None,
                 link_transforms: Optional[Callable] = None, state_size: Optional[int] = None,
                 period: float = CAMERA_PERIOD, offset: float = 0.0):
        super().__init__()
        config = config if config is not None else ObstacleCloudConfig()
        config.validate()
        self.twin, self._fk, n = _kinematics(panda, twin, link_transforms, state_size, config, "RobotTwinCloud")
        self._period = check_positive("RobotTwinCloud", "period", period)
        self._x = self.DeclareVectorInputPort("x", n)
        self._state = self.DeclareAbstractState(AbstractValue.Make(RobotCloud.empty()))
        deps = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort("robot_cloud", lambda: AbstractValue.Make(RobotCloud.empty()),
                                       lambda c, o: o.set_value(c.get_abstract_state(self._state).get_value()),
                                       prerequisites_of_calc=deps)
        self.DeclareAbstractOutputPort("robot_points", lambda: AbstractValue.Make(np.zeros((0, 3))),
                                       lambda c, o: o.set_value(c.get_abstract_state(self._state).get_value().points),
                                       prerequisites_of_calc=deps)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, check_positive(
            "RobotTwinCloud", "offset", offset, allow_zero=True), self._update)

    def pose(self, x) -> RobotCloud:
        """``R^b`` at the state ``x``."""
        return self.twin.pose(self._fk(x))

    def _update(self, context, state):
        x = self._x.Eval(context)
        check_finite(self.get_name() or "RobotTwinCloud", context.get_time(), x=x)
        state.get_mutable_abstract_state(self._state).set_value(self.pose(x))


# ====================================================================================== obstacles
@dataclasses.dataclass(frozen=True, eq=False)
class PerceptionFrame:
    """What :class:`ObstaclePointCloud` keeps of one frame (its abstract state)."""

    time: float
    """The update instant t_k [s] (-1 before the first frame)."""
    frame_index: int
    """k (the noise draw); -1 before the first frame."""
    obstacles: np.ndarray
    """``O^b`` (N, 3), base frame."""
    robot: RobotCloud
    """``R^b`` posed at ``x_image``."""
    x_image: np.ndarray
    """The state the frame was paired with (the image instant)."""
    x_sampled: np.ndarray
    """The state read at this update (used by the next frame when ``depth_is_held``)."""
    counts: dict
    """Point counts after each stage (:class:`perception_math.ObstacleExtraction`)."""

    @classmethod
    def empty(cls, n: int) -> "PerceptionFrame":
        return cls(-1.0, -1, np.zeros((0, 3)), RobotCloud.empty(), np.zeros(n), np.zeros(n), {})


class ObstaclePointCloud(LeafSystem):
    """The obstacle set of one depth frame (§10.3, Fig. 10.6): ``O^b`` by (10.8), in the base frame.

    At every ``t_k = offset + k period``:

    1. the depth image (metres) goes through the Kinect v1 model (§10.4,
       :func:`perception_math.kinect_noise` with frame index ``k``; ``config.noise``);
    2. ``K^c``: back-projection with the intrinsics the renderer uses
       (:func:`~dnnism_drake.vision.camera.render_intrinsics`) and the camera's depth range
       (0 and +inf dropped);
    3. ``R^b(q) = ∪_l X_BL_l(q) P_l``: the twin at the sampled ``q``;
    4. (10.8) with the workspace crop, voxels, optional plane removal and DBSCAN
       (:func:`perception_math.extract_obstacles`): ``O^b = {p in X_BC K^c : dist(p, R^b) >=
       r_f} ∩ Crop`` (distances are frame-invariant, so the set difference of (10.8) in the
       camera frame and the conversion ``O^b = (T_b^c)^{-1} O^c`` are done in one go).

    .. pydrake_system::

        name: ObstaclePointCloud
        input_ports:
        - depth_image
        - x
        - X_BC
        output_ports:
        - obstacle_points
        - num_obstacle_points
        - robot_cloud
        - x_image
        - image_time

    * ``depth_image``: ``ImageDepth32F`` (abstract), Drake's ``depth_image_32f``. Connect the
      sensor's own port (rendered at the update instant; see the module docstring).
    * ``x`` (2 nq): the robot state ``[q; q̇]``, e.g. ``PandaHandles.state_output``.
    * ``X_BC`` (optional, abstract ``RigidTransform``): the camera pose in the base frame, e.g.
      the hand-eye calibration's estimate; unconnected = the ``X_BC`` parameter. It is the
      inverse of ``T_b^c`` of (10.4) (which maps base to camera coordinates).
    * ``obstacle_points``: abstract ``(N, 3)`` float array ``O^b``.
    * ``num_obstacle_points`` (1): N.
    * ``robot_cloud``: abstract :class:`~dnnism_drake.vision.perception_math.RobotCloud`,
      ``R^b`` of the frame.
    * ``x_image`` (2 nq): the state paired with the frame (feed it to
      :class:`NearestRobotObstacle`).
    * ``image_time`` (1): t_k of the frame (-1 before the first one).

    All outputs read the abstract state (no direct feedthrough).

    Args:
        camera: the camera's config (intrinsics, size, depth range; its pose gives the default
            ``X_BC``).
        config: :class:`~dnnism_drake.vision.perception_math.ObstacleCloudConfig`.
        panda: the Panda's config (default ``PandaConfig()``): state size, locked joints,
            hand, base pose.
        twin, link_transforms, state_size: another robot (see :class:`RobotTwinCloud`).
        X_BC: the camera pose in the base frame (4x4 or ``RigidTransform``); default
            :func:`camera_pose_in_base` (the true pose: the calibrated one comes through the
            ``X_BC`` port).
        period: the frame period [s]; default ``1 / camera.rate_hz`` (1/30 s if on demand).
        offset: the phase [s] (that of the camera).
        depth_is_held: the depth input is a hold of the same period and phase (one frame old):
            pair it with the ``x`` sampled at the previous update.

    Notes:
        [NOT IN DISS.] the static-scene removal (crop, plane, DBSCAN) and the noise model (see
        the config). [UNSURE] (10.9) reads ``a ∈ M^b`` in the OCR; ``R^b`` is meant (spec
        §2.4). ``M^b = ∅`` (§10.4).
    """

    def __init__(self, camera: RgbdCameraConfig, config: Optional[ObstacleCloudConfig] = None, *, panda=None,
                 twin=None, link_transforms: Optional[Callable] = None, state_size: Optional[int] = None,
                 X_BC=None, period: Optional[float] = None, offset: float = 0.0, depth_is_held: bool = False):
        super().__init__()
        where = "ObstaclePointCloud"
        camera.validate()
        config = config if config is not None else ObstacleCloudConfig()
        config.validate()
        self._camera, self._config = camera, config
        self.twin, self._fk, n = _kinematics(panda, twin, link_transforms, state_size, config, where)
        self._n = n
        if X_BC is None:
            X_BC = camera_pose_in_base(camera, getattr(self._fk, "panda", None))
        self._X_BC = _as_matrix(X_BC)
        if period is None:
            period = 1.0 / camera.rate_hz if camera.rate_hz > 0 else CAMERA_PERIOD
        self._period = check_positive(where, "period", period)
        self._offset = check_positive(where, "offset", offset, allow_zero=True)
        if not isinstance(depth_is_held, bool):
            raise ConfigError(f"{where}: depth_is_held={depth_is_held!r} must be True or False")
        self._held = depth_is_held
        self._K = render_intrinsics(camera)
        self._zr = (camera.depth_min_m, camera.depth_max_m)

        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F()))
        self._x = self.DeclareVectorInputPort("x", n)
        self._X_in = self.DeclareAbstractInputPort("X_BC", AbstractValue.Make(RigidTransform()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(PerceptionFrame.empty(n)))
        deps = {self.abstract_state_ticket(self._state)}
        frame = lambda c: c.get_abstract_state(self._state).get_value()  # noqa: E731
        self.DeclareAbstractOutputPort("obstacle_points", lambda: AbstractValue.Make(np.zeros((0, 3))),
                                       lambda c, o: o.set_value(frame(c).obstacles), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("num_obstacle_points", 1,
                                     lambda c, o: o.SetAtIndex(0, float(frame(c).obstacles.shape[0])),
                                     prerequisites_of_calc=deps)
        self.DeclareAbstractOutputPort("robot_cloud", lambda: AbstractValue.Make(RobotCloud.empty()),
                                       lambda c, o: o.set_value(frame(c).robot), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("x_image", n, lambda c, o: o.SetFromVector(frame(c).x_image),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("image_time", 1, lambda c, o: o.SetAtIndex(0, frame(c).time),
                                     prerequisites_of_calc=deps)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, self._offset, self._update)

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> ObstacleCloudConfig:
        return self._config

    @property
    def period(self) -> float:
        return self._period

    @property
    def camera(self) -> RgbdCameraConfig:
        return self._camera

    @property
    def render_intrinsics(self) -> tuple:
        """``(fx, fy, cx, cy)`` used for the back-projection (the renderer's, see
        :func:`~dnnism_drake.vision.camera.render_intrinsics`)."""
        return tuple(self._K)

    @property
    def X_BC(self) -> np.ndarray:
        """The camera-pose parameter (4x4), used while the ``X_BC`` port is unconnected."""
        return self._X_BC.copy()

    def frame_index(self, t: float) -> int:
        return _frame_index(t, self._period, self._offset)

    # ------------------------------------------------------------------ numerics
    def camera_points(self, depth, frame_index: int) -> np.ndarray:
        """``K^c`` of a depth image ``(H, W)`` [m] after the depth model (frame ``frame_index``)."""
        z = pm.kinect_noise(depth, self._config.noise, frame_index)
        fx, fy, cx, cy = self._K
        s = self._config.pixel_stride
        if s > 1:
            z = z[::s, ::s]
            fx, fy, cx, cy = fx / s, fy / s, cx / s, cy / s
        return camera_math.depth_to_points(z, fx, fy, cx, cy, z_min=self._zr[0], z_max=self._zr[1])

    def process_frame(self, depth, x, frame_index: int, X_BC=None, *, time: float = 0.0,
                      x_sampled=None) -> PerceptionFrame:
        """The whole frame (steps 1-4 above) as numpy: what the periodic update stores.

        Args:
            depth: ``(H, W)`` depth [m] (Drake's 32F convention).
            x: the robot state at the image instant.
            frame_index: k (the noise draw).
            X_BC: camera pose in the base frame (default: the parameter).
            time: t_k, recorded in the frame.
            x_sampled: the state read at this update (default ``x``).
        """
        T = self._X_BC if X_BC is None else _as_matrix(X_BC)
        x = np.asarray(x, dtype=float).copy()
        robot = self.twin.pose(self._fk(x))
        ex = pm.extract_obstacles(self.camera_points(depth, frame_index), T, robot.points, self._config)
        return PerceptionFrame(time=float(time), frame_index=int(frame_index), obstacles=ex.points, robot=robot,
                               x_image=x, x_sampled=x.copy() if x_sampled is None else np.asarray(x_sampled, float),
                               counts=dict(ex.counts))

    def _update(self, context, state):
        t = context.get_time()
        name = self.get_name() or "ObstaclePointCloud"
        x_now = np.asarray(self._x.Eval(context), dtype=float).copy()
        check_finite(name, t, x=x_now)
        x_image = x_now
        if self._held:
            prev = context.get_abstract_state(self._state).get_value()
            if prev.frame_index >= 0:
                x_image = prev.x_sampled
        X_BC = self._X_in.Eval(context).GetAsMatrix4() if self._X_in.HasValue(context) else None
        image = self._depth.Eval(context)
        frame = self.process_frame(np.asarray(image.data)[:, :, 0], x_image, self.frame_index(t), X_BC,
                                   time=t, x_sampled=x_now)
        state.get_mutable_abstract_state(self._state).set_value(frame)


# ====================================================================================== closest pair
class NearestRobotObstacle(LeafSystem):
    """The closest robot-obstacle pair and ``Λ`` (10.2), (10.3), (10.9) (spec §5.3 item 10).

    At every ``t = offset + k period`` the block poses the twin ``R^b`` at the ``x`` input,
    finds ``(p_r, p_o) = argmin_{a in R^b, b in O^b} ||a - b||`` over the links not in
    ``config.excluded_links`` (link 0 by default, spec P7) with a KD-tree
    (:func:`perception_math.nearest_pair`), and stores ``[Λ, p_r, p_o, link, p_r^L, valid]``
    in its discrete state. With ``O^b = ∅`` (or nothing within ``config.max_distance_m``):
    ``Λ = +inf``, ``valid = 0``, ``link_index = -1``, points 0.

    .. pydrake_system::

        name: NearestRobotObstacle
        input_ports:
        - obstacle_points
        - x
        output_ports:
        - Lambda
        - p_r
        - p_o
        - link_index
        - p_r_local
        - valid

    * ``obstacle_points``: abstract ``(N, 3)`` ``O^b`` (``ObstaclePointCloud.obstacle_points``).
    * ``x`` (2 nq): the state of the frame, ``ObstaclePointCloud.x_image`` (so ``R^b`` and
      ``O^b`` belong to the same instant; the plant state would pair the frame with a ``q``
      up to one period later).
    * ``Lambda`` (1) [m]; ``p_r``, ``p_o`` (3): the pair in the base frame; ``link_index`` (1):
      the twin link of ``p_r`` (Panda: 0..8 = ``panda_link0..8``, 9 = ``panda_hand``, the
      indices of :data:`~dnnism_drake.control.avoidance_math.LINK_NAMES`); ``p_r_local`` (3):
      ``p_r`` in that link's frame; ``valid`` (1): 1 if a pair was found.

    All outputs read the discrete state (no direct feedthrough; held between frames).

    Args:
        config: ``excluded_links``, ``max_distance_m`` and the twin sampling (the twin must be
            the one :class:`ObstaclePointCloud` uses; the same config gives the same samples).
        panda, twin, link_transforms, state_size: as :class:`RobotTwinCloud`.
        period, offset: [s]; the offset must put the update after the
            :class:`ObstaclePointCloud` update of the same frame (e.g. :data:`NEAREST_DELAY`).
    """

    def __init__(self, config: Optional[ObstacleCloudConfig] = None, *, panda=None, twin=None,
                 link_transforms: Optional[Callable] = None, state_size: Optional[int] = None,
                 period: float = CAMERA_PERIOD, offset: float = 0.0):
        super().__init__()
        where = "NearestRobotObstacle"
        config = config if config is not None else ObstacleCloudConfig()
        config.validate()
        self._config = config
        self.twin, self._fk, n = _kinematics(panda, twin, link_transforms, state_size, config, where)
        self._period = check_positive(where, "period", period)
        self._offset = check_positive(where, "offset", offset, allow_zero=True)
        self._O = self.DeclareAbstractInputPort("obstacle_points", AbstractValue.Make(np.zeros((0, 3))))
        self._x = self.DeclareVectorInputPort("x", n)
        self._xd = self.DeclareDiscreteState(self._pack(pm.NearestPair.none()))
        deps = {self.xd_ticket()}
        for name, sl in (("Lambda", slice(0, 1)), ("p_r", slice(1, 4)), ("p_o", slice(4, 7)),
                         ("link_index", slice(7, 8)), ("p_r_local", slice(8, 11)), ("valid", slice(11, 12))):
            self.DeclareVectorOutputPort(name, sl.stop - sl.start, self._reader(sl), prerequisites_of_calc=deps)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, self._offset, self._update)

    @property
    def config(self) -> ObstacleCloudConfig:
        return self._config

    @staticmethod
    def _pack(pair: pm.NearestPair) -> np.ndarray:
        return np.r_[pair.distance, pair.p_robot, pair.p_obstacle, float(pair.link), pair.p_robot_local,
                     1.0 if pair.valid else 0.0]

    def _reader(self, sl):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(self._xd).get_value()[sl])
        return calc

    def compute(self, obstacles, x) -> pm.NearestPair:
        """The pair for ``O^b`` and the state ``x`` (what the update stores)."""
        robot = self.twin.pose(self._fk(x))
        return pm.nearest_pair(robot, obstacles, excluded_links=self._config.excluded_links,
                               max_distance=self._config.max_distance_m)

    def _update(self, context, discrete_state):
        x = self._x.Eval(context)
        check_finite(self.get_name() or "NearestRobotObstacle", context.get_time(), x=x)
        pair = self.compute(self._O.Eval(context), x)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(self._pack(pair))


# ====================================================================================== wiring
@dataclasses.dataclass
class PerceptionHandles:
    """What :func:`add_obstacle_perception` added."""

    cloud: ObstaclePointCloud
    nearest: NearestRobotObstacle
    obstacle_points: object
    """Output port: abstract ``(N, 3)`` ``O^b``."""
    Lambda: object
    """Output port (1): Λ [m]."""
    p_r: object
    p_o: object
    link_index: object
    p_r_local: object
    valid: object
    X_BC_input: object
    """``ObstaclePointCloud``'s optional camera-pose input (a calibration connects here)."""


def add_obstacle_perception(builder, camera, panda, config: Optional[ObstacleCloudConfig] = None, *,
                            name: str = "perception", X_BC=None,
                            nearest_delay: float = NEAREST_DELAY) -> PerceptionHandles:
    """Adds :class:`ObstaclePointCloud` and :class:`NearestRobotObstacle` between a camera and
    the Panda station (the perception half of Fig. 10.6).

    The cloud block reads the sensor's own depth port (rendered at the update instant; with a
    held camera the same render serves the holds) and ``panda.state_output``; the
    closest-pair block reads ``obstacle_points`` and ``x_image`` and updates
    ``nearest_delay`` s after each frame.

    Args:
        builder: the ``DiagramBuilder``.
        camera: :class:`~dnnism_drake.vision.camera.CameraHandles`.
        panda: :class:`~dnnism_drake.plants.panda.station.PandaHandles`.
        config: the perception parameters.
        name: prefix of the block names (``name + "_cloud"``, ``name + "_nearest"``).
        X_BC: camera pose in the base frame (default: the true one from the two configs).
        nearest_delay: offset of the closest-pair update behind the frame [s], in (0, period).
    """
    config = config if config is not None else ObstacleCloudConfig()
    cloud = ObstaclePointCloud(camera.config, config, panda=panda.config, X_BC=X_BC)
    if not 0.0 < nearest_delay < cloud.period:
        raise ConfigError(f"add_obstacle_perception: nearest_delay={nearest_delay!r} must be in (0, {cloud.period!r})")
    cloud = builder.AddNamedSystem(f"{name}_cloud", cloud)
    nearest = builder.AddNamedSystem(f"{name}_nearest", NearestRobotObstacle(
        config, panda=panda.config, twin=cloud.twin, period=cloud.period, offset=nearest_delay))
    builder.Connect(camera.sensor.depth_image_32F_output_port(), cloud.GetInputPort("depth_image"))
    builder.Connect(panda.state_output, cloud.GetInputPort("x"))
    builder.Connect(cloud.GetOutputPort("obstacle_points"), nearest.GetInputPort("obstacle_points"))
    builder.Connect(cloud.GetOutputPort("x_image"), nearest.GetInputPort("x"))
    return PerceptionHandles(cloud=cloud, nearest=nearest, obstacle_points=cloud.GetOutputPort("obstacle_points"),
                             Lambda=nearest.GetOutputPort("Lambda"), p_r=nearest.GetOutputPort("p_r"),
                             p_o=nearest.GetOutputPort("p_o"), link_index=nearest.GetOutputPort("link_index"),
                             p_r_local=nearest.GetOutputPort("p_r_local"), valid=nearest.GetOutputPort("valid"),
                             X_BC_input=cloud.GetInputPort("X_BC"))
