"""``panda-robustness``: robustness maps of the Panda DNN-ISM and its baselines (beyond the thesis).

§5.5.2 shows one run. This experiment sweeps (:func:`dnnism_drake.experiments.sweep.run_sweep`)
the ``panda-tracking`` cell over an unknown payload at the flange (``payload_masses``, 0-3 kg)
x the scale of the matched disturbance h(t) (``disturbance_scales``, 0.5-3x), for

* ``dnn_ism``: the §5.5.2 DNN-ISM, ``seeds`` seeds of its initial weights at every point;
* ``ism_nominal``: the model-based ISM fed the nominal model (no payload);
* ``computed_torque``: Drake's IDC on the nominal model, the same nominal error dynamics.

The last two have no random parts, so they run once per point (seed 0).

A cell *fails* when it diverges (NaN, ||q − q*|| > π), or when max ||q − q*|| over
[``window_start``, end] exceeds ``fail_max_q_err`` (1e-2 rad: A3's tracking bound of §5.5.2).

Outputs: ``robustness_maps.png`` (heatmaps of the median RMS tracking error and the median
max ||σ|| per point, one column per controller, failing points crossed with their failing
fraction of seeds), ``sweeps/<controller>/results.csv`` (every cell), and in metrics.json per
controller: ``n_cells``, ``n_failed``, ``failed_points`` (the (payload, scale) points where at
least one seed fails), ``n_sigma_above_bound`` and ``sigma_above_bound_points`` (max ||σ|| in
the window above ``sigma_bound``: the sliding accuracy of A3 lost, the tracking not necessarily), ``first_failing_payload`` (per scale: the smallest failing payload,
None if none), the worst and median RMS tracking error and max ||σ||, and the maps.
"""

import dataclasses

import numpy as np

from dnnism_drake.analysis.sweep_maps import fail_map, failure_frontier, grid_map, plot_heatmap, row_within
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.experiments.sweep import SweepRunConfig

KINDS = ("dnn_ism", "ism_nominal", "computed_torque")
X, Y = "payload_mass", "disturbance.scale"
LABELS = {"dnn_ism": "DNN-ISM (no model)", "ism_nominal": "ISM, nominal model", "computed_torque": "computed torque"}


@dataclasses.dataclass
class PandaRobustnessConfig:
    """Configuration of ``panda-robustness``.

    Attributes:
        duration: simulated time of every cell [s] (15, as §5.5.2).
        payload_masses: the unknown payloads [kg] (0, 1, 2, 3: up to 3 kg, the Panda's rated
            payload).
        disturbance_scales: the factors on h(t) (0.5, 1, 2, 3).
        seeds: seeds of the DNN-ISM's initial weights per point (5; seeds 0 .. 4).
        controllers: which of ``dnn_ism``, ``ism_nominal``, ``computed_torque`` to sweep.
        window_start: start of the error window [s] (5: A3's).
        fail_max_q_err: a cell fails above this max ||q − q*|| in the window [rad] (1e-2:
            A3's bound).
        sigma_bound: the sliding-mode figure reported beside the failures: the points where
            max ||σ|| in the window exceeds it (5e-3: A3's bound on ||σ|| after 2 s); not a
            failure (the tracking may still hold), a loss of the §5.5.2 sliding accuracy.
        sweep: where and how the sweeps run (backend, workers, Ray address, folder, the files
            each cell keeps: :class:`~dnnism_drake.experiments.sweep.SweepRunConfig`).
    """

    duration: float = 15.0
    payload_masses: list[float] = dataclasses.field(default_factory=lambda: [0.0, 1.0, 2.0, 3.0])
    disturbance_scales: list[float] = dataclasses.field(default_factory=lambda: [0.5, 1.0, 2.0, 3.0])
    seeds: int = 5
    controllers: list[str] = dataclasses.field(default_factory=lambda: list(KINDS))
    window_start: float = 5.0
    fail_max_q_err: float = 1e-2
    sigma_bound: float = 5e-3
    sweep: SweepRunConfig = dataclasses.field(default_factory=SweepRunConfig)

    def validate(self) -> None:
        w = "PandaRobustnessConfig"
        for name in ("payload_masses", "disturbance_scales"):
            vals = getattr(self, name)
            if not vals or any(not (v >= 0) for v in vals) or len(set(vals)) != len(vals):
                raise ConfigError(f"{w}.{name}={vals!r} must be a non-empty list of distinct values >= 0")
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise ConfigError(f"{w}.seeds={self.seeds!r} must be an integer >= 1")
        if not self.controllers or any(k not in KINDS for k in self.controllers):
            raise ConfigError(f"{w}.controllers={self.controllers!r}; allowed: a non-empty list of {', '.join(KINDS)}")
        if not (self.fail_max_q_err > 0):
            raise ConfigError(f"{w}.fail_max_q_err={self.fail_max_q_err!r} must be > 0 rad")
        if not (self.sigma_bound > 0):
            raise ConfigError(f"{w}.sigma_bound={self.sigma_bound!r} must be > 0")
        if not (0 <= self.window_start < self.duration):
            raise ConfigError(f"{w}.window_start={self.window_start!r} must be in [0, duration)")


