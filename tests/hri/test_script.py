"""The scripted human of Ch. 10 (spec-ch10 §3.2 E2): waypoint timing from speeds, YAML, the
presets' geometry against the robot at q_d, and the Drake trajectories."""

import math

import numpy as np
import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import dump_config, load_config
from dnnism_drake.hri import human_math as hm
from dnnism_drake.hri import script as S
from dnnism_drake.hri import script_math as sm
from dnnism_drake.plants.panda import kinematics as K
from dnnism_drake.plants.panda.parameters import Q_READY

H = 1.75
ARMS = list(S.RELAXED_ARMS)
TCP = K.fk_ee(Q_READY)[:3, 3]
LAMBDA0 = 0.3


@pytest.fixture(scope="module")
def shell():
    return sm.panda_shell(Q_READY)


@pytest.fixture(scope="module")
def ch10():
    return S.chapter10_script(seed=0)


def _speeds(script, t, points):
    """Finite-difference speeds of (T, M, 3) points sampled at times t."""
    return np.linalg.norm(np.diff(points, axis=0), axis=2) / np.diff(t)[:, None]


# ----------------------------------------------------------------------------- timing
def test_waypoint_times_follow_the_speeds_durations_and_dwells():
    reach = ARMS[:3] + [1.2, 0.0, 0.4]
    script = S.HumanScriptConfig(waypoints=[
        S.HumanWaypoint("w0", [2.0, 0.0, 0.0, 0.0], ARMS, dwell=1.5),
        S.HumanWaypoint("w1", [2.0, 0.6, 0.0, 0.0], [], speed=0.3, track="base"),            # 0.6 m at 0.3 m/s
        S.HumanWaypoint("w2", [], reach, duration=0.8, dwell=0.25),                          # time-based
        S.HumanWaypoint("w3", [2.8, 0.0, 0.0, 0.0], [], speed=0.5, track="hand_r"),          # 1.0 m at 0.5 m/s
        S.HumanWaypoint("w4", [], ARMS, speed=0.4, track="any"),
    ])
    script.validate()
    arr = script.arrival_times()
    assert arr[:4] == pytest.approx([0.0, 1.5 + 2.0, 3.5 + 0.8, 4.3 + 0.25 + 2.0])
    # an arm move with track "any": the fastest keypoint peaks at the speed (the hand here)
    t = np.linspace(arr[3], arr[4], 401)
    bases, arms = script.sample(t)
    kp = np.array([sm.keypoints(H, b, a) for b, a in zip(bases, arms)])
    assert np.max(_speeds(script, t, kp)) == pytest.approx(0.4, rel=2e-2)
    assert script.end_time() == pytest.approx(arr[4])
    # a pure translation at constant speed: every point moves at exactly the speed
    t = np.linspace(arr[1] - 2.0 + 0.01, arr[1] - 0.01, 50)
    np.testing.assert_allclose(_speeds(script, t, script.hand_positions(t)[:, None, :]), 0.3, rtol=1e-9)


def test_smooth_profile_keeps_the_peak_speed():
    wps = [S.HumanWaypoint("s0", [1.0, 0.0, 0.0, 0.0], ARMS), S.HumanWaypoint("s1", [1.0, 1.0, 0.0, 0.0], [],
                                                                           speed=0.5, track="base")]
    lin = S.HumanScriptConfig(waypoints=wps)
    smooth = S.HumanScriptConfig(waypoints=wps, profile="smooth")
    assert smooth.end_time() == pytest.approx(1.5 * lin.end_time())
    t = np.linspace(0.0, smooth.end_time(), 3001)
    y = smooth.sample(t)[0][:, 1]
    assert np.max(np.abs(np.diff(y) / np.diff(t))) == pytest.approx(0.5, rel=1e-3)


def test_drake_trajectories_match_the_numpy_schedule():
    for profile in ("linear", "smooth"):
        script = S.scenario_a()
        script = S.HumanScriptConfig(waypoints=script.waypoints, profile=profile)
        base_traj, arm_traj = S.script_trajectories(script)
        assert (base_traj.rows(), arm_traj.rows()) == (4, 6)
        for t in (0.0, 0.7, 2.345, 5.0, 9.9, script.end_time(), script.end_time() + 3.0):
            b, a = script.sample(t)
            np.testing.assert_allclose(base_traj.value(t).ravel(), b, atol=1e-12)
            np.testing.assert_allclose(arm_traj.value(t).ravel(), a, atol=1e-12)


