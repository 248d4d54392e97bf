"""panda-soak (issue 14): a few simulated seconds by default; the full hour is slow."""

import dataclasses
import math

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_soak as P
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results
from dnnism_drake.loops.long_run import ChunkStats, LongRun


@pytest.fixture(scope="module")
def short_soak(tmp_path_factory):
    """6 s in 1-s chunks; the RSS checkpoint and the timing windows at 2 s."""
    out = tmp_path_factory.mktemp("panda_soak")
    cfg = dataclasses.replace(P.PandaSoakConfig(), duration=6.0, chunk_s=1.0, checkpoint_s=2.0)
    return cfg, P.run(cfg, Results(out), progress=False), out


def test_short_soak_passes_every_item_and_writes_its_files(short_soak):
    cfg, m, out = short_soak
    assert m["acceptance"] == {"weights_in_balls": True, "sigma_bounded_after_transient": True,
                               "no_nonfinite": True, "memory_flat": True, "wall_per_minute_constant": True}
    assert m["completed"] and m["failure"] is None and m["t_end"] == 6.0 and m["chunks"] == 6
    assert m["controller_steps"] == 6000 and m["controller_period"] == 1e-3
    assert 0 < m["max_norm_ratio"] <= 1.0
    assert m["rss_checkpoint_t"] == 2.0 and m["rss_growth_mb"] == m["rss_peak_mb_60min"] - m["rss_peak_mb_10min"]
    assert m["timing_window_s"] == 2.0 and m["wall_ratio_last10_over_first10"] == pytest.approx(
        m["wall_per_sim_minute_last10_s"] / m["wall_per_sim_minute_first10_s"])
    data = np.load(out / "soak_chunks.npz")
    assert data["t_end"].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert np.nanmax(data["max_norm_sigma_after_transient"]) == m["max_norm_sigma_after_transient"]
    assert data["rss_peak_mb"][1] == m["rss_peak_mb_10min"]
    assert (out / "fig_soak.png").stat().st_size > 10_000 and "plot_error" not in m


def test_the_1khz_gains_are_the_per_sample_ones_of_section_5_5_2(short_soak):
    """Ts Γ of §5.5.2 (Γ_Φ = 50, Γ_Ψ = 250 at 1e-4 s) kept at 1e-3 s; ς scaled with Ts: phase 2
    starts after the arming and dwell (0.5 s + 0.5 s) within the first 2 s, as at 10 kHz."""
    cfg, m, _ = short_soak
    assert m["effective_learning_rates"] == pytest.approx([5.0, 25.0])
    assert [1e-3 * g for g in m["effective_learning_rates"]] == pytest.approx([1e-4 * 50.0, 1e-4 * 250.0])
    assert m["effective_varsigma"] == 1e-2
    assert m["t1"] is not None and 0.9 <= m["t1"] < 2.0
    # the practical band at 1 kHz: above §5.5.2's ς = 1e-3 (why ς is scaled), well below the bound
    assert 1e-3 < m["max_norm_sigma_after_transient"] < 0.1 * cfg.sigma_bound
    assert m["max_norm_q_err_after_first_chunk"] < 0.2


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_the_unchanged_section_5_5_2_controller_diverges_at_1khz(tmp_path):
    """Why ``learning_rate_scale`` exists: Γ of §5.5.2 at Ts = 1e-3 s and ς = 1e-3 (the
    controller unchanged) stops on a non-finite value within 4 s (measured: t = 3.6 s)."""
    cfg = dataclasses.replace(P.PandaSoakConfig(), duration=4.5, chunk_s=0.5, checkpoint_s=1.0,
                              learning_rate_scale=1.0, varsigma=0.0)
    m = P.run(cfg, Results(tmp_path), progress=False)
    assert m["effective_learning_rates"] == [50.0, 250.0] and m["effective_varsigma"] == 1e-3
    assert not m["completed"] and m["t_end"] < 4.5 and m["acceptance"]["no_nonfinite"] is False
    assert m["failure"].startswith("SimulationError: dnn_ism: non-finite") and "t = 3.6" in m["failure"], m["failure"]
    assert m["t1"] is None                                   # ς = 1e-3 is never reached at 1 kHz
    rows = {r["figure"].split(" (")[0]: r for r in P.summarize(m)}
    assert rows["non-finite values / early stop"]["pass"] is False


def _chunk(i, *, wall=1.0, rss=100.0, sigma=0.1, ratio=0.5, bad=False, span=60.0):
    return ChunkStats(index=i, t_start=i * span, t_end=(i + 1) * span, controller_samples=60000,
                      plant_samples=60000, max_norm_sigma=sigma, max_norm_sigma_after_transient=sigma,
                      max_norm_ratio=ratio, max_norm_q_err=0.01, max_abs_u=10.0, mean_rho=5.0, phase_end=2.0,
                      t1_end=0.9, any_nonfinite=bad, log_mb=80.0, rss_mb=rss, rss_peak_mb=rss,
                      advance_wall_s=wall, wall_s=wall, cpu_s=0.5 * wall)


