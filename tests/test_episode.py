"""Closed-loop episodes: bookkeeping against the environment, and planning that beats doing nothing."""

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium")

import torch_lpmppi as lp  # noqa: E402
from experiments.episode import EpisodeResult, run_episode  # noqa: E402
from torch_lpmppi.models.mujoco import MujocoModel  # noqa: E402

STEPS = 30


@pytest.fixture(scope="module")
def cheetah():
    m = MujocoModel("HalfCheetah-v5", num_threads=2)
    yield m
    m.close()


def _lpmppi(model, seed=0):
    return lp.LPMPPI(model=model, nu=model.nu, horizon=12, num_samples=24, sigma=0.8, cutoff_hz=3.0, order=2,
                     dt=model.dt, temperature=0.3, u_min=model.u_low.tolist(), u_max=model.u_high.tolist(), seed=seed)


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
    res = run_episode("HalfCheetah-v5", _lpmppi(cheetah), STEPS, seed=3)
    assert isinstance(res, EpisodeResult)
    assert res.steps == STEPS and res.rewards.shape == (STEPS,) and res.actions.shape == (STEPS, cheetah.nu)
    assert res.plan_ms.shape == (STEPS,) and (res.plan_ms > 0).all()
    assert (res.actions >= cheetah.u_low).all() and (res.actions <= cheetah.u_high).all()
    # replay the recorded actions in an independent env: same rewards, same return
    env = cheetah.make_env()
    env.reset(seed=3)
    replay = [env.step(a)[1] for a in res.actions]
    env.close()
    np.testing.assert_allclose(res.rewards, replay, rtol=0, atol=1e-12)
    assert res.total_return == pytest.approx(float(np.sum(replay)), abs=1e-9)
    assert res.mssd == pytest.approx(lp.metrics.mssd(res.actions, dt=1.0))
    assert res.msgfd == pytest.approx(lp.metrics.msgfd(res.actions))
    assert not res.terminated


def test_same_seed_same_episode(cheetah):
    a = run_episode("HalfCheetah-v5", _lpmppi(cheetah, seed=1), 8, seed=5)
    b = run_episode("HalfCheetah-v5", _lpmppi(cheetah, seed=2), 8, seed=5)  # reset(seed) reseeds the planner
    np.testing.assert_array_equal(a.actions, b.actions)


def test_lpmppi_beats_zero_actions(cheetah):
    planned = run_episode("HalfCheetah-v5", _lpmppi(cheetah), STEPS, seed=0)
    zero = run_episode("HalfCheetah-v5", _Zero(cheetah.nu), STEPS, seed=0, model=cheetah)
    assert planned.total_return > zero.total_return + 5.0, (planned.total_return, zero.total_return)


def test_termination_stops_the_episode():
    m = MujocoModel("Hopper-v5", num_threads=1)
    # a constant extreme action makes the hopper fall within a few dozen steps
    class Push(_Zero):
        def __call__(self, state):
            return torch.tensor([[1.0, -1.0, 1.0]])

    res = run_episode("Hopper-v5", Push(3), 200, seed=0, model=m)
    assert res.terminated and res.steps < 200 and res.rewards.shape == (res.steps,)
    m.close()


def test_bad_arguments(cheetah):
    with pytest.raises(ValueError, match="steps"):
        run_episode("HalfCheetah-v5", _lpmppi(cheetah), 0, seed=0)
    with pytest.raises(ValueError, match="env_id"):
        run_episode("Ant-v5", _lpmppi(cheetah), 5, seed=0)
    with pytest.raises(ValueError, match="model must be given"):
        run_episode("HalfCheetah-v5", _Zero(6), 5, seed=0)