def test_scripted_human_in_a_diagram_puts_the_hand_where_the_script_says():
    from pydrake.geometry import SceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    script = S.scenario_a()
    handles = S.add_scripted_human(builder, sg, script)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    for t in (0.0, 3.0, 5.5):
        ctx.SetTime(t)
        poses = handles.system.frame_poses(handles.system.GetMyContextFromRoot(ctx))
        hand = poses["forearm_r"] @ next(p for p in handles.system.primitives if p.name == "hand_r").X_FG
        np.testing.assert_allclose(hand[:3, 3], script.hand_positions(t)[0], atol=1e-12)
    from dnnism_drake.hri.human import HumanConfig
    with pytest.raises(ConfigError, match="height_m"):
        S.add_scripted_human(DiagramBuilder(), SceneGraph(), script, HumanConfig(height_m=1.6))


# ----------------------------------------------------------------------------- YAML
def test_yaml_round_trip(ch10):
    text = dump_config(ch10)
    back = load_config(S.HumanScriptConfig, data=text)
    assert back == ch10
    assert S.load_human_script(data=text) == ch10
    np.testing.assert_array_equal(back.schedule()[0], ch10.schedule()[0])
    assert "a:approach" in text and "speed: 0.2" in text


@pytest.mark.parametrize("edit, message", [
    (("speed: 0.2\n", "sped: 0.2\n"), r"waypoints\[1\] \('a:approach'\).*sped"),
    (("track: hand_r", "track: hand"), r"waypoints\[1\] \('a:approach'\)\.track='hand'; allowed"),
    (("speed: 0.2", "speed: -0.2"), r"waypoints\[1\] \('a:approach'\)\.speed=-0\.2 must be"),
    (("speed: 0.2", "speed: fast"), r"waypoints\[1\] \('a:approach'\).*'fast'"),
    (("speed: 0.2", "speed: 0.0"), r"waypoints\[1\] \('a:approach'\): give a speed > 0"),
    (("dwell: 3.0", "dwell: 3.0\n  duration: 2.0"), r"waypoints\[1\] \('a:approach'\): give speed=0\.2 or duration"),
    (("arms: [0.15", "arms: [9.0, 0.15"), r"waypoints\[0\] \('a:start'\): arms has size 7; expected 6"),
    (("dwell: 1.0", "dwell: 1.0\n  speed: 1.0"), r"waypoints\[0\] \('a:start'\): the first waypoint"),
])
def test_a_bad_entry_gives_one_error_naming_it(edit, message):
    text = dump_config(S.scenario_a())
    old, new = edit
    assert old in text
    with pytest.raises(ConfigError, match=message):
        S.load_human_script(data=text.replace(old, new, 1))


def test_other_validation_errors():
    with pytest.raises(ConfigError, match="waypoints is empty"):
        S.HumanScriptConfig().validate()
    with pytest.raises(ConfigError, match=r"waypoints\[0\].base is empty"):
        S.HumanScriptConfig(waypoints=[S.HumanWaypoint(arms=ARMS, dwell=1.0)]).validate()
    static = [S.HumanWaypoint("p", [1.0, 0.0, 0.0, 0.0], ARMS), S.HumanWaypoint("q", [1.0, 0.0, 0.0, 0.5], [],
                                                                           speed=0.3, track="base")]
    with pytest.raises(ConfigError, match=r"waypoints\[1\] \('q'\): the tracked point \('base'\) does not move"):
        S.HumanScriptConfig(waypoints=static).validate()
    with pytest.raises(ConfigError, match="profile"):
        S.HumanScriptConfig(waypoints=static[:1], profile="cubic").validate()


