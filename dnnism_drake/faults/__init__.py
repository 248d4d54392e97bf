"""Additive fault signals (pure numpy, :mod:`.profiles`) and the Drake blocks that inject them
(:mod:`.injectors`): actuator faults Δu / δ_τ (Ch. 7 (7.1), Ch. 8 (8.5b)) and sampled sensor
faults δ_q with measurement noise (8.5a)."""

from dnnism_drake.faults.profiles import (
    CHAPTER8_SCENARIOS,
    FAULT_KINDS,
    FaultProfile,
    FaultScenario,
    FaultTerm,
    chapter7_actuator_fault,
    chapter8_fault_scenario,
    ramp_term,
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
    "FAULT_KINDS",
    "FaultProfile",
    "FaultScenario",
    "FaultTerm",
    "SensorFaultInjector",
    "chapter7_actuator_fault",
    "chapter8_fault_scenario",
    "ramp_term",
    "sinusoid_term",
    "step_term",
]
