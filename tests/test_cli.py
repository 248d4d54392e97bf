"""The ``dnnism-drake`` command line, run as a subprocess (``python -m dnnism_drake.cli``)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "dnnism_drake.cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "MPLBACKEND": "Agg"})


def _one_line_error(proc):
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    err = proc.stderr.strip()
    assert err.startswith("dnnism-drake: ") and "\n" not in err and "Traceback" not in proc.stderr, proc.stderr
    return err


@pytest.fixture(scope="module")
def smc_run(tmp_path_factory):
    """One 7 s run of duffing-smc (the window [6, 20] s is clipped to [6, 7] s)."""
    out = tmp_path_factory.mktemp("cli") / "duffing"
    proc = cli("run", "duffing-smc", "--out", out, "--duration", 7, "--no-progress")
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_list_names_every_registered_experiment():
    proc = cli("list")
    assert proc.returncode == 0, proc.stderr
    from dnnism_drake import diagrams

    lines = proc.stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == list(diagrams.EXPERIMENTS)
    (smc,) = [ln for ln in lines if ln.startswith("duffing-smc ")]
    assert "Fig. 5.4" in smc


def test_unknown_experiment_is_one_line_exit_2():
    err = _one_line_error(cli("run", "no-such-thing"))
    assert "no-such-thing" in err and "duffing-smc" in err


@pytest.mark.parametrize("args, needle", [
    (["--set", "nosuch=1"], "'nosuch'"),
    (["--set", "duration=abc"], "expected float"),
    (["--set", "rhos=0.5"], "expected list[float]"),
    (["--set", "period=-1e-4"], "period"),
    (["--duration", "-1"], "duration"),
    (["--duration", "abc"], "invalid float"),
    (["--config", "/nonexistent/c.yaml"], "does not exist"),
])
def test_bad_input_is_one_line_exit_2(args, needle, tmp_path):
    err = _one_line_error(cli("run", "duffing-smc", "--out", tmp_path / "x", *args))
    assert needle in err
    assert not (tmp_path / "x" / "metrics.json").exists()


def test_a_closed_pipe_is_not_a_traceback():
    """`dnnism-drake run --help | head -1`: the reader closes the pipe early; no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "dnnism_drake.cli", "run", "--help"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                                 # as `head` does, here before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0 and "Traceback" not in err, err


def test_show_of_a_missing_folder_is_one_line_exit_2(tmp_path):
    err = _one_line_error(cli("show", tmp_path / "nothing-here"))
    assert "metrics.json" in err


def test_run_writes_config_metrics_npz_and_pngs(smc_run):
    import matplotlib.image

    out, proc = smc_run
    for name in ("config.yaml", "metrics.json", "timeseries.npz"):
        assert (out / name).is_file(), name
    for name in ("sigma_window.png", "states.png"):   # real images, not empty files
        img = matplotlib.image.imread(out / name)
        assert img.ndim == 3 and min(img.shape[:2]) > 100 and img.std() > 0.01, name
    assert "duration: 7.0" in (out / "config.yaml").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["window_s"] == [6.0, 7.0]
    assert [r["rho"] for r in metrics["runs"]] == [0.15, 0.25, 0.5, 0.75]
    assert "wall_time_s" in metrics   # written by the CLI when the experiment does not
    peaks = [r["max_abs_sigma_6_20"] for r in metrics["runs"]]
    with np.load(out / "timeseries.npz") as z:
        assert z["sigma"].shape == (4, 7000)
        window = (z["t"] >= 6.0) & (z["t"] <= 7.0)
        saved_peaks = np.abs(z["sigma"][:, window]).max(axis=1)
    # the metric is taken on every sample, the saved series on every 10th: never smaller
    assert np.all(np.asarray(peaks) >= saved_peaks), (peaks, saved_peaks)
    # a larger SMC gain gives a smaller |sigma| on the window (Fig. 5.4's ordering)
    assert np.all(np.diff(peaks) < 0), peaks
    assert "results written to" in proc.stdout and "max_abs_sigma_6_20" in proc.stdout
    # the config written by the run loads back and reproduces itself
    from dnnism_drake.diagrams.duffing_smc import DuffingSmcConfig
    from dnnism_drake.experiments import dump_config, load_config

    cfg = load_config(DuffingSmcConfig, filename=out / "config.yaml")
    assert cfg.duration == 7.0 and dump_config(cfg) == (out / "config.yaml").read_text()


