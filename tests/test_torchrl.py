"""The torchrl planner and policy against the library controller and torchrl's own rollout."""

from __future__ import annotations

import pytest
import torch

torchrl = pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402
from tensordict.nn import TensorDictModuleBase  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import Bounded, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase, InitTracker, PendulumEnv, SerialEnv, StepCounter, TransformedEnv  # noqa: E402

import torch_lpmppi as lp  # noqa: E402
from torch_lpmppi.integrations.torchrl import ControllerPolicy, EnvTrajectoryModel, LPMPPIPlanner  # noqa: E402

DT = 0.1


def step(x, u):
    """Double integrator (position, velocity), the torch step form of :class:`LinearEnv`."""
    return x + DT * torch.cat([x[:, 1:], u], dim=1)


def cost(x, u):
    return x[:, 0] ** 2 + 0.1 * x[:, 1] ** 2 + 0.01 * u[:, 0] ** 2


class LinearEnv(EnvBase):
    """The same double integrator as a stateless torchrl env; reward = -cost before the step.

    ``done`` is raised once ``|position| > done_above``, to test the post-done masking.
    """

    batch_locked = False

    def __init__(self, done_above: float = float("inf"), batch_size=()):
        super().__init__(batch_size=torch.Size(batch_size))
        shape = self.batch_size
        self.observation_spec = Composite(observation=Unbounded((*shape, 2)), shape=shape)
        self.action_spec = Bounded(-1.0, 1.0, (*shape, 1))
        self.reward_spec = Unbounded((*shape, 1))
        self.done_above = done_above
        self._gen = torch.Generator().manual_seed(0)

    def _reset(self, tensordict):
        shape = self.batch_size if tensordict is None else tensordict.batch_size
        obs = 2.0 * torch.rand(*shape, 2, generator=self._gen) - 1.0
        done = torch.zeros(*shape, 1, dtype=torch.bool)
        return TensorDict(
            {"observation": obs, "done": done, "terminated": done.clone()}, batch_size=shape
        )

    def _step(self, tensordict):
        x, u = tensordict["observation"], tensordict["action"]
        shape = x.shape[:-1]
        flat_x, flat_u = x.reshape(-1, 2), u.reshape(-1, 1)
        reward = -cost(flat_x, flat_u).reshape(*shape, 1)
        nxt = step(flat_x, flat_u).reshape(*shape, 2)
        done = nxt[..., :1].abs() > self.done_above
        return TensorDict(
            {"observation": nxt, "reward": reward, "done": done, "terminated": done.clone()},
            batch_size=tensordict.batch_size,
        )

    def _set_seed(self, seed):
        self._gen.manual_seed(int(seed or 0))


def test_trajectory_model_matches_torchrl_rollout():
    """Costs of given sequences = minus the summed rewards of torchrl's own ``env.rollout``."""
    env = PendulumEnv()
    state = env.reset(env.gen_params(batch_size=[3]))
    U = 2.0 * torch.rand(3, 4, 12, 1, generator=torch.Generator().manual_seed(1)) - 1.0
    costs = EnvTrajectoryModel(env)(state, U)
    for b in range(3):
        for n in range(4):
            td = env.rollout(
                12, policy=_Replay(U[b, n]), tensordict=state[b].clone(), auto_reset=False
            )
            assert costs[b, n] == pytest.approx(
                -float(td["next", "reward"].sum()), rel=1e-5, abs=1e-4
            )


class _Replay(TensorDictModuleBase):
    """A policy that plays a fixed action sequence."""

    def __init__(self, actions):
        super().__init__()
        self.in_keys, self.out_keys, self.actions, self.t = [], ["action"], actions, 0

    def forward(self, td):
        td.set("action", self.actions[self.t])
        self.t += 1
        return td


def test_trajectory_model_ignores_rewards_after_done():
    env = LinearEnv(done_above=0.5)
    state = TensorDict({"observation": torch.tensor([[0.45, 1.0]])}, batch_size=[1])
    U = torch.zeros(1, 1, 6, 1)
    x, expected, alive = state["observation"].clone(), 0.0, True
    for _ in range(6):  # by hand: the step that crosses 0.5 counts, later steps do not
        r = -float(cost(x, U[0, 0, :1]))
        expected += r if alive else 0.0
        x = step(x, U[0, 0, :1])
        alive = alive and abs(float(x[0, 0])) <= 0.5
    assert not alive
    assert float(EnvTrajectoryModel(env)(state, U)) == pytest.approx(-expected, rel=1e-6)


def test_trajectory_model_nan_reward_gives_nan_cost():
    env = LinearEnv()
    state = TensorDict(
        {"observation": torch.tensor([[float("nan"), 0.0], [0.1, 0.0]])}, batch_size=[2]
    )
    costs = EnvTrajectoryModel(env)(state, torch.zeros(2, 3, 4, 1))
    assert torch.isnan(costs[0]).all() and torch.isfinite(costs[1]).all()


