"""``duffing-robustness``: robustness maps of the Duffing DNN-ISM (§5.5.1; beyond the thesis).

Sweeps (:func:`dnnism_drake.experiments.sweep.run_sweep`) ``duffing-dnn-ism`` over the
damping η_d of the plant (``etas``; §5.5.1 does not restate it, 1 by default [UNSURE]) x the
amplitude of h(t) = A sin(t) (``amplitudes``; 0.1 in §5.5.1) x the initial state
(``initial_states``; [0, 0] in the experiment [NOT REPORTED]), ``seeds`` seeds of the initial
weights each. Each cell runs the first set-point of Fig. 5.3 (``duration`` 20 s: phase 1, the
gain adaptation, x* = [1.25, 0]) and reports A1's figures on [15, 20] s.

A cell *fails* when it diverges, or when max |e1| or max |σ| on [15, 20] s exceeds
``fail_bound`` (1e-2: A1's claim of §5.5.1).

Outputs: ``robustness_maps.png`` (for each initial state, heatmaps of max |e1| and max |σ| on
[15, 20] s over η x A, failing points crossed), ``sweeps/duffing/results.csv``, and in
metrics.json: ``n_cells``, ``n_failed``, ``failed_points``, the worst and median figures and
the maps per initial state.
"""

import dataclasses
import json

import numpy as np

from dnnism_drake.analysis.sweep_maps import fail_map, grid_map, plot_heatmap, row_within
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Experiment, summary_row
from dnnism_drake.experiments.sweep import SweepRunConfig

X, Y, Z0 = "plant.eta_d", "h_amplitude", "plant.x0"
E1, SIG = "max_abs_e1_15_20", "max_abs_sigma_15_20"


@dataclasses.dataclass
class DuffingRobustnessConfig:
    """Configuration of ``duffing-robustness``.

    Attributes:
        duration: simulated time of every cell [s] (20: the first set-point of Fig. 5.3, whose
            window [15, 20] s A1 checks; the second set-point would double the cost).
        etas: the plant's damping η_d (0.5, 1, 2: half and twice the [UNSURE] 1 of §5.5.1).
        amplitudes: the amplitudes A of h(t) (0.05, 0.1, 0.2, 0.4: half to four times §5.5.1's).
        initial_states: x(0) (the origin of §5.5.1's runs, x* itself, and a point beyond x*
            moving away).
        seeds: seeds of the initial weights per point (1; seeds 0 .. N-1).
        fail_bound: a cell fails when max |e1| or max |σ| on [15, 20] s exceeds it (1e-2: A1).
        sweep: where and how the sweep runs (backend, workers, Ray address, folder, the files
            each cell keeps: :class:`~dnnism_drake.experiments.sweep.SweepRunConfig`).
    """

    duration: float = 20.0
    etas: list[float] = dataclasses.field(default_factory=lambda: [0.5, 1.0, 2.0])
    amplitudes: list[float] = dataclasses.field(default_factory=lambda: [0.05, 0.1, 0.2, 0.4])
    initial_states: list[list[float]] = dataclasses.field(
        default_factory=lambda: [[0.0, 0.0], [1.25, 0.0], [2.0, 1.0]])
    seeds: int = 1
    fail_bound: float = 1e-2
    sweep: SweepRunConfig = dataclasses.field(default_factory=SweepRunConfig)

    def validate(self) -> None:
        w = "DuffingRobustnessConfig"
        for name in ("etas", "amplitudes"):
            vals = getattr(self, name)
            if not vals or any(not (v >= 0) for v in vals) or len(set(vals)) != len(vals):
                raise ConfigError(f"{w}.{name}={vals!r} must be a non-empty list of distinct values >= 0")
        if not self.initial_states or any(len(x) != 2 for x in self.initial_states):
            raise ConfigError(f"{w}.initial_states={self.initial_states!r} must be a non-empty list of [x1, x2]")
        if not (isinstance(self.seeds, int) and self.seeds >= 1):
            raise ConfigError(f"{w}.seeds={self.seeds!r} must be an integer >= 1")
        if not (self.fail_bound > 0):
            raise ConfigError(f"{w}.fail_bound={self.fail_bound!r} must be > 0")
        if self.duration < 20.0:
            raise ConfigError(f"{w}.duration={self.duration!r} must be >= 20 s (A1's window is [15, 20] s)")