def test_show_prints_the_metrics_table(smc_run):
    out, _ = smc_run
    proc = cli("show", out)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "runs:" in text and "max_abs_sigma_6_20" in text and "sliding_gain_bound" in text
    rows = [ln.split() for ln in text.splitlines() if ln.strip().startswith(("0.15", "0.25", "0.5 ", "0.75"))]
    assert [r[0] for r in rows] == ["0.15", "0.25", "0.5", "0.75"]


# ---------------------------------------------------------------- discovery: config, run --help
from dnnism_drake.experiments import list_experiments  # noqa: E402

NAMES = [name for name, _ in list_experiments()]


def _commented_keys(text: str) -> dict[str, list[str]]:
    """{dotted path: the comment lines right above it} for every mapping key of the YAML
    (keys inside sequences are skipped); an independent re-parse of the printed text."""
    out, stack, comments, in_seq = {}, [], [], None
    for line in text.splitlines():
        stripped = line.lstrip(" ")
        indent = len(line) - len(stripped)
        if not stripped:
            comments = []
            continue
        if stripped.startswith("#"):
            comments.append(stripped[1:].strip())
            continue
        if in_seq is not None and indent >= in_seq and (stripped.startswith("-") or indent > in_seq):
            comments = []
            continue
        in_seq = None
        if stripped.startswith("- "):
            in_seq = indent
            comments = []
            continue
        if ":" not in stripped:
            continue        # the continuation of a long flow value the emitter wrapped ([..., \n 0.785])
        key = stripped.split(":", 1)[0]
        stack = [(i, k) for i, k in stack if i < indent] + [(indent, key)]
        out[".".join(k for _, k in stack)] = comments
        comments = []
    return out


@pytest.mark.parametrize("name", NAMES)
def test_config_yaml_has_a_comment_per_field_and_loads_back_equal(name):
    from dnnism_drake.cli import commented_config, config_fields
    from dnnism_drake.experiments import find_experiment, load_config

    exp = find_experiment(name)
    config = exp.config_type()
    text = commented_config(config, header="a header\nof two lines")
    assert load_config(exp.config_type, data=text) == config
    keys = _commented_keys(text)
    leaves = [f for f in config_fields(config) if f.default is not None]   # None is not dumped
    assert leaves
    for f in leaves:
        assert f.path in keys, f.path
        # the comment above the key is the field's documentation, word for word
        assert " ".join(keys[f.path]) == (f.doc or "(undocumented)"), f.path
    # every key has its comment, nested configs' keys too (`controller:`, `controller.gain:`)
    assert all(keys.values()), [k for k, v in keys.items() if not v]
    assert text.startswith("# a header\n# of two lines\n\n")


@pytest.mark.parametrize("name", NAMES)
def test_every_config_field_is_documented(name):
    """CONTRIBUTING: every field's docstring line carries its meaning (and the reason for its
    default); `dnnism-drake config NAME` prints them."""
    from dnnism_drake.cli import config_fields
    from dnnism_drake.experiments import find_experiment

    missing = [f.path for f in config_fields(find_experiment(name).config_type()) if not f.doc]
    assert not missing, f"{name}: fields without a docstring entry: {missing}"


