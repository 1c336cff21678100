"""The Gymnasium agent: two-line use with the exact MuJoCo model, the studies' episodes through it,
a vector env's per-row reset against independent single-env agents, a user torch model of the
observations, bad input, devices and the command line."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

import torch_lpmppi as lp  # noqa: E402
from torch_lpmppi.gym.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(horizon=8, num_samples=16, num_threads=1)


def _swimmer(**kw):
    return gym.make("Swimmer-v5", **kw)


def _replay(env_id, seed, actions, **kw):
    env = gym.make(env_id, **kw)
    env.reset(seed=seed)
    rewards = [env.step(a)[1] for a in actions]
    env.close()
    return np.asarray(rewards)


# -- two lines, exact model -----------------------------------------------------------------------
def test_two_line_agent_plans_a_swimmer_episode_from_the_simulator_state():
    env = _swimmer()
    agent = lp.gym.Agent.from_env(
        env, "lpmppi", cutoff_hz=3.0, sigma=0.8, temperature=0.05, seed=0, **SMALL
    )
    assert agent.exact and isinstance(agent.controller.sampler, lp.LowPass)
    assert agent.controller.sampler.dt == env.unwrapped.dt and agent.controller.num_samples == 16
    # the user's loop: act from observations
    obs, _ = env.reset(seed=3)
    agent.reset(seed=3)
    actions, rewards = [], []
    for _ in range(25):
        a = agent.act(obs)
        assert (
            a.shape == (2,)
            and a.dtype == np.float64
            and env.action_space.contains(a.astype(np.float32))
        )
        obs, r, *_ = env.step(a)
        actions.append(a)
        rewards.append(r)
    # the helper runs the same episode
    ep = lp.gym.run_episode(agent, env, seed=3, max_steps=25)
    np.testing.assert_array_equal(ep.actions, np.stack(actions))
    np.testing.assert_array_equal(ep.rewards, rewards)
    assert ep.steps == 25 and ep.total_return == pytest.approx(sum(rewards), rel=1e-12)
    assert ep.mssd == pytest.approx(lp.metrics.mssd(ep.actions, dt=1.0))
    assert ep.msgfd == pytest.approx(lp.metrics.msgfd(ep.actions))
    assert ep.plan_ms.shape == (25,) and (ep.plan_ms > 0).all() and not ep.done
    assert ep.info["reward_forward"].shape == (25,)
    # an independent env replaying the actions earns the same rewards; doing nothing earns less
    np.testing.assert_allclose(_replay("Swimmer-v5", 3, ep.actions), ep.rewards, rtol=0, atol=1e-12)
    zero = _replay("Swimmer-v5", 3, np.zeros((25, 2)))
    assert ep.total_return > zero.sum() + 2.0, (ep.total_return, zero.sum())
    agent.close()
    env.close()


def test_reset_seed_reproduces_and_warm_start_matters():
    env = _swimmer()
    with lp.gym.Agent.from_env(env, "mppi", sigma=0.5, seed=1, **SMALL) as agent:
        a = lp.gym.run_episode(agent, env, seed=5, max_steps=6)
        b = lp.gym.run_episode(agent, env, seed=5, max_steps=6)
        np.testing.assert_array_equal(a.actions, b.actions)
    ref = lp.gym.Agent.from_env(env, "mppi", sigma=0.5, seed=1, **SMALL)
    with lp.gym.Agent.from_env(env, "mppi", sigma=0.5, seed=1, **SMALL) as agent:
        obs, _ = env.reset(seed=5)
        agent.reset(seed=5)
        ref.reset(seed=5)
        plan = ref.controller.plan(ref.state(obs)).controls  # the same plan, by hand
        a = agent.act(obs)
        np.testing.assert_array_equal(a, plan[0, 0].double().numpy())
        # the plan is shifted, not discarded: the next plan starts from its steps 1..H-1
        assert torch.equal(agent.controller.nominal[:, :-1], plan[:, 1:])
        assert bool((agent.controller.nominal[:, -1] == 0).all())  # shift_fill "zero"
        agent.reset()
        assert torch.equal(agent.controller.nominal, agent.controller.plan_init)
    ref.close()
    env.close()


def test_every_planner_name_builds_and_acts():
    env = _swimmer()
    obs, _ = env.reset(seed=0)
    for name, (cls, sampler) in lp.gym.PLANNERS.items():
        with lp.gym.Agent.from_env(env, name, seed=0, **SMALL) as agent:
            assert type(agent.controller) is cls and type(agent.controller.sampler) is sampler, name
            assert agent.act(obs).shape == (2,)
    with lp.gym.Agent.from_env(
        env, lp.SMPPI, sampler=lp.Colored(0.5, beta=2.0), smoothness_weight=0.1, seed=0, **SMALL
    ) as agent:
        assert agent.controller.dt == env.unwrapped.dt and agent.act(obs).shape == (2,)
    env.close()


# -- the studies' episodes -----------------------------------------------------------------------
#: study method -> planner name of from_env
STUDY_PLANNERS = {
    "MPPI": "mppi",
    "LP-MPPI": "lpmppi",
    "ColoredMPPI": "colored",
    "SCP-MPPI": "scp",
    "SMPPI": "smppi",
}


def _study_agent(env, method, params, horizon, num_samples, seed, settings=None):
    """The agent of a study's ``method``; ``settings``: the study's recorded planner settings of
    that method (``planner_settings[method]`` of its config.json; none: the library defaults)."""
    settings = dict(settings or {})
    sampler_settings = settings.pop("sampler", {})
    return lp.gym.Agent.from_env(
        env,
        STUDY_PLANNERS[method],
        horizon=horizon,
        num_samples=num_samples,
        seed=seed,
        num_threads=1,
        **params,
        **settings,
        **sampler_settings,
    )


@pytest.mark.parametrize(
    "env_id,method",
    [("HalfCheetah-v5", "LP-MPPI"), ("Hopper-v5", "SMPPI"), ("Ant-v5", "ColoredMPPI")],
)
def test_agent_episode_equals_the_studies_episode_runner(env_id, method):
    """The same parameters through ``experiments.episode.run_episode`` (a study's episode) and
    through an agent built in two lines on a plain ``gymnasium.make`` env: the same episode."""
    from experiments.episode import run_episode
    from experiments.studies.base import controller_for
    from experiments.tasks import make_task

    params = {
        "MPPI": {"sigma": 0.7},
        "LP-MPPI": {"sigma": 0.6, "cutoff_hz": 2.5, "order": 3},
        "SMPPI": {"sigma": 4.0, "smoothness_weight": 0.01},
        "ColoredMPPI": {"sigma": 0.5, "beta": 2.0},
    }[method]
    params = {**params, "temperature": 0.01}
    task = make_task(env_id, mujoco_threads=1)
    try:
        ref = run_episode(task, controller_for(task, method, params, 6, 12, 4), 12, 4)
    finally:
        task.close()
    env = gym.make(env_id)
    with _study_agent(env, method, params, 6, 12, 4) as agent:
        ep = lp.gym.run_episode(agent, env, seed=4, max_steps=12)
    env.close()
    np.testing.assert_array_equal(ep.actions, ref.actions)
    np.testing.assert_array_equal(ep.rewards, ref.rewards)
    assert ep.total_return == ref.total_return and ep.terminated == ref.terminated


def _recorded_settings(folder, method):
    """``planner_settings[method]`` of a committed results folder's config.json (what a record
    without the field ran with: the legacy settings)."""
    from experiments.methods import legacy_settings

    config = json.loads((ROOT / "docs" / "results" / folder / "config.json").read_text())["config"]
    settings = config.get("planner_settings", legacy_settings([method]))
    return settings.get(method, {})


def _committed_rows(folder):
    pd = pytest.importorskip("pandas")
    return pd.read_csv(ROOT / "docs" / "results" / folder / "results.csv")


def _skip_other_platform(row):
    from experiments.platform import platform_key
    from experiments.replay import row_platform

    if row_platform(row) != platform_key():
        pytest.skip(
            f"committed on {row_platform(row)!r}, running on {platform_key()!r}: last bits differ"
        )


@pytest.mark.parametrize(
    "env_id,method",
    [(e, m) for e in ("HalfCheetah-v5", "Hopper-v5") for m in ("MPPI", "LP-MPPI", "SMPPI")],
)
def test_agent_reproduces_the_committed_gym_study_return(env_id, method):
    """``docs/results/gym``: the H=5, N=10 cell of the first seed, rebuilt in two lines from the
    row's recorded parameters, gives the committed return (on the platform that ran it)."""
    rows = _committed_rows("gym")
    rows = rows[
        (rows.env == env_id)
        & (rows.method == method)
        & (rows.horizon == 5)
        & (rows.num_samples == 10)
    ]
    row = rows[rows.seed == rows.seed.min()].iloc[0]
    _skip_other_platform(row)
    env = gym.make(env_id)
    with _study_agent(
        env,
        method,
        json.loads(row["params"]),
        5,
        10,
        int(row.seed),
        _recorded_settings("gym", method),
    ) as agent:
        ep = lp.gym.run_episode(agent, env, seed=int(row.seed), max_steps=int(row.steps))
    env.close()
    assert ep.steps == int(row.steps)
    assert ep.total_return == pytest.approx(float(row["return"]), rel=1e-9, abs=1e-9)


