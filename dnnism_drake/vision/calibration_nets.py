"""Run-time forward passes of the tier-T2 calibration CNNs of Ch. 10 (§10.2; spec-ch10 §2.2, §2.3, §5.4).

Pure numpy (+ cv2 for resizing); never imports torch or pydrake. The weights are trained offline by
:mod:`dnnism_drake.vision.calibration_training` (torch CPU, the ``rl`` extra) and stored in ``.npz``
files; this module only evaluates them.

* :class:`YoloDetectorNet`, :class:`CnnRobotDetector`: the YOLOv3 role of §10.2.1 (Fig. 10.1, the
  box of (10.5)) as a **YOLO-style single-class CNN** (spec §5.4, tier T2): a stack of 3x3 convs
  (LeakyReLU 0.1, as YOLOv3) down to a ``gh x gw`` grid, and a 1x1 head of 5 channels per cell
  ``(t_o, t_x, t_y, t_w, t_h)``. Decoding (:func:`decode_yolo`), with the input ``W x H`` and the
  cell size ``c_w = W / gw``, ``c_h = H / gh``::

      objectness  s    = σ(t_o)                               (one class: "robot")
      centre      c_x  = (j + σ(t_x)) c_w,   c_y = (i + σ(t_y)) c_h
      size        w    = σ(t_w) W,           h   = σ(t_h) H    (image-relative, no anchor)

  in continuous pixel coordinates (the image spans ``[0, W] x [0, H]``; pixel ``u`` covers
  ``[u, u+1)``). The box is the one of the cell ``(i, j)`` of maximal ``s`` (there is one robot,
  so no NMS); ``s < score_threshold`` means "no robot" (the negatives of §10.2.1). The sigmoid
  sizes replace YOLOv3's ``exp`` of a log-ratio to an anchor: one object class of one size range
  needs no anchor, and a bounded output cannot overflow [NOT IN DISS.; YOLOv3 [148] uses 9 anchors].
  Inclusive pixel boxes ``(u_min, v_min, u_max, v_max)`` map to the continuous extent
  ``[u_min, u_max + 1) x [v_min, v_max + 1)`` (:func:`box_to_continuous`, :func:`continuous_to_box`).
* :class:`CdaNet`, :class:`CdaEncoder`: the convolutional denoising autoencoder of Fig. 10.3
  (§10.2.2, spec §2.2.2) at reduced width (spec §5.4): encoder ``3 x n_h x n_h`` -> conv k4 s2 p1
  (16) -> (32) -> (32) -> (64) channels (LeakyReLU) -> ``8 x 8 x 64`` -> flatten -> dense -> ``z ∈
  R^L`` (linear); decoder = the mirror (dense -> LeakyReLU -> ``64 x 8 x 8`` -> transposed convs k4
  s2 p1 -> sigmoid ``3 x n_h x n_h``). ``n_h = 128``, ``L = 128`` (§10.2.2); the Fig. 10.3 widths
  128-256-256-512 (about 16 M parameters) are too big to commit (spec §5.4: a deviation of size,
  not of method). :class:`CdaEncoder` implements :class:`~dnnism_drake.vision.calibration_math.Encoder`
  for the latent lookup (10.6).

Tensor layout: NCHW float32, weights in torch layout (``Conv2d.weight`` ``(O, C, kh, kw)``,
``ConvTranspose2d.weight`` ``(C_in, C_out, kh, kw)``, ``Linear.weight`` ``(out, in)``); the flatten
order is torch's ``(C, H, W)``. Pixel input is ``rgb / 255`` (no mean subtraction).

``.npz`` layout (:func:`save_net` / :func:`load_net`), no pickle:

* ``kind``: 0-d string, ``"yolo_detector"`` or ``"cda"``;
* ``arch``: 0-d string, the JSON of the architecture dict (:func:`detector_arch` / :func:`cda_arch`);
* ``metadata``: 0-d string, JSON (seed, command, training config, metrics, ...);
* every other key: a weight array named as in the torch ``state_dict`` (``convs.0.weight``, ...),
  stored as float32 (or float16 when asked, to stay <= 5 MB) and evaluated in float32.
"""

import json
import math
from pathlib import Path
from typing import Optional

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from dnnism_drake.errors import ConfigError

__all__ = [
    "DEFAULT_DETECTOR", "DEFAULT_CDA",
    "conv2d", "conv_transpose2d", "leaky_relu", "sigmoid", "linear",
    "detector_arch", "cda_arch", "detector_param_shapes", "cda_param_shapes", "random_weights",
    "box_to_continuous", "continuous_to_box", "decode_yolo",
    "YoloDetectorNet", "CnnRobotDetector", "CdaNet", "CdaEncoder",
    "save_net", "load_net", "load_detector", "load_cda",
]

