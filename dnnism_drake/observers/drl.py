"""The DRL sensor-fault estimator of Sec. 8.3.1 (Alg. 3) as a Drake block (run time only).

The numerics (the actor forward pass (8.14)-(8.16), the flags (8.18), the correction (8.19) and
the ``.npz`` format) are in :mod:`dnnism_drake.observers.drl_math`; no torch is needed at run
time. Training (TD3, stable-baselines3) is not part of this module.
"""

from __future__ import annotations

import os

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from dnnism_drake.errors import ConfigError
from dnnism_drake.observers.drl_math import (
    ActorWeights,
    actor_forward,
    actor_observation,
    correct_positions,
    load_actor,
    sensor_fault_flags,
)

P_E_SIZE = 3


class DrlSensorFaultEstimator(LeafSystem):
    """A trained memoryless actor that estimates additive joint-sensor faults (Sec. 8.3.1).

    .. pydrake_system::

        name: DrlSensorFaultEstimator
        input_ports:
        - p_e
        - q_meas
        output_ports:
        - delta_q_hat
        - flags
        - q_corrected

    Inputs: ``p_e`` the fault-free end-effector position (3, Ass. 8.5, from the camera),
    ``q_meas`` the measured joint positions q̃ = q + δ_q (n). With s = [p_e; q̃] (8.14) and
    s̄ = (s − mean)/std the outputs (size n each) are

    * ``delta_q_hat`` δ̂_q = clip(a_mid + a_half·tanh(W_L relu(... relu(W_1 s̄ + b_1) ...) + b_L),
      a_low, a_high) ((8.15)-(8.16); a_mid/a_half the centre/half-width of the bounds);
    * ``flags`` f_s,i = 0 if Λ_s,low,i ≤ δ̂_q,i ≤ Λ_s,high,i, else 1 (8.18);
    * ``q_corrected`` q_c = q̃ − f_s ⊙ δ̂_q (8.19) (= q̃ when ``enable_correction`` is False).

    Stateless direct feedthrough from both inputs; the three outputs share one cache entry
    (one forward pass per input change). Feed it from sampled blocks (ZeroOrderHold, the
    sampled sensor) so that its outputs are piecewise constant.

    Args:
        weights: an :class:`~dnnism_drake.observers.drl_math.ActorWeights` or the path of an
            actor ``.npz`` (:func:`~dnnism_drake.observers.drl_math.load_actor`); its input size
            must be 3 + n, its output size n.
        thresholds_low: Λ_s,low of (8.18) (n, or one number for all joints); Sec. 8.4: −0.026 rad.
        thresholds_high: Λ_s,high (n or one number), > thresholds_low; Sec. 8.4: +0.026 rad.
        enable_correction: apply (8.19) (True, the dissertation) or pass q̃ through (False, to
            watch the estimator without closing the loop on it).
        name: the system's name.

    Raises:
        ConfigError: on a weights file or object that does not fit (names the key/shape) or bad
            thresholds.

    Notes:
        [UNSURE] items of spec-ch7-8 §2.8 / §5.2 (5): hidden activation ReLU and tanh output scaled
        to the bounds (not stated; the TD3 / SB3 default); the actor size 10 → 64 → 64 → 7 is
        not fixed here (any MLP of the ``.npz`` layout loads). The observation normalisation
        (mean, std) is not in the dissertation; it is stored with the weights. Pitfall P8-7: a
        false flag on a healthy joint injects the estimation error into q_c.
    """

    def __init__(self, weights, *, thresholds_low=-0.026, thresholds_high=0.026, enable_correction: bool = True,
                 name: str = "drl_sensor_fault_estimator"):
        super().__init__()
        where = "DrlSensorFaultEstimator"
        if isinstance(weights, (str, os.PathLike)):
            weights = load_actor(weights)
        if not isinstance(weights, ActorWeights):
            raise ConfigError(f"{where}: weights={type(weights).__name__} must be an ActorWeights or a .npz path")
        n = weights.n_act
        if weights.n_obs != P_E_SIZE + n:
            raise ConfigError(f"{where}: the actor has {weights.n_obs} inputs and {n} outputs; expected "
                              f"3 + n = {P_E_SIZE + n} inputs (s = [p_e; q_meas], (8.14))")
        self.low = self._thresholds(where, "thresholds_low", thresholds_low, n)
        self.high = self._thresholds(where, "thresholds_high", thresholds_high, n)
        if np.any(self.low >= self.high):
            raise ConfigError(f"{where}: thresholds_low={self.low.tolist()!r} must be < thresholds_high="
                              f"{self.high.tolist()!r}")
        self.weights = weights
        self.enable_correction = bool(enable_correction)
        self.num_joints = n
        self.set_name(name)
        self._obs = np.empty(weights.n_obs)   # scratch, overwritten at every evaluation
        self._p_e = self.DeclareVectorInputPort("p_e", P_E_SIZE)
        self._q = self.DeclareVectorInputPort("q_meas", n)
        self._cache = self.DeclareCacheEntry(
            "delta_q_hat, flags, q_corrected",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(3 * n)), calc=self._calc_cache),
            prerequisites_of_calc={self._p_e.ticket(), self._q.ticket()})
        pre = {self._cache.ticket()}
        for i, port in enumerate(("delta_q_hat", "flags", "q_corrected")):
            sl = slice(i * n, (i + 1) * n)
            self.DeclareVectorOutputPort(port, n, lambda c, o, sl=sl: o.SetFromVector(self._cache.Eval(c)[sl]),
                                         prerequisites_of_calc=pre)

    @staticmethod
    def _thresholds(where, name, value, n) -> np.ndarray:
        a = np.atleast_1d(np.asarray(value, dtype=float))
        if a.ndim != 1 or a.size not in (1, n) or not np.all(np.isfinite(a)):
            raise ConfigError(f"{where}: {name}={np.asarray(value).tolist()!r} must be 1 or n = {n} finite numbers")
        return np.full(n, a[0]) if a.size == 1 else a

    def _calc_cache(self, context, abstract_value):
        n = self.num_joints
        q = self._q.Eval(context)
        out = np.empty(3 * n)
        dq = actor_forward(self.weights, actor_observation(self._p_e.Eval(context), q, self._obs), out[:n])
        out[n:2 * n] = sensor_fault_flags(dq, self.low, self.high)
        if self.enable_correction:
            correct_positions(q, dq, out[n:2 * n], out[2 * n:])
        else:
            out[2 * n:] = q
        abstract_value.set_value(out)