@pytest.mark.parametrize("sampler", [lp.White(0.5), lp.LowPass(0.5, cutoff_hz=1.0, order=2, dt=DT)])
def test_planner_equals_library_controller(sampler):
    """Closed loop through the torchrl env = the step-form controller on the same dynamics and
    seed."""
    env = LinearEnv(batch_size=[2])
    planner = LPMPPIPlanner(
        LinearEnv(),
        planning_horizon=15,
        num_candidates=64,
        sampler=sampler,
        temperature=0.5,
        optim_steps=2,
        batch_size=2,
        seed=3,
    )
    ref = lp.MPPI(
        step,
        cost,
        nu=1,
        horizon=15,
        num_samples=64,
        sampler=sampler,
        temperature=0.5,
        iterations=2,
        batch_size=2,
        u_min=-1.0,
        u_max=1.0,
        seed=3,
    )
    td = env.reset()
    x = td["observation"].clone()
    for _ in range(5):
        td = planner(td)
        u_ref = ref(x)
        torch.testing.assert_close(td["action"], u_ref, rtol=1e-5, atol=1e-5)
        td = env.step(td)["next"]
        x = step(x, u_ref)


def test_planner_errors():
    with pytest.raises(ValueError, match="batch_locked"):
        LPMPPIPlanner(_Locked(), 10, 8)
    with pytest.raises(ValueError, match="batch_size=()"):
        LPMPPIPlanner(LinearEnv(batch_size=[2]), 10, 8)
    env = LinearEnv()
    planner = LPMPPIPlanner(env, planning_horizon=5, num_candidates=4, batch_size=2)
    with pytest.raises(ValueError, match="batch_size=3"):
        planner(LinearEnv(batch_size=[3]).reset())
    with pytest.raises(ValueError, match="u_min"):
        LPMPPIPlanner(env, planning_horizon=5, num_candidates=4, u_min=-2.0)


class _Locked(LinearEnv):
    batch_locked = True


def test_planner_without_warm_start_starts_afresh():
    """``warm_start=False``: every call plans from the initial plan, like torchrl's planner."""
    env = LinearEnv()
    td = env.reset()
    cold = LPMPPIPlanner(env, planning_horizon=10, num_candidates=16, warm_start=False, seed=0)
    ref = lp.MPPI(step, cost, nu=1, horizon=10, num_samples=16, u_min=-1.0, u_max=1.0, seed=0)
    x = td["observation"].reshape(1, 2)
    for _ in range(2):
        action = cold(td.clone())["action"]
        ref.reset()
        torch.testing.assert_close(action.reshape(1, 1), ref.plan(x).action, rtol=1e-5, atol=1e-5)


def test_policy_in_collector_resets_rows_at_episode_starts():
    """A collector over two envs whose episodes end at different steps: at every step, the rows
    whose ``is_init`` is set plan from the initial plan, the others from their shifted warm start
    (also after the collector's own build-time call of the policy)."""

    def make(max_steps):
        return lambda: TransformedEnv(LinearEnv(), StepCounter(max_steps=max_steps))

    env = TransformedEnv(SerialEnv(2, [make(3), make(5)]), InitTracker())
    env.set_seed(0)
    ctrl = lp.LPMPPI(
        step,
        cost,
        nu=1,
        horizon=10,
        num_samples=32,
        sigma=0.5,
        cutoff_hz=1.0,
        dt=DT,
        batch_size=2,
        u_min=-1.0,
        u_max=1.0,
        seed=7,
    )
    entry, after, plan = [], [], ctrl.plan

    def recording_plan(state, **kwargs):
        entry.append(ctrl.nominal.clone())
        result = plan(state, **kwargs)
        after.append(result.controls.clone())  # the plan before the shift
        return result

    ctrl.plan = recording_plan
    collector = Collector(env, ControllerPolicy(ctrl), frames_per_batch=24, total_frames=24)
    data = next(iter(collector))
    collector.shutdown()
    is_init = data["is_init"].reshape(2, -1)  # (2 envs, 12 steps)
    assert (
        is_init[0].sum() >= 3 and is_init[1].sum() >= 2 and not torch.equal(is_init[0], is_init[1])
    )
    T = is_init.shape[1]
    entry, after = entry[-T:], after[-(T + 1) :]  # the frames are the last T calls
    for t in range(T):
        shifted = torch.cat(
            [after[t][:, 1:], torch.zeros_like(after[t][:, :1])], dim=1
        )  # shift_fill "zero"
        for b in range(2):
            expected = ctrl.plan_init[b] if is_init[b, t] else shifted[b]
            torch.testing.assert_close(entry[t][b], expected)


def test_benchmark_reports_every_planner_and_the_floor(tmp_path):
    from benchmarks import torchrl_planner

    out = tmp_path / "torchrl.json"
    rows = torchrl_planner.main(
        [
            "--num-candidates",
            "8",
            "--horizon",
            "4",
            "--reps",
            "2",
            "--episodes",
            "1",
            "--steps",
            "3",
            "--no-progress",
            "--json",
            str(out),
        ]
    )
    names = {r["planner"] for r in rows}
    assert names == {
        "torchrl MPPIPlanner",
        "LPMPPIPlanner, white",
        "LPMPPIPlanner, low-pass",
        "bare env _step loop (floor)",
    }
    for r in rows:
        assert r["ms"] > 0 and r["vs_torchrl"] > 0
        if r["planner"] != "bare env _step loop (floor)":
            assert len(r["returns"]) == 1 and r["return_mean"] < 0  # pendulum rewards are <= 0
    assert "torchrl" in out.read_text()
    with pytest.raises(ValueError, match="num-candidates"):
        torchrl_planner.main(["--num-candidates", "1", "--no-progress"])