def _smoothness_row(method, seed=0):
    rows = _committed_rows("smoothness")
    return rows[(rows.env == "Ant-v5") & (rows.method == method) & (rows.seed == seed)].iloc[0]


def _smoothness_agent(env, row):
    return _study_agent(
        env,
        row.method,
        json.loads(row["params"]),
        int(row.horizon),
        int(row.num_samples),
        int(row.seed),
        _recorded_settings("smoothness", row.method),
    )


def test_agent_reproduces_the_first_controls_of_a_committed_smoothness_episode():
    """``docs/results/smoothness``: the first 8 controls of the committed Ant-v5 LP-MPPI episode
    (H=15, N=100, seed 0; its stored ``actions/*.npy``), from an agent built on the row's
    parameters."""
    row = _smoothness_row("LP-MPPI")
    _skip_other_platform(row)
    stored = np.load(
        ROOT
        / "docs"
        / "results"
        / "smoothness"
        / "actions"
        / "Ant-v5__LP-MPPI__H15__N100__seed0.npy"
    )
    env = gym.make("Ant-v5")
    with _smoothness_agent(env, row) as agent:
        ep = lp.gym.run_episode(agent, env, seed=int(row.seed), max_steps=8)
    env.close()
    np.testing.assert_array_equal(ep.actions.astype(np.float32), stored[:8])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["LP-MPPI", "MPPI"])
