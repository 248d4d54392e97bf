"""Parameter sweeps and Monte-Carlo runs of any experiment: grid x seeds, on local processes or Ray.

``dnnism-drake sweep NAME --grid key=v1,v2 --seeds N`` and :func:`run_sweep` run experiment
``NAME`` once per *cell* of the grid x seeds. A cell is one ordinary experiment run (the same
code as ``dnnism-drake run``) with its own results folder and seed::

    OUT/
      sweep.json         what was asked (experiment, grid, seeds, fixed overrides, duration)
      results.csv        one row per cell: cell, seed, the grid values, status, error, and
                         every scalar of the cell's metrics.json (nested dicts flattened with
                         dots; lists left out); results.parquet too when pyarrow is present
      timing.csv         the machine-dependent figures (wall times, us per step, ...): they
                         would make results.csv differ between two runs of the same sweep
      cells/NNNN-KEY/    the cell's results folder (config.yaml, metrics.json, plots, ...)
                         and cell.json (its overrides, seed, status, error, wall time)

Guarantees:

* every cell's config is resolved and validated before anything runs (a bad key or value is
  one :class:`~dnnism_drake.errors.ConfigError`);
* resumable: a cell whose folder holds a finished ``cell.json`` for the same resolved config
  (KEY is a hash of the config's YAML) is not recomputed, so an interrupted sweep re-run with
  the same arguments picks up where it stopped; ``retry_failed`` re-runs the failed ones;
* a cell that raises (a :class:`~dnnism_drake.errors.SimulationError`, a bug, a worker process
  that died) is a row with ``status = "failed"`` and its error; a run that reports
  ``diverged: true`` is a row with ``status = "diverged"``; the sweep itself goes on;
* the same grid and seeds give the same ``results.csv``, byte for byte, whatever the number
  of workers or the backend: rows are in cell order, and each cell's result depends on its
  config only (all state of a run lives in its Drake Context).

Backends: ``"local"`` is a pool of worker processes on this machine (``spawn``; one BLAS
thread each, so that cells do not fight over the cores); ``"ray"`` submits one Ray task per
cell (``pip install 'dnnism_drake[sweep]'``), on a local Ray instance, or on an existing
cluster with ``address="ray://HEAD:10001"`` (then each cell's files travel back to this
machine through Ray's object store).
"""

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

from dnnism_drake.errors import ConfigError

#: The backends of :func:`run_sweep`.
BACKENDS = ("local", "ray")
#: Metrics whose value depends on the machine and its load, not on the run's maths: they go to
#: ``timing.csv`` instead of ``results.csv`` (which must be the same on every machine).
TIMING_METRIC = re.compile(r"(wall|runtime|us_per|steps_per_second|images_per_s|solve_time|ik_time|compile"
                           r"|render_timing|update_times|rss|(^|_)(us|ms)(_|$))")
#: Files a cell keeps with ``cell_files="metrics"``.
METRIC_FILES = ("config.yaml", "metrics.json", "cell.json")
#: Environment of the worker processes: one thread per BLAS/OpenMP pool (each worker is one
#: core's worth of work), a headless matplotlib.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


# ---------------------------------------------------------------- the grid

