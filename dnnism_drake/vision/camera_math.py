"""Pinhole-camera numerics for the simulated RGB-D camera (Ch. 10, §10.4); pure numpy.

Conventions (the same as Drake's ``RgbdSensor`` and OpenCV): the camera frame ``C`` has its
origin at the optical centre, ``x`` to the right of the image, ``y`` down and ``z`` along the
optical axis. Pixel ``(u, v)`` = (column, row); the centre of the top-left pixel is ``(0, 0)``.
A point ``p_C = (X, Y, Z)`` with depth ``Z > 0`` projects to

    u = fx X / Z + cx,    v = fy Y / Z + cy,

and a depth pixel ``z`` at ``(u, v)`` back-projects to

    p_C = ((u - cx) z / fx, (v - cy) z / fy, z).

Depth here is the ``z`` coordinate in ``C`` (Drake's ``depth_image_32f``), not the range along
the ray.
"""

from __future__ import annotations

import math

import numpy as np

from dnnism_drake.errors import ConfigError


def intrinsics_from_fov(width: int, height: int, fov_y: float) -> tuple[float, float, float, float]:
    """Returns ``(fx, fy, cx, cy)`` of a camera with square pixels and a vertical FOV.

    Same numbers as Drake's ``CameraInfo(width, height, fov_y)``: ``fy = fx = height / (2
    tan(fov_y / 2))`` and the principal point at the image centre, ``cx = width / 2 - 0.5``,
    ``cy = height / 2 - 0.5`` (pixel-centre convention).

    Args:
        width, height: image size in pixels (> 0).
        fov_y: vertical field of view in radians, in (0, pi).
    """
    if width <= 0 or height <= 0:
        raise ConfigError(f"intrinsics_from_fov: width={width!r}, height={height!r} must be > 0")
    if not (0.0 < fov_y < math.pi):
        raise ConfigError(f"intrinsics_from_fov: fov_y={fov_y!r} rad must be in (0, pi)")
    f = 0.5 * height / math.tan(0.5 * fov_y)
    return f, f, 0.5 * width - 0.5, 0.5 * height - 0.5


