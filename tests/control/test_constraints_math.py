"""Scheme A (§6.1, spec-ch6 §3.5): box distance, normal, safe state, mode logic, the two nominal
laws, and the derived reference windows of spec-ch6 §7 for the §6.A box."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.control.constraints_math import (
    ConstrainedNominalConfig,
    ConstrainedNominalLaw,
    JointBoxConfig,
    TimeVaryingBox,
    box_distance,
    mode_trajectory,
    next_mode,
    planar_panda_box_config,
    planar_panda_constrained_config,
    safe_positions,
    violation,
    windows,
)
from dnnism_drake.control.nominal_math import FeedbackLinearizingNominalConfig
from dnnism_drake.control.sources_math import SinusoidalTrajectory
from dnnism_drake.errors import ConfigError

LO = np.array([-1.0, -2.0])
HI = np.array([1.0, 0.5])
D_STAR = math.sqrt(0.05)


# ------------------------------------------------------------------ geometry
def test_inside_point_distance_both_readings():
    q = np.array([0.3, 0.2])              # slacks: 1.3, 2.2 (lower), 0.7, 0.3 (upper) -> upper face of joint 1
    g = box_distance(q, LO, HI, "euclidean")
    assert g.inside and g.index == 1 and g.upper
    assert g.d_c == pytest.approx(0.3, abs=1e-15) and g.slack == pytest.approx(0.3, abs=1e-15)
    np.testing.assert_allclose(g.q_c, [0.3, 0.5])
    np.testing.assert_array_equal(g.n_q, [0.0, -1.0])
    gs = box_distance(q, LO, HI, "squared")
    assert gs.d_c == pytest.approx(0.09, abs=1e-15)
    # n_hat = (x - x_c)/||x - x_c|| by its definition
    np.testing.assert_allclose((q - g.q_c) / np.linalg.norm(q - g.q_c), g.n_q)
    # d_c is the Euclidean distance to the complement: brute force over points just outside
    rng = np.random.default_rng(0)
    best = np.inf
    for _ in range(4000):
        p = rng.uniform([-1.5, -2.5], [1.5, 1.0])
        if np.any(p < LO) or np.any(p > HI):
            best = min(best, np.linalg.norm(p - q))
    assert g.d_c <= best + 1e-12 and best - g.d_c < 0.05


def test_lower_face_and_on_a_face():
    g = box_distance(np.array([-0.9, 0.0]), LO, HI)
    assert g.index == 0 and not g.upper and g.d_c == pytest.approx(0.1)
    np.testing.assert_array_equal(g.n_q, [1.0, 0.0])
    on = box_distance(np.array([0.2, 0.5]), LO, HI, "squared")      # exactly on the upper face of joint 1
    assert on.inside and on.d_c == 0.0 and on.index == 1 and on.upper
    np.testing.assert_array_equal(on.n_q, [0.0, -1.0])


def test_outside_point_deviation_most_violated_face():
    q = np.array([1.1, -2.4])             # violates joint 0 upper by 0.1 and joint 1 lower by 0.4 (most)
    for reading in ("euclidean", "squared"):
        g = box_distance(q, LO, HI, reading)
        assert not g.inside and g.d_c == 0.0
        assert g.index == 1 and not g.upper and g.slack == pytest.approx(-0.4)
        np.testing.assert_allclose(g.q_c, [1.1, -2.0])
        np.testing.assert_array_equal(g.n_q, [0.0, 1.0])            # inward normal of the lower face


def test_corner_tie_breaks_lower_face_first():
    q = np.array([-0.8, -1.8])            # 0.2 from the lower faces of both joints
    g = box_distance(q, LO, HI)
    assert g.index == 0 and not g.upper and g.d_c == pytest.approx(0.2)
    q = np.array([0.8, 0.3])              # 0.2 from both upper faces
    g = box_distance(q, LO, HI)
    assert g.index == 0 and g.upper


def test_safe_state_readings():
    q = np.array([0.3, 0.4])              # upper face of joint 1 at 0.1
    g = box_distance(q, LO, HI)
    np.testing.assert_allclose(safe_positions(q, g, 0.2, "A"), [0.3, 0.3])   # 0.2 inside the face
    np.testing.assert_allclose(safe_positions(q, g, 0.2, "B"), [0.3, 0.2])   # x + 0.2 n_hat
    law = ConstrainedNominalLaw(_cfg(box=_box()), 2)
    x = np.array([0.3, 0.4, 0.7, -0.2])
    x_s = law.safe_state(x, law.geometry(x, 0.0))
    np.testing.assert_allclose(x_s, [0.3, 0.3, 0.7, -0.2])                 # zero velocity block in x - x_s


# ------------------------------------------------------------------ mode
def test_mode_switches_exactly_at_d_star():
    assert next_mode(D_STAR, D_STAR) == 0.0
    assert next_mode(np.nextafter(D_STAR, 0.0), D_STAR) == 1.0
    # along a trajectory crossing d*: the switch sample is the first with d_c < d*
    t = np.linspace(0.0, 1.0, 1001)
    q = np.column_stack([0.5 + 0.5 * t, np.full_like(t, -0.5)])            # upper slack of joint 0: 0.5 - 0.5 t
    box = TimeVaryingBox(_box())
    for reading in ("euclidean", "squared"):
        md, d, idx = mode_trajectory(t, q, box, D_STAR, reading)
        k = int(np.argmax(md))
        assert k > 0 and d[k] < D_STAR <= d[k - 1] and np.all(md[k:] == 1.0) and np.all(md[:k] == 0.0)
        slack = 0.5 - 0.5 * t
        want = slack if reading == "euclidean" else slack ** 2
        assert k == int(np.argmax(want < D_STAR)) and np.all(idx[k:] == 0)


def test_hysteresis_band():
    d = D_STAR
    assert next_mode(0.95 * d, d, 0.0, 0.1) == 0.0        # off: needs d_c < 0.9 d*
    assert next_mode(0.85 * d, d, 0.0, 0.1) == 1.0
    assert next_mode(1.05 * d, d, 1.0, 0.1) == 1.0        # on: stays until d_c >= 1.1 d*
    assert next_mode(1.1 * d, d, 1.0, 0.1) == 0.0


# ------------------------------------------------------------------ config
def _box():
    return JointBoxConfig(times=[0.0], lower=[LO.tolist()], upper=[HI.tolist()])


def _cfg(**kw):
    base = ConstrainedNominalConfig(period=1e-3, box=_box(), d_star=D_STAR, safe_offset=0.2, ka=10.0,
                                    tracking=FeedbackLinearizingNominalConfig(kp=5.0, kd=5.0))
    return dataclasses.replace(base, **kw)


def test_validation_names_the_field():
    bad = JointBoxConfig(times=[0.0, 1.0], lower=[[-1.0, -1.0], [0.2, -1.0]], upper=[[1.0, 1.0], [0.1, 1.0]])
    with pytest.raises(ConfigError, match=r"lower\[1\]\[0\].*empty"):
        _cfg(box=bad).validate()
    with pytest.raises(ConfigError, match="d_star is not set"):
        _cfg(d_star=0.0).validate()
    with pytest.raises(ConfigError, match="threshold_reading"):
        _cfg(threshold_reading="manhattan").validate()
    with pytest.raises(ConfigError, match="safe_state_reading"):
        _cfg(safe_state_reading="C").validate()
    with pytest.raises(ConfigError, match="ka is not set"):
        _cfg(ka=0.0).validate()
    with pytest.raises(ConfigError, match="hysteresis"):
        _cfg(hysteresis=1.5).validate()
    planar_panda_constrained_config().validate()
    planar_panda_constrained_config("squared").validate()


def test_time_varying_box_from_callables():
    box = TimeVaryingBox(lower_fn=lambda t: [-1.0 + 0.1 * t], upper_fn=lambda t: [1.0])
    lo, hi = box.bounds(2.0)
    assert lo[0] == pytest.approx(-0.8) and hi[0] == 1.0
    with pytest.raises(ConfigError, match="lower < upper"):
        box.bounds(30.0)


# ------------------------------------------------------------------ laws
def test_laws_match_their_formulas():
    rng = np.random.default_rng(3)
    m = 3
    cfg = planar_panda_constrained_config(box=JointBoxConfig(times=[0.0], lower=[[-1.0] * 3], upper=[[1.0] * 3]))
    law = ConstrainedNominalLaw(cfg, m)
    A = rng.normal(size=(m, m))
    B = A @ A.T + m * np.eye(m)
    f = rng.normal(size=m)
    x = np.array([0.1, 0.95, -0.3, 0.4, -0.7, 0.2])                       # joint 1 at 0.05 from its upper face
    xr = rng.normal(size=6)
    xdr = rng.normal(size=6)
    un, mode, g, x_s = law(0.0, x, xr, xdr, f, B)
    assert mode == 1.0 and g.index == 1
    q_s = x[:3].copy()
    q_s[1] = 0.8
    np.testing.assert_allclose(x_s[:3], q_s)
    np.testing.assert_allclose(un, -np.linalg.solve(B, f + 10.0 * (x[:3] - q_s)), rtol=1e-12)
    x2 = x.copy()
    x2[1] = 0.0                                                            # far from every face: tracking (5.73)
    un, mode, _, _ = law(0.0, x2, xr, xdr, f, B)
    e = x2 - xr
    assert mode == 0.0
    np.testing.assert_allclose(un, np.linalg.solve(B, xdr[3:] - f - 5.0 * e[:3] - 5.0 * e[3:]), rtol=1e-12)
    # damping option: + K_da qdot_i* on the critical joint only
    lawd = ConstrainedNominalLaw(dataclasses.replace(cfg, avoidance_damping=4.0), m)
    und, _, _, _ = lawd(0.0, x, xr, xdr, f, B)
    damp = np.zeros(3)
    damp[1] = 4.0 * x[4]
    np.testing.assert_allclose(und, -np.linalg.solve(B, f + 10.0 * (x[:3] - q_s) + damp), rtol=1e-12)


def _closed_loop(cfg, q_ref_fn, x0, T, dt=1e-3):
    """Exact-model closed loop of q'' = f(x) + B(x) u with u = u_n (the ideal ISM in sliding mode
    applies exactly the nominal: u_r's equivalent cancels only h, here 0)."""
    m = 2
    law = ConstrainedNominalLaw(cfg, m)
    x = np.array(x0, dtype=float)
    mode = 0.0

    def fB(x):
        q, v = x[:2], x[2:]
        f = np.array([-0.5 * np.sin(q[0]) * v[1], 0.3 * np.cos(q[1]) * v[0]])
        B = np.array([[2.0 + 0.5 * np.cos(q[1]), 0.3], [0.3, 1.0]])
        return f, B

    rows = []
    for k in range(int(round(T / dt))):
        t = k * dt
        y, yd, ydd = q_ref_fn(t)
        f, B = fB(x)
        un, mode, g, x_s = law(t, x, np.concatenate([y, yd]), np.concatenate([yd, ydd]), f, B, mode)
        rows.append(np.concatenate([[t], x, [mode, g.d_c, g.index], x_s]))
        x = x + dt * np.concatenate([x[2:], f + B @ un])                  # semi-explicit Euler
    return np.array(rows)


def test_avoidance_regulates_the_critical_joint_to_the_safe_state_with_damping():
    """A constant reference 0.1 below the lower face of joint 0: with the damping option the
    critical joint settles at q_s = lo + 0.2 (reading A) and stays inside; joint 1 keeps tracking
    until the switch, then coasts (q'' = 0 in avoidance: zero error block)."""
    cfg = _cfg(avoidance_damping=2.0 * math.sqrt(10.0))
    ref = lambda t: (np.array([LO[0] - 0.1, 0.0]), np.zeros(2), np.zeros(2))   # noqa: E731
    r = _closed_loop(cfg, ref, [0.0, 0.0, 0.0, 0.0], 8.0)
    q0 = r[:, 1]
    assert np.min(q0) > LO[0]                                              # never violated
    assert abs(q0[-1] - (LO[0] + 0.2)) < 1e-3 and abs(r[-1, 3]) < 1e-3
    assert r[-1, 5] == 1.0 and np.all(r[-1000:, 7] == 0)                  # avoidance on joint 0
    np.testing.assert_allclose(r[-1, 8:10], [LO[0] + 0.2, r[-1, 2]], atol=1e-12)      # x_s of reading A


def test_literal_avoidance_keeps_a_violating_sinusoid_inside():
    """Literal law (no damping, no hysteresis): the reference crosses the upper face of joint 1
    by 0.3 rad; q stays inside the box, the critical joint oscillates about q_s (undamped spring,
    P10) and the reference is tracked again when it is admissible."""
    cfg = _cfg()
    w = 0.8
    ref = lambda t: (np.array([0.2 * np.sin(t), 0.3 + 0.5 * np.sin(w * t)]),          # noqa: E731
                     np.array([0.2 * np.cos(t), 0.5 * w * np.cos(w * t)]),
                     np.array([-0.2 * np.sin(t), -0.5 * w * w * np.sin(w * t)]))
    r = _closed_loop(cfg, ref, [0.0, 0.3, 0.2, 0.4], 16.0)
    t, q = r[:, 0], r[:, 1:3]
    viol = violation(t, q, TimeVaryingBox(_box()))
    assert viol.max() == 0.0
    y = np.array([ref(tk)[0] for tk in t])
    admissible = (y[:, 1] < HI[1] - 0.5) & (t > 1.0)                    # reference far from the face
    ref_viol = violation(t, y, TimeVaryingBox(_box()))
    assert ref_viol.max() > 0.29                                          # the reference does violate
    on = r[:, 5] == 1.0
    assert on.any() and np.all(r[on, 7] == 1)                            # avoidance on joint 1 only
    # the non-critical joint coasts in avoidance (q0'' = 0: the error block of x - x_s is zero)
    both = on[1:] & on[:-1]
    acc0 = np.diff(r[:, 3]) / 1e-3
    assert np.max(np.abs(acc0[both])) < 1e-9
    # tracking recovers once the reference is deep inside again (Kp = Kd = 5: poles -1.38, -3.62)
    late = admissible & (t > 9.0)
    err = np.max(np.abs(q - y), axis=1)
    first, last = np.flatnonzero(late)[[0, -1]]
    assert err[last] < 0.02 and err[last] < 0.1 * err[first]


def test_literal_law_overshoots_a_fast_approach_and_damping_prevents_it():
    """P10: the literal avoidance law is an undamped spring about q_s (omega = sqrt(K_a)); entering
    the d* band at v > offset * omega (0.63 rad/s here) carries q across the face. The damping
    option (critical, 2 sqrt(K_a)) keeps it inside. Measured, not tuned: both are asserted."""
    w = 2.0
    ref = lambda t: (np.array([0.0, 0.5 * np.sin(w * t)]), np.array([0.0, 0.5 * w * np.cos(w * t)]),   # noqa: E731
                     np.array([0.0, -0.5 * w * w * np.sin(w * t)]))
    box = TimeVaryingBox(_box())
    lit = _closed_loop(_cfg(), ref, [0.0, 0.0, 0.0, 1.0], 4.0)
    damp = _closed_loop(_cfg(avoidance_damping=2.0 * math.sqrt(10.0)), ref, [0.0, 0.0, 0.0, 1.0], 4.0)
    assert violation(lit[:, 0], lit[:, 1:3], box).max() > 0.02
    assert violation(damp[:, 0], damp[:, 1:3], box).max() == 0.0


# ------------------------------------------------------------------ §6.A derived windows (spec §7)
def _panda_reference(c=math.pi / 2):
    return SinusoidalTrajectory(offset=(0.0, -c, c), amplitude=(0.25, 0.75, 0.9), frequency=(2.0, 1.0, 1.0),
                                phase=(0.0, math.pi / 2, math.pi / 2))


def test_planar_panda_reference_windows():
    t = np.arange(0.0, 20.0, 1e-3)
    q = _panda_reference().value(t)
    box = TimeVaryingBox(planar_panda_box_config())
    viol = violation(t, q, box)
    w = windows(t, viol.max(axis=1) > 0.0)
    assert len(w) == 1 and w[0][0] == pytest.approx(15.47, abs=0.005) and w[0][1] == pytest.approx(15.94, abs=0.005)
    assert np.all(viol[:, [0, 2]] == 0.0) and viol[:, 1].max() == pytest.approx(0.021, abs=0.0005)
    # Euclidean d* = sqrt(0.05): joint 4 (index 1) only, on about [14.88, 16.0)
    md, _, idx = mode_trajectory(t, q, box, D_STAR, "euclidean")
    w = windows(t, md > 0.5)
    assert len(w) == 1 and w[0][0] == pytest.approx(14.88, abs=0.005) and 15.99 <= w[0][1] < 16.0
    assert set(idx[md > 0.5].tolist()) == {1}
    # squared reading (0.473 rad): [12.02, 13.11] on joint 6 (upper), [14.49, 16.01] on joint 4
    md, _, idx = mode_trajectory(t, q, box, D_STAR, "squared")
    w = windows(t, md > 0.5)
    assert len(w) == 2
    np.testing.assert_allclose(w, [[12.02, 13.11], [14.49, 16.01]], atol=0.006)
    on1 = (t >= w[0][0]) & (t <= w[0][1])
    on2 = (t >= w[1][0]) & (t <= w[1][1])
    assert set(idx[on1].tolist()) == {2} and set(idx[on2].tolist()) == {1}


def test_windows_helper():
    t = np.arange(10) * 0.1
    assert windows(t, [0, 1, 1, 0, 0, 1, 0, 0, 1, 1]) == [[0.1, 0.2], [0.5, 0.5], [0.8, 0.9]]
    assert windows(t, np.zeros(10)) == []


def test_config_round_trips_through_yaml():
    from dnnism_drake.experiments import load_config
    from dnnism_drake.experiments.config import dump_config

    cfg = planar_panda_constrained_config("squared", safe_state_reading="B", hysteresis=0.1)
    back = load_config(ConstrainedNominalConfig, data=dump_config(cfg))
    assert back == cfg
