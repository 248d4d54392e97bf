"""The named Panda references and disturbance of Chapter 5 (no pydrake).

Every reference and disturbance of §5.5.2 / §5.6 (spec-ch5 §3.3, §3.4) is, per joint, a
constant plus one sinusoid, y_i(t) = c_i + A_i sin(ω_i t + φ_i): a
:class:`~dnnism_drake.control.sources_math.SinusoidalTrajectory` with analytic ẏ, ÿ, as the
dissertation gives them (§3.3) or says it takes them (§3.4, "obtained deriving"). Put one in
a Diagram with :func:`dnnism_drake.control.sources.add_reference_source` or use it directly
in :func:`dnnism_drake.loops.build_panda_dnn_ism`.

Presets (functions) and their YAML-loadable configs (the [UNSURE] OCR readings are fields):

* :func:`panda_sim_reference` / :class:`PandaSimReferenceConfig`: q*(t) of §5.5.2;
* :func:`panda_hardware_reference` / :class:`PandaHardwareReferenceConfig`: q*(t) of §5.6;
* :func:`panda_disturbance` / :class:`PandaDisturbanceConfig`: h(t) of §5.5.2 and where it
  enters the plant;
* :func:`reference_limit_margin`: the distance of q*(t) to the joint limits of Table C.1
  (:data:`dnnism_drake.plants.panda.parameters.Q_MIN` / ``Q_MAX``, the only copy).
"""

import dataclasses
import math

import numpy as np

from dnnism_drake.control.sources_math import SinusoidalTrajectory
from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN

PI = math.pi

__all__ = [
    "PandaDisturbanceConfig",
    "PandaHardwareReferenceConfig",
    "PandaSimReferenceConfig",
    "panda_disturbance",
    "panda_hardware_reference",
    "panda_sim_reference",
    "reference_limit_margin",
]


def panda_sim_reference(a1: float = PI / 2, a2: float = -PI / 4, a4: float = -5 * PI / 6,
                        a6: float = PI / 2, a7: float = -PI / 4) -> SinusoidalTrajectory:
    """q*(t) of §5.5.2 (spec-ch5 §3.3)::

        q*(t) = [a1 + sin t, a2 + 0.1 cos t, 0.1 sin 2t, a4, 0, a6 + cos 2t, a7]

    with q̇*, q̈* exactly the derivatives the dissertation prints. cos is written as
    sin(· + π/2). The defaults are those of :class:`PandaSimReferenceConfig`.
    """
    h = PI / 2
    return SinusoidalTrajectory(
        offset=(a1, a2, 0.0, a4, 0.0, a6, a7),
        amplitude=(1.0, 0.1, 0.1, 0.0, 0.0, 1.0, 0.0),
        frequency=(1.0, 1.0, 2.0, 0.0, 0.0, 2.0, 0.0),
        phase=(0.0, h, 0.0, 0.0, 0.0, h, 0.0))


def panda_hardware_reference(b1: float = PI / 2, b2: float = -PI / 4, q4_offset: float = -3 * PI / 4,
                             q5_frequency: float = 3 * PI) -> SinusoidalTrajectory:
    """q*(t) of the real-robot experiment §5.6 (spec-ch5 §3.4)::

        q*(t) = [b1, b2, 0, q4_offset + 0.3 sin(0.2πt), 0.2 sin(q5_frequency t),
                 π/2 + 0.2 sin(0.4πt), 0.2 sin(πt)]
    """
    return SinusoidalTrajectory(
        offset=(b1, b2, 0.0, q4_offset, 0.0, PI / 2, 0.0),
        amplitude=(0.0, 0.0, 0.0, 0.3, 0.2, 0.2, 0.2),
        frequency=(0.0, 0.0, 0.0, 0.2 * PI, q5_frequency, 0.4 * PI, PI),
        phase=(0.0,) * 7)


def panda_disturbance(scale: float = 1.0) -> SinusoidalTrajectory:
    """h(t) of §5.5.2 (spec-ch5 §3.3), times ``scale``::

        h(t) = [0.1 sin 5t, 0.05 + 0.05 cos 8t, 0.2, 0, 0.075 sin 2t, 0, 0.01 cos 10t]

    ("0.0lcos(l()t)" in the OCR read as 0.01 cos 10t.)
    """
    h = PI / 2
    s = float(scale)
    return SinusoidalTrajectory(
        offset=(0.0, 0.05 * s, 0.2 * s, 0.0, 0.0, 0.0, 0.0),
        amplitude=(0.1 * s, 0.05 * s, 0.0, 0.0, 0.075 * s, 0.0, 0.01 * s),
        frequency=(5.0, 8.0, 0.0, 0.0, 2.0, 0.0, 10.0),
        phase=(0.0, h, 0.0, 0.0, 0.0, 0.0, h))


