"""The world-model study end to end at a smoke size, and the observation cost against Gymnasium."""

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch

pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

from experiments import world_model as wm  # noqa: E402
from torch_lpmppi.models.mujoco import gym_make  # noqa: E402
from torch_lpmppi.models.obs_costs import ForwardProgressCost  # noqa: E402


def test_forward_progress_cost_gives_env_step_rewards_and_telescopes():
    env = gym_make("HalfCheetah-v5", exclude_current_positions_from_observation=False)
    cost = ForwardProgressCost.from_env(env)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    seq, A, R = [obs], [], []
    for _ in range(25):
        # beyond the box too: env.step's control cost reads the action as given
        a = rng.uniform(-1.5, 1.5, 6)
        obs, r, *_ = env.step(a)
        seq.append(obs), A.append(a), R.append(r)
    env.close()
    obs_t, A = torch.tensor(np.array(seq)), torch.tensor(np.array(A))
    np.testing.assert_allclose(
        cost.rewards(obs_t[:-1], A, obs_t[1:]).numpy(), R, rtol=1e-9, atol=1e-12
    )
    # the step form's sum is minus the return, up to forward_reward_weight * x_0 / dt
    J = cost.running_cost(obs_t[:-1], A).sum() + cost.terminal_cost(obs_t[-1:])[0]
    np.testing.assert_allclose(float(J), -sum(R) - float(obs_t[0, 0]) / env.unwrapped.dt, rtol=1e-9)


def test_forward_progress_cost_refuses_what_it_cannot_model():
    env = gym_make("HalfCheetah-v5")
    with pytest.raises(ValueError, match="exclude_current_positions_from_observation=False"):
        ForwardProgressCost.from_env(env)
    env.close()
    env = gym_make("Hopper-v5", exclude_current_positions_from_observation=False)
    with pytest.raises(ValueError, match="Hopper-v5 has health"):
        ForwardProgressCost.from_env(env)
    env.close()
    with pytest.raises(ValueError, match="dt"):
        ForwardProgressCost(dt=0.0)


def test_relative_drops_are_ratios_of_means_with_a_paired_bootstrap():
    ex = {"MPPI": np.array([10.0, 20, 30, 40]), "LP-MPPI": np.array([12.0, 18, 33, 41])}
    le = {"MPPI": np.array([5.0, 12, 20, 30]), "LP-MPPI": np.array([8.0, 15, 29, 30])}
    d = wm.relative_drops(ex, le, n_boot=2000)
    for m in ex:
        value, lo, hi = d[m]
        assert value == pytest.approx(1 - le[m].mean() / ex[m].mean())
        assert lo <= value <= hi
    assert d["difference"][0] == pytest.approx(d["MPPI"][0] - d["LP-MPPI"][0])
    same = wm.relative_drops(
        {"MPPI": ex["MPPI"], "LP-MPPI": ex["MPPI"]},
        {"MPPI": le["MPPI"], "LP-MPPI": le["MPPI"]},
        n_boot=500,
    )
    assert same["difference"] == (0.0, 0.0, 0.0)  # paired: the same resamples for every arm
    with pytest.raises(ValueError, match="same seeds"):
        wm.relative_drops(ex, {"MPPI": le["MPPI"][:3], "LP-MPPI": le["LP-MPPI"]})


