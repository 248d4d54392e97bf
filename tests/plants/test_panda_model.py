"""The generated Panda URDF: committed file, limits (Table C.1), geometry, inertials, no pydrake in numerics."""

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.model import DEFAULT_URDF_PATH, generate_panda_urdf, scaled_inertials
from dnnism_drake.plants.panda.station import PandaConfig, add_panda, add_panda_model


def test_committed_urdf_equals_generator_output():
    assert DEFAULT_URDF_PATH.read_text() == generate_panda_urdf(), (
        "stale model: run `python -m dnnism_drake.plants.panda.model --write`")


def test_numeric_modules_do_not_import_pydrake():
    code = ("import sys; import dnnism_drake.plants.panda as p; "
            "import dnnism_drake.plants.panda.kinematics, dnnism_drake.plants.panda.model; "
            "p.generate_panda_urdf(); assert 'pydrake' not in sys.modules, 'pydrake imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_urdf_has_no_package_urls_and_full_precision():
    text = generate_panda_urdf()
    assert "package://" not in text and "<mesh" not in text
    assert repr(np.pi / 2) in text          # joint origins at full double precision
    ET.fromstring(text)                     # well-formed XML


def test_limits_equal_table_c1_and_counts():
    plant = MultibodyPlant(0.0)
    add_panda_model(plant, PandaConfig())
    plant.Finalize()
    assert plant.num_positions() == plant.num_velocities() == plant.num_actuators() == 7
    assert np.array_equal(plant.GetPositionLowerLimits(),
                          [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    assert np.array_equal(plant.GetPositionUpperLimits(), [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    assert np.array_equal(plant.GetVelocityUpperLimits(), [2.175] * 4 + [2.61] * 3)
    assert np.array_equal(plant.GetVelocityLowerLimits(), -plant.GetVelocityUpperLimits())
    assert np.array_equal(plant.GetAccelerationUpperLimits(), [15, 7.5, 10, 12.5, 15, 20, 20])
    assert np.array_equal(plant.GetEffortUpperLimits(), [87.0] * 4 + [12.0] * 3)
    names = [plant.get_joint(plant.get_joint_actuator(i).joint().index()).name()
             for i in plant.GetJointActuatorIndices()]
    assert names == [f"panda_joint{i}" for i in range(1, 8)]
    for name in ["panda_link0", "panda_link8", "panda_ee", "panda_payload"] + [f"panda_link{i}" for i in range(1, 8)]:
        assert plant.HasBodyNamed(name)


def test_reflected_inertia_tags_match_fr3_values():
    plant = MultibodyPlant(0.0)
    add_panda_model(plant, PandaConfig())
    plant.Finalize()
    for k, idx in enumerate(plant.GetJointActuatorIndices()):
        act = plant.get_joint_actuator(idx)
        assert act.default_gear_ratio() == 100.0
        assert act.default_rotor_inertia() == P.ROTOR_INERTIA[k]
    assert np.allclose(P.REFLECTED_INERTIA, [0.605721456] * 2 + [0.462474144] * 2 + [0.205544064] * 3)


def test_gaz_inertials_parse_as_published_and_are_valid():
    plant = MultibodyPlant(0.0)
    mi, _ = add_panda_model(plant, PandaConfig())
    plant.Finalize()
    for i, row in enumerate(P.GAZ_INERTIALS, start=1):
        assert P.physical_validity_problem(row) is None
        si = plant.GetBodyByName(f"panda_link{i}", mi).default_spatial_inertia()
        assert np.isclose(si.get_mass(), row[0])
        assert np.allclose(si.get_com(), row[1:4])
        # Drake stores the inertia about the body origin; shift back to the CoM.
        I_o = si.CalcRotationalInertia().CopyToFullMatrix3()
        c = np.asarray(row[1:4])
        I_c = I_o - row[0] * (c @ c * np.eye(3) - np.outer(c, c))
        assert np.allclose(I_c, P.inertia_matrix(row), atol=1e-12)
    assert np.isclose(sum(r[0] for r in P.GAZ_INERTIALS), 16.06, atol=0.01)


def test_scaled_inertials_and_validity_checks():
    t = scaled_inertials(mass_scale=[2] + [1] * 6, inertia_scale=[1] * 6 + [3])
    assert t[0, 0] == 2 * P.GAZ_INERTIALS[0][0] and np.allclose(t[6, 4:], 3 * np.array(P.GAZ_INERTIALS[6][4:]))
    bad = [1.0, 0, 0, 0, 1.0, 0, 0, 0.1, 0, 0.1]   # 0.1 + 0.1 < 1: triangle inequality fails
    assert "triangle" in P.physical_validity_problem(bad)
    assert "positive definite" in P.physical_validity_problem([1.0, 0, 0, 0, 1.0, 0, 0, -0.1, 0, 1.0])
    assert "mass" in P.physical_validity_problem([0.0] + bad[1:])


def _penetrations(config, q):
    builder = DiagramBuilder()
    h = add_panda(builder, config)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    h.plant.SetPositions(h.plant.GetMyMutableContextFromRoot(ctx), q)
    qo = h.scene_graph.get_query_output_port().Eval(h.scene_graph.GetMyContextFromRoot(ctx))
    return h, qo.ComputePointPairPenetration()


@pytest.mark.parametrize("hand", [False, True])
def test_no_self_collision_at_ready_and_geometry_roles(hand):
    from pydrake.geometry import Role

    h, pairs = _penetrations(PandaConfig(hand=hand), P.Q_READY)
    assert pairs == []
    insp = h.scene_graph.model_inspector()
    n_ill = insp.NumGeometriesWithRole(Role.kIllustration)
    n_per = insp.NumGeometriesWithRole(Role.kPerception)
    n_col = insp.NumGeometriesWithRole(Role.kProximity)
    assert n_ill == n_per > n_col > 20      # visuals render in cameras; caps are visual only
    if hand:
        assert h.plant.HasBodyNamed("panda_hand")
        assert np.isclose(h.plant.GetBodyByName("panda_hand").default_mass(), 0.73)


def test_wrist_filters_and_no_collision_geometry_option():
    h, pairs = _penetrations(PandaConfig(collision_geometry=False), P.Q_READY)
    from pydrake.geometry import Role
    assert h.scene_graph.model_inspector().NumGeometriesWithRole(Role.kProximity) == 0
    text = generate_panda_urdf()
    assert 'drake:member link="panda_link5"' in text and 'drake:member link="panda_link7"' in text


def test_hand_mass_and_com_in_flange_frame():
    """The hand body's spatial inertia, re-expressed in the flange frame, is the published load."""
    from pydrake.math import RigidTransform

    plant = MultibodyPlant(0.0)
    mi, _ = add_panda_model(plant, PandaConfig(hand=True))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    hand = plant.GetBodyByName("panda_hand", mi)
    X_FH = plant.CalcRelativeTransform(ctx, plant.GetFrameByName("panda_link8", mi), hand.body_frame())
    si = hand.default_spatial_inertia().ReExpress(X_FH.rotation())
    com_F = X_FH.rotation() @ hand.default_com() + X_FH.translation()
    assert np.allclose(com_F, P.HAND_COM_F, atol=1e-12)
    I_c = si.Shift(si.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
    assert np.allclose(I_c, np.diag(P.HAND_INERTIA_F), atol=1e-12)
    assert isinstance(X_FH, RigidTransform)