def test_agent_reproduces_a_committed_smoothness_episode(method):
    """The whole 200-step episode (about 2 minutes): the committed return and every control."""
    row = _smoothness_row(method)
    _skip_other_platform(row)
    stored = np.load(
        ROOT
        / "docs"
        / "results"
        / "smoothness"
        / "actions"
        / f"Ant-v5__{method}__H15__N100__seed0.npy"
    )
    env = gym.make("Ant-v5")
    with _smoothness_agent(env, row) as agent:
        ep = lp.gym.run_episode(agent, env, seed=int(row.seed), max_steps=int(row.steps))
    env.close()
    np.testing.assert_array_equal(ep.actions.astype(np.float32), stored)
    assert ep.total_return == pytest.approx(float(row["return"]), rel=1e-9, abs=1e-9)
    assert ep.mssd == pytest.approx(float(row.mssd), rel=1e-9)


# -- vector env: one batched controller, per-row reset --------------------------------------------
def _per_row_draws(ctrl, generators):
    """Make ``ctrl`` draw row b's perturbations from ``generators[b]`` (so that a batched
    controller and B single-row controllers see the same noise)."""

    def draw():
        return torch.cat([ctrl.noise.sample((1, ctrl.num_samples), g) for g in generators])

    ctrl.sample_perturbations = draw


def _generators(seeds):
    return [torch.Generator().manual_seed(s) for s in seeds]


