"""Run-time numerics of the DRL sensor-fault estimator of Sec. 8.3.1 (Alg. 3), pure numpy.

A trained, memoryless TD3 actor maps the observation (8.14) s = [p_e; q̃] ∈ R^(3+n) (the
fault-free end-effector position and the measured, possibly faulty, joint positions) to the
sensor-fault estimate (8.15) δ̂_q ∈ R^n, inside the bounds (8.16). Per joint, the flags (8.18)
and the correction (8.19) follow:

    s̄    = (s − mean) / std                                   (observation normalisation)
    h_1  = relu(W_1 s̄ + b_1),  ...,  h_(L−1) = relu(W_(L−1) h_(L−2) + b_(L−1))
    δ̂_q  = clip(a_mid + a_half · tanh(W_L h_(L−1) + b_L), a_low, a_high)          (8.15)-(8.16)
    f_s,i = 0 if Λ_low,i ≤ δ̂_q,i ≤ Λ_high,i, else 1                                  (8.18)
    q_c,i = q̃_i − δ̂_q,i if f_s,i = 1, else q̃_i,  i.e.  q_c = q̃ − f_s ⊙ δ̂_q          (8.19)

with a_mid = (a_high + a_low)/2, a_half = (a_high − a_low)/2.

Weight convention (the layout of torch / stable-baselines3): SB3's TD3 actor is
``mu = Sequential(Linear, ReLU, Linear, ReLU, Linear, Tanh)`` and ``Linear(x) = x Wᵀ + b`` with
``weight`` of shape (out, in). W_k is stored exactly as torch's ``weight`` (shape (out, in)) and
the forward pass computes W_k @ x + b_k, so an export is ``W_k = linear.weight.numpy()`` with no
transpose. SB3 works in the normalised action space [−1, 1] and maps it to the environment's
Box(low, high) by low + (a + 1)(high − low)/2 = a_mid + a_half·a, which is the line above.

``.npz`` layout (:func:`save_actor` / :func:`load_actor`):

* ``W0`` ... ``W{L-1}``, shape (out_k, in_k): the layer weights in torch layout; in_0 = n_obs,
  out_(L-1) = n_act, in_k = out_(k-1);
* ``b0`` ... ``b{L-1}``, shape (out_k,): the layer biases;
* ``obs_mean``, ``obs_std``, shape (n_obs,): the observation normalisation (std > 0; from SB3's
  VecNormalize use sqrt(var + epsilon));
* ``action_low``, ``action_high``, shape (n_act,): a_low < a_high of (8.16);
* ``obs_clip``, shape () (optional): s̄ is clipped to ±obs_clip (VecNormalize ``clip_obs``);
  inf (no clip) when absent;
* any other key, a 0-d string (optional): metadata, e.g. ``seed``, ``command``, ``config``.

Every hidden layer is followed by ReLU and the output layer by tanh (spec-ch7-8 §2.8: the hidden
activation is [UNSURE: not stated] → ReLU, the TD3 default). The spec's actor is 10 → 64 → 64 → 7
(5319 weights and biases); any number of hidden layers and sizes load.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.sosm_math import threshold_flags

#: The committed TD3 actor of the Panda (10 → 64 → 64 → 7, trained on the FE test motion by
#: ``train-sensor-fault-agent``; the command, seed and config are in its metadata and in
#: ``data/README.md``).
DEFAULT_ACTOR = Path(__file__).resolve().parent / "data" / "drl_sensor_fault_actor.npz"

RESERVED_KEYS = ("obs_mean", "obs_std", "action_low", "action_high", "obs_clip")
_LAYER_KEY = re.compile(r"^([Wb])(\d+)$")


@dataclasses.dataclass(eq=False)
class ActorWeights:
    """A trained actor: MLP layers, observation normalisation, action bounds and metadata.

    Attributes:
        layers: [(W_1, b_1), ..., (W_L, b_L)], W_k of shape (out_k, in_k) (torch layout, the
            forward pass is W_k @ x + b_k), b_k of shape (out_k,). ReLU after every layer but the
            last, tanh after the last.
        obs_mean: the observation mean (n_obs,).
        obs_std: the observation std (n_obs,), every entry > 0.
        action_low: a_low of (8.16) (n_act,).
        action_high: a_high of (8.16) (n_act,), every entry > action_low.
        obs_clip: s̄ is clipped to [−obs_clip, obs_clip] (> 0; inf = no clip, the default).
        metadata: free strings (``seed``, ``command``, ``config``, ...) kept with the file.

    Raises:
        ConfigError: on any missing or mis-shaped entry (the message names it and the shape
            expected). The arrays are converted to float64 and validated on construction.

    Call :meth:`validate` again after changing a field in place: it also rebuilds the
    preallocated buffers (and the [W_k b_k] matrices) that :func:`actor_forward` uses.
    """

    layers: list
    obs_mean: np.ndarray
    obs_std: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    obs_clip: float = float("inf")
    metadata: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    def validate(self, where: str = "ActorWeights") -> None:
        """Checks shapes, finiteness, std > 0 and low < high (and converts to float64)."""
        if not isinstance(self.layers, (list, tuple)) or len(self.layers) == 0:
            raise ConfigError(f"{where}: layers={self.layers!r} must be a non-empty list of (W, b) pairs")
        layers = []
        n_in = None
        for k, pair in enumerate(self.layers):
            if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                raise ConfigError(f"{where}: layers[{k}] must be a (W{k}, b{k}) pair, got {type(pair).__name__}")
            W = _array(where, f"W{k}", pair[0])
            if W.ndim != 2:
                raise ConfigError(f"{where}: W{k} has shape {W.shape}; expected a 2-D (out, in) matrix")
            if n_in is not None and W.shape[1] != n_in:
                raise ConfigError(f"{where}: W{k} has shape {W.shape}; expected ({W.shape[0]}, {n_in}) "
                                  f"(in = the size of layer {k - 1}'s output)")
            b = _array(where, f"b{k}", pair[1])
            if b.shape != (W.shape[0],):
                raise ConfigError(f"{where}: b{k} has shape {b.shape}; expected ({W.shape[0]},)")
            layers.append((W, b))
            n_in = W.shape[0]
        self.layers = layers
        n_obs, n_act = layers[0][0].shape[1], layers[-1][0].shape[0]
        self.obs_mean = _vector(where, "obs_mean", self.obs_mean, n_obs)
        self.obs_std = _vector(where, "obs_std", self.obs_std, n_obs)
        if np.any(self.obs_std <= 0.0):
            raise ConfigError(f"{where}: obs_std={self.obs_std.tolist()!r} must have every entry > 0")
        self.action_low = _vector(where, "action_low", self.action_low, n_act)
        self.action_high = _vector(where, "action_high", self.action_high, n_act)
        if np.any(self.action_low >= self.action_high):
            raise ConfigError(f"{where}: action_low={self.action_low.tolist()!r} must be < action_high="
                              f"{self.action_high.tolist()!r} entry by entry")
        try:
            clip = float(self.obs_clip)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: obs_clip={self.obs_clip!r} must be a number > 0 (inf = no clip)") from None
        if not clip > 0.0:
            raise ConfigError(f"{where}: obs_clip={self.obs_clip!r} must be > 0 (inf = no clip)")
        self.obs_clip = clip
        self.metadata = {str(k): str(v) for k, v in dict(self.metadata).items()}
        # Preallocated scratch of the forward pass (overwritten at every call; no state).
        self._inv_std = 1.0 / self.obs_std
        self._a_mid = 0.5 * (self.action_high + self.action_low)
        self._a_half = 0.5 * (self.action_high - self.action_low)
        # Layer k reads the vector [x_k; 1] and computes [W_k b_k] @ [x_k; 1] = W_k x_k + b_k with one
        # dot (no separate bias add); its output is written into the head of the next [x_(k+1); 1].
        self._aug = [np.ascontiguousarray(np.hstack([W, b[:, None]])) for W, b in layers]
        self._fused = self.obs_clip == np.inf
        if self._fused:   # no clip: fold s̄ = (s − mean)/std into layer 1,
            # W_1 s̄ + b_1 = (W_1 diag(1/std)) s + (b_1 − W_1 diag(1/std) mean)
            W1s = layers[0][0] * self._inv_std
            self._aug[0] = np.ascontiguousarray(np.hstack([W1s, (layers[0][1] - W1s @ self.obs_mean)[:, None]]))
        self._ext = [np.ones(W.shape[1] + 1) for W, _ in layers] + [np.ones(n_act + 1)]
        self._head = [e[:-1] for e in self._ext]
        self._zeros = [np.zeros(W.shape[0]) for W, _ in layers]

    @property
    def n_obs(self) -> int:
        return self.layers[0][0].shape[1]

    @property
    def n_act(self) -> int:
        return self.layers[-1][0].shape[0]

    @property
    def sizes(self) -> list[int]:
        """[n_obs, hidden_1, ..., n_act] (the spec's actor: [10, 64, 64, 7])."""
        return [self.n_obs] + [W.shape[0] for W, _ in self.layers]

    @property
    def num_parameters(self) -> int:
        """Weights and biases of the MLP (10 → 64 → 64 → 7: 5319)."""
        return int(sum(W.size + b.size for W, b in self.layers))

    @classmethod
    def random(cls, sizes, *, seed: int = 0, bound: float = 0.35, scale: float = 1.0) -> "ActorWeights":
        """Random weights (torch's default U(±1/sqrt(in)) times ``scale``), zero mean, unit std,
        bounds ±``bound``: for tests and timing, not a trained actor."""
        rng = np.random.default_rng(seed)
        layers = []
        for n_in, n_out in zip(sizes[:-1], sizes[1:]):
            lim = scale / np.sqrt(n_in)
            layers.append((rng.uniform(-lim, lim, (n_out, n_in)), rng.uniform(-lim, lim, n_out)))
        return cls(layers, np.zeros(sizes[0]), np.ones(sizes[0]), np.full(sizes[-1], -bound),
                   np.full(sizes[-1], bound), metadata={"seed": str(seed), "command": "ActorWeights.random"})


def _array(where, name, data) -> np.ndarray:
    try:
        a = np.array(data, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {name} must be a numeric array, got {type(data).__name__}") from None
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: {name} has non-finite entries")
    return a


def _vector(where, name, data, size) -> np.ndarray:
    a = _array(where, name, data)
    if a.shape != (size,):
        raise ConfigError(f"{where}: {name} has shape {a.shape}; expected ({size},)")
    return a


def save_actor(path, weights: ActorWeights, **metadata) -> None:
    """Writes ``weights`` to an ``.npz`` (the key layout of the module docstring).

    ``metadata`` (e.g. ``seed=0, command="dnnism-drake run train-sensor-fault-agent ...",
    config=yaml_text``) is merged over ``weights.metadata`` and stored as 0-d strings.
    """
    arrays = {}
    for k, (W, b) in enumerate(weights.layers):
        arrays[f"W{k}"], arrays[f"b{k}"] = W, b
    arrays.update(obs_mean=weights.obs_mean, obs_std=weights.obs_std, action_low=weights.action_low,
                  action_high=weights.action_high, obs_clip=np.array(weights.obs_clip))
    meta = dict(weights.metadata)
    meta.update({str(k): str(v) for k, v in metadata.items()})
    for key, value in meta.items():
        if key in arrays or key in RESERVED_KEYS or _LAYER_KEY.match(key):
            raise ConfigError(f"save_actor: metadata key {key!r} clashes with a weight key")
        arrays[key] = np.array(value)
    np.savez(path, **arrays)


def load_actor(path) -> ActorWeights:
    """Reads an actor ``.npz`` (keys in the module docstring) without pickle.

    Raises:
        ConfigError: naming the file and the key: a missing ``W{k}``/``b{k}`` or normalisation /
            bounds key, a gap in the layer numbers, a wrong shape (with the shape expected), or an
            unknown key that is not a string.
    """
    where = f"load_actor({str(path)!r})"
    if isinstance(path, (str, os.PathLike)):
        p = Path(path)
        if p.is_dir():
            raise ConfigError(f"{where}: the path is a folder; expected an actor .npz file")
        if p.is_file():
            with open(p, "rb") as fh:
                head = fh.read(4)
            if head != b"PK\x03\x04":   # every .npz is a zip archive; np.load would try to unpickle anything else
                raise ConfigError(f"{where}: not a .npz archive (the file does not start with the zip signature); "
                                  "expected an actor written by numpy.savez")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{where}: cannot read the file as .npz ({e})") from None
    with data:
        files = {key: data[key] for key in data.files}
    Ws, bs, meta = {}, {}, {}
    for key, value in files.items():
        m = _LAYER_KEY.match(key)
        if m:
            (Ws if m.group(1) == "W" else bs)[int(m.group(2))] = value
        elif key in RESERVED_KEYS:
            continue
        elif value.ndim == 0 and value.dtype.kind in "US":
            meta[key] = str(value)
        else:
            raise ConfigError(f"{where}: unknown key {key!r} (shape {value.shape}, dtype {value.dtype}); allowed: "
                              f"W0, b0, ..., {', '.join(RESERVED_KEYS)} and 0-d metadata strings")
    if not Ws:
        raise ConfigError(f"{where}: missing key 'W0' (the first layer's (out, in) weight matrix)")
    n_layers = max(max(Ws), max(bs, default=-1)) + 1
    for k in range(n_layers):
        for name, d in (("W", Ws), ("b", bs)):
            if k not in d:
                raise ConfigError(f"{where}: missing key '{name}{k}' (layers are W0, b0, ..., "
                                  f"W{n_layers - 1}, b{n_layers - 1})")
    for key in RESERVED_KEYS[:4]:
        if key not in files:
            raise ConfigError(f"{where}: missing key {key!r}")
    clip = files.get("obs_clip", np.array(np.inf))
    if clip.shape != ():
        raise ConfigError(f"{where}: obs_clip has shape {clip.shape}; expected () (a scalar)")
    return ActorWeights([(Ws[k], bs[k]) for k in range(n_layers)], files["obs_mean"], files["obs_std"],
                        files["action_low"], files["action_high"], obs_clip=float(clip), metadata=meta)


def actor_observation(p_e, q_meas, out=None) -> np.ndarray:
    """The observation (8.14) s = [p_e; q̃] (3 + n)."""
    p_e, q_meas = np.asarray(p_e, dtype=float), np.asarray(q_meas, dtype=float)
    if out is None:
        out = np.empty(p_e.size + q_meas.size)
    out[:p_e.size] = p_e
    out[p_e.size:] = q_meas
    return out


def actor_forward(weights: ActorWeights, obs, out=None) -> np.ndarray:
    """δ̂_q = clip(a_mid + a_half·tanh(W_L relu(... relu(W_1 s̄ + b_1) ...) + b_L), a_low, a_high),
    s̄ = clip((s − mean)/std, ±obs_clip)  ((8.15)-(8.16); torch layout, W @ x + b).

    Uses the preallocated buffers of ``weights`` (no allocation but the result; pass ``out``
    (n_act,) to avoid that too). ``obs`` has shape (n_obs,).
    """
    w = weights
    x = w._head[0]
    if w._fused:                                   # normalisation folded into [W_1 b_1] (validate)
        np.copyto(x, obs)
    else:
        np.subtract(obs, w.obs_mean, out=x)
        np.multiply(x, w._inv_std, out=x)
        np.clip(x, -w.obs_clip, w.obs_clip, out=x)
    last = len(w.layers) - 1
    for k in range(last + 1):
        h = w._head[k + 1]
        np.dot(w._aug[k], w._ext[k], out=h)        # W_k x + b_k
        if k < last:
            np.maximum(h, w._zeros[k], out=h)      # ReLU
        else:
            np.tanh(h, out=h)
    if out is None:
        out = np.empty(w.n_act)
    np.multiply(h, w._a_half, out=out)
    np.add(out, w._a_mid, out=out)
    np.minimum(out, w.action_high, out=out)          # clip to (8.16): a no-op up to rounding after tanh
    np.maximum(out, w.action_low, out=out)
    return out


def sensor_fault_flags(delta_q_hat, low, high) -> np.ndarray:
    """The sensor-fault flags (8.18): 0 inside [Λ_s,low, Λ_s,high], 1 outside (the law of
    :func:`~dnnism_drake.observers.sosm_math.threshold_flags`, shared with (8.29))."""
    return threshold_flags(delta_q_hat, low, high)


def correct_positions(q_meas, delta_q_hat, flags, out=None) -> np.ndarray:
    """The correction (8.19): q_c = q̃ − f_s ⊙ δ̂_q (q̃ − δ̂_q on flagged joints, q̃ elsewhere)."""
    q_meas, delta_q_hat, flags = (np.asarray(a, dtype=float) for a in (q_meas, delta_q_hat, flags))
    if out is None:
        out = np.empty(q_meas.shape)
    np.multiply(flags, delta_q_hat, out=out)
    np.subtract(q_meas, out, out=out)
    return out
