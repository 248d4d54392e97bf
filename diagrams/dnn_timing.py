"""``dnn-timing``: deep (8 x 18) against shallow (1 x 64) weight updates, Sec. 5.4.1 / Fig. 5.2.

The dissertation times, in C++, one full update of the weights of Φ̂ (a vector v ∈ R^7) and
Ψ̂ (a matrix A ∈ R^{7x7}) from an input in R^15, for a deep design (k_Φ = k_Ψ = 8 hidden
layers of L = 18) and the width-equivalent shallow one (one hidden layer of L_s = 64, from
(5.66): L_s = (L/n)^{k-1} L = 64.5 for L = 18, k = 8, n = 15), and reports that "the sample
median computed for the DNNs is almost always half the one of the shallow counterparts".

One update here is the adaptation step of spec-ch5 §5.3 step 6 for one network:
θ <- R(θ + Ts proj_θ(Γ Λ^T s)) with the smooth projection (5.54) per block and the radial
re-projection R, for the cotangents of (5.45)-(5.49) in the known-f1 case, s = C2^T σ for Φ̂
and s = kron(u_n, C2^T σ) for Ψ̂ (C2 = I). Two implementations of Γ Λ^T s:

* ``explicit``: the dissertation's: the Jacobians Λ_j (5.26)/(5.37) formed explicitly
  (:meth:`Mlp.explicit_vjp`) and multiplied by a DENSE Γ_j = γ I of size
  (L_j L_{j+1})^2, the O(k L^4) computation Sec. 5.4.1 analyses;
* ``backprop``: the forward pass plus the vector-Jacobian product of
  :class:`MlpWorkspace` and a scalar γ (spec-ch5 §2.13, (I2)), what the controllers use.

The four (design, implementation) pairs are timed round-robin, one update of Φ̂ and one of
Ψ̂ each per round, with the order rotated every round, so that the load of a shared machine
falls on all of them alike. Times are wall-clock (``time.perf_counter_ns``), as the
dissertation's ``std::chrono::high_resolution_clock``.

metrics.json: ``median_us_{deep,shallow}_{explicit,backprop}`` (Φ̂ + Ψ̂ per round), the
per-network medians, the deep/shallow ratios and the 5/25/50/75/95 percentiles.
"""


import dataclasses
import math
import time

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment
from dnnism_drake.networks import BallProjection, Mlp, MlpWorkspace

_PCTS = (5, 25, 50, 75, 95)


@dataclasses.dataclass
class DnnTimingConfig:
    """Configuration of the timing study (spec-ch5 §3.5).

    Attributes:
        duration: controller time whose updates are timed [s]: duration/period updates of
            each network per design and implementation (default 0.1 s = 1000 rounds). The
            dissertation does not give its sample size [NOT REPORTED].
        period: Ts of the Euler step [s] (1e-4, the §5.5.2 sampling period).
        n_in: input size. Default 15: OCR "R'®" [UNSURE]; 15 is the value for which (5.66)
            gives the dissertation's L_s = 64.
        n_v: size of v = Φ̂(x). Default 7: OCR "R”" [UNSURE] (the Panda's m).
        m: A = vec^-1 Ψ̂(x) is m x m. Default 7: OCR "R™%7" [UNSURE].
        deep_layers: k of the deep design (8).
        deep_width: L of the deep design (18), counted as activations plus the bias unit
            as everywhere in this project (L_j = 19 in thesis notation) [UNSURE, spec-ch5 §2.4].
        shallow_width: L_s of the shallow design (64).
        gamma_phi: γ of Γ_Φ = γ I (50, the Panda value of §5.5.2; the timing test does not
            give one [NOT REPORTED] and it does not change the cost).
        gamma_psi: γ of Γ_Ψ = γ I (250, as above).
        activation: ``tanh`` (as in every other experiment [NOT REPORTED]).
        weight_std: std of the N(0, std²) initial weights (0.1, as elsewhere [NOT REPORTED]).
        projection_radius_factor: V̄ = max(10, factor ||θ_b(t0)||) per block, α = 0.1 V̄
            (spec-ch5 §2.8 default; the projection is in the timed step, in both forms).
        warmup: untimed rounds before the timed ones (20: first calls allocate memory).
        seed: seed of the weights and of the random (x, σ, u_n) of each round.
    """

    duration: float = 0.1
    period: float = 1e-4
    n_in: int = 15
    n_v: int = 7
    m: int = 7
    deep_layers: int = 8
    deep_width: int = 18
    shallow_width: int = 64
    gamma_phi: float = 50.0
    gamma_psi: float = 250.0
    activation: str = "tanh"
    weight_std: float = 0.1
    projection_radius_factor: float = 5.0
    warmup: int = 20
    seed: int = 0

    def validate(self) -> None:
        name = "DnnTimingConfig"
        for f in ("n_in", "n_v", "m", "deep_layers", "deep_width", "shallow_width"):
            v = getattr(self, f)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name}.{f}={v!r} must be an integer >= 1")
        for f in ("period", "gamma_phi", "gamma_psi", "weight_std", "projection_radius_factor"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name}.{f}={v!r} must be finite and > 0")
        if not isinstance(self.warmup, int) or self.warmup < 0:
            raise ConfigError(f"{name}.warmup={self.warmup!r} must be an integer >= 0")
        if self.activation not in ("tanh", "sigmoid"):
            raise ConfigError(f"{name}.activation={self.activation!r}; allowed: ('tanh', 'sigmoid')")
        if self.num_rounds < 1:
            raise ConfigError(f"{name}: duration={self.duration!r} / period={self.period!r} "
                              f"gives {self.num_rounds} timed updates; need >= 1")

    @property
    def num_rounds(self) -> int:
        return int(round(self.duration / self.period))


