"""DRL sensor-fault estimator (Sec. 8.3.1) at run time: the numpy actor (8.14)-(8.16) against an
independent loop implementation, the .npz format, the flags (8.18), the correction (8.19) and the
Drake block.

The torch-equality check of issue 10 (numpy forward == SB3 ``actor.mu`` to 1e-6) needs torch and
lives with the training script."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.drl import DrlSensorFaultEstimator
from dnnism_drake.observers.drl_math import (
    ActorWeights,
    actor_forward,
    actor_observation,
    correct_positions,
    load_actor,
    save_actor,
    sensor_fault_flags,
)

SIZES = [10, 64, 64, 7]   # spec-ch7-8 §2.8: 10 -> 64 -> 64 -> 7


def reference_forward(layers, mean, std, low, high, s):
    """Written independently: scalar loops, math.tanh, torch's x W^T + b on a row vector."""
    x = [(s[i] - mean[i]) / std[i] for i in range(len(s))]
    for k, (W, b) in enumerate(layers):
        Wt = np.asarray(W).T                       # torch: Linear(x) = x @ W.T + b
        y = [sum(x[i] * Wt[i, j] for i in range(len(x))) + b[j] for j in range(Wt.shape[1])]
        x = [max(v, 0.0) for v in y] if k < len(layers) - 1 else [math.tanh(v) for v in y]
    return np.array([min(max(low[j] + (x[j] + 1.0) * (high[j] - low[j]) / 2.0, low[j]), high[j])
                     for j in range(len(x))])


def random_actor(seed=0, sizes=SIZES, scale=3.0):
    rng = np.random.default_rng(seed + 100)
    w = ActorWeights.random(sizes, seed=seed, scale=scale)
    w.obs_mean = rng.normal(0.0, 1.0, sizes[0])
    w.obs_std = rng.uniform(0.2, 2.0, sizes[0])
    w.action_low = rng.uniform(-0.5, -0.1, sizes[-1])
    w.action_high = w.action_low + rng.uniform(0.2, 0.8, sizes[-1])   # asymmetric bounds: a_mid != 0
    w.validate()
    return w


@pytest.mark.parametrize("sizes, obs_clip", [(SIZES, math.inf), ([10, 7], math.inf), ([5, 8, 6, 4, 3], math.inf),
                                             (SIZES, 1e3)])
def test_forward_equals_independent_implementation(sizes, obs_clip):
    """obs_clip = inf: the normalisation folded into layer 1; 1e3 (never reached): the explicit path."""
    w = random_actor(1, sizes)
    w.obs_clip = obs_clip
    w.validate()
    assert w._fused == (obs_clip == math.inf)
    rng = np.random.default_rng(2)
    for _ in range(5):
        s = rng.normal(0.0, 2.0, sizes[0])
        ref = reference_forward(w.layers, w.obs_mean, w.obs_std, w.action_low, w.action_high, s)
        np.testing.assert_allclose(actor_forward(w, s), ref, rtol=0, atol=1e-12)
    if sizes == SIZES:
        assert w.num_parameters == 10 * 64 + 64 + 64 * 64 + 64 + 64 * 7 + 7 == 5319


def test_forward_with_nontrivial_tanh_and_out_buffer():
    """Outputs strictly inside the bounds (tanh not saturated) and the out= path is the same."""
    w = random_actor(3, scale=0.3)
    s = np.random.default_rng(4).normal(size=10)
    a = actor_forward(w, s)
    assert np.all(a > w.action_low) and np.all(a < w.action_high)
    out = np.full(7, np.nan)
    assert actor_forward(w, s, out) is out
    np.testing.assert_array_equal(out, a)
    # the preallocated buffers keep no state: a second call with another s, then s again
    actor_forward(w, s + 1.0)
    np.testing.assert_array_equal(actor_forward(w, s), a)


def test_bounds_and_saturation():
    """Huge output pre-activations give exactly a_high / a_low (tanh = ±1, clip (8.16))."""
    w = random_actor(5, sizes=[10, 7])
    W, b = w.layers[0]
    w.layers[0] = (np.zeros_like(W), np.where(np.arange(7) % 2 == 0, 1e3, -1e3))
    # bounds where a_mid ± a_half rounds outside [a_low, a_high]: only the clip of (8.16) keeps them
    w.action_low = np.array([-0.35, -0.1, -0.7, -0.3, -0.7, 0.1, -0.35])
    w.action_high = np.array([0.2, 0.2, 0.3, 0.7, 0.9, 0.7, 0.35])
    w.validate()
    mid, half = 0.5 * (w.action_high + w.action_low), 0.5 * (w.action_high - w.action_low)
    assert np.all((mid + half > w.action_high)[[0, 2, 4]]) and np.all((mid - half < w.action_low)[[1, 3, 5]])
    a = actor_forward(w, np.zeros(10))
    np.testing.assert_array_equal(a, np.where(np.arange(7) % 2 == 0, w.action_high, w.action_low))
    # zero pre-activation gives the centre of the bounds
    w.layers[0] = (np.zeros_like(W), np.zeros(7))
    w.validate()
    np.testing.assert_allclose(actor_forward(w, np.ones(10)), 0.5 * (w.action_low + w.action_high), atol=1e-15)