def split_values(text: str) -> list[str]:
    """Splits ``v1,v2,...`` at the commas outside brackets and quotes: ``[0, 1],[1, 0]`` is two
    values."""
    out, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{(":
            depth += 1
        elif ch in "]})":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(items) -> dict[str, list[str]]:
    """``["a.b=1,2", "c=[0, 1],[1, 0]"]`` -> ``{"a.b": ["1", "2"], "c": ["[0, 1]", "[1, 0]"]}``
    (the values stay YAML text, as for ``--set``). Raises ConfigError on a missing ``=``, an
    empty key, an empty value list or a key given twice."""
    grid: dict[str, list[str]] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--grid {item!r} must look like dotted.key=v1,v2,...")
        key, text = (s.strip() for s in item.split("=", 1))
        if not key:
            raise ConfigError(f"--grid {item!r} has an empty key")
        values = split_values(text)
        if not text or any(v == "" for v in values):
            raise ConfigError(f"--grid {key}: empty value in {text!r}; give at least one value, "
                              "comma-separated (e.g. {key}=0.5,1,2)".replace("{key}", key))
        if key in grid:
            raise ConfigError(f"--grid {key} is given twice; put all its values in one --grid")
        grid[key] = values
    return grid


@dataclasses.dataclass(frozen=True)
class Cell:
    """One run of a sweep.

    Attributes:
        index: its place in the table (grid order, the last key fastest, then the seed).
        overrides: the grid's ``key=value`` items of this cell, in grid order.
        values: ``{key: value}`` of the grid keys, the value as the resolved config holds it.
        seed: the seed (None when the sweep has no seeds).
        config_yaml: the fully resolved config as YAML (what the cell runs).
        key: a hash of the experiment name and ``config_yaml``: the cell's identity for resuming.
    """

    index: int
    overrides: tuple
    values: dict
    seed: int | None
    config_yaml: str
    key: str

    @property
    def folder(self) -> str:
        return f"{self.index:04d}-{self.key}"


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs (checked at construction: :func:`plan_sweep`).

    Attributes:
        experiment: a registered name or ``"module:ATTRIBUTE"``.
        grid: ``{dotted.key: [YAML value text, ...]}``, any config field (as ``--set``).
        seeds: the seed values (empty: no seed axis).
        seed_key: the config field the seed goes to (the experiment's ``seed_field`` by default).
        overrides: the fixed ``dotted.key=value`` overrides of every cell.
        duration: the simulated time of every cell (None: the config's).
        config_file: a YAML config every cell starts from (None: the defaults).
    """

    experiment: str
    grid: dict
    seeds: tuple = ()
    seed_key: str | None = None
    overrides: tuple = ()
    duration: float | None = None
    config_file: str | None = None


def _resolved_value(config, dotted: str):
    from dnnism_drake.experiments.config import _resolve

    v = _resolve(config, dotted)
    if isinstance(v, (list, tuple, dict)) or dataclasses.is_dataclass(v):
        return json.dumps(v if not dataclasses.is_dataclass(v) else dataclasses.asdict(v))
    return v


def plan_sweep(experiment, grid: dict | list | None = None, *, seeds=0, seed_key: str | None = None,
               overrides=(), duration: float | None = None, config_file=None) -> tuple[SweepSpec, list[Cell]]:
    """Checks a sweep and lists its cells, resolving and validating every cell's config.

    Args:
        experiment: a registered name, ``"module:ATTRIBUTE"`` or an :class:`Experiment`.
        grid: ``{key: [values]}`` (values: YAML text or Python scalars/lists) or ``--grid`` items
            (``["key=v1,v2"]``). None or empty: a sweep over the seeds only.
        seeds: N (the seeds 0 .. N-1) or an explicit list of integer seeds; 0: no seed axis.
        seed_key: the config field of the seed; default the experiment's ``seed_field``.
        overrides, duration, config_file: as ``dnnism-drake run`` (the fixed part of every cell).

    Returns:
        ``(spec, cells)``.

    Raises:
        ConfigError: an unknown key, a bad value (named with its cell), an empty grid, a
        negative or non-integer seed count, seeds without a seed field, a key both in the grid
        and the fixed overrides.
    """
    from dnnism_drake.experiments.config import _resolve, apply_overrides, dump_config
    from dnnism_drake.experiments.runner import as_experiment, resolve_config

    exp = as_experiment(experiment)
    if grid is None:
        grid = {}
    if isinstance(grid, (list, tuple)):
        grid = parse_grid(grid)
    if not isinstance(grid, dict):
        raise ConfigError(f"sweep grid={grid!r} must be a dict {{key: [values]}} or a list of 'key=v1,v2' items")
    grid = {str(k): [_yaml_text(v) for v in (vals if isinstance(vals, (list, tuple)) else [vals])]
            for k, vals in grid.items()}
    for k, vals in grid.items():
        if not vals:
            raise ConfigError(f"sweep grid key {k!r} has no values")
    if isinstance(seeds, bool) or not isinstance(seeds, (int, list, tuple, range)):
        raise ConfigError(f"sweep seeds={seeds!r} must be a count N >= 0 or a list of integer seeds")
    if isinstance(seeds, int):
        if seeds < 0:
            raise ConfigError(f"sweep seeds={seeds!r} must be >= 0 (the number of seeds 0 .. N-1)")
        seeds = list(range(seeds))
    seeds = list(seeds)
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ConfigError(f"sweep seed {s!r} must be an integer >= 0")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"sweep seeds {seeds} contain a duplicate")
    if not grid and not seeds:
        raise ConfigError("empty sweep: give at least one --grid key=v1,v2,... or --seeds N")
    base = resolve_config(exp, config_file=config_file, duration=duration, overrides=overrides)
    fixed_keys = {o.split("=", 1)[0].strip() for o in overrides if "=" in o}
    for k in grid:
        _resolve(base, k)   # an unknown key: ConfigError naming the fields there are
        if k in fixed_keys:
            raise ConfigError(f"sweep key {k!r} is both in the grid and in --set; give it in one place")
    if seeds:
        seed_key = seed_key or exp.seed_field
        if seed_key is None:
            raise ConfigError(f"experiment {exp.name!r} has no seed field; give --seed-key dotted.field "
                              "with --seeds, or leave --seeds out")
        _resolve(base, seed_key)
        if seed_key in grid:
            raise ConfigError(f"sweep seed key {seed_key!r} is also a grid key; sweep it by --seeds or by --grid")
    cells = []
    keys = list(grid)
    combos = list(itertools.product(*(grid[k] for k in keys))) if keys else [()]
    for combo in combos:
        items = tuple(f"{k}={v}" for k, v in zip(keys, combo))
        for seed in (seeds or [None]):
            extra = list(items) + ([f"{seed_key}={seed}"] if seed is not None else [])
            try:
                cfg = apply_overrides(base, extra)
            except ConfigError as err:
                raise ConfigError(f"sweep cell {', '.join(items) or '(no grid)'}: {err}") from None
            text = dump_config(cfg)
            key = hashlib.sha1(f"{exp.name}\n{text}".encode()).hexdigest()[:10]
            cells.append(Cell(index=len(cells), overrides=items,
                              values={k: _resolved_value(cfg, k) for k in keys}, seed=seed,
                              config_yaml=text, key=key))
    seen = {}
    for c in cells:
        if c.key in seen:
            raise ConfigError(f"sweep cells {seen[c.key]} and {c.index} ({', '.join(c.overrides)}) have the same "
                              "config; a grid value is given twice")
        seen[c.key] = c.index
    spec = SweepSpec(experiment=str(experiment) if isinstance(experiment, str) else exp.name,
                     grid=grid, seeds=tuple(seeds), seed_key=seed_key if seeds else None,
                     overrides=tuple(overrides), duration=duration,
                     config_file=str(config_file) if config_file is not None else None)
    return spec, cells


def _yaml_text(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml_text(x) for x in v) + "]"
    return repr(v) if isinstance(v, float) else str(v)


# ---------------------------------------------------------------- one cell (runs in a worker)

def run_cell(experiment: str, config_yaml: str, out_dir: str, *, cell_files: str = "all",
             ship_files: bool = False) -> dict:
    """Runs one cell from its resolved config into ``out_dir`` and returns its record
    (``status``, ``error``, ``wall_time_s``; with ``ship_files``, the folder's files as bytes in
    ``files``, for a worker on another machine). Never raises for a failure of the run: the
    record carries it."""
    import warnings

    from dnnism_drake.experiments.config import load_config
    from dnnism_drake.experiments.runner import as_experiment, run_config

    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="dnnism-cell-")) if ship_files else Path(out_dir)
    record = {"status": "ok", "error": None}
    try:
        exp = as_experiment(experiment)
        config = load_config(exp.config_type, data=config_yaml)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            metrics, _ = run_config(exp, config, work, progress=False, overwrite=True)
        if metrics.get("diverged") is True:
            record["status"] = "diverged"
            failure = metrics.get("failure")
            record["error"] = failure if isinstance(failure, str) else "diverged"
    except BaseException as err:   # noqa: BLE001 - a cell's failure is data, never a crash of the sweep
        if isinstance(err, KeyboardInterrupt):
            raise
        record["status"] = "failed"
        record["error"] = one_line_error(err)
        record["traceback"] = traceback.format_exc(limit=8)
    record["wall_time_s"] = time.perf_counter() - t0
    if cell_files == "metrics":
        for p in work.iterdir():
            if p.is_file() and p.name not in METRIC_FILES:
                p.unlink()
    if ship_files:
        record["files"] = {p.name: p.read_bytes() for p in work.iterdir() if p.is_file()}
        shutil.rmtree(work, ignore_errors=True)
    return record


def one_line_error(err: BaseException) -> str:
    """``"Type: first line of the message"``."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _worker_init() -> None:
    """The local pool's workers: the worker environment, and a watchdog that ends the worker
    when the sweep's process is gone (killed without a chance to stop its pool), so that no
    orphan goes on writing into a cell folder that a resumed sweep may be running again."""
    import threading

    os.environ.update(WORKER_ENV)
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="dnnism-sweep-watchdog", daemon=True).start()


# ---------------------------------------------------------------- the table

def flatten_metrics(metrics: dict, prefix: str = "") -> dict:
    """The scalars of a metrics dict (numbers, booleans, strings, None), nested dicts flattened
    as ``outer.inner``; lists and lists of dicts are left out (not scalars)."""
    out = {}
    for k, v in metrics.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten_metrics(v, name + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[name] = v
    return out


def is_timing_metric(name: str) -> bool:
    """True for a machine-dependent figure (:data:`TIMING_METRIC`)."""
    return bool(TIMING_METRIC.search(name.split(".")[-1]))


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def write_csv(path: Path, rows: list[dict]) -> Path:
    """Writes rows (dicts) as CSV with the union of their keys as columns, in first-seen order;
    None and non-finite numbers are empty cells (pandas reads them as NaN)."""
    cols = list(dict.fromkeys(c for r in rows for c in r))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_value(r.get(c)) for c in cols])
    path.write_text(buf.getvalue())
    return path


def _write_parquet(path: Path, rows: list[dict]) -> Path | None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    cols = list(dict.fromkeys(c for r in rows for c in r))
    pq.write_table(pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in rows]), path)
    return path


