"""PotentialFieldReference: a 30 Hz sampled reference held between frames, q_d without an
obstacle, the reference counter, outputs from state only."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from dnnism_drake.control import avoidance_math as am
from dnnism_drake.control.avoidance import CAMERA_PERIOD, PotentialFieldReference
from dnnism_drake.errors import ConfigError, SimulationError
from dnnism_drake.plants.panda.parameters import Q_READY

P_LOCAL = np.zeros(3)
TCP = am.point_position(Q_READY, 10, P_LOCAL)
OUTPUTS = ("q_ref", "x_ref", "xdot_ref", "flag", "ref_counter")


def _fix(system, context, *, q=Q_READY, Lambda=0.1, direction=(-1.0, 0.0, 0.0), valid=1.0, link=10):
    d = np.asarray(direction, float)
    p_r = am.point_position(q, link, P_LOCAL)
    system.GetInputPort("x").FixValue(context, np.r_[q, np.zeros(7)])
    system.GetInputPort("Lambda").FixValue(context, [Lambda])
    system.GetInputPort("p_r").FixValue(context, p_r)
    system.GetInputPort("p_o").FixValue(context, p_r - (Lambda if math.isfinite(Lambda) else 1.0) * d)
    system.GetInputPort("link_index").FixValue(context, [float(link)])
    system.GetInputPort("p_r_local").FixValue(context, P_LOCAL)
    system.GetInputPort("valid").FixValue(context, [valid])


def _outputs(system, context):
    return {name: system.GetOutputPort(name).Eval(context).copy() for name in OUTPUTS}


def _step(system, context):
    """Applies one periodic update to ``context`` (what the simulator does at t_k)."""
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).Clone())


def test_ports_and_no_direct_feedthrough():
    sys_ = PotentialFieldReference()
    assert [sys_.get_input_port(i).get_name() for i in range(sys_.num_input_ports())] == \
        ["x", "Lambda", "p_r", "p_o", "link_index", "p_r_local", "valid"]
    sizes = {name: sys_.GetOutputPort(name).size() for name in OUTPUTS}
    assert sizes == {"q_ref": 7, "x_ref": 14, "xdot_ref": 14, "flag": 1, "ref_counter": 1}
    for i in range(sys_.num_input_ports()):
        for j in range(sys_.num_output_ports()):
            assert not sys_.HasDirectFeedthrough(i, j)
    assert PotentialFieldReference(state_input="q").get_input_port(0).size() == 7
    with pytest.raises(ConfigError, match="state_input"):
        PotentialFieldReference(state_input="y")
    with pytest.raises(ConfigError, match="period"):
        PotentialFieldReference(period=0.0)
    data = PotentialFieldReference(offset=2e-4).GetUniquePeriodicDiscreteUpdateAttribute()
    assert (data.period_sec(), data.offset_sec()) == (pytest.approx(CAMERA_PERIOD), pytest.approx(2e-4))


def test_outputs_come_from_state_and_follow_the_update():
    sys_ = PotentialFieldReference()
    ctx = sys_.CreateDefaultContext()
    _fix(sys_, ctx, Lambda=0.1)
    out = _outputs(sys_, ctx)               # initial state: [q_d, 0, 0]
    np.testing.assert_array_equal(out["q_ref"], Q_READY)
    assert out["flag"][0] == 0.0 and out["ref_counter"][0] == 0.0
    _step(sys_, ctx)
    out = _outputs(sys_, ctx)
    q_av, flag = am.avoidance_step(sys_.config, Q_READY, Lambda=0.1, p_r=TCP, p_o=TCP + [0.1, 0, 0],
                                   link_index=10, p_r_local=P_LOCAL)
    assert flag and out["flag"][0] == 1.0 and out["ref_counter"][0] == 1.0
    np.testing.assert_allclose(out["q_ref"], q_av, atol=1e-12)
    np.testing.assert_allclose(out["x_ref"], np.r_[q_av, np.zeros(7)], atol=1e-12)
    np.testing.assert_array_equal(out["xdot_ref"], np.zeros(14))
    # changing the inputs without an update changes no output (held state)
    _fix(sys_, ctx, Lambda=math.inf, valid=0.0)
    for name, value in _outputs(sys_, ctx).items():
        np.testing.assert_array_equal(value, out[name])


def test_counter_increments_exactly_when_q_star_changes():
    sys_ = PotentialFieldReference()
    ctx = sys_.CreateDefaultContext()
    counts = []
    for Lambda, q in ((1.0, Q_READY), (0.5, Q_READY), (0.2, Q_READY), (0.2, Q_READY + 0.01), (0.2, Q_READY + 0.01),
                      (0.35, Q_READY), (math.inf, Q_READY)):
        _fix(sys_, ctx, Lambda=Lambda, q=q)
        _step(sys_, ctx)
        counts.append(_outputs(sys_, ctx)["ref_counter"][0])
    # q_d, q_d (no change), q_av, q_av' (new q), same q_av' (no change), back to q_d, q_d
    assert counts == [0.0, 0.0, 1.0, 2.0, 2.0, 3.0, 3.0]


def test_q_d_without_obstacle_and_when_invalid():
    sys_ = PotentialFieldReference()
    ctx = sys_.CreateDefaultContext()
    for kwargs in (dict(Lambda=0.1, valid=0.0), dict(Lambda=math.inf), dict(Lambda=0.3)):
        _fix(sys_, ctx, q=Q_READY + 0.05, **kwargs)
        _step(sys_, ctx)
        out = _outputs(sys_, ctx)
        np.testing.assert_array_equal(out["q_ref"], Q_READY)
        assert out["flag"][0] == 0.0
    # only x connected: no obstacle input at all
    bare = PotentialFieldReference()
    bctx = bare.CreateDefaultContext()
    bare.GetInputPort("x").FixValue(bctx, np.zeros(14))
    _step(bare, bctx)
    np.testing.assert_array_equal(bare.GetOutputPort("q_ref").Eval(bctx), Q_READY)


def test_bad_link_index_raises_naming_the_block():
    sys_ = PotentialFieldReference()
    sys_.set_name("avoid")
    ctx = sys_.CreateDefaultContext()
    _fix(sys_, ctx, Lambda=0.1)
    sys_.GetInputPort("link_index").FixValue(ctx, [12.0])
    with pytest.raises(SimulationError, match="avoid: link_index"):
        _step(sys_, ctx)


def test_held_between_frames_in_a_simulation():
    """Λ ramps through λ0; q_ref changes only at the 30 Hz samples and the flag is Λ(t_k) < λ0."""
    builder = DiagramBuilder()
    ref = builder.AddSystem(PotentialFieldReference())
    lam = PiecewisePolynomial.FirstOrderHold([0.0, 0.5], [[0.5, 0.1]])
    src = builder.AddSystem(TrajectorySource(lam))
    builder.Connect(src.get_output_port(0), ref.GetInputPort("Lambda"))
    p_r = TCP
    consts = {"x": np.r_[Q_READY, np.zeros(7)], "p_r": p_r, "p_o": p_r + [0.2, 0.0, 0.0], "link_index": [10.0],
              "p_r_local": P_LOCAL, "valid": [1.0]}
    for name, value in consts.items():
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.asarray(value, float))).get_output_port(0),
                        ref.GetInputPort(name))
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    rctx = ref.GetMyContextFromRoot(ctx)
    sim.Initialize()
    samples = []
    for t in (np.arange(60) + 0.5) * CAMERA_PERIOD / 4:   # never exactly on a frame time
        sim.AdvanceTo(t)
        samples.append((t, ref.GetOutputPort("flag").Eval(rctx)[0], ref.GetOutputPort("q_ref").Eval(rctx).copy(),
                        ref.GetOutputPort("ref_counter").Eval(rctx)[0]))
    for t, flag, q_ref, count in samples:
        tk = math.floor(t / CAMERA_PERIOD) * CAMERA_PERIOD     # the last frame time
        lam_k = 0.5 - 0.8 * tk
        assert flag == (1.0 if lam_k < 0.3 else 0.0), t
        if lam_k >= 0.3:
            np.testing.assert_array_equal(q_ref, Q_READY)
            assert count == 0.0
    # within one frame the output is constant; it changes at every frame in avoidance (Λ changes)
    in_avoid = [s for s in samples if s[1] == 1.0]
    by_frame = {}
    for t, _, q_ref, count in in_avoid:
        by_frame.setdefault(math.floor(t / CAMERA_PERIOD), []).append((q_ref, count))
    for rows in by_frame.values():
        for q_ref, count in rows[1:]:
            np.testing.assert_array_equal(q_ref, rows[0][0])
            assert count == rows[0][1]
    counts = [rows[0][1] for _, rows in sorted(by_frame.items())]
    assert counts == list(range(1, len(counts) + 1))
