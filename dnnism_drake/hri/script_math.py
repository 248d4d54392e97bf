"""Numerics of the scripted human of Ch. 10 (pure numpy; spec-ch10 §3.2 E2).

A script is a list of poses ``(base (4) = [x, y, z, yaw], arms (6))`` of the primitive body
of :mod:`~dnnism_drake.hri.human_math`, reached one after the other. Between two poses the
base and the arm angles are interpolated linearly in the blend ``s ∈ [0, 1]``; the move time
is set from a speed: ``T = max_s |dp/ds| / speed`` for the tracked body point(s) ``p``, so
that the tracked point never moves faster than ``speed`` and moves exactly at ``speed`` when
the motion is a pure translation of the base (every preset move near the robot is one).

Also here: the sagittal two-link inverse kinematics of an arm (:func:`reach_posture`), the
base that puts a hand at a point (:func:`base_for_hand`), the "walk around the robot" route
between two poses (:func:`detour`), and the analytic ground-truth clearance between the body
and the Panda's primitive shell at a configuration q (:func:`panda_shell`,
:func:`clearance_to_robot`) used to check that a script keeps the body out of the robot.
"""

from __future__ import annotations

import math

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.hri import human_math as hm

#: Tracked points of a move: the right/left hand centre, the base origin (floor point between
#: the feet), or "any" = the fastest of the body keypoints (:func:`keypoints`).
TRACKS = ("hand_r", "hand_l", "base", "any")

#: Samples of the blend s per move for the speed bound and the clearance checks.
MOVE_SAMPLES = 33


def arm_lengths(height: float) -> tuple[float, float]:
    """``(L1, L2)``: shoulder-elbow and elbow-hand-centre lengths [m] (the hand sphere centre
    is on the forearm axis, 0.6 r_hand beyond the forearm, :func:`human_math.body_primitives`)."""
    d = hm.BodyDimensions.from_height(height)
    return d.upper_arm, d.forearm + 0.6 * d.hand_radius


def reach_posture(height: float, forward: float, drop: float) -> tuple[float, float]:
    """``(phi, eps)``: shoulder flexion and elbow flexion (abduction 0) that put the hand centre
    ``forward`` m in front of and ``drop`` m below the shoulder (elbow down, 0 ≤ eps ≤ π).

    Two-link IK in the sagittal plane: ``forward = L1 sin φ + L2 sin(φ+ε)``, ``drop = L1 cos φ +
    L2 cos(φ+ε)``. Raises ConfigError if the point is out of reach.
    """
    L1, L2 = arm_lengths(height)
    r2 = forward**2 + drop**2
    c = (r2 - L1**2 - L2**2) / (2 * L1 * L2)
    if not -1.0 <= c <= 1.0:
        raise ConfigError(f"reach_posture: the point (forward={forward!r}, drop={drop!r}) m is at "
                          f"{math.sqrt(r2):.3f} m from the shoulder; the arm reaches [{abs(L1 - L2):.3f}, "
                          f"{L1 + L2:.3f}] m")
    eps = math.acos(c)
    phi = math.atan2(forward, drop) - math.atan2(L2 * math.sin(eps), L1 + L2 * math.cos(eps))
    return phi, eps


def base_for_hand(height: float, hand, yaw: float, arms, side: str = "r") -> np.ndarray:
    """The base pose ``[x, y, z, yaw]`` that puts the ``side`` hand centre at ``hand`` with the
    given yaw and arm angles (the hand is rigid in the base frame, so this is a translation)."""
    at_origin = hm.hand_position(height, [0.0, 0.0, 0.0, yaw], arms, side)
    p = np.asarray(hand, dtype=float).reshape(3) - at_origin
    return np.r_[p, float(yaw)]


def keypoints(height: float, base, arms) -> np.ndarray:
    """``(9, 3)`` world points: base origin, torso top, head centre, both shoulders, elbows and
    hand centres (the points whose speed bounds a move with ``track="any"``)."""
    d = hm.BodyDimensions.from_height(height)
    poses = hm.frame_poses(height, base, arms)
    X = poses["body"]
    pts = [X[:3, 3], X[:3, :3] @ [0.0, 0.0, d.shoulder_z] + X[:3, 3],
           X[:3, :3] @ [0.0, 0.0, d.height - d.head_radius] + X[:3, 3]]
    L2 = arm_lengths(height)[1]
    for side in ("l", "r"):
        pts.append(poses[f"upper_arm_{side}"][:3, 3])
        F = poses[f"forearm_{side}"]
        pts.append(F[:3, 3])
        pts.append(F[:3, :3] @ [0.0, 0.0, -L2] + F[:3, 3])
    return np.array(pts)