# ----------------------------------------------------------------------------- presets
@pytest.mark.parametrize("speed", [0.2, 0.1, 1.0])
def test_scenario_a_hand_approaches_the_tcp_head_on(speed):
    script = S.scenario_a(speed)
    arr = script.arrival_times()
    start, stop = TCP + [0.7, 0.0, 0.0], TCP + [0.04, 0.0, 0.0]
    np.testing.assert_allclose(script.hand_positions(0.0)[0], start, atol=1e-12)
    np.testing.assert_allclose(script.hand_positions(arr[1])[0], stop, atol=1e-12)
    assert arr[1] - 1.0 == pytest.approx(0.66 / speed)              # lead-in 1 s, 0.66 m at speed
    assert arr[2] - arr[1] == pytest.approx(3.0 + 0.66 / 0.2)       # dwell 3 s, retreat at 0.2 m/s
    t = np.linspace(1.0 + 1e-6, arr[1] - 1e-6, 40)
    p = script.hand_positions(t)
    np.testing.assert_allclose(p[:, 1:], np.tile(TCP[1:], (t.size, 1)), atol=1e-12)    # on the x line
    np.testing.assert_allclose(np.diff(p[:, 0]) / np.diff(t), -speed, rtol=1e-9)      # along -x at speed
    np.testing.assert_allclose(script.hand_positions(arr[1] + 2.9)[0], stop, atol=1e-12)  # dwell
    assert np.linalg.norm(stop - TCP) == pytest.approx(0.04)


def test_the_approach_speed_is_one_field(ch10):
    fast = S.with_speed(ch10, "a:approach", 1.0)
    assert [new.label for new, old in zip(fast.waypoints, ch10.waypoints) if new != old] == ["a:approach"]
    assert fast.arrival_times()[1] == pytest.approx(1.0 + 0.66)
    text = dump_config(ch10)
    edited = S.load_human_script(data=text.replace("speed: 0.2\n  duration: 0.0\n  dwell: 3.0",
                                                   "speed: 0.5\n  duration: 0.0\n  dwell: 3.0", 1))
    assert edited.arrival_times()[1] == pytest.approx(1.0 + 0.66 / 0.5)
    assert S.chapter10_script(approach_speed=0.5).arrival_times()[1] == pytest.approx(1.0 + 0.66 / 0.5)


def test_scenario_b_forearm_sweeps_past_the_elbow(shell):
    script = S.scenario_b()
    arr = script.arrival_times()
    t = np.linspace(arr[0] + 0.5, arr[1], 61)
    p = script.hand_positions(t)
    np.testing.assert_allclose(np.diff(p[:, 1]) / np.diff(t), 0.25, rtol=1e-9)   # laterally (+y) at 0.25
    elbow = K.forward_kinematics(Q_READY)[3][:3, 3]
    np.testing.assert_allclose(p[:, 2], elbow[2], atol=1e-12)                     # at the elbow's height
    bases, arms = script.sample(t)
    gaps = np.array([sm.clearance_to_robot(H, b, a, shell) for b, a in zip(bases, arms)])
    assert gaps.min() == pytest.approx(0.15, abs=2e-3)                            # inside λ0, > 0.12
    assert gaps[0] > LAMBDA0 and gaps[-1] > LAMBDA0
    k = int(np.argmin(gaps))
    assert abs(p[k, 1] - elbow[1]) < 0.15                                         # closest when passing it
    arm_only = sm.clearance_to_robot(H, bases[k], arms[k], shell, exclude=("torso", "head", "neck", "leg_l",
                                                                           "leg_r", "upper_arm_l", "forearm_l",
                                                                           "hand_l", "upper_arm_r"))
    assert arm_only == pytest.approx(gaps[k])                                     # the forearm/hand is closest


def test_scenario_c_torso_walks_past_outside_lambda0(shell):
    script = S.scenario_c()
    arr = script.arrival_times()
    t = np.linspace(arr[0], arr[1], 91)
    bases, arms = script.sample(t)
    d_torso = np.array([sm.body_to_axis_distance(H, b, a) for b, a in zip(bases, arms)])
    assert 0.5 <= d_torso.min() <= 0.6
    assert d_torso.min() == pytest.approx(0.58, abs=1e-3)
    gaps = np.array([sm.clearance_to_robot(H, b, a, shell) for b, a in zip(bases[::3], arms[::3])])
    assert gaps.min() > LAMBDA0 + 0.02                                            # no avoidance expected
    moving = t[1:] > script.waypoints[0].dwell + 0.05
    np.testing.assert_allclose((np.diff(bases[:, 0]) / np.diff(t))[moving], 0.5, rtol=1e-9)   # 0.5 m/s along +x


