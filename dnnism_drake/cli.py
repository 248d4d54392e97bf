"""The ``dnnism-drake`` command line: list, run and show experiments.

Bad input (an unknown experiment or field, a wrong type, a negative step, a missing
folder) prints one line on stderr and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from dnnism_drake.errors import ConfigError, SimulationError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage otherwise)
        print(f"dnnism-drake: {message}", file=sys.stderr)
        raise SystemExit(2)


def _build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="dnnism-drake", description="DNN-ISM experiments in Drake.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="list the experiments, one line each")
    r = sub.add_parser("run", help="run one experiment and write its results folder")
    r.add_argument("name", help="experiment name (see `dnnism-drake list`)")
    r.add_argument("--out", type=Path, default=None, help="results folder (default results/NAME)")
    r.add_argument("--duration", type=float, default=None, help="simulated seconds (overrides the config)")
    r.add_argument("--config", type=Path, default=None, help="YAML file with config values")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set controller.rho1=0.2 (repeatable)")
    r.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    s = sub.add_parser("show", help="print a run's metrics as a table")
    s.add_argument("dir", type=Path, help="a results folder written by `run`")
    return p


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def format_metrics(metrics: dict) -> str:
    """Formats metrics as an aligned two-column table; lists of dicts become sub-tables."""
    lines = []
    scalars = {k: v for k, v in metrics.items() if not isinstance(v, (list, dict))}
    width = max([len(k) for k in scalars] + [6])
    for k, v in scalars.items():
        lines.append(f"{k:<{width}}  {_fmt(v)}")
    for k, v in metrics.items():
        if isinstance(v, list) and v and all(isinstance(r, dict) for r in v):
            cols = list(dict.fromkeys(c for r in v for c in r))
            cells = [[_fmt(r.get(c, "")) for c in cols] for r in v]
            widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
            lines.append("")
            lines.append(f"{k}:")
            lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(cols, widths)))
            for row in cells:
                lines.append("  " + "  ".join(x.ljust(w) for x, w in zip(row, widths)))
        elif isinstance(v, (list, dict)):
            lines.append(f"{k:<{width}}  {v}")
    return "\n".join(lines)


def _cmd_list() -> int:
    from dnnism_drake.experiments import list_experiments

    items = list_experiments()
    width = max(len(n) for n, _ in items) if items else 0
    for name, summary in items:
        print(f"{name:<{width}}  {summary}")
    return 0


def run_experiment(name: str, *, out: Path | None = None, duration: float | None = None,
                   config_file: Path | None = None, overrides: list[str] = (),
                   progress: bool = True):
    """Runs experiment ``name`` and writes its results folder; returns (metrics, folder)."""
    from dnnism_drake.experiments import (Results, apply_overrides, find_experiment,
                                          load_config, validate_config)

    exp = find_experiment(name)
    config = exp.config_type()
    if config_file is not None:
        config = load_config(exp.config_type, filename=config_file)
    if duration is not None:
        overrides = [f"duration={duration!r}", *overrides]
    config = apply_overrides(config, list(overrides))
    validate_config(config)
    results = Results(out if out is not None else Path("results") / name)
    results.save_config(config)
    t0 = time.perf_counter()
    metrics = exp.run(config, results, progress)
    metrics = dict(metrics)
    metrics.setdefault("wall_time_s", time.perf_counter() - t0)
    results.save_metrics(metrics)
    return metrics, results


def _cmd_run(args) -> int:
    metrics, results = run_experiment(args.name, out=args.out, duration=args.duration,
                                      config_file=args.config, overrides=args.overrides,
                                      progress=not args.no_progress)
    print(format_metrics(metrics))
    print(f"\nresults written to {results.dir}")
    for fig in results.figures:
        print(f"  plot: {fig}")
    return 0


def _cmd_show(args) -> int:
    from dnnism_drake.experiments.results import load_metrics

    print(format_metrics(load_metrics(args.dir)))
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        if args.command == "list":
            return _cmd_list()
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "show":
            return _cmd_show(args)
    except (ConfigError, SimulationError) as err:
        print(f"dnnism-drake: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dnnism-drake: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