_DATA = Path(__file__).resolve().parent / "data"
#: The committed T2 detector (produced by a training run; see its ``metadata``).
DEFAULT_DETECTOR = _DATA / "calibration_detector.npz"
#: The committed T2 CDA (encoder, and the decoder when it fits in 5 MB).
DEFAULT_CDA = _DATA / "calibration_cda.npz"

KINDS = ("yolo_detector", "cda")
_RESERVED = ("kind", "arch", "metadata")


# =============================================================================== layers
def conv2d(x, weight, bias=None, stride: int = 1, padding: int = 0) -> np.ndarray:
    """2-D cross-correlation, torch ``Conv2d`` semantics (zero padding, no dilation, no groups).

    ``x`` ``(N, C, H, W)``, ``weight`` ``(O, C, kh, kw)``, ``bias`` ``(O,)``; returns
    ``(N, O, H', W')`` with ``H' = (H + 2p - kh) // s + 1``. im2col by
    ``sliding_window_view`` and one ``tensordot`` (a BLAS GEMM); no Python loop over pixels.
    """
    x = np.asarray(x)
    w = np.asarray(weight)
    if x.ndim != 4 or w.ndim != 4 or x.shape[1] != w.shape[1]:
        raise ConfigError(f"conv2d: x of shape {x.shape} and weight of shape {w.shape} must be (N, C, H, W) and "
                          "(O, C, kh, kw) with the same C")
    s, p = int(stride), int(padding)
    if s < 1 or p < 0:
        raise ConfigError(f"conv2d: stride={stride!r} must be >= 1 and padding={padding!r} >= 0")
    if p:
        x = np.pad(x, ((0, 0), (0, 0), (p, p), (p, p)))
    kh, kw = w.shape[2:]
    if x.shape[2] < kh or x.shape[3] < kw:
        raise ConfigError(f"conv2d: padded input {x.shape[2:]} smaller than the kernel {(kh, kw)}")
    cols = sliding_window_view(x, (kh, kw), axis=(2, 3))[:, :, ::s, ::s]  # (N, C, H', W', kh, kw)
    out = np.tensordot(cols, w, axes=([1, 4, 5], [1, 2, 3]))  # (N, H', W', O)
    if bias is not None:
        out += np.asarray(bias, dtype=out.dtype)
    return np.ascontiguousarray(out.transpose(0, 3, 1, 2))


def conv_transpose2d(x, weight, bias=None, stride: int = 1, padding: int = 0) -> np.ndarray:
    """Transposed convolution, torch ``ConvTranspose2d`` semantics (no output padding / dilation).

    ``weight`` ``(C_in, C_out, kh, kw)``; output ``H' = (H - 1) s - 2p + kh``. Computed as the
    adjoint: the input dilated by ``s`` (``s - 1`` zeros between pixels), zero-padded by
    ``k - 1 - p`` and correlated (:func:`conv2d`) with the flipped, in/out-swapped kernel.
    """
    x = np.asarray(x)
    w = np.asarray(weight)
    if x.ndim != 4 or w.ndim != 4 or x.shape[1] != w.shape[0]:
        raise ConfigError(f"conv_transpose2d: x of shape {x.shape} and weight of shape {w.shape} must be "
                          "(N, C_in, H, W) and (C_in, C_out, kh, kw)")
    s, p = int(stride), int(padding)
    kh, kw = w.shape[2:]
    if s < 1 or not (0 <= p <= min(kh, kw) - 1):
        raise ConfigError(f"conv_transpose2d: stride={stride!r} must be >= 1 and padding={padding!r} in "
                          f"[0, {min(kh, kw) - 1}]")
    n, c, h, wd = x.shape
    d = np.zeros((n, c, (h - 1) * s + 1, (wd - 1) * s + 1), dtype=x.dtype)
    d[:, :, ::s, ::s] = x
    d = np.pad(d, ((0, 0), (0, 0), (kh - 1 - p, kh - 1 - p), (kw - 1 - p, kw - 1 - p)))
    w_eq = np.ascontiguousarray(w[:, :, ::-1, ::-1].transpose(1, 0, 2, 3))
    return conv2d(d, w_eq, bias, stride=1, padding=0)


def leaky_relu(x, slope: float = 0.1) -> np.ndarray:
    """``max(x, slope x)`` (``0 <= slope < 1``; YOLOv3's slope is 0.1)."""
    return np.where(x >= 0, x, x * np.asarray(slope, dtype=np.asarray(x).dtype))


