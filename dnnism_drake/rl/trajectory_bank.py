"""The trajectory bank of the DRL sensor-fault estimator's training (Sec. 8.3.1, 8.4; spec-ch7-8 §5.4 step 1).

During training the robot "follows predefined trajectories in the joint space" and the controller
uses the TRUE (fault-free) signals (Sec. 8.4), so the action of the agent never changes the state:
the joint trajectories can be simulated once, offline, and the environment
(:mod:`dnnism_drake.rl.sensor_fault_env`) replays them with freshly drawn faults. This precomputation
is exact.

Each trajectory is a Drake simulation of the loop of Fig. 8.2 without faults: the Panda of App. C.3
(gravity and friction off, no torque clamp), a sampled position/velocity sensor at ``period``
(PyBullet's 1/240 s, "at each time-step the simulation advances 4.2 ms"), the inverse-dynamics PD
:class:`~dnnism_drake.observers.residual.InverseDynamicsPd` (8.20) with K_p = 31, K_d = 2, τ held
on each sample interval. With the exact model M cancels and every joint follows the sampled linear
loop q̈ = K_p(q*_k − q_k) + K_d(q̇*_k − q̇_k) + q̈*_k on [t_k, t_k+1) (the test checks this). We store q(t_k) and the fault-free TCP position p_e(t_k) (Ass. 8.5) at the
``steps`` sample times t_k = k·period.

The dissertation does not say which trajectories [UNSURE]; we mix three families (spec §5.4,
pitfall P8-5: the choice decides whether the memoryless estimator can work at all, since one snapshot
[p_e; q̃] does not determine a 7-dimensional fault; it can only learn the distribution of q along
the training motions):

* ``regulation``: PD regulation q_ready → q* = q_ready + U(−q_step_bound, q_step_bound)⁷;
* ``sinusoid``: tracking of q*(t) = q_ready + Σ_h A_h ⊙ (sin(ω_h t + φ_h) − sin φ_h), with
  feed-forward (q̇*, q̈*); |Σ_h A_h| ≤ sinusoid_amplitude, ω_h ∈ [frequency_min, frequency_max];
* ``test_motion``: the test motion of the FE scenarios, q_ready → q_ready + test_q_step (spec §3.2
  "put the exact test q* in ~10 % of the episodes").

Every trajectory is checked against the joint limits of Table C.1 (a trajectory that leaves them
is redrawn; the number redrawn is reported).
"""

# no `from __future__ import annotations`: pydrake.common.yaml needs the real field types

import dataclasses
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from dnnism_drake.errors import ConfigError, check_positive
from dnnism_drake.plants.panda.parameters import Q_MAX, Q_MIN

N = 7
FAMILIES = ("regulation", "sinusoid", "test_motion")
#: spec §3.2: q* = q_ready + this in the FE test runs [UNSURE: q0, q* not given].
TEST_Q_STEP = [0.3, 0.2, -0.3, 0.3, 0.2, -0.2, 0.3]


