"""Tests of the T2 calibration CNNs (§10.2.1 detector, §10.2.2 CDA; spec-ch10 §5.4): the numpy
forward passes against torch and against a loop reference, the npz IO, the box scaling of the
detector and small training smokes on synthetic images."""

import itertools

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.vision import calibration_nets as cn
from dnnism_drake.vision.calibration_data import box_iou
from dnnism_drake.vision.calibration_math import Encoder


def _rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))) / np.max(np.abs(b)))


# ------------------------------------------------------------------------------ layers
def _conv_loop(x, w, b, s, p):
    n, c, h, wd = x.shape
    o, _, kh, kw = w.shape
    xp = np.pad(x, ((0, 0), (0, 0), (p, p), (p, p)))
    ho, wo = (h + 2 * p - kh) // s + 1, (wd + 2 * p - kw) // s + 1
    out = np.zeros((n, o, ho, wo))
    for nn_, oo, i, j in itertools.product(range(n), range(o), range(ho), range(wo)):
        out[nn_, oo, i, j] = np.sum(xp[nn_, :, i * s:i * s + kh, j * s:j * s + kw] * w[oo]) + b[oo]
    return out


@pytest.mark.parametrize("stride,padding,k", [(1, 0, 3), (1, 1, 3), (2, 1, 3), (2, 1, 4), (2, 0, 2), (3, 2, 3)])
def test_conv2d_matches_a_direct_loop(stride, padding, k):
    rng = np.random.default_rng(stride * 10 + padding + k)
    x = rng.normal(size=(2, 3, 7, 9))
    w = rng.normal(size=(4, 3, k, k))
    b = rng.normal(size=4)
    got = cn.conv2d(x, w, b, stride, padding)
    ref = _conv_loop(x, w, b, stride, padding)
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_conv_transpose2d_is_the_adjoint_of_conv2d():
    # <conv(x), y> = <x, conv_T(y)> for the same kernel (ConvTranspose2d's definition), k4 s2 p1
    rng = np.random.default_rng(5)
    w = rng.normal(size=(5, 3, 4, 4))  # conv: 3 -> 5 channels; transposed: 5 -> 3 (weight (C_in=5, C_out=3))
    x = rng.normal(size=(2, 3, 8, 8))
    y = rng.normal(size=(2, 5, 4, 4))
    lhs = np.sum(cn.conv2d(x, w, None, 2, 1) * y)
    ct = cn.conv_transpose2d(y, w, None, 2, 1)
    assert ct.shape == x.shape
    np.testing.assert_allclose(lhs, np.sum(x * ct), rtol=1e-12)


def test_layer_shape_errors_name_the_shapes():
    with pytest.raises(ConfigError, match=r"\(2, 4, 5, 5\)"):
        cn.conv2d(np.zeros((2, 4, 5, 5)), np.zeros((3, 2, 3, 3)))
    with pytest.raises(ConfigError, match="stride"):
        cn.conv2d(np.zeros((1, 2, 5, 5)), np.zeros((3, 2, 3, 3)), stride=0)


