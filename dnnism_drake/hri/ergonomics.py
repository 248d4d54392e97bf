"""[EXTENSION] Ergonomic handover-point optimizer (spec-ch9 §5.10): not in the dissertation.

Assumption 9.2 of the dissertation fixes the handover position p_h* before the task, "e.g. by
hand-guiding the robot to a comfortable place" (§9.3: p_h* = [0.47, 0.18, 0.47] m in the Panda
base frame). :class:`ErgonomicHandoverPointOptimizer` is a simulated, one-shot replacement for
that hand guiding: it chooses p_h* as the palm position of the most comfortable posture of the
operator's right arm (the model and the RULA-inspired cost J of
:mod:`~dnnism_drake.hri.ergonomics_math`) that the robot can also reach, as a pydrake
``MathematicalProgram``::

    min_{theta in R^6, p in R^3}  J(theta)
    s.t.  p = p_hand(theta)                       (nonlinear; AutoDiff of the numpy FK)
          theta_lower <= theta <= theta_upper      (human joint ranges)
          ||p - [0, 0, 0.333]||^2 <= 0.75^2        (robot reachability, quadratic)
          p_z >= 0.15                              (bounding box)
          dist(p, torso)^2 >= 0.25^2               (torso clearance; C^1 squared distance)

solved by IPOPT or SNOPT (the Drake wheels ship both) from ``restarts`` seeded random initial
guesses (theta uniform in the joint ranges, p = p_hand(theta)); the best *feasible* solution
(solver success and every constraint re-checked in numpy to ``feasibility_tolerance``) is kept.
The program is built once; only the initial guess changes between restarts, and only the
bounds of p change for the reference cost ``cost_default``: the best posture that reaches the
default p_h* (the same program with p fixed, the same restarts). Finally an
``InverseKinematics`` problem on the library's Panda checks that the TCP (``panda_ee``) reaches
p_h* within 1 mm with its z axis pointing down (within ``ik_max_tilt_deg``).

The optimizer is off by default: a scenario calls :func:`handover_point`, which returns the
dissertation's fixed p_h* unless ``ErgonomicOptimizerConfig.enabled`` is set.

Measured with the defaults (IPOPT, 10 restarts; SNOPT gives the same points): with the stance
of spec §3.2 the cost-free neutral posture (elbow 80°, the rest 0) is itself feasible, so
p_h* = p_hand(neutral) = [0.532, 0.180, 0.385] m with J = 0, 0.105 m from the dissertation's
point, whose best posture costs J = 0.076 (shoulder flexion 10.2°, elbow 83.1°). The
constraints bind when the person stands farther back (reach sphere) or the clearance/height
bounds grow (tests/hri/test_ergonomics.py checks the KKT conditions there).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types
import dataclasses
import math
import time

import numpy as np

from dnnism_drake.errors import ConfigError, as_vector, check_positive
from dnnism_drake.hri import ergonomics_math as em

#: The Panda's ready pose, the IK seed (spec-ch9 §3.2 q0).
Q_READY = [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]
#: Fraction of the accepted IK tolerances (position, tilt) that the IK solver is asked for.
IK_MARGIN = 0.5
#: Solvers accepted by ``ErgonomicOptimizerConfig.solver``.
SOLVERS = ("ipopt", "snopt")


@dataclasses.dataclass
class ErgonomicOptimizerConfig:
    """[EXTENSION] Config of :class:`ErgonomicHandoverPointOptimizer` (spec-ch9 §5.10).

    Nothing here is in the dissertation (Ch. 9 has no ergonomic score and no optimisation: §0 of
    the spec); the values are spec §5.10's, or [ASSUMPTION]s whose reason is given per field.
    Angles are in degrees (readable YAML); positions in metres in the Panda base frame.

    Attributes:
        enabled: [EXTENSION] off by default: scenarios use the dissertation's fixed p_h_default
            (Assumption 9.2); True makes handover_point() optimise it.
        p_h_default: The dissertation's handover point p_h* [m] (§9.3), used when disabled and as
            the reference of cost_default.
        stature: [ASSUMPTION] operator stature H [m] (an average adult, as HumanConfig.height_m);
            the segment lengths scale with it.
        shoulder: [ASSUMPTION] right shoulder joint [m]: where the person stands is not in the
            dissertation; spec §3.2 puts the skeleton's shoulder at p_h* + [0.40, 0, 0.30]; a field
            (not tied to p_h_default) because the stance does not move with the point being chosen.
        facing_yaw: [ASSUMPTION] facing direction of the person [rad], R_bh = Rz(yaw): pi = standing
            in +x of the robot and facing it (-x), as in spec §3.2.
        segment_fractions: Upper arm, forearm, wrist-to-palm lengths as fractions of the stature
            (spec §5.10: 0.186, 0.146, 0.05; Drillis & Contini).
        torso_offset: [ASSUMPTION] (forward, left) offset [m] of the vertical torso axis from the
            right shoulder, human frame: 0 = directly below the shoulder (the torso side nearest the
            handover); [0, 0.1295 H] would be the body midline.
        torso_length_fraction: [ASSUMPTION] length of the torso segment below the shoulder, fraction
            of H (0.288 = shoulder height 0.818 H minus hip height 0.530 H, Drillis & Contini).
        theta_neutral_deg: Cost-free posture [deg] of [sh_flex, sh_abd, sh_rot, el_flex, wr_flex,
            wr_dev] (spec §5.10: elbow 80°, the rest 0).
        theta_scale_deg: Cost scales [deg] (spec §5.10, from the RULA bands: 45, 30, 45, 20, 15,
            15).
        theta_lower_deg: [ASSUMPTION] lower joint limits [deg]: typical active ranges of motion
            (extension 50, adduction 30, external rotation 90, elbow 0, wrist extension 70, radial
            deviation 20).
        theta_upper_deg: [ASSUMPTION] upper joint limits [deg]: shoulder flexion/abduction 170 (180
            cut, away from the Euler singularity), internal rotation 70, elbow 145, wrist flexion
            80, ulnar deviation 30.
        reach_center: Centre of the robot reachability sphere [m]: the Panda's shoulder (d1 = 0.333
            m, Table C.2) (spec §5.10).
        reach_radius: Radius of the reachability sphere [m] (spec §5.10: below the Panda's 0.855 m
            reach, margin for orientation).
        min_height: Lower bound of p_z [m] (spec §5.10: keeps the handover above the robot's base /
            table).
        torso_clearance: Minimum distance of p from the torso segment [m] (spec §5.10).
        solver: NLP solver: 'ipopt' or 'snopt' (both in the Drake wheels); IPOPT by default (open
            source, measured: same optimum).
        restarts: Seeded random initial guesses per program (spec §5.10: 10); the best feasible
            solution is kept.
        seed: Seed of the initial guesses (same seed, same result).
        solver_tolerance: Optimality/feasibility tolerance passed to the solver (IPOPT tol; SNOPT
            major tolerances).
        max_iterations: Iteration limit per solve (IPOPT max_iter; SNOPT major iterations).
        feasibility_tolerance: A solution counts as feasible when every constraint, re-checked in
            numpy, is violated by at most this [m or rad].
        ik_check: Check the TCP inverse kinematics at p_h* on the library's Panda (the acceptance of
            spec §5.10).
        ik_position_tolerance: TCP position tolerance [m] (1 mm) of the IK check, ||p_TCP - p_h*||
            <= this (the IK itself aims at IK_MARGIN = half of it).
        ik_max_tilt_deg: [ASSUMPTION] max angle [deg] between the TCP z axis and -z_b; the Ch. 9
            task starts with the z axis down and R_h^b(t0) is calibrated to it (spec P9), so the
            handover pose is near z-down; 5° of slack keeps the IK well conditioned (the IK aims at
            half of it); < 0 drops the orientation constraint.
        ik_q_seed: IK initial guess and the posture the IK stays close to (quadratic cost) [rad];
            empty (default) = q_ready = [0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4] (spec §3.2).
        ik_restarts: Further seeded random IK initial guesses (uniform in the joint limits) if the
            q_ready seed fails.
    """

    enabled: bool = False
    p_h_default: list[float] = dataclasses.field(default_factory=lambda: [0.47, 0.18, 0.47])
    stature: float = 1.75
    shoulder: list[float] = dataclasses.field(default_factory=lambda: [0.87, 0.18, 0.77])
    facing_yaw: float = math.pi
    segment_fractions: list[float] = dataclasses.field(default_factory=lambda: list(em.SEGMENT_FRACTIONS))
    torso_offset: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0])
    torso_length_fraction: float = em.TORSO_LENGTH_FRACTION
    theta_neutral_deg: list[float] = dataclasses.field(default_factory=lambda: list(em.THETA_NEUTRAL_DEG))
    theta_scale_deg: list[float] = dataclasses.field(default_factory=lambda: list(em.THETA_SCALE_DEG))
    theta_lower_deg: list[float] = dataclasses.field(default_factory=lambda: list(em.THETA_LOWER_DEG))
    theta_upper_deg: list[float] = dataclasses.field(default_factory=lambda: list(em.THETA_UPPER_DEG))
    reach_center: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.333])
    reach_radius: float = 0.75
    min_height: float = 0.15
    torso_clearance: float = 0.25
    solver: str = "ipopt"
    restarts: int = 10
    seed: int = 0
    solver_tolerance: float = 1e-8
    max_iterations: int = 500
    feasibility_tolerance: float = 1e-6
    ik_check: bool = True
    ik_position_tolerance: float = 1e-3
    ik_max_tilt_deg: float = 5.0
    ik_q_seed: list[float] = dataclasses.field(default_factory=list)
    ik_restarts: int = 5

    def validate(self) -> None:
        w = "ErgonomicOptimizerConfig"
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"{w}.enabled={self.enabled!r} must be true or false")
        for name in ("p_h_default", "shoulder", "reach_center"):
            as_vector(w, name, getattr(self, name), size=3)
        if not (isinstance(self.stature, (int, float)) and 0.5 <= self.stature <= 2.5):
            raise ConfigError(f"{w}.stature={self.stature!r} must be in [0.5, 2.5] m")
        if not (isinstance(self.facing_yaw, (int, float)) and math.isfinite(self.facing_yaw)):
            raise ConfigError(f"{w}.facing_yaw={self.facing_yaw!r} must be a finite angle [rad]")
        f = as_vector(w, "segment_fractions", self.segment_fractions, size=3)
        if np.any(f <= 0.0) or np.any(f >= 0.5):
            raise ConfigError(f"{w}.segment_fractions={list(self.segment_fractions)!r} must be 3 fractions in (0, 0.5)")
        as_vector(w, "torso_offset", self.torso_offset, size=2)
        check_positive(w, "torso_length_fraction", self.torso_length_fraction)
        if self.torso_length_fraction >= 1.0:
            raise ConfigError(f"{w}.torso_length_fraction={self.torso_length_fraction!r} must be in (0, 1)")
        for name in ("theta_neutral_deg", "theta_scale_deg", "theta_lower_deg", "theta_upper_deg"):
            as_vector(w, name, getattr(self, name), size=6)
        if np.any(np.asarray(self.theta_scale_deg, float) <= 0.0):
            raise ConfigError(f"{w}.theta_scale_deg={list(self.theta_scale_deg)!r} must have every entry > 0")
        lo, hi = np.asarray(self.theta_lower_deg, float), np.asarray(self.theta_upper_deg, float)
        if np.any(lo >= hi):
            raise ConfigError(f"{w}.theta_lower_deg={list(self.theta_lower_deg)!r} must be below "
                              f"theta_upper_deg={list(self.theta_upper_deg)!r} entry by entry")
        if np.any(np.abs(np.r_[lo, hi]) > 180.0):
            raise ConfigError(f"{w}: joint limits {list(self.theta_lower_deg)!r} / {list(self.theta_upper_deg)!r} "
                              "must lie in [-180, 180] deg")
        n = np.asarray(self.theta_neutral_deg, float)
        if np.any(n < lo) or np.any(n > hi):
            raise ConfigError(f"{w}.theta_neutral_deg={list(self.theta_neutral_deg)!r} must lie within "
                              "[theta_lower_deg, theta_upper_deg]")
        check_positive(w, "reach_radius", self.reach_radius)
        if not (isinstance(self.min_height, (int, float)) and math.isfinite(self.min_height)):
            raise ConfigError(f"{w}.min_height={self.min_height!r} must be a finite height [m]")
        check_positive(w, "torso_clearance", self.torso_clearance, allow_zero=True)
        if self.solver not in SOLVERS:
            raise ConfigError(f"{w}.solver={self.solver!r} must be one of {', '.join(map(repr, SOLVERS))}")
        for name in ("restarts", "max_iterations"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"{w}.{name}={v!r} must be an integer >= 1")
        if not isinstance(self.ik_restarts, int) or isinstance(self.ik_restarts, bool) or self.ik_restarts < 0:
            raise ConfigError(f"{w}.ik_restarts={self.ik_restarts!r} must be an integer >= 0")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"{w}.seed={self.seed!r} must be an integer >= 0")
        for name in ("solver_tolerance", "feasibility_tolerance", "ik_position_tolerance"):
            check_positive(w, name, getattr(self, name))
        if not (isinstance(self.ik_max_tilt_deg, (int, float)) and self.ik_max_tilt_deg < 180.0
                and math.isfinite(self.ik_max_tilt_deg)):
            raise ConfigError(f"{w}.ik_max_tilt_deg={self.ik_max_tilt_deg!r} must be < 180 deg "
                              "(< 0: no orientation constraint)")
        if len(self.ik_q_seed) != 0:
            as_vector(w, "ik_q_seed", self.ik_q_seed, size=7)

    # ------------------------------------------------------------------ derived
    def q_seed(self) -> np.ndarray:
        """The IK seed: ``ik_q_seed``, or q_ready when it is empty."""
        return np.asarray(self.ik_q_seed if len(self.ik_q_seed) else Q_READY, dtype=float)

    def arm_model(self) -> em.HumanArmModel:
        """The arm of :mod:`ergonomics_math` described by this config."""
        return em.HumanArmModel.from_stature(self.shoulder, self.stature, self.facing_yaw,
                                             fractions=self.segment_fractions, torso_offset=self.torso_offset,
                                             torso_length_fraction=self.torso_length_fraction)

    def constraints(self) -> em.HandoverConstraints:
        """The constraint set (joint ranges in rad)."""
        return em.HandoverConstraints(lower=tuple(np.radians(self.theta_lower_deg).tolist()),
                                      upper=tuple(np.radians(self.theta_upper_deg).tolist()),
                                      reach_center=tuple(float(v) for v in self.reach_center),
                                      reach_radius=float(self.reach_radius), min_height=float(self.min_height),
                                      torso_clearance=float(self.torso_clearance))


@dataclasses.dataclass
class TcpIkResult:
    """Outcome of :func:`tcp_inverse_kinematics` (re-checked with Drake FK after the solve).

    Attributes:
        ok: solver success, TCP position error <= tolerance, tilt <= bound, q within limits.
        q: the joint angles [rad] (7,).
        position_error: ||p_TCP(q) - p|| [m].
        tilt_deg: angle between the TCP z axis and -z_b [deg].
        attempts: initial guesses tried (1 = the q_ready seed was enough).
    """

    ok: bool
    q: np.ndarray
    position_error: float
    tilt_deg: float
    attempts: int


@dataclasses.dataclass
class HandoverPointResult:
    """Outcome of :meth:`ErgonomicHandoverPointOptimizer.solve`.

    Attributes:
        p_h_star: the chosen handover point [m] (base frame).
        theta: the arm posture reaching it [rad] (6,).
        cost: J(theta), the optimised cost (``cost_optimized`` of the experiment).
        feasible: a feasible solution was found (re-checked in numpy).
        max_violation: the largest constraint violation of the chosen solution.
        palm_rotation: hand frame rotation in the base frame at theta (a nominal R_h^b(t0)).
        p_h_default: the default point [m].
        theta_default: the best posture reaching p_h_default [rad] (nan if none).
        cost_default: its cost (nan if no feasible posture reaches p_h_default).
        feasible_default: a feasible posture reaching p_h_default was found.
        ik: the TCP IK at p_h_star (None when ``ik_check`` is off).
        ik_ok: ``ik.ok`` (False when not checked).
        solver: the solver's name ("Ipopt" / "SNOPT").
        restarts: initial guesses per program.
        restart_costs: cost of each restart's solution (nan when it was not feasible).
        restart_costs_default: the same for the program with p fixed at p_h_default.
        n_feasible, n_feasible_default: how many restarts gave a feasible solution.
        solve_time_s, default_time_s, ik_time_s: wall time of the restarts / of the default
            program / of the IK [s].
    """

    p_h_star: np.ndarray
    theta: np.ndarray
    cost: float
    feasible: bool
    max_violation: float
    palm_rotation: np.ndarray
    p_h_default: np.ndarray
    theta_default: np.ndarray
    cost_default: float
    feasible_default: bool
    ik: "TcpIkResult | None"
    ik_ok: bool
    solver: str
    restarts: int
    restart_costs: list
    restart_costs_default: list
    n_feasible: int
    n_feasible_default: int
    solve_time_s: float
    default_time_s: float
    ik_time_s: float


def _make_solver(name: str, where: str):
    from pydrake.solvers import IpoptSolver, SnoptSolver

    solver = IpoptSolver() if name == "ipopt" else SnoptSolver()
    if not (solver.available() and solver.enabled()):
        raise ConfigError(f"{where}.solver={name!r} is not available in this Drake build; use one of "
                          f"{', '.join(repr(s) for s in SOLVERS)} that is")
    return solver


def _solver_options(name: str, tol: float, max_iter: int):
    from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

    opts = SolverOptions()
    if name == "ipopt":
        sid = IpoptSolver.id()
        opts.SetOption(sid, "tol", float(tol))
        opts.SetOption(sid, "constr_viol_tol", float(tol))
        opts.SetOption(sid, "max_iter", int(max_iter))
        opts.SetOption(sid, "print_level", 0)
    else:
        sid = SnoptSolver.id()
        opts.SetOption(sid, "Major optimality tolerance", float(tol))
        opts.SetOption(sid, "Major feasibility tolerance", float(tol))
        opts.SetOption(sid, "Major iterations limit", int(max_iter))
    return opts


def make_panda_plant():
    """The library's Panda (``make_control_plant(PandaConfig())``; TCP frame ``panda_ee``)."""
    from dnnism_drake.loops.builders import make_control_plant
    from dnnism_drake.plants.panda.station import PandaConfig

    return make_control_plant(PandaConfig())