def sigmoid(x) -> np.ndarray:
    """The logistic function, overflow-safe (``exp`` of ``-|x|`` only)."""
    x = np.asarray(x)
    e = np.exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + e), e / (1.0 + e)).astype(x.dtype, copy=False)


def linear(x, weight, bias=None) -> np.ndarray:
    """torch ``Linear``: ``x W^T + b`` with ``weight`` ``(out, in)``."""
    out = np.asarray(x) @ np.asarray(weight).T
    return out + bias if bias is not None else out


# =============================================================================== architectures
def _int(where, name, v, lo):
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
        raise ConfigError(f"{where}.{name}={v!r} must be an integer >= {lo}")
    return int(v)


def _int_list(where, name, v, lo):
    if not isinstance(v, (list, tuple)) or len(v) == 0:
        raise ConfigError(f"{where}.{name}={v!r} must be a non-empty list of integers >= {lo}")
    return [_int(where, f"{name}[{k}]", e, lo) for k, e in enumerate(v)]


def _slope(where, v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        f = float("nan")
    if not (0.0 <= f < 1.0):
        raise ConfigError(f"{where}.leaky_slope={v!r} must be a number in [0, 1)")
    return f


def detector_arch(input_width: int = 160, input_height: int = 120, channels=(16, 32, 64, 64, 128, 128),
                  strides=(2, 2, 2, 2, 2, 1), leaky_slope: float = 0.1) -> dict:
    """The validated architecture dict of :class:`YoloDetectorNet` (JSON-serialisable).

    Conv ``k`` is 3x3, padding 1, stride ``strides[k]``, ``channels[k]`` outputs, LeakyReLU; then
    the 1x1 head of 5 channels. Defaults: 160x120 input (spec §5.4), five stride-2 convs to a
    ``5 x 4`` grid (cells of 32 x 30 px) and a stride-1 conv that widens the receptive field to
    127 px (the whole robot for the cell that owns its centre); 282 k parameters.
    """
    w = "detector_arch"
    arch = dict(input_width=_int(w, "input_width", input_width, 8),
                input_height=_int(w, "input_height", input_height, 8),
                channels=_int_list(w, "channels", list(channels), 1),
                strides=_int_list(w, "strides", list(strides), 1),
                leaky_slope=_slope(w, leaky_slope), kernel=3, head="sigmoid_relative")
    if len(arch["channels"]) != len(arch["strides"]):
        raise ConfigError(f"{w}: channels={arch['channels']!r} and strides={arch['strides']!r} must have the same "
                          "length (one entry per conv)")
    return arch


def _detector_grid(arch) -> tuple[int, int]:
    h, w = arch["input_height"], arch["input_width"]
    for s in arch["strides"]:
        h, w = (h - 1) // s + 1, (w - 1) // s + 1  # 3x3, padding 1
    return h, w


def detector_param_shapes(arch: dict) -> dict:
    """``{state_dict key: shape}`` of a detector architecture."""
    shapes, c = {}, 3
    for k, o in enumerate(arch["channels"]):
        shapes[f"convs.{k}.weight"] = (o, c, 3, 3)
        shapes[f"convs.{k}.bias"] = (o,)
        c = o
    shapes["head.weight"] = (5, c, 1, 1)
    shapes["head.bias"] = (5,)
    return shapes


def cda_arch(crop_size: int = 128, channels=(16, 32, 32, 64), latent_dim: int = 128,
             leaky_slope: float = 0.1) -> dict:
    """The validated architecture dict of :class:`CdaNet` (Fig. 10.3 topology, reduced width).

    ``len(channels)`` convs k4 s2 p1, so ``crop_size`` must be divisible by ``2**len(channels)``;
    the bottleneck is ``channels[-1] x (crop_size / 2**n)^2`` -> dense -> ``latent_dim``.
    """
    w = "cda_arch"
    arch = dict(crop_size=_int(w, "crop_size", crop_size, 2), channels=_int_list(w, "channels", list(channels), 1),
                latent_dim=_int(w, "latent_dim", latent_dim, 1), leaky_slope=_slope(w, leaky_slope),
                kernel=4, stride=2, padding=1)
    n = len(arch["channels"])
    if arch["crop_size"] % (2 ** n):
        raise ConfigError(f"{w}: crop_size={arch['crop_size']!r} must be divisible by 2**len(channels) = {2 ** n} "
                          f"(channels={arch['channels']!r}: {n} stride-2 convs)")
    return arch


def _cda_bottleneck(arch) -> tuple[int, int]:
    return arch["channels"][-1], arch["crop_size"] // (2 ** len(arch["channels"]))


def cda_param_shapes(arch: dict, decoder: bool = True) -> dict:
    """``{state_dict key: shape}`` of a CDA architecture (encoder, and decoder if asked)."""
    shapes, c = {}, 3
    for k, o in enumerate(arch["channels"]):
        shapes[f"enc_convs.{k}.weight"] = (o, c, 4, 4)
        shapes[f"enc_convs.{k}.bias"] = (o,)
        c = o
    cb, sb = _cda_bottleneck(arch)
    flat, L = cb * sb * sb, arch["latent_dim"]
    shapes["enc_fc.weight"] = (L, flat)
    shapes["enc_fc.bias"] = (L,)
    if decoder:
        shapes["dec_fc.weight"] = (flat, L)
        shapes["dec_fc.bias"] = (flat,)
        chans = list(arch["channels"][::-1]) + [3]  # 64 -> 32 -> 32 -> 16 -> 3
        for k in range(len(arch["channels"])):
            shapes[f"dec_convs.{k}.weight"] = (chans[k], chans[k + 1], 4, 4)
            shapes[f"dec_convs.{k}.bias"] = (chans[k + 1],)
    return shapes


def random_weights(shapes: dict, seed: int = 0) -> dict:
    """Uniform ``±1/sqrt(fan_in)`` weights (torch's default bound) for tests and examples."""
    rng = np.random.default_rng(seed)
    out = {}
    for key, shp in shapes.items():
        fan_in = int(np.prod(shp[1:])) if len(shp) > 1 else int(shp[0])
        if ".weight" in key and key.startswith("dec_convs"):
            fan_in = int(shp[1] * shp[2] * shp[3])
        out[key] = rng.uniform(-1, 1, shp).astype(np.float32) / np.float32(math.sqrt(max(fan_in, 1)))
    return out


def _check_weights(where: str, weights: dict, shapes: dict, *, optional_prefix: Optional[str] = None) -> dict:
    out = {}
    for key, shp in shapes.items():
        if key not in weights:
            if optional_prefix is not None and key.startswith(optional_prefix):
                continue
            raise ConfigError(f"{where}: missing weight {key!r} (expected shape {shp})")
        a = np.asarray(weights[key])
        if a.shape != tuple(shp):
            raise ConfigError(f"{where}: weight {key!r} has shape {a.shape}; expected {tuple(shp)}")
        if not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}: weight {key!r} has non-finite entries")
        out[key] = np.ascontiguousarray(a, dtype=np.float32)
    extra = sorted(set(weights) - set(shapes))
    if extra:
        raise ConfigError(f"{where}: unknown weights {extra!r}; allowed: {sorted(shapes)!r}")
    return out


