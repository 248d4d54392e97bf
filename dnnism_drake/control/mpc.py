"""Scheme B of Chapter 6: the DNN-based MPC block (§6.2, (6.34)-(6.38); spec-ch6 §4.2-§4.3, §8.4).

:class:`MpcQpSolver` holds the QP of :class:`~dnnism_drake.control.mpc_math.SparseMpcQp` as ONE
pydrake ``MathematicalProgram``, built at construction; each solve only updates the dynamics rows
(``LinearEqualityConstraint.UpdateCoefficients``) and the linear cost term
(``QuadraticCost.UpdateCoefficients``), and warm-starts from the shifted previous solution.
:class:`DnnMpc` is the LeafSystem that runs it at its own period and feeds the ``u_n`` input of a
:class:`~dnnism_drake.control.dnn_ism.DnnIsmController` configured with
``nominal: !ExternalNominalConfig {}``.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions
from pydrake.systems.framework import LeafSystem

from dnnism_drake.control.mpc_math import DnnMpcConfig, SparseMpcQp, selector_delta
from dnnism_drake.control.nominal_math import (DuffingNominalConfig, DuffingNominalLaw,
                                               FeedbackLinearizingLaw, FeedbackLinearizingNominalConfig)
from dnnism_drake.errors import ConfigError, check_finite

#: solver_status codes (the ``solver_status`` port)
STATUS_NOT_SOLVED = 0.0
STATUS_OK = 1.0
STATUS_OK_FALLBACK_SOLVER = 2.0
STATUS_KKT = 3.0
STATUS_FAILED = -1.0


class MpcQpSolver:
    """The §4.3 QP as a persistent MathematicalProgram (or rebuilt at every solve, for comparison).

    Args:
        config: the MPC configuration (validated here).
        rebuild: False (default) = build the program once and update its coefficients; True =
            build a new program at every :meth:`solve` (the reference the benchmark compares with).

    Attributes:
        qp: the :class:`SparseMpcQp` with the fixed matrices.
    """

    def __init__(self, config: DnnMpcConfig, *, rebuild: bool = False):
        self.qp = SparseMpcQp(config)
        self.config = config
        self.rebuild = bool(rebuild)
        order = [OsqpSolver(), ClarabelSolver()]
        if config.solver == "clarabel":
            order.reverse()
        self._solvers = [s for s in order if s.available() and s.enabled()]
        if not self._solvers:
            raise ConfigError("MpcQpSolver: neither OSQP nor Clarabel is available in this drake build")
        self._options = SolverOptions()
        oid = OsqpSolver.id()
        self._options.SetOption(oid, "eps_abs", float(config.eps_abs))
        self._options.SetOption(oid, "eps_rel", float(config.eps_rel))
        self._options.SetOption(oid, "polishing", 1 if config.polish else 0)
        self._options.SetOption(oid, "max_iter", int(config.max_iter))
        self._build(*self.qp.dynamics(np.eye(self.qp.n), np.zeros((self.qp.n, self.qp.m)),
                                      np.zeros(self.qp.n), np.zeros(self.qp.n)),
                    self.qp.linear_cost(np.zeros(self.qp.n)))

    def _build(self, Aeq, beq, g) -> None:
        qp = self.qp
        prog = MathematicalProgram()
        z = prog.NewContinuousVariables(qp.nz, "z")
        self._cost = prog.AddQuadraticCost(qp.H, g, z, is_convex=True)
        self._eq = prog.AddLinearEqualityConstraint(Aeq, beq, z)
        prog.AddBoundingBoxConstraint(qp.z_lo, qp.z_hi, z)
        prog.AddLinearConstraint(qp.G, qp.r_lo, qp.r_hi, z)
        self.prog, self.z = prog, z

    def solve(self, x, x_ref, f_hat, B_hat, warm=None, jac_f=None):
        """Solves the MPC QP at the current state and model.

        Args:
            x, x_ref: the state x(t_k) and the set point x* ((n,) each).
            f_hat, B_hat: the DNN model at x(t_k) (f_hat (m,) or (n,); B_hat m x m or m^2 column-major).
            warm: optional initial guess z (nz,), e.g. :meth:`SparseMpcQp.shifted` of the last one.
            jac_f: optional Jacobian of f_hat at x (see :func:`linearise_dnn_model`).

        Returns:
            (z, status, seconds): the solution (None on failure), the status code and the wall
            time of the solver call(s). Never raises on bad numbers: they give STATUS_FAILED.
        """
        qp = self.qp
        t0 = time.perf_counter()
        arrays = [np.asarray(a, float) for a in (x, x_ref, f_hat, B_hat)]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return None, STATUS_FAILED, time.perf_counter() - t0
        Ad, Bd, cd = qp.model_at(arrays[0], arrays[2], arrays[3], jac_f)
        Aeq, beq = qp.dynamics(Ad, Bd, cd, arrays[0])
        g = qp.linear_cost(arrays[1])
        if not (np.all(np.isfinite(Aeq)) and np.all(np.isfinite(beq))):
            return None, STATUS_FAILED, time.perf_counter() - t0
        if self.config.kkt_shortcut:
            try:
                zk = qp.solve_equality_only(Aeq, beq, g)
            except np.linalg.LinAlgError:
                zk = None
            if zk is not None and np.all(np.isfinite(zk)) and qp.strictly_feasible(zk):
                return zk, STATUS_KKT, time.perf_counter() - t0
        if self.rebuild:
            self._build(Aeq, beq, g)
        else:
            self._eq.evaluator().UpdateCoefficients(Aeq, beq)
            self._cost.evaluator().UpdateCoefficients(qp.H, g, 0.0, True)
        guess = None if warm is None else np.asarray(warm, float)
        if guess is not None and not np.all(np.isfinite(guess)):
            guess = None
        for k, solver in enumerate(self._solvers):
            try:
                result = solver.Solve(self.prog, guess, self._options)
            except Exception:  # a solver error must never stop a run; counted as a failure
                continue
            if result.is_success():
                zsol = result.get_x_val()  # the program's only variables are z, in order
                if np.all(np.isfinite(zsol)):
                    return zsol, (STATUS_OK if k == 0 else STATUS_OK_FALLBACK_SOLVER), time.perf_counter() - t0
        return None, STATUS_FAILED, time.perf_counter() - t0


def make_aux_law(aux_config, n: int, m: int, where: str = "DnnMpc"):
    """The auxiliary law (6.38) u_aux = -B_hat^+ (f_hat + K (x - x*)): the EXISTING nominal law
    (5.71) (``DuffingNominalConfig``, m = 1, as §6.2.3 prescribes) or (5.73)
    (``FeedbackLinearizingNominalConfig``, K = [Kp Kd]) with x2*' = 0."""
    if isinstance(aux_config, DuffingNominalConfig):
        if m != 1:
            raise ConfigError(f"{where}.aux: DuffingNominalConfig is the m = 1 law (5.71); got m={m}")
        return DuffingNominalLaw(aux_config, n, f"{where}.aux")
    if isinstance(aux_config, FeedbackLinearizingNominalConfig):
        return FeedbackLinearizingLaw(aux_config, n, m, f"{where}.aux")
    raise ConfigError(f"{where}.aux={aux_config!r}: give a DuffingNominalConfig (5.71) or a "
                      "FeedbackLinearizingNominalConfig (5.73) for the auxiliary law (6.38)")


