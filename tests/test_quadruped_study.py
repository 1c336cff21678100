"""The quadruped study's smoke preset end to end (engine, storage, resume, report) and its config checks."""

import json
import os

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("optuna")

from torch_lpmppi.models import quadruped as Q  # noqa: E402

try:
    Q.robot_model_dir()
except ImportError as exc:  # pragma: no cover - setup installs the wheel
    pytest.skip(str(exc), allow_module_level=True)

from experiments.runner import make_config, run_study  # noqa: E402


@pytest.mark.slow
def test_quadruped_smoke_end_to_end_and_resume(tmp_path):
    out, df = run_study("quadruped", "smoke", out=str(tmp_path), progress=False)
    cfg = make_config("quadruped", "smoke")
    assert len(df) == len(cfg.grid_keys()) == 6
    assert set(df.robot) == {"go2", "aliengo"}
    assert set(df.variant) >= {"Dial-MPC", "Colored Dial-MPC", "LP-Dial-MPC 3 Hz / 2", "LP-Dial-MPC 4 Hz / 2"}
    assert np.isfinite(df.mean_reward).all() and (df.mean_reward < 0).all()  # every term is a penalty
    params = {json.loads(p).get("cutoff_hz") for p in df[df.method == "LP-Dial-MPC"].params}
    assert params == {3.0, 4.0}
    tuned = json.loads(df[(df.robot == "go2") & (df.method == "Dial-MPC")].params.iloc[0])
    assert set(tuned) == {"sigma", "num_nodes"}
    traces = np.load(os.path.join(out, "traces.npz"))
    assert traces["go2|Dial-MPC|0|feet_z"].shape == (cfg.episode_steps, 4)
    # resume: nothing is redone (same trials)
    _, again = run_study("quadruped", "smoke", out=str(tmp_path), progress=False)
    assert list(again.trial) == list(df.trial)
    from experiments.report import render_report

    files = render_report(out, str(tmp_path / "report"))
    names = {os.path.basename(f) for f in files}
    assert {"quadruped.md", "quadruped_box.png", "quadruped_gait.png"} <= names
    md = open(tmp_path / "report" / "quadruped.md").read()
    assert "Unitree Go2" in md and "stand-in for the MAB Silver Badger" in md


@pytest.mark.parametrize("override,match", [
    (dict(robots=["badger"]), "robots must be"),
    (dict(methods=["MPPI"]), "methods must be"),
    (dict(lp_cutoffs={"go2": [30.0], "aliengo": [3.0]}), r"lp_cutoffs\['go2'\]"),
    (dict(num_samples=1), "num_samples"),
])
def test_bad_quadruped_config(override, match):
    with pytest.raises(ValueError, match=match):
        make_config("quadruped", "smoke", overrides=override)


def test_paper_budget_is_stated():
    b = make_config("quadruped", "paper").budget()
    assert b["evaluation_episodes"] == 2 * 11 * 10
    assert b["tuning_episodes"] == 2 * 2 * 30


def test_a_changed_task_gets_new_study_names(monkeypatch):
    """Regression: the Aliengo's gains changed (kp 80 -> 150) while its study names stayed the
    same, so a resumed storage would have mixed trials of two tasks."""
    from dataclasses import replace

    from experiments.studies.quadruped import eval_study_name, tune_study_name

    cfg = make_config("quadruped", "smoke")
    before = tune_study_name(cfg, "aliengo", "Dial-MPC"), eval_study_name(cfg, "aliengo", "LP-Dial-MPC")
    go2 = tune_study_name(cfg, "go2", "Dial-MPC")
    monkeypatch.setitem(Q.TASKS, "aliengo", replace(Q.TASKS["aliengo"], kp=80.0))
    after = tune_study_name(cfg, "aliengo", "Dial-MPC"), eval_study_name(cfg, "aliengo", "LP-Dial-MPC")
    assert before[0] != after[0] and before[1] != after[1]
    assert tune_study_name(cfg, "go2", "Dial-MPC") == go2
    monkeypatch.setitem(Q.TASKS, "aliengo", replace(Q.TASKS["aliengo"], kp=80.0, description="other words"))
    assert tune_study_name(cfg, "aliengo", "Dial-MPC") == after[0]  # the description is not the task