@dataclasses.dataclass
class TrajectoryBankConfig:
    """The training trajectories (spec-ch7-8 §5.4 step 1; module docstring).

    Attributes:
        num_trajectories: how many 5-s trajectories; 300 (spec §5.4: ≈ 1 min).
        duration: the episode length [s]; 5 (Sec. 8.4 "episodes of exactly 5 s").
        period: the sample time [s]; 1/240 (Sec. 8.4 "the simulation advances 4.2 ms" = PyBullet's
            default), so 1200 steps per episode.
        fractions: the share of each family, in the order of ``families``; [0, 0, 1]: the test
            motion only [UNSURE: the dissertation says only "predefined trajectories in the joint
            space"]. Measured (supervised baseline, FE4 faults on the test motion): with the spec's
            mix [0.6, 0.3, 0.1] the return is −428 (Fig. 8.3 ends near −400) but the estimate is
            0.04-0.13 rad off on every joint and the sensor flags (8.18) fire on all of them; with
            70 % test motion a healthy joint still flags 18 % of the time; with the test motion
            only the FE4 error is 0.008 rad and healthy joints never flag. A memoryless estimator
            on [p_e; q̃] (3 equations for 7 faults) can only learn the motions it was trained on
            (pitfall P8-5): retrain it for your own motions with this field.
        families: the family names (``"regulation"``, ``"sinusoid"``, ``"test_motion"``).
        q_step_bound: |q* − q_ready| per joint of the regulation family [rad]; 0.35 (spec §5.4,
            keeps the peak speed under Table C.1's 2.175 rad/s with K_p = 31).
        test_q_step: q* − q_ready of the test motion [rad]; spec §3.2.
        sinusoid_amplitude: the bound of |Σ_h A_h,i| per joint [rad]; 0.5 (spec §5.4).
        sinusoid_harmonics: sinusoids per joint; 2 [UNSURE: "sums of sinusoids"].
        frequency_min, frequency_max: the range of ω_h [rad/s]; 0.3 and 2 (spec §5.4).
        kp, kd: the PD gains of (8.20) in training (Sec. 8.4: 31, 2 [UNSURE: OCR "31I;"]).
        limit_margin: a trajectory must stay this far inside Table C.1's position limits [rad]; 0.05.
        seed: the seed of the random draws.
        integrator, max_step, accuracy: Drake's error-controlled integrator of the plant; RK3,
            steps ≤ period, 1e-6 (as the FE experiments).
    """

    num_trajectories: int = 300
    duration: float = 5.0
    period: float = 1.0 / 240.0
    fractions: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 1.0])
    families: list[str] = dataclasses.field(default_factory=lambda: list(FAMILIES))
    q_step_bound: float = 0.35
    test_q_step: list[float] = dataclasses.field(default_factory=lambda: list(TEST_Q_STEP))
    sinusoid_amplitude: float = 0.5
    sinusoid_harmonics: int = 2
    frequency_min: float = 0.3
    frequency_max: float = 2.0
    kp: float = 31.0
    kd: float = 2.0
    limit_margin: float = 0.05
    seed: int = 0
    integrator: str = "runge_kutta3"
    max_step: float = 1.0 / 240.0
    accuracy: float = 1e-6

    @property
    def steps(self) -> int:
        """Samples per trajectory: round(duration / period) (1200)."""
        return int(round(self.duration / self.period))

    def validate(self) -> None:
        where = "TrajectoryBankConfig"
        if not isinstance(self.num_trajectories, int) or self.num_trajectories < 1:
            raise ConfigError(f"{where}.num_trajectories={self.num_trajectories!r} must be an integer >= 1")
        check_positive(where, "duration", self.duration)
        check_positive(where, "period", self.period)
        if self.steps < 2:
            raise ConfigError(f"{where}: duration={self.duration!r} / period={self.period!r} gives "
                              f"{self.steps} steps; need >= 2")
        if len(self.families) != len(self.fractions) or any(f not in FAMILIES for f in self.families) \
                or len(set(self.families)) != len(self.families):
            raise ConfigError(f"{where}.families={self.families!r} must list distinct names of {FAMILIES}, "
                              f"one per entry of fractions={self.fractions!r}")
        fr = np.asarray(self.fractions, dtype=float)
        if fr.size == 0 or np.any(~np.isfinite(fr)) or np.any(fr < 0) or abs(fr.sum() - 1.0) > 1e-9:
            raise ConfigError(f"{where}.fractions={self.fractions!r} must be >= 0 and sum to 1")
        check_positive(where, "q_step_bound", self.q_step_bound, allow_zero=True)
        ts = np.asarray(self.test_q_step, dtype=float)
        if ts.shape != (N,) or not np.all(np.isfinite(ts)):
            raise ConfigError(f"{where}.test_q_step={self.test_q_step!r} must be {N} finite angles")
        check_positive(where, "sinusoid_amplitude", self.sinusoid_amplitude, allow_zero=True)
        if not isinstance(self.sinusoid_harmonics, int) or self.sinusoid_harmonics < 1:
            raise ConfigError(f"{where}.sinusoid_harmonics={self.sinusoid_harmonics!r} must be an integer >= 1")
        check_positive(where, "frequency_min", self.frequency_min)
        if not float(self.frequency_max) >= float(self.frequency_min):
            raise ConfigError(f"{where}: frequency_max={self.frequency_max!r} must be >= "
                              f"frequency_min={self.frequency_min!r}")
        check_positive(where, "kp", self.kp)
        check_positive(where, "kd", self.kd)
        check_positive(where, "limit_margin", self.limit_margin, allow_zero=True)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"{where}.seed={self.seed!r} must be an integer >= 0")
        check_positive(where, "max_step", self.max_step)
        check_positive(where, "accuracy", self.accuracy)

    def family_counts(self) -> dict:
        """{family: number of trajectories} (largest remainder rounding; sums to num_trajectories)."""
        raw = np.asarray(self.fractions, dtype=float) * self.num_trajectories
        counts = np.floor(raw).astype(int)
        for i in np.argsort(-(raw - counts), kind="stable")[: self.num_trajectories - counts.sum()]:
            counts[i] += 1
        return {f: int(c) for f, c in zip(self.families, counts)}


