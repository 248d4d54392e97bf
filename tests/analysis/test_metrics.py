"""Figures of merit as pure functions of logs (dnnism_drake.analysis.metrics)."""

import math

import numpy as np
import pytest

from dnnism_drake.analysis import metrics as M


def test_window_is_closed_and_time_major():
    t = np.linspace(0, 10, 101)
    y = np.stack([t, -t], axis=1)
    tw, yw = M.window(t, y, 2.0, 3.0)
    assert tw[0] == pytest.approx(2.0) and tw[-1] == pytest.approx(3.0) and yw.shape == (11, 2)
    tw, yw = M.window(t, y.T, 2.0, 3.0)  # a Drake (k, N) log is accepted too
    assert yw.shape == (11, 2)
    tw, yw = M.window(t, t, 20.0, 30.0)
    assert tw.size == 0 and yw.size == 0
    with pytest.raises(ValueError):
        M.window(t, np.ones(5), 0, 1)
    assert M.clip_window(6.0, 20.0, 7.0) == (6.0, 7.0)
    assert M.clip_window(-1.0, 2.0, 7.0) == (0.0, 2.0)


def test_max_rms_mean_on_known_signals():
    t = np.linspace(0, 2 * np.pi, 200_001)
    s = np.sin(t)
    assert M.max_abs_in_window(t, s, 0, 2 * np.pi) == pytest.approx(1.0, abs=1e-9)
    assert M.max_abs_in_window(t, s, 0, np.pi / 6) == pytest.approx(0.5, abs=1e-4)
    assert M.rms_norm_in_window(t, s, 0, 2 * np.pi) == pytest.approx(1 / np.sqrt(2), rel=1e-4)
    assert M.mean_in_window(t, s, 0, 2 * np.pi) == pytest.approx(0.0, abs=1e-5)
    v = np.stack([np.cos(t), np.sin(t)], axis=1) * 3.0
    assert M.max_norm_in_window(t, v, 0, 1) == pytest.approx(3.0)
    assert M.rms_norm_in_window(t, v, 0, 1) == pytest.approx(3.0)
    assert M.max_abs_in_window(t, v, 0, 2 * np.pi) == pytest.approx(3.0, rel=1e-9)
    np.testing.assert_allclose(M.mean_in_window(t, v, 0, 2 * np.pi), [0, 0], atol=1e-4)
    for f in (M.max_abs_in_window, M.max_norm_in_window, M.rms_norm_in_window, M.mean_in_window):
        assert math.isnan(f(t, s, 10.0, 11.0))  # empty window -> NaN
    assert np.all(np.isnan(M.mean_in_window(t, v, 10.0, 11.0)))


def test_first_time_with_and_without_dwell():
    t = np.arange(0, 10.0001, 0.1)
    cond = ((t > 1.0) & (t < 1.5)) | (t > 4.0)
    assert M.first_time(t, cond) == pytest.approx(1.1)
    assert M.first_time(t, cond, hold=1.0) == pytest.approx(4.1)
    assert M.first_time(t, cond, t_min=2.0) == pytest.approx(4.1)
    assert math.isnan(M.first_time(t, cond, hold=100.0))
    assert math.isnan(M.first_time(t, np.zeros_like(t, dtype=bool)))
    with pytest.raises(ValueError):
        M.first_time(t, cond[:-1])


def test_settling_time_and_fraction():
    t = np.linspace(0, 10, 1001)
    y = np.exp(-t)
    ts = M.settling_time(t, y, 0.0, 0.01)
    assert ts == pytest.approx(np.log(100), abs=0.011)
    assert math.isnan(M.settling_time(t, 1 + 0 * t, 0.0, 0.5))
    assert M.fraction_in_window(t, y < 0.5, 0, 10) == pytest.approx(1 - np.log(2) / 10, abs=2e-3)


def test_chattering_index_of_a_relay_and_of_a_ramp():
    Ts, rho = 1e-3, 0.5
    t = np.arange(0, 1 + Ts / 2, Ts)
    relay = rho * (-1.0) ** np.arange(t.size)
    assert M.chattering_index(t, relay) == pytest.approx(2 * rho / Ts, rel=1e-9)  # 2ρ/Ts
    assert M.switching_rate(t, relay) == pytest.approx(1 / Ts, rel=1e-9)
    ramp = 3.0 * t
    assert M.chattering_index(t, ramp) == pytest.approx(3.0)  # mean |u̇|
    assert M.switching_rate(t, ramp) == 0.0
    assert M.total_variation(np.stack([ramp, -2 * ramp], axis=1)) == pytest.approx(9.0)
    assert M.chattering_index(t, relay, 0.5, 0.5) != M.chattering_index(t, relay, 0.5, 0.5)  # NaN: one sample


def test_reported_in_window_is_none_outside_the_run_and_for_nan():
    import math

    from dnnism_drake.analysis import metrics as M

    t = np.linspace(0.0, 10.0, 101)
    y = np.sin(t)
    assert M.reported_in_window(M.max_abs_in_window, t, y, 2.0, 5.0, t_end=10.0) == \
        M.max_abs_in_window(t, y, 2.0, 5.0)
    assert M.reported_in_window(M.max_abs_in_window, t, y, 2.0, 15.0, t_end=10.0) is None
    assert M.reported_in_window(M.max_abs_in_window, t, y, 8.0, None, t_end=10.0) == \
        M.max_abs_in_window(t, y, 8.0, 10.0)
    assert M.reported_in_window(lambda *a: math.nan, t, y, 0.0, 1.0, t_end=10.0) is None
    np.testing.assert_allclose(M.row_norms(np.array([[3.0, 4.0], [0.0, 0.0]])), [5.0, 0.0])


def test_true_intervals_are_the_maximal_runs():
    from dnnism_drake.analysis.metrics import true_intervals

    t = np.arange(8.0) * 0.5
    got = true_intervals(t, [0, 1, 1, 0, 1, 0, 0, 1])
    assert got[:2] == [(0.5, 1.5), (2.0, 2.5)] and got[2][0] == 3.5 and math.isnan(got[2][1])
    got = true_intervals(t, [1] * 8)
    assert len(got) == 1 and got[0][0] == 0.0 and math.isnan(got[0][1])
    assert true_intervals(t, [0] * 8) == []
    with pytest.raises(ValueError, match="true_intervals"):
        true_intervals(t, [1, 0])