# ------------------------------------------------------------------------------ numpy == torch
def test_numpy_detector_equals_torch():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from dnnism_drake.vision import calibration_training as ct

    arch = cn.detector_arch(input_width=96, input_height=72, channels=[8, 16, 16, 32], strides=[2, 2, 2, 1])
    torch.manual_seed(3)
    model = ct.build_torch_detector(arch)
    net = cn.YoloDetectorNet(arch, ct.torch_weights(model))
    x = np.random.default_rng(0).random((3, 3, 72, 96), dtype=np.float32)
    with torch.no_grad():
        ref = model(torch.from_numpy(x)).numpy()
    raw = net.raw(x)
    assert raw.shape == ref.shape == (3, 5) + net.grid
    assert _rel(raw, ref) <= 1e-5
    b_np, s_np = net.predict((x.transpose(0, 2, 3, 1)))
    b_ref, s_ref = cn.decode_yolo(ref, 96, 72)
    np.testing.assert_allclose(b_np, b_ref, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(s_np, s_ref, rtol=1e-5)
    # the decode against a hand computation at the max-objectness cell (torch side)
    rt = torch.from_numpy(ref)
    n = 1
    i, j = divmod(int(torch.argmax(rt[n, 0])), net.grid[1])
    sg = torch.sigmoid(rt[n, :, i, j]).numpy().astype(float)
    cw, ch = 96 / net.grid[1], 72 / net.grid[0]
    cx, cy, w, h = (j + sg[1]) * cw, (i + sg[2]) * ch, sg[3] * 96, sg[4] * 72
    np.testing.assert_allclose(b_ref[n], [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], rtol=1e-6)
    assert s_ref[n] == pytest.approx(sg[0], rel=1e-6)


def test_numpy_cda_equals_torch():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from dnnism_drake.vision import calibration_training as ct

    arch = cn.cda_arch(crop_size=32, channels=[8, 16, 16], latent_dim=12)
    torch.manual_seed(4)
    model = ct.build_torch_cda(arch)
    net = cn.CdaNet(arch, ct.torch_weights(model))
    x = np.random.default_rng(1).random((3, 3, 32, 32), dtype=np.float32)
    with torch.no_grad():
        z_ref = model.encode(torch.from_numpy(x)).numpy()
        y_ref = model(torch.from_numpy(x)).numpy()
    z = net.encode_nchw(x)
    assert z.shape == (3, 12)
    assert _rel(z, z_ref) <= 1e-5
    y = net.decode_nchw(z)
    assert y.shape == (3, 3, 32, 32)
    assert _rel(y, y_ref) <= 1e-5
    enc = cn.CdaEncoder(net)
    assert isinstance(enc, Encoder)
    img = (x[0].transpose(1, 2, 0) * 255).round().astype(np.uint8)
    np.testing.assert_allclose(enc.encode(img), enc.encode_batch(img[None])[0])
    assert _rel(enc.encode(img), model.encode(torch.from_numpy(img.transpose(2, 0, 1)[None] / np.float32(255))
                                              ).detach().numpy()[0]) <= 1e-5
    assert enc.fit(np.zeros((2, 32, 32, 3), np.uint8)) is enc
    with pytest.raises(ConfigError, match="32, 32, 3"):
        enc.fit(np.zeros((2, 16, 16, 3), np.uint8))


# ------------------------------------------------------------------------------ npz IO
def test_npz_round_trip_and_bad_files(tmp_path):
    net = cn.YoloDetectorNet.random(seed=1, input_width=64, input_height=48, channels=[4, 8], strides=[2, 2])
    p = tmp_path / "det.npz"
    net.save(p, command="pytest", seed=1)
    back = cn.load_detector(p)
    assert back.arch == net.arch and back.metadata == {"command": "pytest", "seed": 1}
    x = np.random.default_rng(2).random((1, 3, 48, 64), dtype=np.float32)
    np.testing.assert_array_equal(back.raw(x), net.raw(x))
    cda = cn.CdaNet.random(seed=2, crop_size=16, channels=[4, 8], latent_dim=5)
    pc = tmp_path / "cda.npz"
    cda.save(pc, include_decoder=False, dtype="float16")
    enc_only = cn.load_cda(pc)
    assert not enc_only.has_decoder and enc_only.latent_dim == 5
    xc = np.random.default_rng(3).random((2, 3, 16, 16), dtype=np.float32)
    assert _rel(enc_only.encode_nchw(xc), cda.encode_nchw(xc)) < 5e-3  # float16 storage
    with pytest.raises(ConfigError, match="encoder only"):
        enc_only.decode_nchw(np.zeros((1, 5)))
    # wrong kind
    with pytest.raises(ConfigError, match="kind='cda'"):
        cn.load_detector(pc)
    # not an npz
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ConfigError, match="bad.npz"):
        cn.load_detector(bad)
    # a weight of the wrong shape: the error names the file, the key and both shapes
    w = dict(net.weights)
    w["convs.1.weight"] = np.zeros((8, 4, 3, 5), np.float32)
    wrong = tmp_path / "wrong.npz"
    cn.save_net(wrong, "yolo_detector", net.arch, w)
    with pytest.raises(ConfigError, match=r"wrong\.npz.*convs\.1\.weight.*\(8, 4, 3, 5\).*\(8, 4, 3, 3\)"):
        cn.load_detector(wrong)
    del w["convs.1.weight"]
    cn.save_net(wrong, "yolo_detector", net.arch, w)
    with pytest.raises(ConfigError, match="missing weight 'convs.1.weight'"):
        cn.load_detector(wrong)
    with pytest.raises(ConfigError, match="crop_size=20"):
        cn.cda_arch(crop_size=20, channels=[4, 8, 8])


