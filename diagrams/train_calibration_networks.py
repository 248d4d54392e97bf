"""``train-calibration-networks``: trains the T2 networks of the markerless calibration (§10.2, spec-ch10 §5.4).

The dissertation's recipe (§10.2.1, §10.2.2, §10.4) with Drake as the renderer:

* **Detector** (YOLOv3's role): :func:`~dnnism_drake.vision.calibration_training.train_detector`
  on ``dataset`` (:func:`~dnnism_drake.vision.calibration_data.iter_samples`: the Panda at the
  ``q_hc,i`` plus jitter, random E1 camera poses, procedural backgrounds, lighting jitter),
  resized to the net's input (160x120), plus the backgrounds as negatives (§10.4); 70/30 split.
* **CDA** (Fig. 10.3 at reduced width): :func:`~dnnism_drake.vision.calibration_training.train_cda`
  on the orientation sets of every ``q_hc,i``
  (:func:`~dnnism_drake.vision.calibration_data.render_orientation_set`, ``cda_grid``): robot
  on a background (or the floor) -> robot only, 128x128 crops; 70/30 split.
* **Lookup tables** of T2 (:func:`~dnnism_drake.vision.calibration_pipeline.build_lookup`): the
  trained encoder's latents of the same orientation sets; ``lookup_orientation_err_deg_val``
  is the error of (10.6)-(10.7) on the validation renders with tables built from the training
  renders only.

Writes ``calibration_detector.npz``, ``calibration_cda.npz`` and ``calibration_lookups.npz``
(the formats of :mod:`~dnnism_drake.vision.calibration_nets` and
:func:`~dnnism_drake.vision.calibration_pipeline.save_lookups`) with the config, the seed and
the command in their metadata; copy them to ``dnnism_drake/vision/data/`` to ship them
(the committed ones came from the command in ``dnnism_drake/vision/data/README.md``). Needs the
``rl`` extra (torch CPU). Short by default (a few minutes); the full sizes of §10.4 by::

    dnnism-drake run train-calibration-networks --set dataset.num_samples=2400 \\
        cda_grid.renders_per_cell=10 detector.epochs=30 cda.epochs=40

Metrics: ``detector_iou_val`` (mean IoU of the decoded boxes on the positive validation
images), ``detector_detection_rate_val``, ``detector_fp_rate_val``, ``detector_baseline_iou_val``
(a constant box), ``cda_val_loss`` (pixel MSE), ``cda_identity_val_loss`` (copying the input),
``lookup_orientation_err_deg_val`` (``{"median", "max", "within_10deg"}``), ``render_s``,
``detector_train_s``, ``cda_train_s``, ``wall_time_s``, the data sizes and the weight-file sizes.
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import json
import math
import sys
import time

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.vision import calibration_math as cm
from dnnism_drake.vision.calibration_training import CdaTrainingConfig, DetectorTrainingConfig  # torch-free
from dnnism_drake.vision.calibration_data import (CalibrationDatasetConfig, CalibrationScene, OrientationGridConfig,
                                                  dataset_backgrounds, iter_samples, render_orientation_set)

ONE_SHOT_DURATION = 1.0


def _short_dataset() -> CalibrationDatasetConfig:
    return CalibrationDatasetConfig(num_samples=300, keep_floor_fraction=0.2)


def _short_grid() -> OrientationGridConfig:
    return OrientationGridConfig(renders_per_cell=2)


def _short_detector() -> DetectorTrainingConfig:
    return DetectorTrainingConfig(epochs=8)


def _short_cda() -> CdaTrainingConfig:
    return CdaTrainingConfig(epochs=8)


@dataclasses.dataclass
class TrainCalibrationNetworksConfig:
    """Config of ``train-calibration-networks`` (short by default; the full command is in the
    module docstring).

    Attributes:
        dataset: the detector's data set (§10.4: 2400 images at 640x480, 50 backgrounds; short
            default 300). ``keep_floor_fraction`` 0.2 [NOT GIVEN]: a calibration sees the floor.
        cda_grid: the CDA's orientation sets, one per ``q_hc,i`` (§10.2.2: 144 parts x 10
            images; short default 2 per cell). [DEVIATION] one set per configuration (3 x 1440
            at full size), because the lookups are per configuration (spec §2.2.2).
        detector: the detector's training (:class:`~dnnism_drake.vision.calibration_training.
            DetectorTrainingConfig`; short default 8 epochs, full 30).
        cda: the CDA's training (short default 8 epochs, full 40).
        crop_margin: margin of the 128-px crops (as the calibration's ``encoder.crop_margin``).
        lookup_validation_fraction: share of the orientation renders held out to measure the
            lookup (the CDA's own 70/30 split is separate).
        train: the networks to train ("detector", "cda"); one left out is read from
            ``reuse_dir`` and copied to the results (the lookups are always rebuilt).
        reuse_dir: where the untrained network's weights come from ("" = the committed ones,
            ``dnnism_drake/vision/data/``).
        weights_dtype: "float32" or "float16" for the exported weights (<= 5 MB each).
        command: the command recorded in the weights' metadata ("" = this process's argv).
    """

    dataset: CalibrationDatasetConfig = dataclasses.field(default_factory=_short_dataset)
    cda_grid: OrientationGridConfig = dataclasses.field(default_factory=_short_grid)
    detector: DetectorTrainingConfig = dataclasses.field(default_factory=_short_detector)
    cda: CdaTrainingConfig = dataclasses.field(default_factory=_short_cda)
    crop_margin: float = 0.1
    lookup_validation_fraction: float = 0.3
    train: list[str] = dataclasses.field(default_factory=lambda: ["detector", "cda"])
    reuse_dir: str = ""
    weights_dtype: str = "float32"
    command: str = ""

    @property
    def duration(self) -> float:
        """No simulated time: a read-only constant for the registry's contract."""
        return ONE_SHOT_DURATION

    def validate(self) -> None:
        w = "TrainCalibrationNetworksConfig"
        self.dataset.validate()
        self.cda_grid.validate()
        self.detector.validate()
        self.cda.validate()
        if not (0.0 <= self.crop_margin <= 1.0):
            raise ConfigError(f"{w}.crop_margin={self.crop_margin!r} must be in [0, 1]")
        if not (0.0 < self.lookup_validation_fraction < 1.0):
            raise ConfigError(f"{w}.lookup_validation_fraction={self.lookup_validation_fraction!r} must be in (0, 1)")
        bad = [t for t in self.train if t not in ("detector", "cda")]
        if bad:
            raise ConfigError(f"{w}.train={self.train!r}: {bad} not in ['detector', 'cda']")
        if self.weights_dtype not in ("float32", "float16"):
            raise ConfigError(f"{w}.weights_dtype={self.weights_dtype!r} must be 'float32' or 'float16'")


def resize_sample(rgb, box, width: int, height: int):
    """The detector's input: ``rgb`` resized to ``width x height`` (INTER_AREA) and the inclusive
    box mapped through the continuous extent (``(-1,)*4`` stays a negative)."""
    import cv2

    from dnnism_drake.vision.calibration_nets import box_to_continuous, continuous_to_box

    H, W = rgb.shape[:2]
    img = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    if box is None or box[0] < 0:
        return img, np.full(4, -1, np.int64)
    x0, y0, x1, y1 = box_to_continuous(box)
    sx, sy = width / W, height / H
    return img, np.asarray(continuous_to_box(x0 * sx, y0 * sy, x1 * sx, y1 * sy, width, height), np.int64)


def lookup_validation(sets, latents, fraction: float, seed: int, config: cm.HandEyeCalibrationConfig) -> dict:
    """(10.6)-(10.7) on held-out renders: tables from the training renders, the orientation
    error of every validation render's query against its true ``R_b^c`` (deg)."""
    from dnnism_drake.vision.calibration_pipeline import build_lookup

    errs = []
    for i, (s, Z) in enumerate(zip(sets, latents)):
        n = len(s["bbox"])
        rng = np.random.default_rng([seed, 77, i])
        val = rng.random(n) < fraction
        cells = s["cell_index"]
        # every cell keeps >= 1 training render
        for j in np.unique(cells):
            idx = np.flatnonzero(cells == j)
            if np.all(val[idx]):
                val[idx[0]] = False
        tr = {k: (v[~val] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v) for k, v in s.items()}
        lk = build_lookup(tr, Z[~val], convention=config.orientation.convention,
                          ray_correction=config.orientation.ray_correction)
        fx, fy, cx, cy = (float(v) for v in s["intrinsics"])
        for z, box, T in zip(Z[val], s["bbox"][val], s["X_CB"][val]):
            j = lk.orientation.nearest(z)
            R = cm.euler_to_matrix(lk.orientation.angles[j], lk.orientation.convention)
            if lk.ray_correction:
                R = cm.ray_rotation(box, fx, fy, cx, cy) @ R
            errs.append(math.degrees(cm.rotation_angle(R, T[:3, :3])))
    e = np.asarray(errs)
    if e.size == 0:  # one render per cell: nothing to hold out
        return {"median": float("nan"), "max": float("nan"), "within_10deg": float("nan"), "n": 0}
    return {"median": float(np.median(e)), "max": float(np.max(e)), "within_10deg": float(np.mean(e <= 10.0)),
            "n": int(e.size)}


def run(config: TrainCalibrationNetworksConfig, results, progress: bool = True) -> dict:
    from tqdm import tqdm

    from dnnism_drake.vision import calibration_training as ct
    from dnnism_drake.vision.calibration_nets import CdaEncoder, CdaNet
    from dnnism_drake.vision.calibration_pipeline import build_lookup, lookup_latents, save_lookups

    t_start = time.perf_counter()
    config.validate()
    command = config.command or " ".join(["dnnism-drake"] + sys.argv[1:])
    sc = config.dataset.scene
    scene = CalibrationScene(dataclasses.replace(sc, empty_scene_renderer=False))
    W, H = config.detector.input_width, config.detector.input_height

    from pathlib import Path
    import shutil

    from dnnism_drake.vision import calibration_nets as cn

    reuse = Path(config.reuse_dir) if config.reuse_dir else cn.DEFAULT_DETECTOR.parent
    p_det = results.path("calibration_detector.npz")
    p_cda = results.path("calibration_cda.npz")
    meta = dict(command=command, dataset=dataclasses.asdict(config.dataset), cda_grid=dataclasses.asdict(config.cda_grid),
                crop_margin=config.crop_margin)
    det_render_s = 0.0
    imgs, boxes, backgrounds = np.zeros((0,)), np.zeros((0,)), np.zeros((0,))
    # ---- detector data: streamed, resized on the fly
    t0 = time.perf_counter()
    n = config.dataset.num_samples if "detector" in config.train else 0
    bar = tqdm(total=n, desc="train-calibration-networks: detector renders", unit="img", file=sys.stderr,
               disable=not progress, mininterval=0.5)
    if "detector" in config.train:
        backgrounds = dataset_backgrounds(config.dataset)
        imgs, boxes = [], []
        for s in iter_samples(config.dataset, scene=scene, backgrounds=backgrounds):
            img, box = resize_sample(s["rgb"], s["bbox"], W, H)
            imgs.append(img)
            boxes.append(box)
            bar.update(1)
        for b in backgrounds:  # §10.4: the backgrounds are also negatives
            img, box = resize_sample(b, None, W, H)
            imgs.append(img)
            boxes.append(box)
        imgs, boxes = np.stack(imgs), np.stack(boxes)
    bar.close()
    det_render_s = time.perf_counter() - t0

    # ---- CDA data: orientation sets of every q_hc,i
    t0 = time.perf_counter()
    grid = config.cda_grid
    n = len(sc.q_hc) * grid.num_cells * grid.renders_per_cell
    bar = tqdm(total=n, desc="train-calibration-networks: CDA renders", unit="img", file=sys.stderr,
               disable=not progress, mininterval=0.5)
    crop = config.cda.crop_size
    sets = [render_orientation_set(scene, grid, q, q_index=i, crop_size=crop, crop_margin=config.crop_margin,
                                   progress=lambda *_: bar.update(1)) for i, q in enumerate(sc.q_hc)]
    bar.close()
    cda_render_s = time.perf_counter() - t0

    # ---- training (a bar in epochs)
    def epochs_bar(name, total):
        bar = tqdm(total=total, desc=f"train-calibration-networks: {name}", unit="epoch", file=sys.stderr,
                   disable=not progress, mininterval=0.5)
        return bar, (lambda epoch, n, rec: (bar.update(1), bar.set_postfix(val_loss=f"{rec['val_loss']:.4g}")))

    X = np.concatenate([s["input"] for s in sets])
    Y = np.concatenate([s["target"] for s in sets])
    trained, train_s = {}, {}
    for name, cfg_, train, export, path, data in (
            ("detector", config.detector, ct.train_detector, ct.export_detector, p_det, (imgs, boxes)
             if "detector" in config.train else None),
            ("cda", config.cda, ct.train_cda, ct.export_cda, p_cda, (X, Y))):
        if name not in config.train:
            shutil.copyfile(reuse / path.name, path)
            continue
        t0 = time.perf_counter()
        bar, cb = epochs_bar(name, cfg_.epochs)
        trained[name] = train(*data, cfg_, progress=cb)
        bar.close()
        train_s[name] = time.perf_counter() - t0
        export(path, trained[name], dtype=config.weights_dtype, **meta)
    det, cda = trained.get("detector"), trained.get("cda")
    det_s, cda_s = train_s.get("detector", 0.0), train_s.get("cda", 0.0)

    # ---- T2 lookups from the trained encoder
    enc = CdaEncoder(CdaNet.load(p_cda))
    hc = cm.HandEyeCalibrationConfig()
    latents = [lookup_latents(enc, s, "rgb") for s in sets]
    lk_val = lookup_validation(sets, latents, config.lookup_validation_fraction, config.cda.seed, hc)
    lookups = [build_lookup(s, Z, convention=hc.orientation.convention, ray_correction=hc.orientation.ray_correction)
               for s, Z in zip(sets, latents)]
    p_lk = save_lookups(results.path("calibration_lookups.npz"), lookups, command=command,
                        intrinsics=[float(v) for v in sets[0]["intrinsics"]], image_size=[sc.width, sc.height],
                        cda_grid=dataclasses.asdict(grid), encoder="calibration_cda.npz", crop_margin=config.crop_margin)

    _plot_training(results, det, cda, enc, sets)
    nan = float("nan")
    metrics = {
        "trained": list(config.train),
        "detector_iou_val": det.val_iou if det else nan,
        "detector_detection_rate_val": det.val_detection_rate if det else nan,
        "detector_fp_rate_val": det.val_fp_rate if det else nan,
        "detector_baseline_iou_val": det.baseline_val_iou if det else nan,
        "detector_best_epoch": det.best_epoch if det else None,
        "cda_val_loss": cda.val_loss if cda else nan,
        "cda_identity_val_loss": cda.identity_val_loss if cda else nan,
        "lookup_orientation_err_deg_val": lk_val,
        "detector_images": int(len(imgs)), "detector_negatives": int(len(backgrounds)),
        "cda_images": int(len(X)),
        "render_s": det_render_s + cda_render_s, "detector_render_s": det_render_s, "cda_render_s": cda_render_s,
        "detector_train_s": det_s, "cda_train_s": cda_s,
        "detector_train_images_per_s": det.train_images_per_s if det else nan,
        "cda_train_images_per_s": cda.train_images_per_s if cda else nan,
        "weights_mb": {p.name: p.stat().st_size / 1e6 for p in (p_det, p_cda, p_lk)},
        "command": command,
    }
    metrics["wall_time_s"] = time.perf_counter() - t_start
    (results.path("training_history.json")).write_text(json.dumps(
        {"detector": det.history if det else [], "cda": cda.history if cda else []}, default=float))
    return metrics


def _plot_training(results, det, cda, enc, sets) -> None:
    from dnnism_drake.analysis.plots import figure_grid, finish

    fig, axes = figure_grid(1, 2, sharex=False, width=9.0, row_height=3.2, title="train-calibration-networks: losses")
    for ax, (name, r) in zip(axes, (("detector", det), ("CDA", cda))):
        h = r.history if r is not None else []
        for key in ("train_loss", "val_loss"):
            ax.plot([r["epoch"] + 1 for r in h], [r[key] for r in h], label=key)
        ax.set_title(name)
        ax.set_xlabel("epoch")
        ax.set_yscale("log")
    results.save_figure(finish(fig, list(axes)), "losses")
    # denoising examples: input, target, reconstruction
    if getattr(enc, "net", None) is not None and enc.net.has_decoder:
        import matplotlib.pyplot as plt

        s = sets[0]
        idx = np.linspace(0, len(s["input"]) - 1, 4).astype(int)
        rec = enc.net.reconstruct(s["input"][idx])
        fig, ax = plt.subplots(3, 4, figsize=(7.5, 5.8))
        for c, k in enumerate(idx):
            for r, img in enumerate((s["input"][k], s["target"][k], rec[c])):
                ax[r, c].imshow(np.clip(img, 0, 255).astype(np.uint8) if img.dtype != np.uint8 else img)
                ax[r, c].axis("off")
        for r, t in enumerate(("input", "target", "CDA output")):
            ax[r, 0].set_title(t, fontsize=8, loc="left")
        results.save_figure(fig, "denoising")


def summarize(m: dict) -> list:
    lk = m["lookup_orientation_err_deg_val"]
    rows = []
    if "detector" in m.get("trained", ["detector", "cda"]):
        rows += [summary_row("detector IoU (validation)", m["detector_iou_val"],
                             f"> constant box {m['detector_baseline_iou_val']:.3f}",
                             m["detector_iou_val"] > m["detector_baseline_iou_val"]),
                 summary_row("detector detection rate / false positives (validation)", m["detector_detection_rate_val"],
                             f"FP {m['detector_fp_rate_val']:.3f}")]
    if "cda" in m.get("trained", ["detector", "cda"]):
        rows.append(summary_row("CDA validation MSE", m["cda_val_loss"],
                                f"< identity copy {m['cda_identity_val_loss']:.4f}",
                                m["cda_val_loss"] < m["cda_identity_val_loss"]))
    return rows + [
        summary_row("lookup orientation error, validation median [deg]", lk["median"],
                    f"max {lk['max']:.1f}, {100 * lk['within_10deg']:.0f} % <= 10 deg"),
        summary_row("wall time [s]", m["wall_time_s"]),
    ]


EXPERIMENT = Experiment(
    name="train-calibration-networks",
    summary="§10.2.1-§10.2.2 / spec-ch10 §5.4 T2: trains the YOLO-style robot detector and the CDA encoder (torch CPU) "
            "on Drake renders, builds the T2 lookup tables; short by default (full sizes by --set)",
    config_type=TrainCalibrationNetworksConfig,
    run=run,
    summarize=summarize,
)