def test_field_docs_reads_attributes_args_grouped_names_and_attribute_docstrings():
    import dataclasses as dc

    from dnnism_drake.cli import commented_config, config_fields, field_docs

    @dc.dataclass
    class Leaf:
        """A leaf.

        Args:
            gain: the gain, with a ``code`` word
                continued on the next line (:func:`~pkg.mod.preset`).
        """

        gain: float = 1.0
        width: int = 3
        """Width of the thing (attribute docstring)."""

    @dc.dataclass
    class Top:
        """Top.

        Attributes:
            duration: simulated time [s].
            a, b: two numbers sharing one line.
            leaf: the nested leaf.

        Notes:
            not_a_field: this section is not read.
        """

        duration: float = 2.0
        a: float = 0.5
        b: list[float] = dc.field(default_factory=lambda: [1.0, 2.0])
        leaf: Leaf = dc.field(default_factory=Leaf)
        rows: list[list[float]] = dc.field(default_factory=lambda: [[1.0], [2.0]])

    assert field_docs(Leaf) == {"gain": "the gain, with a `code` word continued on the next line (`pkg.mod.preset`).",
                                "width": "Width of the thing (attribute docstring)."}
    docs = field_docs(Top)
    assert docs == {"duration": "simulated time [s].", "a": "two numbers sharing one line.",
                    "b": "two numbers sharing one line.", "leaf": "the nested leaf."}
    assert [(f.path, f.type) for f in config_fields(Top())] == [
        ("duration", "float"), ("a", "float"), ("b", "list[float]"), ("leaf.gain", "float"),
        ("leaf.width", "int"), ("rows", "list[list[float]]")]
    text = commented_config(Top())
    assert "  # the gain, with a `code` word continued on the next line (`pkg.mod.preset`).\n  gain: 1.0\n" in text
    assert "# (undocumented)\nrows:\n- [1.0]\n" in text
    from dnnism_drake.experiments import load_config

    assert load_config(Top, data=text) == Top()


def test_config_command_prints_yaml_that_run_reads_back(tmp_path):
    from dnnism_drake.diagrams.duffing_smc import DuffingSmcConfig
    from dnnism_drake.experiments import load_config

    proc = cli("config", "duffing-smc", "--set", "rhos=[0.5]")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("# Default config of `duffing-smc`")
    (tmp_path / "c.yaml").write_text(proc.stdout)
    cfg = load_config(DuffingSmcConfig, filename=tmp_path / "c.yaml")
    assert cfg == DuffingSmcConfig(rhos=[0.5])


@pytest.mark.parametrize("args, needle", [
    (["config", "no-such-thing"], "no-such-thing"),
    (["config", "duffing-smc", "--set", "nosuch=1"], "'nosuch'"),
    (["run", "no-such-thing", "--help"], "no-such-thing"),
])
def test_discovery_errors_are_one_line_exit_2(args, needle):
    assert needle in _one_line_error(cli(*args))


def test_run_name_help_lists_every_field_with_type_and_default():
    from dnnism_drake.diagrams.duffing_smc import DuffingSmcConfig
    from dnnism_drake.cli import config_fields

    proc = cli("run", "duffing-smc", "--help")
    assert proc.returncode == 0, proc.stderr
    rows = {ln.split()[0]: ln.split() for ln in proc.stdout.split("fields of duffing-smc", 1)[1].splitlines()[1:]
            if ln.strip()}
    fields = config_fields(DuffingSmcConfig())
    assert set(rows) == {f.path for f in fields}
    for f in fields:
        assert rows[f.path][1] == f.type, f.path
    assert rows["period"][2] == "0.0001" and rows["plant.x0"][2:4] == ["[0.0,", "0.0]"]
    assert rows["fixed_step"][2] == "true"   # YAML spelling, as --set takes it
    generic = cli("run", "--help")
    assert generic.returncode == 0 and "dnnism-drake config NAME" in generic.stdout


def _help_texts() -> dict[str, str]:
    texts = {}
    for args in (["--help"], ["run", "--help"], ["config", "--help"], ["show", "--help"], ["list", "--help"]):
        proc = cli(*args)
        assert proc.returncode == 0, (args, proc.stderr)
        texts[" ".join(args)] = proc.stdout
    return texts


def _readme_commands() -> str:
    import re

    blocks = re.findall(r"```bash\n(.*?)```", (REPO / "README.md").read_text(), flags=re.S)
    return "\n".join(blocks)


