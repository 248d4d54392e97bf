"""Fault profiles: the Sec. 7.4 / Table 8.1 numbers, windows, bounds, validation, YAML."""

import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from dnnism_drake.errors import ConfigError
from dnnism_drake.faults import (FaultProfile, FaultScenario, FaultTerm, chapter7_actuator_fault,
                                 chapter8_fault_scenario, ramp_term, sinusoid_term, step_term)


def test_chapter7_fault_is_the_dissertation_formula():
    p = chapter7_actuator_fault()
    p.validate()
    ts = np.linspace(0.0, 20.0, 4001)
    expected = np.where(ts < 15.0, 0.1 * np.sin(2 * np.pi * ts) + 0.05 * np.cos(np.pi * ts),
                        0.1 * np.sin(2 * np.pi * ts))
    np.testing.assert_allclose(p.values(ts)[:, 0], expected, atol=1e-14)
    assert p.size == 1
    assert p.bound() == pytest.approx(0.15)                      # δ̄ = 0.15 of §3.1
    assert np.max(np.abs(expected)) <= p.bound()
    # the cosine switches off exactly at 15 s (window [0, 15))
    assert p.value(15.0)[0] == pytest.approx(0.1 * math.sin(30 * math.pi), abs=1e-14)
    assert p.value(15.0 - 1e-12)[0] == pytest.approx(0.05 * math.cos(15 * math.pi), abs=1e-9)


def test_term_kinds_and_windows():
    s = step_term([1.0, -2.0], onset=1.0, end=3.0)
    np.testing.assert_array_equal(s.value(0.999), [0.0, 0.0])
    np.testing.assert_array_equal(s.value(1.0), [1.0, -2.0])     # [onset, end): closed at onset
    np.testing.assert_array_equal(s.value(3.0), [0.0, 0.0])      # open at end
    r = ramp_term([0.5], onset=2.0)
    assert r.value(6.0)[0] == pytest.approx(2.0) and r.value(1.9)[0] == 0.0
    # finite-difference slope of the ramp = amplitude
    assert (r.value(4.0 + 1e-6)[0] - r.value(4.0)[0]) / 1e-6 == pytest.approx(0.5)
    absolute = sinusoid_term([2.0], 3.0, 0.25, onset=1.0)
    relative = sinusoid_term([2.0], 3.0, 0.25, onset=1.0, relative_time=True)
    assert absolute.value(1.7)[0] == pytest.approx(2.0 * math.sin(3.0 * 1.7 + 0.25))
    assert relative.value(1.7)[0] == pytest.approx(2.0 * math.sin(3.0 * 0.7 + 0.25))
    p = FaultProfile(terms=[s, step_term([0.5, 0.5])])
    np.testing.assert_array_equal(p.value(2.0), [1.5, -1.5])       # terms add
    assert p.bound() == pytest.approx(math.sqrt(5) + math.sqrt(0.5))
    assert FaultProfile(terms=[r]).bound() == math.inf
    assert FaultProfile(terms=[ramp_term([3.0, 4.0], 1.0, 3.0)]).bound() == pytest.approx(10.0)
    np.testing.assert_allclose(FaultProfile(terms=[absolute, ramp_term([0.5])]).rate_bound(), [6.5])
    assert FaultProfile().size == 0 and FaultProfile().value(1.0).shape == (0,)


@pytest.mark.parametrize("profile, field", [
    (FaultProfile(terms=[FaultTerm(kind="square", amplitude=[1.0])]), "terms[0].kind"),
    (FaultProfile(terms=[FaultTerm(amplitude=[])]), "terms[0].amplitude"),
    (FaultProfile(terms=[FaultTerm(amplitude=[math.nan])]), "terms[0].amplitude"),
    (FaultProfile(terms=[FaultTerm(amplitude=[1.0], onset=2.0, end=1.0)]), "onset"),
    (FaultProfile(terms=[FaultTerm(amplitude=[1.0], frequency=math.inf)]), "frequency"),
    (FaultProfile(terms=[step_term([1.0]), step_term([1.0, 2.0])]), "terms[1].amplitude"),
])
def test_validate_names_the_field(profile, field):
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        profile.validate()


def test_check_within_rejects_onsets_outside_the_run():
    p = FaultProfile(terms=[step_term([1.0]), step_term([1.0], onset=5.0)])
    p.check_within(6.0)
    with pytest.raises(ConfigError, match=r"terms\[1\]\.onset=5\.0"):
        p.check_within(5.0)
    with pytest.raises(ConfigError, match=r"onset=-0\.1"):
        FaultProfile(terms=[step_term([1.0], onset=-0.1)]).check_within(5.0)


def test_chapter8_scenarios():
    fe3 = chapter8_fault_scenario("FE3")
    t = 0.123
    np.testing.assert_allclose(fe3.acceleration.value(t), [4 * math.sin(6 * math.pi * t), 0, 7 * math.sin(10 * math.pi * t),
                                                         3 * math.sin(2 * math.pi * t), 0, 8 * math.sin(4 * math.pi * t), 0])
    np.testing.assert_array_equal(fe3.sensor.value(t), np.zeros(7))
    fe3n = chapter8_fault_scenario("FE3", variant="no_pi")
    assert fe3n.acceleration.value(t)[2] == pytest.approx(7 * math.sin(10 * t))
    # slew limit (P8-1): joint 3 of FE3 needs 70π ≈ 220 > α = 100 under the π reading
    assert fe3.acceleration.rate_bound()[2] == pytest.approx(70 * math.pi)
    assert np.all(fe3n.acceleration.rate_bound() < 100.0)
    fe4 = chapter8_fault_scenario("FE4")
    np.testing.assert_allclose(fe4.sensor.value(0.0), [0, -0.0309, 0, 0, 0, 0.1149, 0])
    fe5 = chapter8_fault_scenario("FE5")
    np.testing.assert_array_equal(fe5.sensor.value(1.49), np.zeros(7))
    assert fe5.sensor.value(1.5)[0] == -0.247
    assert fe5.acceleration.value(0.99)[0] == 0.0
    assert fe5.acceleration.value(1.1)[0] == pytest.approx(3 * math.sin(8 * math.pi * 1.1))
    assert fe5.acceleration.value(2.9)[6] == 0.0
    assert fe5.acceleration.value(3.1)[6] == pytest.approx(5 * math.sin(12 * math.pi * 3.1))
    for name in ("FE1", "FE2", "FE3", "FE4", "FE5"):
        sc = chapter8_fault_scenario(name)
        sc.validate()
        sc.sensor.check_within(5.0)
        sc.acceleration.check_within(5.0)
        assert sc.sensor.size == sc.acceleration.size == 7
    with pytest.raises(ConfigError, match="name='FE6'"):
        chapter8_fault_scenario("FE6")
    with pytest.raises(ConfigError, match="variant"):
        chapter8_fault_scenario("FE3", variant="tau")


def test_yaml_round_trip():
    for obj, schema in ((chapter7_actuator_fault(), FaultProfile), (chapter8_fault_scenario("FE5"), FaultScenario)):
        text = yaml_dump_typed(obj)
        back = yaml_load_typed(schema=schema, data=text)
        assert back == obj
    p = yaml_load_typed(schema=FaultProfile, data="terms: [{kind: ramp, amplitude: [1, 2], onset: 1}]")
    assert p.terms[0].end == math.inf and p.value(3.0).tolist() == [2.0, 4.0]
