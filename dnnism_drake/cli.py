"""The ``dnnism-drake`` command line: list, run, sweep, show experiments and print their configs.

Bad input (an unknown experiment or field, a wrong type, a negative step, a missing
folder) prints one line on stderr and exits with status 2, without a traceback.

Discovery: ``dnnism-drake config NAME`` prints the default config of an experiment as YAML
with a comment above each field (taken from the config dataclasses' docstrings), and
``dnnism-drake run NAME --help`` lists the dotted field paths that ``--set`` accepts.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import math
import os
import re
import sys
import textwrap
import time
import typing
import warnings
from pathlib import Path

from dnnism_drake.errors import ConfigError, SimulationError

EXAMPLES = """\
examples:
  dnnism-drake list
  dnnism-drake config duffing-dnn-ism                      # the fields, with their meaning and default
  dnnism-drake run duffing-smc --out results/smc
  dnnism-drake run duffing-dnn-ism --duration 10 --set controller.gain.rho1=0.2
  dnnism-drake run duffing-smc --set rhos=[0.5] --set plant.x0=[0.5,0.0]
  dnnism-drake sweep duffing-dnn-ism --grid plant.eta_d=0.5,1,2 --seeds 3 --duration 20
  dnnism-drake show results/smc
"""

RUN_EPILOG = """\
Any config field can be set with --set PATH=VALUE (a dotted path; a YAML value: 0.2, true, [1, 2]).
`dnnism-drake run NAME --help` lists NAME's fields; `dnnism-drake config NAME` prints its
default config as commented YAML, which --config reads back after editing.

examples:
  dnnism-drake run duffing-dnn-ism --duration 10 --set controller.gain.rho1=0.2
  dnnism-drake run duffing-smc --set rhos=[0.5] --set plant.x0=[0.5,0.0] --out results/smc05
  dnnism-drake run panda-dnn-ism --duration 3 --no-progress
"""


SWEEP_EPILOG = """\
Each cell of the grid x seeds is one run with its own folder (OUT/cells/NNNN-KEY); the table
OUT/results.csv has one row per cell (the grid values, the seed, the status and every scalar
metric). Re-running the same command resumes: finished cells are not recomputed.

examples:
  dnnism-drake sweep duffing-dnn-ism --grid plant.eta_d=0.5,1,2 --seeds 3 --duration 20
  dnnism-drake sweep panda-tracking --grid panda.payload_mass=0,1,2,3 --seeds 5 --workers 2
  dnnism-drake sweep panda-tracking --grid panda.payload_mass=0,1,2,3 --backend ray --address ray://head:10001
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage otherwise)
        print(f"dnnism-drake: {message}", file=sys.stderr)
        raise SystemExit(2)