class _Updater:
    """One network, one implementation: the timed update θ <- R(θ + Ts proj(Γ Λ^T s))."""

    def __init__(self, net: Mlp, theta0, gamma: float, period: float, radius_factor: float,
                 explicit: bool):
        self.net = net
        self.theta = np.array(theta0, dtype=float)
        self.gamma = float(gamma)
        self.period = float(period)
        blocks = net.projection_blocks()
        bounds = [max(10.0, radius_factor * float(np.linalg.norm(self.theta[b]))) for b in blocks]
        self.proj = BallProjection(blocks, bounds, [0.1 * v for v in bounds])
        self.explicit = explicit
        if explicit:
            sizes = [net.layer_slice(j).stop - net.layer_slice(j).start for j in range(net.k + 1)]
            self.gamma_dense = [self.gamma * np.eye(s) for s in sizes]
        else:
            self.ws = MlpWorkspace(net)
            self.rate = np.empty(net.num_params)

    def step(self, x, s) -> None:
        if self.explicit:
            rate = self.net.explicit_vjp(self.theta, x, s, self.gamma_dense)
        else:
            ws = self.ws
            ws.theta[:] = self.theta
            ws.forward(x)
            ws.vjp(s)
            rate = self.rate
            np.multiply(ws.grad, self.gamma, out=rate)
        self.proj.project_rate(self.theta, rate)
        self.theta += self.period * rate
        self.proj.reproject(self.theta)


def make_networks(config: DnnTimingConfig):
    """Returns {design: (Φ̂ Mlp, Ψ̂ Mlp)} for ``deep`` and ``shallow``."""
    act = config.activation
    m = config.m
    designs = {"deep": (config.deep_width,) * config.deep_layers, "shallow": (config.shallow_width,)}
    return {d: (Mlp(config.n_in, h, config.n_v, activation=act),
                Mlp(config.n_in, h, m * m, heads=(m,) * m, activation=act))
            for d, h in designs.items()}


def time_updates(config: DnnTimingConfig, progress: bool = False) -> dict:
    """Runs the round-robin timing; returns {(design, impl, net): array of µs}."""
    rng = np.random.default_rng(config.seed)
    nets = make_networks(config)
    updaters = {}
    for design, (phi, psi) in nets.items():
        th_phi = phi.init_params(rng, std=config.weight_std)
        th_psi = psi.init_params(rng, std=config.weight_std, output_bias=np.eye(config.m).reshape(-1, order="F"))
        for impl in ("explicit", "backprop"):
            ex = impl == "explicit"
            updaters[(design, impl, "phi")] = _Updater(phi, th_phi, config.gamma_phi, config.period,
                                                       config.projection_radius_factor, ex)
            updaters[(design, impl, "psi")] = _Updater(psi, th_psi, config.gamma_psi, config.period,
                                                       config.projection_radius_factor, ex)
    n_total = config.warmup + config.num_rounds
    xs = rng.normal(0.0, 1.0, (n_total, config.n_in))
    sig = rng.normal(0.0, 1e-3, (n_total, config.m))     # C2^T σ with C2 = I, a practical band
    un = rng.normal(0.0, 2.0, (n_total, config.m))       # ||u_n|| of a few Nm, as on the Panda
    s_phi = sig[:, : config.n_v] if config.n_v <= config.m else rng.normal(0.0, 1e-3, (n_total, config.n_v))
    s_psi = np.stack([np.kron(un[i], sig[i]) for i in range(n_total)])
    keys = list(updaters)
    times = {k: np.empty(config.num_rounds) for k in keys}
    clock = time.perf_counter_ns
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=n_total, desc="dnn-timing", unit="round", file=sys.stderr, mininterval=0.5)
    for i in range(n_total):
        r = i % len(keys)
        for k in keys[r:] + keys[:r]:
            s = s_phi[i] if k[2] == "phi" else s_psi[i]
            u = updaters[k]
            t0 = clock()
            u.step(xs[i], s)
            dt = clock() - t0
            if i >= config.warmup:
                times[k][i - config.warmup] = dt * 1e-3
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    for k, u in updaters.items():
        if not np.all(np.isfinite(u.theta)):
            raise RuntimeError(f"dnn-timing: non-finite weights in {k}")
    return times, nets