@dataclasses.dataclass(frozen=True)
class JointMotion:
    """The reference of one trajectory: q*(t) = q_ready + step + Σ_h A_h (sin(ω_h t + φ_h) − sin φ_h).

    A regulation has no harmonics (then q̇* = q̈* = 0); the PD of (8.20) gets (q*, q̇*, q̈*).
    Arrays: ``step`` (n,), ``amplitude``, ``frequency``, ``phase`` (H, n).
    """

    family: str
    step: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray

    def reference(self, q_ready, t):
        """(q*, q̇*, q̈*) at the times t (shape (T,)): each (T, n)."""
        t = np.asarray(t, dtype=float)[:, None, None]
        arg = self.frequency[None] * t + self.phase[None]
        A, w = self.amplitude[None], self.frequency[None]
        q = np.asarray(q_ready) + self.step + np.sum(A * (np.sin(arg) - np.sin(self.phase)[None]), axis=1)
        return q, np.sum(A * w * np.cos(arg), axis=1), -np.sum(A * w * w * np.sin(arg), axis=1)


def draw_motion(config: TrajectoryBankConfig, family: str, rng: np.random.Generator) -> JointMotion:
    """One reference of a family (module docstring), drawn with ``rng``."""
    H = int(config.sinusoid_harmonics)
    zero_h = np.zeros((0, N))
    if family == "regulation":
        step = rng.uniform(-config.q_step_bound, config.q_step_bound, N)
        return JointMotion(family, step, zero_h, zero_h, zero_h)
    if family == "test_motion":
        return JointMotion(family, np.asarray(config.test_q_step, dtype=float), zero_h, zero_h, zero_h)
    # sinusoid: random split of a random total amplitude over the harmonics
    total = rng.uniform(0.0, config.sinusoid_amplitude, N)
    share = rng.dirichlet(np.ones(H), N).T                      # (H, n), columns sum to 1
    sign = rng.choice([-1.0, 1.0], (H, N))
    return JointMotion(family, np.zeros(N), sign * share * total, rng.uniform(config.frequency_min,
                                                                              config.frequency_max, (H, N)),
                       rng.uniform(-math.pi, math.pi, (H, N)))


