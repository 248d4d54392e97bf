"""YAML-editable fault scenarios: FaultEntry lists <-> FaultScenario (dnnism_drake.faults.profiles)."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from dnnism_drake.errors import ConfigError
from dnnism_drake.faults import (CHAPTER8_SCENARIOS, FaultEntry, FaultProfile, FaultScenario, chapter8_fault_entries,
                                 chapter8_fault_scenario, scenario_entries, scenario_from_entries, sinusoid_term)


@dataclasses.dataclass
class Holder:
    faults: list[FaultEntry] = dataclasses.field(default_factory=list)


TIMES = np.linspace(0.0, 5.0, 2001)


@pytest.mark.parametrize("name", CHAPTER8_SCENARIOS)
@pytest.mark.parametrize("variant", ["pi", "no_pi"])
def test_presets_round_trip_through_entries(name, variant):
    """chapter8_fault_scenario -> entries -> scenario gives the same δ_q(t), δ_y(t) at every time
    (bit for bit) and the same slew bounds; the zero placeholders are dropped."""
    sc = chapter8_fault_scenario(name, variant=variant)
    entries = chapter8_fault_entries(name, variant=variant)
    assert all(e.amplitude != 0.0 for e in entries)
    back = scenario_from_entries(entries, duration=5.0, name=name)
    for side in ("sensor", "acceleration"):
        np.testing.assert_array_equal(getattr(back, side).values(TIMES), getattr(sc, side).values(TIMES))
        np.testing.assert_array_equal(getattr(back, side).rate_bound(), getattr(sc, side).rate_bound())
        assert getattr(back, side).size == 7
    assert back.name == name


def test_fe4_and_fe5_entries_read_like_the_dissertation():
    assert chapter8_fault_entries("FE4") == [
        FaultEntry(joint=2, kind="sensor", shape="step", amplitude=-0.0309),
        FaultEntry(joint=6, kind="sensor", shape="step", amplitude=0.1149)]
    fe5 = chapter8_fault_entries("FE5")
    assert [(e.joint, e.kind, e.shape, e.onset) for e in fe5] == [
        (1, "sensor", "step", 1.5), (1, "acceleration", "sinusoid", 1.0), (7, "acceleration", "sinusoid", 3.0)]
    assert fe5[1].frequency == 8 * math.pi and fe5[2].frequency == 12 * math.pi and fe5[2].amplitude == 5.0
    assert chapter8_fault_entries("FE5", variant="no_pi")[2].frequency == 12.0


def test_entries_load_with_pydrake_yaml_and_build_the_scenario():
    text = """
faults:
- {joint: 3, kind: sensor, shape: ramp, onset: 0.5, end: 2.5, amplitude: 0.02}
- {joint: 5, kind: acceleration, shape: sinusoid, onset: 1.0, amplitude: 2.0, frequency: 6.0, phase: 0.5}
- {joint: 3, kind: sensor, shape: step, amplitude: -0.1}
"""
    h = yaml_load_typed(schema=Holder, data=text)
    assert h.faults[0] == FaultEntry(joint=3, kind="sensor", shape="ramp", onset=0.5, end=2.5, amplitude=0.02)
    assert h.faults[1].end == math.inf and h.faults[2].onset == 0.0
    sc = scenario_from_entries(h.faults, duration=3.0)
    t = 1.7
    # entries on the same joint and kind add
    np.testing.assert_allclose(sc.sensor.value(t), [0, 0, -0.1 + 0.02 * (t - 0.5), 0, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(sc.acceleration.value(t), [0, 0, 0, 0, 2 * math.sin(6 * t + 0.5), 0, 0], atol=1e-15)
    assert sc.sensor.value(0.4)[2] == -0.1 and sc.sensor.value(2.5)[2] == -0.1       # the ramp window [0.5, 2.5)
    assert sc.acceleration.value(0.99)[4] == 0.0
    # dump and load back: the same list (end = .inf survives)
    back = yaml_load_typed(schema=Holder, data=yaml_dump_typed(h))
    assert back == h
    # the empty list is the fault-free scenario, with 7 channels on both sides
    free = scenario_from_entries([])
    assert free.sensor.size == free.acceleration.size == 7
    np.testing.assert_array_equal(free.sensor.values(TIMES), 0.0)
    # n = 3 joints (a planar arm)
    assert scenario_from_entries([FaultEntry(joint=3, amplitude=1.0)], num_joints=3).sensor.value(0.0).tolist() == \
        [0.0, 0.0, 1.0]


@pytest.mark.parametrize("entry, match", [
    (FaultEntry(joint=0), r"faults\[1\]\.joint=0 is not allowed: a joint number 1\.\.7"),
    (FaultEntry(joint=8), r"faults\[1\]\.joint=8 .*1\.\.7"),
    (FaultEntry(joint=2.0), r"faults\[1\]\.joint=2\.0"),
    (FaultEntry(kind="actuator"), r"faults\[1\]\.kind='actuator' .*allowed: \('sensor', 'acceleration'\)"),
    (FaultEntry(shape="square"), r"faults\[1\]\.shape='square' .*allowed: \('step', 'ramp', 'sinusoid'\)"),
    (FaultEntry(amplitude=math.nan), r"faults\[1\]\.amplitude=nan is not allowed: a finite number"),
    (FaultEntry(amplitude=math.inf), r"faults\[1\]\.amplitude=inf"),
    (FaultEntry(shape="sinusoid", amplitude=1.0, frequency=math.inf), r"faults\[1\]\.frequency=inf"),
    (FaultEntry(onset=2.0, end=2.0), r"faults\[1\]: onset=2\.0 >= end=2\.0"),
    (FaultEntry(onset=1.0, end=math.nan), r"faults\[1\]\.end=nan"),
    (FaultEntry(onset=5.0), r"faults\[1\]\.onset=5\.0 is outside the run: need 0 <= onset < duration=5\.0"),
    (FaultEntry(onset=-0.1), r"faults\[1\]\.onset=-0\.1 is outside the run"),
])
def test_one_clear_error_names_the_entry_field_value_and_what_is_allowed(entry, match):
    good = FaultEntry(joint=2, amplitude=0.1)
    with pytest.raises(ConfigError, match=match):
        scenario_from_entries([good, entry], duration=5.0)


def test_other_errors():
    with pytest.raises(ConfigError, match=r"PandaFdFe4Config\.faults\[0\]\.joint=9"):
        scenario_from_entries([FaultEntry(joint=9)], where="PandaFdFe4Config.faults")
    with pytest.raises(ConfigError, match=r"faults\[0\]=\{'joint': 2\} must be a FaultEntry"):
        scenario_from_entries([{"joint": 2}])
    with pytest.raises(ConfigError, match="must be a list of FaultEntry"):
        scenario_from_entries(FaultEntry())
    # without a duration the onset is not bounded above (a scenario for any run length)
    scenario_from_entries([FaultEntry(onset=100.0)])
    with pytest.raises(ConfigError, match="relative_time=True"):
        scenario_entries(FaultScenario(acceleration=FaultProfile(
            terms=[sinusoid_term([1.0], 2.0, onset=1.0, relative_time=True)])))
