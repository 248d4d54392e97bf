"""LeafSystems of Scheme C's modified CLF/CBF-QP (6.56)-(6.58) and of a generic CBF safety filter.

The mathematics is in :mod:`dnnism_drake.control.cbf_math`; these blocks declare ports and
state and call into it.

Timing. Both blocks solve their program in a cache entry that depends only on their
inputs (declared with ``prerequisites_of_calc``): the output is a direct feedthrough of
x, x_ref / u_nom, f and B, computed once per context, so a sampled consumer (the
DNN-ISM controller's ``u_n`` port, a ZeroOrderHold) triggers exactly one solve per sample
and a logger at the same instant hits the cache. Wire f and B from outputs that do not
depend on the QP output (``DnnIsmController.f_hat_now`` / ``B_hat_now``), and there is no
algebraic loop. A periodic discrete update (``period``) stores the last solution (for
the ``hold`` fallback) and counts fallbacks; it never feeds the output of the same sample.

Solvers. ``solver="closed_form"`` uses the exact active-set / closed-form solutions of
:mod:`cbf_math` (default; ~20-50x cheaper than a solver call, see benchmarks/bench_cbf.py);
``solver="drake"`` solves a MathematicalProgram built once in the constructor and updated
in place (``UpdateCoefficients``) with Drake's ClarabelSolver (second-order cone for a
ball). A failed or infeasible solve never raises: the documented fallback is applied,
``status`` = 1 and the ``failures`` counter increases.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from dnnism_drake.control import cbf_math as cm
from dnnism_drake.errors import ConfigError, check_finite, check_positive


def clarabel_options(tol: float = 1e-10) -> SolverOptions:
    """Clarabel options with tightened gap / feasibility tolerances (defaults 1e-8 leave ~1e-5 in u)."""
    opts = SolverOptions()
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
        opts.SetOption(ClarabelSolver.id(), key, tol)
    return opts


def _unpack_B(vec, n: int, m: int) -> np.ndarray:
    """B (n x m) from its column-major vector (the layout of ``DnnIsmController.B_hat_now``)."""
    return np.asarray(vec, dtype=float).reshape((n, m), order="F")


class _Solution:
    __slots__ = ("u", "extra", "status", "solve_time", "values")

    def __init__(self, u, extra, status, solve_time, values):
        self.u, self.extra, self.status, self.solve_time, self.values = u, extra, status, solve_time, values


class _QpBlock(LeafSystem):
    """Plumbing shared by the QP blocks: one solve per context in a cache entry whose only
    prerequisites are the given input ports (and the held solution with ``fallback="hold"``), a
    periodic update that stores the last solution and counts fallbacks, and the common outputs."""

    def _declare_solution(self, ports, hold_size: int, fallback: str):
        self._hold = self.DeclareDiscreteState(BasicVector(np.zeros(hold_size)))
        self._fails = self.DeclareDiscreteState(1)
        tickets = {p.ticket() for p in ports}
        if fallback == "hold":
            tickets.add(self.discrete_state_ticket(self._hold))
        self._cache = self.DeclareCacheEntry("solution", ValueProducer(
            allocate=lambda: AbstractValue.Make(_Solution(None, 0.0, 0, 0.0, None)),
            calc=self._calc_cache), prerequisites_of_calc=tickets)
        return {self._cache.ticket()}

    def _declare_solution_outputs(self, u_name: str, size: int, extra_name: str, dep):
        self.DeclareVectorOutputPort(u_name, size, lambda c, o: o.SetFromVector(self._get(c).u),
                                     prerequisites_of_calc=dep)
        self.DeclareVectorOutputPort("status", 1, lambda c, o: o.SetAtIndex(0, self._get(c).status),
                                     prerequisites_of_calc=dep)
        self.DeclareVectorOutputPort(extra_name, 1, lambda c, o: o.SetAtIndex(0, self._get(c).extra),
                                     prerequisites_of_calc=dep)

    def _get(self, context) -> _Solution:
        return self._cache.Eval(context)

    def _calc_cache(self, context, abstract_value):
        sol = _Solution(None, 0.0, 0, 0.0, None)
        self._solve(context, sol)
        abstract_value.set_value(sol)

    def _update(self, context, discrete_state):
        sol = self._get(context)
        discrete_state.get_mutable_value(self._hold)[:] = sol.u
        f = context.get_discrete_state(self._fails).get_value()[0]
        discrete_state.get_mutable_value(self._fails)[0] = f + (sol.status != cm.STATUS_OK)


class ClfCbfQp(_QpBlock):
    """The modified CLF/CBF-QP (6.58) of Scheme C: u_qp = argmin 1/2 r||u||^2 + 1/2 l delta^2.

    .. pydrake_system::

        name: ClfCbfQp
        input_ports:
        - x
        - x_ref
        - f_hat
        - B_hat
        - sigma (only with barrier_at = "z_hat")
        output_ports:
        - u_qp
        - status
        - slack
        - barrier
        - V
        - solve_time
        - failures

    Ports: ``x``, ``x_ref``, ``f_hat`` (n), ``B_hat`` (n*m, column-major, as
    ``DnnIsmController.B_hat_now``); ``u_qp`` (m) in the tightened ball U~ of (6.56);
    ``status`` (0 ok, 1 fallback), ``slack`` (delta of the CLF row), ``barrier`` (th^ at the
    evaluation point), ``V``, ``solve_time`` [s, wall clock]; ``failures`` (state: number of
    samples that used the fallback).

    Args:
        config: :class:`cbf_math.ClfCbfQpConfig` (required; preset ``tank_clf_cbf_qp_config()``).
        num_states: n (= m, B square, A5.2).
        period: the sample period of the fallback counter / held solution [s].
        name: system name.
    """

    def __init__(self, config: cm.ClfCbfQpConfig | None = None, *, num_states: int, period: float,
                 name: str = "clf_cbf_qp"):
        super().__init__()
        where = f"ClfCbfQp({name})"
        if config is None:
            raise ConfigError(f"{where}: a config is required (ClfCbfQpConfig has no plant-neutral gains); "
                              "start from tank_clf_cbf_qp_config() (Sec. 6.3.4)")
        config.validate(where)
        n = int(num_states)
        if n < 1 or len(config.barrier.center) != n:
            raise ConfigError(f"{where}: num_states={num_states!r} must be >= 1 and equal "
                              f"len(barrier.center)={len(config.barrier.center)}")
        self.period = check_positive(where, "period", period)
        self.config, self.n, self.m = config, n, n
        self.radius = config.input_radius
        self.set_name(name)
        self._x = self.DeclareVectorInputPort("x", n)
        self._xr = self.DeclareVectorInputPort("x_ref", n)
        self._f = self.DeclareVectorInputPort("f_hat", n)
        self._B = self.DeclareVectorInputPort("B_hat", n * n)
        ports = [self._x, self._xr, self._f, self._B]
        self._sigma = None
        if config.barrier_at == "z_hat":
            self._sigma = self.DeclareVectorInputPort("sigma", n)
            ports.append(self._sigma)
        dep = self._declare_solution(ports, n, config.fallback)
        self._declare_solution_outputs("u_qp", n, "slack", dep)
        self.DeclareVectorOutputPort("barrier", 1, lambda c, o: o.SetAtIndex(0, self._get(c).values[1]),
                                     prerequisites_of_calc=dep)
        self.DeclareVectorOutputPort("V", 1, lambda c, o: o.SetAtIndex(0, self._get(c).values[0]),
                                     prerequisites_of_calc=dep)
        self.DeclareVectorOutputPort("solve_time", 1, lambda c, o: o.SetAtIndex(0, self._get(c).solve_time),
                                     prerequisites_of_calc=dep)
        self.DeclareStateOutputPort("failures", self._fails)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        if config.solver == "drake":
            self._build_program()

    def _build_program(self):
        m = self.m
        prog = MathematicalProgram()
        z = prog.NewContinuousVariables(m + 1, "z")
        prog.AddQuadraticCost(np.diag([self.config.r_weight] * m + [self.config.slack_weight]), np.zeros(m + 1), z,
                              is_convex=True)
        self._lin = prog.AddLinearConstraint(np.zeros((2, m + 1)), np.full(2, -np.inf), np.zeros(2), z)
        prog.AddBoundingBoxConstraint(0.0, np.inf, z[m])
        Ac = np.zeros((m + 1, m))
        Ac[1:, :] = np.eye(m)
        bc = np.zeros(m + 1)
        bc[0] = self.radius
        prog.AddLorentzConeConstraint(Ac, bc, z[:m])
        self._prog, self._z, self._solver = prog, z, ClarabelSolver()
        self._opts = clarabel_options()

    def solve_rows(self, A, b):
        """(u, delta, ok) of (6.58) given its rows (``cbf_math.clf_cbf_rows``), on the configured path."""
        if self.config.solver == "closed_form":
            return cm.solve_clf_cbf_qp(A, b, self.config)
        self._lin.evaluator().UpdateCoefficients(A, np.full(2, -np.inf), b)
        try:
            res = self._solver.Solve(self._prog, None, self._opts)
        except Exception:  # noqa: BLE001 - a solver failure is a fallback, never a crash mid-run
            return None, None, False
        if not res.is_success():
            return None, None, False
        zs = res.GetSolution(self._z)
        u = zs[:self.m]
        nu = math.sqrt(float(u @ u))
        if nu > self.radius:  # interior-point tolerance: keep ||u_qp|| <= U~_r exactly (R7)
            u = u * (self.radius / nu)
        return u, max(float(zs[self.m]), 0.0), True

    def _solve(self, context, sol: _Solution):
        x, xr, f, B_vec = self._x.Eval(context), self._xr.Eval(context), self._f.Eval(context), self._B.Eval(context)
        sigma = self._sigma.Eval(context) if self._sigma is not None else None
        check_finite(self.get_name(), context.get_time(), x=x, x_ref=xr, f_hat=f, B_hat=B_vec,
                     **({"sigma": sigma} if sigma is not None else {}))
        B = _unpack_B(B_vec, self.n, self.m)
        xb = x - sigma if sigma is not None else None
        A, b, V, th = cm.clf_cbf_rows(x, xr, f, B, self.config, xb)
        t0 = time.perf_counter()
        u, delta, ok = self.solve_rows(A, b)
        dt = time.perf_counter() - t0
        status = cm.STATUS_OK
        if not ok or not np.all(np.isfinite(u)):
            status = cm.STATUS_FALLBACK
            delta = 0.0
            if self.config.fallback == "hold":
                u = context.get_discrete_state(self._hold).get_value().copy()
            else:
                u = cm.max_rate_in_ball(-A[1, :self.m], self.radius)
        sol.u, sol.extra, sol.status, sol.solve_time, sol.values = np.asarray(u, float), float(delta), status, dt, (V, th)


class CbfSafetyFilter(_QpBlock):
    """Generic CBF safety filter (beyond the dissertation): u = argmin ||u - u_nom||^2 s.t. CBF rows, u in U.

    .. pydrake_system::

        name: CbfSafetyFilter
        input_ports:
        - x
        - u_nom
        - f (without a model callable)
        - B (without a model callable)
        output_ports:
        - u
        - status
        - active
        - solve_time
        - barrier
        - failures

    The model x' = f(x) + B(x) u (or the acceleration model of a mechanical system, see
    ``cbf_math.PositionLimitBarrier``) comes from the ports ``f`` (n_f) and ``B`` (n_f*m,
    column-major: e.g. ``DnnIsmController.f_hat_now`` / ``B_hat_now``, or an oracle), or
    from ``model(x) -> (f, B)``. Each barrier contributes one row a_i^T u >= b_i
    (relative degree 1: (6.44); position limits: exponential CBF of relative degree 2).
    Outputs: ``u`` (m), ``status`` (0 ok, 1 fallback), ``active`` (1 if u != u_nom),
    ``solve_time`` [s, wall clock], ``barrier`` (the q barrier values), ``failures`` (state:
    number of samples with a fallback; counted by the periodic update at ``period``).

    Args:
        barriers: list of ``StateBoundBarrier`` / ``PositionLimitBarrier`` / ``CallableBarrier``.
        config: :class:`cbf_math.CbfFilterConfig` (input set, fallback, solver path).
        num_states: n = dim x.
        num_inputs: m.
        num_model_rows: n_f, the rows of f and B (default n).
        model: optional callable x -> (f (n_f), B (n_f x m)); then no f/B ports.
        period: the sample period of the counter / held solution [s].
        name: system name.
    """

    def __init__(self, barriers, config: cm.CbfFilterConfig | None = None, *, num_states: int, num_inputs: int,
                 num_model_rows: int | None = None, model=None, period: float,
                 name: str = "cbf_safety_filter"):
        super().__init__()
        where = f"CbfSafetyFilter({name})"
        config = cm.CbfFilterConfig() if config is None else config
        n, m = int(num_states), int(num_inputs)
        nf = n if num_model_rows is None else int(num_model_rows)
        if n < 1 or m < 1 or nf < 1:
            raise ConfigError(f"{where}: num_states={num_states!r}, num_inputs={num_inputs!r}, "
                              f"num_model_rows={num_model_rows!r} must be >= 1")
        config.validate(m, where)
        barriers = list(barriers)
        for i, bar in enumerate(barriers):
            w = f"{where}.barriers[{i}]"
            if isinstance(bar, cm.PositionLimitBarrier):
                bar.validate(n, nf, w)
            elif hasattr(bar, "validate") and hasattr(bar, "row"):
                bar.validate(n, w)
            else:
                raise ConfigError(f"{where}: barriers[{i}]={bar!r} must be a cbf_math barrier")
        if model is not None and not callable(model):
            raise ConfigError(f"{where}: model={model!r} must be a callable x -> (f, B) or None")
        self.period = check_positive(where, "period", period)
        self.config, self.barriers, self.model = config, barriers, model
        self.n, self.m, self.nf = n, m, nf
        if config.input_set == "box":
            config.lower = list(np.asarray(config.lower, float).reshape(-1))
            config.upper = list(np.asarray(config.upper, float).reshape(-1))
            self._lo, self._hi = np.asarray(config.lower), np.asarray(config.upper)
        self.set_name(name)
        self._x = self.DeclareVectorInputPort("x", n)
        self._un = self.DeclareVectorInputPort("u_nom", m)
        ports = [self._x, self._un]
        if model is None:
            self._f = self.DeclareVectorInputPort("f", nf)
            self._B = self.DeclareVectorInputPort("B", nf * m)
            ports += [self._f, self._B]
        dep = self._declare_solution(ports, m, config.fallback)
        q = len(barriers)
        self._declare_solution_outputs("u", m, "active", dep)
        self.DeclareVectorOutputPort("solve_time", 1, lambda c, o: o.SetAtIndex(0, self._get(c).solve_time),
                                     prerequisites_of_calc=dep)
        self.DeclareVectorOutputPort("barrier", max(q, 1),
                                     lambda c, o: o.SetFromVector(self._get(c).values), prerequisites_of_calc=dep)
        self.DeclareStateOutputPort("failures", self._fails)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._prog = None
        if config.solver == "drake" or (config.input_set == "ball" and q > 4):
            self._build_program()

    def _build_program(self):
        m, q, cfg = self.m, len(self.barriers), self.config
        prog = MathematicalProgram()
        u = prog.NewContinuousVariables(m, "u")
        self._cost = prog.AddQuadraticCost(2.0 * np.eye(m), np.zeros(m), u, is_convex=True)
        self._lin = prog.AddLinearConstraint(np.zeros((q, m)), np.zeros(q), np.full(q, np.inf), u) if q else None
        if cfg.input_set == "box":
            prog.AddBoundingBoxConstraint(self._lo, self._hi, u)
        elif cfg.input_set == "ball":
            Ac = np.zeros((m + 1, m))
            Ac[1:, :] = np.eye(m)
            bc = np.zeros(m + 1)
            bc[0] = cfg.radius
            prog.AddLorentzConeConstraint(Ac, bc, u)
        self._prog, self._u, self._solver = prog, u, ClarabelSolver()
        self._H = 2.0 * np.eye(m)                       # the cost's constant Hessian
        self._opts = clarabel_options()

    def solve(self, u_nom, G, g):
        """(u, ok) of the filter QP given its rows G u >= g, on the configured path."""
        if self._prog is None:
            # no warm start across samples: it would be state outside the Context (hard rule)
            u, ok, handled = cm.filter_closed_form(u_nom, G, g, self.config)
            if handled:
                return u, ok
        u_in = cm.project_input_set(np.asarray(u_nom, float), self.config)
        if np.array_equal(u_in, u_nom) and np.all(G @ u_nom >= g):   # exact: u_nom is feasible
            return u_in, True
        self._cost.evaluator().UpdateCoefficients(self._H, -2.0 * np.asarray(u_nom, float))
        if self._lin is not None:
            self._lin.evaluator().UpdateCoefficients(G, g, np.full(g.size, np.inf))
        try:
            res = self._solver.Solve(self._prog, None, self._opts)
        except Exception:  # noqa: BLE001 - a solver failure is a fallback, never a crash mid-run
            return None, False
        if not res.is_success():
            return None, False
        return cm.project_input_set(res.GetSolution(self._u), self.config), True

    def _solve(self, context, sol: _Solution):
        x = np.asarray(self._x.Eval(context), dtype=float)
        u_nom = np.asarray(self._un.Eval(context), dtype=float)
        check_finite(self.get_name(), context.get_time(), x=x, u_nom=u_nom)
        if self.model is None:
            f = np.asarray(self._f.Eval(context), dtype=float)
            B = _unpack_B(self._B.Eval(context), self.nf, self.m)
        else:
            f, B = self.model(x)
            f, B = np.asarray(f, float).reshape(self.nf), np.asarray(B, float).reshape(self.nf, self.m)
        check_finite(self.get_name(), context.get_time(), f_hat=f, B_hat=B)
        G, g, h = cm.barrier_rows(self.barriers, x, f, B)
        t0 = time.perf_counter()
        u, ok = self.solve(u_nom, G, g)
        dt = time.perf_counter() - t0
        status = cm.STATUS_OK
        if not ok or u is None or not np.all(np.isfinite(u)):
            status = cm.STATUS_FALLBACK
            fb = self.config.fallback
            if fb == "hold":
                u = context.get_discrete_state(self._hold).get_value().copy()
            elif fb == "nominal" or G.shape[0] == 0:
                u = cm.project_input_set(u_nom, self.config)
            else:  # max_barrier_rate over the violated rows
                a = G[(G @ u_nom - g) < 0].sum(axis=0) if np.any(G @ u_nom - g < 0) else G.sum(axis=0)
                if self.config.input_set == "ball":
                    u = cm.max_rate_in_ball(a, self.config.radius)
                elif self.config.input_set == "box":
                    u = cm.max_rate_in_box(a, self._lo, self._hi)
                else:
                    u = cm.project_input_set(u_nom, self.config)
        active = float(np.linalg.norm(u - u_nom) > self.config.active_tol)
        sol.u, sol.extra, sol.status, sol.solve_time = np.asarray(u, float), active, status, dt
        sol.values = h if h.size else np.zeros(1)