def test_normalisation():
    """A single linear layer W = I-like: δ̂ = a_half tanh((s − mean)/std) with a_mid = 0."""
    n_obs, n_act = 3, 3
    mean, std = np.array([1.0, -2.0, 0.5]), np.array([0.5, 2.0, 4.0])
    w = ActorWeights([(np.eye(n_act), np.zeros(n_act))], mean, std, -0.35 * np.ones(3), 0.35 * np.ones(3))
    s = np.array([1.3, 0.0, -1.5])
    np.testing.assert_allclose(actor_forward(w, s), 0.35 * np.tanh((s - mean) / std), atol=1e-15)
    w2 = ActorWeights([(np.eye(3), np.zeros(3))], mean, std, -np.ones(3), np.ones(3), obs_clip=0.2)
    np.testing.assert_allclose(actor_forward(w2, s), np.tanh(np.clip((s - mean) / std, -0.2, 0.2)), atol=1e-15)
    assert n_obs == w.n_obs


def test_torch_layout_out_in():
    """W is (out, in): a 2-input, 1-output layer whose weight only reads input 1."""
    w = ActorWeights([(np.array([[0.0, 1.0]]), np.zeros(1))], np.zeros(2), np.ones(2), [-1.0], [1.0])
    assert actor_forward(w, np.array([5.0, 0.25]))[0] == pytest.approx(math.tanh(0.25), abs=1e-15)


def test_save_load_round_trip(tmp_path):
    w = random_actor(6)
    w.obs_clip = 10.0
    w.validate()
    path = tmp_path / "actor.npz"
    save_actor(path, w, seed=42, command="dnnism-drake run train-sensor-fault-agent", config="steps: 5000\n")
    with np.load(path, allow_pickle=False) as f:
        assert sorted(f.files) == sorted(["W0", "b0", "W1", "b1", "W2", "b2", "obs_mean", "obs_std", "action_low",
                                          "action_high", "obs_clip", "seed", "command", "config"])
        assert f["W0"].shape == (64, 10) and f["W2"].shape == (7, 64)   # torch layout (out, in)
    v = load_actor(path)
    assert v.sizes == SIZES and v.obs_clip == 10.0
    assert v.metadata == {"seed": "42", "command": "dnnism-drake run train-sensor-fault-agent",
                          "config": "steps: 5000\n"}
    for (Wa, ba), (Wb, bb) in zip(w.layers, v.layers):
        np.testing.assert_array_equal(Wa, Wb)
        np.testing.assert_array_equal(ba, bb)
    s = np.random.default_rng(7).normal(size=10)
    np.testing.assert_array_equal(actor_forward(v, s), actor_forward(w, s))


def _write(path, **arrays):
    np.savez(path, **arrays)
    return path


def _good_arrays():
    w = random_actor(8, sizes=[10, 4, 7])
    return dict(W0=w.layers[0][0], b0=w.layers[0][1], W1=w.layers[1][0], b1=w.layers[1][1], obs_mean=w.obs_mean,
                obs_std=w.obs_std, action_low=w.action_low, action_high=w.action_high)


@pytest.mark.parametrize("change, match", [
    (dict(drop="b1"), r"missing key 'b1'"),
    (dict(drop="W0"), r"missing key 'W0'"),
    (dict(drop="obs_std"), r"missing key 'obs_std'"),
    (dict(W1=np.zeros((7, 5))), r"W1 has shape \(7, 5\); expected \(7, 4\)"),
    (dict(b0=np.zeros(3)), r"b0 has shape \(3,\); expected \(4,\)"),
    (dict(W0=np.zeros(40)), r"W0 has shape \(40,\); expected a 2-D"),
    (dict(obs_mean=np.zeros(9)), r"obs_mean has shape \(9,\); expected \(10,\)"),
    (dict(action_high=np.zeros(6)), r"action_high has shape \(6,\); expected \(7,\)"),
    (dict(obs_std=np.r_[np.ones(9), 0.0]), r"obs_std=.* must have every entry > 0"),
    (dict(action_high=-np.ones(7)), r"action_low=.* must be < action_high"),
    (dict(W2=np.zeros((7, 7))), r"missing key 'b2'"),
    (dict(w0=np.zeros((4, 10))), r"unknown key 'w0'"),
    (dict(obs_clip=np.zeros(2)), r"obs_clip has shape \(2,\); expected \(\)"),
])
def test_bad_npz_raises_config_error_naming_key(tmp_path, change, match):
    arrays = _good_arrays()
    change = dict(change)
    arrays.pop(change.pop("drop", None), None)
    arrays.update(change)
    path = _write(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ConfigError, match=match):
        load_actor(path)
    assert load_actor(_write(tmp_path / "good.npz", **_good_arrays())).sizes == [10, 4, 7]