# =============================================================================== boxes
def box_to_continuous(box) -> np.ndarray:
    """Inclusive pixel box ``(u_min, v_min, u_max, v_max)`` -> continuous ``(x0, y0, x1, y1)`` =
    ``(u_min, v_min, u_max + 1, v_max + 1)``."""
    b = np.asarray(box, dtype=float)
    return b + np.array([0.0, 0.0, 1.0, 1.0])


def continuous_to_box(x0, y0, x1, y1, width: int, height: int) -> tuple[int, int, int, int]:
    """Continuous extent -> inclusive pixel box (rounded to the nearest pixel edge, clipped to the
    ``width x height`` image, at least one pixel): the inverse of :func:`box_to_continuous`."""
    u0 = int(np.clip(round(x0), 0, width - 1))
    v0 = int(np.clip(round(y0), 0, height - 1))
    u1 = int(np.clip(round(x1) - 1, u0, width - 1))
    v1 = int(np.clip(round(y1) - 1, v0, height - 1))
    return u0, v0, u1, v1


def decode_yolo(raw, input_width: int, input_height: int) -> tuple[np.ndarray, np.ndarray]:
    """Decodes head outputs ``raw`` ``(N, 5, gh, gw)`` (logits) at the cell of maximal objectness.

    Returns ``(boxes, scores)``: ``(N, 4)`` continuous ``(x0, y0, x1, y1)`` in input pixels
    (module docstring equations) and ``(N,)`` objectness ``σ(t_o)`` of that cell. Ties go to the
    first cell in row-major order.
    """
    r = np.asarray(raw, dtype=np.float64)
    if r.ndim != 4 or r.shape[1] != 5:
        raise ConfigError(f"decode_yolo: raw has shape {r.shape}; expected (N, 5, gh, gw)")
    n, _, gh, gw = r.shape
    flat = r[:, 0].reshape(n, -1)
    idx = np.argmax(flat, axis=1)
    i, j = np.divmod(idx, gw)
    t = r[np.arange(n), :, i, j]  # (N, 5)
    sg = sigmoid(t)
    cw, ch = input_width / gw, input_height / gh
    cx = (j + sg[:, 1]) * cw
    cy = (i + sg[:, 2]) * ch
    w = sg[:, 3] * input_width
    h = sg[:, 4] * input_height
    boxes = np.column_stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h])
    return boxes, sg[:, 0]