def cell_failed(row: dict, bound: float) -> bool:
    """Not ok (failed, diverged), or max |e1| / max |σ| on [15, 20] s above ``bound``."""
    return not row_within(row, {E1: bound, SIG: bound})


def _x0_label(text) -> str:
    return "x0 = [" + ", ".join(f"{v:g}" for v in json.loads(text)) + "]"


def run(config: DuffingRobustnessConfig, results, progress: bool = True) -> dict:
    grid = {X: list(config.etas), Y: list(config.amplitudes), Z0: [list(x) for x in config.initial_states]}
    sweep = config.sweep.run("duffing-dnn-ism", grid, "duffing", results, progress=progress, seeds=config.seeds,
                             duration=config.duration)
    rows = sweep.rows
    failed = lambda r: cell_failed(r, config.fail_bound)  # noqa: E731
    e1 = np.array([float(r[E1]) for r in rows if r.get(E1) not in (None, "")])
    sig = np.array([float(r[SIG]) for r in rows if r.get(SIG) not in (None, "")])
    metrics = {
        "n_cells": len(rows),
        "n_failed": int(sum(failed(r) for r in rows)),
        "failed_points": [f"eta {r[X]:g}, A {r[Y]:g}, {_x0_label(r[Z0])}, seed {r['seed']}: "
                          f"{r['status']}" + (f" ({r['error']})" if r.get("error") else "")
                          for r in rows if failed(r)],
        "max_e1_15_20": float(e1.max()) if e1.size else None,
        "median_e1_15_20": float(np.median(e1)) if e1.size else None,
        "max_sigma_15_20": float(sig.max()) if sig.size else None,
        "median_sigma_15_20": float(np.median(sig)) if sig.size else None,
        "sweep_wall_time_s": sweep.wall_time_s,
        "maps": {},
    }
    for x0 in dict.fromkeys(r[Z0] for r in rows):
        sub = [r for r in rows if r[Z0] == x0]
        xs, ys, F = fail_map(sub, X, Y, failed)
        metrics["maps"][_x0_label(x0)] = {"etas": xs, "amplitudes": ys, "fail_fraction": F.tolist(),
                                          "max_e1_median": grid_map(sub, X, Y, E1)[2].tolist(),
                                          "max_sigma_median": grid_map(sub, X, Y, SIG)[2].tolist()}
    try:
        _plot(results, rows, config)
    except Exception as err:  # a plot must never hide the numbers
        metrics["plot_error"] = f"{type(err).__name__}: {err}"
    return metrics


def _plot(results, rows, config):
    import matplotlib.pyplot as plt

    x0s = list(dict.fromkeys(r[Z0] for r in rows))
    fig, axes = plt.subplots(2, len(x0s), figsize=(4.0 * len(x0s), 6.2), squeeze=False)
    for c, x0 in enumerate(x0s):
        sub = [r for r in rows if r[Z0] == x0]
        xs, ys, F = fail_map(sub, X, Y, lambda r: cell_failed(r, config.fail_bound))
        for k, (col, name) in enumerate(((E1, "max |e1|"), (SIG, "max |σ|"))):
            _, _, Z = grid_map(sub, X, Y, col)
            plot_heatmap(axes[k, c], xs, ys, Z, fail=F, title=f"{_x0_label(x0)}: {name} on [15, 20] s",
                         xlabel="η_d", ylabel="amplitude A of h")
    fig.suptitle(f"Duffing DNN-ISM robustness ({config.seeds} seed(s) per point, medians); x = fails "
                 f"(> {config.fail_bound:g} or diverged)", fontsize=9)
    fig.tight_layout()
    results.save_figure(fig, "robustness_maps")


def summarize(m: dict) -> list[dict]:
    return [
        summary_row(f"failing cells of {m['n_cells']}", m["n_failed"]),
        summary_row("median max |e1| on [15, 20] s", m["median_e1_15_20"]),
        summary_row("worst max |e1| on [15, 20] s", m["max_e1_15_20"]),
        summary_row("worst max |σ| on [15, 20] s", m["max_sigma_15_20"]),
    ]


EXPERIMENT = Experiment(
    name="duffing-robustness",
    summary=("beyond the thesis: robustness maps (sweep) of the Duffing DNN-ISM (§5.5.1) over damping eta x "
             "disturbance amplitude x initial state"),
    config_type=DuffingRobustnessConfig,
    run=run,
    summarize=summarize,
)