def _check_example(line: str):
    """Applies the --duration/--set of one `dnnism-drake run NAME ...` line to NAME's default
    config (the validation `run` does before simulating); returns the overrides."""
    import re
    import shlex

    from pydrake.common.yaml import yaml_load

    from dnnism_drake.experiments import apply_overrides, find_experiment

    m = re.search(r"dnnism-drake run (\S+)(.*)", line)
    assert m, line
    name, tokens = m.group(1), shlex.split(m.group(2).split("#")[0])
    overrides = []
    for flag, value in zip(tokens, tokens[1:]):
        if flag == "--set":
            overrides.append(value)
        elif flag == "--duration":
            overrides.append(f"duration={float(value)!r}")
    cfg = apply_overrides(find_experiment(name).config_type(), overrides)
    for item in overrides:   # and each took effect
        key, value = item.split("=", 1)
        got = cfg
        for part in key.split("."):
            got = getattr(got, part)
        assert got == yaml_load(data=f"v: {value}")["v"], (line, key, got)
    return overrides


def test_every_run_example_in_the_help_and_the_readme_validates():
    import re

    texts = _help_texts()
    texts["README.md"] = _readme_commands()
    checked = 0
    for where, text in texts.items():
        for line in text.splitlines():
            if re.search(r"--set\s+[a-z_][\w.]*=", line):   # an example (not the KEY=VALUE metavar)
                # a --set example must name its experiment, so that it can be checked (and copied)
                assert "dnnism-drake run " in line, (where, line)
            if re.search(r"dnnism-drake run [a-z]", line):
                _check_example(line)
                checked += 1
    assert checked >= 4
    assert any("controller.gain.rho1" in t for t in texts.values())


# ---------------------------------------------------------------- the end-of-run summary
def test_summary_row_bounds_and_not_applicable():
    from dnnism_drake.errors import ConfigError
    from dnnism_drake.experiments import summary_row

    assert summary_row("a", 1e-3, at_most=2e-3) == {"figure": "a", "value": 1e-3, "target": "<= 0.002", "pass": True}
    assert summary_row("a", 3e-3, at_most=2e-3)["pass"] is False
    assert summary_row("b", 0.5, at_least=1.0)["pass"] is False
    assert summary_row("c", 2.0, at_least=1.0, at_most=3.0) == {"figure": "c", "value": 2.0,
                                                                "target": "<= 3 and >= 1", "pass": True}
    assert summary_row("d", None, at_most=1.0)["pass"] is None           # not measured: n.a.
    assert summary_row("e", float("nan"), at_most=1.0)["pass"] is False  # undefined (diverged): FAIL
    assert summary_row("f", np.float64(2.0), "about 5", np.bool_(False)) == {
        "figure": "f", "value": 2.0, "target": "about 5", "pass": False}
    assert summary_row("g", 7)["value"] == 7 and summary_row("g", 7)["pass"] is None
    for bad in (dict(figure="", value=1.0), dict(figure="x", value="1"), dict(figure="x", value=True),
                dict(figure="x", value=1.0, passed=True, at_most=2.0)):
        with pytest.raises(ConfigError):
            summary_row(**bad)


def test_format_summary_aligns_columns_and_counts():
    from dnnism_drake.cli import format_summary
    from dnnism_drake.experiments import summary_row

    rows = [summary_row("max |sigma| after 2 s", 1.6e-3, at_most=2e-3),
            summary_row("mean rho ratio", 0.95, at_most=0.9),
            summary_row("t1", 0.9)]
    lines = format_summary(rows).splitlines()
    assert lines[0].split() == ["figure", "value", "target", "result"]
    body = lines[2:5]
    assert [ln.split()[-1] for ln in body] == ["PASS", "FAIL", "n.a."]
    col = lines[0].index("result")
    assert all(ln[col:].split()[0] in ("PASS", "FAIL", "n.a.") for ln in body)
    assert "0.0016" in body[0] and "<= 0.002" in body[0]
    assert lines[-1] == "1 of 2 checks pass; FAIL: mean rho ratio"
    with pytest.raises(TypeError, match="keys"):
        format_summary([{"figure": "x"}])


