"""The task registry agrees with the models: what ``list`` shows can be built and run, what the
MuJoCo model does not support is refused before anything is written."""

import numpy as np
import pytest
import torch

from experiments.tasks import TASKS, get_task, make_task

pytest.importorskip("optuna")


def test_registry_lists_exactly_the_supported_mujoco_envs():
    from torch_lpmppi.models.mujoco import SUPPORTED_ENVS

    assert {t.name for t in TASKS.values() if t.kind == "mujoco"} == set(SUPPORTED_ENVS)
    assert {"Pendulum-torch", "car", "arm"} <= set(TASKS)


@pytest.mark.parametrize("name", [t.name for t in TASKS.values() if t.kind == "mujoco"])
def test_every_listed_mujoco_task_builds_with_the_registry_dt_and_steps(name):
    pytest.importorskip("mujoco")
    task = make_task(name)
    try:
        assert task.dt == pytest.approx(get_task(name).dt, rel=1e-12)
        env = task.model.make_env()
        assert env.unwrapped.dt == pytest.approx(get_task(name).dt, rel=1e-12)
        assert env.spec.max_episode_steps == get_task(name).max_steps
        env.close()
        state = task.reset(1, 0)
        state, r, done, info = task.step(state, torch.zeros(1, task.nu, dtype=torch.float64))
        assert state.shape == (1, task.model.nstate) and np.isfinite(r).all() and done.shape == (1,)
    finally:
        task.close()


@pytest.mark.parametrize("name", ["Pendulum-torch", "car", "arm"])
def test_torch_tasks_build_and_step_in_batches(name):
    if name == "arm":
        pytest.importorskip("pytorch_kinematics")
    task = make_task(name)
    assert task.dt == pytest.approx(get_task(name).dt) and task.batched
    state = task.reset(3, 0)
    u = torch.zeros(3, task.nu)
    state, r, done, info = task.step(state, u)
    assert r.shape == (3,) and done.shape == (3,) and all(v.shape == (3,) for v in info.values())


@pytest.mark.parametrize("env", ["InvertedPendulum-v5", "InvertedDoublePendulum-v5", "CartPole-v1"])
def test_unsupported_env_is_refused_before_anything_is_written(tmp_path, env):
    from experiments.cli import main
    from experiments.runner import run_study

    out = tmp_path / "out"
    with pytest.raises(ValueError, match=f"unknown env '{env}'"):
        run_study("gym", "smoke", envs=[env], out=str(out), progress=False)
    assert main(["run", "gym", "--env", env, "--out", str(out), "--no-progress"]) == 2
    assert main(["run", "overhead", "--env", env, "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()  # no config.json, no optuna.db


def test_list_shows_only_registered_tasks(capsys):
    from experiments.cli import main

    assert main(["list"]) == 0
    listed = [
        line.split()[1].rstrip(":")
        for line in capsys.readouterr().out.splitlines()
        if line.startswith("env ")
    ]
    assert listed == list(TASKS) and "InvertedPendulum-v5" not in listed