# ------------------------------------------------------------------------------ detector boxes
def _head_net_with_box(W, H, grid_hw, cell, sig):
    """A net whose head returns fixed logits: objectness high at ``cell``, σ(t) = ``sig`` there."""
    net = cn.YoloDetectorNet.random(seed=0, input_width=W, input_height=H, channels=[4, 4], strides=[2, 2])
    gh, gw = net.grid
    assert (gh, gw) == grid_hw
    raw = np.full((1, 5, gh, gw), -8.0, np.float32)
    logit = lambda p: np.log(p / (1 - p))  # noqa: E731
    raw[0, :, cell[0], cell[1]] = [logit(s) for s in sig]
    net.raw = lambda x: np.repeat(raw, x.shape[0], axis=0)
    return net


def test_cnn_robot_detector_maps_the_box_to_the_full_image():
    W, H = 160, 120
    # net box (10, 20, 49, 79): continuous [10, 50) x [20, 80), centre (30, 50), size 40 x 60; grid 30 x 40
    net = _head_net_with_box(W, H, (30, 40), (12, 7), [0.9, (30 - 7 * 4) / 4, (50 - 12 * 4) / 4, 40 / W, 60 / H])
    det = cn.CnnRobotDetector(net, score_threshold=0.5)
    small = det.detect(np.zeros((H, W, 3), np.uint8))
    assert small[:4] == (10, 20, 49, 79) and small[4] == pytest.approx(0.9)
    full = det.detect(np.zeros((480, 640, 3), np.uint8), label=None, depth=None)
    assert full[:4] == (40, 80, 199, 319)  # 4x the continuous box: [40, 200) x [80, 320)
    assert det.detect_batch([np.zeros((480, 640, 3), np.uint8)] * 2) == [full, full]
    half = det.detect(np.zeros((240, 320, 3), np.uint8))
    assert half[:4] == (20, 40, 99, 159)
    wide = det.detect(np.zeros((360, 640, 3), np.uint8))  # x 4 horizontally, x 3 vertically
    assert wide[:4] == (40, 60, 199, 239)
    # a box sticking out of the image is clipped
    net2 = _head_net_with_box(W, H, (30, 40), (29, 39), [0.8, 0.5, 0.5, 0.5, 0.5])
    assert cn.CnnRobotDetector(net2).detect(np.zeros((480, 640, 3), np.uint8))[:4] == (472, 352, 639, 479)
    # below the threshold: no robot
    assert cn.CnnRobotDetector(net, score_threshold=0.95).detect(np.zeros((480, 640, 3), np.uint8)) is None
    with pytest.raises(ConfigError, match="score_threshold"):
        cn.CnnRobotDetector(net, score_threshold=1.5)


def test_box_conversions_round_trip():
    for box in [(0, 0, 0, 0), (3, 4, 17, 30), (0, 0, 159, 119)]:
        assert cn.continuous_to_box(*cn.box_to_continuous(box), 160, 120) == box


# ------------------------------------------------------------------------------ training targets
def test_detector_targets_of_a_known_box():
    pytest.importorskip("torch")
    from dnnism_drake.vision import calibration_training as ct

    arch = cn.detector_arch()  # 160 x 120, grid 4 x 5, cells 32 x 30 px
    pos, i, j, t = ct.detector_targets(np.array([[10, 20, 49, 79], [-1, -1, -1, -1]]), arch)
    # continuous [10, 50) x [20, 80): centre (30, 50) -> cell (1, 0), offsets (30/32, 50/30 - 1)
    assert pos.tolist() == [True, False] and (i[0], j[0]) == (1, 0)
    np.testing.assert_allclose(t[0], [30 / 32, 50 / 30 - 1, 40 / 160, 60 / 120])
    # decoding the targets at that cell gives the box back
    raw = np.full((1, 5, 4, 5), -9.0)
    raw[0, 0, 1, 0] = 3.0
    raw[0, 1:, 1, 0] = np.log(t[0] / (1 - t[0]))
    boxes, _ = cn.decode_yolo(raw, 160, 120)
    assert cn.continuous_to_box(*boxes[0], 160, 120) == (10, 20, 49, 79)