@dataclasses.dataclass
class SweepResult:
    """The outcome of :func:`run_sweep`.

    Attributes:
        dir: the sweep folder.
        rows: one dict per cell (the rows of ``results.csv``), in cell order.
        table: the path of ``results.csv``.
        cells: the cells (:class:`Cell`), in the same order.
        computed, reused: how many cells ran now / were found finished (resume).
        wall_time_s: the sweep's wall time.
    """

    dir: Path
    rows: list
    table: Path
    cells: list
    computed: int
    reused: int
    wall_time_s: float

    @property
    def failed(self) -> list[dict]:
        """The rows whose status is not ``"ok"``."""
        return [r for r in self.rows if r["status"] != "ok"]

    def to_pandas(self):
        """``pandas.read_csv(self.table)`` (pandas is not a dependency of the library)."""
        import pandas as pd

        return pd.read_csv(self.table)


def _row(cell: Cell, record: dict, metrics: dict) -> tuple[dict, dict]:
    row = {"cell": cell.index, "seed": cell.seed}
    row.update(cell.values)
    row["status"] = record.get("status", "failed")
    row["error"] = record.get("error")
    timing = {"cell": cell.index, "cell_wall_time_s": record.get("wall_time_s")}
    for k, v in flatten_metrics(metrics).items():
        if k in row:   # a metric named like a grid key or column: keep both
            k = f"metric.{k}"
        (timing if is_timing_metric(k) else row)[k] = v
    return row, timing