def tcp_pose(plant, q, frame: str = "panda_ee") -> tuple[np.ndarray, np.ndarray]:
    """``(p, R)`` of the TCP frame in the world (= ``panda_link0``) at ``q`` (Drake FK)."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.asarray(q, dtype=float))
    X = plant.GetFrameByName(frame).CalcPoseInWorld(ctx)
    return np.asarray(X.translation()), np.asarray(X.rotation().matrix())


def tcp_inverse_kinematics(plant, p, *, position_tolerance: float = 1e-3, max_tilt_deg: float = 5.0,
                           q_seed=Q_READY, solver: str = "ipopt", restarts: int = 5, seed: int = 0,
                           frame: str = "panda_ee") -> TcpIkResult:
    """TCP inverse kinematics at ``p`` with Drake's ``InverseKinematics`` (joint limits on).

    Constraints: the TCP position in the box ``p ± m tol/sqrt(3)`` (so ||error|| <= m tol), and
    the angle between the TCP z axis and ``-z`` of the world at most ``m max_tilt_deg`` (skipped
    if < 0), with the margin ``m = IK_MARGIN`` = 0.5: the cost ``||q - q_seed||^2`` (the solution
    nearest the ready pose) makes both constraints active, so the solver aims at half the
    accepted tolerances and its own constraint tolerance never decides the check. Seeded from
    ``q_seed``, then from ``restarts`` random configurations within the joint limits until one
    passes the independent check (Drake FK: ||error|| <= tol, tilt <= max_tilt_deg, limits).
    """
    from pydrake.multibody.inverse_kinematics import InverseKinematics

    where = "tcp_inverse_kinematics"
    slv = _make_solver(solver, where)
    opts = _solver_options(solver, 1e-8, 500)
    p = as_vector(where, "p", p, size=3)
    q_seed = as_vector(where, "q_seed", q_seed, size=plant.num_positions())
    ee, world = plant.GetFrameByName(frame), plant.world_frame()
    ik = InverseKinematics(plant)
    half = IK_MARGIN * float(position_tolerance) / math.sqrt(3.0)
    ik.AddPositionConstraint(ee, np.zeros(3), world, p - half, p + half)
    if max_tilt_deg >= 0.0:
        ik.AddAngleBetweenVectorsConstraint(world, np.array([0.0, 0.0, -1.0]), ee, np.array([0.0, 0.0, 1.0]),
                                            0.0, math.radians(IK_MARGIN * max_tilt_deg))
    q_var = ik.q()
    ik.prog().AddQuadraticErrorCost(np.eye(q_var.size), q_seed, q_var)
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    rng = np.random.default_rng(seed)
    best = None
    for attempt in range(1 + int(restarts)):
        q0 = q_seed if attempt == 0 else rng.uniform(lo, hi)
        res = slv.Solve(ik.prog(), q0, opts)
        q = np.asarray(res.GetSolution(q_var))
        p_tcp, R = tcp_pose(plant, q, frame)
        err = float(np.linalg.norm(p_tcp - p))
        tilt = math.degrees(math.acos(float(np.clip(-R[2, 2], -1.0, 1.0))))
        in_limits = bool(np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9))
        ok = bool(res.is_success() and err <= position_tolerance + 1e-9 and in_limits
                  and (max_tilt_deg < 0.0 or tilt <= max_tilt_deg + 1e-6))
        cand = TcpIkResult(ok=ok, q=q, position_error=err, tilt_deg=tilt, attempts=attempt + 1)
        if best is None or (ok and not best.ok) or (ok == best.ok and err < best.position_error):
            best = cand
        if ok:
            return cand
    return best


def _quiet(f):
    """``f`` under ``np.errstate(all="ignore")``: numpy checks the floating-point status flags
    after a loop over an object array (Drake AutoDiffXd / Expression scalars) without clearing
    them first, so a flag left set by earlier C++ code (a solver, Drake's math) would be
    reported as a spurious RuntimeWarning here; real NaNs still propagate in the values."""
    def wrapped(x):
        with np.errstate(all="ignore"):
            return f(x)
    return wrapped


class ErgonomicHandoverPointOptimizer:
    """[EXTENSION] The handover point p_h* from a human arm model (spec-ch9 §5.10).

    One ``MathematicalProgram`` (module docstring) is built at construction; :meth:`solve`
    runs the seeded restarts with free p and with p fixed at the default point, keeps the best
    feasible solution of each and checks the TCP IK at the optimum.

    Args:
        config: the optimizer's settings (validated here).
        plant: a finalized Panda MultibodyPlant for the IK check; default
            :func:`make_panda_plant` (built on first use).

    Attributes:
        prog: the program; ``theta_var`` (6) and ``p_var`` (3) its decision variables.
        cost_binding: J(theta) (a QuadraticCost built from :func:`ergonomics_math.ergonomic_cost`).
        joint_range_constraint, hand_constraint, reach_constraint, torso_constraint: the
            constraint bindings (``hand_constraint`` acts on ``[theta; p]``, the others on
            theta or p); p's bounds (height, or fixed at a point) are set per solve.

    Notes:
        [EXTENSION] not in the dissertation (Assumption 9.2 fixes p_h* by hand guiding). The
        arm model, the cost and the constraint values are spec §5.10's; the stance, the torso
        model, the joint ranges and the IK orientation bound are [ASSUMPTION]s (see
        :class:`ErgonomicOptimizerConfig`). The problem is non-convex (Euler-angle FK, torso
        clearance): restarts give the best of several local optima, not a certified global one.
    """

    def __init__(self, config: ErgonomicOptimizerConfig | None = None, plant=None):
        from pydrake.solvers import MathematicalProgram

        config = config if config is not None else ErgonomicOptimizerConfig()
        config.validate()
        self.config = config
        self._solver = _make_solver(config.solver, "ErgonomicOptimizerConfig")
        self._options = _solver_options(config.solver, config.solver_tolerance, config.max_iterations)
        self._plant = plant
        self.arm = config.arm_model()
        self.bounds = config.constraints()
        self.neutral = np.radians(config.theta_neutral_deg)
        self.scale = np.radians(config.theta_scale_deg)
        self.lower = np.asarray(self.bounds.lower)
        self.upper = np.asarray(self.bounds.upper)

        prog = MathematicalProgram()
        theta = prog.NewContinuousVariables(6, "theta")
        p = prog.NewContinuousVariables(3, "p")
        self.prog, self.theta_var, self.p_var = prog, theta, p
        # J(theta) evaluated on the decision variables: a quadratic Expression -> QuadraticCost.
        with np.errstate(all="ignore"):   # see _quiet
            self.cost_binding = prog.AddCost(em.ergonomic_cost(theta, self.neutral, self.scale))
        self.joint_range_constraint = prog.AddBoundingBoxConstraint(self.lower, self.upper, theta)
        self._p_lower_free = np.array([-np.inf, -np.inf, self.bounds.min_height])
        self._p_upper_free = np.full(3, np.inf)
        self._p_box = prog.AddBoundingBoxConstraint(self._p_lower_free, self._p_upper_free, p)
        arm = self.arm
        self.hand_constraint = prog.AddConstraint(
            _quiet(lambda x: x[6:9] - em.hand_position(x[:6], arm)), np.zeros(3), np.zeros(3),
            np.concatenate([theta, p]), description="p = p_hand(theta)")
        with np.errstate(all="ignore"):
            self.reach_constraint = prog.AddConstraint(
                em.reach_margin(p, self.bounds.reach_center, self.bounds.reach_radius) >= 0.0)
        self.torso_constraint = prog.AddConstraint(
            _quiet(lambda x: np.array([em.torso_distance_sq(x, arm)])), np.array([self.bounds.torso_clearance ** 2]),
            np.array([np.inf]), p, description="torso clearance")

    # ------------------------------------------------------------------ helpers
    @property
    def plant(self):
        if self._plant is None:
            self._plant = make_panda_plant()
        return self._plant

    @property
    def solver_name(self) -> str:
        return self._solver.solver_id().name()

    def cost(self, theta) -> float:
        """J(theta) (numpy)."""
        return float(em.ergonomic_cost(np.asarray(theta, dtype=float), self.neutral, self.scale))

    def violations(self, theta, p) -> dict:
        """Constraint violations of ``(theta, p)`` (:func:`ergonomics_math.constraint_violations`)."""
        return em.constraint_violations(theta, p, self.arm, self.bounds)

    def _initial_thetas(self) -> np.ndarray:
        rng = np.random.default_rng(self.config.seed)
        return rng.uniform(self.lower, self.upper, size=(self.config.restarts, 6))

    def _restarts(self, p_fixed=None) -> tuple[list, dict | None]:
        """Runs the restarts (p free, or p fixed at ``p_fixed``); returns (costs, best).

        If the ball the palm can reach (radius ``l_u + l_f + l_p`` about the shoulder) misses
        the robot's reach sphere, nothing is feasible: all costs nan without solving (IPOPT
        would spend its iteration limit on each restart)."""
        gap = np.linalg.norm(np.asarray(self.arm.shoulder) - np.asarray(self.bounds.reach_center))
        if p_fixed is None and gap > self.bounds.reach_radius + self.arm.reach:
            return [math.nan] * self.config.restarts, None
        if p_fixed is None:
            self._p_box.evaluator().set_bounds(self._p_lower_free, self._p_upper_free)
        else:
            self._p_box.evaluator().set_bounds(p_fixed, p_fixed)
        costs, best = [], None
        try:
            for th0 in self._initial_thetas():
                p0 = em.hand_position(th0, self.arm) if p_fixed is None else p_fixed
                res = self._solver.Solve(self.prog, np.r_[th0, p0], self._options)
                th = np.asarray(res.GetSolution(self.theta_var))
                p = np.asarray(res.GetSolution(self.p_var))
                viol = self.violations(th, p)["max"]
                if res.is_success() and viol <= self.config.feasibility_tolerance:
                    c = self.cost(th)
                    costs.append(c)
                    if best is None or c < best["cost"]:
                        best = dict(theta=th, p=p, cost=c, violation=viol)
                else:
                    costs.append(math.nan)
        finally:
            self._p_box.evaluator().set_bounds(self._p_lower_free, self._p_upper_free)
        return costs, best

    # ------------------------------------------------------------------ API
    def solve_fixed(self, p) -> tuple[list, dict | None]:
        """The best posture reaching the fixed point ``p`` (same program, p's bounds = p).

        Returns ``(restart costs, best)`` with ``best = {"theta", "p", "cost", "violation"}``
        or None when no restart is feasible. A point farther from the shoulder than the
        stretched arm (``l_u + l_f + l_p``) is infeasible without solving (all costs nan).
        """
        p = as_vector("ErgonomicHandoverPointOptimizer.solve_fixed", "p", p, size=3)
        if np.linalg.norm(p - np.asarray(self.arm.shoulder)) > self.arm.reach:
            return [math.nan] * self.config.restarts, None
        return self._restarts(p)

    def solve(self) -> HandoverPointResult:
        """Optimises p_h* (seeded restarts), computes ``cost_default`` and checks the TCP IK."""
        cfg = self.config
        t0 = time.perf_counter()
        costs, best = self._restarts()
        t1 = time.perf_counter()
        p_def = np.asarray(cfg.p_h_default, dtype=float)
        costs_def, best_def = self.solve_fixed(p_def)
        t2 = time.perf_counter()
        nan3, nan6 = np.full(3, np.nan), np.full(6, np.nan)
        feasible = best is not None
        ik, ik_time = None, 0.0
        if feasible and cfg.ik_check:
            ik = tcp_inverse_kinematics(self.plant, best["p"], position_tolerance=cfg.ik_position_tolerance,
                                        max_tilt_deg=cfg.ik_max_tilt_deg, q_seed=cfg.q_seed(),
                                        solver=cfg.solver, restarts=cfg.ik_restarts, seed=cfg.seed)
            ik_time = time.perf_counter() - t2
        theta = best["theta"] if feasible else nan6
        return HandoverPointResult(
            p_h_star=best["p"] if feasible else nan3, theta=theta,
            cost=best["cost"] if feasible else math.nan, feasible=feasible,
            max_violation=best["violation"] if feasible else math.nan,
            palm_rotation=em.arm_points(theta, self.arm)["R_palm"] if feasible else np.full((3, 3), np.nan),
            p_h_default=p_def, theta_default=best_def["theta"] if best_def else nan6,
            cost_default=best_def["cost"] if best_def else math.nan, feasible_default=best_def is not None,
            ik=ik, ik_ok=bool(ik is not None and ik.ok), solver=self.solver_name, restarts=cfg.restarts,
            restart_costs=costs, restart_costs_default=costs_def,
            n_feasible=int(np.sum(np.isfinite(costs))), n_feasible_default=int(np.sum(np.isfinite(costs_def))),
            solve_time_s=t1 - t0, default_time_s=t2 - t1, ik_time_s=ik_time)


def handover_point(config: ErgonomicOptimizerConfig | None = None, plant=None) -> np.ndarray:
    """The handover point a scenario uses: ``p_h_default`` (Assumption 9.2, the default) or,
    with ``config.enabled``, the optimised p_h* (ConfigError if none is feasible or the TCP
    IK fails there)."""
    config = config if config is not None else ErgonomicOptimizerConfig()
    config.validate()
    if not config.enabled:
        return np.asarray(config.p_h_default, dtype=float)
    r = ErgonomicHandoverPointOptimizer(config, plant).solve()
    if not r.feasible:
        raise ConfigError(f"ErgonomicOptimizerConfig: no feasible handover point in {config.restarts} restarts "
                          f"(shoulder={list(config.shoulder)!r}, reach_radius={config.reach_radius!r}, "
                          f"torso_clearance={config.torso_clearance!r}); move the person or relax a constraint")
    if config.ik_check and not r.ik_ok:
        raise ConfigError(f"ErgonomicOptimizerConfig: the Panda TCP cannot reach p_h*={r.p_h_star.tolist()!r} "
                          f"(ik_max_tilt_deg={config.ik_max_tilt_deg!r}, ik_position_tolerance="
                          f"{config.ik_position_tolerance!r})")
    return np.asarray(r.p_h_star, dtype=float)
