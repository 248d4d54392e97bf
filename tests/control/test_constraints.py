"""The ConstrainedNominal block of scheme A (§6.1) wired to a DnnIsmController with the anchored,
mode-reset sigma, on a 2-joint double integrator with a matched disturbance (oracle model)."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dnnism_drake.control.constraints import ConstrainedNominal, connect_constrained_nominal
from dnnism_drake.control.constraints_math import (
    ConstrainedNominalConfig,
    JointBoxConfig,
    TimeVaryingBox,
    planar_panda_constrained_config,
    violation,
    windows,
)
from dnnism_drake.control.dnn_ism import DnnIsmController
from dnnism_drake.control.dnn_ism_math import DnnIsmConfig
from dnnism_drake.control.gains_math import GainConfig, SupervisorConfig
from dnnism_drake.control.nominal_math import ExternalNominalConfig, FeedbackLinearizingNominalConfig
from dnnism_drake.control.sliding_math import SlidingConfig
from dnnism_drake.control.sources import add_reference_source
from dnnism_drake.control.sources_math import SinusoidalTrajectory
from dnnism_drake.errors import ConfigError

TS = 1e-3
B_TRUE = np.array([[2.0, 0.3], [0.3, 1.0]])
H = np.array([0.4, -0.3])                        # matched disturbance, rejected by the ISM


class DoubleIntegrator2(LeafSystem):
    """q'' = B u + h (2 joints), state x = [q; q̇] (continuous)."""

    def __init__(self, x0):
        super().__init__()
        self.DeclareContinuousState(BasicVector(np.asarray(x0, dtype=float)), 2, 2, 0)
        self.DeclareVectorInputPort("u", 2)
        self.DeclareVectorOutputPort("x", 4, self._calc_x, prerequisites_of_calc={self.xc_ticket()})

    def _calc_x(self, context, output):
        output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

    def DoCalcTimeDerivatives(self, context, derivatives):
        x = context.get_continuous_state_vector().CopyToVector()
        u = self.get_input_port(0).Eval(context)
        derivatives.get_mutable_vector().SetFromVector(np.concatenate([x[2:], B_TRUE @ u + H]))


BOX = JointBoxConfig(times=[0.0, 3.5], lower=[[-1.0, -1.0], [-1.0, -1.0]], upper=[[1.0, 0.6], [1.0, 0.45]])


def _nominal_cfg(**kw):
    return dataclasses.replace(
        ConstrainedNominalConfig(period=TS, box=BOX, d_star=math.sqrt(0.05), safe_offset=0.2, ka=10.0,
                                 tracking=FeedbackLinearizingNominalConfig(kp=5.0, kd=5.0)), **kw)


def _run(T=5.0, nominal_cfg=None):
    b = DiagramBuilder()
    ref = SinusoidalTrajectory(offset=(0.0, 0.2), amplitude=(0.3, 0.6), frequency=(1.0, 1.0), phase=(0.0, 0.0))
    x0 = [0.0, 0.2, 0.3, 0.6]
    plant = b.AddNamedSystem("plant", DoubleIntegrator2(x0))
    cfg = DnnIsmConfig(period=TS, num_states=4, num_inputs=2, model="oracle", nominal=ExternalNominalConfig(),
                       sliding=SlidingConfig(reset_on_mode=True),
                       gain=GainConfig(rho1=1.0, rho2=0.1, law="constant"), supervisor=SupervisorConfig(enabled=False))
    ctrl = b.AddNamedSystem("ctrl", DnnIsmController(cfg, name="ctrl"))
    nom = b.AddNamedSystem("nominal", ConstrainedNominal(nominal_cfg or _nominal_cfg(), num_positions=2))
    f_true = b.AddSystem(ConstantVectorSource(np.zeros(2)))
    B_vec = b.AddSystem(ConstantVectorSource(B_TRUE.reshape(-1, order="F")))
    x_ref, xdot_ref = add_reference_source(b, ref)
    b.Connect(plant.GetOutputPort("x"), ctrl.GetInputPort("x"))
    b.Connect(ctrl.GetOutputPort("u"), plant.GetInputPort("u"))
    b.Connect(x_ref, ctrl.GetInputPort("x_ref"))
    b.Connect(xdot_ref, ctrl.GetInputPort("xdot_ref"))
    b.Connect(f_true.get_output_port(), ctrl.GetInputPort("f_true"))
    b.Connect(B_vec.get_output_port(), ctrl.GetInputPort("B_true"))
    connect_constrained_nominal(b, nom, ctrl, state_port=plant.GetOutputPort("x"), x_ref_port=x_ref,
                                xdot_ref_port=xdot_ref)
    lc = LogVectorOutput(ctrl.GetOutputPort("signals"), b, TS)
    ln = LogVectorOutput(nom.GetOutputPort("signals"), b, TS)
    lx = LogVectorOutput(plant.GetOutputPort("x"), b, TS)
    d = b.Build()
    sim = Simulator(d)
    sim.AdvanceTo(T)
    ctx = sim.get_context()
    c, n, x = (lg.FindLog(ctx) for lg in (lc, ln, lx))
    return dict(t=x.sample_times(), c=c.data(), n=n.data(), x=x.data(), ctrl=ctrl, nom=nom, ref=ref)


@pytest.fixture(scope="module")
def run():
    return _run()


def test_no_feedthrough_and_state_outputs(run):
    nom = run["nom"]
    for i in range(nom.num_input_ports()):
        for o in range(nom.num_output_ports()):
            assert not nom.HasDirectFeedthrough(i, o)


def test_sigma_is_reset_to_zero_at_every_mode_switch(run):
    """The controller reads this block's mode one sample late (its state at t_{k-1}), so the
    logged sigma is 0 one log sample after each logged mode change, and only there."""
    L, S = run["ctrl"].core.layout, run["nom"].slices
    mode = run["n"][S["mode"]][0]
    sigma = run["c"][L.sigma]
    changes = np.flatnonzero(np.diff(mode) != 0.0) + 1
    assert changes.size >= 2                                        # avoidance is entered and left
    for j in changes:
        assert np.all(sigma[:, j + 1] == 0.0), j
    zeros = np.flatnonzero(np.all(sigma[:, 2:] == 0.0, axis=0)) + 2
    np.testing.assert_array_equal(zeros, changes + 1)               # resets happen nowhere else
    assert run["c"][L.reset_count][0, -1] == changes.size
    assert np.max(np.linalg.norm(sigma, axis=0)) > 1e-6             # sigma is not trivially 0


def test_box_holds_while_the_reference_violates_it(run):
    """Literal law (no damping): the reference enters the d* band at about 0.57 rad/s, slower than
    offset * sqrt(K_a) = 0.63 rad/s, so the undamped avoidance spring (P10) stays inside."""
    t, q = run["t"], run["x"][:2].T
    box = TimeVaryingBox(BOX)
    y = run["ref"].value(t)
    assert violation(t, y, box).max() > 0.15                        # the reference leaves the box
    assert violation(t, q, box).max() == 0.0                        # the plant does not
    S = run["nom"].slices
    on = run["n"][S["mode"]][0] == 1.0
    assert np.all(run["n"][S["critical_index"]][0, on] == 1.0)     # joint 1 is the critical one
    # in avoidance the ISM rejects h, so q1'' = -K_a (q1 - q_s1) on average: over each stretch
    # of avoidance, the change of q1' equals the integral of -K_a (q1 - q_s1) (without the ISM it
    # would be off by h1 * duration = -0.3 rad/s per second)
    qs1 = run["n"][S["x_s"]][1]
    pred = -10.0 * (run["x"][1] - qs1)
    stretches = windows(np.arange(t.size), on)
    long = [(int(a), int(b)) for a, b in stretches if b - a > 200]
    assert long
    for a, b in long:
        dv = run["x"][3, b] - run["x"][3, a]
        assert abs(dv - np.sum(pred[a:b]) * TS) < 0.02 + 0.01 * abs(dv), (a, b)


def test_connect_requires_external_nominal_and_mode_port():
    b = DiagramBuilder()
    cfg = DnnIsmConfig(period=TS, num_states=4, num_inputs=2, model="oracle", nominal=ExternalNominalConfig(),
                       gain=GainConfig(rho1=1.0, rho2=0.1, law="constant"), supervisor=SupervisorConfig(enabled=False))
    ctrl = b.AddSystem(DnnIsmController(cfg))
    nom = b.AddSystem(ConstrainedNominal(_nominal_cfg(), num_positions=2))
    src = b.AddSystem(ConstantVectorSource(np.zeros(4)))
    with pytest.raises(ConfigError, match="reset_on_mode"):
        connect_constrained_nominal(b, nom, ctrl, state_port=src.get_output_port(), x_ref_port=src.get_output_port())
    ctrl2 = b.AddSystem(DnnIsmController(dataclasses.replace(cfg, sliding=SlidingConfig(reset_on_mode=True))))
    nom2 = b.AddSystem(ConstrainedNominal(_nominal_cfg(period=2 * TS), num_positions=2))
    with pytest.raises(ConfigError, match="period"):
        connect_constrained_nominal(b, nom2, ctrl2, state_port=src.get_output_port(), x_ref_port=src.get_output_port())


def test_bad_config_raises_at_construction():
    with pytest.raises(ConfigError, match="d_star is not set"):
        ConstrainedNominal(_nominal_cfg(d_star=0.0), num_positions=2)
    with pytest.raises(ConfigError, match="expected m=2"):
        ConstrainedNominal(planar_panda_constrained_config(), num_positions=2)
