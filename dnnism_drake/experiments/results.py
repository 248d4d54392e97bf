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


#: The files that mark a folder as holding a run.
RUN_MARKERS = ("config.yaml", "metrics.json")
#: What a run may write: a folder whose entries all have these suffixes is a results folder.
RUN_SUFFIXES = (".yaml", ".json", ".npz", ".png", ".html", ".csv", ".parquet", ".txt", ".gif", ".mp4")
#: The one sub-folder a run may write: the sweeps of an experiment that calls
#: :func:`~dnnism_drake.experiments.sweep.run_sweep` (e.g. ``panda-robustness``); each sweep in it
#: holds a ``sweep.json``.
RUN_SUBDIRS = ("sweeps",)


def _is_run_subdir(p: Path) -> bool:
    return (p.is_dir() and p.name in RUN_SUBDIRS
            and all(q.is_dir() and (q / "sweep.json").is_file() for q in p.iterdir()))


def holds_run(out_dir: str | Path) -> bool:
    """True if ``out_dir`` is a folder with a run's ``config.yaml`` or ``metrics.json``."""
    d = Path(out_dir)
    return d.is_dir() and any((d / m).is_file() for m in RUN_MARKERS)


def prepare_results_dir(out_dir: str | Path, *, overwrite: bool = False) -> Path:
    """Makes ``out_dir`` ready for a new run; nothing a user ran is lost without asking.

    * Missing: created (with its parents). It cannot be created (a file in the way, no
      permission): a :class:`~dnnism_drake.errors.ConfigError` naming it and the reason.
    * Holding a run (``config.yaml`` or ``metrics.json``): refused, unless ``overwrite``; then it
      is emptied first, so that two runs' files are never mixed. A folder that also holds
      anything a run does not write (other file types, sub-folders other than a run's
      ``sweeps/``) is never emptied.
    * Existing without a run (e.g. an empty folder): used as it is.
    """
    from dnnism_drake.errors import ConfigError

    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"results folder {str(d)!r} is a file; give --out a folder")
    if holds_run(d):
        if not overwrite:
            raise ConfigError(f"results folder {str(d)!r} already holds a run (its config.yaml / metrics.json); "
                              "pass --overwrite to replace it, or --out another folder")
        foreign = sorted(p.name for p in d.iterdir()
                         if not ((p.is_file() and p.suffix in RUN_SUFFIXES) or _is_run_subdir(p)))
        if foreign:
            raise ConfigError(f"results folder {str(d)!r} holds more than a run ({', '.join(foreign[:3])}"
                              f"{', ...' if len(foreign) > 3 else ''}); not emptying it: remove them or use another "
                              "--out")
        for p in d.iterdir():
            if p.is_dir():
                import shutil

                shutil.rmtree(p)
            else:
                p.unlink()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create the results folder {str(d)!r}: {e.strerror or e}") from None
    return d


class Results:
    """Writes the files of one run into ``out_dir`` (created if missing; see
    :func:`prepare_results_dir` for the checks a new run makes first)."""

    def __init__(self, out_dir: str | Path):
        from dnnism_drake.errors import ConfigError

        self.dir = Path(out_dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"cannot create the results folder {str(self.dir)!r}: {e.strerror or e}") from None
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
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        from dnnism_drake.errors import ConfigError

        raise ConfigError(f"{str(p)!r} is not valid JSON: {e.msg} (line {e.lineno}, column {e.colno})") from None
    except UnicodeDecodeError:
        from dnnism_drake.errors import ConfigError

        raise ConfigError(f"{str(p)!r} is not valid JSON: not UTF-8 text") from None