class DnnMpc(LeafSystem):
    """The DNN-based MPC with the selector (6.37) and the auxiliary law (6.38) (scheme B, §6.2).

    .. pydrake_system::

        name: DnnMpc
        input_ports:
        - x
        - x_ref
        - f_hat
        - B_hat
        - sigma
        output_ports:
        - u_n
        - u_mpc
        - delta
        - solver_status
        - solve_time
        - failures

    Wiring: ``f_hat`` <- ``f_hat_now``, ``B_hat`` <- ``B_hat_now`` (m^2, column-major) and ``sigma``
    of a DnnIsmController with ``nominal: !ExternalNominalConfig {}``; ``u_n`` -> its ``u_n`` input.

    Every output comes from discrete state (no direct feedthrough), so u_n -> controller ->
    f_hat_now -> DnnMpc is not an algebraic loop.

    Periodic discrete update at ``selector_period`` (offset 0). At sample t_k:

    1. every ``period / selector_period`` samples (t_k = 0, T_s, 2 T_s, ...) the QP (6.34) on the
       DNN model at x(t_k) (weights of t_k) is solved, warm-started from the shifted previous
       solution; u_MPC = u_0 (6.35) is held until the next solve (ZOH);
    2. delta (6.37) = 1 if ||sigma|| <= varsigma (``latch``: stays 1), u_aux (6.38) is evaluated;
    3. u_n = u_MPC if delta = 1 and the last solve succeeded, else u_aux (the documented
       fallback: a failed / infeasible solve, or no solve yet, gives the auxiliary law).

    The values become visible on the outputs after the update, i.e. the controller sees u_n(t_k)
    at t_{k+1} (one control step of latency, spec P6). The MPC is solved at every t_k regardless
    of delta ([ASSUMED], spec §4.2).

    Outputs: ``u_n`` (m), ``u_mpc`` (m, the held solution; 0 before the first success),
    ``delta`` (1), ``solver_status`` (1: 0 not solved yet, 1 success, 2 success with the fallback
    solver, 3 closed-form KKT solution (``kkt_shortcut``, no bound active), -1 failed), ``solve_time`` (1, wall seconds of the last solve), ``failures`` (1,
    how many solves failed so far). All of it lives in the Context (the warm start too).

    Args:
        config: the MPC (validated; e.g. :func:`~dnnism_drake.control.mpc_math.duffing_mpc_config`).
        aux: the auxiliary law's config (:func:`make_aux_law`): (5.71) ``DuffingNominalConfig``
            in §6.2.3.
        f_size: the size of the ``f_hat`` input: m (Phi_hat estimates f2, §6.2) or n.
        rebuild: build the MathematicalProgram at every solve (only for comparison/benchmarks).
        name: system name.

    Notes:
        ``solve_time`` is a wall-clock diagnostic: it is the one state entry that differs
        between two otherwise identical runs.
    """

    def __init__(self, config: DnnMpcConfig | None = None, aux=None, *, f_size: int | None = None,
                 rebuild: bool = False, name: str = "mpc"):
        super().__init__()
        where = f"DnnMpc({name})"
        if config is None:
            raise ConfigError(f"{where}: a DnnMpcConfig is required (horizon, weights and boxes depend on "
                              "the plant; e.g. duffing_mpc_config())")
        config.validate(f"{where}.config")
        n, m = config.sizes()
        self.n, self.m = n, m
        f_size = m if f_size is None else int(f_size)
        if f_size not in (m, n):
            raise ConfigError(f"{where}: f_size={f_size!r}; allowed: m={m} (f2 only) or n={n}")
        self.config = config
        self.solver = MpcQpSolver(config, rebuild=rebuild)
        self.aux = make_aux_law(aux, n, m, where)
        self.ratio = int(round(config.period / config.selector_period))
        self._f_size = f_size
        self.set_name(name)
        self._x = self.DeclareVectorInputPort("x", n)
        self._xr = self.DeclareVectorInputPort("x_ref", n)
        self._f = self.DeclareVectorInputPort("f_hat", f_size)
        self._B = self.DeclareVectorInputPort("B_hat", m * m)
        self._s = self.DeclareVectorInputPort("sigma", m)
        # state layout
        self._i_umpc = slice(0, m)
        self._i_un = slice(m, 2 * m)
        self._i_delta, self._i_status, self._i_time, self._i_fail, self._i_step, self._i_ok = range(2 * m, 2 * m + 6)
        self._g_main = self.DeclareDiscreteState(2 * m + 6)
        self._g_warm = self.DeclareDiscreteState(self.solver.qp.nz)
        self.DeclarePeriodicDiscreteUpdateEvent(config.selector_period, 0.0, self._update)
        dep = {self.discrete_state_ticket(self._g_main)}
        self._out(dep, "u_n", self._i_un, m)
        self._out(dep, "u_mpc", self._i_umpc, m)
        self._out(dep, "delta", self._i_delta)
        self._out(dep, "solver_status", self._i_status)
        self._out(dep, "solve_time", self._i_time)
        self._out(dep, "failures", self._i_fail)
        self._eB = np.zeros(0)
        self._u_aux = np.zeros(m)
        self._zero_ref = np.zeros(m)

    def _out(self, dep, name, idx, size=1):
        g = self._g_main
        if isinstance(idx, slice):
            calc = lambda c, out: out.SetFromVector(c.get_discrete_state(g).value()[idx])
        else:
            calc = lambda c, out: out.SetAtIndex(0, c.get_discrete_state(g).GetAtIndex(idx))
        self.DeclareVectorOutputPort(name, size, calc, prerequisites_of_calc=dep)

    def _update(self, context, discrete_state) -> None:
        c = self.config
        m = self.m
        old = context.get_discrete_state(self._g_main).value()
        new = old.copy()
        x = self._x.Eval(context)
        xr = self._xr.Eval(context)
        f = self._f.Eval(context)
        B = self._B.Eval(context)
        sigma = self._s.Eval(context)
        # the measured state and the reference must be finite; a non-finite model (f_hat, B_hat)
        # is handled by the solver's failure path and u_aux = 0 (aux_law)
        check_finite(self.get_name(), context.get_time(), x=x, x_ref=xr)
        step = int(old[self._i_step])
        if step % self.ratio == 0:
            warm_old = context.get_discrete_state(self._g_warm).value()
            warm = self.solver.qp.shifted(warm_old) if old[self._i_ok] > 0.5 else None
            z, status, seconds = self.solver.solve(x, xr, f, B, warm)
            new[self._i_status] = status
            new[self._i_time] = seconds
            if z is None:
                new[self._i_fail] += 1.0
            else:
                new[self._i_umpc] = z[:m]
                new[self._i_ok] = 1.0
                discrete_state.get_mutable_vector(self._g_warm).SetFromVector(z)
        new[self._i_step] = step + 1
        sn = float(np.linalg.norm(sigma))
        delta = selector_delta(sn if np.isfinite(sn) else np.inf, c.varsigma, old[self._i_delta], c.latch)
        new[self._i_delta] = delta
        if delta > 0.5 and new[self._i_status] > 0.5:
            new[self._i_un] = new[self._i_umpc]
        else:
            new[self._i_un] = self.aux_law(x, xr, f, B)
        discrete_state.get_mutable_vector(self._g_main).SetFromVector(new)

    def aux_law(self, x, x_ref, f_hat, B_hat) -> np.ndarray:
        """u_aux of (6.38) (0 where it is not finite, e.g. a NaN model)."""
        m = self.m
        f2 = np.asarray(f_hat)[-m:]
        Bm = np.asarray(B_hat, float).reshape((m, m), order="F")
        u = self.aux(np.asarray(x) - np.asarray(x_ref), self._zero_ref, f2, Bm, np.empty(m))
        return np.where(np.isfinite(u), u, 0.0)