class _RunHelp(argparse.Action):
    """``run [NAME] --help``: the usual help, then the fields of NAME when it was given."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        parser.print_help()
        name = getattr(namespace, "name", None)
        if name:
            from dnnism_drake.experiments import find_experiment

            try:
                exp = find_experiment(name)
            except ConfigError as err:
                print(f"dnnism-drake: {err}", file=sys.stderr)
                parser.exit(2)
            print(f"\nfields of {name} ({exp.config_type.__name__}; --set PATH=VALUE):")
            print(format_fields(exp.config_type()))
        else:
            print("\nThe fields of an experiment: `dnnism-drake run NAME --help` or `dnnism-drake config NAME`.")
        parser.exit(0)


def _build_parser() -> argparse.ArgumentParser:
    raw = argparse.RawDescriptionHelpFormatter
    p = _Parser(prog="dnnism-drake", description="DNN-ISM experiments in Drake.", epilog=EXAMPLES,
                formatter_class=raw)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="list the experiments, one line each")
    r = sub.add_parser("run", help="run one experiment and write its results folder", add_help=False,
                       epilog=RUN_EPILOG, formatter_class=raw)
    r.add_argument("-h", "--help", action=_RunHelp, help="show this help and, after NAME, the fields of NAME")
    r.add_argument("name", help="experiment name (see `dnnism-drake list`)")
    r.add_argument("--out", type=Path, default=None, help="results folder (default results/NAME)")
    r.add_argument("--duration", type=float, default=None, help="simulated seconds (overrides the config)")
    r.add_argument("--config", type=Path, default=None, help="YAML file with config values")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field by its dotted path (repeatable; examples below)")
    r.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run already in the results folder (it is emptied first)")
    w = sub.add_parser("sweep", help="run an experiment over a grid of config values x seeds (local or Ray)",
                       epilog=SWEEP_EPILOG, formatter_class=raw)
    w.add_argument("name", help="experiment name (see `dnnism-drake list`) or module:ATTRIBUTE")
    w.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a config field and its values (repeatable; the grid is their product)")
    w.add_argument("--seeds", type=int, default=0, metavar="N",
                   help="run every grid point with the seeds 0 .. N-1 (the experiment's seed field)")
    w.add_argument("--seed-key", default=None, metavar="KEY",
                   help="the config field the seed goes to (default: the experiment's seed field)")
    w.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a fixed override of every cell (repeatable)")
    w.add_argument("--duration", type=float, default=None, help="simulated seconds of every cell")
    w.add_argument("--config", type=Path, default=None, help="YAML file every cell starts from")
    w.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local: a process pool on this machine (default); ray: Ray tasks")
    w.add_argument("--address", default=None, help="an existing Ray cluster (ray://HEAD:10001); needs --backend ray")
    w.add_argument("--workers", type=int, default=None, help="parallel cells (default: the CPU count)")
    w.add_argument("--out", type=Path, default=None, help="sweep folder (default results/sweep-NAME)")
    w.add_argument("--retry-failed", action="store_true", help="re-run the cells that failed or diverged")
    w.add_argument("--overwrite", action="store_true", help="empty the sweep folder first (recompute every cell)")
    w.add_argument("--cell-files", choices=["all", "metrics"], default="all",
                   help="keep each cell's whole folder (all) or only its config and metrics")
    w.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    c = sub.add_parser("config", help="print an experiment's default config as commented YAML")
    c.add_argument("name", help="experiment name (see `dnnism-drake list`)")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="print the config with these overrides applied (repeatable)")
    s = sub.add_parser("show", help="print a run's metrics as a table")
    s.add_argument("dir", type=Path, help="a results folder written by `run`")
    return p


# ---------------------------------------------------------------- config documentation

_ENTRY = re.compile(r"(?P<names>[A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*)\s*(?:\([^)]*\))?\s*:(?:\s+(?P<text>.*))?$")
_SECTIONS = ("Attributes:", "Args:")


def _docstring_section_docs(doc: str) -> dict[str, str]:
    """Entries of the Google-style ``Attributes:`` / ``Args:`` sections of a docstring.

    An entry is ``name: text`` (or ``a, b, c: text``, shared by the names, or
    ``name (type): text``); continuation lines are indented deeper than the entry.
    """
    docs: dict[str, list[str]] = {}
    lines = inspect.cleandoc(doc).splitlines()
    for i, line in enumerate(lines):
        if line.strip() not in _SECTIONS:
            continue
        base = len(line) - len(line.lstrip())
        entry_indent, current = None, None
        for ln in lines[i + 1:]:
            if not ln.strip():
                continue
            indent = len(ln) - len(ln.lstrip())
            if indent <= base:
                break
            m = _ENTRY.match(ln.strip())
            if m and (entry_indent is None or indent <= entry_indent):
                entry_indent = indent
                current = [m.group("text") or ""]
                for name in re.split(r"\s*,\s*", m.group("names")):
                    docs.setdefault(name, current)
            elif current is not None:
                current.append(ln.strip())
    return {k: " ".join(x for x in v if x) for k, v in docs.items()}


def _attribute_docstrings(cls) -> dict[str, str]:
    """Attribute docstrings: a string literal right after ``field: type = default``."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(inspect.cleandoc(nxt.value.value).split())
    return docs


@functools.lru_cache(maxsize=None)
def _field_docs(cls) -> dict[str, str]:
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object:
            continue
        if klass.__dict__.get("__doc__"):
            docs.update(_docstring_section_docs(klass.__dict__["__doc__"]))
        docs.update(_attribute_docstrings(klass))
    role = re.compile(r":(?:func|class|mod|meth|attr|data|exc|obj):`~?([^`]+)`")
    return {k: role.sub(r"`\1`", v.replace("``", "`")) for k, v in docs.items()}


