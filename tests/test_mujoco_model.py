"""MujocoModel against Gymnasium's own env.step: per-step rewards and termination flags."""

import subprocess
import sys

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium")

from torch_lpmppi.models.mujoco import SUPPORTED_ENVS, MujocoModel  # noqa: E402

H = 25
WARMUP = 15


@pytest.fixture(scope="module", params=SUPPORTED_ENVS)
def model(request):
    m = MujocoModel(request.param, num_threads=2)
    yield m
    m.close()


def _replay(model, env, seed, warmup_actions, actions):
    """env.step's rewards and terminated flags for ``actions (H, nu)`` after reset + warmup."""
    env.reset(seed=seed)
    for a in warmup_actions:
        env.step(a)
    rewards, terms, contact = [], [], []
    for a in actions:
        _, r, term, _, info = env.step(a)
        rewards.append(r)
        terms.append(term)
        contact.append(info.get("reward_contact", 0.0))
        if term:
            break
    _replay.contact = np.array(contact)
    return np.array(rewards), np.array(terms)


@pytest.mark.parametrize("phase", ["reset", "mid-episode"])
def test_step_rewards_equal_env_step(model, phase):
    env = model.make_env()
    rng = np.random.default_rng(123)
    seed = 7
    warmup = rng.uniform(
        model.u_low, model.u_high, (WARMUP if phase == "mid-episode" else 0, model.nu)
    )
    env.reset(seed=seed)
    for a in warmup:
        env.step(a)
    state = model.get_state(env)
    start_x = model.start_x(env)
    warm = model.get_warmstart(env)
    # two sequences inside the box, one partly outside it (MuJoCo clamps, the cost does not)
    U = rng.uniform(model.u_low, model.u_high, (1, 3, H, model.nu))
    U[0, 2] *= 1.3
    rewards, terminated = model.step_rewards(
        state[None], torch.from_numpy(U), start_x=[start_x], warmstart=warm[None]
    )
    assert rewards.shape == (1, 3, H) and rewards.dtype == torch.float64
    assert terminated.shape == (1, 3, H) and terminated.dtype == torch.bool
    contact_steps = 0
    for j in range(3):
        ref_r, ref_t = _replay(model, env, seed, warmup, U[0, j])
        contact_steps += int(np.count_nonzero(_replay.contact))
        k = len(ref_r)
        got_r = rewards[0, j, :k].numpy()
        np.testing.assert_allclose(
            got_r, ref_r, rtol=1e-6, atol=1e-9, err_msg=f"{model.env_id} {phase} seq {j}"
        )
        np.testing.assert_array_equal(terminated[0, j, :k].numpy(), ref_t)
    print(f"{model.env_id} {phase}: {contact_steps} compared steps with a nonzero contact cost")
    if "cfrc_ext" in model.terms.derived:
        assert contact_steps > 0, "the comparison must exercise the contact cost"
    env.close()


def test_rollout_is_minus_the_episode_return(model):
    """J over a batch of 2 start states equals minus the (termination-truncated) env return."""
    env = model.make_env()
    rng = np.random.default_rng(5)
    states, refs = [], []
    for seed in (0, 1):
        env.reset(seed=seed)
        states.append(model.get_state(env))
    U32 = torch.from_numpy(rng.uniform(model.u_low, model.u_high, (2, 4, 12, model.nu))).float()
    J = model.rollout(np.stack(states), U32)  # float32 controls, as the controller passes them
    U = U32.double().numpy()
    assert J.shape == (2, 4) and J.dtype == torch.float32  # the costs follow U's dtype
    J64 = model.rollout(np.stack(states), torch.from_numpy(U))
    assert J64.dtype == torch.float64
    torch.testing.assert_close(
        J, J64.float(), rtol=0, atol=0
    )  # float64 work, one rounding at the end
    for b, seed in enumerate((0, 1)):
        for i in range(4):
            r, _ = _replay(model, env, seed, [], U[b, i])
            refs.append(-r.sum())
    np.testing.assert_allclose(J64.numpy().ravel(), np.array(refs), rtol=1e-6, atol=1e-8)
    env.close()


def test_mid_episode_default_start_is_a_constant_shift():
    """Without start_x the first forward reward differs from env.step by the same amount for
    every sample."""
    m = MujocoModel("Ant-v5", num_threads=1)
    env = m.make_env()
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, m.nu))
    s = m.get_state(env)
    U = torch.from_numpy(rng.uniform(-1, 1, (1, 5, 4, m.nu)))
    exact = m.rollout(s[None], U, start_x=[m.start_x(env)])
    plain = m.rollout(s[None], U)
    shift = (plain - exact).numpy()
    assert np.ptp(shift) < 1e-9
    assert abs(shift[0, 0]) > 1e-6  # Gymnasium's position really is stale (RK4 stage)
    m.close()
    env.close()


