"""The scripted human of the Ch. 10 avoidance experiment (spec-ch10 §3.2 E2), as YAML data.

The dissertation's operator "moves freely in the workspace" (§10.4); the simulation replaces
them by a seeded script of waypoints for the kinematic :class:`~dnnism_drake.hri.human.HumanBody`:

* :class:`HumanWaypoint`: a pose (base ``[x, y, z, yaw]`` and the six arm angles) reached at a
  speed [m/s] of a tracked body point (or in a given time), then held for a dwell time;
* :class:`HumanScriptConfig`: the list of waypoints plus the body height, the interpolation
  profile and the seed the random parts were drawn with; loadable and editable as YAML
  (:func:`load_human_script`, ``dnnism_drake.experiments.load_config``);
* :func:`script_trajectories`: the Drake ``PiecewisePolynomial`` s for the ``base_pose`` and
  ``arm_angles`` inputs; :func:`add_scripted_human` wires a scripted body into a diagram;
* presets: :func:`scenario_a` (the hand approaches the TCP head-on), :func:`scenario_b` (the
  forearm sweeps past the elbow), :func:`scenario_c` (the torso walks past), :func:`scenario_d`
  (seeded random waypoints) and :func:`chapter10_script` (the four in sequence, 40 s).

Geometry of the presets (the Panda's base ``panda_link0`` at the world origin, q_d = the
ready pose, TCP p_e,d = [0.307, 0, 0.487] m): the person stands on a floor ``floor_z = -0.75``
m below the robot base, i.e. the Panda is on a 0.75 m bench [NOT GIVEN; with both on the same
floor a 1.75 m person's hand cannot come lower than 0.82 m, so it could not reach the TCP at
0.49 m]. Sweep the approach speed of (a) with ``scenario_a(speed=v)``, by editing the one
``speed`` field of the waypoint labelled ``"a:approach"`` in YAML, or with
:func:`with_speed`.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import functools
import math
from typing import Optional

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.hri import human_math as hm
from dnnism_drake.hri import script_math as sm

__all__ = ["HumanScriptConfig", "HumanWaypoint", "RELAXED_ARMS", "FLOOR_Z", "add_scripted_human",
           "chapter10_script", "load_human_script", "scenario_a", "scenario_b", "scenario_c", "scenario_d",
           "script_trajectories", "with_speed"]

#: The person's floor below the robot base [m]: the Panda on a 0.75 m bench [NOT GIVEN].
FLOOR_Z = -0.75
#: Relaxed arms hanging slightly forward: [flexion, abduction, elbow] left then right [rad].
RELAXED_ARMS = [0.15, 0.05, 0.3, 0.15, 0.05, 0.3]


@dataclasses.dataclass
class HumanWaypoint:
    """One pose of the script and how it is reached.

    Attributes:
        label: a name for messages and for :func:`with_speed` (e.g. ``"a:approach"``).
        base: ``[x, y, z, yaw]`` of the body's floor frame in world [m, rad]; empty = the
            previous waypoint's (not allowed for the first).
        arms: ``[phi_l, alpha_l, eps_l, phi_r, alpha_r, eps_r]`` [rad] (flexion, abduction,
            elbow; :mod:`~dnnism_drake.hri.human_math`); empty = the previous waypoint's.
        speed: [m/s] > 0: the move from the previous waypoint takes the time in which the
            ``track`` point(s) never exceed this speed (exactly this speed for a pure base
            translation); 0 = use ``duration``.
        duration: [s] the move time when ``speed`` is 0.
        dwell: [s] time spent at the pose after arriving.
        track: the point(s) whose speed is meant: ``"hand_r"``, ``"hand_l"``, ``"base"`` or
            ``"any"`` (the fastest body keypoint: base, torso top, head, shoulders, elbows,
            hands).

    The first waypoint is the pose at t = 0: give it no speed and no duration.
    """

    label: str = ""
    base: list[float] = dataclasses.field(default_factory=list)
    arms: list[float] = dataclasses.field(default_factory=list)
    speed: float = 0.0
    duration: float = 0.0
    dwell: float = 0.0
    track: str = "any"


@dataclasses.dataclass
class HumanScriptConfig:
    """A scripted human: waypoints in order (spec-ch10 §3.2 E2).

    Attributes:
        waypoints: the :class:`HumanWaypoint` s; the first is the pose at t = 0. Empty = not
            set (use a preset, e.g. :func:`chapter10_script`).
        height_m: the body height [m]; must equal the ``HumanConfig.height_m`` of the body it
            drives (:func:`add_scripted_human` sets it). [NOT GIVEN] 1.75 m, an average adult.
        profile: ``"linear"``: first-order hold, constant speed on each move (the speeds of
            spec E2 are constant speeds; the velocity jumps at the waypoints); ``"smooth"``:
            zero velocity at every waypoint (cubic), the move times 1.5 times longer so the
            peak speed is still ``speed``.
        seed: the seed the random waypoints of :func:`scenario_d` were drawn with (the
            waypoints are stored expanded, so this is a record: editing it changes nothing;
            call ``scenario_d(seed)`` / ``chapter10_script(seed)`` for a new draw).
    """

    waypoints: list[HumanWaypoint] = dataclasses.field(default_factory=list)
    height_m: float = 1.75
    profile: str = "linear"
    seed: int = 0

    def validate(self, where: str = "HumanScriptConfig") -> None:
        if not (isinstance(self.height_m, (int, float)) and 0.5 <= self.height_m <= 2.5):
            raise ConfigError(f"{where}.height_m={self.height_m!r} must be in [0.5, 2.5] m")
        if self.profile not in sm.PROFILES:
            raise ConfigError(f"{where}.profile={self.profile!r}; allowed: {sm.PROFILES}")
        if not isinstance(self.seed, int):
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer")
        if not self.waypoints:
            raise ConfigError(f"{where}.waypoints is empty: give at least one waypoint, or use a preset "
                              "(chapter10_script(), scenario_a() ... scenario_d())")
        self._resolve(where)
        times = self.schedule(where)[0]
        if times[-1] <= 0.0:
            raise ConfigError(f"{where}: the script lasts 0 s; give a move or a dwell")

    @staticmethod
    def _entry(where: str, i: int, wp) -> str:
        return f"{where}.waypoints[{i}]" + (f" ({wp.label!r})" if getattr(wp, "label", "") else "")

    def _resolve(self, where: str = "HumanScriptConfig") -> list[tuple[np.ndarray, np.ndarray]]:
        """The poses with empty fields filled from the previous waypoint; checks every entry."""
        poses = []
        for i, wp in enumerate(self.waypoints):
            name = self._entry(where, i, wp)
            if not isinstance(wp, HumanWaypoint):
                raise ConfigError(f"{name} is a {type(wp).__name__}; expected a HumanWaypoint")
            fields = {}
            for field, size in (("base", 4), ("arms", 6)):
                value = getattr(wp, field)
                if len(value) == 0:
                    if i == 0:
                        raise ConfigError(f"{name}.{field} is empty: the first waypoint needs a full pose "
                                          f"({size} numbers)")
                    fields[field] = poses[-1][0 if field == "base" else 1]
                else:
                    try:
                        fields[field] = as_vector(name, field, value, size=size)
                    except ConfigError as err:
                        raise ConfigError(f"{err} ({'[x, y, z, yaw]' if size == 4 else 'six arm angles'})") from None
            for field in ("speed", "duration", "dwell"):
                value = getattr(wp, field)
                if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                    raise ConfigError(f"{name}.{field}={value!r} must be a finite number >= 0")
            if wp.track not in sm.TRACKS:
                raise ConfigError(f"{name}.track={wp.track!r}; allowed: {sm.TRACKS}")
            if i == 0 and (wp.speed > 0.0 or wp.duration > 0.0):
                raise ConfigError(f"{name}: the first waypoint is the pose at t = 0; its speed={wp.speed!r} and "
                                  f"duration={wp.duration!r} must be 0 (use dwell to wait there)")
            if i > 0 and wp.speed > 0.0 and wp.duration > 0.0:
                raise ConfigError(f"{name}: give speed={wp.speed!r} or duration={wp.duration!r}, not both")
            if i > 0 and wp.speed == 0.0 and wp.duration == 0.0:
                raise ConfigError(f"{name}: give a speed > 0 [m/s] or a duration > 0 [s] for the move to it")
            poses.append((fields["base"], fields["arms"]))
        return poses

    def poses(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The waypoints' ``(base (4), arms (6))`` with empty fields filled in."""
        return self._resolve()

    def schedule(self, where: str = "HumanScriptConfig"):
        """``(times (K,), bases (K, 4), arms (K, 6), index (K,))``: the knots of
        :func:`script_math.schedule` (index = the waypoint of each knot)."""
        poses = self._resolve(where)
        moves = [(wp.speed, wp.duration, wp.dwell, wp.track) for wp in self.waypoints]
        try:
            return sm.schedule(self.height_m, poses, moves, profile=self.profile, where=f"{where}.waypoints")
        except ConfigError as err:
            msg = str(err)
            for i, wp in enumerate(self.waypoints):   # add the label to the entry's name
                tag = f"{where}.waypoints[{i}]:"
                if msg.startswith(tag) and wp.label:
                    msg = f"{self._entry(where, i, wp)}:" + msg[len(tag):]
            raise ConfigError(msg) from None

    def arrival_times(self) -> list[float]:
        """The time [s] at which each waypoint is reached."""
        times, _, _, index = self.schedule()
        return [float(times[np.flatnonzero(index == i)[0]]) for i in range(len(self.waypoints))]

    def end_time(self) -> float:
        """The script's length [s] (the pose is held afterwards)."""
        return float(self.schedule()[0][-1])

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(base, arms)`` at time(s) t, in numpy (the same values as :func:`script_trajectories`)."""
        times, bases, arms, _ = self.schedule()
        return (sm.sample_schedule(times, bases, t, profile=self.profile),
                sm.sample_schedule(times, arms, t, profile=self.profile))

    def hand_positions(self, t, side: str = "r") -> np.ndarray:
        """World positions of the ``side`` hand centre at the times ``t`` (N, 3)."""
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        bases, arms = self.sample(ts)
        return np.array([hm.hand_position(self.height_m, b, a, side) for b, a in zip(bases, arms)])


def with_speed(config: HumanScriptConfig, label: str, speed: float) -> HumanScriptConfig:
    """A copy of ``config`` with the speed of the waypoint labelled ``label`` set (e.g. an
    approach-speed sweep: ``with_speed(chapter10_script(), "a:approach", 0.5)``)."""
    hits = [i for i, wp in enumerate(config.waypoints) if wp.label == label]
    if len(hits) != 1:
        raise ConfigError(f"with_speed: label={label!r} matches {len(hits)} waypoints; expected exactly one "
                          f"(labels: {[wp.label for wp in config.waypoints]})")
    check_positive("with_speed", "speed", speed)
    wps = list(config.waypoints)
    wps[hits[0]] = dataclasses.replace(wps[hits[0]], speed=float(speed), duration=0.0)
    return dataclasses.replace(config, waypoints=wps)


# ----------------------------------------------------------------------------- YAML
def load_human_script(filename=None, *, data: Optional[str] = None) -> HumanScriptConfig:
    """Loads a :class:`HumanScriptConfig` from YAML; a bad entry raises ONE ConfigError that
    names it (``waypoints[i] ('label')``), also for a misspelt key or a value of the wrong type."""
    from dnnism_drake.experiments import load_config

    try:
        return load_config(HumanScriptConfig, filename=filename, data=data)
    except ConfigError as err:
        if "waypoints[" in str(err):
            raise
        hint = _find_bad_entry(filename, data)
        if hint is None:
            raise
        raise ConfigError(f"{hint}: {err}") from None


def _find_bad_entry(filename, data) -> Optional[str]:
    """The name of the first waypoint whose YAML does not parse as a HumanWaypoint."""
    from pydrake.common import yaml as dyaml

    try:
        raw = dyaml.yaml_load_data(filename=str(filename)) if filename is not None else dyaml.yaml_load_data(data)
    except Exception:   # noqa: BLE001 - the load error itself is the message then
        return None
    entries = raw.get("waypoints") if isinstance(raw, dict) else None
    if not isinstance(entries, list):
        return None
    for i, entry in enumerate(entries):
        label = entry.get("label", "") if isinstance(entry, dict) else ""
        name = f"HumanScriptConfig.waypoints[{i}]" + (f" ({label!r})" if label else "")
        try:
            dyaml.yaml_load_typed(schema=HumanWaypoint, data=dyaml.yaml_dump(entry))
        except Exception:   # noqa: BLE001 - Drake raises RuntimeError/ValueError/TypeError
            return name
    return None


# ----------------------------------------------------------------------------- Drake
def script_trajectories(config: HumanScriptConfig):
    """``(base_trajectory, arm_trajectory)``: ``PiecewisePolynomial`` s with 4 and 6 rows for the
    ``base_pose`` and ``arm_angles`` inputs of :class:`~dnnism_drake.hri.human.HumanBody`
    (``add_human(..., trajectory=, arm_trajectory=)``). ``"linear"``: first-order hold;
    ``"smooth"``: cubic Hermite with zero velocity at every knot. Both hold their end values
    after the script ends."""
    from pydrake.trajectories import PiecewisePolynomial

    config.validate()
    times, bases, arms, _ = config.schedule()
    out = []
    for values in (bases, arms):
        if config.profile == "smooth":
            out.append(PiecewisePolynomial.CubicHermite(times, values.T, np.zeros_like(values.T)))
        else:
            out.append(PiecewisePolynomial.FirstOrderHold(times, values.T))
    return tuple(out)


def add_scripted_human(builder, scene_graph, script: HumanScriptConfig, config=None):
    """Adds a :class:`~dnnism_drake.hri.human.HumanBody` driven by ``script``; returns the
    :class:`~dnnism_drake.hri.human.HumanHandles`.

    Args:
        config: the body's ``HumanConfig`` (default: one with ``height_m = script.height_m``);
            its height must equal the script's.
    """
    from dnnism_drake.hri.human import HumanConfig, add_human

    config = HumanConfig(height_m=script.height_m) if config is None else config
    if abs(config.height_m - script.height_m) > 1e-12:
        raise ConfigError(f"add_scripted_human: HumanConfig.height_m={config.height_m!r} differs from the script's "
                          f"height_m={script.height_m!r} (the script's hand positions assume its height)")
    base_traj, arm_traj = script_trajectories(script)
    return add_human(builder, scene_graph, config, trajectory=base_traj, arm_trajectory=arm_traj)


# ----------------------------------------------------------------------------- presets
def _q_d(q_d):
    from dnnism_drake.plants.panda.parameters import Q_READY

    return tuple(float(v) for v in (Q_READY if q_d is None else as_vector("preset", "q_d", q_d, size=7)))


def _tcp(q_d) -> np.ndarray:
    from dnnism_drake.plants.panda import kinematics as K

    return K.fk_ee(np.asarray(q_d))[:3, 3]


@functools.lru_cache(maxsize=8)
def _shell(q_d: tuple):
    return sm.panda_shell(np.asarray(q_d))


def _wp(label, base, arms, **kw) -> HumanWaypoint:
    return HumanWaypoint(label=label, base=[float(v) for v in base], arms=[float(v) for v in arms], **kw)


def _pose(wp: HumanWaypoint):
    return np.asarray(wp.base, dtype=float), np.asarray(wp.arms, dtype=float)


def _reach_arms(height: float, floor_z: float, hand_z: float, forward: float) -> list[float]:
    d = hm.BodyDimensions.from_height(height)
    phi, eps = sm.reach_posture(height, forward, d.shoulder_z + floor_z - hand_z)
    return RELAXED_ARMS[:3] + [phi, 0.0, eps]


def _a_waypoints(speed, *, retreat_speed, start_distance, stop_distance, dwell, lead_in, forward, floor_z,
                 height_m, q_d):
    p_e = _tcp(q_d)
    arms = _reach_arms(height_m, floor_z, p_e[2], forward)
    start = sm.base_for_hand(height_m, p_e + [start_distance, 0.0, 0.0], math.pi, arms, "r")
    stop = sm.base_for_hand(height_m, p_e + [stop_distance, 0.0, 0.0], math.pi, arms, "r")
    return [_wp("a:start", start, arms, dwell=lead_in),
            _wp("a:approach", stop, arms, speed=speed, track="hand_r", dwell=dwell),
            _wp("a:retreat", start, arms, speed=retreat_speed, track="hand_r")]


def scenario_a(speed: float = 0.2, *, retreat_speed: float = 0.2, start_distance: float = 0.7,
               stop_distance: float = 0.04, dwell: float = 3.0, lead_in: float = 1.0, forward: float = 0.45,
               floor_z: float = FLOOR_Z, height_m: float = 1.75, q_d=None) -> HumanScriptConfig:
    """E2 (a): the right hand approaches the end effector head-on along -x_b.

    The person faces -x (yaw π) in front of the robot, the right arm held in a fixed reach
    posture (hand ``forward`` m in front of the shoulder, at the TCP height; :func:`script_math.
    reach_posture`), and steps forward: the hand centre moves on the line ``p_e,d + s x_b``
    from ``s = start_distance`` to ``s = stop_distance`` at ``speed``, dwells, and retreats at
    ``retreat_speed``. ``p_e,d`` = the TCP at q_d. [UNSURE] "from 0.7 m" read as 0.7 m from
    p_e,d; "about 4 cm from p_e,d" = the hand centre 4 cm in front of the TCP (the simulated
    Panda has no gripper: with the robot frozen at q_d the hand's surface comes to about 5 cm
    from the flange, panda_link8, below the 0.12 m target, so the robot must move). 10.6 s at the
    defaults (``lead_in`` 1 s, 3.3 s, ``dwell`` 3 s, 3.3 s).

    Args:
        speed: the approach speed [m/s] (the sweep parameter, 0.1-1.0).
    """
    q = _q_d(q_d)
    check_positive("scenario_a", "speed", speed)
    if not start_distance > stop_distance:
        raise ConfigError(f"scenario_a: start_distance={start_distance!r} must be > stop_distance={stop_distance!r}")
    wps = _a_waypoints(speed, retreat_speed=retreat_speed, start_distance=start_distance,
                       stop_distance=stop_distance, dwell=dwell, lead_in=lead_in, forward=forward, floor_z=floor_z,
                       height_m=height_m, q_d=q)
    return HumanScriptConfig(waypoints=wps, height_m=height_m)


@functools.lru_cache(maxsize=16)
def _b_hand_x(clearance: float, hand_z: float, forward: float, floor_z: float, height_m: float, q_d: tuple) -> float:
    """The hand x of the (b) sweep line whose closest approach to the robot is ``clearance``."""
    shell = _shell(q_d)
    arms = _reach_arms(height_m, floor_z, hand_z, forward)
    ys = np.linspace(-0.25, 0.25, 11)

    def gap(x):
        return min(sm.clearance_to_robot(height_m, sm.base_for_hand(height_m, [x, y, hand_z], 0.0, arms), arms, shell)
                   for y in ys)

    lo, hi = -1.5, -0.1     # hand x: far behind the robot ... inside it
    if gap(lo) < clearance:
        raise ConfigError(f"scenario_b: clearance={clearance!r} m is not reachable")
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if gap(mid) >= clearance:
            lo = mid
        else:
            hi = mid
        if hi - lo < 5e-4:
            break
    return lo


def _b_waypoints(speed, *, clearance, half_width, hand_z, forward, lead_in, floor_z, height_m, q_d):
    if hand_z is None:
        from dnnism_drake.control.avoidance_math import link_transform

        hand_z = float(link_transform(np.asarray(q_d), 4)[2, 3])   # the elbow (link 4 origin) height
    x = _b_hand_x(float(clearance), float(hand_z), float(forward), float(floor_z), float(height_m), q_d)
    arms = _reach_arms(height_m, floor_z, hand_z, forward)
    start = sm.base_for_hand(height_m, [x, -half_width, hand_z], 0.0, arms)
    end = sm.base_for_hand(height_m, [x, half_width, hand_z], 0.0, arms)
    return [_wp("b:start", start, arms, dwell=lead_in),
            _wp("b:sweep", end, arms, speed=speed, track="hand_r")]


def scenario_b(speed: float = 0.25, *, clearance: float = 0.15, half_width: float = 0.7,
               hand_z: Optional[float] = None, forward: float = 0.55, lead_in: float = 0.5,
               floor_z: float = FLOOR_Z, height_m: float = 1.75, q_d=None) -> HumanScriptConfig:
    """E2 (b): the right forearm sweeps laterally past the elbow (link 4).

    The person stands behind the robot (facing +x, yaw 0) with the right arm reaching forward,
    the hand at the height of the elbow (link 4's origin at q_d, 0.615 m) and ``forward`` m in
    front of the shoulder, and side-steps along +y: the hand moves from y = -half_width to
    +half_width at ``speed``. The line is placed so that the closest approach of the body to
    the robot at q_d is ``clearance`` [NOT GIVEN: 0.15 m, inside λ0 = 0.3 so the robot must
    react, above the 0.12 m target], reached as the hand passes the elbow (y ≈ 0); the
    closest body part is the right hand, the forearm about 4 cm further. 6.1 s at the
    defaults.
    """
    q = _q_d(q_d)
    check_positive("scenario_b", "speed", speed)
    check_positive("scenario_b", "clearance", clearance)
    wps = _b_waypoints(speed, clearance=clearance, half_width=half_width, hand_z=hand_z, forward=forward,
                       lead_in=lead_in, floor_z=floor_z, height_m=height_m, q_d=q)
    return HumanScriptConfig(waypoints=wps, height_m=height_m)


def _c_waypoints(speed, *, torso_distance, half_length, lead_in, floor_z, height_m):
    d = hm.BodyDimensions.from_height(height_m)
    y = torso_distance + d.torso_radius
    return [_wp("c:start", [-half_length, y, floor_z, 0.0], RELAXED_ARMS, dwell=lead_in),
            _wp("c:pass", [half_length, y, floor_z, 0.0], RELAXED_ARMS, speed=speed, track="base")]


def scenario_c(speed: float = 0.5, *, torso_distance: float = 0.58, half_length: float = 0.9,
               lead_in: float = 0.5, floor_z: float = FLOOR_Z, height_m: float = 1.75) -> HumanScriptConfig:
    """E2 (c): the torso walks past the robot, outside λ0.

    The person walks along +x (facing it, yaw 0, arms relaxed) on the line whose closest
    torso-surface point passes ``torso_distance`` from the base axis (the world z axis), on
    the +y side: [UNSURE] "0.5-0.6 m from the base" read as the torso surface; 0.58 m keeps
    the nearest body point (the right arm) about 0.33 m from the robot at q_d, i.e. outside
    λ0 = 0.3 (no avoidance, the flag stays 0). [NOT GIVEN] the walking speed, 0.5 m/s (a slow
    walk). 4.1 s at the defaults.
    """
    check_positive("scenario_c", "speed", speed)
    wps = _c_waypoints(speed, torso_distance=torso_distance, half_length=half_length, lead_in=lead_in,
                       floor_z=floor_z, height_m=height_m)
    return HumanScriptConfig(waypoints=wps, height_m=height_m)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _d_waypoints(seed, start, *, random_time, speed, d_min, d_max, floor_z, height_m, q_d):
    """Random right-hand/body waypoints: each within [d_min, d_max] of the robot at q_d, the
    whole move at least d_min from it, reached at <= speed (track "any")."""
    rng = np.random.default_rng(seed)
    shell = _shell(q_d)
    prev_b, prev_a = (np.asarray(v, dtype=float) for v in start)
    angle = math.atan2(prev_b[1], prev_b[0])
    wps, t, k = [], 0.0, 0
    while t < random_time:
        for _attempt in range(300):
            ang = angle + rng.uniform(-1.0, 1.0)
            rad = rng.uniform(0.7, 1.05)
            yaw = prev_b[3] + _wrap(ang + math.pi + rng.uniform(-0.35, 0.35) - prev_b[3])
            arms = np.r_[RELAXED_ARMS[:3], rng.uniform(0.2, 1.6), rng.uniform(0.0, 0.5), rng.uniform(0.0, 1.4)]
            base = np.array([rad * math.cos(ang), rad * math.sin(ang), floor_z, yaw])
            c = sm.clearance_to_robot(height_m, base, arms, shell)
            if not d_min <= c <= d_max:
                continue
            if all(sm.clearance_to_robot(height_m, *sm.blend((prev_b, prev_a), (base, arms), s), shell) >= d_min
                   for s in np.linspace(0.0, 1.0, 9)[1:-1]):
                break
        else:
            raise ConfigError(f"scenario_d: no admissible random waypoint after 300 draws (seed={seed!r}, "
                              f"d_min={d_min!r}, d_max={d_max!r})")
        dwell = float(rng.uniform(0.3, 0.8))
        wps.append(_wp(f"d:random{k}", base, arms, speed=speed, track="any", dwell=dwell))
        t += sm.move_time(height_m, (prev_b, prev_a), (base, arms), speed=speed, track="any") + dwell
        prev_b, prev_a, angle, k = base, arms, ang, k + 1
    return wps


def _d_exit(last, *, radius, speed, floor_z, dwell):
    b = np.asarray(last[0], dtype=float)
    r = math.hypot(b[0], b[1])
    out = np.array([b[0] * radius / r, b[1] * radius / r, floor_z, b[3]])
    return [_wp("d:exit", out, RELAXED_ARMS, speed=speed, track="any", dwell=dwell)]


D_START = [1.2, 0.0, FLOOR_Z, math.pi]


def scenario_d(seed: int = 0, *, random_time: float = 7.0, speed: float = 0.3, d_min: float = 0.1,
               d_max: float = 0.8, start=None, exit_dwell: float = 2.0, floor_z: float = FLOOR_Z,
               height_m: float = 1.75, q_d=None) -> HumanScriptConfig:
    """E2 (d): seeded random waypoints within [d_min, d_max] = [0.1, 0.8] m of the robot.

    From ``start`` (default: standing 1.2 m in front of the robot, facing it, arms relaxed),
    draw base poses around the robot (0.7-1.05 m from the base axis, within ±57° of the
    previous bearing, facing the robot ±20°) and right-arm angles (flexion 0.2-1.6, abduction
    0-0.5, elbow 0-1.4 rad) until the body's ground-truth distance to the robot at q_d is in
    [d_min, d_max] and stays ≥ d_min along the move; each is reached with every body
    keypoint at ≤ ``speed`` (track "any") and held 0.3-0.8 s, for about ``random_time`` s;
    then the person steps out to 1.3 m and waits ``exit_dwell`` s. [NOT GIVEN] the
    distributions; 0.3 m/s is the spec's speed bound (§6 item 10).
    """
    q = _q_d(q_d)
    if start is None:
        start = (np.r_[D_START[:2], floor_z, D_START[3]], np.asarray(RELAXED_ARMS, dtype=float))
    start = tuple(np.asarray(v, dtype=float) for v in start)
    first = _wp("d:start", start[0], start[1])
    wps = _d_waypoints(seed, start, random_time=random_time, speed=speed, d_min=d_min, d_max=d_max, floor_z=floor_z,
                       height_m=height_m, q_d=q)
    wps += _d_exit(_pose(wps[-1]), radius=1.3, speed=0.6, floor_z=floor_z, dwell=exit_dwell)
    return HumanScriptConfig(waypoints=[first] + wps, height_m=height_m, seed=int(seed))


def _transition(tag: str, pose0, pose1, *, walk_radius: float, walk_speed: float, arm_speed: float,
                height_m: float) -> list[HumanWaypoint]:
    """Lower the arms, walk around the robot (outside ``walk_radius`` from the base axis),
    raise the arms: waypoints from ``pose0`` to ``pose1`` (the last one is ``pose1``)."""
    b0, a0 = (np.asarray(v, dtype=float) for v in pose0)
    b1, a1 = (np.asarray(v, dtype=float) for v in pose1)
    relaxed = np.asarray(RELAXED_ARMS, dtype=float)
    out = []
    if not np.allclose(a0, relaxed):
        out.append(_wp(f"{tag}:lower", b0, relaxed, speed=arm_speed, track="any"))
    corners = sm.detour(b0, b1, radius=walk_radius)
    path = [b0[:2]] + corners + [b1[:2]]
    lengths = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(np.array(path), axis=0), axis=1))]
    dyaw = _wrap(b1[3] - b0[3])
    for j, (xy, s) in enumerate(zip(path[1:], lengths[1:] / max(lengths[-1], 1e-12)), start=1):
        base = np.r_[xy, b0[2] + s * (b1[2] - b0[2]), b0[3] + s * dyaw]
        if j == len(path) - 1:
            base[3] = b1[3]
        if np.linalg.norm(np.array(xy) - path[j - 1]) > 1e-9:
            out.append(_wp(f"{tag}:walk{j}", base, relaxed, speed=walk_speed, track="any"))
    if not np.allclose(a1, relaxed):
        out.append(_wp(f"{tag}:raise", b1, a1, speed=arm_speed, track="any"))
    return out


def chapter10_script(seed: int = 0, *, approach_speed: float = 0.2, duration: float = 40.0,
                     floor_z: float = FLOOR_Z, height_m: float = 1.75, q_d=None) -> HumanScriptConfig:
    """E2: scenarios (a)-(d) in sequence, 40 s at the default speeds.

    At seed 0: (a) 0-10.6 s; a transition around the robot's -y side (arms lowered, every
    keypoint at ≤ 1 m/s, the base outside 0.95 m from the robot's base axis) 10.6-15.5 s;
    (b) 15.5-20.8 s (the sweep over ±0.6 m); a short transition; (c) 21.9-25.4 s (±0.75 m);
    (d) about 6 s of random waypoints from where (c) ends; the exit; and a final wait so that
    the script lasts ``duration`` s (longer if the parts need more, e.g. at a slow
    ``approach_speed``: the wait is at least 3 s). The last ≥ 3 s have nobody within λ0, for
    the robot's return to q_d (spec §3.2 acceptance).

    The approach speed is the ``speed`` of the waypoint labelled ``"a:approach"``
    (``approach_speed`` here, or :func:`with_speed`, or one edit in the YAML).
    """
    q = _q_d(q_d)
    common = dict(floor_z=floor_z, height_m=height_m)
    a = _a_waypoints(approach_speed, retreat_speed=0.2, start_distance=0.7, stop_distance=0.04, dwell=3.0,
                     lead_in=1.0, forward=0.45, q_d=q, **common)
    b = _b_waypoints(0.25, clearance=0.15, half_width=0.6, hand_z=None, forward=0.55, lead_in=0.5, q_d=q, **common)
    c = _c_waypoints(0.5, torso_distance=0.58, half_length=0.75, lead_in=0.5, **common)
    walk = dict(walk_radius=0.95, walk_speed=1.0, arm_speed=0.8, height_m=height_m)
    wps = list(a)
    for tag, part in (("a->b", b), ("b->c", c)):
        trans = _transition(tag, _pose(wps[-1]), _pose(part[0]), **walk)
        trans[-1] = dataclasses.replace(trans[-1], label=part[0].label, dwell=part[0].dwell)
        wps += trans + part[1:]
    d = _d_waypoints(seed, _pose(wps[-1]), random_time=6.0, speed=0.3, d_min=0.1, d_max=0.8, q_d=q, **common)
    wps += d + _d_exit(_pose(d[-1]), radius=1.3, speed=0.6, floor_z=floor_z, dwell=0.0)
    script = HumanScriptConfig(waypoints=wps, height_m=height_m, seed=int(seed))
    pad = duration - script.end_time()
    wps[-1] = dataclasses.replace(wps[-1], dwell=max(pad, 3.0))
    return dataclasses.replace(script, waypoints=wps)