def field_docs(cls) -> dict[str, str]:
    """``{field: doc}`` of a config dataclass, from its docstrings (and its bases').

    Reads the Google-style ``Attributes:`` (or ``Args:``) section of the class docstring and
    attribute docstrings (a string right after the field); RST double back-quotes become
    single ones and Sphinx roles (``:func:`x```) plain ``x`` in back-quotes. Fields without
    documentation are absent.
    """
    return dict(_field_docs(cls))


def _type_name(t) -> str:
    if isinstance(t, type) and not typing.get_args(t):
        return t.__name__
    origin, args = typing.get_origin(t), typing.get_args(t)
    if origin is typing.Union or (origin is not None and getattr(origin, "__name__", "") == "UnionType"):
        return " | ".join("None" if a is type(None) else _type_name(a) for a in args)
    if origin is not None:
        return f"{getattr(origin, '__name__', str(origin))}[{', '.join(_type_name(a) for a in args)}]"
    return str(t).replace("typing.", "")


def _yaml_scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml_scalar(x) for x in v) + "]"
    if isinstance(v, str) and v == "":
        return '""'
    return str(v)


@dataclasses.dataclass(frozen=True)
class ConfigField:
    """One leaf field of a config: its ``--set`` path, type name, default and documentation."""

    path: str
    type: str
    default: typing.Any
    doc: str


def config_fields(config, prefix: str = "") -> list[ConfigField]:
    """The leaf fields of ``config`` (depth first, in declaration order) with dotted paths.

    Nested config dataclasses are expanded (for a Union field, the type of its current
    value); every leaf path is one that ``--set PATH=VALUE`` accepts.
    """
    docs = field_docs(type(config))
    out = []
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        path = prefix + f.name
        if dataclasses.is_dataclass(value):
            out.extend(config_fields(value, path + "."))
        else:
            out.append(ConfigField(path, _type_name(f.type), value, docs.get(f.name, "")))
    return out


def _first_sentence(text: str, limit: int) -> str:
    """The first sentence (a full stop after a word of >= 4 letters, then a capital), cut to
    ``limit`` characters; abbreviations such as "Ch. 5", "App. A", "i.i.d." do not end it."""
    m = re.match(r"(.+?(?<=[A-Za-z0-9)\]]{4})\.)\s+(?=[A-Z(`\"])", text)
    s = m.group(1) if m else text
    return s if len(s) <= limit else s[: limit - 3].rstrip() + "..."


def format_fields(config) -> str:
    """An aligned table of ``config``'s leaf fields: path, type, default, one-line doc."""
    fields = config_fields(config)
    defaults = [_yaml_scalar(f.default) for f in fields]
    defaults = [d if len(d) <= 24 else d[:21] + "..." for d in defaults]
    wp = max(len(f.path) for f in fields)
    wt = max(len(f.type) for f in fields)
    wd = max(len(d) for d in defaults)
    rows = []
    for f, d in zip(fields, defaults):
        doc = _first_sentence(f.doc, max(30, 150 - wp - wt - wd)) if f.doc else "(undocumented)"
        rows.append(f"  {f.path:<{wp}}  {f.type:<{wt}}  {d:<{wd}}  {doc}")
    return "\n".join(rows)


_KEY = re.compile(r"(?P<key>[A-Za-z_]\w*):(\s|$)")


def commented_config(config, *, header: str | None = None, width: int = 96) -> str:
    """The YAML of ``config`` (``dump_config``) with each field's documentation as a
    ``#`` comment above it, at every nesting level; it loads back to an equal config.

    Keys inside YAML sequences (e.g. a list of dataclasses) are left uncommented.
    """
    from dnnism_drake.experiments import dump_config

    out = []
    if header:
        for ln in header.splitlines():
            out.extend("# " + w for w in (textwrap.wrap(ln, width - 2, break_on_hyphens=False) or [""]))
        out.append("")
    stack: list[tuple[int, typing.Any]] = [(-1, config)]   # (indent of the key, its value)
    for line in dump_config(config).splitlines():
        stripped = line.lstrip(" ")
        indent = len(line) - len(stripped)
        m = _KEY.match(stripped)
        if m and stripped[:1] != "-":
            while stack[-1][0] >= indent:
                stack.pop()
            parent = stack[-1][1]
            key = m.group("key")
            value = None
            if dataclasses.is_dataclass(parent) and key in {f.name for f in dataclasses.fields(parent)}:
                value = getattr(parent, key)
                doc = field_docs(type(parent)).get(key, "")
                ftype = {f.name: f.type for f in dataclasses.fields(parent)}[key]
                if typing.get_origin(ftype) is typing.Union and dataclasses.is_dataclass(value):
                    choices = [a.__name__ for a in typing.get_args(ftype) if dataclasses.is_dataclass(a)]
                    doc = (doc + " " if doc else "") + "(one of: " + ", ".join("!" + c for c in choices) + ")"
                if not doc:
                    doc = "(undocumented)"
                for wrapped in textwrap.wrap(doc, max(40, width - indent - 2), break_on_hyphens=False,
                                             break_long_words=False):
                    out.append(" " * indent + "# " + wrapped)
            stack.append((indent, value))
        out.append(line)
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------- end-of-run summary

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


