"""simulate_in_chunks: chunked statistics equal those of one full log, logs cleared, NaN stops."""

import math

import numpy as np
import pytest

from dnnism_drake.analysis.metrics import row_norms
from dnnism_drake.control.dnn_ism_math import panda_sim_config
from dnnism_drake.control.estimator_math import NetworkConfig
from dnnism_drake.control.gains_math import SupervisorConfig
from dnnism_drake.errors import ConfigError
from dnnism_drake.loops import SimulationConfig, build_panda_dnn_ism, simulate_loop
from dnnism_drake.loops.long_run import CHUNK_FIELDS, ChunkStats, LongRun, clear_logs, rss_mb, simulate_in_chunks
from dnnism_drake.plants.panda.references import PandaDisturbanceConfig, PandaSimReferenceConfig
from dnnism_drake.plants.panda.station import PandaConfig

TS = 1e-3
DURATION, CHUNK, TRANSIENT = 3.0, 1.0, 1.5


def controller(**kw):
    """The §5.5.2 controller at 1 kHz with the soak's per-sample scaling (Γ x 0.1, ς = 1e-2)."""
    return panda_sim_config(period=TS, phi=NetworkConfig(hidden=[16, 16, 16], learning_rate=5.0),
                            psi=NetworkConfig(hidden=[16, 16, 16], learning_rate=25.0),
                            supervisor=SupervisorConfig(t_arm=0.5, t_dwell=0.5, varsigma=1e-2), **kw)


def make_loop(**kw):
    return build_panda_dnn_ism(controller(**kw), PandaConfig(effort_limits=False, collision_geometry=False),
                               PandaSimReferenceConfig().trajectory(),
                               disturbance=PandaDisturbanceConfig().trajectory(), log_period=TS)


def sink_samples(loop, ctx) -> int:
    n = sum(s.FindLog(ctx).num_samples() for s in loop.loggers.values())
    return n + sum(c.sink.FindLog(ctx).num_samples() for c in loop.controller_logs.values())


@pytest.fixture(scope="module")
def runs():
    """The same 3 s run, chunked (1-s chunks, logs cleared) and in one piece (full logs)."""
    seen = []
    loop = make_loop()
    chunked = simulate_in_chunks(loop, DURATION, chunk_s=CHUNK, transient_s=TRANSIENT,
                                 on_chunk=lambda st, ctx: seen.append((st.index, sink_samples(loop, ctx))))
    full = simulate_loop(make_loop(), DURATION)
    return chunked, full, seen


def window_stats(full, t_a: float, t_b: float, first: bool) -> dict:
    """The chunk statistics of [t_a, t_b] computed from the un-chunked run's full logs:
    controller samples t_k in [t_a, t_b), plant samples t in (t_a, t_b] (and 0 in the first)."""
    tol = 1e-9
    mc = (full.tc >= t_a - tol) & (full.tc < t_b - tol)
    ml = (full.t_log >= t_a - tol) & (full.t_log < t_b - tol)
    mx = ((full.t > t_a + tol) | (first & (full.t <= tol))) & (full.t <= t_b + tol)
    s = row_norms(full.sig["sigma"])
    after = mc & (full.tc >= TRANSIENT - 1e-12)
    return {
        "controller_samples": int(mc.sum()), "plant_samples": int(mx.sum()),
        "max_norm_sigma": float(s[mc].max()),
        "max_norm_sigma_after_transient": float(s[after].max()) if after.any() else math.nan,
        "max_norm_ratio": float(full.log["norm_ratio"][ml].max()),
        "max_norm_q_err": float(full.q_err_norm[mx].max()),
        "max_abs_u": float(np.abs(full.sig["u"][mc]).max()),
        "mean_rho": float(full.sig["rho"][mc].mean()),
        "phase_end": float(full.sig["phase"][mc][-1, 0]),
        "t1_end": float(full.sig["t1"][mc][-1, 0]),
    }