def cell_failed(row: dict, fail_max_q_err: float) -> bool:
    """The failure criterion of a cell: not ok (failed, diverged), or the error bound exceeded."""
    return not row_within(row, {"max_q_err": fail_max_q_err})


def _sigma_above(row: dict, bound: float) -> bool:
    try:
        return float(row.get("max_norm_sigma")) > bound
    except (TypeError, ValueError):
        return False


def summarize_sweep(rows: list[dict], fail_max_q_err: float, sigma_bound: float = 5e-3) -> dict:
    """The per-controller summary of ``metrics.json`` from the rows of one sweep."""
    failed = lambda r: cell_failed(r, fail_max_q_err)  # noqa: E731
    xs, ys, F = fail_map(rows, X, Y, failed)
    _, _, S = fail_map(rows, X, Y, lambda r: _sigma_above(r, sigma_bound))
    _, _, rms = grid_map(rows, X, Y, "rms_q_err")
    _, _, sig = grid_map(rows, X, Y, "max_norm_sigma")
    rms_all = np.array([float(r["rms_q_err"]) for r in rows if r.get("rms_q_err") not in (None, "")])
    sig_all = np.array([float(r["max_norm_sigma"]) for r in rows if r.get("max_norm_sigma") not in (None, "")])
    points = [f"payload {xs[j]:g} kg x scale {ys[i]:g} ({F[i, j]:.0%})"
              for i in range(len(ys)) for j in range(len(xs)) if np.isfinite(F[i, j]) and F[i, j] > 0]
    sigma_points = [f"payload {xs[j]:g} kg x scale {ys[i]:g} ({S[i, j]:.0%})"
                    for i in range(len(ys)) for j in range(len(xs)) if np.isfinite(S[i, j]) and S[i, j] > 0]
    return {
        "n_cells": len(rows),
        "n_failed": int(sum(failed(r) for r in rows)),
        "failed_points": points,
        "n_sigma_above_bound": int(sum(_sigma_above(r, sigma_bound) for r in rows)),
        "sigma_above_bound_points": sigma_points,
        "first_failing_payload": {f"{k:g}": v for k, v in failure_frontier(xs, ys, F).items()},
        "max_rms_q_err": float(rms_all.max()) if rms_all.size else None,
        "median_rms_q_err": float(np.median(rms_all)) if rms_all.size else None,
        "max_norm_sigma": float(sig_all.max()) if sig_all.size else None,
        "median_max_norm_sigma": float(np.median(sig_all)) if sig_all.size else None,
        "map_payloads": xs, "map_scales": ys,
        "map_rms_q_err_median": rms.tolist(), "map_max_norm_sigma_median": sig.tolist(),
        "map_fail_fraction": F.tolist(),
    }