def _run(chunks, failure=None):
    return LongRun(chunks=chunks, t_end=chunks[-1].t_end, failure=failure, wall_time_s=sum(c.wall_s for c in chunks),
                   x_end=np.zeros(14), duration=3600.0)


def test_soak_metrics_windows_and_verdicts_on_synthetic_chunks():
    """60 one-minute chunks: wall 2 s/min in the first ten minutes, 3 s/min in the last ten;
    RSS 200 MB at 10 min, 230 at the end."""
    cfg = P.PandaSoakConfig()
    chunks = [_chunk(i, wall=2.0 if i < 10 else (3.0 if i >= 50 else 9.0),
                     rss=150.0 if i < 9 else (200.0 if i < 59 else 230.0)) for i in range(60)]
    m = P.soak_metrics(_run(chunks), cfg)
    assert m["wall_per_sim_minute_first10_s"] == pytest.approx(2.0)
    assert m["wall_per_sim_minute_last10_s"] == pytest.approx(3.0)
    assert m["wall_ratio_last10_over_first10"] == pytest.approx(1.5)
    assert m["cpu_per_sim_minute_first10_s"] == pytest.approx(1.0) and m["cpu_ratio_last10_over_first10"] == \
        pytest.approx(1.5)
    assert m["rss_peak_mb_10min"] == 200.0 and m["rss_peak_mb_60min"] == 230.0 and m["rss_growth_mb"] == 30.0
    assert m["acceptance"] == {"weights_in_balls": True, "sigma_bounded_after_transient": True, "no_nonfinite": True,
                               "memory_flat": True, "wall_per_minute_constant": True}
    # each item can fail
    chunks[30] = _chunk(30, wall=9.0, rss=200.0, sigma=1.5, ratio=1.01, bad=True)
    chunks[59] = _chunk(59, wall=3.5, rss=260.0)
    m = P.soak_metrics(_run(chunks, failure="NonFinite: a NaN/inf in loggers['x_full'] at t = 1800 s"), cfg)
    assert m["acceptance"] == {"weights_in_balls": False, "sigma_bounded_after_transient": False,
                               "no_nonfinite": False, "memory_flat": False, "wall_per_minute_constant": False}
    rows = P.summarize(m)
    assert [r["pass"] for r in rows[:5]] == [False] * 5 and all(r["pass"] is None for r in rows[5:])
    assert rows[5]["value"] == pytest.approx(3.05 / 2.0)                     # the CPU-time ratio, reported


def test_a_run_shorter_than_the_checkpoint_reports_at_its_end():
    m = P.soak_metrics(_run([_chunk(0, rss=120.0, span=1.0), _chunk(1, rss=121.0, span=1.0)]), P.PandaSoakConfig())
    assert m["rss_peak_mb_10min"] == 121.0 and m["rss_growth_mb"] == 0.0 and m["rss_checkpoint_t"] == 2.0
    assert not m["completed"] and m["acceptance"]["no_nonfinite"] is False     # planned 3600 s


@pytest.mark.parametrize("field, value, needle", [
    ("chunk_s", 0.0015, "whole number of controller periods"),
    ("transient_s", 4000.0, "transient_s"),
    ("wall_ratio_limit", 0.9, "wall_ratio_limit"),
    ("learning_rate_scale", 0.0, "learning_rate_scale"),
    ("sigma_bound", math.nan, "sigma_bound"),
])
def test_bad_config_is_a_config_error_naming_the_field(field, value, needle):
    with pytest.raises(ConfigError, match=needle):
        dataclasses.replace(P.PandaSoakConfig(), **{field: value}).validate()


@pytest.mark.slow
def test_one_simulated_hour_meets_the_soak_acceptance(tmp_path):
    cfg = P.PandaSoakConfig()
    m = P.run(cfg, Results(tmp_path), progress=False)
    assert m["completed"] and m["t_end"] == 3600.0 and m["chunks"] == 60
    assert m["acceptance"] == {"weights_in_balls": True, "sigma_bounded_after_transient": True, "no_nonfinite": True,
                               "memory_flat": True, "wall_per_minute_constant": True}, m
    assert m["max_norm_ratio"] <= 1.0 and m["max_norm_sigma_after_transient"] <= cfg.sigma_bound
    assert m["rss_growth_mb"] <= cfg.rss_growth_limit_mb
    assert m["wall_ratio_last10_over_first10"] <= cfg.wall_ratio_limit
