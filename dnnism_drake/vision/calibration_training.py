"""Offline torch CPU training of the tier-T2 calibration CNNs of Ch. 10 (§10.2.1, §10.2.2; spec-ch10 §5.4).

Needs the ``rl`` extra (``torch==2.13.0`` CPU); the library never imports this module at run
time: the trained weights are exported to ``.npz`` (:func:`export_detector`, :func:`export_cda`)
and evaluated by the numpy forward passes of :mod:`dnnism_drake.vision.calibration_nets`, whose
docstring defines the architectures, the YOLO-style head and the file layout.

* :func:`train_detector`: the YOLO-style single-class detector (YOLOv3's role, §10.2.1). Loss
  (YOLO [148]-style, one class, one box per image)::

      L = (1/N) Σ_n [ Σ_cells BCE(t_o, 1[cell = c_n]) + λ_box 1[n positive] ||σ(t_xywh)_(c_n) − b*_n||² ]

  with ``c_n`` the cell holding the true box centre (the "responsible" cell), ``b*`` = (centre
  offsets in the cell, width / W, height / H) (the decoding of ``calibration_nets``); negative
  images (no robot, the 50 backgrounds of §10.2.1) have target 0 in every cell.
* :func:`train_cda`: the denoising autoencoder (§10.2.2): noisy robot-on-background crop ->
  robot-only crop, pixel MSE on the sigmoid output, Adam (spec §2.2.2 proposal).

Both split the data 70/30 (§10.2.1, §10.2.2), are deterministic for a seed (``torch.manual_seed``,
a numpy ``Generator`` for the split, shuffling and augmentation, ``num_threads`` torch threads)
and return the weights of the best epoch on the validation set (the detector: by IoU by default).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses
import json
import math
import time
from typing import Callable, Optional

import numpy as np

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.vision import calibration_nets as cn


def _torch():
    try:
        import torch
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ImportError("dnnism_drake.vision.calibration_training needs torch: install the 'rl' extra "
                          "(pip install -e '.[rl]', torch==2.13.0 CPU)") from e
    return torch


# =============================================================================== configs
def _check_int(where, name, v, lo):
    if not isinstance(v, int) or isinstance(v, bool) or v < lo:
        raise ConfigError(f"{where}.{name}={v!r} must be an integer >= {lo}")


def _check_common(where, c) -> None:
    for name, lo in (("epochs", 1), ("batch_size", 1), ("seed", 0), ("num_threads", 1)):
        _check_int(where, name, getattr(c, name), lo)
    check_positive(where, "learning_rate", c.learning_rate)
    check_positive(where, "weight_decay", c.weight_decay, allow_zero=True)
    if not (0.0 < float(c.validation_fraction) < 1.0):
        raise ConfigError(f"{where}.validation_fraction={c.validation_fraction!r} must be in (0, 1)")


@dataclasses.dataclass
class DetectorTrainingConfig:
    """Training of the YOLO-style robot detector (§10.2.1; spec §5.4 T2).

    Notes:
        The dissertation gives only the data (2400 synthetic 640x480 images, 50 backgrounds as
        negatives, 70/30 split) and the network family (YOLOv3); everything else is [NOT GIVEN].
    """

    epochs: int = 30
    """Passes over the training split [NOT GIVEN]; 30 is where the validation IoU of the default
    arch stops improving on the 2400-image set (re-measure with a new data set)."""
    batch_size: int = 32
    """Mini-batch size [NOT GIVEN]; 32 is a common Adam batch on CPU."""
    learning_rate: float = 1e-3
    """Adam step size [NOT GIVEN]; the Adam default."""
    weight_decay: float = 0.0
    """Adam L2 weight decay [NOT GIVEN]; 0 (the augmentation regularises)."""
    seed: int = 0
    """Seed of the initial weights (torch), the split, the shuffling and the augmentation (numpy)."""
    validation_fraction: float = 0.3
    """Share of the images held out (§10.2.1: 70 % train / 30 % validation), split separately
    among positives and negatives so that both appear in the validation set."""
    num_threads: int = 1
    """torch.set_num_threads during training (the machine has 2 shared cores); restored after."""
    lambda_box: float = 5.0
    """Weight of the box term of the loss [NOT GIVEN; YOLO's λ_coord = 5]."""
    augment_flip: bool = True
    """Random horizontal flip (p = 0.5) of the image and its box [NOT GIVEN; standard YOLO
    augmentation, valid here since a mirrored Panda silhouette is still a robot silhouette]."""
    brightness_jitter: float = 0.2
    """Half-width of a uniform brightness gain ``1 ± b`` per image [NOT GIVEN; the domain
    randomisation of §10.2.1 (three light types)]; 0 = off."""
    colour_jitter: float = 0.1
    """Half-width of a uniform per-channel gain ``1 ± c`` per image [NOT GIVEN]; 0 = off."""
    augment_zoom: float = 0.25
    """Random zoom about the image centre by ``s ∈ [1/(1+a), 1+a]`` with the box moved alike
    [NOT GIVEN; YOLO's scale jitter]. Without it the net memorised the 1715 training boxes
    (validation loss rising from epoch 12, IoU 0.78); 0 = off."""
    augment_shift: float = 0.15
    """Random translation up to this share of the image size, limited so that the box stays
    inside the image [NOT GIVEN; YOLO's translation jitter]; 0 = off."""
    select_by: str = "val_iou"
    """The epoch whose weights are kept: "val_iou" (the mean IoU on the validation positives, the
    figure the calibration needs: a box-height error is a depth error of (10.5)) or "val_loss"."""
    input_width: int = 256
    """Net input width (px) [NOT GIVEN; spec §5.4: 160x120 or 320x240; YOLOv3 uses 416]. The
    images passed to :func:`train_detector` must already have this size. 256x192 (grid 8x6):
    at 160x120 the robot is ~20x43 px and the box's height error (IoU 0.83 on E1) became a
    10-25 cm depth error of (10.5) through LT_z."""
    input_height: int = 192
    """Net input height (px)."""
    channels: list[int] = dataclasses.field(default_factory=lambda: [16, 32, 64, 64, 128, 128])
    """Output channels of the 3x3 convs [NOT GIVEN; spec §5.4: 50-300 k parameters]: 282 k."""
    strides: list[int] = dataclasses.field(default_factory=lambda: [2, 2, 2, 2, 2, 1])
    """Their strides: five stride-2 convs (grid 8x6 at 256x192) then one stride-1 conv."""
    leaky_slope: float = 0.1
    """LeakyReLU negative slope (YOLOv3's 0.1)."""

    def arch(self) -> dict:
        return cn.detector_arch(self.input_width, self.input_height, list(self.channels), list(self.strides),
                                self.leaky_slope)

    def validate(self) -> None:
        w = "DetectorTrainingConfig"
        _check_common(w, self)
        check_positive(w, "lambda_box", self.lambda_box)
        if not isinstance(self.augment_flip, bool):
            raise ConfigError(f"{w}.augment_flip={self.augment_flip!r} must be true or false")
        for name in ("brightness_jitter", "colour_jitter", "augment_zoom", "augment_shift"):
            v = getattr(self, name)
            if not (0.0 <= float(v) < 1.0):
                raise ConfigError(f"{w}.{name}={v!r} must be in [0, 1)")
        if self.select_by not in ("val_iou", "val_loss"):
            raise ConfigError(f"{w}.select_by={self.select_by!r} must be 'val_iou' or 'val_loss'")
        self.arch()


@dataclasses.dataclass
class CdaTrainingConfig:
    """Training of the convolutional denoising autoencoder (§10.2.2, Fig. 10.3; spec §2.2.2, §5.4).

    Notes:
        The dissertation gives the topology (Fig. 10.3), the data (1440 images, 144 orientation
        cells x 10, 70/30) and the denoising targets; kernels, activations, loss, optimiser and
        epochs are [NOT GIVEN] (spec §2.2.2 proposal: 4x4 stride-2 convs, LeakyReLU, sigmoid,
        pixel MSE, Adam).
    """

    epochs: int = 40
    """Passes over the training split [NOT GIVEN]."""
    batch_size: int = 32
    """Mini-batch size [NOT GIVEN]."""
    learning_rate: float = 1e-3
    """Adam step size [NOT GIVEN; the Adam default]."""
    weight_decay: float = 0.0
    """Adam L2 weight decay [NOT GIVEN]; 0."""
    seed: int = 0
    """Seed of the initial weights, the split, the shuffling and the augmentation."""
    validation_fraction: float = 0.3
    """Share held out (§10.2.2: 70/30)."""
    num_threads: int = 1
    """torch.set_num_threads during training; restored after."""
    augment_flip: bool = False
    """Random horizontal flip of input and target together [NOT GIVEN]. Off: a mirrored crop is
    not an image of the robot in any pose, and the latent lookup (10.6) is pose-sensitive."""
    crop_size: int = 128
    """n_h, the input side (§10.2.2: 128)."""
    channels: list[int] = dataclasses.field(default_factory=lambda: [16, 32, 32, 64])
    """Encoder conv widths (k4 s2 p1) [spec §5.4 reduction of Fig. 10.3's 128-256-256-512]."""
    latent_dim: int = 128
    """L, the latent size of (10.6) (§10.2.2: 128)."""
    leaky_slope: float = 0.1
    """LeakyReLU negative slope [NOT GIVEN]."""

    def arch(self) -> dict:
        return cn.cda_arch(self.crop_size, list(self.channels), self.latent_dim, self.leaky_slope)

    def validate(self) -> None:
        w = "CdaTrainingConfig"
        _check_common(w, self)
        if not isinstance(self.augment_flip, bool):
            raise ConfigError(f"{w}.augment_flip={self.augment_flip!r} must be true or false")
        self.arch()


# =============================================================================== torch modules
def build_torch_detector(arch: dict):
    """The torch twin of :class:`~dnnism_drake.vision.calibration_nets.YoloDetectorNet`
    (``state_dict`` keys = the npz weight keys). ``forward(x)`` returns the head logits."""
    torch = _torch()
    nn = torch.nn
    a = cn.detector_arch(**{k: v for k, v in arch.items() if k not in ("kernel", "head")})

    class TorchYoloDetector(nn.Module):
        def __init__(self):
            super().__init__()
            convs, c = [], 3
            for o, s in zip(a["channels"], a["strides"]):
                convs.append(nn.Conv2d(c, o, 3, stride=s, padding=1))
                c = o
            self.convs = nn.ModuleList(convs)
            self.head = nn.Conv2d(c, 5, 1)
            self.slope = a["leaky_slope"]

        def forward(self, x):
            for conv in self.convs:
                x = nn.functional.leaky_relu(conv(x), self.slope)
            return self.head(x)

    return TorchYoloDetector()


def build_torch_cda(arch: dict):
    """The torch twin of :class:`~dnnism_drake.vision.calibration_nets.CdaNet`: ``encode``,
    ``decode`` and ``forward = decode(encode(x))``."""
    torch = _torch()
    nn = torch.nn
    a = cn.cda_arch(**{k: v for k, v in arch.items() if k not in ("kernel", "stride", "padding")})
    cb, sb = a["channels"][-1], a["crop_size"] // (2 ** len(a["channels"]))

    class TorchCda(nn.Module):
        def __init__(self):
            super().__init__()
            convs, c = [], 3
            for o in a["channels"]:
                convs.append(nn.Conv2d(c, o, 4, stride=2, padding=1))
                c = o
            self.enc_convs = nn.ModuleList(convs)
            self.enc_fc = nn.Linear(cb * sb * sb, a["latent_dim"])
            self.dec_fc = nn.Linear(a["latent_dim"], cb * sb * sb)
            chans = list(a["channels"][::-1]) + [3]
            self.dec_convs = nn.ModuleList([nn.ConvTranspose2d(chans[k], chans[k + 1], 4, stride=2, padding=1)
                                            for k in range(len(a["channels"]))])
            self.slope = a["leaky_slope"]

        def encode(self, x):
            for conv in self.enc_convs:
                x = nn.functional.leaky_relu(conv(x), self.slope)
            return self.enc_fc(x.flatten(1))

        def decode(self, z):
            h = nn.functional.leaky_relu(self.dec_fc(z), self.slope).view(-1, cb, sb, sb)
            n = len(self.dec_convs)
            for k, conv in enumerate(self.dec_convs):
                h = conv(h)
                h = nn.functional.leaky_relu(h, self.slope) if k < n - 1 else torch.sigmoid(h)
            return h

        def forward(self, x):
            return self.decode(self.encode(x))

    return TorchCda()


def torch_weights(module) -> dict:
    """``{state_dict key: float32 numpy array}`` (the npz weights of calibration_nets)."""
    return {k: v.detach().cpu().numpy().astype(np.float32).copy() for k, v in module.state_dict().items()}


# =============================================================================== helpers
def _split(n_items_idx: np.ndarray, frac: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    idx = rng.permutation(n_items_idx)
    n_val = int(round(frac * idx.size))
    if idx.size >= 2:
        n_val = min(max(n_val, 1), idx.size - 1)
    else:
        n_val = 0
    return np.sort(idx[n_val:]), np.sort(idx[:n_val])


def _nchw(torch, images_uint8: np.ndarray):
    return torch.from_numpy(np.ascontiguousarray(images_uint8.transpose(0, 3, 1, 2), dtype=np.float32) / 255.0)


class _Threads:
    def __init__(self, torch, n):
        self.torch, self.n = torch, n

    def __enter__(self):
        self.old = self.torch.get_num_threads()
        self.torch.set_num_threads(self.n)

    def __exit__(self, *exc):
        self.torch.set_num_threads(self.old)


def detector_targets(boxes: np.ndarray, arch: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """YOLO targets of inclusive boxes ``(N, 4)`` (-1 rows = negatives) in input pixels.

    Returns ``(positive (N,) bool, cell_i (N,), cell_j (N,), target (N, 4))`` with ``target`` =
    ``(σ(t_x), σ(t_y), σ(t_w), σ(t_h))`` wanted at the responsible cell: centre offsets in the
    cell and size / image size (the decoding of :func:`calibration_nets.decode_yolo`).
    """
    W, H = arch["input_width"], arch["input_height"]
    gh, gw = cn._detector_grid(arch)
    B = np.asarray(boxes, dtype=float).reshape(-1, 4)
    pos = np.all(B >= 0, axis=1)
    x0, y0 = B[:, 0], B[:, 1]
    x1, y1 = B[:, 2] + 1.0, B[:, 3] + 1.0
    cx, cy = 0.5 * (x0 + x1) / (W / gw), 0.5 * (y0 + y1) / (H / gh)
    j = np.clip(np.floor(cx), 0, gw - 1).astype(np.int64)
    i = np.clip(np.floor(cy), 0, gh - 1).astype(np.int64)
    t = np.column_stack([np.clip(cx - j, 0.0, 1.0), np.clip(cy - i, 0.0, 1.0),
                         np.clip((x1 - x0) / W, 0.0, 1.0), np.clip((y1 - y0) / H, 0.0, 1.0)])
    t[~pos] = 0.0
    i[~pos] = 0
    j[~pos] = 0
    return pos, i, j, t


def _zoom_shift(imgs: np.ndarray, boxes: np.ndarray, zoom: float, shift: float, rng: np.random.Generator):
    """Per image: zoom by ``s`` about the centre and translate by ``t`` (``x' = s (x - c) + c + t``
    in continuous pixel coordinates), the box alike; ``t`` limited so the box stays inside the
    image; the uncovered border filled with the image's mean colour."""
    import cv2

    n, H, W = imgs.shape[:3]
    out = np.empty_like(imgs)
    boxes = boxes.copy()
    c = np.array([0.5 * W, 0.5 * H])
    for k in range(n):
        s = float(np.exp(rng.uniform(-1.0, 1.0) * math.log1p(zoom))) if zoom > 0 else 1.0
        t = rng.uniform(-1.0, 1.0, 2) * shift * np.array([W, H])
        pos = bool(np.all(boxes[k] >= 0))
        if pos:
            x0, y0, x1, y1 = cn.box_to_continuous(boxes[k])
            lo = s * (np.array([x0, y0]) - c) + c
            hi = s * (np.array([x1, y1]) - c) + c
            if np.any(hi - lo > [W, H]):         # the zoomed box would not fit: no zoom
                s = 1.0
                lo, hi = np.array([x0, y0], float), np.array([x1, y1], float)
            t = np.clip(t, -lo, np.array([W, H]) - hi)
            nb = cn.continuous_to_box(*(lo + t), *(hi + t), W, H)
            boxes[k] = nb
        M = np.array([[s, 0.0, (1 - s) * c[0] + t[0]], [0.0, s, (1 - s) * c[1] + t[1]]])
        fill = tuple(float(v) for v in imgs[k].reshape(-1, 3).mean(axis=0))
        out[k] = cv2.warpAffine(imgs[k], M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=fill)
    return out, boxes


def _augment_detector(imgs: np.ndarray, boxes: np.ndarray, c: DetectorTrainingConfig, rng: np.random.Generator):
    imgs = imgs.copy()
    boxes = boxes.copy()
    n, _, W = imgs.shape[:3]
    if c.augment_flip:
        flip = rng.random(n) < 0.5
        imgs[flip] = imgs[flip, :, ::-1]
        fb = flip & np.all(boxes >= 0, axis=1)
        u0 = boxes[fb, 0].copy()
        boxes[fb, 0] = W - 1 - boxes[fb, 2]
        boxes[fb, 2] = W - 1 - u0
    if c.augment_zoom > 0 or c.augment_shift > 0:
        imgs, boxes = _zoom_shift(imgs, boxes, c.augment_zoom, c.augment_shift, rng)
    if c.brightness_jitter > 0 or c.colour_jitter > 0:
        g = 1.0 + rng.uniform(-1, 1, (n, 1, 1, 1)) * c.brightness_jitter
        g = g * (1.0 + rng.uniform(-1, 1, (n, 1, 1, 3)) * c.colour_jitter)
        imgs = np.clip(imgs.astype(np.float32) * g.astype(np.float32), 0, 255).astype(np.uint8)
    return imgs, boxes


def detector_loss(torch, raw, pos, i, j, target, lambda_box: float):
    """The YOLO-style loss of the module docstring (torch tensors; mean over the batch)."""
    n = raw.shape[0]
    obj = torch.zeros_like(raw[:, 0])
    pidx = torch.nonzero(pos, as_tuple=True)[0]
    obj[pidx, i[pidx], j[pidx]] = 1.0
    bce = torch.nn.functional.binary_cross_entropy_with_logits(raw[:, 0], obj, reduction="sum")
    box = raw.new_zeros(())
    if pidx.numel():
        pred = torch.sigmoid(raw[pidx, 1:5, i[pidx], j[pidx]])
        box = ((pred - target[pidx]) ** 2).sum()
    return (bce + lambda_box * box) / n


@dataclasses.dataclass(eq=False)
class DetectorTrainingResult:
    """Output of :func:`train_detector`.

    ``val_iou``: mean IoU (calibration_data.box_iou, inclusive boxes) of the decoded boxes on the
    positive validation images (the box of the max-objectness cell, whatever its score);
    ``val_detection_rate``: share of them with score >= 0.5; ``val_fp_rate``: share of the
    negative validation images with score >= 0.5 (nan if none); ``baseline_val_iou``: mean IoU
    of the constant box (per-coordinate median of the training boxes)."""

    weights: dict
    arch: dict
    config: DetectorTrainingConfig
    history: list
    val_iou: float
    val_detection_rate: float
    val_fp_rate: float
    baseline_val_iou: float
    best_epoch: int
    wall_time_s: float
    train_images_per_s: float
    n_train: int
    n_val: int


@dataclasses.dataclass(eq=False)
class CdaTrainingResult:
    """Output of :func:`train_cda`: ``val_loss`` = pixel MSE (on [0, 1] pixels) of the best
    epoch on the validation split; ``identity_val_loss`` = MSE of predicting the input itself."""

    weights: dict
    arch: dict
    config: CdaTrainingConfig
    history: list
    val_loss: float
    identity_val_loss: float
    best_epoch: int
    wall_time_s: float
    train_images_per_s: float
    n_train: int
    n_val: int


def _check_images(where, images, size_hw, name="images") -> np.ndarray:
    X = np.asarray(images)
    if X.ndim != 4 or X.shape[1:] != (size_hw[0], size_hw[1], 3) or X.dtype != np.uint8:
        raise ConfigError(f"{where}: {name} has shape {X.shape} dtype {X.dtype}; expected (N, {size_hw[0]}, "
                          f"{size_hw[1]}, 3) uint8 (already at the net input size)")
    if X.shape[0] < 2:
        raise ConfigError(f"{where}: {name} holds {X.shape[0]} image(s); need >= 2 for a train/val split")
    return X


def _evaluate_detector(model, torch, X, B, arch, batch=64):
    from dnnism_drake.vision.calibration_data import box_iou

    W, H = arch["input_width"], arch["input_height"]
    raws = []
    with torch.no_grad():
        for s in range(0, X.shape[0], batch):
            raws.append(model(_nchw(torch, X[s:s + batch])).numpy())
    raw = np.concatenate(raws) if raws else np.zeros((0, 5) + cn._detector_grid(arch), np.float32)
    boxes, scores = cn.decode_yolo(raw, W, H)
    pos = np.all(B >= 0, axis=1)
    ious = [box_iou(cn.continuous_to_box(*b, W, H), tuple(int(v) for v in t))
            for b, t, p in zip(boxes, B, pos) if p]
    return dict(iou=float(np.mean(ious)) if ious else float("nan"),
                detection_rate=float(np.mean(scores[pos] >= 0.5)) if pos.any() else float("nan"),
                fp_rate=float(np.mean(scores[~pos] >= 0.5)) if (~pos).any() else float("nan"), raw=raw)


def train_detector(images, boxes, config: Optional[DetectorTrainingConfig] = None,
                   progress: Optional[Callable] = None) -> DetectorTrainingResult:
    """Trains the YOLO-style detector (module docstring loss) with Adam.

    Args:
        images: ``(N, H, W, 3)`` uint8 at the net input size (``config.input_height x input_width``).
        boxes: ``(N, 4)`` int inclusive boxes ``(u_min, v_min, u_max, v_max)`` in those pixels;
            rows of -1 for the negatives (no robot).
        config: :class:`DetectorTrainingConfig`.
        progress: optional ``progress(epoch, epochs, record)`` called after each epoch.

    Returns:
        :class:`DetectorTrainingResult` (weights of the epoch chosen by ``config.select_by``: the best validation IoU by default).
    """
    torch = _torch()
    c = config or DetectorTrainingConfig()
    c.validate()
    arch = c.arch()
    W, H = arch["input_width"], arch["input_height"]
    X = _check_images("train_detector", images, (H, W))
    B = np.asarray(boxes)
    if B.shape != (X.shape[0], 4) or not np.issubdtype(B.dtype, np.integer):
        raise ConfigError(f"train_detector: boxes has shape {B.shape} dtype {B.dtype}; expected ({X.shape[0]}, 4) "
                          "integers (-1 rows for negatives)")
    B = B.astype(np.int64)
    pos = np.all(B >= 0, axis=1)
    bad = pos & ~((B[:, 0] <= B[:, 2]) & (B[:, 1] <= B[:, 3]) & (B[:, 2] < W) & (B[:, 3] < H))
    if np.any(bad) or np.any(~pos & ~np.all(B == -1, axis=1)):
        k = int(np.flatnonzero(bad | (~pos & ~np.all(B == -1, axis=1)))[0])
        raise ConfigError(f"train_detector: boxes[{k}]={B[k].tolist()!r} must be an inclusive box inside the "
                          f"{W}x{H} image (u_min <= u_max < W, v_min <= v_max < H) or all -1 (negative)")
    if not pos.any():
        raise ConfigError("train_detector: boxes has no positive (robot) image")
    rng = np.random.default_rng(c.seed)
    tr_p, va_p = _split(np.flatnonzero(pos), c.validation_fraction, rng)
    tr_n, va_n = _split(np.flatnonzero(~pos), c.validation_fraction, rng) if (~pos).any() else (
        np.zeros(0, np.int64), np.zeros(0, np.int64))
    tr, va = np.sort(np.concatenate([tr_p, tr_n])), np.sort(np.concatenate([va_p, va_n]))
    t_start = time.perf_counter()
    history, best = [], None
    with _Threads(torch, c.num_threads):
        torch.manual_seed(c.seed)
        model = build_torch_detector(arch)
        opt = torch.optim.Adam(model.parameters(), lr=c.learning_rate, weight_decay=c.weight_decay)
        pv, iv, jv, tv = (torch.from_numpy(a) for a in detector_targets(B[va], arch))
        train_time = 0.0
        for epoch in range(c.epochs):
            t0 = time.perf_counter()
            model.train()
            order = rng.permutation(tr)
            total = 0.0
            for s in range(0, order.size, c.batch_size):
                bi = order[s:s + c.batch_size]
                xb, bb = _augment_detector(X[bi], B[bi], c, rng)
                p_, i_, j_, t_ = (torch.from_numpy(a) for a in detector_targets(bb, arch))
                loss = detector_loss(torch, model(_nchw(torch, xb)), p_, i_, j_, t_.float(), c.lambda_box)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * bi.size
            dt = time.perf_counter() - t0
            train_time += dt
            model.eval()
            ev = _evaluate_detector(model, torch, X[va], B[va], arch)
            vloss = float(detector_loss(torch, torch.from_numpy(ev.pop("raw")), pv, iv, jv, tv.float(),
                                        c.lambda_box)) if va.size else float("nan")
            rec = dict(epoch=epoch, train_loss=total / max(order.size, 1), val_loss=vloss, val_iou=ev["iou"],
                       val_detection_rate=ev["detection_rate"], val_fp_rate=ev["fp_rate"], epoch_s=dt,
                       images_per_s=order.size / max(dt, 1e-9))
            history.append(rec)
            score = -ev["iou"] if c.select_by == "val_iou" and va_p.size else vloss
            if best is None or not (score >= best[0]):
                best = (score, epoch, torch_weights(model), ev)
            if progress is not None:
                progress(epoch, c.epochs, rec)
    _, best_epoch, weights, ev = best
    med = np.median(B[tr_p], axis=0).round().astype(int)
    from dnnism_drake.vision.calibration_data import box_iou

    base = [box_iou(tuple(med), tuple(int(v) for v in B[k])) for k in va_p]
    n_seen = c.epochs * tr.size
    return DetectorTrainingResult(
        weights=weights, arch=arch, config=c, history=history, val_iou=ev["iou"],
        val_detection_rate=ev["detection_rate"], val_fp_rate=ev["fp_rate"],
        baseline_val_iou=float(np.mean(base)) if base else float("nan"), best_epoch=best_epoch,
        wall_time_s=time.perf_counter() - t_start, train_images_per_s=n_seen / max(train_time, 1e-9),
        n_train=int(tr.size), n_val=int(va.size))


def train_cda(inputs, targets, config: Optional[CdaTrainingConfig] = None,
              progress: Optional[Callable] = None) -> CdaTrainingResult:
    """Trains the denoising autoencoder: ``inputs`` (robot on a background) -> ``targets`` (robot
    only), both ``(N, n_h, n_h, 3)`` uint8; pixel MSE on [0, 1] pixels, Adam (§10.2.2).

    Returns:
        :class:`CdaTrainingResult` (weights of the epoch of lowest validation loss).
    """
    torch = _torch()
    c = config or CdaTrainingConfig()
    c.validate()
    arch = c.arch()
    s = arch["crop_size"]
    X = _check_images("train_cda", inputs, (s, s), "inputs")
    Y = _check_images("train_cda", targets, (s, s), "targets")
    if Y.shape != X.shape:
        raise ConfigError(f"train_cda: targets has shape {Y.shape}; expected {X.shape} (one target per input)")
    rng = np.random.default_rng(c.seed)
    tr, va = _split(np.arange(X.shape[0]), c.validation_fraction, rng)
    Xv, Yv = _nchw(torch, X[va]), _nchw(torch, Y[va])
    identity = float(((Xv - Yv) ** 2).mean())
    t_start = time.perf_counter()
    history, best = [], None
    with _Threads(torch, c.num_threads):
        torch.manual_seed(c.seed)
        model = build_torch_cda(arch)
        opt = torch.optim.Adam(model.parameters(), lr=c.learning_rate, weight_decay=c.weight_decay)
        train_time = 0.0
        for epoch in range(c.epochs):
            t0 = time.perf_counter()
            model.train()
            order = rng.permutation(tr)
            total = 0.0
            for k in range(0, order.size, c.batch_size):
                bi = order[k:k + c.batch_size]
                xb, yb = X[bi], Y[bi]
                if c.augment_flip:
                    f = rng.random(bi.size) < 0.5
                    xb, yb = xb.copy(), yb.copy()
                    xb[f], yb[f] = xb[f, :, ::-1], yb[f, :, ::-1]
                loss = torch.nn.functional.mse_loss(model(_nchw(torch, xb)), _nchw(torch, yb))
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * bi.size
            dt = time.perf_counter() - t0
            train_time += dt
            model.eval()
            with torch.no_grad():
                vloss = float(torch.cat([((model(Xv[k:k + 64]) - Yv[k:k + 64]) ** 2).flatten(1).mean(1)
                                         for k in range(0, Xv.shape[0], 64)]).mean())
            rec = dict(epoch=epoch, train_loss=total / max(order.size, 1), val_loss=vloss, epoch_s=dt,
                       images_per_s=order.size / max(dt, 1e-9))
            history.append(rec)
            if best is None or not (vloss >= best[0]):
                best = (vloss, epoch, torch_weights(model))
            if progress is not None:
                progress(epoch, c.epochs, rec)
    vloss, best_epoch, weights = best
    return CdaTrainingResult(weights=weights, arch=arch, config=c, history=history, val_loss=vloss,
                             identity_val_loss=identity, best_epoch=best_epoch,
                             wall_time_s=time.perf_counter() - t_start,
                             train_images_per_s=c.epochs * tr.size / max(train_time, 1e-9),
                             n_train=int(tr.size), n_val=int(va.size))


# =============================================================================== export
def _metadata(result, extra: dict) -> dict:
    meta = dict(config=dataclasses.asdict(result.config), seed=result.config.seed, best_epoch=result.best_epoch,
                wall_time_s=result.wall_time_s, n_train=result.n_train, n_val=result.n_val)
    for name in ("val_iou", "val_fp_rate", "val_detection_rate", "baseline_val_iou", "val_loss", "identity_val_loss"):
        if hasattr(result, name):
            meta[name] = getattr(result, name)
    meta.update(extra)
    json.dumps(meta, default=str)
    return meta


def export_detector(path, result: DetectorTrainingResult, *, dtype: str = "float32", **metadata) -> None:
    """Writes the detector ``.npz`` of :mod:`calibration_nets` (arch, weights, and metadata = the
    training config, seed, metrics, plus ``metadata``, e.g. ``command=...``)."""
    net = cn.YoloDetectorNet(result.arch, result.weights)
    net.save(path, dtype=dtype, **_metadata(result, metadata))


def export_cda(path, result: CdaTrainingResult, *, dtype: str = "float32", include_decoder: bool = True,
               **metadata) -> None:
    """Writes the CDA ``.npz`` (encoder, and decoder when ``include_decoder``)."""
    net = cn.CdaNet(result.arch, result.weights)
    net.save(path, dtype=dtype, include_decoder=include_decoder, **_metadata(result, metadata))
