"""panda-learning-study: learning against the truth vs the length of phase 1 (short runs by default)."""

import dataclasses
import json

import pytest

from dnnism_drake.diagrams import panda_learning_study as S
from dnnism_drake.errors import ConfigError
from dnnism_drake.experiments import Results


@pytest.fixture(scope="module")
def short_study(tmp_path_factory):
    """1.5 s runs: frozen, the panda-dnn-ism supervisor (T_arm = 0.5 s), no freeze; figures on [1, 1.5] s."""
    out = tmp_path_factory.mktemp("learning_study")
    cfg = dataclasses.replace(S.PandaLearningStudyConfig(), duration=1.5, t_arm=[0.5], window=[1.0, 1.5])
    results = Results(out)
    m = S.run(cfg, results, progress=False)
    results.save_metrics(m)
    return cfg, m, out


def test_settings_change_only_the_phase_1_length():
    cfg = S.PandaLearningStudyConfig()
    settings = dict(S.study_settings(cfg))
    assert list(settings) == ["frozen", "arm_0.5", "arm_2.5", "arm_7.5", "no_freeze"]
    assert settings["arm_0.5"] == cfg.controller                    # panda-dnn-ism's own controller
    assert settings["frozen"].adapt_weights is False and settings["frozen"].supervisor.t_arm == 0.0
    assert settings["no_freeze"].supervisor.enabled is False
    for name, c in settings.items():
        same = dataclasses.replace(c, supervisor=cfg.controller.supervisor, adapt_weights=True)
        assert same == cfg.controller, name


def test_phase_1_lengths_and_the_log_timing(short_study):
    cfg, m, _ = short_study
    rows = {r["run"]: r for r in m["table"]}
    assert [r["run"] for r in m["table"]] == ["frozen", "arm_0.5", "no_freeze"]
    assert rows["frozen"]["phase1_length"] == 0.0 and rows["no_freeze"]["t1"] is None
    assert rows["no_freeze"]["phase1_length"] == pytest.approx(cfg.duration)
    sup = cfg.controller.supervisor
    assert max(sup.t_arm, sup.t_dwell) - 1e-9 <= rows["arm_0.5"]["t1"] < cfg.duration   # dwell may start before arming
    for r in rows.values():
        assert r["identity_residual"] < 1e-12 and r["diverged"] is False


def test_longer_learning_lowers_the_model_error_and_the_gain(short_study):
    """Measured against the truth: the longer the weights adapt, the smaller r* (and ρ). On
    [1, 1.5] s the tracking error is the nominal poles' decay from the start at rest, which
    the sliding mode enforces whatever the model: the same in all three runs (the model's
    share, ~1e-4 rad, shows only after 5 s: see the slow test)."""
    _, m, _ = short_study
    r = {row["run"]: row for row in m["table"]}
    assert r["no_freeze"]["rms_model_err"] < r["arm_0.5"]["rms_model_err"] < r["frozen"]["rms_model_err"]
    assert r["arm_0.5"]["rel_err_B"] < r["frozen"]["rel_err_B"]
    assert r["arm_0.5"]["mean_rho"] < r["frozen"]["mean_rho"]
    q = [row["rms_q_err"] for row in m["table"]]
    assert max(q) - min(q) < 1e-2 * min(q), q
    assert m["model_err_ratio_arm_0.5_over_frozen"] == pytest.approx(
        r["arm_0.5"]["rms_model_err"] / r["frozen"]["rms_model_err"])


def test_outputs_and_summary(short_study):
    _, m, out = short_study
    for name in ("learning_vs_phase1", "model_error_time"):
        assert (out / f"{name}.png").is_file()
    saved = json.loads((out / "metrics.json").read_text())
    assert [row["run"] for row in saved["table"]] == ["frozen", "arm_0.5", "no_freeze"]
    rows = S.summarize(m)
    assert len(rows) == 2 * len(m["table"]) and all(r["pass"] is None for r in rows)
    assert rows[0]["value"] == m["rms_model_err_frozen"]


def test_a_window_the_run_does_not_reach_is_null(tmp_path):
    cfg = dataclasses.replace(S.PandaLearningStudyConfig(), duration=0.3, t_arm=[], no_freeze=False,
                              window=[0.5, 1.0])
    m = S.run(cfg, Results(tmp_path), progress=False)
    assert m["rms_model_err_frozen"] is None and m["rms_q_err_frozen"] is None


def test_validation_names_the_field():
    base = S.PandaLearningStudyConfig()
    with pytest.raises(ConfigError, match="t_arm"):
        dataclasses.replace(base, t_arm=[1.0, -1.0]).validate()
    with pytest.raises(ConfigError, match="window"):
        dataclasses.replace(base, window=[3.0, 1.0]).validate()
    with pytest.raises(ConfigError, match="nothing to run"):
        dataclasses.replace(base, t_arm=[], frozen=False, no_freeze=False).validate()


@pytest.mark.slow
def test_full_length_study(tmp_path):
    """The default study (five 15 s runs): phase 1 of increasing length; learning for the
    whole run lowers the model error r* below the frozen weights' and below the default
    supervisor's (t1 ≈ 0.9 s), and with it the sliding-mode residual in the tracking error."""
    m = S.run(S.PandaLearningStudyConfig(), Results(tmp_path), progress=False)
    rows = {r["run"]: r for r in m["table"]}
    lengths = [r["phase1_length"] for r in m["table"]]
    assert lengths == sorted(lengths) and lengths[0] == 0.0 and lengths[-1] == pytest.approx(15.0)
    for r in rows.values():
        assert r["diverged"] is False and r["identity_residual"] < 1e-12
    assert rows["no_freeze"]["rms_model_err"] < rows["arm_0.5"]["rms_model_err"] < rows["frozen"]["rms_model_err"]
    assert rows["no_freeze"]["rel_err_B"] < rows["frozen"]["rel_err_B"]
    assert rows["no_freeze"]["rms_q_err"] < rows["frozen"]["rms_q_err"]