def look_at_rotation(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Returns ``R_WC`` (3x3) of a camera at ``position`` whose optical axis points at ``target``.

    Columns are the camera axes in world: ``z_C`` = unit(target - position), ``x_C`` =
    unit(z_C x up) (image right), ``y_C`` = z_C x x_C (image down). ``up`` must not be parallel
    to the optical axis.
    """
    p = np.asarray(position, dtype=float).reshape(3)
    t = np.asarray(target, dtype=float).reshape(3)
    u = np.asarray(up, dtype=float).reshape(3)
    z = t - p
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise ConfigError(f"look_at_rotation: target={t.tolist()!r} coincides with position={p.tolist()!r}")
    z = z / nz
    x = np.cross(z, u)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ConfigError(f"look_at_rotation: up={u.tolist()!r} is parallel to the optical axis {z.tolist()!r}")
    x = x / nx
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def project_points(points_C, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Projects ``(N, 3)`` camera-frame points to ``(N, 2)`` pixel coordinates ``(u, v)``.

    Points with ``Z <= 0`` give NaN.
    """
    P = np.atleast_2d(np.asarray(points_C, dtype=float))
    Z = P[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(Z > 0, fx * P[:, 0] / Z + cx, np.nan)
        v = np.where(Z > 0, fy * P[:, 1] / Z + cy, np.nan)
    return np.column_stack([u, v])


def depth_to_points(depth, fx: float, fy: float, cx: float, cy: float, *, z_min: float = 0.0,
                    z_max: float = math.inf, organized: bool = False) -> np.ndarray:
    """Back-projects a depth image (metres) to points in the camera frame.

    Args:
        depth: ``(H, W)`` or ``(H, W, 1)`` array of depths ``z`` in metres. Invalid pixels are
            NaN, ``0`` or ``+inf`` (Drake's too-close / too-far values).
        fx, fy, cx, cy: pinhole intrinsics in pixels.
        z_min, z_max: valid depth interval (inclusive); values outside it are dropped.
        organized: if True, return ``(H*W, 3)`` in row-major pixel order with NaN rows for
            invalid pixels; otherwise only the valid points ``(N, 3)``, in the same order.

    Returns:
        Points ``p_C`` as float64.
    """
    z = np.asarray(depth, dtype=float)
    if z.ndim == 3 and z.shape[2] == 1:
        z = z[:, :, 0]
    if z.ndim != 2:
        raise ConfigError(f"depth_to_points: depth has shape {z.shape}; expected (H, W) or (H, W, 1)")
    h, w = z.shape
    u = np.arange(w, dtype=float)[None, :]
    v = np.arange(h, dtype=float)[:, None]
    valid = np.isfinite(z) & (z > 0.0) & (z >= z_min) & (z <= z_max)
    with np.errstate(invalid="ignore"):  # 0 * inf on invalid pixels; they are dropped below
        X = (u - cx) * z / fx
        Y = (v - cy) * z / fy
    P = np.stack([X, Y, z], axis=-1).reshape(-1, 3)
    if organized:
        P = P.copy()
        P[~valid.reshape(-1)] = np.nan
        return P
    return P[valid.reshape(-1)]


def transform_points(X_AB, points_B) -> np.ndarray:
    """Returns ``p_A = R_AB p_B + p_AB`` for ``(N, 3)`` points; ``X_AB`` is a 4x4 matrix."""
    T = np.asarray(X_AB, dtype=float)
    if T.shape != (4, 4):
        raise ConfigError(f"transform_points: X_AB has shape {T.shape}; expected (4, 4)")
    P = np.asarray(points_B, dtype=float).reshape(-1, 3)
    return P @ T[:3, :3].T + T[:3, 3]


def depth_to_uint16_mm(depth, *, z_min: float = 0.0, z_max: float = math.inf) -> np.ndarray:
    """Encodes depth (metres) as uint16 millimetres; 0 marks invalid/out-of-range pixels.

    The ROS/OpenNI ``16UC1`` convention (Kinect drivers). The largest representable depth is
    65.535 m; values are rounded to the nearest millimetre.
    """
    z = np.asarray(depth, dtype=float)
    if z.ndim == 3 and z.shape[2] == 1:
        z = z[:, :, 0]
    valid = np.isfinite(z) & (z > 0.0) & (z >= z_min) & (z <= z_max)
    mm = np.zeros(z.shape, dtype=np.uint16)
    mm[valid] = np.clip(np.rint(z[valid] * 1000.0), 1, 65535).astype(np.uint16)
    return mm


def colorize_depth(depth, *, z_min: float, z_max: float, cmap: str = "viridis") -> np.ndarray:
    """Maps depth (metres) to an ``(H, W, 3)`` uint8 RGB image; invalid pixels are black.

    Near = dark end of ``cmap``, far = bright end; linear in ``[z_min, z_max]``.
    """
    from matplotlib import colormaps

    z = np.asarray(depth, dtype=float)
    if z.ndim == 3 and z.shape[2] == 1:
        z = z[:, :, 0]
    valid = np.isfinite(z) & (z > 0.0) & (z >= z_min) & (z <= z_max)
    s = np.zeros(z.shape)
    s[valid] = (z[valid] - z_min) / max(z_max - z_min, 1e-12)
    rgb = (colormaps[cmap](s)[:, :, :3] * 255.0 + 0.5).astype(np.uint8)
    rgb[~valid] = 0
    return rgb


def colorize_labels(labels, *, background=(32766, 32765, 32764, 32767)) -> np.ndarray:
    """Maps an integer label image to ``(H, W, 3)`` uint8 RGB; each label gets a fixed colour.

    Drake's reserved labels (``RenderLabel`` empty/do-not-render/don't-care/unspecified =
    32766/32765/32764/32767) are black. The colour of label ``k`` depends only on ``k`` (a
    golden-ratio hue walk), so images of the same scene are comparable.
    """
    import colorsys

    L = np.asarray(labels)
    if L.ndim == 3 and L.shape[2] == 1:
        L = L[:, :, 0]
    out = np.zeros(L.shape + (3,), dtype=np.uint8)
    for k in np.unique(L):
        if int(k) in background:
            continue
        hue = (0.61803398875 * int(k)) % 1.0
        r, g, b = colorsys.hsv_to_rgb(hue, 0.75, 0.95)
        out[L == k] = (int(255 * r), int(255 * g), int(255 * b))
    return out
