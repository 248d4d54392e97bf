"""Drake blocks that add a :class:`~dnnism_drake.faults.profiles.FaultProfile` to a signal.

* :class:`ActuatorFaultInjector`: u_applied = u_cmd + δ(t) (Ch. 7 (7.1): Δu enters with u;
  Ch. 8 (8.5b): τ̃ = τ + δ_τ). Stateless.
* :class:`SensorFaultInjector`: a sampled sensor, y_meas[k] = y(t_k) + δ(t_k) + ν_k (8.5a),
  held on [t_k, t_k + Ts), with seeded measurement noise ν_k ("white noise with amplitude
  0.2 degrees", Sec. 8.4).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.faults.profiles import FaultProfile

NOISE_KINDS = ("uniform", "gauss")


def _profile_size(where: str, profile, size) -> int:
    if not isinstance(profile, FaultProfile):
        raise ConfigError(f"{where}: profile={profile!r} must be a FaultProfile")
    profile.validate(f"{where}.profile")
    if size is not None and (not isinstance(size, (int, np.integer)) or size < 1):
        raise ConfigError(f"{where}: size={size!r} must be a positive integer")
    if profile.size == 0:
        if size is None:
            raise ConfigError(f"{where}: profile has no terms; give size= (the number of channels)")
        return int(size)
    if size is not None and int(size) != profile.size:
        raise ConfigError(f"{where}: size={size!r} but profile has {profile.size} channels")
    return profile.size


class ActuatorFaultInjector(LeafSystem):
    """u_applied = u_cmd + δ(t), fault = δ(t) (an additive actuator fault, (7.1), (8.5b)).

    .. pydrake_system::

        name: ActuatorFaultInjector
        input_ports:
        - u_cmd
        output_ports:
        - u_applied
        - fault

    Both ports have size n = ``profile.size``. ``u_applied`` has direct feedthrough from
    ``u_cmd``; ``fault`` depends on time only (no feedthrough). δ(t) is evaluated at the
    continuous time t, so a sinusoidal fault is smooth under an error-controlled integrator
    (a step in δ is a discontinuity in time the integrator has to localise).

    Args:
        profile: the fault δ(t).
        size: the number of channels; needed only when the profile has no terms.
        name: the system's name (default ``"actuator_fault"``).
    """

    def __init__(self, profile: FaultProfile, *, size: int | None = None, name: str = "actuator_fault"):
        super().__init__()
        where = "ActuatorFaultInjector"
        self.profile = profile
        self.size = n = _profile_size(where, profile, size)
        self.set_name(name)
        self._zero = not profile.terms
        self._u = self.DeclareVectorInputPort("u_cmd", n)
        self.DeclareVectorOutputPort("u_applied", n, self._calc_applied,
                                     prerequisites_of_calc={self.time_ticket(), self._u.ticket()})
        self.DeclareVectorOutputPort("fault", n, self._calc_fault, prerequisites_of_calc={self.time_ticket()})

    def _delta(self, t: float) -> np.ndarray:
        return np.zeros(self.size) if self._zero else self.profile.value(t)

    def _calc_applied(self, context, output):
        output.SetFromVector(self._u.Eval(context) + self._delta(context.get_time()))

    def _calc_fault(self, context, output):
        output.SetFromVector(self._delta(context.get_time()))


class SensorFaultInjector(LeafSystem):
    """A sampled faulty sensor: y_meas[k] = y(t_k) + δ(t_k) + ν_k, held on [t_k, t_k + Ts) (8.5a).

    .. pydrake_system::

        name: SensorFaultInjector
        input_ports:
        - y
        output_ports:
        - y_meas
        - fault

    All ports have size n. Both outputs are discrete state (zero-order hold), so neither has
    direct feedthrough. The samples are t_k = k Ts (periodic update, offset 0); an
    initialization event also samples y at the start, so ``y_meas`` is valid from the first
    instant (a fresh context before any event holds zeros).

    Noise: ν_k is drawn from ``numpy.random.default_rng((seed, k))``, a function of the seed
    and the sample index k = round(t_k / Ts) only, so two contexts, a copied context or a
    reset simulation reproduce it exactly (no generator state outside the Context). The
    discrete state is [y_meas (n), fault (n), k (1)].

    Args:
        profile: the sensor fault δ(t).
        period: the sampling period Ts > 0 [s].
        noise_amplitude: ``"uniform"``: ν ~ U[−a, a] (Sec. 8.4: a = 0.2° = 3.49e-3 rad);
            ``"gauss"``: ν ~ N(0, a²) (a = the standard deviation). 0 = no noise.
        noise: ``"uniform"`` or ``"gauss"``.
        seed: the noise seed (an integer >= 0).
        size: the number of channels; needed only when the profile has no terms.
        name: the system's name (default ``"sensor_fault"``).

    Notes:
        The noise distribution is not stated ("white noise with amplitude 0.2 degrees") [UNSURE]:
        default uniform, i.i.d. per channel and per sample (spec-ch7-8 §3.2).
    """

    def __init__(self, profile: FaultProfile, *, period: float, noise_amplitude: float = 0.0,
                 noise: str = "uniform", seed: int = 0, size: int | None = None, name: str = "sensor_fault"):
        super().__init__()
        where = "SensorFaultInjector"
        self.profile = profile
        self.size = n = _profile_size(where, profile, size)
        self.period = check_positive(where, "period", period)
        self.noise_amplitude = check_positive(where, "noise_amplitude", noise_amplitude, allow_zero=True)
        if noise not in NOISE_KINDS:
            raise ConfigError(f"{where}: noise={noise!r}; allowed: {NOISE_KINDS}")
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"{where}: seed={seed!r} must be an integer >= 0")
        self.noise, self.seed = noise, int(seed)
        self.set_name(name)
        self._zero = not profile.terms
        self._y = self.DeclareVectorInputPort("y", n)
        self._meas = self.DeclareDiscreteState(BasicVector(np.zeros(n)))
        self._fault = self.DeclareDiscreteState(BasicVector(np.zeros(n)))
        self._index = self.DeclareDiscreteState(BasicVector(np.zeros(1)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclareStateOutputPort("y_meas", self._meas)
        self.DeclareStateOutputPort("fault", self._fault)

    def noise_sample(self, k: int) -> np.ndarray:
        """ν_k (a pure function of (seed, k))."""
        if self.noise_amplitude == 0.0:
            return np.zeros(self.size)
        rng = np.random.default_rng((self.seed, int(k)))
        if self.noise == "uniform":
            return rng.uniform(-self.noise_amplitude, self.noise_amplitude, self.size)
        return self.noise_amplitude * rng.standard_normal(self.size)

    def _update(self, context, discrete_state):
        t = context.get_time()
        k = int(round(t / self.period))
        delta = np.zeros(self.size) if self._zero else self.profile.value(t)
        discrete_state.set_value(self._meas, self._y.Eval(context) + delta + self.noise_sample(k))
        discrete_state.set_value(self._fault, delta)
        discrete_state.get_mutable_value(self._index)[0] = k