@pytest.mark.parametrize("mode", ["SameStep", "NextStep"])
def test_vector_env_per_row_reset_equals_independent_single_env_agents(mode):
    """Two Swimmers with 4-step episodes in a SyncVectorEnv, 11 vector steps, one batched
    LP-MPPI controller, against two single-env agents stepped by hand, each fed its row's noise:
    the same episodes, so a row's reset at its autoreset leaves the other row's plan alone."""
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    steps, length, seed = 11, 4, 7
    kw = dict(cutoff_hz=3.0, sigma=0.8, temperature=0.05, **SMALL)
    envs = SyncVectorEnv(
        [lambda: _swimmer(max_episode_steps=length)] * 2, autoreset_mode=AutoresetMode(mode)
    )
    with lp.gym.Agent.from_env(envs, "lpmppi", seed=0, **kw) as agent:
        assert agent.num_envs == 2 and agent.controller.batch_size == 2 and agent.exact
        _per_row_draws(agent.controller, _generators([11, 12]))
        episodes = lp.gym.run_episodes(agent, envs, seed=seed, max_steps=steps)
    envs.close()

    ref = []
    for b, gen in enumerate(_generators([11, 12])):
        env = _swimmer(max_episode_steps=length)
        with lp.gym.Agent.from_env(env, "lpmppi", seed=0, **kw) as single:
            _per_row_draws(single.controller, [gen])
            obs, _ = env.reset(seed=seed + b)
            actions, rewards, start, t = [], [], 0, 0
            while t < steps:
                a = single.act(obs)
                obs, r, term, trunc, _ = env.step(a)
                t += 1
                actions.append(a)
                rewards.append(r)
                if term or trunc:
                    ref.append((b, start, np.stack(actions), np.asarray(rewards), bool(trunc)))
                    actions, rewards = [], []
                    if (
                        mode == "NextStep"
                    ):  # the vector env's reset step: a plan is made, its action ignored
                        if t < steps:
                            single.act(obs)
                            t += 1
                    single.reset()
                    obs, _ = env.reset()
                    start = t
            if actions:
                ref.append((b, start, np.stack(actions), np.asarray(rewards), False))
        env.close()
    assert [(e.env_index, e.start, e.steps) for e in episodes] == [
        (b, s, len(r)) for b, s, _, r, _ in ref
    ]
    for e, (_, _, actions, rewards, trunc) in zip(episodes, ref):
        np.testing.assert_array_equal(e.actions, actions)
        np.testing.assert_array_equal(e.rewards, rewards)
        assert e.truncated == trunc and not e.terminated
    assert sum(e.done for e in episodes) == 4  # two finished episodes per env, one cut by max_steps


def test_vector_env_without_autoreset_runs_one_episode_per_env():
    """``autoreset_mode=Disabled``: one episode per env (3 and 5 steps), each equal to a single-env
    agent's with the same noise; the finished env is reset with ``reset_mask`` so that the other
    can go on (Gymnasium refuses to step a finished env)."""
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    kw = dict(sigma=0.6, temperature=0.05, **SMALL)
    fns = [lambda: _swimmer(max_episode_steps=3), lambda: _swimmer(max_episode_steps=5)]
    envs = SyncVectorEnv(fns, autoreset_mode=AutoresetMode.DISABLED)
    with lp.gym.Agent.from_env(envs, "mppi", seed=0, **kw) as agent:
        _per_row_draws(agent.controller, _generators([21, 22]))
        episodes = lp.gym.run_episodes(agent, envs, seed=2)
    envs.close()
    assert [(e.env_index, e.steps, e.truncated) for e in episodes] == [(0, 3, True), (1, 5, True)]
    for b, (fn, gen) in enumerate(zip(fns, _generators([21, 22]))):
        env = fn()
        with lp.gym.Agent.from_env(env, "mppi", seed=0, **kw) as single:
            _per_row_draws(single.controller, [gen])
            ref = lp.gym.run_episode(single, env, seed=2 + b)
        env.close()
        np.testing.assert_array_equal(episodes[b].actions, ref.actions)
        np.testing.assert_array_equal(episodes[b].rewards, ref.rewards)


