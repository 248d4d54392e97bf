"""Panda station: PandaConfig (YAML, validation) and add_panda's handles and options."""

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments.config import dump_config, load_config
from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.station import PandaConfig, PandaHandles, add_panda


def test_yaml_round_trip_of_a_non_default_config():
    cfg = PandaConfig(time_step=1e-4, gravity=True, reflected_inertia=False, hand=True,
                      mass_scale=[1.0, 1.1, 0.9, 1.0, 2.0, 1.0, 1.0], locked_joints=[1, 3, 5, 7],
                      locked_positions=[0.0, 0.1, 0.0, -0.2], payload_mass=0.5,
                      disturbance="torque", q0=[-0.5, -2.0, 1.5], inertial_set="custom",
                      custom_inertials=[list(r) for r in P.GAZ_INERTIALS])
    text = dump_config(cfg)
    back = load_config(PandaConfig, data=text)
    assert back == cfg
    assert load_config(PandaConfig, data="{}") == PandaConfig()


@pytest.mark.parametrize("field, value", [
    ("time_step", -1e-3), ("inertial_set", "drake_models"), ("mass_scale", [1.0] * 6),
    ("inertia_scale", [1.0] * 6 + [0.0]), ("locked_joints", [0]), ("locked_joints", [2, 2]),
    ("locked_positions", [0.0]), ("payload_mass", -1.0), ("payload_com", [0.0, 0.0]),
    ("disturbance", "acc"), ("q0", [0.0] * 7), ("q0", [0.0] * 3), ("custom_inertials", [[1.0] * 10]),
    ("base_rpy", [0.0]),
])
def test_bad_config_raises_config_error_naming_the_field(field, value):
    cfg = PandaConfig(**{field: value})
    with pytest.raises(ConfigError, match=rf"PandaConfig\.{field}="):
        cfg.validate()


def test_locked_positions_outside_limits_and_custom_table_checks():
    with pytest.raises(ConfigError, match="locked_positions"):
        PandaConfig(locked_joints=[4], locked_positions=[0.0]).validate()   # joint 4 max -0.0698
    bad = [list(r) for r in P.GAZ_INERTIALS]
    bad[2][4:] = [1.0, 0, 0, 0.1, 0, 0.1]
    with pytest.raises(ConfigError, match="link 3 is not physically valid"):
        PandaConfig(inertial_set="custom", custom_inertials=bad).validate()
    with pytest.raises(ConfigError, match="custom_inertials"):
        PandaConfig(custom_inertials=[list(r) for r in P.GAZ_INERTIALS]).validate()   # set is gaz
    with pytest.raises(ConfigError, match="mass_scale"):
        load_config(PandaConfig, data="mass_scale: [1, 1, 1, 1, 1, 1, -1]")


def test_handles_of_the_default_station():
    builder = DiagramBuilder()
    h = add_panda(builder)
    assert isinstance(h, PandaHandles)
    assert h.nq == 7 and h.state_output.size() == 14 and h.actuation_input.size() == 7
    assert h.disturbance_input is None and h.plant.is_finalized() and h.plant.time_step() == 0.0
    assert h.flange_frame.name() == "panda_link8" and h.ee_frame.name() == "panda_ee"
    assert np.array_equal(h.q_ready, P.Q_READY)
    assert np.array_equal(h.tau_max, P.TAU_MAX) and np.array_equal(h.q_min, P.Q_MIN)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    assert np.array_equal(h.state_output.Eval(h.plant.GetMyContextFromRoot(ctx)), np.r_[P.Q_READY, np.zeros(7)])
    with pytest.raises(Exception):
        h.nq = 3     # frozen


def test_planar_variant_handles_and_disturbance_ports():
    builder = DiagramBuilder()
    cfg = PandaConfig.planar(disturbance="acceleration")
    assert cfg == PandaConfig(locked_joints=[1, 3, 5, 7], locked_positions=[0.0] * 4, disturbance="acceleration")
    h = add_panda(builder, cfg)
    assert h.nq == 3 and h.free_joints == (2, 4, 6)
    assert h.state_output.size() == 6 and h.actuation_input.size() == 3 and h.disturbance_input.size() == 3
    assert np.array_equal(h.q_ready, P.Q_READY[[1, 3, 5]])
    builder.Build()


def test_existing_plant_other_models_and_base_pose():
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), builder)
    with pytest.raises(ConfigError, match="time_step"):
        add_panda(builder, PandaConfig(), plant=plant, scene_graph=sg)
    # Two arms in one plant: the second is parsed before Finalize through add_panda_model.
    from dnnism_drake.plants.panda.station import add_panda_model, finish_panda_station
    cfg_r = PandaConfig(time_step=1e-3, base_xyz=[0.0, 0.6, 0.0], base_rpy=[0.0, 0.0, np.pi])
    mi_r, urdf_r = add_panda_model(plant, cfg_r, name="right")
    left = add_panda(builder, PandaConfig(time_step=1e-3, disturbance="acceleration"), name="left",
                     plant=plant, scene_graph=sg)
    right = finish_panda_station(builder, plant, sg, mi_r, cfg_r, urdf_r, name="right")
    assert plant.num_positions() == 14 and left.nq == right.nq == 7
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(ctx)
    X = plant.CalcRelativeTransform(pc, plant.world_frame(), plant.GetFrameByName("panda_link0", mi_r))
    assert np.allclose(X.translation(), [0, 0.6, 0]) and np.allclose(X.rotation().matrix()[0, 0], -1.0)
    # The left arm's injection writes only its own 7 entries of the 14-vector.
    plant.get_actuation_input_port().FixValue(pc, np.zeros(14))
    left.disturbance_input.FixValue(left.disturbance_system.GetMyMutableContextFromRoot(ctx), np.ones(7))
    tau = left.disturbance_system.GetOutputPort("tau").Eval(left.disturbance_system.GetMyContextFromRoot(ctx))
    idx = plant.GetVelocitiesFromArray(left.model_instance, np.arange(14.0)).astype(int)
    assert np.count_nonzero(tau) == 7 and np.all(tau[idx] != 0)
