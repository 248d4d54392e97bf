"""``duffing-mpc-ism`` (§6.2.3, scheme B): config checks and a short closed-loop run."""

import dataclasses

import pytest

from dnnism_drake.diagrams import duffing_mpc_ism as D
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results, dump_config, load_config

KEYS = ("t_mpc", "max_abs_u", "x1_end_0_10", "max_x1_10_20", "x1_end_20_30", "mpc_solve_ms_median",
        "mpc_solve_ms_p99", "mpc_failures")


def test_config_round_trip_and_errors():
    cfg = D.DuffingMpcIsmConfig()
    cfg.validate()
    assert load_config(D.DuffingMpcIsmConfig, data=dump_config(cfg)) == cfg
    with pytest.raises(ConfigError, match="horizon"):
        load_config(D.DuffingMpcIsmConfig, data="mpc: {horizon: 0}\n").validate()
    with pytest.raises(ConfigError, match="selector_period"):
        dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, selector_period=1e-3)).validate()


def test_short_run_metrics(tmp_path):
    """0.5 s: the metrics keys of issue 8 are written, the MPC solves every 0.05 s without a
    failure, |u| stays inside U (10) and x1 moves toward x1* = 0.5 without leaving X."""
    cfg = dataclasses.replace(D.DuffingMpcIsmConfig(), duration=0.5, save_every=50)
    m = D.run(cfg, Results(tmp_path), progress=False)
    for k in KEYS:
        assert k in m
    assert m["mpc_failures"] == 0
    assert m["max_abs_u"] <= 10.0
    assert m["max_state_violation_after_t_mpc"] in (None, 0.0)
    assert 0.02 < m["x1_end_0_10"] < 0.5
    assert m["max_x1_10_20"] is None and m["x1_end_20_30"] is None
    assert m["mpc_solve_ms_median"] > 0 and m["steps"] == 5000
    assert (tmp_path / "fig6_5.png").exists() and (tmp_path / "fig6_6.png").exists()


@pytest.mark.slow
def test_full_run_r5_and_the_measured_r4(tmp_path):
    """30 s (§6.2.3): R5 holds (|u| <= 10, x in X after t_MPC, the x1 plateaus of spec-ch6 §7,
    no failed solve). R4 (delta = 1 from ~0.04 s on) does not reproduce with the printed gains
    (module notes): t_MPC is recorded, and the auxiliary law runs only on a minority of samples."""
    m = D.run(D.DuffingMpcIsmConfig(), Results(tmp_path), progress=False)
    assert m["mpc_failures"] == 0 and m["max_abs_u"] <= 10.0
    assert m["max_state_violation_after_t_mpc"] in (None, 0.0)
    assert abs(m["x1_end_0_10"] - 0.5) < 0.01
    assert 1.5 < m["max_x1_10_20"] <= 1.8
    assert abs(m["x1_end_20_30"] - 0.35) < 0.01
    assert m["fraction_delta_1"] > 0.7
    assert m["delta_zero_windows"] and m["delta_zero_windows"][0][0] > 0.1   # delta = 1 at first (P2)