def test_vector_env_row_reset_only_touches_that_row():
    from gymnasium.vector import SyncVectorEnv

    envs = SyncVectorEnv([_swimmer] * 3)
    with lp.gym.Agent.from_env(envs, "mppi", seed=0, **SMALL) as agent:
        obs, _ = envs.reset(seed=0)
        agent.reset(seed=0)
        agent.act(obs)
        before = agent.controller.nominal.clone()
        agent.act(
            obs, reset_rows=np.array([False, True, False])
        )  # row 1 starts afresh, then all plan
        after_plan = agent.controller.nominal.clone()
        agent.reset(rows=[0])
        assert torch.equal(agent.controller.nominal[0], agent.controller.plan_init[0])
        assert torch.equal(agent.controller.nominal[1:], after_plan[1:]) and not torch.equal(
            before, after_plan
        )
        with pytest.raises(ValueError, match="rows"):
            agent.reset(rows=np.array([True, False]))
    envs.close()


# -- a user torch model of the observations --------------------------------------------------------
class PendulumObsModel:
    """Gymnasium Pendulum-v1 in its observations (cos th, sin th, thdot), in torch (its published
    dynamics: g = 10, m = l = 1, dt = 0.05, speed clipped to 8, torque to 2)."""

    def dynamics(self, x, u):
        th, thdot = torch.atan2(x[:, 1], x[:, 0]), x[:, 2]
        u = u[:, 0].clamp(-2.0, 2.0)
        thdot = (thdot + (3 * 10.0 / 2 * torch.sin(th) + 3.0 * u) * 0.05).clamp(-8.0, 8.0)
        th = th + thdot * 0.05
        return torch.stack([torch.cos(th), torch.sin(th), thdot], dim=1)

    def cost(self, x, u):
        th = torch.atan2(x[:, 1], x[:, 0])
        return th**2 + 0.1 * x[:, 2] ** 2 + 0.001 * u[:, 0].clamp(-2.0, 2.0) ** 2


def test_user_torch_model_plans_a_non_mujoco_env_from_observations():
    env = gym.make("Pendulum-v1")
    m = PendulumObsModel()
    with lp.gym.Agent.from_env(
        env,
        "lpmppi",
        dynamics=m.dynamics,
        running_cost=m.cost,
        horizon=20,
        num_samples=64,
        sigma=1.5,
        cutoff_hz=2.0,
        seed=0,
    ) as agent:
        assert not agent.exact and agent.controller.step_form
        ep = lp.gym.run_episode(agent, env, seed=1, max_steps=120)
    env.close()
    zero = _replay("Pendulum-v1", 1, np.zeros((120, 1)))
    assert ep.steps == 120 and ep.total_return > zero.sum() + 100, (ep.total_return, zero.sum())
    assert np.abs(ep.actions).max() <= 2.0


def test_user_model_drives_a_vector_env_and_u_per_command_queues_controls():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")] * 2)
    m = PendulumObsModel()
    calls = []
    with lp.gym.Agent.from_env(
        envs,
        "mppi",
        dynamics=m.dynamics,
        running_cost=m.cost,
        horizon=10,
        num_samples=16,
        seed=0,
        u_per_command=2,
    ) as agent:
        forward = agent.controller.forward
        agent.controller.forward = lambda s: calls.append(s.shape) or forward(s)
        eps = lp.gym.run_episodes(agent, envs, seed=0, max_steps=6)
    envs.close()
    assert calls == [torch.Size([2, 3])] * 3  # one plan per two steps
    assert [e.steps for e in eps] == [6, 6] and [e.plan_ms[1] for e in eps] == [0.0, 0.0]


# -- bad input -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "wrap,name",
    [
        (lambda e: gym.wrappers.ClipAction(e), "ClipAction"),
        (lambda e: gym.wrappers.RescaleAction(e, -0.5, 0.5), "RescaleAction"),
        (lambda e: gym.wrappers.TransformReward(e, lambda r: 2 * r), "TransformReward"),
        (lambda e: gym.wrappers.NormalizeReward(e), "NormalizeReward"),
    ],
)
def test_wrappers_that_change_actions_or_rewards_are_refused(wrap, name):
    env = wrap(_swimmer())
    with pytest.raises(ValueError, match=f"wrapped in {name}.*check_wrappers=False"):
        lp.gym.Agent.from_env(env, "mppi", **SMALL)
    with lp.gym.Agent.from_env(
        env, "mppi", check_wrappers=False, **SMALL
    ) as agent:  # the user's call
        assert agent.exact
    env.close()


