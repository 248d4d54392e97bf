"""Config YAML I/O and dotted overrides (dnnism_drake.experiments.config)."""

import dataclasses
import math

import pytest

from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import apply_overrides, dump_config, load_config, validate_config


@dataclasses.dataclass
class Inner:
    """A nested block."""

    width: int = 16
    gains: list[float] = dataclasses.field(default_factory=lambda: [1.0, 2.0])
    name: str = "tanh"

    def validate(self):
        if self.width < 1:
            raise ConfigError(f"Inner.width={self.width!r} must be >= 1")


@dataclasses.dataclass
class Outer:
    """A typical experiment config."""

    duration: float = 2.0
    step: float = 1e-4
    x0: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0])
    flag: bool = False
    net: Inner = dataclasses.field(default_factory=Inner)

    def validate(self):
        if not self.step > 0:
            raise ConfigError(f"Outer.step={self.step!r} must be > 0")


def test_dump_load_round_trip():
    cfg = Outer(duration=3.5, x0=[1.0, -2.0], flag=True, net=Inner(width=8, gains=[0.5], name="sigmoid"))
    text = dump_config(cfg)
    assert "width: 8" in text
    assert load_config(Outer, data=text) == cfg


def test_load_from_file_and_missing_file(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("duration: 4.0\nnet:\n  width: 3\n")
    cfg = load_config(Outer, filename=p)
    assert cfg.duration == 4.0 and cfg.net.width == 3 and cfg.net.gains == [1.0, 2.0]
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(Outer, filename=tmp_path / "nope.yaml")


def test_load_rejects_unknown_keys_and_wrong_types():
    with pytest.raises(ConfigError, match="Outer"):
        load_config(Outer, data="durationn: 1.0")
    with pytest.raises(ConfigError, match="Outer"):
        load_config(Outer, data="duration: fast")
    with pytest.raises(ConfigError, match="width"):
        load_config(Outer, data="net: {width: 0}")


def test_overrides_nested_and_lists():
    cfg = apply_overrides(Outer(), ["duration=7", "net.width=4", "x0=[1, 2.5]", "net.gains=[3]",
                                   "flag=true", "net.name=sigmoid"])
    assert cfg.duration == 7.0 and isinstance(cfg.duration, float)
    assert cfg.net.width == 4 and cfg.x0 == [1.0, 2.5] and cfg.net.gains == [3.0]
    assert cfg.flag is True and cfg.net.name == "sigmoid"
    cfg = apply_overrides(Outer(), ["net={width: 5}"])
    assert cfg.net.width == 5 and cfg.net.gains == [1.0, 2.0]  # the other sub-fields keep their values
    assert Outer().net.width == 16  # the default object is untouched


def test_unknown_field_names_it_and_lists_the_allowed_ones():
    with pytest.raises(ConfigError) as err:
        apply_overrides(Outer(), ["nosuch=1"])
    msg = str(err.value)
    assert "'nosuch'" in msg and all(f in msg for f in ("duration", "step", "x0", "flag", "net"))
    with pytest.raises(ConfigError) as err:
        apply_overrides(Outer(), ["net.depth=3"])
    assert "'net.depth'" in str(err.value) and "width" in str(err.value) and "gains" in str(err.value)
    with pytest.raises(ConfigError, match="no sub-fields"):
        apply_overrides(Outer(), ["duration.x=1"])


@pytest.mark.parametrize("item, expected", [
    ("duration=abc", "expected float"),
    ("x0=0.5", "expected list[float]"),
    ("x0=[a, b]", "expected list[float]"),
    ("net.width=1.5", "expected int"),
    ("flag=maybe", "expected bool"),
    ("net=3", "net is a section (Inner); set one of its fields"),
])
def test_wrong_type_is_one_clear_line(item, expected):
    with pytest.raises(ConfigError) as err:
        apply_overrides(Outer(), [item])
    msg = str(err.value)
    assert "\n" not in msg and item in msg and expected in msg


@pytest.mark.parametrize("item, name", [("duration=-1", "duration"), ("duration=0", "duration"),
                                        ("step=-1e-4", "step"), ("duration=.nan", "duration"),
                                        ("net.width=0", "width")])
def test_negative_duration_or_step_raise(item, name):
    with pytest.raises(ConfigError, match=name):
        apply_overrides(Outer(), [item])


def test_malformed_overrides():
    with pytest.raises(ConfigError, match="dotted.key=value"):
        apply_overrides(Outer(), ["duration"])
    with pytest.raises(ConfigError, match="empty key"):
        apply_overrides(Outer(), ["=3"])


def test_validate_config_checks_nested_and_duration():
    cfg = Outer()
    cfg.net.width = 0
    with pytest.raises(ConfigError, match="Inner.width"):
        validate_config(cfg)
    cfg = Outer(duration=math.inf)
    with pytest.raises(ConfigError, match="duration"):
        validate_config(cfg)


def test_string_annotations_are_reported_to_the_developer():
    ns = {}
    exec("from __future__ import annotations\nimport dataclasses\n"
         "@dataclasses.dataclass\nclass Bad:\n    duration: float = 1.0\n", ns)
    with pytest.raises(TypeError, match="__future__"):
        apply_overrides(ns["Bad"](), ["duration=2"])
    with pytest.raises(TypeError, match="__future__"):
        load_config(ns["Bad"], data="duration: 2.0")