def _to_nchw(images, where: str, size_hw=None) -> np.ndarray:
    X = np.asarray(images)
    if X.ndim == 3:
        X = X[None]
    if X.ndim != 4 or X.shape[-1] != 3:
        raise ConfigError(f"{where}: images have shape {np.asarray(images).shape}; expected (H, W, 3) or "
                          "(N, H, W, 3)")
    if size_hw is not None and tuple(X.shape[1:3]) != tuple(size_hw):
        raise ConfigError(f"{where}: images are {X.shape[1]}x{X.shape[2]} (H x W); the net expects "
                          f"{size_hw[0]}x{size_hw[1]}")
    if X.dtype == np.uint8:
        Xf = X.astype(np.float32) * np.float32(1.0 / 255.0)
    else:
        Xf = X.astype(np.float32)
    return np.ascontiguousarray(Xf.transpose(0, 3, 1, 2))


# =============================================================================== detector
class YoloDetectorNet:
    """The YOLO-style single-class detector (module docstring; spec §5.4 T2), numpy forward.

    Args:
        arch: :func:`detector_arch` dict (or its keyword overrides as a dict).
        weights: ``{state_dict key: array}`` (:func:`detector_param_shapes`).
        metadata: free JSON-able dict kept with the weights.
    """

    kind = "yolo_detector"

    def __init__(self, arch: dict, weights: dict, metadata: Optional[dict] = None):
        a = {k: v for k, v in dict(arch).items() if k not in ("kernel", "head")}
        self.arch = detector_arch(**a)
        self.weights = _check_weights("YoloDetectorNet", weights, detector_param_shapes(self.arch))
        self.metadata = dict(metadata or {})
        self.grid = _detector_grid(self.arch)

    @classmethod
    def random(cls, seed: int = 0, **arch) -> "YoloDetectorNet":
        a = detector_arch(**arch)
        return cls(a, random_weights(detector_param_shapes(a), seed))

    @classmethod
    def load(cls, path=DEFAULT_DETECTOR) -> "YoloDetectorNet":
        return load_detector(path)

    def save(self, path, *, dtype: str = "float32", **metadata) -> None:
        save_net(path, self.kind, self.arch, self.weights, {**self.metadata, **metadata}, dtype=dtype)

    @property
    def input_size(self) -> tuple[int, int]:
        """``(width, height)`` of the net input."""
        return self.arch["input_width"], self.arch["input_height"]

    @property
    def num_parameters(self) -> int:
        return int(sum(v.size for v in self.weights.values()))

    def raw(self, x) -> np.ndarray:
        """Head logits ``(N, 5, gh, gw)`` of ``x`` ``(N, 3, H, W)`` float32 in [0, 1]."""
        x = np.asarray(x, dtype=np.float32)
        slope = self.arch["leaky_slope"]
        for k, s in enumerate(self.arch["strides"]):
            x = leaky_relu(conv2d(x, self.weights[f"convs.{k}.weight"], self.weights[f"convs.{k}.bias"], s, 1),
                           slope)
        return conv2d(x, self.weights["head.weight"], self.weights["head.bias"], 1, 0)

    def predict(self, images) -> tuple[np.ndarray, np.ndarray]:
        """``(boxes, scores)`` of :func:`decode_yolo` for ``(N, H, W, 3)`` (or one ``(H, W, 3)``)
        images already at the input size (uint8, or float in [0, 1])."""
        W, H = self.input_size
        x = _to_nchw(images, "YoloDetectorNet.predict", (H, W))
        return decode_yolo(self.raw(x), W, H)


def _load_detector_net(weights_or_path) -> YoloDetectorNet:
    if isinstance(weights_or_path, YoloDetectorNet):
        return weights_or_path
    return load_detector(weights_or_path)