def test_observation_and_bookkeeping_wrappers_are_accepted():
    env = gym.wrappers.RecordEpisodeStatistics(gym.wrappers.NormalizeObservation(_swimmer()))
    with lp.gym.Agent.from_env(env, "mppi", seed=0, **SMALL) as agent:
        ep = lp.gym.run_episode(agent, env, seed=0, max_steps=3)
    assert ep.steps == 3
    env.close()


def test_bad_envs_models_and_observations():
    with pytest.raises(ValueError, match="'Pendulum-v1' has no exact model.*pass model="):
        lp.gym.Agent.from_env(gym.make("Pendulum-v1"), "mppi")
    with pytest.raises(ValueError, match="continuous Box action space"):
        lp.gym.Agent.from_env(gym.make("CartPole-v1"), "mppi", model=lambda s, u: u.sum((-1, -2)))
    env = _swimmer()
    with pytest.raises(ValueError, match="unknown planner 'ilqr'"):
        lp.gym.Agent.from_env(env, "ilqr")
    with pytest.raises(ValueError, match="does not take these parameters"):
        lp.gym.Agent.from_env(env, "mppi", cutoff_hz=3.0, **SMALL)  # White noise has no cutoff
    with lp.gym.Agent.from_env(env, "mppi", **SMALL) as agent:
        obs, _ = env.reset(seed=0)
        with pytest.raises(ValueError, match=r"obs must have shape \(8,\).*got \(9,\)"):
            agent.act(np.zeros(9))
        with pytest.raises(ValueError, match="single env"):
            lp.gym.run_episode(agent, gym.vector.SyncVectorEnv([_swimmer]))
    # a model of another env, or of the same env with other reward weights
    model = lp.models.MujocoModel("Swimmer-v5", num_threads=1, ctrl_cost_weight=0.5)
    ctrl = lp.MPPI(model=model, nu=2, horizon=5, num_samples=4)
    with pytest.raises(ValueError, match="simulates another environment"):
        lp.gym.Agent(ctrl, env)
    with pytest.raises(ValueError, match="batch_size must equal the number of envs 2"):
        lp.gym.Agent(ctrl, gym.vector.SyncVectorEnv([_swimmer] * 2))
    model.close()
    env.close()
    with pytest.raises(ValueError, match="max_steps is needed"):
        envs = gym.vector.SyncVectorEnv([_swimmer])
        with lp.gym.Agent.from_env(envs, "mppi", **SMALL) as agent:
            lp.gym.run_episodes(agent, envs)


def test_exact_model_kwargs_follow_the_env():
    env = _swimmer(ctrl_cost_weight=0.5, render_mode="rgb_array")
    with lp.gym.Agent.from_env(env, "mppi", **SMALL) as agent:
        assert (
            agent.model.terms.ctrl_cost_weight == 0.5
            and "render_mode" not in agent.model.env_kwargs
        )
        ep = lp.gym.run_episode(agent, env, seed=0, max_steps=4)
    np.testing.assert_allclose(
        _replay("Swimmer-v5", 0, ep.actions, ctrl_cost_weight=0.5), ep.rewards, atol=1e-12
    )
    env.close()