def test_missing_file_is_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_actor(tmp_path / "nope.npz")


def test_flags_and_correction_signs():
    """(8.18) strict outside [−0.026, 0.026] (the bounds themselves are healthy); (8.19) subtracts the
    estimate only on flagged joints."""
    low, high = np.full(7, -0.026), np.full(7, 0.026)
    dq = np.array([0.0, -0.0309, 0.026, -0.026, 0.1, 0.0259, -0.2])
    f = sensor_fault_flags(dq, low, high)
    np.testing.assert_array_equal(f, [0, 1, 0, 0, 1, 0, 1])
    q_true = np.linspace(-0.5, 0.7, 7)
    q_meas = q_true + dq                               # q̃ = q + δ_q, the estimate exact
    qc = correct_positions(q_meas, dq, f)
    np.testing.assert_allclose(qc[f == 1], q_true[f == 1], atol=1e-15)   # corrected back to q
    np.testing.assert_array_equal(qc[f == 0], q_meas[f == 0])            # untouched
    np.testing.assert_array_equal(actor_observation([1.0, 2.0, 3.0], q_meas), np.r_[1.0, 2.0, 3.0, q_meas])


def _diagram(weights, p_e, q_meas, **kwargs):
    b = DiagramBuilder()
    est = b.AddSystem(DrlSensorFaultEstimator(weights, **kwargs))
    b.Connect(b.AddSystem(ConstantVectorSource(p_e)).get_output_port(), est.GetInputPort("p_e"))
    b.Connect(b.AddSystem(ConstantVectorSource(q_meas)).get_output_port(), est.GetInputPort("q_meas"))
    diagram = b.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.01)
    ctx = est.GetMyContextFromRoot(sim.get_context())
    return est, {p: est.GetOutputPort(p).Eval(ctx) for p in ("delta_q_hat", "flags", "q_corrected")}


def test_leaf_system_in_diagram(tmp_path):
    w = random_actor(9)
    rng = np.random.default_rng(10)
    p_e, q_meas = rng.normal(size=3), rng.normal(size=7)
    path = tmp_path / "a.npz"
    save_actor(path, w)
    ref = reference_forward(w.layers, w.obs_mean, w.obs_std, w.action_low, w.action_high, np.r_[p_e, q_meas])
    mag = np.sort(np.abs(ref))
    thr = 0.5 * (mag[3] + mag[4])      # a threshold between the estimates: both branches of (8.19)
    est, out = _diagram(str(path), p_e, q_meas, thresholds_low=-thr, thresholds_high=[thr] * 7)
    np.testing.assert_allclose(out["delta_q_hat"], ref, atol=1e-12)
    flags = ((ref < -thr) | (ref > thr)).astype(float)
    assert 0 < flags.sum() < 7     # both branches of (8.19) exercised
    np.testing.assert_array_equal(out["flags"], flags)
    np.testing.assert_allclose(out["q_corrected"], q_meas - flags * ref, atol=1e-12)
    for i in range(3):
        for j in range(2):
            assert est.HasDirectFeedthrough(j, i)
    _, off = _diagram(w, p_e, q_meas, thresholds_low=-thr, thresholds_high=thr, enable_correction=False)
    np.testing.assert_array_equal(off["q_corrected"], q_meas)
    np.testing.assert_array_equal(off["flags"], flags)


def test_leaf_system_rejects_mismatched_actor():
    with pytest.raises(ConfigError, match=r"expected 3 \+ n = 10 inputs"):
        DrlSensorFaultEstimator(random_actor(0, sizes=[9, 8, 7]))
    with pytest.raises(ConfigError, match="thresholds_low"):
        DrlSensorFaultEstimator(random_actor(0), thresholds_low=[0.0] * 3)
    with pytest.raises(ConfigError, match="must be < thresholds_high"):
        DrlSensorFaultEstimator(random_actor(0), thresholds_low=0.1, thresholds_high=0.05)


def test_numerics_module_has_no_pydrake():
    import dnnism_drake.observers.drl_math as m

    assert "pydrake" not in open(m.__file__).read()