class CnnRobotDetector:
    """Tier-T2 :class:`~dnnism_drake.vision.calibration_data.RobotDetector` (spec §5.3 item 16, §5.4).

    ``detect(rgb)`` resizes the image to the net input (cv2 ``INTER_AREA``; ``INTER_LINEAR`` when
    enlarging), runs :class:`YoloDetectorNet`, scales the continuous box by ``(W_img / W_net,
    H_img / H_net)`` and returns the inclusive pixel box of the full image (clipped) with the
    objectness as score, or None when the objectness is below ``score_threshold`` (no robot). The
    label and depth images are ignored (the CNN sees RGB only, §10.2.1).

    Example: a 160x120 net box ``(10, 20, 49, 79)`` (continuous ``[10, 50) x [20, 80)``) on a
    640x480 frame is ``[40, 200) x [80, 320)``, i.e. ``(40, 80, 199, 319)``.

    Args:
        weights_or_path: a :class:`YoloDetectorNet` or an ``.npz`` path (default
            :data:`DEFAULT_DETECTOR`).
        score_threshold: minimal objectness of a detection [NOT GIVEN; 0.5 = the BCE decision
            boundary].
    """

    def __init__(self, weights_or_path=DEFAULT_DETECTOR, *, score_threshold: float = 0.5):
        self.net = _load_detector_net(weights_or_path)
        try:
            thr = float(score_threshold)
        except (TypeError, ValueError):
            thr = float("nan")
        if not (0.0 <= thr <= 1.0):
            raise ConfigError(f"CnnRobotDetector: score_threshold={score_threshold!r} must be in [0, 1]")
        self.score_threshold = thr

    def _resize(self, rgb):
        import cv2

        img = np.asarray(rgb)
        if img.ndim != 3 or img.shape[2] < 3:
            raise ConfigError(f"CnnRobotDetector: rgb has shape {img.shape}; expected (H, W, 3) (or RGBA)")
        img = img[:, :, :3]
        W, H = self.net.input_size
        if img.shape[:2] == (H, W):
            return img
        shrink = img.shape[1] >= W and img.shape[0] >= H
        interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        return cv2.resize(np.ascontiguousarray(img), (W, H), interpolation=interp)

    def _to_full(self, box, score, width, height):
        if score < self.score_threshold:
            return None
        W, H = self.net.input_size
        sx, sy = width / W, height / H
        u0, v0, u1, v1 = continuous_to_box(box[0] * sx, box[1] * sy, box[2] * sx, box[3] * sy, width, height)
        return u0, v0, u1, v1, float(score)

    def detect(self, rgb, label=None, depth=None) -> Optional[tuple[int, int, int, int, float]]:
        """``(u_min, v_min, u_max, v_max, score)`` in the input image's pixels, or None."""
        h, w = np.asarray(rgb).shape[:2]
        boxes, scores = self.net.predict(self._resize(rgb)[None])
        return self._to_full(boxes[0], scores[0], w, h)

    def detect_batch(self, rgbs) -> list:
        """:meth:`detect` of a sequence of same-size images in one forward pass."""
        imgs = list(rgbs)
        if not imgs:
            return []
        h, w = np.asarray(imgs[0]).shape[:2]
        if any(np.asarray(im).shape[:2] != (h, w) for im in imgs):
            raise ConfigError("CnnRobotDetector.detect_batch: all images must have the same size")
        boxes, scores = self.net.predict(np.stack([self._resize(im) for im in imgs]))
        return [self._to_full(b, s, w, h) for b, s in zip(boxes, scores)]


