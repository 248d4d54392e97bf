"""The Panda's true f2(x), B(x) and M(q) of (5.72) at many logged states, for analysis.

:class:`~dnnism_drake.plants.panda.dynamics.OracleDynamics` evaluates the truth inside a
Diagram, one state per sample; this module evaluates it after a run, at an array of logged
states (e.g. the 10,000 controller samples of [5, 15] s), to compare the DNN estimates with
it (:mod:`dnnism_drake.analysis.learning`). Same formulas as
:mod:`~dnnism_drake.plants.panda.dynamics` (gravity compensated unless told otherwise):

    f2 = M(q)^{-1} (-C(q, q̇) q̇ [+ τ_g(q)]),   B = M(q)^{-1}.

One plant context is filled per sample (Drake has no batched mass matrix); the inverses and
products are batched in numpy. About 30 µs per sample for the 7-joint Panda (0.3 s for 10,000 samples).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dnnism_drake.errors import ConfigError
from dnnism_drake.plants.panda.dynamics import position_indices, velocity_indices


@dataclasses.dataclass(frozen=True)
class TrueDynamics:
    """The truth at N states (time-major).

    Attributes:
        f2: (N, nq) the drift f2(x_k) of (5.72).
        B: (N, nq, nq) B(x_k) = M(q_k)^{-1} (Ass. 5.2: SPD).
        M: (N, nq, nq) the mass matrix M(q_k) (with the reflected rotor inertia if modelled).
    """

    f2: np.ndarray
    B: np.ndarray
    M: np.ndarray

    def __iter__(self):
        """``f2, B, M = truth`` (the form :func:`~dnnism_drake.analysis.learning.learning_errors_from_logs` takes)."""
        return iter((self.f2, self.B, self.M))


def true_dynamics_at(plant, states, model_instance=None, *, include_gravity: bool = False,
                     context=None) -> TrueDynamics:
    """f2, B and M of the plant's ``model_instance`` at each row of ``states``.

    Args:
        plant: a finalized MultibodyPlant (the simulated one: the truth).
        states: (N, 2 nq) rows x_k = [q_k; q̇_k] of the model instance (one (2 nq,) state
            is accepted too).
        model_instance: the Panda's model instance (None: all of the plant's dofs).
        include_gravity: add M^{-1} τ_g to f2; only for gravity on and NOT compensated (the
            station's ``gravity and not gravity_compensation``; use
            :func:`station_true_dynamics_at` to get it right).
        context: a plant context whose parameters (e.g. a payload set during a run) are to
            be used (they are copied; ``context`` is not modified). Default: the plant's default context.

    Returns:
        :class:`TrueDynamics`.
    """
    if not plant.is_finalized():
        raise ConfigError("true_dynamics_at: the plant must be finalized first")
    v_idx = velocity_indices(plant, model_instance)
    q_idx = position_indices(plant, model_instance)
    n = int(v_idx.size)
    if q_idx.size != n:
        raise ConfigError(f"true_dynamics_at: nq={q_idx.size} != nv={n}")
    X = np.asarray(states, dtype=float)
    X = X.reshape(1, -1) if X.ndim == 1 else X
    if X.ndim != 2 or X.shape[1] != 2 * n:
        raise ConfigError(f"true_dynamics_at: states has shape {np.shape(states)}; expected (N, {2 * n})")
    ctx = plant.CreateDefaultContext()
    if context is not None:   # a subsystem context cannot be cloned: copy its parameters
        ctx.get_mutable_parameters().SetFrom(context.get_parameters())
    whole = n == plant.num_velocities() and np.array_equal(v_idx, np.arange(n))
    ix = np.ix_(v_idx, v_idx)
    N = X.shape[0]
    Ms = np.empty((N, n, n))
    rhs = np.empty((N, n))
    for k in range(N):
        if whole:
            plant.SetPositionsAndVelocities(ctx, X[k])
        else:
            plant.SetPositionsAndVelocities(ctx, model_instance, X[k])
        Mk = plant.CalcMassMatrix(ctx)
        bk = -plant.CalcBiasTerm(ctx)
        if include_gravity:
            bk = bk + plant.CalcGravityGeneralizedForces(ctx)
        Ms[k] = Mk if whole else Mk[ix]
        rhs[k] = bk if whole else bk[v_idx]
    B = np.linalg.inv(Ms)
    f2 = np.einsum("kij,kj->ki", B, rhs)
    return TrueDynamics(f2=f2, B=B, M=Ms)


def station_true_dynamics_at(handles, states, *, root_context=None) -> TrueDynamics:
    """:func:`true_dynamics_at` for a station from :func:`~dnnism_drake.plants.panda.add_panda`,
    with ``include_gravity`` set as the station compensates it (as
    :func:`~dnnism_drake.plants.panda.station.add_oracle` does): the truth the controller
    faces. ``root_context``: the Diagram's context after the run (its plant parameters, e.g.
    the payload, are used); default the plant's defaults."""
    cfg = handles.config
    ctx = None if root_context is None else handles.plant.GetMyContextFromRoot(root_context)
    return true_dynamics_at(handles.plant, states, handles.model_instance,
                            include_gravity=bool(cfg.gravity and not cfg.gravity_compensation), context=ctx)


def learning_series_of_run(loop, run, t0: float = -float("inf"), t1: float = float("inf")):
    """How far the DNN estimates of a Panda DNN-ISM run were from the truth, per sample.

    Args:
        loop: the :class:`~dnnism_drake.loops.Loop` of
            :func:`~dnnism_drake.loops.build_panda_dnn_ism` (its plant handles give the
            truth, its controller the gains Kp, Kd of (5.73)).
        run: its :class:`~dnnism_drake.loops.LoopRun` (the plot-rate ``log`` holds f̂, B̂,
            u_n on their sample times; the full-rate ``x`` holds x(t_k)).
        t0, t1: the window [s] (default the whole run).

    Returns:
        a :class:`~dnnism_drake.analysis.learning.LearningSeries` on the plot-rate samples in
        [t0, t1]; ``.errors(t0, t1)`` gives ``rms_model_err``, ``rel_err_f``, ``rel_err_B``.
    """
    from dnnism_drake.analysis.learning import learning_series_from_logs
    from dnnism_drake.control.nominal_math import FeedbackLinearizingNominalConfig

    cfg = loop.controller.config
    if not isinstance(cfg.nominal, FeedbackLinearizingNominalConfig):
        raise ConfigError(f"learning_series_of_run: the controller's nominal is {type(cfg.nominal).__name__}; "
                          "r* needs the (5.73) law (FeedbackLinearizingNominalConfig)")
    K = cfg.nominal.gain_matrix(int(cfg.num_states), int(cfg.num_inputs))
    return learning_series_from_logs(
        t=run.t_log, f_hat=run.log["f_hat"], B_hat=run.log["B_hat"], u_n=run.log["u_n"], t_x=run.t, x=run.x,
        reference=loop.reference_at, truth=lambda X: station_true_dynamics_at(loop.plant, X), K=K, t0=t0, t1=t1)