FAKE_EXPERIMENTS = '''
import dataclasses
import warnings

import numpy as np

from dnnism_drake.experiments import Experiment, summary_row


@dataclasses.dataclass
class FakeConfig:
    """A fake experiment.

    Attributes:
        duration: simulated time [s].
        loops: how often the first overflow site runs.
    """

    duration: float = 1.0
    loops: int = 50


def _overflow_exp():
    return np.exp(np.array([1000.0]))


def _overflow_mul():
    return np.array([1e308]) * 10.0


def run(config, results, progress):
    from matplotlib.figure import Figure

    for _ in range(config.loops):
        _overflow_exp()
    _overflow_mul()
    warnings.warn("a note for the user", UserWarning)
    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    results.save_figure(fig, "curve")
    results.path("replay.html").write_text("<html></html>")
    return {"sigma_max": 1e-3, "rho_mean": 4.2, "secret_metric_xyz": 7.0, "runs": [{"rho": 0.5, "peak": 1.0}]}


def summarize(m):
    return [summary_row("max |sigma|", m["sigma_max"], at_most=2e-3),
            summary_row("mean rho", m["rho_mean"], at_most=4.0),
            summary_row("t1 [s]", None, "reported only")]


def broken(m):
    return [{"figure": "half a row"}]


EXPERIMENTS = {
    "fake": Experiment("fake", "a fake", FakeConfig, run, summarize=summarize),
    "fake-plain": Experiment("fake-plain", "no summary", FakeConfig, run),
    "fake-broken": Experiment("fake-broken", "a bad summary", FakeConfig, run, summarize=broken),
}
'''

DRIVER = '''
import sys
sys.path.insert(0, sys.argv[1])
import fake_experiments
import dnnism_drake.experiments as E
real = E.find_experiment
E.find_experiment = lambda name: fake_experiments.EXPERIMENTS.get(name) or real(name)
import dnnism_drake.experiments.runner as R   # run_experiment looks experiments up there
R.find_experiment = E.find_experiment
from dnnism_drake.cli import main
raise SystemExit(main(sys.argv[2:]))
'''