def test_chunked_statistics_equal_those_of_one_full_log(runs):
    chunked, full, _ = runs
    assert chunked.completed() and full.failure is None
    assert [(c.t_start, c.t_end) for c in chunked.chunks] == [(0.0, 1.0), (1.0, 2.0), (2.0, 3.0)]
    for c in chunked.chunks:
        ref = window_stats(full, c.t_start, c.t_end, c.index == 0)
        for key, v in ref.items():
            np.testing.assert_array_equal(getattr(c, key), v, err_msg=f"chunk {c.index}: {key}")   # bitwise
    # every sample in exactly one chunk: the counts add up to the full logs'
    assert sum(c.controller_samples for c in chunked.chunks) == full.tc.size == 3000
    assert sum(c.plant_samples for c in chunked.chunks) == full.t.size == 3001
    # the chunk stops do not change the run (fixed-step integrator, stops on the sample grid)
    np.testing.assert_array_equal(chunked.x_end, full.x[-1])
    assert chunked.chunks[0].max_norm_sigma_after_transient != chunked.chunks[0].max_norm_sigma_after_transient  # NaN
    assert chunked.chunks[1].max_norm_sigma_after_transient <= chunked.chunks[1].max_norm_sigma


def test_logs_are_cleared_after_each_chunk(runs):
    chunked, _, seen = runs
    assert seen == [(0, 0), (1, 0), (2, 0)]                   # every sink empty after each chunk
    for c in chunked.chunks:
        assert c.controller_samples == round(CHUNK / TS)
        assert c.log_mb > 0.5                                   # ~1.3 MB of logs per simulated second
        assert c.rss_peak_mb > 0 and c.wall_s >= c.advance_wall_s > 0 and c.cpu_s > 0
    s = chunked.series()
    assert set(s) == set(CHUNK_FIELDS) and all(v.shape == (3,) for v in s.values())
    assert s["any_nonfinite"].dtype == bool and not s["any_nonfinite"].any()


def inject_nan(loop, ctx) -> None:
    """q̇3 := NaN in the plant's continuous state (MultibodyPlant's setters refuse NaN)."""
    plant = loop.plant.plant
    xc = plant.GetMyMutableContextFromRoot(ctx).get_mutable_continuous_state_vector()
    xc.SetAtIndex(plant.num_positions() + 2, math.nan)


def nan_integral_state(loop, ctx) -> None:
    """w_1 := NaN in the controller's state (σ_1 = x_1 − w_1 is NaN, so is u_r and u; the
    model f̂, B̂ stays finite)."""
    ctrl = loop.controller
    state = ctrl.get_state_vector(ctx)
    state[ctrl.core.layout.w.start] = math.nan
    ctrl.set_state_vector(ctx, state)


def test_a_nan_stops_the_run_with_the_block_name_and_time():
    loop = make_loop()

    def poison(stats, ctx):
        if stats.index == 0:
            nan_integral_state(loop, ctx)                        # at t = 1 s

    run = simulate_in_chunks(loop, 3.0, chunk_s=1.0, on_chunk=poison)
    assert run.failure.startswith("SimulationError: dnn_ism: non-finite u at t = 1 s"), run.failure
    assert not run.completed() and run.t_end == 1.0 and len(run.chunks) == 2
    assert run.chunks[1].controller_samples == 0 and run.chunks[0].controller_samples == 1000
    assert not run.chunks[0].any_nonfinite


def test_a_nan_in_the_plant_state_stops_the_run_at_its_time():
    """NaN x: the run stops at the update that reads it (today with the LinAlgError of B̂⁺ of
    a NaN B̂, raised before the controller's finiteness check; its time is appended)."""
    loop = make_loop()

    def poison(stats, ctx):
        inject_nan(loop, ctx)

    run = simulate_in_chunks(loop, 1.0, chunk_s=0.25, on_chunk=poison)
    assert run.failure is not None and "t = 0.25 s" in run.failure, run.failure
    assert run.t_end == 0.25 and len(run.chunks) == 2