def run(config: PandaRobustnessConfig, results, progress: bool = True) -> dict:
    grid = {X: list(config.payload_masses), Y: list(config.disturbance_scales)}
    metrics, rows_by = {}, {}
    for kind in config.controllers:
        sweep = config.sweep.run("panda-tracking", grid, kind, results, progress=progress,
                                 seeds=config.seeds if kind == "dnn_ism" else 1, duration=config.duration,
                                 overrides=[f"controller_kind={kind}", f"window_start={config.window_start!r}"])
        rows_by[kind] = sweep.rows
        metrics[kind] = summarize_sweep(sweep.rows, config.fail_max_q_err, config.sigma_bound)
        metrics[kind]["sweep_wall_time_s"] = sweep.wall_time_s
    try:
        _plot(results, rows_by, config)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    return metrics


def _plot(results, rows_by, config):
    import matplotlib.pyplot as plt

    kinds = list(rows_by)
    fig, axes = plt.subplots(2, len(kinds), figsize=(4.2 * len(kinds), 6.4), squeeze=False)
    maps = {k: (grid_map(rows_by[k], X, Y, "rms_q_err")[2], grid_map(rows_by[k], X, Y, "max_norm_sigma")[2])
            for k in kinds}

    def shared(i):   # one colour scale per row, so that the controllers compare at a glance
        vals = np.concatenate([m[i][np.isfinite(m[i]) & (m[i] > 0)] for m in maps.values()])
        return (float(vals.min()), float(vals.max())) if vals.size else (None, None)

    (r_lo, r_hi), (s_lo, s_hi) = shared(0), shared(1)
    for c, kind in enumerate(kinds):
        rows = rows_by[kind]
        xs, ys, F = fail_map(rows, X, Y, lambda r: cell_failed(r, config.fail_max_q_err))
        rms, sig = maps[kind]
        plot_heatmap(axes[0, c], xs, ys, rms, fail=F, title=f"{LABELS[kind]}: RMS ||q − q*|| [rad]",
                     xlabel="payload [kg]", ylabel="disturbance scale", vmin=r_lo, vmax=r_hi)
        if np.isfinite(sig).any():
            plot_heatmap(axes[1, c], xs, ys, sig, fail=F, title=f"{LABELS[kind]}: max ||σ||",
                         xlabel="payload [kg]", ylabel="disturbance scale", vmin=s_lo, vmax=s_hi)
        else:
            axes[1, c].axis("off")
            axes[1, c].text(0.5, 0.5, "no sliding variable", ha="center", va="center", transform=axes[1, c].transAxes)
    fig.suptitle(f"Panda robustness: medians over seeds, window [{config.window_start:g}, {config.duration:g}] s; "
                 f"x = fails (max error > {config.fail_max_q_err:g} rad or diverged)", fontsize=9)
    fig.tight_layout()
    results.save_figure(fig, "robustness_maps")


def summarize(m: dict) -> list[dict]:
    rows = []
    for kind in KINDS:
        if kind not in m:
            continue
        s = m[kind]
        rows.append(summary_row(f"{LABELS[kind]}: failing cells of {s['n_cells']}", s["n_failed"]))
        if kind != "computed_torque":
            rows.append(summary_row(f"{LABELS[kind]}: cells with max ||σ|| above the bound", s["n_sigma_above_bound"]))
        rows.append(summary_row(f"{LABELS[kind]}: median RMS ||q − q*|| [rad]", s["median_rms_q_err"]))
        rows.append(summary_row(f"{LABELS[kind]}: worst RMS ||q − q*|| [rad]", s["max_rms_q_err"]))
    return rows


EXPERIMENT = Experiment(
    name="panda-robustness",
    summary=("beyond the thesis: robustness maps (sweep) of the Panda DNN-ISM, the model-based ISM and computed "
             "torque over unknown payload x disturbance scale, 5 weight seeds"),
    config_type=PandaRobustnessConfig,
    run=run,
    summarize=summarize,
)