@dataclasses.dataclass
class TrajectoryBank:
    """The simulated trajectories: ``q`` (N, T, n) and ``p_e`` (N, T, 3) at t_k = k·period, the
    family of each (N,), the period and the number of redrawn (limit-violating) references."""

    q: np.ndarray
    p_e: np.ndarray
    families: np.ndarray
    period: float
    redrawn: int = 0

    @property
    def num_trajectories(self) -> int:
        return int(self.q.shape[0])

    @property
    def steps(self) -> int:
        return int(self.q.shape[1])

    def observation_stats(self, fault_bound: float, noise_amplitude: float = 0.0,
                          p_e_noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) of s = [p_e; q + δ_q + ν] (8.14) over the bank with δ_q ~ U(±fault_bound)
        and ν ~ U(±noise_amplitude) independent of q (exact moments of the sums): the fixed
        observation normalisation stored with the actor."""
        pe = self.p_e.reshape(-1, 3)
        q = self.q.reshape(-1, self.q.shape[-1])
        var_q = q.var(axis=0) + fault_bound ** 2 / 3.0 + noise_amplitude ** 2 / 3.0
        mean = np.concatenate([pe.mean(axis=0), q.mean(axis=0)])
        std = np.sqrt(np.concatenate([pe.var(axis=0) + p_e_noise ** 2, var_q]))
        return mean, np.maximum(std, 1e-6)

    def save(self, path) -> None:
        np.savez(path, q=self.q, p_e=self.p_e, families=self.families.astype(str), period=np.array(self.period),
                 redrawn=np.array(self.redrawn))

    @classmethod
    def load(cls, path) -> "TrajectoryBank":
        with np.load(path, allow_pickle=False) as d:
            return cls(d["q"], d["p_e"], d["families"], float(d["period"]), int(d["redrawn"]))


def tcp_positions(model, q) -> np.ndarray:
    """p_e = the position of the TCP frame ``panda_ee`` in ``panda_link0`` for each row of q
    (T, n), with Drake's kinematics on the model plant (Ass. 8.5: fault-free)."""
    ctx = model.CreateDefaultContext()
    ee, base = model.GetFrameByName("panda_ee"), model.GetFrameByName("panda_link0")
    out = np.empty((q.shape[0], 3))
    for k, qk in enumerate(q):
        model.SetPositions(ctx, qk)
        out[k] = model.CalcPointsPositions(ctx, ee, np.zeros((3, 1)), base)[:, 0]
    return out


class _Simulator:
    """One Drake diagram reused for every trajectory (the reference enters through a fixed
    input that is reset per trajectory)."""

    def __init__(self, config: TrajectoryBankConfig):
        from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import Demultiplexer, LogVectorOutput

        from dnnism_drake.faults import SensorFaultInjector
        from dnnism_drake.faults.profiles import FaultProfile
        from dnnism_drake.loops import make_control_plant
        from dnnism_drake.observers.residual import InverseDynamicsPd
        from dnnism_drake.observers.residual_math import InverseDynamicsPdConfig
        from dnnism_drake.plants.panda import PandaConfig, add_panda

        self.config = config
        Ts = float(config.period)
        pcfg = PandaConfig(collision_geometry=False, effort_limits=False)
        b = DiagramBuilder()
        panda = add_panda(b, pcfg)
        self.model = make_control_plant(pcfg)
        self.q_ready = np.asarray(panda.q_ready, dtype=float)
        ctrl = b.AddNamedSystem("controller", InverseDynamicsPd(
            self.model, InverseDynamicsPdConfig(kp=[float(config.kp)], kd=[float(config.kd)])))
        split = b.AddNamedSystem("state_split", Demultiplexer([N, N]))
        b.Connect(panda.state_output, split.get_input_port(0))
        sens = []
        for k, name in enumerate(("position_sensor", "velocity_sensor")):
            s = b.AddNamedSystem(name, SensorFaultInjector(FaultProfile(), period=Ts, size=N, name=name))
            b.Connect(split.get_output_port(k), s.get_input_port(0))
            sens.append(s)
        b.Connect(sens[0].GetOutputPort("y_meas"), ctrl.GetInputPort("q"))
        b.Connect(sens[1].GetOutputPort("y_meas"), ctrl.GetInputPort("v"))
        self.ref = _ReferenceSource(N, Ts)
        src = b.AddNamedSystem("reference", self.ref)
        for k, port in enumerate(("q_des", "v_des", "a_des")):
            b.Connect(src.get_output_port(k), ctrl.GetInputPort(port))
        # the sensors' held samples and the table reference are piecewise constant, so τ is too:
        # on [t_k, t_k+1) it is computed from q(t_k), q̇(t_k) and q*(t_k) (PyBullet's stepping)
        b.Connect(ctrl.GetOutputPort("tau"), panda.actuation_input)
        self.logger = LogVectorOutput(panda.state_output, b, Ts)
        self.diagram = b.Build()
        self.panda = panda
        self.sim = Simulator(self.diagram)
        integ = ResetIntegratorFromFlags(self.sim, config.integrator, config.max_step)
        integ.set_target_accuracy(config.accuracy)

    def run(self, motion: JointMotion) -> np.ndarray:
        """q at t_k, k = 0..steps−1 (shape (steps, n))."""
        cfg = self.config
        T = cfg.steps
        t = np.arange(T + 1) * cfg.period
        ctx = self.sim.get_mutable_context()
        self.diagram.SetDefaultContext(ctx)
        ctx.SetTime(0.0)
        self.ref.set_table(self.ref.GetMyMutableContextFromRoot(ctx), *motion.reference(self.q_ready, t))
        self.sim.Initialize()
        self.sim.AdvanceTo((T - 1) * cfg.period + 0.5 * cfg.period)
        log = self.logger.FindLog(ctx)
        q = log.data()[:N].T.copy()
        log.Clear()
        if q.shape[0] < T:
            raise RuntimeError(f"trajectory bank: {q.shape[0]} samples logged, {T} expected")
        return q[:T]


