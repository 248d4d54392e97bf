"""Panda dynamics: M(q), reflected inertia, gravity, effort clamp, oracle, disturbance, payload, scaling."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda import parameters as P
from dnnism_drake.plants.panda.dynamics import (
    bias_term,
    coriolis_matrix,
    drift_f2,
    input_matrix_B,
    mass_matrix,
    set_payload,
)
from dnnism_drake.plants.panda.station import PandaConfig, add_oracle, add_panda, add_panda_model, set_station_payload

RNG_SEED = 7


def _plant(**kw):
    plant = MultibodyPlant(0.0)
    mi, _ = add_panda_model(plant, PandaConfig(collision_geometry=False, **kw))
    plant.Finalize()
    return plant, mi, plant.CreateDefaultContext()


def _station(**kw):
    builder = DiagramBuilder()
    h = add_panda(builder, PandaConfig(collision_geometry=False, **kw))
    oracle = add_oracle(builder, h)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    return diagram, ctx, h, oracle


def _qs(n, seed=RNG_SEED):
    return np.random.default_rng(seed).uniform(P.Q_MIN, P.Q_MAX, size=(n, 7))


@pytest.fixture(scope="module")
def plants():
    return {True: _plant(reflected_inertia=True), False: _plant(reflected_inertia=False)}


def test_mass_matrix_spd_and_rotor_switch_adds_exact_diagonal(plants):
    (p1, _, c1), (p0, _, c0) = plants[True], plants[False]
    for q in _qs(10):
        p1.SetPositions(c1, q)
        p0.SetPositions(c0, q)
        M1, M0 = p1.CalcMassMatrix(c1), p0.CalcMassMatrix(c0)
        for M in (M0, M1):
            assert np.array_equal(M, M.T) or np.abs(M - M.T).max() < 1e-14
            assert np.linalg.eigvalsh(M).min() > 0
        assert np.abs(M1 - M0 - np.diag(P.ROTOR_INERTIA * 100.0**2)).max() < 1e-12


def test_eigenvalues_match_published_table(plants):
    """panda-parameters §8.2 (Gaz p-hat on the DH kinematics), all five configurations."""
    print("\nconfig      rotor  eig(M) range        eig(M^-1) range")
    for rotor, published in ((False, P.PUBLISHED_EIG_GAZ_NO_ROTOR), (True, P.PUBLISHED_EIG_GAZ_ROTOR)):
        plant, _, ctx = plants[rotor]
        for name, q in P.COMPARISON_CONFIGURATIONS.items():
            plant.SetPositions(ctx, q)
            lam = np.linalg.eigvalsh(plant.CalcMassMatrix(ctx))
            print(f"{name:10s}  {rotor!s:5s}  {lam[0]:.5f} - {lam[-1]:.4f}   {1 / lam[-1]:.4f} - {1 / lam[0]:.3f}")
            lo, hi = published[name]
            assert np.isclose(lam[0], lo, rtol=2e-3, atol=1e-5) and np.isclose(lam[-1], hi, rtol=2e-3)
    plant, _, ctx = plants[False]
    plant.SetPositions(ctx, P.Q_READY)
    assert np.allclose(np.diag(plant.CalcMassMatrix(ctx)), P.PUBLISHED_DIAG_M_READY_GAZ, atol=6e-5)


def test_skew_symmetry_of_mdot_minus_2c(plants):
    plant, mi, ctx = plants[True]
    rng = np.random.default_rng(RNG_SEED)
    for q in _qs(3):
        v = rng.normal(size=7)
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        C = coriolis_matrix(plant, ctx, mi)
        assert np.allclose(C @ v, bias_term(plant, ctx, mi), atol=1e-12)
        eps = 1e-6
        plant.SetPositions(ctx, q + eps * v)
        Mp = plant.CalcMassMatrix(ctx)
        plant.SetPositions(ctx, q - eps * v)
        Mm = plant.CalcMassMatrix(ctx)
        S = (Mp - Mm) / (2 * eps) - 2 * C
        assert np.abs(S + S.T).max() < 1e-7


def test_gravity_off_by_default_and_compensation_when_on():
    plant, mi, ctx = _plant()
    plant.SetPositions(ctx, P.Q_READY)
    assert np.array_equal(plant.CalcGravityGeneralizedForces(ctx), np.zeros(7))
    # Gravity on and compensated: zero command holds the arm (v_dot = 0).
    for comp in (True, False):
        diagram, root, h, _ = _station(gravity=True, gravity_compensation=comp)
        pc = h.plant.GetMyContextFromRoot(root)
        port = h.actuation_input          # an Adder input when compensation is on
        assert (port.get_system() is h.plant) == (not comp)
        port.FixValue(port.get_system().GetMyMutableContextFromRoot(root), np.zeros(7))
        tau_g = h.plant.CalcGravityGeneralizedForces(pc)
        assert np.abs(tau_g).max() > 10.0
        vdot = h.plant.EvalTimeDerivatives(pc).CopyToVector()[7:]
        expected = np.zeros(7) if comp else np.linalg.solve(h.plant.CalcMassMatrix(pc), tau_g)
        assert np.allclose(vdot, expected, atol=1e-10)


@pytest.mark.parametrize("limits", [True, False])
def test_effort_clamp_as_configured(limits):
    diagram, root, h, _ = _station(effort_limits=limits)
    pc = h.plant.GetMyMutableContextFromRoot(root)
    tau = np.full(7, 1000.0)
    h.actuation_input.FixValue(pc, tau)
    applied = h.net_actuation_output.Eval(pc)
    expected = np.minimum(tau, P.TAU_MAX) if limits else tau
    assert np.allclose(applied, expected)
    vdot = h.plant.EvalTimeDerivatives(pc).CopyToVector()[7:]
    assert np.allclose(vdot, np.linalg.solve(h.plant.CalcMassMatrix(pc), expected), rtol=1e-10)


@pytest.mark.parametrize("locked", [False, True])
def test_oracle_matches_direct_computation_and_declares_feedthrough(locked):
    kw = dict(locked_joints=[1, 3, 5, 7], locked_positions=[0.0] * 4) if locked else {}
    diagram, root, h, oracle = _station(**kw)
    n = h.nq
    assert n == (3 if locked else 7) and oracle.nq == n
    pc = h.plant.GetMyMutableContextFromRoot(root)
    oc = oracle.GetMyContextFromRoot(root)
    rng = np.random.default_rng(RNG_SEED)
    free = np.array(h.free_joints) - 1
    for _ in range(3):
        q = rng.uniform(P.Q_MIN[free], P.Q_MAX[free])
        v = rng.normal(size=n)
        h.plant.SetPositions(pc, q)
        h.plant.SetVelocities(pc, v)
        M = mass_matrix(h.plant, pc, h.model_instance)
        f2 = -np.linalg.solve(M, h.plant.CalcBiasTerm(pc))
        assert np.allclose(oracle.GetOutputPort("f2").Eval(oc), f2, rtol=1e-12, atol=1e-12)
        assert np.allclose(drift_f2(h.plant, pc, h.model_instance), f2, rtol=1e-12, atol=1e-12)
        B = oracle.GetOutputPort("B_vec").Eval(oc).reshape(n, n, order="F")
        assert np.allclose(B, np.linalg.inv(M)) and np.allclose(B, input_matrix_B(h.plant, pc))
    for k in range(2):
        assert oracle.HasDirectFeedthrough(0, k)


@pytest.mark.parametrize("mode", ["acceleration", "torque"])
def test_disturbance_injection(mode):
    diagram, root, h, _ = _station(disturbance=mode)
    pc = h.plant.GetMyMutableContextFromRoot(root)
    dist = h.disturbance_system
    rng = np.random.default_rng(RNG_SEED)
    q, v, tau, hv = _qs(1)[0], rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
    h.plant.SetPositions(pc, q)
    h.plant.SetVelocities(pc, v)
    h.actuation_input.FixValue(pc, tau)
    h.disturbance_input.FixValue(dist.GetMyMutableContextFromRoot(root), hv)
    derivs = diagram.AllocateTimeDerivatives()
    diagram.CalcTimeDerivatives(root, derivs)
    vdot = h.plant.EvalTimeDerivatives(pc).CopyToVector()[7:]
    M, c = h.plant.CalcMassMatrix(pc), h.plant.CalcBiasTerm(pc)
    if mode == "acceleration":
        expected = np.linalg.solve(M, tau - c) + hv       # (5.1): x2_dot = f2 + B u + h
    else:
        expected = np.linalg.solve(M, tau - c + hv)
    assert np.allclose(vdot, expected, rtol=1e-10, atol=1e-10)
    x_port, h_port = dist.GetInputPort("x").get_index(), dist.GetInputPort("h").get_index()
    assert dist.HasDirectFeedthrough(h_port, 0)
    assert dist.HasDirectFeedthrough(x_port, 0) == (mode == "acceleration")


def test_no_disturbance_leaves_applied_force_port_free():
    builder = DiagramBuilder()
    h = add_panda(builder, PandaConfig(collision_geometry=False))
    assert h.disturbance_input is None and h.disturbance_system is None
    builder.ExportInput(h.plant.get_applied_generalized_force_input_port(), "tau_ext")
    builder.Build()


def test_payload_change_changes_mass_matrix_exactly():
    """A point mass m at c (flange frame) adds m J_p(c)^T J_p(c) to M; the station follows."""
    diagram, root, h, oracle = _station(disturbance="acceleration")
    pc = h.plant.GetMyMutableContextFromRoot(root)
    q = P.Q_READY
    h.plant.SetPositions(pc, q)
    M0 = h.plant.CalcMassMatrix(pc)
    com = np.array([0.01, -0.02, 0.08])
    set_station_payload(h, root, 1.5, com, extra_systems=[oracle])
    M1 = h.plant.CalcMassMatrix(pc)
    Jp = K.geometric_jacobian(q, point_in_flange=com)[:3]
    assert np.allclose(M1 - M0, 1.5 * Jp.T @ Jp, atol=1e-12)
    B = oracle.GetOutputPort("B_vec").Eval(oracle.GetMyContextFromRoot(root)).reshape(7, 7, order="F")
    assert np.allclose(B, np.linalg.inv(M1))
    # The injection uses the new M: q_ddot = M1^-1 (tau - c) + h still holds exactly.
    hv = np.arange(7.0)
    h.actuation_input.FixValue(pc, np.zeros(7))
    h.disturbance_input.FixValue(h.disturbance_system.GetMyMutableContextFromRoot(root), hv)
    assert np.allclose(h.plant.EvalTimeDerivatives(pc).CopyToVector()[7:], hv, atol=1e-10)
    # Mass only (com kept), then removal.
    set_payload(h.plant, pc, 3.0)
    assert np.allclose(h.plant.CalcMassMatrix(pc) - M0, 3.0 * Jp.T @ Jp, atol=1e-12)
    set_payload(h.plant, pc, 0.0)
    assert np.allclose(h.plant.CalcMassMatrix(pc), M0, atol=1e-14)


def test_config_payload_mass_is_the_default():
    plant, mi, ctx = _plant(payload_mass=2.0, payload_com=[0.0, 0.0, 0.05])
    p0, _, c0 = _plant()
    for p, c in ((plant, ctx), (p0, c0)):
        p.SetPositions(c, P.Q_READY)
    Jp = K.geometric_jacobian(P.Q_READY, point_in_flange=[0, 0, 0.05])[:3]
    assert np.allclose(plant.CalcMassMatrix(ctx) - p0.CalcMassMatrix(c0), 2.0 * Jp.T @ Jp, atol=1e-12)


def test_scaling_changes_mass_matrix_linearly():
    q = P.Q_READY

    def M(**kw):
        plant, _, ctx = _plant(reflected_inertia=False, **kw)
        plant.SetPositions(ctx, q)
        return plant.CalcMassMatrix(ctx)

    M1 = M()
    s = [2.5] * 7
    assert np.allclose(M(mass_scale=s, inertia_scale=s), 2.5 * M1, rtol=1e-12)
    for k, key in ((4, "mass_scale"), (6, "inertia_scale")):
        f2, f3 = [1.0] * 7, [1.0] * 7
        f2[k], f3[k] = 2.0, 3.0
        d2, d3 = M(**{key: f2}) - M1, M(**{key: f3}) - M1
        assert np.abs(d2).max() > 1e-4
        assert np.allclose(d3, 2.0 * d2, atol=1e-13)


def test_custom_inertial_table_equal_to_gaz_gives_same_model():
    plant, _, ctx = _plant(inertial_set="custom", custom_inertials=[list(r) for r in P.GAZ_INERTIALS])
    p0, _, c0 = _plant()
    for p, c in ((plant, ctx), (p0, c0)):
        p.SetPositions(c, _qs(1)[0])
    assert np.array_equal(plant.CalcMassMatrix(ctx), p0.CalcMassMatrix(c0))


@pytest.mark.parametrize("planar", [False, True])
def test_short_simulations_continuous_and_discrete(planar):
    """0.05 s runs, continuous and discrete; the locked variant needs no Joint.Lock."""
    from pydrake.systems.analysis import Simulator

    kw = dict(locked_joints=[1, 3, 5, 7], locked_positions=[0.0] * 4) if planar else {}
    for ts in (0.0, 1e-3):
        diagram, root, h, _ = _station(time_step=ts, disturbance="acceleration", **kw)
        n = h.nq
        pc = h.plant.GetMyMutableContextFromRoot(root)
        h.actuation_input.FixValue(pc, np.zeros(n))
        hv = np.r_[1.0, np.zeros(n - 1)]       # unit acceleration on the first free joint
        h.disturbance_input.FixValue(h.disturbance_system.GetMyMutableContextFromRoot(root), hv)
        sim = Simulator(diagram, root)
        sim.AdvanceTo(0.05)
        x = h.state_output.Eval(pc)
        assert x.shape == (2 * n,) and np.all(np.isfinite(x))
        # q_ddot = M^-1(0 - C v) + h with v small: v ~ h t.
        assert np.allclose(x[n:], 0.05 * hv, atol=2e-3 if ts else 1e-4)
