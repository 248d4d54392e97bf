"""advance_with_progress shows a bar without changing the simulation."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dnnism_drake.control.smc import SmcBaseline
from dnnism_drake.experiments.simulate import advance_with_progress
from dnnism_drake.plants.duffing import DuffingConfig, DuffingPlant


def _final_state(progress: bool) -> np.ndarray:
    b = DiagramBuilder()
    plant = b.AddSystem(DuffingPlant(DuffingConfig(x0=[0.3, 0.0])))
    smc = b.AddSystem(SmcBaseline(C=[[1.0, 1.0]], rho=0.9, period=1e-3))
    ref = b.AddSystem(ConstantVectorSource([1.25, 0.0]))
    b.Connect(plant.GetOutputPort("x"), smc.GetInputPort("x"))
    b.Connect(ref.get_output_port(), smc.GetInputPort("x_ref"))
    b.Connect(smc.GetOutputPort("u"), plant.GetInputPort("u"))
    sim = Simulator(b.Build())  # default error-controlled RK3: sensitive to extra stops
    advance_with_progress(sim, 1.234567, progress=progress)
    return sim.get_context().get_continuous_state_vector().CopyToVector()


def test_progress_bar_leaves_results_bit_identical(capsys):
    np.testing.assert_array_equal(_final_state(True), _final_state(False))
    assert "sim s" in capsys.readouterr().err


def test_a_callers_monitor_is_restored():
    b = DiagramBuilder()
    plant = b.AddSystem(DuffingPlant())
    u = b.AddSystem(ConstantVectorSource([0.0]))
    b.Connect(u.get_output_port(), plant.GetInputPort("u"))
    sim = Simulator(b.Build())
    calls = []

    def mine(ctx):
        from pydrake.systems.framework import EventStatus

        calls.append(ctx.get_time())
        return EventStatus.Succeeded()

    sim.set_monitor(mine)
    advance_with_progress(sim, 0.1, progress=True)
    n = len(calls)
    sim.AdvanceTo(0.2)
    assert len(calls) > n
