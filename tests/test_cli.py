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
    import diagrams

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


def test_show_of_a_missing_folder_is_one_line_exit_2(tmp_path):
    err = _one_line_error(cli("show", tmp_path / "nothing-here"))
    assert "metrics.json" in err


def test_run_writes_config_metrics_npz_and_pngs(smc_run):
    out, proc = smc_run
    for name in ("config.yaml", "metrics.json", "timeseries.npz", "sigma_window.png", "states.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert "duration: 7.0" in (out / "config.yaml").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["window_s"] == [6.0, 7.0]
    assert [r["rho"] for r in metrics["runs"]] == [0.15, 0.25, 0.5, 0.75]
    assert all(r["max_abs_sigma_6_20"] > 0 for r in metrics["runs"])
    assert metrics["wall_time_s"] > 0
    with np.load(out / "timeseries.npz") as z:
        assert z["sigma"].shape == (4, 7000)
    assert "results written to" in proc.stdout and "max_abs_sigma_6_20" in proc.stdout
    # the config written by the run loads back and reproduces itself
    from diagrams.duffing_smc import DuffingSmcConfig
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