def reference_limit_margin(traj, duration: float, q_min=Q_MIN, q_max=Q_MAX) -> float:
    """The smallest distance [rad] of q*(t), t in [0, duration], to the Table C.1 limits
    (negative: the reference leaves the range). Sampled at 1 ms.

    Args:
        traj: anything with ``value(t)`` for an array t (a ``SinusoidalTrajectory``, a
            ``PiecewiseConstant``).
        duration: the time span [s].
        q_min, q_max: the limits (default Table C.1, all 7 joints).
    """
    t = np.arange(0.0, duration + 1e-12, 1e-3)
    q = traj.value(t)
    return float(min(np.min(q - q_min), np.min(q_max - q)))


def _check_finite_fields(config) -> None:
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ConfigError(f"{type(config).__name__}.{f.name}={v!r} must be a finite number")


@dataclasses.dataclass
class PandaSimReferenceConfig:
    """The constants of q*(t) in §5.5.2 (spec-ch5 §3.3); the OCR lost their fractions.

    Attributes:
        a1: q1* offset [rad]. Default π/2: OCR "%", π/2 or π/4 [UNSURE]; π/2 as in the spec's
            prototype and the review.
        a2: q2* offset [rad]. Default −π/4: OCR "-Z" [UNSURE]; −π/4 the likely reading.
        a4: q4* [rad]. Default −5π/6: OCR "-5m" [UNSURE]; −3π/4, −π/2 possible; −5π/6 is
            inside joint 4's range [−3.07, −0.07].
        a6: q6* offset [rad]. Default π/2: OCR "T4 cos(2t)" [UNSURE]; the literal π/4 makes
            q6* = π/4 + cos 2t dip to −0.215 < −0.0175 (joint-6 lower limit), π/2 keeps it in
            range (review-ch5 §1.2 item 2; a6 = π/4 passes A3 too).
        a7: q7* [rad]. Default −π/4: OCR "-%" [UNSURE].
    """

    a1: float = PI / 2
    a2: float = -PI / 4
    a4: float = -5 * PI / 6
    a6: float = PI / 2
    a7: float = -PI / 4

    def validate(self) -> None:
        _check_finite_fields(self)

    def trajectory(self) -> SinusoidalTrajectory:
        """The reference :func:`panda_sim_reference` with these constants."""
        return panda_sim_reference(self.a1, self.a2, self.a4, self.a6, self.a7)


@dataclasses.dataclass
class PandaHardwareReferenceConfig:
    """The constants of the real-robot q*(t) in §5.6 (spec-ch5 §3.4).

    Attributes:
        b1: q1* [rad]. Default π/2: OCR "5" (a fraction) [UNSURE]; 0 (the Franka ready pose)
            also possible.
        b2: q2* [rad]. Default −π/4: OCR "~F" [UNSURE].
        q4_offset: q4* offset [rad]. Default −3π/4: OCR "-3r" [UNSURE].
        q5_frequency: q5* angular frequency [rad/s]. Default 3π: OCR "3nt" [UNSURE]; gives
            a 17.8 rad/s² peak acceleration, above joint 5's 15 rad/s² limit; π/3 possible.
    """

    b1: float = PI / 2
    b2: float = -PI / 4
    q4_offset: float = -3 * PI / 4
    q5_frequency: float = 3 * PI

    def validate(self) -> None:
        _check_finite_fields(self)
        if self.q5_frequency < 0:
            raise ConfigError(f"PandaHardwareReferenceConfig.q5_frequency={self.q5_frequency!r} must be >= 0 rad/s")

    def trajectory(self) -> SinusoidalTrajectory:
        """The reference :func:`panda_hardware_reference` with these constants."""
        return panda_hardware_reference(self.b1, self.b2, self.q4_offset, self.q5_frequency)


@dataclasses.dataclass
class PandaDisturbanceConfig:
    """The matched disturbance h(t) of §5.5.2 and where it enters the plant.

    Attributes:
        injection: ``"acceleration"`` (default: (5.1) adds h to ẋ2, so τ_d = M(q) h) or
            ``"torque"`` (τ + h, what a real robot would see) [UNSURE, spec-ch5 §3.3]; see
            :func:`dnnism_drake.plants.panda.disturbance.add_disturbance_injection`.
        scale: multiplies h (1 = the dissertation's; 0 = no disturbance).
    """

    injection: str = "acceleration"
    scale: float = 1.0

    def validate(self) -> None:
        from dnnism_drake.plants.panda.disturbance import DISTURBANCE_MODES

        if self.injection not in DISTURBANCE_MODES:
            raise ConfigError(f"PandaDisturbanceConfig.injection={self.injection!r}; allowed: {DISTURBANCE_MODES}")
        if not (isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale >= 0):
            raise ConfigError(f"PandaDisturbanceConfig.scale={self.scale!r} must be finite and >= 0")

    def trajectory(self) -> SinusoidalTrajectory:
        """h(t) = :func:`panda_disturbance` (``scale``)."""
        return panda_disturbance(self.scale)