def _check_row(row) -> None:
    import numbers

    keys = {"figure", "value", "target", "pass"}
    if not isinstance(row, dict) or set(row) != keys:
        raise TypeError(f"summary row {row!r} must be a dict with exactly the keys {sorted(keys)}")
    v = row["value"]
    if v is not None and (isinstance(v, bool) or not isinstance(v, numbers.Real)):
        raise TypeError(f"summary row {row['figure']!r}: value={v!r} must be a number or None")
    if row["pass"] is not None and not isinstance(row["pass"], bool):
        raise TypeError(f"summary row {row['figure']!r}: pass={row['pass']!r} must be True, False or None")


def _fmt_value(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _width(text: str) -> int:
    """Columns that ``text`` takes in a terminal: combining marks (the hat of f̂) take none,
    wide East Asian characters two."""
    import unicodedata

    return sum(0 if unicodedata.combining(ch) else 2 if unicodedata.east_asian_width(ch) in "WF" else 1
               for ch in text)


def _pad(text: str, width: int, right: bool = False) -> str:
    fill = " " * max(0, width - _width(text))
    return fill + text if right else text + fill


def format_summary(rows: list[dict]) -> str:
    """The end-of-run table: figure | value | target | PASS/FAIL/n.a., then a count line."""
    for row in rows:
        _check_row(row)
    header = ("figure", "value", "target", "result")
    cells = [(r["figure"], _fmt_value(r["value"]), r["target"] or "-",
              {True: "PASS", False: "FAIL", None: "n.a."}[r["pass"]]) for r in rows]
    widths = [max(_width(h), *(_width(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(_pad(h, w) for h, w in zip(header, widths)).rstrip(),
             "  ".join("-" * w for w in widths)]
    for c in cells:
        lines.append("  ".join(_pad(x, w, right=i == 1) for i, (x, w) in enumerate(zip(c, widths))).rstrip())
    checked = [r for r in rows if r["pass"] is not None]
    failed = [r for r in checked if not r["pass"]]
    verdict = (f"{len(checked) - len(failed)} of {len(checked)} checks pass"
               + (f"; FAIL: {', '.join(r['figure'] for r in failed)}" if failed else ""))
    lines.append(verdict)
    return "\n".join(lines)


def format_outputs(results_dir: Path) -> str:
    """Where a run's files went: the folder, the plots (*.png) and the replays (*.html)."""
    d = Path(results_dir)
    pngs = sorted(p.name for p in d.glob("*.png"))
    htmls = sorted(p.name for p in d.glob("*.html"))
    lines = [f"results: {d}/  (config.yaml, metrics.json; every metric: dnnism-drake show {d})"]
    if pngs:
        lines.append(f"plots:   {d}/*.png  ({len(pngs)}: {', '.join(pngs)})")
    for h in htmls:
        lines.append(f"replay:  {d / h}  (open in a browser)")
    return "\n".join(lines)


def _warning_line(caught: list) -> str | None:
    """One line for the numerical RuntimeWarnings caught during a run, or None."""
    numeric = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    if not numeric:
        return None
    first = numeric[0]
    where = f"{Path(first.filename).name}:{first.lineno}"
    return (f"dnnism-drake: {len(numeric)} numerical warning{'s' if len(numeric) != 1 else ''} during the run "
            f"(first: {first.category.__name__}: {str(first.message).strip()} at {where})")


# ---------------------------------------------------------------- commands

def _cmd_list() -> int:
    from dnnism_drake.experiments import list_experiments

    items = list_experiments()
    width = max(len(n) for n, _ in items) if items else 0
    for name, summary in items:
        print(f"{name:<{width}}  {summary}")
    return 0


def run_experiment(name: str, *, out: Path | None = None, duration: float | None = None,
                   config_file: Path | None = None, overrides: list[str] = (),
                   progress: bool = True, overwrite: bool = False):
    """Runs experiment ``name`` and writes its results folder; returns ``(metrics, results)``
    (see :func:`dnnism_drake.experiments.runner.run_experiment`, which this calls)."""
    from dnnism_drake.experiments.runner import run_experiment as _run

    return _run(name, out=out, duration=duration, config_file=config_file, overrides=overrides,
                progress=progress, overwrite=overwrite)


def _cmd_run(args) -> int:
    from dnnism_drake.experiments import find_experiment

    exp = find_experiment(args.name)
    t_start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        metrics, results = run_experiment(args.name, out=args.out, duration=args.duration,
                                          config_file=args.config, overrides=args.overrides,
                                          progress=not args.no_progress, overwrite=args.overwrite)
    for w in caught:   # re-emit anything that is not a numerical warning
        if not issubclass(w.category, RuntimeWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    line = _warning_line(caught)
    if line:
        print(line, file=sys.stderr)
    if exp.summarize is None:
        print(format_metrics(metrics))
        print(f"\nresults written to {results.dir}")
        for fig in results.figures:
            print(f"  plot: {fig}")
        return 0
    try:
        table = format_summary(exp.summarize(metrics))
    except Exception as err:  # a bug in the summary must not hide the results of a long run
        print(f"dnnism-drake: the summary of {args.name} failed ({type(err).__name__}: {err}); "
              "full metrics follow", file=sys.stderr)
        print(format_metrics(metrics))
        print(f"\nresults written to {results.dir}")
        return 1
    print(f"\n{args.name}: {time.perf_counter() - t_start:.0f} s wall time")
    print(table)
    print()
    print(format_outputs(results.dir))
    return 0


def _cmd_sweep(args) -> int:
    from dnnism_drake.experiments.sweep import run_sweep

    result = run_sweep(args.name, args.grid, seeds=args.seeds, seed_key=args.seed_key, overrides=args.overrides,
                       duration=args.duration, config_file=args.config, out=args.out, backend=args.backend,
                       workers=args.workers, address=args.address, progress=not args.no_progress,
                       retry_failed=args.retry_failed, overwrite=args.overwrite, cell_files=args.cell_files)
    n, bad = len(result.rows), result.failed
    print(f"{args.name}: {n} cells ({result.computed} run, {result.reused} reused), {len(bad)} failed or diverged, "
          f"{result.wall_time_s:.0f} s wall time")
    for r in bad[:10]:
        print(f"  cell {r['cell']}: {r['status']}: {r['error']}")
    if len(bad) > 10:
        print(f"  ... {len(bad) - 10} more (the status column of the table)")
    print(f"table:   {result.table}  (pandas.read_csv)")
    print(f"cells:   {result.dir / 'cells'}/")
    return 0


def _cmd_config(args) -> int:
    from dnnism_drake.experiments import apply_overrides, find_experiment

    exp = find_experiment(args.name)
    config = exp.config_type()
    if args.overrides:
        config = apply_overrides(config, list(args.overrides))
    header = (f"Default config of `{args.name}` ({exp.config_type.__name__})"
              + (f" with {' '.join(args.overrides)}" if args.overrides else "") + ".\n"
              f"Run with: dnnism-drake run {args.name} --config THIS_FILE, or change one field with "
              "--set PATH=VALUE (PATH: the dotted keys below).")
    sys.stdout.write(commented_config(config, header=header))
    return 0


def _cmd_show(args) -> int:
    from dnnism_drake.experiments.results import load_metrics

    print(format_metrics(load_metrics(args.dir)))
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except BrokenPipeError:
        # the reader of our stdout went away (`dnnism-drake list | head`): not an error of ours;
        # point stdout at devnull so that the interpreter's final flush does not raise again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _main(argv: list[str] | None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        if args.command == "list":
            return _cmd_list()
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "sweep":
            return _cmd_sweep(args)
        if args.command == "config":
            return _cmd_config(args)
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
