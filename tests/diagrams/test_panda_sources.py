"""The Chapter 5 Panda references and disturbance (dnnism_drake.plants.panda.references) and their Drake sources."""

import math

import numpy as np

from dnnism_drake.plants.panda.disturbance import add_disturbance_injection
import pytest

from dnnism_drake.analysis.metrics import window_max_norm, window_mean, window_rms_norm
from dnnism_drake.control.sources import add_reference_source, add_trajectory_source
from dnnism_drake.plants.panda.references import (
    PandaDisturbanceConfig, PandaHardwareReferenceConfig, PandaSimReferenceConfig,
    panda_disturbance, panda_hardware_reference, panda_sim_reference, reference_limit_margin
)

T = np.linspace(0.0, 15.0, 301)


def test_sim_reference_matches_the_printed_formulas():
    a1, a2, a4, a6, a7 = math.pi / 2, -math.pi / 4, -5 * math.pi / 6, math.pi / 2, -math.pi / 4
    q, qd, qdd = panda_sim_reference().evaluate(T)
    z = np.zeros_like(T)
    q_exp = np.stack([a1 + np.sin(T), a2 + 0.1 * np.cos(T), 0.1 * np.sin(2 * T), a4 + z, z,
                      a6 + np.cos(2 * T), a7 + z], axis=1)
    qd_exp = np.stack([np.cos(T), -0.1 * np.sin(T), 0.2 * np.cos(2 * T), z, z, -2 * np.sin(2 * T), z], axis=1)
    qdd_exp = np.stack([-np.sin(T), -0.1 * np.cos(T), -0.4 * np.sin(2 * T), z, z, -4 * np.cos(2 * T), z], axis=1)
    np.testing.assert_allclose(q, q_exp, atol=1e-14)
    np.testing.assert_allclose(qd, qd_exp, atol=1e-14)
    np.testing.assert_allclose(qdd, qdd_exp, atol=1e-13)


@pytest.mark.parametrize("traj", [panda_sim_reference(), panda_hardware_reference(),
                                  panda_disturbance()])
def test_derivatives_are_the_analytic_ones(traj):
    h = 1e-6
    y_p, yd_p, _ = traj.evaluate(T + h)
    y_m, yd_m, _ = traj.evaluate(T - h)
    _, yd, ydd = traj.evaluate(T)
    np.testing.assert_allclose((y_p - y_m) / (2 * h), yd, atol=1e-7)
    np.testing.assert_allclose((yd_p - yd_m) / (2 * h), ydd, atol=1e-6)


def test_hardware_reference_and_disturbance_values():
    t = 0.37
    q = panda_hardware_reference().value(t)
    exp = [math.pi / 2, -math.pi / 4, 0.0, -3 * math.pi / 4 + 0.3 * math.sin(0.2 * math.pi * t),
           0.2 * math.sin(3 * math.pi * t), math.pi / 2 + 0.2 * math.sin(0.4 * math.pi * t),
           0.2 * math.sin(math.pi * t)]
    np.testing.assert_allclose(q, exp, atol=1e-15)
    h = panda_disturbance().value(t)
    exp_h = [0.1 * math.sin(5 * t), 0.05 + 0.05 * math.cos(8 * t), 0.2, 0.0, 0.075 * math.sin(2 * t),
             0.0, 0.01 * math.cos(10 * t)]
    np.testing.assert_allclose(h, exp_h, atol=1e-15)
    np.testing.assert_allclose(panda_disturbance(0.0).value(t), 0.0)


def test_default_references_stay_inside_table_c1_and_the_literal_a6_does_not():
    assert reference_limit_margin(panda_sim_reference(), 15.0) > 0.05
    assert reference_limit_margin(panda_hardware_reference(), 60.0) > 0.05
    # the literal OCR reading a6 = π/4 dips below joint 6's lower limit (spec-ch5 P19)
    assert reference_limit_margin(panda_sim_reference(a6=math.pi / 4), 15.0) < -0.1


def test_drake_sources_equal_the_numpy_trajectories():
    from pydrake.systems.framework import DiagramBuilder

    traj = panda_sim_reference()
    dist = panda_disturbance()
    b = DiagramBuilder()
    xr, xdr = add_reference_source(b, traj)
    h, hd, _ = add_trajectory_source(b, dist, "h")
    b.ExportOutput(xr, "xr")
    b.ExportOutput(xdr, "xdr")
    b.ExportOutput(h, "h")
    d = b.Build()
    ctx = d.CreateDefaultContext()
    for t in (0.0, 0.731, 12.3):
        ctx.SetTime(t)
        x_exp, xd_exp = traj.state(t)
        np.testing.assert_allclose(d.GetOutputPort("xr").Eval(ctx), x_exp, atol=1e-14)
        np.testing.assert_allclose(d.GetOutputPort("xdr").Eval(ctx), xd_exp, atol=1e-14)
        np.testing.assert_allclose(d.GetOutputPort("h").Eval(ctx), dist.value(t), atol=1e-15)


