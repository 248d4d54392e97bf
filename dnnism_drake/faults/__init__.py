"""Additive fault signals (pure numpy, :mod:`.profiles`) and the Drake blocks that inject them
(:mod:`.injectors`): actuator faults Δu / δ_τ (Ch. 7 (7.1), Ch. 8 (8.5b)) and sampled sensor
faults δ_q with measurement noise (8.5a).

A Ch. 8 scenario can be written as a readable list of :class:`FaultEntry` (one fault on one
joint: kind, shape, onset, end, amplitude, frequency, phase), the form a config's ``faults``
field takes in YAML; :func:`scenario_from_entries` turns it into a :class:`FaultScenario`
and :func:`scenario_entries` / :func:`chapter8_fault_entries` go back."""

from dnnism_drake.faults.profiles import (
    CHAPTER8_SCENARIOS,
    FAULT_ENTRY_KINDS,
    FAULT_KINDS,
    FaultEntry,
    FaultProfile,
    FaultScenario,
    FaultTerm,
    chapter7_actuator_fault,
    chapter8_fault_entries,
    chapter8_fault_scenario,
    check_fault_entries,
    ramp_term,
    scenario_entries,
    scenario_from_entries,
    sinusoid_term,
    step_term,
)


def __getattr__(name):  # the Drake blocks import pydrake: load them lazily
    if name in ("ActuatorFaultInjector", "SensorFaultInjector"):
        from dnnism_drake.faults import injectors

        return getattr(injectors, name)
    raise AttributeError(f"module 'dnnism_drake.faults' has no attribute {name!r}")


__all__ = [
    "ActuatorFaultInjector",
    "CHAPTER8_SCENARIOS",
    "FAULT_ENTRY_KINDS",
    "FAULT_KINDS",
    "FaultEntry",
    "FaultProfile",
    "FaultScenario",
    "FaultTerm",
    "SensorFaultInjector",
    "chapter7_actuator_fault",
    "chapter8_fault_entries",
    "chapter8_fault_scenario",
    "check_fault_entries",
    "ramp_term",
    "scenario_entries",
    "scenario_from_entries",
    "sinusoid_term",
    "step_term",
]