def _read_cell(folder: Path) -> tuple[dict | None, dict]:
    rec_path = folder / "cell.json"
    if not rec_path.is_file():
        return None, {}
    try:
        record = json.loads(rec_path.read_text())
    except (OSError, json.JSONDecodeError):
        return None, {}
    metrics = {}
    if (folder / "metrics.json").is_file():
        try:
            metrics = json.loads((folder / "metrics.json").read_text())
        except (OSError, json.JSONDecodeError):
            return None, {}
    return record, metrics


def _save_record(folder: Path, cell: Cell, experiment: str, record: dict) -> None:
    from dnnism_drake.experiments.results import _jsonable

    from dnnism_drake.experiments.results import prepare_results_dir

    files = record.pop("files", None)
    if files is not None:   # the folder of a worker on another machine: replaces what is here
        prepare_results_dir(folder, overwrite=True)
        for name, data in files.items():
            (folder / name).write_bytes(data)
    folder.mkdir(parents=True, exist_ok=True)
    if record.get("traceback"):
        (folder / "error.txt").write_text(record.pop("traceback"))
    rec = {"experiment": experiment, "cell": cell.index, "key": cell.key, "overrides": list(cell.overrides),
           "seed": cell.seed, **record}
    (folder / "cell.json").write_text(json.dumps(_jsonable(rec), indent=2) + "\n")