class _ReferenceSource(LeafSystem):
    """(q*, q̇*, q̈*) of one trajectory, sampled from a table at t_k = k·period into a discrete
    state (so that τ, which depends only on sampled signals, is cached between the samples). The
    bank sets the table before each run (its diagram is private and runs one trajectory at a
    time)."""

    def __init__(self, n, period):
        super().__init__()
        self.n = n
        self.table = np.zeros((1, 3 * n))
        self.period = float(period)
        self._state = self.DeclareDiscreteState(3 * n)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        for k, name in enumerate(("q_des", "v_des", "a_des")):
            self.DeclareVectorOutputPort(
                name, n, lambda c, o, k=k: o.SetFromVector(c.get_discrete_state(self._state).value()[k * n:(k + 1) * n]),
                prerequisites_of_calc={self.xd_ticket()})

    def _update(self, context, discrete_state):
        i = min(int(round(context.get_time() / self.period)), self.table.shape[0] - 1)
        discrete_state.get_mutable_vector(self._state).SetFromVector(self.table[i])

    def set_table(self, context, q, v, a):
        self.table = np.hstack([q, v, a])
        context.get_mutable_discrete_state(self._state).SetFromVector(self.table[0])


def simulate_trajectory_bank(config: TrajectoryBankConfig | None = None, *, progress: bool = False) -> TrajectoryBank:
    """Simulates the bank (module docstring). Deterministic for a given config (seeded draws,
    fixed-step sampling, the same diagram for every trajectory)."""
    config = TrajectoryBankConfig() if config is None else config
    config.validate()
    rng = np.random.default_rng(config.seed)
    sim = _Simulator(config)
    lo, hi = Q_MIN + config.limit_margin, Q_MAX - config.limit_margin
    order = []
    for family, count in config.family_counts().items():
        order += [family] * count
    qs, fams, redrawn = [], [], 0
    it = order
    if progress:
        from tqdm import tqdm

        it = tqdm(order, desc="trajectory bank", unit="traj")
    test_q = None
    for family in it:
        if family == "test_motion" and test_q is not None:   # deterministic: simulate it once
            qs.append(test_q)
            fams.append(family)
            continue
        for attempt in range(100):
            motion = draw_motion(config, family, rng)
            q = sim.run(motion)
            if np.all(q >= lo) and np.all(q <= hi):
                break
            if family == "test_motion":
                raise ConfigError("TrajectoryBankConfig.test_q_step: the test motion leaves the joint limits of "
                                  f"Table C.1 (margin {config.limit_margin} rad)")
            redrawn += 1
        else:
            raise ConfigError(f"TrajectoryBankConfig: 100 draws of the {family!r} family all left the joint limits")
        if family == "test_motion":
            test_q = q
        qs.append(q)
        fams.append(family)
    q = np.stack(qs)
    p_e = np.stack([tcp_positions(sim.model, qi) for qi in q])
    return TrajectoryBank(q, p_e, np.asarray(fams), float(config.period), redrawn)