def _boxplot(ax, data, labels, title):
    ax.boxplot(data, orientation="horizontal", whis=(5, 95), showfliers=True, tick_labels=labels,
               medianprops=dict(color="red", linewidth=1.5),
               flierprops=dict(marker="+", markeredgecolor="red", markersize=3, alpha=0.4))
    ax.set_xscale("log")
    ax.set_xlabel("update time [µs]")
    ax.set_title(title)
    ax.grid(True, which="both", axis="x", alpha=0.3)


def run(config: DnnTimingConfig, results, progress: bool = True) -> dict:
    """Times the updates, saves the samples and the Fig. 5.2 box plots; returns the metrics."""
    from dnnism_drake.analysis.plots import figure_grid

    t_start = time.perf_counter()
    times, nets = time_updates(config, progress)
    both = {(d, i): times[(d, i, "phi")] + times[(d, i, "psi")]
            for d in ("deep", "shallow") for i in ("explicit", "backprop")}
    metrics: dict = {}
    for impl in ("explicit", "backprop"):
        for d in ("deep", "shallow"):
            metrics[f"median_us_{d}_{impl}"] = float(np.median(both[(d, impl)]))
    for impl in ("explicit", "backprop"):
        for net in ("phi", "psi"):
            for d in ("deep", "shallow"):
                metrics[f"median_us_{net}_{d}_{impl}"] = float(np.median(times[(d, impl, net)]))
    for impl in ("explicit", "backprop"):
        metrics[f"ratio_deep_over_shallow_{impl}"] = (metrics[f"median_us_deep_{impl}"]
                                                      / metrics[f"median_us_shallow_{impl}"])
        for net in ("phi", "psi"):
            metrics[f"ratio_deep_over_shallow_{net}_{impl}"] = (
                metrics[f"median_us_{net}_deep_{impl}"] / metrics[f"median_us_{net}_shallow_{impl}"])
    metrics["deep_faster_explicit"] = metrics["median_us_deep_explicit"] < metrics["median_us_shallow_explicit"]
    metrics["num_rounds"] = config.num_rounds
    metrics["num_params"] = {f"{net}_{d}": nets[d][j].num_params
                             for d in ("deep", "shallow") for j, net in enumerate(("phi", "psi"))}
    rows = []
    for (d, impl, net), v in times.items():
        p = np.percentile(v, _PCTS)
        rows.append({"net": net, "design": d, "impl": impl,
                     **{f"p{q}_us": float(x) for q, x in zip(_PCTS, p)}})
    metrics["percentiles"] = rows

    results.save_timeseries("update_times_us", **{f"{net}_{d}_{impl}": v for (d, impl, net), v in times.items()})

    fig, axes = figure_grid(2, 1, sharex=False, width=7.5, row_height=2.6,
                            title="Fig. 5.2: full weight-update time (box 25-75 %, whiskers 5-95 %, red = median)")
    for ax, net, title in zip(axes, ("phi", "psi"), ("(a) Φ̂ (v ∈ R^7)", "(b) Ψ̂ (A ∈ R^{7x7})")):
        keys = [("deep", "explicit"), ("shallow", "explicit"), ("deep", "backprop"), ("shallow", "backprop")]
        labels = [f"{d} {'8x18' if d == 'deep' else '1x64'}\n{impl}" for d, impl in keys]
        _boxplot(ax, [times[(d, impl, net)] for d, impl in keys], labels, title)
    results.save_figure(fig, "fig5_2_update_times")
    metrics["wall_time_s"] = time.perf_counter() - t_start
    return metrics


EXPERIMENT = Experiment(
    name="dnn-timing",
    summary="§5.4.1 / Fig. 5.2: update time of deep 8x18 vs shallow 1x64 nets, explicit Λ vs backprop",
    config_type=DnnTimingConfig,
    run=run,
)