def test_windows_outside_a_short_run_are_none():
    t = np.linspace(0.0, 3.0, 301)
    y = np.ones((301, 2))
    assert window_mean(t, y[:, 0], 5.0, 15.0, duration=3.0) is None
    assert window_max_norm(t, y, 2.0, duration=3.0) == pytest.approx(math.sqrt(2))
    assert window_max_norm(t, y, 5.0, duration=3.0) is None
    assert window_rms_norm(t, y, 1.0, 2.0, duration=3.0) == pytest.approx(math.sqrt(2))


def test_configs_validate():
    from dnnism_drake.errors import ConfigError

    with pytest.raises(ConfigError, match="injection"):
        PandaDisturbanceConfig(injection="force").validate()
    with pytest.raises(ConfigError, match="a4"):
        PandaSimReferenceConfig(a4=float("inf")).validate()
    with pytest.raises(ConfigError, match="q5_frequency"):
        PandaHardwareReferenceConfig(q5_frequency=-1.0).validate()


@pytest.mark.parametrize("reflected_inertia", [True, False])
def test_cpp_disturbance_injection_is_m_of_q_times_h(reflected_inertia):
    """τ_d = M(q) h from InverseDynamics at [q; 0] equals the station's M(q) h (payload too)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dnnism_drake.plants.panda import add_panda
    from dnnism_drake.plants.panda.dynamics import mass_matrix
    from dnnism_drake.plants.panda.station import PandaConfig

    b = DiagramBuilder()
    panda = add_panda(b, PandaConfig(reflected_inertia=reflected_inertia, payload_mass=2.0,
                                     collision_geometry=False))
    h = np.array([0.1, -0.2, 0.3, 0.05, -0.4, 0.2, 0.7])
    src = b.AddSystem(ConstantVectorSource(h))
    inj = add_disturbance_injection(b, panda, src.get_output_port(), "acceleration")
    zero = b.AddSystem(ConstantVectorSource(np.zeros(7)))
    b.Connect(zero.get_output_port(), panda.actuation_input)
    d = b.Build()
    ctx = d.CreateDefaultContext()
    pc = panda.plant.GetMyMutableContextFromRoot(ctx)
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.5, 0.3])
    panda.plant.SetPositions(pc, q)
    panda.plant.SetVelocities(pc, np.array([0.5, -0.2, 0.3, 0.1, -0.4, 0.2, 0.6]))
    tau = inj.get_output_port_generalized_force().Eval(inj.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(tau, mass_matrix(panda.plant, pc) @ h, atol=1e-12)


def test_injection_refuses_a_station_that_already_injects():
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dnnism_drake.errors import ConfigError
    from dnnism_drake.plants.panda import add_panda
    from dnnism_drake.plants.panda.station import PandaConfig

    b = DiagramBuilder()
    panda = add_panda(b, PandaConfig(disturbance="acceleration", collision_geometry=False))
    src = b.AddSystem(ConstantVectorSource(np.zeros(7)))
    with pytest.raises(ConfigError, match="already injects"):
        add_disturbance_injection(b, panda, src.get_output_port())


@pytest.mark.parametrize("module", ["panda_dnn_ism", "panda_hardware_emulation", "panda_model_mismatch",
                                    "dnn_timing"])
def test_experiment_configs_round_trip_through_yaml(module):
    """Every field is YAML-typed (CONTRIBUTING: configs load with pydrake.common.yaml)."""
    import importlib

    from dnnism_drake.experiments import apply_overrides, dump_config, load_config

    exp = importlib.import_module(f"dnnism_drake.diagrams.{module}").EXPERIMENT
    cfg = exp.config_type()
    text = dump_config(cfg)
    again = load_config(exp.config_type, data=text)
    assert dump_config(again) == text
    short = apply_overrides(cfg, ["duration=0.5"])
    assert short.duration == 0.5


@pytest.mark.parametrize("name", ["panda-dnn-ism", "panda-hardware-emulation", "dnn-timing", "panda-model-mismatch"])
def test_experiments_are_registered(name):
    from dnnism_drake.experiments import find_experiment, list_experiments

    assert name in dict(list_experiments())
    exp = find_experiment(name)
    assert exp.name == name and exp.config_type().duration > 0