# -- devices ---------------------------------------------------------------------------------------
def test_dtype_and_device_reach_controller_sampler_and_costs():
    env = _swimmer()
    with lp.gym.Agent.from_env(
        env, "lpmppi", dtype=torch.float64, device="cpu", seed=0, **SMALL
    ) as agent:
        c = agent.controller
        assert c.nominal.dtype == torch.float64 and c.noise.dtype == torch.float64
        obs, _ = env.reset(seed=0)
        state = agent.state(obs)
        assert (
            state.dtype == torch.float64 and state.device.type == "cpu"
        )  # the simulator state stays float64 CPU
        assert agent.act(obs).dtype == np.float64
    env.close()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_agent_with_exact_model_and_a_torch_module():
    env = _swimmer()
    with lp.gym.Agent.from_env(env, "lpmppi", device="cuda", seed=0, **SMALL) as agent:
        assert (
            agent.controller.nominal.device.type == "cuda"
            and agent.controller.noise.device.type == "cuda"
        )
        obs, _ = env.reset(seed=0)
        res = agent.controller.plan(agent.state(obs))
        assert res.costs.device.type == "cuda"
        ep = lp.gym.run_episode(agent, env, seed=0, max_steps=10)
        assert ep.actions.shape == (10, 2) and np.isfinite(ep.total_return)
    env.close()

    class Net(torch.nn.Module):  # a 'learned' model: trajectory cost of the observations
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.ones(3))

        def rollout(self, state, U):
            return (U**2).sum((-1, -2)) + (state @ self.w)[:, None]

    env = gym.make("Pendulum-v1")
    net = Net()
    with lp.gym.Agent.from_env(
        env, "mppi", model=net, device="cuda", seed=0, horizon=5, num_samples=8
    ) as agent:
        assert net.w.device.type == "cuda"
        obs, _ = env.reset(seed=0)
        assert agent.state(obs).device.type == "cuda" and agent.act(obs).shape == (1,)
    env.close()


# -- command line ----------------------------------------------------------------------------------
def test_cli_writes_the_plot_and_reports(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    rc = main(
        [
            "Swimmer-v5",
            "--planner",
            "lpmppi",
            "--steps",
            "12",
            "--horizon",
            "6",
            "--samples",
            "8",
            "--threads",
            "1",
            "--param",
            "cutoff_hz=3",
            "--param",
            "sigma=0.5",
            "--out",
            str(tmp_path),
            "--no-video",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0 and "return" in out and "MSSD" in out
    png = tmp_path / "Swimmer-v5_lpmppi_seed0.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"
    assert main(["Pendulum-v1", "--out", str(tmp_path), "--no-video"]) == 2
    assert "has no exact model" in capsys.readouterr().err


def test_render_episode_writes_a_video_or_says_why_not(tmp_path):
    from torch_lpmppi.gym.cli import render_episode

    env = _swimmer()
    with lp.gym.Agent.from_env(env, "mppi", seed=0, **SMALL) as agent:
        ep = lp.gym.run_episode(agent, env, seed=2, max_steps=5)
    env.close()
    try:
        path = render_episode("Swimmer-v5", {}, ep, tmp_path / "swim.mp4", size=(48, 64))
    except RuntimeError as exc:  # no OpenGL context in this process
        assert "set MUJOCO_GL=egl or MUJOCO_GL=osmesa" in str(exc)
    else:
        assert path.suffix in (".mp4", ".gif") and path.stat().st_size > 500
    ep.actions[2] += 0.5  # not the episode any more: the replay must notice
    with pytest.raises(RuntimeError, match="differs|MUJOCO_GL"):
        render_episode("Swimmer-v5", {}, ep, tmp_path / "other.mp4", size=(48, 64))


@pytest.mark.slow
def test_cli_video_or_a_clear_message(tmp_path):
    """The command in a fresh process with MUJOCO_GL=egl (about 30 s on a loaded machine:
    imports)."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch_lpmppi.gym",
            "Swimmer-v5",
            "--steps",
            "6",
            "--horizon",
            "4",
            "--samples",
            "4",
            "--threads",
            "1",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    videos = list(tmp_path.glob("Swimmer-v5_lpmppi_seed0.*[4f]"))
    assert videos or "no video: MuJoCo cannot render here" in p.stdout, p.stdout
    if videos:
        assert videos[0].stat().st_size > 1000 and "video:" in p.stdout


def test_nan_smoothness_of_short_episodes():
    mssd, msgfd = lp.gym.smoothness(np.zeros((2, 1)))
    assert math.isnan(mssd) and math.isnan(msgfd)


def test_rl_zoo3_time_limit_patch_is_accepted():
    """rl_zoo3 patches Gymnasium's TimeLimit process-wide on import; an env made after that is
    still planned for (the patch changes only the truncation flag)."""
    pytest.importorskip("rl_zoo3")
    import rl_zoo3.gym_patches  # noqa: F401  (the patch)

    env = gym.make("Swimmer-v5")
    assert type(env).__name__ == "PatchedTimeLimit"
    lp.gym.check_wrappers(env)
    env.close()
