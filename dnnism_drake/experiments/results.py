"""A run's results folder: config.yaml, metrics.json, time series (.npz) and PNG plots."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from dnnism_drake.experiments.config import dump_config


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None  # JSON has no NaN/inf; None means "not defined"
    return obj


class Results:
    """Writes the files of one run into ``out_dir`` (created if missing)."""

    def __init__(self, out_dir: str | Path):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.figures: list[Path] = []

    def path(self, name: str) -> Path:
        return self.dir / name

    def save_config(self, config) -> Path:
        p = self.path("config.yaml")
        p.write_text(dump_config(config))
        return p

    def save_metrics(self, metrics: dict) -> Path:
        p = self.path("metrics.json")
        p.write_text(json.dumps(_jsonable(metrics), indent=2, sort_keys=False) + "\n")
        return p

    def save_timeseries(self, name: str = "timeseries", **arrays) -> Path:
        p = self.path(f"{name}.npz")
        np.savez_compressed(p, **{k: np.asarray(v) for k, v in arrays.items()})
        return p

    def save_figure(self, fig, name: str) -> Path:
        """Saves a matplotlib figure as ``name``.png and closes it."""
        import matplotlib.pyplot as plt

        p = self.path(f"{name}.png")
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        self.figures.append(p)
        return p


def load_metrics(run_dir: str | Path) -> dict:
    """Reads ``metrics.json`` of a run folder."""
    p = Path(run_dir) / "metrics.json"
    if not p.is_file():
        from dnnism_drake.errors import ConfigError

        raise ConfigError(f"{str(run_dir)!r} is not a run folder: no metrics.json inside")
    return json.loads(p.read_text())