def fake_cli(tmp_path, *args):
    (tmp_path / "fake_experiments.py").write_text(FAKE_EXPERIMENTS)
    return subprocess.run([sys.executable, "-c", DRIVER, str(tmp_path), *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=120, env={**os.environ, "MPLBACKEND": "Agg"})


def test_run_with_a_summary_prints_the_table_and_where_the_files_went(tmp_path):
    out = tmp_path / "out"
    proc = fake_cli(tmp_path, "run", "fake", "--out", out, "--no-progress")
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "secret_metric_xyz" not in text and "runs:" not in text          # no metrics dump ...
    assert json.loads((out / "metrics.json").read_text())["secret_metric_xyz"] == 7.0   # ... it is on disk
    lines = text.splitlines()
    (head,) = [i for i, ln in enumerate(lines) if ln.split() == ["figure", "value", "target", "result"]]
    assert [ln.split()[-1] for ln in lines[head + 2:head + 5]] == ["PASS", "FAIL", "n.a."]
    assert "1 of 2 checks pass; FAIL: mean rho" in text
    assert f"results: {out}/" in text
    assert any(ln.startswith("plots:") and "curve.png" in ln for ln in lines)
    assert any(ln.startswith("replay:") and str(out / "replay.html") in ln for ln in lines)
    assert len(lines) < 15


def test_numerical_warnings_become_one_line_on_stderr(tmp_path):
    proc = fake_cli(tmp_path, "run", "fake", "--out", tmp_path / "out", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "overflow" not in proc.stdout
    (line,) = [ln for ln in proc.stderr.splitlines() if "overflow" in ln]   # no spill: one line in all
    # two overflowing code sites (the first one run 50 times): Python reports each site once
    assert line.startswith("dnnism-drake: 2 numerical warnings during the run (first: RuntimeWarning: "
                           "overflow encountered in exp at fake_experiments.py:"), line
    assert "a note for the user" in proc.stderr   # other warnings are not swallowed


def test_run_without_a_summary_keeps_the_metrics_table(tmp_path):
    proc = fake_cli(tmp_path, "run", "fake-plain", "--out", tmp_path / "out", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "secret_metric_xyz" in proc.stdout and "results written to" in proc.stdout
    assert "figure" not in proc.stdout.split()
    assert sum("numerical warnings" in ln for ln in proc.stderr.splitlines()) == 1


def test_a_broken_summary_falls_back_to_the_metrics_and_exits_1(tmp_path):
    out = tmp_path / "out"
    proc = fake_cli(tmp_path, "run", "fake-broken", "--out", out, "--no-progress")
    assert proc.returncode == 1
    (err,) = [ln for ln in proc.stderr.splitlines() if ln.startswith("dnnism-drake: the summary")]
    assert err.startswith("dnnism-drake: the summary of fake-broken failed (TypeError: summary row")
    assert "Traceback" not in proc.stderr
    assert "secret_metric_xyz" in proc.stdout and (out / "metrics.json").is_file()


def test_format_summary_aligns_by_terminal_columns():
    """A combining mark (the hat of f̂) takes no column: the result column stays aligned."""
    from dnnism_drake.cli import format_summary
    from dnnism_drake.experiments import summary_row

    lines = format_summary([summary_row("RMS ||f̂ − f2||", 0.5, at_most=1.0),
                            summary_row("RMS ||f - f2||", 0.5, at_most=1.0)]).splitlines()
    import unicodedata

    visible = [ln.replace("\u0302", "") for ln in lines[2:4]]
    assert "\u0302" in lines[2] and unicodedata.combining("\u0302")
    assert visible[0].index("PASS") == visible[1].index("PASS") == lines[0].index("result")


# ---------------------------------------------------------------- the results folder (issue 14)
def test_a_folder_holding_a_run_is_refused_then_replaced_with_overwrite(tmp_path):
    out = tmp_path / "out"
    assert fake_cli(tmp_path, "run", "fake", "--out", out, "--no-progress").returncode == 0
    (out / "stale.png").write_bytes(b"not a plot of this run")
    first = (out / "metrics.json").read_text()
    proc = fake_cli(tmp_path, "run", "fake", "--out", out, "--no-progress")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"dnnism-drake: results folder {str(out)!r} already holds a run (its config.yaml / metrics.json); pass "
        "--overwrite to replace it, or --out another folder"]
    assert (out / "metrics.json").read_text() == first and (out / "stale.png").exists()   # untouched
    proc = fake_cli(tmp_path, "run", "fake", "--out", out, "--no-progress", "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert not (out / "stale.png").exists() and (out / "metrics.json").is_file()          # emptied first


def test_overwrite_never_empties_a_folder_that_holds_more_than_a_run(tmp_path):
    out = tmp_path / "out"
    assert fake_cli(tmp_path, "run", "fake", "--out", out, "--no-progress").returncode == 0
    (out / "thesis").mkdir()
    (out / "notes.tex").write_text("mine")
    proc = fake_cli(tmp_path, "run", "fake", "--out", out, "--no-progress", "--overwrite")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"dnnism-drake: results folder {str(out)!r} holds more than a run (notes.tex, thesis); not emptying it: "
        "remove them or use another --out"]
    assert (out / "notes.tex").read_text() == "mine" and (out / "metrics.json").is_file()


def test_an_output_folder_that_cannot_be_created_is_one_line(tmp_path):
    (tmp_path / "a_file").write_text("x")
    bad = tmp_path / "a_file" / "out"
    proc = fake_cli(tmp_path, "run", "fake", "--out", bad, "--no-progress")
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(f"dnnism-drake: cannot create the results folder {str(bad)!r}: "), line
    proc = fake_cli(tmp_path, "run", "fake", "--out", tmp_path / "a_file", "--no-progress")
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"dnnism-drake: results folder {str(tmp_path / 'a_file')!r} is a file; give --out a folder"


def test_a_bad_override_leaves_the_previous_run_alone(tmp_path):
    out = tmp_path / "out"
    assert fake_cli(tmp_path, "run", "fake", "--out", out, "--no-progress").returncode == 0
    before = sorted(p.name for p in out.iterdir())
    proc = fake_cli(tmp_path, "run", "fake", "--out", out, "--overwrite", "--set", "no_such_field=1")
    assert proc.returncode == 2 and "no_such_field" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == before                                 # validated first