def test_the_whole_study_runs_resumes_and_reports_at_a_smoke_size(tmp_path):
    values = dict(
        wm.PRESETS["smoke"],
        data_steps=20,
        eval_steps=12,
        horizon=3,
        num_samples=4,
        random_episodes=2,
        exact_episodes=1,
        rounds=1,
        round_episodes=1,
    )
    cfg = wm.WorldModelConfig(**values)
    out, work = tmp_path / "out", tmp_path / "work"
    wm.run_study(cfg, out, work, progress=False)
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    arms = {(r["model"], r["method"], int(r["seed"])) for r in rows}
    assert arms == {
        (m, meth, s) for m in wm.MODELS for meth in wm.METHODS for s in range(cfg.eval_seeds)
    }
    assert all(int(r["steps"]) == cfg.eval_steps for r in rows)
    for r in rows:  # env.step's return is forward progress / dt minus the control cost
        progress = float(r["distance"]) / 0.05 - float(r["ctrl_cost"])
        assert float(r["return"]) == pytest.approx(progress, rel=1e-6, abs=1e-6)
    # the summary is the raw table's means; the figure and the page exist
    summary = list(csv.DictReader(open(out / "summary.csv")))
    for s in summary:
        ret = [
            float(r["return"])
            for r in rows
            if (r["model"], r["method"]) == (s["model"], s["method"])
        ]
        mssd = [
            float(r["mssd"]) for r in rows if (r["model"], r["method"]) == (s["model"], s["method"])
        ]
        assert float(s["return_mean"]) == pytest.approx(np.mean(ret))
        assert float(s["mssd_mean"]) == pytest.approx(np.mean(mssd))
    page = (out / "world_model.md").read_text()
    assert "relative drop" in page and "**Answer.**" in page
    assert (out / "world_model.png").stat().st_size > 10_000
    training = list(csv.DictReader(open(out / "training.csv")))
    assert {int(r["round"]) for r in training} == {0, 1}
    conf = json.loads((out / "study.json").read_text())
    assert conf["config"] == dataclasses.asdict(cfg)
    assert conf["defaults_differ"]["num_samples"] == 4
    # the data episodes hold what the model was trained on: random, exact-planner, learned-planner
    data = wm._load_episodes(work / "data_round1.npz")
    assert len(data) == cfg.random_episodes + 2 * cfg.exact_episodes + 2 * cfg.round_episodes
    # a rerun resumes: nothing is redone
    mtime = (work / "model_round1.pt").stat().st_mtime
    wm.run_study(cfg, out, work, progress=False)
    assert len(list(csv.DictReader(open(out / "episodes.csv")))) == len(rows)
    assert (work / "model_round1.pt").stat().st_mtime == mtime
    # report alone reproduces the summary from the raw data
    before = (out / "summary.csv").read_text()
    (out / "summary.csv").unlink()
    wm.report(out)
    assert (out / "summary.csv").read_text() == before
    with pytest.raises(ValueError, match="another config"):
        wm.run_study(dataclasses.replace(cfg, horizon=4), out, work, progress=False)
    with pytest.raises(ValueError, match="other settings"):
        wm.run_study(dataclasses.replace(cfg, horizon=4), tmp_path / "out2", work, progress=False)


def test_bad_configs_are_named():
    with pytest.raises(ValueError, match="horizon"):
        wm.WorldModelConfig(horizon=1).validate()
    with pytest.raises(ValueError, match="ts_mode"):
        wm.WorldModelConfig(ts_mode="ts2").validate()
    with pytest.raises(ValueError, match="random_episodes"):
        wm.WorldModelConfig(random_episodes=0, exact_episodes=0).validate()


def test_the_committed_results_render_to_the_committed_tables(tmp_path):
    """docs/results/world_model (and its variants) come out of ``report`` as committed."""
    import shutil
    from pathlib import Path

    committed = Path(__file__).resolve().parents[1] / "docs" / "results" / "world_model"
    copy = tmp_path / "world_model"
    shutil.copytree(committed, copy)
    derived = ("summary.csv", "world_model.md", "README.md")
    for folder in [copy, *[p for p in copy.iterdir() if p.is_dir()]]:
        for name in derived + ("world_model.png",):
            (folder / name).unlink()
    wm.report(copy)
    for folder in [committed, *[p for p in committed.iterdir() if p.is_dir()]]:
        rel = folder.relative_to(committed)
        for name in derived:
            assert (copy / rel / name).read_text() == (folder / name).read_text(), rel / name
        assert (copy / rel / "world_model.png").exists()