# ---------------------------------------------------------------- the sweep of an experiment

@dataclasses.dataclass
class SweepRunConfig:
    """Where and how an experiment that calls the sweep runs it (e.g. ``panda-robustness``): the
    config section ``sweep`` of such an experiment (``--set sweep.workers=2``).

    Attributes:
        backend: ``local`` (a process pool) or ``ray``.
        workers: parallel cells (0: every CPU; Ray: the cluster's).
        address: a Ray cluster (``ray://HEAD:10001``; empty: none).
        sweep_dir: where the sweeps go (empty: ``sweeps/`` in the experiment's results folder,
            replaced with it by ``--overwrite``). A folder of your own keeps the cells across
            runs, so that a re-run resumes.
        cell_files: ``metrics`` keeps only each cell's config and metrics (a cell's plots are
            rarely looked at in a map); ``all`` keeps everything.
    """

    backend: str = "local"
    workers: int = 0
    address: str = ""
    sweep_dir: str = ""
    cell_files: str = "metrics"

    def validate(self) -> None:
        w = "SweepRunConfig"
        if self.backend not in BACKENDS:
            raise ConfigError(f"{w}.backend={self.backend!r}; allowed: {', '.join(BACKENDS)}")
        if not (isinstance(self.workers, int) and self.workers >= 0):
            raise ConfigError(f"{w}.workers={self.workers!r} must be an integer >= 0 (0: every CPU)")
        if self.cell_files not in ("all", "metrics"):
            raise ConfigError(f"{w}.cell_files={self.cell_files!r}; allowed: all, metrics")

    def run(self, experiment, grid, name: str, results, *, progress: bool = True, **kwargs) -> "SweepResult":
        """:func:`run_sweep` of ``experiment`` over ``grid`` into ``<sweep_dir or results/sweeps>/name``
        with this section's backend, workers, address and cell files; ``kwargs`` go to
        :func:`run_sweep` (seeds, overrides, duration, ...)."""
        root = Path(self.sweep_dir) if self.sweep_dir else results.path("sweeps")
        return run_sweep(experiment, grid, out=root / name, backend=self.backend, workers=self.workers or None,
                         address=self.address or None, progress=progress, cell_files=self.cell_files, **kwargs)


def _prepare_sweep_dir(out: Path, overwrite: bool) -> Path:
    from dnnism_drake.experiments.results import holds_run

    if out.exists() and not out.is_dir():
        raise ConfigError(f"sweep folder {str(out)!r} is a file; give --out a folder")
    if holds_run(out):
        raise ConfigError(f"sweep folder {str(out)!r} holds a single run (config.yaml / metrics.json), "
                          "not a sweep; give --out another folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "sweep.json").is_file():
        raise ConfigError(f"sweep folder {str(out)!r} is not empty and holds no sweep.json; "
                          "give --out a new or empty folder")
    if overwrite and (out / "sweep.json").is_file():
        shutil.rmtree(out)
    try:
        (out / "cells").mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"cannot create the sweep folder {str(out)!r}: {e.strerror or e}") from None
    return out


