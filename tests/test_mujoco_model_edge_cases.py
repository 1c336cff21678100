"""MujocoModel's edge cases, one regression test per defect found (bad input, empty batches,
close(), MuJoCo's own instability reset, subclasses with their own reward), each checked against
Gymnasium's env.step where a reward is involved."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")
gym = pytest.importorskip("gymnasium")

from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv  # noqa: E402

from torch_lpmppi.models.gym_env import gym_make  # noqa: E402
from torch_lpmppi.models.mujoco import SUPPORTED_ENVS, MujocoModel  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", params=SUPPORTED_ENVS)
def model(request):
    m = MujocoModel(request.param, num_threads=2)
    yield m
    m.close()


def _env_rewards(model, env, state, actions):
    """env.step's rewards from ``state`` for ``actions (H, nu)``, up to and including
    termination."""
    model.set_state(env, state)
    rewards = []
    for a in actions:
        _, r, term, _, _ = env.step(a)
        rewards.append(r)
        if term:
            break
    return np.array(rewards)


def _check_exact_or_nan(got, ref, what):
    """Every finite model reward equals env.step's; the NaN (invalid) steps are a suffix."""
    got = got[: len(ref)]
    nan = np.isnan(got)
    if nan.any():
        assert nan[int(np.argmax(nan)) :].all(), (
            f"{what}: invalid steps must be a suffix, got {got}"
        )
    ok = ~nan
    np.testing.assert_allclose(
        got[ok],
        ref[ok],
        rtol=1e-6,
        atol=1e-9,
        err_msg=f"{what}: a finite reward differs from env.step",
    )
    return nan


def test_instability_reset_gives_nan_rewards_never_a_different_finite_number(
    model, capfd, tmp_path, monkeypatch
):
    """A NaN control and a start state with huge velocities make MuJoCo warn (and reset); env.step
    carries on, mujoco.rollout stops the sample. Before the fix the model then returned finite
    rewards that differ from env.step's (e.g. 0 instead of 0.178 on HalfCheetah). A huge control
    is clamped to ctrlrange without a warning: it must stay exact, not be reported invalid."""
    monkeypatch.chdir(tmp_path)  # MuJoCo's default handler logs its warnings to ./MUJOCO_LOG.TXT
    env = model.make_env()
    env.reset(seed=0)
    s = model.get_state(env)
    rng = np.random.default_rng(1)
    H = 6
    U = rng.uniform(model.u_low, model.u_high, (1, 3, H, model.nu))
    U[0, 0, 1, 0] = np.nan  # NaN control at step 1
    U[0, 1, 2, 0] = 1e11  # huge control: clamped by MuJoCo, a huge control cost for env.step
    huge = s.copy()
    huge[model._qvel0 : model._qvel0 + model._nv] = 1e12  # MuJoCo resets at the first substep
    cases = [
        ("NaN control", s, U[:, :1]),
        ("huge control", s, U[:, 1:2]),
        ("huge velocities", huge, U[:, 2:]),
    ]
    for what, state, u in cases:
        model.set_state(env, state)
        warm = model.get_warmstart(env)
        rewards, terminated = model.step_rewards(state[None], u, warmstart=warm[None])
        J = model.rollout(state[None], u, warmstart=warm[None])
        ref = _env_rewards(model, env, state, u[0, 0])
        nan = _check_exact_or_nan(rewards[0, 0].numpy(), ref, f"{model.env_id} {what}")
        assert not terminated[0, 0, : len(ref)][
            torch.from_numpy(nan)
        ].any()  # invalid steps are not terminations
        if np.isnan(rewards[0, 0, : len(ref)].numpy()).any():
            assert torch.isnan(J).all()
        else:  # the sample terminated before the instability, or MuJoCo's reset was reproduced
            np.testing.assert_allclose(J.numpy()[0, 0], -ref.sum(), rtol=1e-6, atol=1e-8)
        if what == "huge control":
            assert not nan.any()
        if what == "NaN control":  # the control cost of the NaN step is NaN for env.step too
            assert np.isnan(ref[1]) and np.isnan(rewards[0, 0, 1:].numpy()).all()
    env.close()
    capfd.readouterr()  # MuJoCo's own "simulation is unstable" warnings


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_start_state_or_warmstart_gives_nan_costs(model, bad, tmp_path, monkeypatch):
    """Before the fix a NaN start state gave finite costs (MuJoCo reset it to the model's
    default)."""
    monkeypatch.chdir(tmp_path)  # MuJoCo's default handler logs its warnings to ./MUJOCO_LOG.TXT
    env = model.make_env()
    env.reset(seed=2)
    s = model.get_state(env)
    warm = model.get_warmstart(env)
    env.close()
    states = np.stack([s, s, s])
    states[0, model._qpos0 + 1] = bad
    warms = np.stack([warm, warm, warm])
    warms[1, 0] = bad
    U = torch.zeros(3, 2, 4, model.nu)
    J = model.rollout(states, U, warmstart=warms)
    r, t = model.step_rewards(states, U, warmstart=warms)
    assert torch.isnan(J[:2]).all() and torch.isnan(r[:2]).all() and not t[:2].any()
    assert (
        torch.isfinite(J[2]).all() and torch.isfinite(r[2]).all()
    )  # the other samples are untouched
    torch.testing.assert_close(J[2], model.rollout(s[None], U[2:], warmstart=warm[None])[0])


