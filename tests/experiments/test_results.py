"""Results folders, the registry and advance_with_progress."""

import json
import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, advance_with_progress, find_experiment, list_experiments
from dnnism_drake.experiments.results import load_metrics


def test_results_writes_metrics_timeseries_and_figures(tmp_path):
    from matplotlib.figure import Figure

    res = Results(tmp_path / "run")
    res.save_metrics({"a": np.float64(1.5), "nan": math.nan, "arr": np.arange(3), "flag": np.bool_(True),
                      "runs": [{"rho": 0.5, "n": np.int64(3)}]})
    m = load_metrics(res.dir)
    assert m == {"a": 1.5, "nan": None, "arr": [0, 1, 2], "flag": True, "runs": [{"rho": 0.5, "n": 3}]}
    json.loads(res.path("metrics.json").read_text())  # strict JSON: no NaN literal
    res.save_timeseries("ts", t=np.linspace(0, 1, 5), x=np.ones((5, 2)))
    with np.load(res.path("ts.npz")) as z:
        assert z["x"].shape == (5, 2)
    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    p = res.save_figure(fig, "line")
    assert res.figures == [p] and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image

    rgb = matplotlib.image.imread(p)[..., :3]
    assert (rgb > 0.9).all(axis=-1).mean() > 0.5 and (rgb < 0.5).any()   # white page, a drawn line and axes
    with pytest.raises(ConfigError, match="not a run folder"):
        load_metrics(tmp_path / "missing")


def test_registry_lists_and_finds_duffing_smc():
    names = dict(list_experiments())
    assert "duffing-smc" in names and "5.5.1" in names["duffing-smc"]
    exp = find_experiment("duffing-smc")
    assert exp.name == "duffing-smc" and callable(exp.run)
    cfg = exp.config_type()
    assert cfg.duration == 20.0
    with pytest.raises(ConfigError, match="unknown experiment 'no-such-thing'"):
        find_experiment("no-such-thing")


def test_advance_with_progress_reaches_the_final_time(capsys):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.primitives import ConstantVectorSource, Integrator
    from pydrake.systems.framework import DiagramBuilder

    b = DiagramBuilder()
    integ = b.AddSystem(Integrator(1))
    src = b.AddSystem(ConstantVectorSource([2.0]))
    b.Connect(src.get_output_port(), integ.get_input_port())
    sim = Simulator(b.Build())
    advance_with_progress(sim, 1.5, progress=True, updates=10, desc="test")
    assert sim.get_context().get_time() == 1.5
    assert sim.get_context().get_continuous_state_vector()[0] == pytest.approx(3.0)
    captured = capsys.readouterr()
    assert captured.out == ""  # the bar goes to stderr
    advance_with_progress(sim, 2.0, progress=False)
    assert sim.get_context().get_time() == 2.0