def _progress_bar(total: int, initial: int, desc: str, enabled: bool):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="cell", dynamic_ncols=True, file=sys.stderr)


def run_sweep(experiment, grid: dict | list | None = None, *, seeds=0, seed_key: str | None = None,
              overrides=(), duration: float | None = None, config_file=None, out: str | Path | None = None,
              backend: str = "local", workers: int | None = None, address: str | None = None,
              progress: bool = True, retry_failed: bool = False, overwrite: bool = False,
              cell_files: str = "all") -> SweepResult:
    """Runs ``experiment`` over the grid x seeds; see the module docstring for the folder layout.

    Args:
        experiment, grid, seeds, seed_key, overrides, duration, config_file: the cells
            (:func:`plan_sweep`).
        out: the sweep folder (default ``results/sweep-NAME``). A folder holding this sweep's
            finished cells resumes it; one holding something else is refused.
        backend: ``"local"`` (a process pool) or ``"ray"``.
        workers: parallel cells (default: the CPU count; Ray: the cluster's CPUs).
        address: a Ray cluster (``"ray://HEAD:10001"``, or ``"auto"``); only with ``backend="ray"``.
        progress: a progress bar counting the cells (stderr).
        retry_failed: re-run the cells found failed or diverged (default: a finished cell,
            failed or not, is not recomputed).
        overwrite: empty the sweep folder first (every cell is recomputed).
        cell_files: ``"all"`` keeps each cell's whole results folder; ``"metrics"`` keeps only its
            config.yaml, metrics.json and cell.json (large sweeps: plots and replays add up).

    Returns:
        :class:`SweepResult`.
    """
    t_start = time.perf_counter()
    if backend not in BACKENDS:
        raise ConfigError(f"sweep backend={backend!r}; allowed: {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError(f"sweep address={address!r} needs backend='ray' (got {backend!r})")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"sweep workers={workers!r} must be an integer >= 1")
    if cell_files not in ("all", "metrics"):
        raise ConfigError(f"sweep cell_files={cell_files!r}; allowed: all, metrics")
    spec, cells = plan_sweep(experiment, grid, seeds=seeds, seed_key=seed_key, overrides=overrides,
                             duration=duration, config_file=config_file)
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError("sweep backend='ray' needs Ray: pip install 'dnnism_drake[sweep]' "
                              "(or use backend='local')") from None
    out = Path(out) if out is not None else Path("results") / f"sweep-{spec.experiment.replace(':', '-')}"
    out = _prepare_sweep_dir(out, overwrite)
    (out / "sweep.json").write_text(json.dumps({**dataclasses.asdict(spec), "cells": len(cells)}, indent=2) + "\n")

    cells_dir = out / "cells"
    existing = {p.name.split("-", 1)[-1]: p for p in cells_dir.iterdir() if p.is_dir() and "-" in p.name}
    done, todo = {}, []
    for cell in cells:
        folder = existing.get(cell.key)
        if folder is not None and folder.name != cell.folder:   # the grid changed: same config, new index
            folder.rename(cells_dir / cell.folder)
        record, metrics = _read_cell(cells_dir / cell.folder)
        if record is not None and record.get("key") == cell.key and (
                record.get("status") == "ok" or (record.get("status") in ("failed", "diverged") and not retry_failed)):
            done[cell.index] = (record, metrics)
        else:
            todo.append(cell)
    reused = len(done)
    bar = _progress_bar(len(cells), reused, f"sweep {spec.experiment}", progress)
    failed = [sum(1 for r, _ in done.values() if r.get("status") != "ok")]   # for the bar

    def finish(cell: Cell, record: dict) -> None:
        folder = cells_dir / cell.folder
        _save_record(folder, cell, spec.experiment, record)
        rec, metrics = _read_cell(folder)
        done[cell.index] = (rec or record, metrics)
        failed[0] += done[cell.index][0].get("status") != "ok"
        if bar is not None:
            bar.update(1)
            if failed[0]:
                bar.set_postfix(failed=failed[0])

    try:
        if todo:
            if backend == "local":
                _run_local(spec.experiment, todo, cells_dir, workers, cell_files, finish)
            else:
                _run_ray(spec.experiment, todo, cells_dir, workers, address, cell_files, finish)
    finally:
        if bar is not None:
            bar.close()
        rows, timing = [], []
        for cell in cells:
            if cell.index in done:
                r, t = _row(cell, *done[cell.index])
                rows.append(r)
                timing.append(t)
        table = write_csv(out / "results.csv", rows)
        write_csv(out / "timing.csv", timing)
        _write_parquet(out / "results.parquet", rows)
    return SweepResult(dir=out, rows=rows, table=table, cells=cells, computed=len(todo), reused=reused,
                       wall_time_s=time.perf_counter() - t_start)


def _run_local(experiment: str, todo: list[Cell], cells_dir: Path, workers, cell_files, finish) -> None:
    import concurrent.futures as cf
    import multiprocessing as mp

    workers = min(workers or os.cpu_count() or 1, len(todo))
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)   # inherited by the spawned workers before they import numpy
    try:
        pending = list(todo)
        while pending:
            with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                        initializer=_worker_init) as pool:
                futures = {pool.submit(run_cell, experiment, c.config_yaml, str(cells_dir / c.folder),
                                       cell_files=cell_files): c for c in pending}
                pending, finished = [], set()
                for fut in cf.as_completed(futures):
                    cell = futures[fut]
                    try:
                        record = fut.result()
                    except cf.process.BrokenProcessPool:
                        # a worker died (segfault, out of memory). With one worker the culprit is the
                        # first unfinished cell (cells start in order); with more, the unfinished cells
                        # run again one at a time, which finds it
                        unfinished = sorted((c for c in futures.values() if c.index not in finished),
                                            key=lambda c: c.index)
                        if workers == 1:
                            finish(unfinished[0], {"status": "failed", "wall_time_s": None,
                                                   "error": "worker process died (a crash or out of memory)"})
                            unfinished = unfinished[1:]
                        pending, workers = unfinished, 1
                        break
                    finished.add(cell.index)
                    finish(cell, record)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: Ray's usage-statistics report would go to the network: never at run time. A released Ray