def tracked_points(height: float, base, arms, track: str) -> np.ndarray:
    """``(M, 3)`` the points of ``track`` (one of :data:`TRACKS`)."""
    if track == "hand_r":
        return hm.hand_position(height, base, arms, "r").reshape(1, 3)
    if track == "hand_l":
        return hm.hand_position(height, base, arms, "l").reshape(1, 3)
    if track == "base":
        return np.asarray(base, dtype=float)[:3].reshape(1, 3)
    if track == "any":
        return keypoints(height, base, arms)
    raise ConfigError(f"tracked_points: track={track!r}; allowed: {TRACKS}")


def blend(pose0, pose1, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The linear interpolation of ``(base, arms)`` pairs at ``s ∈ [0, 1]``."""
    b0, a0 = (np.asarray(v, dtype=float) for v in pose0)
    b1, a1 = (np.asarray(v, dtype=float) for v in pose1)
    return b0 + s * (b1 - b0), a0 + s * (a1 - a0)


def path_rate(height: float, pose0, pose1, track: str, samples: int = MOVE_SAMPLES) -> float:
    """``max_s |dp/ds|`` [m] over the tracked points on the linear blend (the tracked-point
    speed is this rate divided by the move time). Exact for a pure base translation."""
    ss = np.linspace(0.0, 1.0, samples)
    P = np.array([tracked_points(height, *blend(pose0, pose1, s), track) for s in ss])   # (S, M, 3)
    rates = np.linalg.norm(np.diff(P, axis=0), axis=2) / np.diff(ss)[:, None]
    return float(np.max(rates)) if rates.size else 0.0


def move_time(height: float, pose0, pose1, *, speed: float, track: str, profile: str = "linear") -> float:
    """The move time [s] for which the tracked points never exceed ``speed`` [m/s].

    ``"linear"`` (first-order hold): ``T = max_s |dp/ds| / speed``; ``"smooth"`` (cubic with
    zero velocity at both ends, peak rate 1.5): 1.5 times that. 0 when nothing moves.
    """
    T = path_rate(height, pose0, pose1, track) / speed
    return 1.5 * T if profile == "smooth" else T


def detour(start, end, *, radius: float, max_step: float = math.radians(30.0)) -> list[np.ndarray]:
    """Intermediate base positions ``(x, y)`` of a walk from ``start`` to ``end`` that keeps at
    least ``radius`` from the world z axis (the robot base): out along the radius, around on
    a polygon of radius ``radius / cos(max_step / 2)`` (whose edges stay outside ``radius``),
    and in again. Points already outside need no radial leg. Returns the corners (excluding
    start and end); empty when the straight segment already keeps ``radius``."""
    p0, p1 = np.asarray(start, dtype=float)[:2], np.asarray(end, dtype=float)[:2]
    if _segment_distance_to_origin(p0, p1) >= radius:
        return []
    R = radius / math.cos(0.5 * max_step)
    a0, a1 = math.atan2(p0[1], p0[0]), math.atan2(p1[1], p1[0])
    da = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
    n = max(1, int(math.ceil(abs(da) / max_step)))
    corners = [R * np.array([math.cos(a0 + da * i / n), math.sin(a0 + da * i / n)]) for i in range(n + 1)]
    if np.linalg.norm(p0) >= R:
        corners = corners[1:]
    if np.linalg.norm(p1) >= R:
        corners = corners[:-1]
    return corners


def _segment_distance_to_origin(p0, p1) -> float:
    d = p1 - p0
    den = float(d @ d)
    t = 0.0 if den == 0.0 else float(np.clip(-(p0 @ d) / den, 0.0, 1.0))
    return float(np.linalg.norm(p0 + t * d))


# ----------------------------------------------------------------------------- ground truth
def panda_shell(q, *, spacing: float = 0.02, return_links: bool = False):
    """The Panda's primitive shell (the project's model, every visual and collision shape of
    :data:`~dnnism_drake.plants.panda.model.LINK_GEOMETRY` and the hand) at ``q`` as
    ``(points (N, 3), radii (N,))``: capsules are sampled along their axis with their radius,
    spheres are their centre with theirs, cylinders and boxes are surface points (at most
    ``spacing`` apart) with radius 0. The robot is the union of the balls; the
    distance of a body to it is ``min_i (d_body(p_i) - r_i)``. With ``return_links`` a third
    array ``(N,)`` gives each point's link index (:data:`~dnnism_drake.control.avoidance_math.
    LINK_NAMES`)."""
    from dnnism_drake.control.avoidance_math import link_index_of, link_transform
    from dnnism_drake.plants.panda import kinematics as K
    from dnnism_drake.plants.panda.model import HAND_GEOMETRY, LINK_GEOMETRY

    frames = K.forward_kinematics(q)
    pts, radii, links = [], [], []
    shapes = [(name, s) for name, lst in LINK_GEOMETRY.items() for s in lst] + [("panda_hand", s) for s in HAND_GEOMETRY]
    for link, (kind, dims, xyz, rpy, _mat, _collide) in shapes:
        li = link_index_of(link)
        T = link_transform(q, li, frames)
        n_before = sum(p.shape[0] for p in pts)
        R = T[:3, :3] @ K.rpy_to_matrix(rpy)
        o = T[:3, :3] @ np.asarray(xyz, dtype=float) + T[:3, 3]
        if kind == "capsule":
            r, length = dims
            n = max(2, int(math.ceil(length / spacing)) + 1)
            zs = np.linspace(-0.5 * length, 0.5 * length, n)
            pts.append(o + np.outer(zs, R[:, 2]))
            radii.append(np.full(n, r))
        elif kind == "cylinder":
            local = _cylinder_surface(dims[0], dims[1], spacing)
            pts.append(local @ R.T + o)
            radii.append(np.zeros(local.shape[0]))
        elif kind == "sphere":
            pts.append(o.reshape(1, 3))
            radii.append(np.array([dims[0]]))
        elif kind == "box":
            half = 0.5 * np.asarray(dims, dtype=float)
            axes = [np.linspace(-h, h, max(2, int(math.ceil(2 * h / spacing)) + 1)) for h in half]
            g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            on_face = np.any(np.isclose(np.abs(g), half), axis=1)
            local = g[on_face]
            pts.append(local @ R.T + o)
            radii.append(np.zeros(local.shape[0]))
        else:   # pragma: no cover - the model has no other kinds
            raise ConfigError(f"panda_shell: unknown shape kind {kind!r}")
        links.append(np.full(sum(p.shape[0] for p in pts) - n_before, li))
    if return_links:
        return np.vstack(pts), np.concatenate(radii), np.concatenate(links)
    return np.vstack(pts), np.concatenate(radii)


def _cylinder_surface(r: float, length: float, spacing: float) -> np.ndarray:
    """Points on the side and the two caps of a z-axis cylinder centred at the origin."""
    n_ring = max(8, int(math.ceil(2 * math.pi * r / spacing)))
    ang = np.linspace(0.0, 2 * math.pi, n_ring, endpoint=False)
    ring = np.column_stack([np.cos(ang), np.sin(ang)])
    zs = np.linspace(-0.5 * length, 0.5 * length, max(2, int(math.ceil(length / spacing)) + 1))
    side = np.column_stack([np.tile(r * ring, (zs.size, 1)), np.repeat(zs, n_ring)])
    caps = []
    for rr in np.arange(r - spacing, 0.0, -spacing):
        m = max(6, int(math.ceil(2 * math.pi * rr / spacing)))
        a = np.linspace(0.0, 2 * math.pi, m, endpoint=False)
        caps.append(np.column_stack([rr * np.cos(a), rr * np.sin(a)]))
    disc = np.vstack(caps + [np.zeros((1, 2))])
    top = np.column_stack([disc, np.full(disc.shape[0], 0.5 * length)])
    bottom = np.column_stack([disc, np.full(disc.shape[0], -0.5 * length)])
    return np.vstack([side, top, bottom])


def clearance_to_robot(height: float, base, arms, shell, *, exclude=()) -> float:
    """Ground-truth distance [m] between the posed body and a robot shell from
    :func:`panda_shell` (negative when they overlap); ``exclude``: body primitive names left
    out (e.g. ``("hand_r",)``)."""
    prims = [p for p in hm.body_primitives(height) if p.name not in exclude]
    prims = hm.primitives_in_world(prims, hm.frame_poses(height, base, arms))
    pts, radii = shell[0], shell[1]
    return float(np.min(hm.distance_to_body(pts, prims) - radii))


def body_to_axis_distance(height: float, base, arms, part: str = "torso") -> float:
    """Horizontal distance [m] from the world z axis (the robot base) to the surface of one
    body primitive (default the torso cylinder): ``|(x, y)| - radius`` of its axis point."""
    prims = dict((p.name, p) for p in hm.body_primitives(height))
    if part not in prims:
        raise ConfigError(f"body_to_axis_distance: part={part!r}; allowed: {sorted(prims)}")
    prim = prims[part]
    X = hm.frame_poses(height, base, arms)[prim.frame] @ prim.X_FG
    return float(np.hypot(X[0, 3], X[1, 3]) - prim.dims[0])


# ----------------------------------------------------------------------------- timing
PROFILES = ("linear", "smooth")


def schedule(height: float, poses, moves, *, profile: str = "linear", where: str = "script"):
    """Knot times of a script.

    Args:
        height: the body height [m].
        poses: ``N`` pairs ``(base (4), arms (6))``, the waypoints in order (the first is the
            pose at t = 0).
        moves: ``N`` tuples ``(speed, duration, dwell, track)``: waypoint i (i ≥ 1) is reached
            in ``duration`` s, or, if ``speed > 0``, in :func:`move_time` for that speed;
            ``dwell`` s are then spent there (waypoint 0: only its dwell counts).
        profile: ``"linear"`` or ``"smooth"`` (the move-time factor of :func:`move_time`).
        where: prefix of the error messages.

    Returns:
        ``(times (K,), bases (K, 4), arms (K, 6), index (K,))``: strictly increasing knot times
        with the pose at each (an arrival and, after a dwell, a departure knot) and the
        waypoint index of each knot.

    Raises:
        ConfigError naming the waypoint when a move has zero length and no duration.
    """
    times, bases, arms, index = [], [], [], []
    t = 0.0
    for i, ((b, a), (speed, duration, dwell, track)) in enumerate(zip(poses, moves)):
        if i > 0:
            if speed > 0.0:
                T = move_time(height, poses[i - 1], (b, a), speed=speed, track=track, profile=profile)
                if T <= 1e-9:
                    raise ConfigError(f"{where}[{i}]: the tracked point ({track!r}) does not move from the previous "
                                      f"waypoint, so speed={speed!r} gives no time; give duration > 0 instead "
                                      "(or another track)")
            else:
                T = float(duration)
            t += T
        times.append(t)
        bases.append(np.asarray(b, dtype=float))
        arms.append(np.asarray(a, dtype=float))
        index.append(i)
        if dwell > 0.0:
            t += float(dwell)
            times.append(t)
            bases.append(np.asarray(b, dtype=float))
            arms.append(np.asarray(a, dtype=float))
            index.append(i)
    return np.array(times), np.array(bases).reshape(-1, 4), np.array(arms).reshape(-1, 6), np.array(index)


def sample_schedule(times, values, t, *, profile: str = "linear") -> np.ndarray:
    """The scripted value at time(s) ``t`` (held before the first and after the last knot):
    ``"linear"`` = first-order hold; ``"smooth"`` = per segment ``v0 + (3τ² - 2τ³)(v1 - v0)``
    (the cubic Hermite through the knots with zero velocity at every knot).

    Args:
        times: ``(K,)`` knot times; values: ``(K, m)``; t: a time or an array of times.
    Returns:
        ``(m,)`` or ``(len(t), m)``.
    """
    T = np.asarray(times, dtype=float)
    V = np.asarray(values, dtype=float)
    ts = np.atleast_1d(np.asarray(t, dtype=float))
    tc = np.clip(ts, T[0], T[-1])
    k = np.clip(np.searchsorted(T, tc, side="right") - 1, 0, max(T.size - 2, 0))
    if T.size == 1:
        out = np.repeat(V[:1], ts.size, axis=0)
    else:
        tau = (tc - T[k]) / (T[k + 1] - T[k])
        if profile == "smooth":
            tau = tau * tau * (3.0 - 2.0 * tau)
        out = V[k] + tau[:, None] * (V[k + 1] - V[k])
    return out[0] if np.ndim(t) == 0 else out
