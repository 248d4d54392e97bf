"""Every registered experiment imports, and its default config validates and survives YAML."""

import dataclasses

import pytest

from dnnism_drake.experiments import dump_config, find_experiment, list_experiments, load_config

NAMES = [name for name, _ in list_experiments()]


def test_the_registry_lists_every_dissertation_experiment():
    assert {"duffing-smc", "duffing-dnn-ism", "panda-station", "panda-dnn-ism", "panda-hardware-emulation",
            "dnn-timing", "panda-model-mismatch"} <= set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_experiment_config_round_trips_through_yaml(name):
    exp = find_experiment(name)
    assert exp.name == name and exp.summary
    config = exp.config_type()
    assert dataclasses.is_dataclass(config) and config.duration > 0
    text = dump_config(config)
    assert dump_config(load_config(exp.config_type, data=text)) == text