# =============================================================================== CDA
class CdaNet:
    """The convolutional denoising autoencoder of Fig. 10.3 (reduced width), numpy forward.

    Args:
        arch: :func:`cda_arch` dict.
        weights: ``{state_dict key: array}`` (:func:`cda_param_shapes`); the decoder keys
            (``dec_*``) are optional (encoder-only files).
        metadata: free JSON-able dict.
    """

    kind = "cda"

    def __init__(self, arch: dict, weights: dict, metadata: Optional[dict] = None):
        a = {k: v for k, v in dict(arch).items() if k not in ("kernel", "stride", "padding")}
        self.arch = cda_arch(**a)
        self.weights = _check_weights("CdaNet", weights, cda_param_shapes(self.arch, decoder=True),
                                      optional_prefix="dec_")
        dec = [k for k in cda_param_shapes(self.arch) if k.startswith("dec_")]
        present = [k for k in dec if k in self.weights]
        if present and len(present) != len(dec):
            missing = sorted(set(dec) - set(present))
            raise ConfigError(f"CdaNet: partial decoder, missing weights {missing!r}")
        self.has_decoder = bool(present)
        self.metadata = dict(metadata or {})

    @classmethod
    def random(cls, seed: int = 0, decoder: bool = True, **arch) -> "CdaNet":
        a = cda_arch(**arch)
        return cls(a, random_weights(cda_param_shapes(a, decoder), seed))

    @classmethod
    def load(cls, path=DEFAULT_CDA) -> "CdaNet":
        return load_cda(path)

    def save(self, path, *, dtype: str = "float32", include_decoder: bool = True, **metadata) -> None:
        w = self.weights if include_decoder else {k: v for k, v in self.weights.items() if not k.startswith("dec_")}
        save_net(path, self.kind, self.arch, w, {**self.metadata, **metadata}, dtype=dtype)

    @property
    def latent_dim(self) -> int:
        return self.arch["latent_dim"]

    @property
    def crop_size(self) -> int:
        return self.arch["crop_size"]

    @property
    def num_parameters(self) -> int:
        return int(sum(v.size for v in self.weights.values()))

    def encode_nchw(self, x) -> np.ndarray:
        """``(N, L)`` latents of ``x`` ``(N, 3, n_h, n_h)`` float32 in [0, 1]."""
        x = np.asarray(x, dtype=np.float32)
        slope = self.arch["leaky_slope"]
        for k in range(len(self.arch["channels"])):
            x = leaky_relu(conv2d(x, self.weights[f"enc_convs.{k}.weight"], self.weights[f"enc_convs.{k}.bias"],
                                  2, 1), slope)
        return linear(x.reshape(x.shape[0], -1), self.weights["enc_fc.weight"], self.weights["enc_fc.bias"])

    def decode_nchw(self, z) -> np.ndarray:
        """``(N, 3, n_h, n_h)`` reconstruction in [0, 1] of latents ``(N, L)`` (needs the decoder)."""
        if not self.has_decoder:
            raise ConfigError("CdaNet.decode: this file holds the encoder only (no dec_* weights)")
        z = np.asarray(z, dtype=np.float32).reshape(-1, self.latent_dim)
        slope = self.arch["leaky_slope"]
        cb, sb = _cda_bottleneck(self.arch)
        h = leaky_relu(linear(z, self.weights["dec_fc.weight"], self.weights["dec_fc.bias"]), slope)
        h = h.reshape(-1, cb, sb, sb)
        n = len(self.arch["channels"])
        for k in range(n):
            h = conv_transpose2d(h, self.weights[f"dec_convs.{k}.weight"], self.weights[f"dec_convs.{k}.bias"], 2, 1)
            h = leaky_relu(h, slope) if k < n - 1 else sigmoid(h)
        return h

    def images_to_nchw(self, images) -> np.ndarray:
        s = self.crop_size
        return _to_nchw(images, "CdaNet", (s, s))

    def reconstruct(self, images) -> np.ndarray:
        """Denoised ``(N, n_h, n_h, 3)`` float images in [0, 1] (encoder then decoder)."""
        return self.decode_nchw(self.encode_nchw(self.images_to_nchw(images))).transpose(0, 2, 3, 1)


class CdaEncoder:
    """The CDA encoder as the :class:`~dnnism_drake.vision.calibration_math.Encoder` of (10.6).

    The weights are pretrained (:mod:`~dnnism_drake.vision.calibration_training`), so
    :meth:`fit` only checks the crop shape of the images it is given and returns self.

    Args:
        weights_or_path: a :class:`CdaNet` or an ``.npz`` path (default :data:`DEFAULT_CDA`).
    """

    def __init__(self, weights_or_path=DEFAULT_CDA):
        self.net = weights_or_path if isinstance(weights_or_path, CdaNet) else load_cda(weights_or_path)
        self.latent_dim = self.net.latent_dim

    @property
    def crop_size(self) -> int:
        return self.net.crop_size

    def fit(self, images) -> "CdaEncoder":
        X = np.asarray(images)
        s = self.crop_size
        if X.ndim != 4 or X.shape[1:] != (s, s, 3):
            raise ConfigError(f"CdaEncoder.fit: images have shape {X.shape}; expected (N, {s}, {s}, 3) (the CDA's "
                              "crop size; the weights are pretrained, fit only checks)")
        return self

    def encode(self, image) -> np.ndarray:
        """``z`` ``(latent_dim,)`` of one ``(n_h, n_h, 3)`` crop (uint8, or float in [0, 1])."""
        img = np.asarray(image)
        if img.ndim != 3:
            raise ConfigError(f"CdaEncoder.encode: image has shape {img.shape}; expected ({self.crop_size}, "
                              f"{self.crop_size}, 3)")
        return self.encode_batch(img[None])[0]

    def encode_batch(self, images) -> np.ndarray:
        """``(N, latent_dim)`` latents of ``(N, n_h, n_h, 3)`` crops (float64, like PcaEncoder)."""
        return self.net.encode_nchw(self.net.images_to_nchw(images)).astype(np.float64)

    def decode(self, z) -> np.ndarray:
        """The decoder's ``(n_h, n_h, 3)`` (or ``(N, ...)``) image in [0, 1] for latent(s) ``z``."""
        z = np.asarray(z)
        out = self.net.decode_nchw(z.reshape(-1, self.latent_dim)).transpose(0, 2, 3, 1)
        return out[0] if z.ndim == 1 else out


