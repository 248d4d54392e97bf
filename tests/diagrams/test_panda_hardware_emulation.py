"""panda-hardware-emulation (§5.6): short checks of the filter and the effort clamp; A4 (slow)."""

import dataclasses

import numpy as np
import pytest

from dnnism_drake.diagrams import panda_hardware_emulation as H
from dnnism_drake.experiments import Results
from dnnism_drake.plants.panda import TAU_MAX


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hw")
    cfg = dataclasses.replace(H.PandaHardwareEmulationConfig(), duration=1.5)
    return cfg, H.run(cfg, Results(out), progress=False), out


def test_controller_is_the_section_5_6_one():
    c = H.hardware_controller_config()
    assert c.period == pytest.approx(1 / 800)
    assert c.phi.hidden == [16, 16] and c.psi.hidden == [16] * 5
    assert (c.phi.learning_rate, c.psi.learning_rate) == (50.0, 250.0)
    assert (c.nominal.kp, c.nominal.kd) == (1.0, 1.0)
    assert (c.gain.rho1, c.gain.rho2) == (1.5, 0.75)
    assert c.switching.filtered and c.switching.mu == 0.01


def test_no_divergence_and_sigma_starts_at_zero(short_run):
    """sigma(t0) = 0 exactly (w(t0) = C x(t0), (5.20)), although the run starts off the
    reference: q(0) = q*(0) but q̇(0) = 0 != q̇*(0), so the conventional C (x - x*) is not 0."""
    _, m, out = short_run
    assert m["diverged"] is False and m["diverged_unfiltered"] is False
    for name in ("filtered", "unfiltered"):
        z = np.load(out / f"{name}.npz")
        t, sig = z["t"], z["sigma"]
        assert sig.shape[1] == 7 and t[0] == 0.0 and z["t_x"][0] == 0.0
        x0, x_ref0 = z["x"][0], np.concatenate([z["q_ref"][0], z["qd_ref"][0]])
        sigma0_t0 = (x0[:7] - x_ref0[:7]) + (x0[7:] - x_ref0[7:])          # C1 = C2 = I
        assert np.linalg.norm(sigma0_t0) > 1.0, sigma0_t0                  # off the reference at t0
        assert np.all(sig[0] == 0.0), sig[0]                               # yet sigma(t0) = 0
        assert t[1] == pytest.approx(1 / 800) and np.linalg.norm(sig[1]) != 0.0   # and it evolves


def test_the_filter_bounds_the_torque_rate(short_run):
    """The average control (5.67)-(5.68) turns the ±ρ flips of u_r into a continuous u:
    its largest sample-to-sample rate is well below the unfiltered law's."""
    _, m, _ = short_run
    assert m["max_abs_du_dt"] < 0.5 * m["max_abs_du_dt_unfiltered"], (m["max_abs_du_dt"], m["max_abs_du_dt_unfiltered"])


def test_replay_of_the_filtered_run_is_written(short_run):
    cfg, _, out = short_run
    assert cfg.replay is True
    text = (out / "replay.html").read_text(encoding="utf-8")
    assert text.lstrip().startswith("<!DOCTYPE html>") and "MeshCat.Viewer" in text
    assert "<script src=" not in text and len(text) > 1_000_000   # viewer, meshes and animation inline
    assert not list(out.glob("replay_*.html"))                     # the unfiltered run is not recorded


def test_the_plant_applies_at_most_the_effort_limits(short_run):
    cfg, m, out = short_run
    assert cfg.panda.effort_limits
    assert m["max_abs_tau_applied"] <= float(np.max(TAU_MAX)) + 1e-9


@pytest.mark.slow
def test_a4_full_length(tmp_path):
    """A4 (spec-ch5 §4.2): tracking within 1e-2 rad on [40, 60] s; the filtered run's σ RMS
    is not above the unfiltered one and <= 5e-2."""
    m = H.run(H.PandaHardwareEmulationConfig(), Results(tmp_path), progress=False)
    assert m["diverged"] is False and m["diverged_unfiltered"] is False
    assert m["max_norm_q_err_40_60"] <= 1e-2, m["max_norm_q_err_40_60"]
    assert m["rms_norm_sigma_40_60"] <= m["rms_norm_sigma_40_60_unfiltered"], (
        m["rms_norm_sigma_40_60"], m["rms_norm_sigma_40_60_unfiltered"])
    assert m["rms_norm_sigma_40_60"] <= 5e-2
