"""dnn-timing (§5.4.1, Fig. 5.2): the two implementations compute the same update; A5 (slow)."""

import numpy as np
import pytest

from dnnism_drake.diagrams import dnn_timing as T
from dnnism_drake.experiments import Results


def test_width_equivalence_of_5_66():
    # L_s = (L/n)^(k-1) L with L = 18, k = 8, n = 15 gives the dissertation's 64
    cfg = T.DnnTimingConfig()
    ls = (cfg.deep_width / cfg.n_in) ** (cfg.deep_layers - 1) * cfg.deep_width
    assert round(ls) in (64, 65) and cfg.shallow_width == 64


@pytest.mark.parametrize("design", ["deep", "shallow"])
def test_explicit_and_backprop_updates_are_the_same_update(design):
    cfg = T.DnnTimingConfig()
    phi, psi = T.make_networks(cfg)[design]
    rng = np.random.default_rng(3)
    for net, gamma in ((phi, cfg.gamma_phi), (psi, cfg.gamma_psi)):
        th0 = net.init_params(rng, std=0.1)
        ex = T._Updater(net, th0, gamma, cfg.period, 5.0, explicit=True)
        bp = T._Updater(net, th0, gamma, cfg.period, 5.0, explicit=False)
        for _ in range(3):
            x = rng.normal(size=cfg.n_in)
            s = rng.normal(size=net.n_out)
            ex.step(x, s)
            bp.step(x, s)
        assert not np.allclose(ex.theta, th0)
        np.testing.assert_allclose(ex.theta, bp.theta, rtol=1e-10, atol=1e-13)


def test_short_run_writes_metrics_and_plot(tmp_path):
    cfg = T.DnnTimingConfig(duration=0.002, warmup=2)
    res = Results(tmp_path)
    m = T.run(cfg, res, progress=False)
    assert m["num_rounds"] == 20
    assert (tmp_path / "fig5_2_update_times.png").is_file()
    data = np.load(tmp_path / "update_times_us.npz")
    assert data["psi_deep_explicit"].shape == (20,)
    # the reported medians are those of the saved samples (the timings themselves are not
    # asserted: performance is measured by benchmarks/ and the slow A5 test)
    for design in ("deep", "shallow"):
        for method in ("explicit", "backprop"):
            key = f"{design}_{method}"
            per_round = sum(data[f"{net}_{key}"] for net in ("phi", "psi"))
            assert m[f"median_us_{key}"] == pytest.approx(float(np.median(per_round)), rel=1e-12), key


def test_bad_config_is_rejected():
    from dnnism_drake.errors import ConfigError

    with pytest.raises(ConfigError, match="deep_layers"):
        T.DnnTimingConfig(deep_layers=0).validate()
    with pytest.raises(ConfigError, match="timed updates"):
        T.DnnTimingConfig(duration=1e-6).validate()


@pytest.mark.slow
def test_a5_deep_median_below_shallow_median_explicit(tmp_path):
    """A5: with the explicit-Λ update the deep 8x18 median is below the shallow 1x64 one."""
    m = T.run(T.DnnTimingConfig(), Results(tmp_path), progress=False)
    assert m["median_us_deep_explicit"] < m["median_us_shallow_explicit"], m
