"""The one episode runner: bookkeeping against the environment or a step-by-step loop, batching,
termination, length guards of the smoothness metrics, and planning that beats doing nothing."""

import math

import numpy as np
import pytest
import torch

import torch_lpmppi as lp
from experiments.episode import Episode, run_episode, run_episodes, smoothness
from experiments.tasks.pendulum import PendulumTask

STEPS = 30


def _pendulum_lpmppi(task, batch, seed=0):
    return lp.LPMPPI(
        **task.controller_kwargs(),
        nu=1,
        horizon=10,
        num_samples=16,
        sigma=1.0,
        cutoff_hz=3.0,
        order=2,
        dt=task.dt,
        u_min=task.u_min,
        u_max=task.u_max,
        batch_size=batch,
        seed=seed,
    )


def test_batched_torch_episodes_match_a_step_by_step_loop():
    task = PendulumTask()
    eps = run_episodes(task, _pendulum_lpmppi(task, 3), 20, seed=7, batch=3)
    assert [e.run for e in eps] == [0, 1, 2] and all(e.seed == 7 and e.steps == 20 for e in eps)
    # Reference: the same controller and start states, stepped by hand.
    ctrl = _pendulum_lpmppi(task, 3)
    ctrl.reset(7)
    pend = lp.models.Pendulum()
    rng = np.random.default_rng(7)
    x = torch.as_tensor(
        rng.uniform([-math.pi, -1.0], [math.pi, 1.0], size=(3, 2)), dtype=torch.float64
    ).float()
    rewards, actions = [], []
    for _ in range(20):
        u = ctrl(x)
        rewards.append(-pend.cost(x, u).double().numpy())
        actions.append(u.double().numpy())
        x = pend.dynamics(x, u)
    rewards, actions = np.stack(rewards), np.stack(actions)
    for b, e in enumerate(eps):
        np.testing.assert_array_equal(e.rewards, rewards[:, b])
        np.testing.assert_array_equal(e.actions, actions[:, b])
        assert e.total_return == pytest.approx(rewards[:, b].sum(), rel=1e-12)
        assert e.mssd == pytest.approx(lp.metrics.mssd(actions[:, b], dt=1.0))
        assert e.msgfd == pytest.approx(lp.metrics.msgfd(actions[:, b]))
        assert e.plan_ms.shape == (20,) and not e.terminated
    assert len({e.total_return for e in eps}) == 3  # three different problems, not one repeated


def test_short_episodes_have_nan_smoothness():
    task = PendulumTask()
    e = run_episode(task, _pendulum_lpmppi(task, 1), 2, seed=0)
    assert e.steps == 2 and math.isnan(e.mssd) and math.isnan(e.msgfd)
    e = run_episode(task, _pendulum_lpmppi(task, 1), 5, seed=0)
    assert np.isfinite(e.mssd) and math.isnan(e.msgfd)
    assert smoothness(np.zeros((11, 2))) == (0.0, 0.0)


def test_bad_arguments_of_the_runner():
    task = PendulumTask()
    with pytest.raises(ValueError, match="steps must be an integer >= 1"):
        run_episode(task, _pendulum_lpmppi(task, 1), 0, seed=0)
    with pytest.raises(ValueError, match="batch_size must equal batch=2"):
        run_episodes(task, _pendulum_lpmppi(task, 1), 5, seed=0, batch=2)
    with pytest.raises(ValueError, match="batch must be an integer >= 1"):
        run_episodes(task, _pendulum_lpmppi(task, 1), 5, seed=0, batch=0)


# -- MuJoCo ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cheetah():
    pytest.importorskip("mujoco")
    pytest.importorskip("gymnasium")
    from experiments.tasks.mujoco import MujocoTask

    t = MujocoTask("HalfCheetah-v5", num_threads=2)
    yield t
    t.close()


def _lpmppi(task, seed=0):
    return lp.LPMPPI(
        **task.controller_kwargs(),
        nu=task.nu,
        horizon=12,
        num_samples=24,
        sigma=0.8,
        cutoff_hz=3.0,
        order=2,
        dt=task.dt,
        temperature=0.3,
        u_min=task.u_min,
        u_max=task.u_max,
        seed=seed,
    )


class _Zero:
    """A 'controller' that always applies zero, with the interface run_episode uses."""

    batch_size = 1

    def __init__(self, nu):
        self.nu = nu

    def reset(self, seed=None):
        pass

    def __call__(self, state):
        assert state.shape[0] == 1
        return torch.zeros(1, self.nu)


def test_episode_bookkeeping_matches_the_environment(cheetah):
    res = run_episode(cheetah, _lpmppi(cheetah), STEPS, seed=3)
    assert isinstance(res, Episode)
    assert (
        res.steps == STEPS
        and res.rewards.shape == (STEPS,)
        and res.actions.shape == (STEPS, cheetah.nu)
    )
    assert res.plan_ms.shape == (STEPS,) and (res.plan_ms > 0).all()
    assert (res.actions >= cheetah.u_min).all() and (res.actions <= cheetah.u_max).all()
    # replay the recorded actions in an independent env: same rewards, same return
    env = cheetah.model.make_env()
    env.reset(seed=3)
    replay = [env.step(a)[1] for a in res.actions]
    env.close()
    np.testing.assert_allclose(res.rewards, replay, rtol=0, atol=1e-12)
    assert res.total_return == pytest.approx(float(np.sum(replay)), abs=1e-9)
    assert res.mssd == pytest.approx(lp.metrics.mssd(res.actions, dt=1.0))
    assert res.msgfd == pytest.approx(lp.metrics.msgfd(res.actions))
    assert not res.terminated


def test_same_seed_same_episode(cheetah):
    a = run_episode(cheetah, _lpmppi(cheetah, seed=1), 8, seed=5)
    b = run_episode(cheetah, _lpmppi(cheetah, seed=2), 8, seed=5)  # reset(seed) reseeds the planner
    np.testing.assert_array_equal(a.actions, b.actions)


def test_lpmppi_beats_zero_actions(cheetah):
    planned = run_episode(cheetah, _lpmppi(cheetah), STEPS, seed=0)
    zero = run_episode(cheetah, _Zero(cheetah.nu), STEPS, seed=0)
    assert planned.total_return > zero.total_return + 5.0, (planned.total_return, zero.total_return)


def test_termination_stops_the_episode():
    pytest.importorskip("mujoco")
    from experiments.tasks.mujoco import MujocoTask

    task = MujocoTask("Hopper-v5", num_threads=1)

    # a constant extreme action makes the hopper fall within a few dozen steps
    class Push(_Zero):
        def __call__(self, state):
            return torch.tensor([[1.0, -1.0, 1.0]])

    res = run_episode(task, Push(3), 200, seed=0)
    assert res.terminated and res.steps < 200 and res.rewards.shape == (res.steps,)
    assert res.info["terminated"].shape == (res.steps,) and res.info["terminated"][-1]
    task.close()


def test_mujoco_task_is_unbatched(cheetah):
    with pytest.raises(ValueError, match="one episode at a time"):
        run_episodes(cheetah, _Zero(cheetah.nu), 5, seed=0, batch=2)