def test_terminal_cost_and_device_dtype():
    m = MujocoModel("HalfCheetah-v5", num_threads=1, terminal_cost=lambda x: x[..., 1] * 0 + 2.0)
    env = m.make_env()
    env.reset(seed=0)
    s = torch.from_numpy(m.get_state(env))[None]
    U = torch.zeros(1, 3, 5, m.nu)
    base = MujocoModel("HalfCheetah-v5", num_threads=1).rollout(s, U)
    J = m.rollout(s, U)
    torch.testing.assert_close(J, base + 2.0)
    assert m.nu == 6 and m.frame_skip == 5 and abs(m.dt - 0.05) < 1e-12
    np.testing.assert_array_equal(m.u_low, -np.ones(6))
    m.close()
    env.close()


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="env_id"):
        MujocoModel("NoSuchEnv-v0")
    with pytest.raises(ValueError, match="not a MuJoCo environment"):
        MujocoModel("CartPole-v1")
    with pytest.raises(ValueError, match="without a reward model"):
        MujocoModel("Reacher-v5")
    with pytest.raises(ValueError, match="env_kwargs"):
        MujocoModel("Hopper-v5", no_such_kwarg=1.0)
    with pytest.raises(ValueError, match="num_threads"):
        MujocoModel("Swimmer-v5", num_threads=0)
    m = MujocoModel("Swimmer-v5", num_threads=1)
    with pytest.raises(ValueError, match="U must have shape"):
        m.rollout(np.zeros((1, m.nstate)), torch.zeros(1, 2, 3, m.nu + 1))
    with pytest.raises(ValueError, match="state must have shape"):
        m.rollout(np.zeros((2, m.nstate)), torch.zeros(1, 2, 3, m.nu))
    m.close()


def test_package_imports_without_mujoco():
    code = (
        "import sys; import torch_lpmppi as lp; assert 'mujoco' not in sys.modules and "
        "'gymnasium' not in sys.modules;"
        "from torch_lpmppi.models import MujocoModel; assert 'mujoco' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    "env_id, kwargs",
    [
        (
            "Ant-v5",
            dict(
                forward_reward_weight=2.0,
                ctrl_cost_weight=0.1,
                contact_cost_weight=1e-3,
                contact_force_range=(-0.5, 0.5),
                healthy_z_range=(0.3, 0.9),
                main_body="torso",
            ),
        ),
        (
            "Humanoid-v5",
            dict(contact_cost_weight=1e-5, contact_cost_range=(-np.inf, 0.05), healthy_reward=2.0),
        ),
        ("Hopper-v5", dict(healthy_angle_range=(-0.1, 0.1), terminate_when_unhealthy=False)),
    ],
)
def test_env_kwargs_are_honoured(env_id, kwargs):
    m = MujocoModel(env_id, num_threads=2, **kwargs)
    env = m.make_env()
    assert env.unwrapped._ctrl_cost_weight == m.terms.ctrl_cost_weight
    env.reset(seed=11)
    s = m.get_state(env)
    rng = np.random.default_rng(2)
    U = rng.uniform(m.u_low, m.u_high, (1, 2, 20, m.nu))
    rewards, terminated = m.step_rewards(s[None], torch.from_numpy(U))
    for j in range(2):
        ref_r, ref_t = _replay(m, env, 11, [], U[0, j])
        np.testing.assert_allclose(rewards[0, j, : len(ref_r)].numpy(), ref_r, rtol=1e-6, atol=1e-9)
        np.testing.assert_array_equal(terminated[0, j, : len(ref_r)].numpy(), ref_t)
    if not kwargs.get("terminate_when_unhealthy", True):
        assert not terminated.any()
    m.close()
    env.close()


def test_making_half_cheetah_prints_no_upstream_deprecation_and_writes_no_log(
    tmp_path, monkeypatch, capfd
):
    import mujoco

    from torch_lpmppi.models.gym_env import _forward_mujoco_warning, gym_make

    monkeypatch.chdir(tmp_path)
    m = MujocoModel("HalfCheetah-v5", num_threads=1)
    m.make_env().close()
    m.close()
    gym_make("HalfCheetah-v5").close()
    out, err = capfd.readouterr()
    assert "settotalmass" not in out + err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert mujoco.get_mju_user_warning() is None  # the default handler is back
    # Without the filter, gymnasium.make prints the warning (so the check above can fail).
    import gymnasium

    gymnasium.make("HalfCheetah-v5").close()
    out, err = capfd.readouterr()
    assert "settotalmass" in out + err
    # Any other MuJoCo warning reaches the user as a Python warning.
    with pytest.warns(RuntimeWarning, match="MuJoCo: something else"):
        _forward_mujoco_warning("something else went wrong")


def test_each_reward_family_is_the_class_gymnasium_registers_for_its_id():
    """The families' ids and exact classes agree with Gymnasium's registry, and terms_for picks
    the family of a made env with Gymnasium's default weights."""
    import gymnasium

    from torch_lpmppi.models.gym_env import gym_make
    from torch_lpmppi.models.mujoco import terms_for
    from torch_lpmppi.models.mujoco.rewards import FAMILIES

    assert SUPPORTED_ENVS == tuple(f.env_id for f in FAMILIES)
    for family in FAMILIES:
        module, name = gymnasium.spec(family.env_id).entry_point.split(":")
        assert (module, name) == (
            f"gymnasium.envs.mujoco.{family.env_class[0]}",
            family.env_class[1],
        )
        env = gym_make(family.env_id)
        terms = terms_for(env)
        assert type(terms) is family
        assert terms.ctrl_cost_weight == env.unwrapped._ctrl_cost_weight
        env.close()