def test_scenario_d_is_reproducible_and_within_bounds(shell):
    a, b, c = S.scenario_d(3), S.scenario_d(3), S.scenario_d(4)
    assert a == b and a.seed == 3
    assert a != c
    randoms = [wp for wp in a.waypoints if wp.label.startswith("d:random")]
    assert len(randoms) >= 2
    for wp in randoms:
        assert 0.1 <= sm.clearance_to_robot(H, wp.base, wp.arms, shell) <= 0.8
    t = np.linspace(0.0, a.end_time(), 400)
    bases, arms = a.sample(t)
    kp = np.array([sm.keypoints(H, bb, aa) for bb, aa in zip(bases, arms)])
    random_end = a.arrival_times()[len(randoms)] + randoms[-1].dwell
    assert np.max(_speeds(a, t, kp)[t[1:] <= random_end]) <= 0.3 * 1.03
    gaps = np.array([sm.clearance_to_robot(H, bb, aa, shell) for bb, aa in zip(bases[::4], arms[::4])])
    assert gaps.min() >= 0.1 - 5e-3


def test_chapter10_script_keeps_the_body_out_of_the_robot(ch10, shell):
    assert ch10.end_time() == pytest.approx(40.0)
    labels = [wp.label for wp in ch10.waypoints]
    for tag in ("a:approach", "b:sweep", "c:pass", "d:random0", "d:exit"):
        assert tag in labels
    assert labels.index("a:approach") < labels.index("b:sweep") < labels.index("c:pass") < labels.index("d:random0")
    t = np.arange(0.0, 40.0, 0.1)
    bases, arms = ch10.sample(t)
    gaps = np.array([sm.clearance_to_robot(H, b, a, shell) for b, a in zip(bases, arms)])
    hand = ch10.hand_positions(t)
    stop = TCP + [0.04, 0.0, 0.0]
    contact = np.linalg.norm(hand - stop, axis=1) < 0.03            # only where (a) intends it
    assert np.all(gaps[~contact] > 0.0)
    assert contact.any() and gaps[contact].min() > -0.03
    for i in np.flatnonzero(contact):                               # and only the right hand
        assert sm.clearance_to_robot(H, bases[i], arms[i], shell, exclude=("hand_r",)) > 0.0
    assert np.all(gaps[t >= 37.0] > LAMBDA0)                        # the robot can return to q_d
    assert gaps[t < 0.5].min() > LAMBDA0                            # and starts undisturbed


# ----------------------------------------------------------------------------- helpers
def test_reach_posture_and_base_for_hand():
    phi, eps = sm.reach_posture(H, 0.45, 0.2)
    base = sm.base_for_hand(H, [0.3, 0.1, 0.5], math.pi, ARMS[:3] + [phi, 0.0, eps])
    np.testing.assert_allclose(hm.hand_position(H, base, ARMS[:3] + [phi, 0.0, eps]), [0.3, 0.1, 0.5], atol=1e-12)
    shoulder = hm.frame_poses(H, base, ARMS[:3] + [phi, 0.0, eps])["upper_arm_r"][:3, 3]
    np.testing.assert_allclose(shoulder - [0.3, 0.1, 0.5], [0.45, 0.0, 0.2], atol=1e-12)   # facing -x
    with pytest.raises(ConfigError, match="reaches"):
        sm.reach_posture(H, 0.7, 0.2)


def test_detour_keeps_the_radius():
    corners = sm.detour([1.5, -0.2], [-1.0, -0.4], radius=0.95)
    path = np.array([[1.5, -0.2]] + corners + [[-1.0, -0.4]])
    s = np.linspace(0.0, 1.0, 50)
    for p0, p1 in zip(path[:-1], path[1:]):
        pts = p0 + s[:, None] * (p1 - p0)
        assert np.min(np.linalg.norm(pts, axis=1)) >= 0.95 - 1e-9
    assert sm.detour([1.5, 1.0], [1.5, -1.0], radius=0.95) == []
