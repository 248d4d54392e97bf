"""The sweep (dnnism_drake.experiments.sweep): the grid, cells, resume, failures, determinism, backends."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from dnnism_drake.cli import main
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments.sweep import (
    flatten_metrics, is_timing_metric, parse_grid, plan_sweep, run_cell, run_sweep, split_values
)

HERE = Path(__file__).parent
TOY = "sweep_toy:EXPERIMENT"


@pytest.fixture
def toy(monkeypatch):
    """The toy experiment importable here and in the spawned workers (PYTHONPATH is inherited)."""
    import os
    import sys

    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    sys.modules.pop("sweep_toy", None)
    return TOY


def _table(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_split_values_respects_brackets_and_quotes():
    assert split_values("0.5,1, 2") == ["0.5", "1", "2"]
    assert split_values("[0, 1],[1.5, 0]") == ["[0, 1]", "[1.5, 0]"]
    assert split_values("'a,b',c") == ["'a,b'", "c"]
    assert split_values("{w: 8, d: 2},{w: 4, d: 1}") == ["{w: 8, d: 2}", "{w: 4, d: 1}"]


def test_parse_grid_errors():
    assert parse_grid(["a.b=1,2", "c=[0, 1],[1, 0]"]) == {"a.b": ["1", "2"], "c": ["[0, 1]", "[1, 0]"]}
    with pytest.raises(ConfigError, match=r"--grid 'ab' must look like dotted.key=v1,v2"):
        parse_grid(["ab"])
    with pytest.raises(ConfigError, match=r"--grid a: empty value in ''"):
        parse_grid(["a="])
    with pytest.raises(ConfigError, match=r"--grid a: empty value in '1,,2'"):
        parse_grid(["a=1,,2"])
    with pytest.raises(ConfigError, match="--grid a is given twice"):
        parse_grid(["a=1", "a=2"])


def test_plan_cells_order_seeds_and_resolved_values(toy):
    spec, cells = plan_sweep(toy, ["a=1,2,3", "fail_above=5,6"], seeds=2)
    assert len(cells) == 3 * 2 * 2
    # grid order, the last key fastest, then the seed
    assert [(c.values["a"], c.values["fail_above"], c.seed) for c in cells[:5]] == [
        (1.0, 5.0, 0), (1.0, 5.0, 1), (1.0, 6.0, 0), (1.0, 6.0, 1), (2.0, 5.0, 0)]
    assert len({c.key for c in cells}) == len(cells)
    assert "seed: 1" in cells[1].config_yaml and "a: 1.0" in cells[1].config_yaml
    assert spec.seed_key == "seed" and spec.seeds == (0, 1)
    # explicit seeds, no grid
    _, cells = plan_sweep(toy, None, seeds=[7, 3])
    assert [c.seed for c in cells] == [7, 3]


def test_plan_errors(toy):
    with pytest.raises(ConfigError, match=r"unknown field 'nope': ToyConfig has fields"):
        plan_sweep(toy, ["nope=1,2"])
    with pytest.raises(ConfigError, match=r"sweep cell a=x: bad value in --set a=x: expected float"):
        plan_sweep(toy, ["a=1,x"])
    with pytest.raises(ConfigError, match="empty sweep: give at least one --grid"):
        plan_sweep(toy, [])
    with pytest.raises(ConfigError, match=r"sweep seeds=-1 must be >= 0"):
        plan_sweep(toy, ["a=1"], seeds=-1)
    with pytest.raises(ConfigError, match=r"sweep cells 0 and 1 \(a=1.0\) have the same config"):
        plan_sweep(toy, ["a=1,1.0"])
    with pytest.raises(ConfigError, match=r"sweep key 'a' is both in the grid and in --set"):
        plan_sweep(toy, ["a=1,2"], overrides=["a=3"])
    with pytest.raises(ConfigError, match=r"sweep seed key 'seed' is also a grid key"):
        plan_sweep(toy, ["seed=1,2"], seeds=2)
    with pytest.raises(ConfigError, match=r"experiment 'duffing-smc' has no seed field; give --seed-key"):
        plan_sweep("duffing-smc", None, seeds=2)


def test_flatten_and_timing_split():
    m = {"a": 1.0, "b": {"c": 2, "d": {"e": None}}, "l": [1, 2], "rows": [{"x": 1}], "s": "text",
         "wall_time_s": 3.0, "us_per_step": 4.0, "render_ms": 1.0, "max_sigma_return_time_s": 0.2}
    assert flatten_metrics(m) == {"a": 1.0, "b.c": 2, "b.d.e": None, "s": "text", "wall_time_s": 3.0,
                                  "us_per_step": 4.0, "render_ms": 1.0, "max_sigma_return_time_s": 0.2}
    assert [k for k in flatten_metrics(m) if is_timing_metric(k)] == ["wall_time_s", "us_per_step", "render_ms"]


def test_sweep_rows_failures_divergence_and_files(toy, tmp_path):
    r = run_sweep(toy, {"a": [1.0, 2.0, -1.0, 20.0]}, seeds=2, out=tmp_path / "sw", workers=2, progress=False)
    rows = _table(r.table)
    assert [row["cell"] for row in rows] == [str(i) for i in range(8)]
    by = {(float(row["a"]), int(row["seed"])): row for row in rows}
    # the value is the toy's maths for the cell's own seed: the seed reached the config
    for a in (1.0, 2.0):
        for s in (0, 1):
            want = a * np.random.default_rng(s).normal()
            assert float(by[(a, s)]["value"]) == pytest.approx(want, rel=1e-15)
            assert float(by[(a, s)]["nested.square"]) == pytest.approx(want * want, rel=1e-15)
            assert by[(a, s)]["status"] == "ok" and by[(a, s)]["error"] == ""
    assert by[(-1.0, 0)]["status"] == "diverged" and by[(-1.0, 0)]["error"] == "toy: negative a"
    assert by[(20.0, 1)]["status"] == "failed"
    assert by[(20.0, 1)]["error"] == "SimulationError: toy: a=20.0 blew up at t = 0.5 s"
    assert "a_list" not in rows[0] and "wall_time_s" not in rows[0]   # lists out; timing in timing.csv
    assert [t["cell"] for t in _table(r.dir / "timing.csv")] == [str(i) for i in range(8)]
    assert len(r.failed) == 4
    failed_dir = r.dir / "cells" / r.cells[7].folder
    assert "SimulationError" in (failed_dir / "error.txt").read_text()
    ok_dir = r.dir / "cells" / r.cells[0].folder
    assert sorted(p.name for p in ok_dir.iterdir()) == ["cell.json", "config.yaml", "metrics.json", "series.npz"]
    assert json.loads((ok_dir / "cell.json").read_text())["overrides"] == ["a=1.0"]


def test_same_table_whatever_the_workers_and_resume(toy, tmp_path):
    grid = {"a": [0.5, 1.5, 2.5]}
    one = run_sweep(toy, grid, seeds=2, out=tmp_path / "w1", workers=1, progress=False)
    two = run_sweep(toy, grid, seeds=2, out=tmp_path / "w2", workers=2, progress=False)
    assert one.table.read_bytes() == two.table.read_bytes()
    # resume: nothing recomputed; a lost cell.json or a half-written cell is recomputed, alone
    again = run_sweep(toy, grid, seeds=2, out=tmp_path / "w2", workers=2, progress=False)
    assert (again.computed, again.reused) == (0, 6)
    (two.dir / "cells" / two.cells[2].folder / "cell.json").unlink()
    (two.dir / "cells" / two.cells[4].folder / "metrics.json").unlink()
    (two.dir / "cells" / two.cells[4].folder / "cell.json").unlink()
    again = run_sweep(toy, grid, seeds=2, out=tmp_path / "w2", workers=2, progress=False)
    assert (again.computed, again.reused) == (2, 4)
    assert again.table.read_bytes() == one.table.read_bytes()
    # a bigger grid reuses the cells it shares (found by their config, wherever their index went)
    bigger = run_sweep(toy, {"a": [0.25, 0.5, 1.5, 2.5]}, seeds=2, out=tmp_path / "w2", progress=False)
    assert (bigger.computed, bigger.reused) == (2, 6)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "cell"} for r in rows]  # noqa: E731
    assert strip(_table(bigger.table)[2:]) == strip(_table(one.table))


def test_failed_cells_kept_unless_retry_and_overwrite(toy, tmp_path):
    r = run_sweep(toy, {"a": [1.0, 20.0]}, out=tmp_path / "s", workers=1, progress=False)
    assert [x["status"] for x in r.rows] == ["ok", "failed"]
    assert run_sweep(toy, {"a": [1.0, 20.0]}, out=tmp_path / "s", progress=False).computed == 0
    assert run_sweep(toy, {"a": [1.0, 20.0]}, out=tmp_path / "s", progress=False, retry_failed=True).computed == 1
    assert run_sweep(toy, {"a": [1.0, 20.0]}, out=tmp_path / "s", progress=False, overwrite=True).computed == 2


def test_dead_worker_is_a_failed_row(toy, tmp_path):
    r = run_sweep(toy, {"a": [1.0, 99.0, 2.0, 3.0]}, out=tmp_path / "s", workers=2, progress=False)
    assert [x["status"] for x in r.rows] == ["ok", "failed", "ok", "ok"]
    assert r.rows[1]["error"] == "worker process died (a crash or out of memory)"


def test_cell_files_metrics_and_shipping(toy, tmp_path):
    r = run_sweep(toy, {"a": [1.0]}, out=tmp_path / "s", cell_files="metrics", progress=False)
    assert sorted(p.name for p in (r.dir / "cells" / r.cells[0].folder).iterdir()) == [
        "cell.json", "config.yaml", "metrics.json"]
    # a worker on another machine sends the folder back as bytes
    rec = run_cell(TOY, r.cells[0].config_yaml, str(tmp_path / "unused"), ship_files=True)
    assert rec["status"] == "ok" and sorted(rec["files"]) == ["config.yaml", "metrics.json", "series.npz"]
    assert json.loads(rec["files"]["metrics.json"])["value"] == r.rows[0]["value"]
    assert not (tmp_path / "unused").exists()


def test_sweep_folder_checks(toy, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "metrics.json").write_text("{}")
    with pytest.raises(ConfigError, match="holds a single run"):
        run_sweep(toy, {"a": [1.0]}, out=tmp_path / "run", progress=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="is not empty and holds no sweep.json"):
        run_sweep(toy, {"a": [1.0]}, out=tmp_path / "other", progress=False)
    with pytest.raises(ConfigError, match=r"sweep backend='slurm'; allowed: local, ray"):
        run_sweep(toy, {"a": [1.0]}, out=tmp_path / "x", backend="slurm")
    with pytest.raises(ConfigError, match=r"sweep workers=0 must be an integer >= 1"):
        run_sweep(toy, {"a": [1.0]}, out=tmp_path / "x", workers=0)
    with pytest.raises(ConfigError, match=r"sweep address='ray://h:1' needs backend='ray'"):
        run_sweep(toy, {"a": [1.0]}, out=tmp_path / "x", address="ray://h:1")
    assert not (tmp_path / "x").exists()


def test_cli_sweep_of_a_real_experiment_matches_run(tmp_path, capsys):
    """A cell is the same run as `dnnism-drake run` with the same config (duffing-dnn-ism, 0.3 s)."""
    out = tmp_path / "sw"
    code = main(["sweep", "duffing-dnn-ism", "--grid", "plant.eta_d=0.5,2", "--seeds", "1", "--duration", "0.3",
                 "--set", "save_every=50", "--workers", "2", "--out", str(out), "--no-progress",
                 "--cell-files", "metrics"])
    assert code == 0
    assert "duffing-dnn-ism: 2 cells (2 run, 0 reused), 0 failed or diverged" in capsys.readouterr().out
    rows = _table(out / "results.csv")
    assert main(["run", "duffing-dnn-ism", "--duration", "0.3", "--set", "save_every=50", "--set",
                 "plant.eta_d=2", "--out", str(tmp_path / "one"), "--no-progress"]) == 0
    one = json.loads((tmp_path / "one" / "metrics.json").read_text())
    assert float(rows[1]["plant.eta_d"]) == 2.0
    for k in ("max_abs_u", "max_rho_0_20", "max_weight_norm_ratio"):
        assert float(rows[1][k]) == one[k]
    assert float(rows[0]["max_abs_u"]) != one["max_abs_u"]   # eta_d reached the plant


def test_cli_sweep_bad_input_is_one_line(tmp_path, capsys):
    assert main(["sweep", "duffing-dnn-ism", "--grid", "plant.nope=1,2", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["dnnism-drake: unknown field 'plant.nope': plant has fields ['eta_d', 'x0']"]
    assert main(["sweep", "duffing-dnn-ism", "--out", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.strip() == (
        "dnnism-drake: empty sweep: give at least one --grid key=v1,v2,... or --seeds N")
    assert not (tmp_path / "s").exists()


def test_ray_backend_gives_the_local_table(toy, tmp_path):
    pytest.importorskip("ray")
    grid = {"a": [0.5, 20.0, 1.5]}
    local = run_sweep(toy, grid, seeds=2, out=tmp_path / "local", workers=2, progress=False)
    ray_ = run_sweep(toy, grid, seeds=2, out=tmp_path / "ray", backend="ray", workers=2, progress=False)
    assert ray_.table.read_bytes() == local.table.read_bytes()
    assert [r["status"] for r in ray_.rows] == ["ok", "ok", "failed", "failed", "ok", "ok"]
    # no network at run time: Ray's usage report is off (a released Ray's local ray.init turns it off
    # itself; this guards that, and the library's RAY_ENV, against a Ray that would not)
    from ray._common.usage import usage_lib

    assert not usage_lib.usage_stats_enabled()


def test_workers_end_when_the_sweep_process_is_killed(toy, tmp_path):
    """A sweep killed without a chance to stop its pool (SIGKILL) leaves no worker running on:
    it would go on writing into a cell folder that a resumed sweep may be running again."""
    import os
    import signal
    import subprocess
    import sys
    import time

    code = ("from dnnism_drake.experiments.sweep import run_sweep\n"
            f"run_sweep({TOY!r}, {{'sleep_s': [60.0]}}, out={str(tmp_path / 's')!r}, workers=1, progress=False)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ))
    deadline = time.time() + 60
    pid_files = []
    while time.time() < deadline and not pid_files:
        time.sleep(0.2)
        pid_files = list((tmp_path / "s").glob("cells/*/pid.txt")) if (tmp_path / "s").exists() else []
    assert pid_files, "the cell never started"
    worker = int(pid_files[0].read_text())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(50):   # the watchdog polls every second
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(worker, signal.SIGKILL)
        raise AssertionError("the worker outlived the sweep's process")


def test_parquet_table_holds_the_csv_rows(toy, tmp_path):
    """With pyarrow (the `sweep` extra), results.parquet holds the same rows as results.csv, typed:
    numbers as numbers, the missing values (a failed cell's metrics) as nulls."""
    pq = pytest.importorskip("pyarrow.parquet")
    r = run_sweep(toy, {"a": [1.0, 20.0]}, seeds=2, out=tmp_path / "s", workers=1, progress=False)
    table = pq.read_table(r.dir / "results.parquet").to_pylist()
    assert [row["cell"] for row in table] == [0, 1, 2, 3]
    assert [row["status"] for row in table] == ["ok", "ok", "failed", "failed"]
    for got, want in zip(table, r.rows):
        assert got["value"] == want.get("value") and got["seed"] == want["seed"]
    assert table[2]["value"] is None and isinstance(table[0]["value"], float)