def test_a_nan_reaching_a_log_is_reported_with_the_log_and_its_time():
    """A block without a finiteness check would let a NaN into a log (every block of this
    loop checks: the controller, MultibodyPlant's actuation input); one is appended to the
    plant-state log after the first chunk."""
    loop = make_loop()

    def poison(stats, ctx):
        x = np.full(14, 0.1)
        x[3] = math.inf
        loop.loggers["x_full"].FindMutableLog(ctx).AddData(0.2505, x)

    run = simulate_in_chunks(loop, 1.0, chunk_s=0.25, on_chunk=poison)
    assert run.failure == "NonFinite: a NaN/inf in loggers['x_full'] at t = 0.2505 s", run.failure
    assert [c.any_nonfinite for c in run.chunks] == [False, True] and run.t_end == 0.5


def test_bad_arguments_are_config_errors():
    loop = make_loop()
    with pytest.raises(ConfigError, match="whole number of controller periods"):
        simulate_in_chunks(loop, 1.0, chunk_s=0.0015)
    with pytest.raises(ConfigError, match="chunk_s"):
        simulate_in_chunks(loop, 1.0, chunk_s=-1.0)
    with pytest.raises(ConfigError, match="duration"):
        simulate_in_chunks(loop, float("nan"), chunk_s=1.0)


def test_progress_bar_in_simulated_seconds_and_a_short_last_chunk(capfd):
    loop = make_loop()
    run = simulate_in_chunks(loop, 0.25, chunk_s=0.1, progress=True, desc="soak-test")
    err = capfd.readouterr().err
    assert "soak-test" in err and "0.2/0.2 sim s" in err and "100%" in err
    assert [round(c.t_end - c.t_start, 9) for c in run.chunks] == [0.1, 0.1, 0.05]


def test_rss_reads_this_process():
    now, peak = rss_mb()
    assert 10 < peak < 1e5
    assert math.isnan(now) or 10 < now < 1e5
    if not math.isnan(now):
        block = np.ones(40 * 2**20 // 8)                        # 40 MB touched
        assert rss_mb()[0] >= now + 30
        del block


def test_clear_logs_counts_the_dropped_samples():
    from pydrake.systems.analysis import Simulator

    loop = make_loop()
    sim = Simulator(loop.diagram)
    sim.Initialize()
    sim.AdvanceTo(0.01)
    n = sink_samples(loop, sim.get_context())
    assert n > 0 and clear_logs(loop, sim.get_mutable_context()) == n and sink_samples(loop, sim.get_context()) == 0


def test_long_run_helpers_on_synthetic_chunks():
    mk = lambda i, sig, nr, bad=False: ChunkStats(  # noqa: E731
        index=i, t_start=float(i), t_end=float(i + 1), controller_samples=10, plant_samples=10, max_norm_sigma=sig,
        max_norm_sigma_after_transient=sig, max_norm_ratio=nr, max_norm_q_err=0.1, max_abs_u=1.0, mean_rho=1.0,
        phase_end=2.0, t1_end=0.5, any_nonfinite=bad, log_mb=1.0, rss_mb=100.0, rss_peak_mb=100.0,
        advance_wall_s=1.0, wall_s=1.0, cpu_s=1.0)
    run = LongRun(chunks=[mk(0, math.nan, 0.2), mk(1, 0.3, 0.5), mk(2, 0.1, 0.4)], t_end=3.0, failure=None,
                  wall_time_s=3.0, x_end=np.zeros(14), duration=3.0)
    assert run.max_of("max_norm_sigma") == 0.3 and run.max_of("max_norm_ratio") == 0.5 and run.completed()
    assert not LongRun(chunks=[], t_end=2.0, failure=None, wall_time_s=0, x_end=None, duration=3.0).completed()