# =============================================================================== npz IO
def save_net(path, kind: str, arch: dict, weights: dict, metadata: Optional[dict] = None, *,
             dtype: str = "float32") -> None:
    """Writes a net ``.npz`` (module docstring layout). ``dtype``: "float32" or "float16"."""
    if kind not in KINDS:
        raise ConfigError(f"save_net: kind={kind!r} must be one of {KINDS}")
    if dtype not in ("float32", "float16"):
        raise ConfigError(f"save_net: dtype={dtype!r} must be 'float32' or 'float16'")
    arrays = {}
    for key, v in weights.items():
        if key in _RESERVED:
            raise ConfigError(f"save_net: weight key {key!r} clashes with a reserved key {_RESERVED}")
        arrays[key] = np.asarray(v, dtype=dtype)
    try:
        meta = json.dumps(metadata or {}, sort_keys=True, default=str)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"save_net: metadata is not JSON-serialisable ({e})") from None
    arrays.update(kind=np.array(kind), arch=np.array(json.dumps(arch, sort_keys=True)), metadata=np.array(meta))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def load_net(path, kind: Optional[str] = None) -> tuple[str, dict, dict, dict]:
    """Reads a net ``.npz`` without pickle; returns ``(kind, arch, weights, metadata)``.

    Raises:
        ConfigError naming the file and the key: unreadable file, missing/invalid ``kind``,
        ``arch`` or ``metadata``, a kind other than the one asked, a non-float weight.
    """
    where = f"load_net({str(path)!r})"
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise ConfigError(f"{where}: cannot read the file as .npz ({e})") from None
    try:
        with data:
            files = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError) as e:
        raise ConfigError(f"{where}: corrupt .npz ({e})") from None
    for key in _RESERVED:
        if key not in files:
            raise ConfigError(f"{where}: missing key {key!r} (a net file holds 'kind', 'arch', 'metadata' and the "
                              "weights)")
        if files[key].ndim != 0 or files[key].dtype.kind not in "US":
            raise ConfigError(f"{where}: key {key!r} must be a 0-d string")
    k = str(files["kind"])
    if k not in KINDS or (kind is not None and k != kind):
        raise ConfigError(f"{where}: kind={k!r}; expected {kind if kind is not None else KINDS!r}")
    try:
        arch = json.loads(str(files["arch"]))
        meta = json.loads(str(files["metadata"]))
    except ValueError as e:
        raise ConfigError(f"{where}: 'arch' or 'metadata' is not valid JSON ({e})") from None
    if not isinstance(arch, dict):
        raise ConfigError(f"{where}: arch={arch!r} must be a JSON object")
    weights = {}
    for key, v in files.items():
        if key in _RESERVED:
            continue
        if v.dtype.kind != "f":
            raise ConfigError(f"{where}: weight {key!r} has dtype {v.dtype}; expected float32/float16")
        weights[key] = v.astype(np.float32)
    return k, arch, weights, meta


def _build(path, cls):
    _, arch, weights, meta = load_net(path, cls.kind)
    try:
        return cls(arch, weights, meta)
    except TypeError as e:  # unknown arch keys
        raise ConfigError(f"{cls.__name__}({str(path)!r}): bad arch {arch!r} ({e})") from None
    except ConfigError as e:
        raise ConfigError(f"{cls.__name__}({str(path)!r}): {e}") from None


def load_detector(path=DEFAULT_DETECTOR) -> YoloDetectorNet:
    """:class:`YoloDetectorNet` from an ``.npz`` (ConfigError naming the file and key)."""
    return _build(path, YoloDetectorNet)


def load_cda(path=DEFAULT_CDA) -> CdaNet:
    """:class:`CdaNet` from an ``.npz`` (ConfigError naming the file and key)."""
    return _build(path, CdaNet)