def test_detector_flip_augmentation_moves_the_box_with_the_image():
    pytest.importorskip("torch")
    from dnnism_drake.vision import calibration_training as ct
    from dnnism_drake.vision.calibration_data import bbox_from_mask

    n, W, H = 16, 40, 30
    imgs = np.zeros((n, H, W, 3), np.uint8)
    boxes = np.tile([3, 5, 12, 20], (n, 1))
    imgs[:, 5:21, 3:13] = 200
    boxes[-2:] = -1
    imgs[-2:] = 0
    cfg = ct.DetectorTrainingConfig(brightness_jitter=0.0, colour_jitter=0.0, augment_zoom=0.0, augment_shift=0.0)
    out, ob = ct._augment_detector(imgs, boxes, cfg, np.random.default_rng(0))
    flipped = 0
    for k in range(n - 2):
        assert tuple(ob[k]) == bbox_from_mask(out[k, :, :, 0] > 0)
        flipped += ob[k, 0] != 3
    assert 0 < flipped < n - 2
    assert np.all(ob[-2:] == -1)


def test_detector_zoom_shift_augmentation_moves_the_box_with_the_image():
    pytest.importorskip("torch")
    from dnnism_drake.vision import calibration_training as ct
    from dnnism_drake.vision.calibration_data import bbox_from_mask

    n, W, H = 24, 160, 120
    imgs = np.zeros((n, H, W, 3), np.uint8)
    boxes = np.tile([60, 30, 90, 100], (n, 1))
    imgs[:, 30:101, 60:91] = 255
    boxes[-2:] = -1
    imgs[-2:] = 0
    out, ob = ct._zoom_shift(imgs, boxes, 0.25, 0.15, np.random.default_rng(1))
    moved = 0
    for k in range(n - 2):
        got = np.array(bbox_from_mask(out[k, :, :, 0] > 127))
        assert np.max(np.abs(got - ob[k])) <= 1, (k, got, ob[k])   # the box follows the content
        assert 0 <= ob[k, 0] and ob[k, 2] <= W - 1 and 0 <= ob[k, 1] and ob[k, 3] <= H - 1
        moved += int(np.any(ob[k] != boxes[k]))
    assert moved >= n - 4 and np.all(ob[-2:] == -1)


# ------------------------------------------------------------------------------ training smokes
def _rect_data(n_pos, n_neg, W, H, seed):
    rng = np.random.default_rng(seed)
    imgs = rng.integers(0, 256, (n_pos + n_neg, H, W, 3)).astype(np.uint8)
    boxes = -np.ones((n_pos + n_neg, 4), np.int64)
    for k in range(n_pos):
        w, h = rng.integers(14, 46), rng.integers(12, 40)
        u0, v0 = rng.integers(0, W - w + 1), rng.integers(0, H - h + 1)
        imgs[k, v0:v0 + h, u0:u0 + w] = rng.integers(0, 256, 3)
        boxes[k] = [u0, v0, u0 + w - 1, v0 + h - 1]
    return imgs, boxes


SMOKE_DET = dict(input_width=80, input_height=60, channels=[8, 16, 32, 32, 32], strides=[2, 2, 2, 2, 1],
                 epochs=30, batch_size=16, learning_rate=3e-3, lambda_box=10.0, seed=0)


def test_detector_training_smoke_beats_a_constant_box():
    pytest.importorskip("torch")
    from dnnism_drake.vision import calibration_training as ct

    imgs, boxes = _rect_data(200, 40, 80, 60, seed=0)
    res = ct.train_detector(imgs, boxes, ct.DetectorTrainingConfig(**SMOKE_DET))
    assert res.n_val == 72 and res.n_train == 168  # 30 % of 200 positives and of 40 negatives
    assert res.val_iou > 0.6, res.history[-1]
    assert res.val_iou > res.baseline_val_iou + 0.3
    assert res.val_fp_rate <= 0.25
    # the exported numpy net reproduces the validation IoU of the torch net on fresh images
    net = cn.YoloDetectorNet(res.arch, res.weights)
    t_imgs, t_boxes = _rect_data(30, 0, 80, 60, seed=9)
    det = cn.CnnRobotDetector(net, score_threshold=0.0)
    ious = [box_iou(d[:4], tuple(b)) for d, b in zip(det.detect_batch(t_imgs), t_boxes)]
    assert np.mean(ious) > 0.55


