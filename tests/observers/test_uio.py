"""The UnknownInputObserver LeafSystem: ports, no feedthrough, the Drake run equals the numpy
core stepped by hand (sample by sample), size errors at connection."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Sine

from dnnism_drake.errors import ConfigError
from dnnism_drake.loops import log_sampled_output
from dnnism_drake.observers import UnknownInputObserver, UioCore, connect_uio, duffing_model, duffing_uio_config

TS = 1e-4


@pytest.mark.parametrize("model", ["known", "dnn"])
def test_ports_and_no_direct_feedthrough(model):
    uio = UnknownInputObserver(duffing_uio_config(model), duffing_model(known_f2=(model == "known")))
    assert [uio.get_input_port(i).get_name() for i in range(uio.num_input_ports())] == ["x", "u"]
    names = [uio.get_output_port(i).get_name() for i in range(uio.num_output_ports())]
    assert names == list(uio.core.layout.SIGNALS) + ["norm_ratio", "signals"]
    assert uio.GetOutputPort("x_hat").size() == 2 and uio.GetOutputPort("fault_hat").size() == 1
    assert not any(uio.HasDirectFeedthrough(i, j) for i in range(2) for j in range(uio.num_output_ports()))
    if model == "dnn":
        assert uio.get_weights(uio.CreateDefaultContext()).size == 3 * 17 + 17 * 17 + 17   # V_0, V_1, V_2 (357)


def _diagram(model, drift="dnn_at_x"):
    """x(t) = [sin t, 0.5 cos 2t] from Sine sources, u = 0.3 constant."""
    b = DiagramBuilder()
    xs = b.AddSystem(Sine(np.array([1.0, 0.5]), np.array([1.0, 2.0]), np.array([0.0, np.pi / 2])))
    us = b.AddSystem(ConstantVectorSource(np.array([0.3])))
    uio = b.AddNamedSystem("uio", UnknownInputObserver(duffing_uio_config(model, observer_drift=drift),
                                                       duffing_model(known_f2=(model == "known"))))
    connect_uio(b, uio, state_port=xs.get_output_port(0), control_port=us.get_output_port())
    log = log_sampled_output(b, uio.GetOutputPort("signals"), TS, columns=uio.signal_slices())
    return b.Build(), uio, log


@pytest.mark.parametrize("model,drift", [("known", "dnn_at_x"), ("dnn", "dnn_at_x"), ("dnn", "dnn_at_xhat")])
def test_drake_run_equals_the_core_sample_by_sample(model, drift):
    diagram, uio, log = _diagram(model, drift)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.02)
    ctx = sim.get_context()
    t, sig = log.read(ctx)
    core = UioCore(duffing_uio_config(model, observer_drift=drift), duffing_model(known_f2=(model == "known")))
    state = core.initial_state()
    for k, tk in enumerate(t):
        x = np.array([np.sin(tk), 0.5 * np.cos(2 * tk)])
        core.step(state, x, np.array([0.3]), tk)
        for name in ("x_hat", "sigma", "v_eq_hat", "fault_hat", "v", "phi_hat"):
            np.testing.assert_allclose(sig[name][k], state[getattr(core.layout, name)], rtol=1e-9, atol=1e-13)
    assert t[0] == 0.0 and np.allclose(np.diff(t), TS)
    assert sig["sigma"][0, 0] == 0.0 and np.max(np.abs(sig["sigma"])) > 0
    assert uio.GetOutputPort("norm_ratio").Eval(uio.GetMyContextFromRoot(ctx))[0] == pytest.approx(
        core.norm_ratio(state), rel=1e-9)
    # (the sample times of the log are k Ts re-timed, the context's are accumulated: round-off only)
    np.testing.assert_allclose(uio.get_weights(ctx), core.weights(state) if model == "dnn" else np.zeros(0),
                               rtol=1e-9, atol=1e-13)


def test_connect_uio_checks_sizes():
    b = DiagramBuilder()
    uio = b.AddSystem(UnknownInputObserver(duffing_uio_config("known"), duffing_model()))
    x3 = b.AddSystem(ConstantVectorSource(np.zeros(3)))
    u1 = b.AddSystem(ConstantVectorSource(np.zeros(1)))
    with pytest.raises(ConfigError, match="size 3.*n = num_states"):
        connect_uio(b, uio, state_port=x3.get_output_port(), control_port=u1.get_output_port())
    with pytest.raises(ConfigError, match="u \\(m = num_inputs\\)"):
        connect_uio(b, uio, state_port=b.AddSystem(ConstantVectorSource(np.zeros(2))).get_output_port(),
                    control_port=b.AddSystem(ConstantVectorSource(np.zeros(2))).get_output_port())


def test_bad_config_raises_at_construction():
    with pytest.raises(ConfigError, match="K_P"):
        UnknownInputObserver(duffing_uio_config("known", K_P=[[1.0, 2.0, 3.0]]), duffing_model())