#: already turns it off in a local ``ray.init``; a nightly wheel asks, and the processes a
#: cluster starts read this variable, so it is set explicitly.
RAY_ENV = {"RAY_USAGE_STATS_ENABLED": "0"}


def _run_ray(experiment: str, todo: list[Cell], cells_dir: Path, workers, address, cell_files, finish) -> None:
    os.environ.update(RAY_ENV)   # read by ray.init (and by the processes it starts)
    import ray

    started = False
    if not ray.is_initialized():
        kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False,
                      runtime_env={"env_vars": {**WORKER_ENV, **RAY_ENV}})
        if address is not None:
            kwargs["address"] = address
        elif workers is not None:
            kwargs["num_cpus"] = workers
        ray.init(**kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        # files travel back through Ray when a worker may be on another machine
        ship = address is not None or sum(1 for n in ray.nodes() if n.get("Alive")) > 1
        # at most `workers` tasks in flight (all of them when not given: Ray schedules by num_cpus)
        queue, refs, waiting = list(todo), {}, []
        limit = workers or len(todo)

        def submit():
            while queue and len(waiting) < limit:
                c = queue.pop(0)
                ref = remote.remote(experiment, c.config_yaml, str(cells_dir / c.folder), cell_files=cell_files,
                                    ship_files=ship)
                refs[ref] = c
                waiting.append(ref)

        submit()
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for ref in ready:
                cell = refs.pop(ref)
                try:
                    record = ray.get(ref)
                except Exception as err:   # noqa: BLE001 - the task's worker died
                    record = {"status": "failed", "error": f"Ray task failed: {one_line_error(err)}",
                              "wall_time_s": None}
                finish(cell, record)
            submit()
    finally:
        if started:
            ray.shutdown()