def test_empty_batches_give_empty_results_instead_of_a_segfault(tmp_path):
    """B = 0 or N = 0 segfaulted Python on HalfCheetah/Hopper/Swimmer ("nsim must be positive" on
    Ant/Humanoid); H = 0 costs only the terminal cost. Run in a subprocess: a segfault must fail
    this test, not end the test run."""
    code = textwrap.dedent(f"""
        import numpy as np, torch
        from torch_lpmppi.models.mujoco import MujocoModel
        for env_id in {list(SUPPORTED_ENVS)!r}:
            m = MujocoModel(env_id, num_threads=2, terminal_cost=lambda x: x[..., 0] + 3.0)
            env = m.make_env(); env.reset(seed=0); s = m.get_state(env); env.close()
            for B, N, H in [(0, 4, 3), (2, 0, 3), (0, 0, 3)]:
                states = np.repeat(s[None], B, axis=0)
                J = m.rollout(states, torch.zeros(B, N, H, m.nu))
                r, t = m.step_rewards(states, torch.zeros(B, N, H, m.nu))
                assert J.shape == (B, N) and J.dtype == torch.float32, (env_id, B, N, J.shape)  # U's dtype
                assert r.shape == t.shape == (B, N, H) and t.dtype == torch.bool, (env_id, B, N)
            bad = s.copy(); bad[1] = np.nan
            J = m.rollout(np.stack([s, bad]), torch.zeros(2, 3, 0, m.nu))
            assert J.shape == (2, 3) and torch.isnan(J[1]).all(), J
            np.testing.assert_allclose(J[0].numpy(), s[0] + 3.0)  # J = 0 + phi(start state)
            r, t = m.step_rewards(s[None], torch.zeros(1, 3, 0, m.nu))
            assert r.shape == t.shape == (1, 3, 0)
            m.close()
        print("ok")
    """)  # noqa: E501 (a line of the subprocess code above, kept as it runs)
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
        },
    )
    assert out.returncode == 0 and "ok" in out.stdout, (
        f"rc={out.returncode}\n{out.stdout}\n{out.stderr[-3000:]}"
    )


def _threads() -> int:
    return len(os.listdir("/proc/self/task"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads through /proc")
@pytest.mark.parametrize("env_id", ["HalfCheetah-v5", "Ant-v5", "Humanoid-v5"])
def test_close_stops_the_threads_of_every_family(env_id):
    """close() stopped HalfCheetah's pool, but Ant and Humanoid went on simulating afterwards and
    so started their batch pool and worker threads again."""
    torch.zeros(4).sum()  # torch's own lazily started threads are not the model's
    base = _threads()
    m = MujocoModel(env_id, num_threads=3)
    env = m.make_env()
    env.reset(seed=0)
    s = m.get_state(env)
    env.close()
    m.rollout(s[None], torch.zeros(1, 4, 2, m.nu))
    assert _threads() > base  # the model did start threads
    m.close()
    deadline = time.monotonic() + 5.0
    while _threads() > base and time.monotonic() < deadline:  # exiting threads take a moment to go
        time.sleep(0.02)
    assert _threads() <= base
    with pytest.raises(RuntimeError, match="closed"):
        m.rollout(s[None], torch.zeros(1, 4, 2, m.nu))
    with pytest.raises(RuntimeError, match="closed"):
        m.step_rewards(s[None], torch.zeros(1, 4, 2, m.nu))
    assert _threads() <= base
    m.close()  # twice is harmless


@pytest.mark.parametrize("frame_skip", [0, -1, 2.5, True])
def test_frame_skip_below_one_is_a_value_error_not_a_zero_division(frame_skip):
    with pytest.raises(ValueError, match="frame_skip"):
        MujocoModel("HalfCheetah-v5", num_threads=1, frame_skip=frame_skip)


class _CheetahWithOwnReward(HalfCheetahEnv):
    """A user's HalfCheetah that rewards standing still: not what HalfCheetahEnv rewards."""

    def step(self, action):
        obs, _, term, trunc, info = super().step(action)
        return obs, -abs(info["x_velocity"]), term, trunc, info


def test_subclass_with_its_own_reward_is_refused_not_modelled_with_the_parents_reward():
    """Before the fix the model matched env classes with isinstance, so this subclass was silently
    modelled with HalfCheetah's reward."""
    gym.register(
        id="LpmppiTestOwnRewardCheetah-v0", entry_point=_CheetahWithOwnReward, max_episode_steps=100
    )
    gym.register(
        id="LpmppiTestCheetahAlias-v0",
        entry_point="gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
        kwargs=dict(ctrl_cost_weight=0.3),
        max_episode_steps=100,
    )
    try:
        env = gym_make("LpmppiTestOwnRewardCheetah-v0")
        env.reset(seed=0)
        _, r, *_ = env.step(np.ones(6))
        assert r <= 0  # its reward really differs from HalfCheetah's (positive when moving forward)
        env.close()
        with pytest.raises(
            ValueError, match="_CheetahWithOwnReward subclasses Gymnasium's HalfCheetahEnv"
        ):
            MujocoModel("LpmppiTestOwnRewardCheetah-v0", num_threads=1)
        m = MujocoModel(
            "LpmppiTestCheetahAlias-v0", num_threads=1
        )  # the exact class under another id
        assert type(m.terms).__name__ == "HalfCheetahTerms" and m.terms.ctrl_cost_weight == 0.3
        m.close()
    finally:
        for name in ("LpmppiTestOwnRewardCheetah-v0", "LpmppiTestCheetahAlias-v0"):
            gym.registry.pop(name, None)