def test_detector_training_is_deterministic_for_a_seed():
    pytest.importorskip("torch")
    from dnnism_drake.vision import calibration_training as ct

    imgs, boxes = _rect_data(40, 8, 80, 60, seed=1)
    cfg = ct.DetectorTrainingConfig(**{**SMOKE_DET, "epochs": 2})
    a = ct.train_detector(imgs, boxes, cfg)
    b = ct.train_detector(imgs, boxes, cfg)
    c = ct.train_detector(imgs, boxes, ct.DetectorTrainingConfig(**{**SMOKE_DET, "epochs": 2, "seed": 1}))
    for k in a.weights:
        np.testing.assert_array_equal(a.weights[k], b.weights[k])
    assert any(not np.array_equal(a.weights[k], c.weights[k]) for k in a.weights)
    with pytest.raises(ConfigError, match="boxes\\[3\\]"):
        bad = boxes.copy()
        bad[3] = [10, 10, 90, 20]
        ct.train_detector(imgs, bad, cfg)
    with pytest.raises(ConfigError, match="60, 80, 3"):
        ct.train_detector(imgs[:, :50], boxes, cfg)


def _cda_pairs(n, s, seed):
    rng = np.random.default_rng(seed)
    tgt = np.zeros((n, s, s, 3), np.uint8)
    yy, xx = np.mgrid[:s, :s]
    for k in range(n):
        r = rng.uniform(4, s / 3)
        cx, cy = rng.uniform(r, s - r, 2)
        tgt[k][(xx - cx) ** 2 + (yy - cy) ** 2 <= r * r] = rng.integers(80, 256, 3)
    noise = rng.integers(0, 256, tgt.shape).astype(np.uint8)
    inp = np.where(tgt.any(axis=-1, keepdims=True), tgt, noise)
    return inp, tgt


def test_cda_training_smoke_beats_the_identity_copy(tmp_path):
    pytest.importorskip("torch")
    from dnnism_drake.vision import calibration_training as ct

    inp, tgt = _cda_pairs(240, 32, seed=0)
    cfg = ct.CdaTrainingConfig(crop_size=32, channels=[8, 16], latent_dim=16, epochs=8, batch_size=16,
                               learning_rate=3e-3)
    res = ct.train_cda(inp, tgt, cfg)
    assert res.n_val == 72
    assert res.val_loss < 0.5 * res.identity_val_loss, (res.val_loss, res.identity_val_loss)
    assert res.history[-1]["val_loss"] < res.history[0]["val_loss"]
    # export -> CdaEncoder: the numpy reconstruction has the reported validation loss level
    p = tmp_path / "cda.npz"
    ct.export_cda(p, res, command="pytest")
    enc = cn.CdaEncoder(p)
    assert enc.latent_dim == 16 and enc.net.metadata["command"] == "pytest"
    assert enc.net.metadata["config"]["latent_dim"] == 16
    rec = enc.net.reconstruct(inp[:40])
    assert np.mean((rec - tgt[:40] / 255.0) ** 2) < 0.6 * np.mean((inp[:40] / 255.0 - tgt[:40] / 255.0) ** 2)
    # determinism of the CDA training too
    res2 = ct.train_cda(inp[:60], tgt[:60], ct.CdaTrainingConfig(**{**cfg.__dict__, "epochs": 1}))
    res3 = ct.train_cda(inp[:60], tgt[:60], ct.CdaTrainingConfig(**{**cfg.__dict__, "epochs": 1}))
    for k in res2.weights:
        np.testing.assert_array_equal(res2.weights[k], res3.weights[k])


def test_training_configs_load_with_pydrake_yaml_and_validate():
    pytest.importorskip("torch")
    yaml = pytest.importorskip("pydrake.common.yaml")
    from dnnism_drake.vision import calibration_training as ct

    c = yaml.yaml_load_typed(schema=ct.DetectorTrainingConfig, data="epochs: 3\nchannels: [4, 8]\nstrides: [2, 2]\n")
    assert c.epochs == 3 and c.channels == [4, 8]
    c.validate()
    d = yaml.yaml_load_typed(schema=ct.CdaTrainingConfig, data="latent_dim: 7\n")
    assert d.latent_dim == 7 and d.validation_fraction == 0.3
    with pytest.raises(ConfigError, match="strides"):
        ct.DetectorTrainingConfig(channels=[4, 8], strides=[2]).validate()
    with pytest.raises(ConfigError, match="validation_fraction"):
        ct.CdaTrainingConfig(validation_fraction=1.0).validate()
