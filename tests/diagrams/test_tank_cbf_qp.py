"""``tank-cbf-qp`` (§6.3.4, scheme C): the full 1.5 s run of both xi readings (a few seconds),
R6-R9 of spec-ch6 §7 on every sample, the P17(c) finding for the literal reading, the
switching-law wiring, config round-trip and errors."""

import dataclasses

import numpy as np
import pytest

from dnnism_drake.diagrams import tank_cbf_qp as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config

R_QP = 0.45 / 1.05          # R9: (U_r - rho1)/(1 + rho2)
EPS = 0.05
CENTER, R_HAT, P = np.array([0.375, 0.375]), 0.275, 4


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The default experiment (1.5 s, both readings) with every sample saved."""
    out = tmp_path_factory.mktemp("tank_cbf_qp")
    cfg = dataclasses.replace(D.TankCbfQpConfig(), save_every=1)
    metrics = D.run(cfg, Results(out), progress=False)
    series = {s: dict(np.load(out / f"timeseries{s}.npz")) for s in ("", D.SUFFIX_LITERAL)}
    return cfg, metrics, series, out


def test_metrics_keys_and_files(full):
    cfg, m, _, out = full
    for k in D.KEYS:
        assert k in m and f"{k}{D.SUFFIX_LITERAL}" in m
    assert m["eps_sigma"] == EPS and m["steps"] == m[f"steps{D.SUFFIX_LITERAL}"] == 3000
    assert (m["xi_gain"], m["alpha_gain"]) == (100.0, 9.0)                  # unsuffixed = alternative
    assert (m[f"xi_gain{D.SUFFIX_LITERAL}"], m[f"alpha_gain{D.SUFFIX_LITERAL}"]) == (0.01, 1.0)
    for s in ("", D.SUFFIX_LITERAL):
        for fig in ("fig6_8", "fig6_9", "fig6_10"):
            assert (out / f"{fig}{s}.png").exists()


@pytest.mark.parametrize("suffix", ["", D.SUFFIX_LITERAL])
def test_input_sets_and_blf_bound_at_every_sample(full, suffix):
    """R7 (||u|| <= U_r = 0.5, ||u_qp|| <= U~_r = 0.428571), R8 (||sigma|| < eps_sigma), no fallback."""
    _, m, series, _ = full
    r = series[suffix]
    assert r["t"].size == 3000 and r["t"][-1] == pytest.approx(1.5 - 5e-4)
    assert np.linalg.norm(r["u"], axis=1).max() <= 0.5 + 1e-12
    assert np.linalg.norm(r["u_qp"], axis=1).max() <= R_QP + 1e-12
    assert np.linalg.norm(r["sigma"], axis=1).max() < EPS
    assert r["blf_violations"][-1, 0] == 0
    assert m[f"qp_failures{suffix}"] == 0 and np.all(r["status"] == 0)


@pytest.mark.parametrize("suffix", ["", D.SUFFIX_LITERAL])
def test_state_stays_in_the_robust_barrier_set(full, suffix):
    """Thm 6.4: th^(x(t_k)) >= 0 at every sample (measured: no sampled-data violation), hence x
    in the smooth set (radius 0.325) and in the box X_a = [0.05, 0.7]^2."""
    _, m, series, _ = full
    x = series[suffix]["x"]
    th = R_HAT ** P - np.sum((x - CENTER) ** P, axis=1)
    assert th.min() >= 0.0
    assert m[f"min_barrier{suffix}"] == pytest.approx(th.min(), abs=1e-15)
    assert np.all((x >= 0.05) & (x <= 0.7)) and m[f"max_box_violation{suffix}"] == 0.0


@pytest.mark.parametrize("suffix", ["", D.SUFFIX_LITERAL])
def test_switching_law_acts_around_the_qp_nominal(full, suffix):
    """u = u_qp - rho sigma/||sigma|| with rho = 0.05 + 0.05 ||u_qp|| (6.40), Thm 6.3."""
    _, _, series, _ = full
    r = series[suffix]
    s = np.linalg.norm(r["sigma"], axis=1)
    k = s > 0
    rho = 0.05 + 0.05 * np.linalg.norm(r["u_qp"], axis=1)
    ur = -(rho[k] / s[k])[:, None] * r["sigma"][k]
    np.testing.assert_allclose(r["u"][k] - r["u_qp"][k], ur, atol=1e-12)
    np.testing.assert_allclose(r["rho"][:, 0], rho, atol=1e-12)


def test_alternative_reading_reproduces_the_three_phases(full):
    """R6 with xi(V) = 100 V, alpha = 9 th^: phase 1 stops at the boundary of X^_a near [0.65, 0.40];
    phase 2 at its bottom x2 = 0.375 - 0.275 = 0.10; phase 3 (x* = [0.185, 0.185] inside) reaches x*
    up to the CLF-slack offset (spec §7: ~0.013 in x2 with the exact model)."""
    _, m, _, _ = full
    x1 = np.array(m["x_end_phase1"])
    assert m["gap_to_boundary_end_phase1_m"] <= 0.01 and m["phase1_reaches_boundary"]
    assert x1[0] > 0.63 and abs(x1[1] - 0.40) < 0.01
    assert m["x2_end_phase2"] == pytest.approx(0.10, abs=0.01)
    np.testing.assert_allclose(m["x_end_phase3"], [0.185, 0.185], atol=0.015)


def test_literal_reading_stays_short_of_the_boundary(full):
    """P17(c): xi(V) = 0.01 V asks for almost no effort (||u_qp|| ~ 1e-2); the levels drift and
    do not reach the boundary of X^_a in phase 1 nor its bottom in phase 2."""
    _, m, _, _ = full
    s = D.SUFFIX_LITERAL
    assert m[f"gap_to_boundary_end_phase1_m{s}"] > 0.1 and m[f"phase1_reaches_boundary{s}"] is False
    assert m[f"x2_end_phase2{s}"] > 0.15
    assert m[f"max_norm_u_qp{s}"] < 0.1 * R_QP


def test_short_run_without_the_literal_reading(tmp_path):
    """0.2 s (inside phase 1), run_literal off: no literal keys, phase-end metrics None; x1 rises."""
    cfg = dataclasses.replace(D.TankCbfQpConfig(), duration=0.2, run_literal=False)
    m = D.run(cfg, Results(tmp_path), progress=False)
    assert f"max_norm_u{D.SUFFIX_LITERAL}" not in m
    assert m["x_end_phase1"] is None and m["x2_end_phase2"] is None and m["x_end_phase3"] is None
    assert m["steps"] == 400 and m["max_norm_u"] <= 0.5 + 1e-12
    r = np.load(tmp_path / "timeseries.npz")
    assert r["x"][-1, 0] > 0.6            # driven toward x1* = 0.8, stopped by the barrier (< 0.65)
    assert r["x"][:, 0].max() < 0.65


def test_config_round_trip_and_errors():
    cfg = D.TankCbfQpConfig()
    cfg.validate()
    back = load_config(D.TankCbfQpConfig, data=dump_config(cfg))
    assert back == cfg and back.qp.barrier.center == [0.375, 0.375]
    with pytest.raises(ConfigError, match="rho1"):
        load_config(D.TankCbfQpConfig, data="qp: {rho1: 0.1}\n")       # U~ must use the controller's rho
    with pytest.raises(ConfigError, match="p=3"):
        load_config(D.TankCbfQpConfig, data="qp_literal: {barrier: {p: 3}}\n")
    with pytest.raises(ConfigError, match="reference_values"):
        dataclasses.replace(cfg, reference_values=[[0.8, 0.4], [0.4], [0.1, 0.1]]).validate()
    with pytest.raises(ConfigError, match="sliding.f1"):
        dataclasses.replace(cfg, controller=dataclasses.replace(
            cfg.controller, sliding=dataclasses.replace(cfg.controller.sliding, f1="x2"))).validate()
