"""torch_lpmppi.compat.pytorch_mppi against the real pytorch_mppi package.

For each feature both get the *same sampled noise* (injected into both) and must compute the same
weights ``omega`` and the same updated plan; then both run closed loop on a pendulum swing-up and
a 2-D goal-reaching problem over several seeds and must reach the same quality.
"""

import math
import types

import numpy as np
import pytest
import torch

import torch_lpmppi as lp
from torch_lpmppi.compat import pytorch_mppi as compat

pm = pytest.importorskip("pytorch_mppi")
pm_module = pytest.importorskip("pytorch_mppi.mppi")

PEND = lp.models.Pendulum()
K, T = 24, 8


def pend_dyn(x, u):
    return PEND.dynamics(x, u)


def pend_cost(x, u):
    return PEND.cost(x, u)


def point_dyn(x, u):
    return x + 0.1 * u


def point_cost(x, u):
    return ((x - torch.tensor([1.0, 1.0], dtype=x.dtype)) ** 2).sum(1) + 1e-3 * (u**2).sum(1)


def make_pair(cls, *args, **kw):
    torch.manual_seed(0)
    ref = getattr(pm_module, cls)(*args, **kw)
    torch.manual_seed(0)
    ours = getattr(compat, cls)(*args, **kw)
    return ref, ours


def noise_shape(ref):
    if isinstance(ref, pm_module.KMPPI):
        return (ref.K, ref.num_support_pts, ref.nu)
    return (ref.K, ref.T, ref.nu)


def step_both(ref, ours, state, gen, shift=True, scale=1.0, info=None):
    """One command of each with the same injected noise; returns both actions."""
    e = (
        scale
        * torch.randn(noise_shape(ref), generator=gen, dtype=ref.dtype)
        @ torch.linalg.cholesky(ref.noise_sigma).T
    )
    e = e + ref.noise_mu
    ref._sample_noise = lambda shape, e=e: e.clone()
    batched = isinstance(ref, pm_module.MPPI_Batched)
    eps = e.unsqueeze(0).expand(ref.N, *e.shape) if batched else e.unsqueeze(0)
    ours.controller.sample_perturbations = lambda eps=eps: eps.clone()
    if batched:
        return ref.command(state, shift), ours.command(state, shift)
    a = ref.command(state, shift_nominal_trajectory=shift, info=info)
    b = ours.command(state, shift_nominal_trajectory=shift, info=info)
    return a, b


def assert_same(ref, ours, a, b):
    torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-9)
    if not isinstance(ref, pm_module.MPPI_Batched):
        torch.testing.assert_close(ours.omega, ref.omega, rtol=1e-8, atol=1e-12)
        torch.testing.assert_close(ours.cost_total, ref.cost_total, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(ours.U, ref.U, rtol=1e-9, atol=1e-9)


def base(nu=1, **kw):
    sigma = (
        torch.eye(nu, dtype=torch.float64)
        if nu == 1
        else torch.tensor([[1.0, 0.3], [0.3, 0.5]], dtype=torch.float64)
    )
    return dict(nx=2, noise_sigma=sigma, num_samples=K, horizon=T, lambda_=0.5, **kw)


FEATURES = {
    "plain": dict(),
    "u_max only (symmetric)": dict(u_max=torch.tensor([1.5], dtype=torch.float64)),
    "u_min and u_max": dict(
        u_min=torch.tensor([-1.0], dtype=torch.float64),
        u_max=torch.tensor([2.0], dtype=torch.float64),
    ),
    "u_scale": dict(u_scale=0.5, u_max=torch.tensor([3.0], dtype=torch.float64)),
    "u_init fill": dict(u_init=torch.tensor([0.4], dtype=torch.float64)),
    "U_init": dict(U_init=torch.linspace(-1, 1, T, dtype=torch.float64)[:, None]),
    "noise_mu": dict(noise_mu=torch.tensor([0.2], dtype=torch.float64)),
    "noise_abs_cost": dict(noise_abs_cost=True),
    "sample_null_action": dict(
        sample_null_action=True, u_max=torch.tensor([2.0], dtype=torch.float64)
    ),
    "u_per_command": dict(u_per_command=3),
    "step_dependent": dict(step_dependent_dynamics=True),
    "terminal_state_cost": dict(
        terminal_state_cost=lambda s, a: 5.0 * (s[..., -1, 0] ** 2) + (a[..., 0] ** 2).sum(-1)
    ),
    "rollout_samples": dict(
        rollout_samples=3,
        rollout_var_cost=0.7,
        rollout_var_discount=0.9,
        terminal_state_cost=lambda s, a: s[..., -1, 1] ** 2,
    ),
}


def stepdep_dyn(x, u, t):
    return PEND.dynamics(x, u) + 0.01 * t


def stepdep_cost(x, u, t):
    return PEND.cost(x, u) * (1.0 + 0.1 * t)


def noisy_dyn(x, u):
    # "stochastic" but reproducible: each of the M*K rows gets its own offset (row order m-major)
    return (
        PEND.dynamics(x, u) + 0.01 * torch.arange(x.shape[0], dtype=x.dtype)[:, None] / x.shape[0]
    )


@pytest.mark.parametrize("feature", list(FEATURES))
def test_mppi_same_noise_same_weights_and_plan(feature):
    kw = base(**FEATURES[feature])
    dyn, cost = (
        (stepdep_dyn, stepdep_cost) if feature == "step_dependent" else (pend_dyn, pend_cost)
    )
    if feature == "rollout_samples":
        dyn = noisy_dyn
    ref, ours = make_pair("MPPI", dyn, cost, **kw)
    torch.testing.assert_close(
        ours.U, ref.U, rtol=1e-12, atol=1e-12
    )  # same initial draw from the global RNG
    gen = torch.Generator().manual_seed(1)
    x = torch.tensor([2.5, 0.3], dtype=torch.float64)
    for i in range(4):
        a, b = step_both(ref, ours, x, gen, shift=i != 1)
        assert_same(ref, ours, a, b)
        x = PEND.dynamics(x[None], (a if a.ndim == 1 else a[0])[None])[0]
    if "terminal" in feature or feature == "rollout_samples":
        torch.testing.assert_close(ours.states, ref.states)


def test_mppi_full_covariance_and_per_sample_start_states():
    ref, ours = make_pair(
        "MPPI",
        point_dyn,
        point_cost,
        **base(nu=2, u_max=torch.tensor([1.0, 2.0], dtype=torch.float64)),
    )
    gen = torch.Generator().manual_seed(2)
    starts = torch.randn(K, 2, generator=gen, dtype=torch.float64)
    for state in (torch.zeros(2, dtype=torch.float64), starts, np.array([0.5, -0.5])):
        a, b = step_both(ref, ours, state, gen)
        assert_same(ref, ours, a, b)


def test_smppi_same_noise_same_weights_and_plan():
    kw = base(
        u_min=torch.tensor([-3.0], dtype=torch.float64),
        u_max=torch.tensor([4.0], dtype=torch.float64),
        action_max=torch.tensor([1.0], dtype=torch.float64),
        w_action_seq_cost=0.3,
        delta_t=0.1,
        sample_null_action=True,
        u_scale=2.0,
    )
    ref, ours = make_pair("SMPPI", pend_dyn, pend_cost, **kw)
    gen = torch.Generator().manual_seed(3)
    x = torch.tensor([2.5, 0.3], dtype=torch.float64)
    for _ in range(4):
        a, b = step_both(ref, ours, x, gen, scale=3.0)
        assert_same(ref, ours, a, b)
        torch.testing.assert_close(ours.get_action_sequence(), ref.get_action_sequence())
        x = PEND.dynamics(x[None], 2.0 * a[None])[0]


def test_kmppi_same_noise_same_weights_and_plan():
    kw = base(u_max=torch.tensor([2.0], dtype=torch.float64), num_support_pts=4)
    torch.manual_seed(0)
    ref = pm_module.KMPPI(pend_dyn, pend_cost, kernel=pm_module.RBFKernel(sigma=1.5), **kw)
    torch.manual_seed(0)
    ours = compat.KMPPI(pend_dyn, pend_cost, kernel=compat.RBFKernel(sigma=1.5), **kw)
    gen = torch.Generator().manual_seed(4)
    x = torch.tensor([2.5, 0.3], dtype=torch.float64)
    for _ in range(4):
        a, b = step_both(ref, ours, x, gen, scale=2.0)
        torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(ours.omega, ref.omega, rtol=1e-8, atol=1e-12)
        torch.testing.assert_close(ours.theta, ref.theta, rtol=1e-9, atol=1e-9)
        x = PEND.dynamics(x[None], a[None])[0]


def test_mppi_batched_shares_the_noise_and_matches():
    kw = base(num_envs=3, u_max=torch.tensor([2.0], dtype=torch.float64), u_scale=1.5)
    ref, ours = make_pair("MPPI_Batched", pend_dyn, pend_cost, **kw)
    torch.testing.assert_close(ours.U, ref.U)
    gen = torch.Generator().manual_seed(5)
    x = torch.tensor([[2.5, 0.3], [0.1, 0.0], [-3.0, 1.0]], dtype=torch.float64)
    for _ in range(3):
        a, b = step_both(ref, ours, x, gen)
        assert_same(ref, ours, a, b)


def test_methods_and_attributes_mirror_pytorch_mppi():
    ref, ours = make_pair(
        "MPPI",
        pend_dyn,
        pend_cost,
        **base(
            u_init=torch.tensor([0.3], dtype=torch.float64),
            u_max=torch.tensor([2.0], dtype=torch.float64),
        ),
    )
    assert ours.T == ref.T and ours.K == ref.K and ours.nu == ref.nu and ours.lambda_ == ref.lambda_
    torch.testing.assert_close(ours.u_min, ref.u_min.expand(1))
    torch.testing.assert_close(ours.u_init, ref.u_init)
    x = torch.tensor([1.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(
        ours.get_rollouts(x, num_rollouts=2), ref.get_rollouts(x, num_rollouts=2)
    )
    for horizon in (5, 11):
        ref.change_horizon(horizon)
        ours.change_horizon(horizon)
        assert ours.T == ref.T == horizon
        torch.testing.assert_close(ours.U, ref.U)
    ref.shift_nominal_trajectory()
    ours.shift_nominal_trajectory()
    torch.testing.assert_close(ours.U, ref.U)
    ours.U = torch.zeros(11, 1, dtype=torch.float64)
    assert torch.all(ours.controller.nominal == 0)
    ours.reset()
    assert ours.U.shape == (11, 1) and not torch.all(ours.U == 0)
    with pytest.raises(ValueError, match="noise_sigma is the covariance"):
        compat.MPPI(pend_dyn, pend_cost, 2, torch.eye(1), sampler=lp.LowPass(2.0, 3.0, 2, 0.05))


def closed_loop(mod, cls, problem, seed, lowpass=False):
    torch.manual_seed(seed)
    if problem == "pendulum":
        kw = dict(
            nx=2,
            noise_sigma=torch.eye(1),
            num_samples=100,
            horizon=20,
            lambda_=1.0,
            u_max=torch.tensor([2.0]),
        )
        dyn, cost, x, steps = pend_dyn, pend_cost, torch.tensor([math.pi, 0.0]), 80
    else:
        kw = dict(nx=2, noise_sigma=0.5 * torch.eye(2), num_samples=64, horizon=15, lambda_=0.05)
        dyn, cost, x, steps = point_dyn, point_cost, torch.zeros(2), 40
    if lowpass:
        kw["sampler"] = lp.LowPass(cutoff_hz=2.0, order=2, dt=0.05)
    ctrl = getattr(mod, cls)(dyn, cost, **kw)
    total = 0.0
    for _ in range(steps):
        u = ctrl.command(x)
        x = dyn(x[None], u[None])[0]
        total += float(cost(x[None], u[None]))
    return total / steps


@pytest.mark.parametrize("problem", ["pendulum", "goal"])
def test_closed_loop_quality_equals_pytorch_mppi_over_seeds(problem):
    seeds = range(4)
    ref = np.array([closed_loop(pm, "MPPI", problem, s) for s in seeds])
    ours = np.array([closed_loop(compat, "MPPI", problem, s) for s in seeds])
    spread = np.sqrt((ref.var(ddof=1) + ours.var(ddof=1)) / len(ref))
    assert abs(ours.mean() - ref.mean()) < max(3 * spread, 0.05 * ref.mean()), (ref, ours)
    # One added argument gives LP-MPPI; it must solve the task as well.
    lpm = np.array([closed_loop(compat, "MPPI", problem, s, lowpass=True) for s in seeds])
    assert lpm.mean() < 1.2 * ref.mean()


# -- the rest of pytorch_mppi 0.9's API: action_sequence, kernels, specific actions, compile ----
F64 = torch.float64


def vec(*values):
    return torch.tensor(values, dtype=F64)


def test_smppi_action_sequence_is_pytorch_mppis():
    kw = base(
        action_max=vec(1.0),
        w_action_seq_cost=0.3,
        delta_t=0.2,
        u_init=vec(0.2),
        U_init=torch.linspace(-0.5, 0.5, T, dtype=F64)[:, None],
    )
    ref, ours = make_pair("SMPPI", pend_dyn, pend_cost, **kw)
    torch.testing.assert_close(ours.action_sequence, ref.action_sequence)
    assert ours.get_action_sequence() is ours.action_sequence  # as in pytorch_mppi: one tensor
    gen = torch.Generator().manual_seed(6)
    x = vec(2.5, 0.3)

    def step(shift=True):
        a, b = step_both(ref, ours, x, gen, shift=shift, scale=2.0)
        torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(ours.action_sequence, ref.action_sequence, rtol=1e-9, atol=1e-9)
        torch.testing.assert_close(ours.U, ref.U, rtol=1e-9, atol=1e-9)

    for i in range(3):
        step(shift=i != 1)
    # assigning it: both continue from the same new action sequence
    new = torch.linspace(0.8, -0.8, T, dtype=F64)[:, None]
    ref.action_sequence, ours.action_sequence = new.clone(), new
    torch.testing.assert_close(ours.get_action_sequence(), new)
    step()
    # a horizon change keeps them equal (the extension repeats the last action, U gets u_init)
    for horizon in (5, 11):
        ref.change_horizon(horizon)
        ours.change_horizon(horizon)
        torch.testing.assert_close(ours.action_sequence, ref.action_sequence)
        torch.testing.assert_close(ours.U, ref.U)
        step()
    assert ours.get_action_sequence() is ours.action_sequence
    assert ours.action_sequence.shape == (11, 1)
    ref.shift_nominal_trajectory()
    ours.shift_nominal_trajectory()
    torch.testing.assert_close(ours.action_sequence, ref.action_sequence)
    with pytest.raises(ValueError, match=r"action_sequence must have shape \(T, nu\) = \(11, 1\)"):
        ours.action_sequence = torch.zeros(3, 1)


def sampler_class(base_cls, record=True):
    """A specific action sampler (subclass of ``base_cls``): two sequences from the state and the
    command's info, one beyond the bounds; its ``specific_dynamics`` uses every argument (and
    records its calls, unless ``record=False``: a growing list would recompile a compiled round)."""

    class Scripted(base_cls):
        def __init__(self):
            super().__init__()
            self.infos, self.calls = [], []

        def sample_trajectories(self, state, info):
            self.infos.append(info)
            x0 = float(state.reshape(-1)[0])
            first = torch.full((T, 1), -0.3 * x0 + info["bias"], dtype=F64)
            return torch.stack([first, torch.linspace(-3.0, 3.0, T, dtype=F64)[:, None]])

        def specific_dynamics(self, next_state, state, action, t):
            if record:
                self.calls.append((next_state.shape, state.shape, action.shape, t))
            out = next_state.clone()
            s = self.slice
            out[:, s, 1] = 0.9 * out[:, s, 1] + 0.01 * state[:, s, 0] + 0.001 * t * action[:, s, 0]
            return out

    return Scripted


SPECIFIC = {
    "MPPI": ("MPPI", dict(u_max=vec(2.0))),
    "MPPI null action, M=3, terminal": (
        "MPPI",
        dict(
            u_max=vec(2.0),
            sample_null_action=True,
            rollout_samples=3,
            rollout_var_cost=0.5,
            terminal_state_cost=lambda s, a: s[..., -1, 1] ** 2,
        ),
    ),
    "MPPI step-dependent, u_scale": (
        "MPPI",
        dict(step_dependent_dynamics=True, u_scale=0.5, u_max=vec(3.0)),
    ),
    "SMPPI null action": ("SMPPI", dict(action_max=vec(1.0), delta_t=0.1, sample_null_action=True)),
    "KMPPI": ("KMPPI", dict(u_max=vec(2.0), num_support_pts=4)),
}


@pytest.mark.parametrize("case", list(SPECIFIC))
def test_specific_action_sampler_plans_as_pytorch_mppi(case):
    cls, kw = SPECIFIC[case]
    dyn, cost = pend_dyn, pend_cost
    if kw.get("step_dependent_dynamics"):
        dyn, cost = stepdep_dyn, stepdep_cost
    if kw.get("rollout_samples", 1) > 1:
        dyn = noisy_dyn
    theirs = sampler_class(pm_module.SpecificActionSampler)()
    mine = sampler_class(compat.SpecificActionSampler)()
    torch.manual_seed(0)
    ref = getattr(pm_module, cls)(dyn, cost, specific_action_sampler=theirs, **base(**kw))
    torch.manual_seed(0)
    ours = getattr(compat, cls)(dyn, cost, specific_action_sampler=mine, **base(**kw))
    assert ours.specific_action_sampler is mine
    gen = torch.Generator().manual_seed(7)
    x = vec(2.5, 0.3)
    for i in range(3):
        a, b = step_both(ref, ours, x, gen, shift=i != 1, scale=2.0, info={"bias": 0.1 * i})
        assert_same(ref, ours, a, b)
        assert (mine.start_idx, mine.end_idx) == (theirs.start_idx, theirs.end_idx)
        assert mine.slice == theirs.slice
        x = PEND.dynamics(x[None], (kw.get("u_scale", 1.0) * a)[None])[0]
    assert mine.infos == theirs.infos == [{"bias": 0.0}, {"bias": 0.1}, {"bias": 0.2}]
    assert mine.calls == theirs.calls and len(mine.calls) == 3 * T
    if "terminal_state_cost" in kw:
        torch.testing.assert_close(ours.states, ref.states)
    start = int(kw.get("sample_null_action", False))
    assert mine.slice == slice(start, start + 2)


def test_specific_action_sampler_with_per_sample_start_states():
    # rollout_samples > 1: pytorch_mppi passes the start states as specific_dynamics' ``state``
    kw = base(
        u_max=vec(2.0),
        rollout_samples=3,
        rollout_var_cost=0.3,
        terminal_state_cost=lambda s, a: s[..., -1, 0] ** 2,
    )
    theirs = sampler_class(pm_module.SpecificActionSampler)()
    mine = sampler_class(compat.SpecificActionSampler)()
    torch.manual_seed(0)
    ref = pm_module.MPPI(noisy_dyn, pend_cost, specific_action_sampler=theirs, **kw)
    torch.manual_seed(0)
    ours = compat.MPPI(noisy_dyn, pend_cost, specific_action_sampler=mine, **kw)
    gen = torch.Generator().manual_seed(13)
    starts = torch.randn(K, 2, generator=gen, dtype=F64)
    for i in range(3):
        a, b = step_both(ref, ours, starts, gen, info={"bias": 0.0})
        assert_same(ref, ours, a, b)
    torch.testing.assert_close(ours.states, ref.states)
    assert mine.calls == theirs.calls and mine.calls[0][:2] == ((3, K, 2), (3, K, 2))


def test_specific_action_sampler_errors():
    class Fixed(compat.SpecificActionSampler):
        def __init__(self, actions):
            super().__init__()
            self.actions = actions

        def sample_trajectories(self, state, info):
            return self.actions

    def make(sampler, **kw):
        return compat.MPPI(pend_dyn, pend_cost, specific_action_sampler=sampler, **base(**kw))

    x = torch.zeros(2, dtype=F64)
    with pytest.raises(ValueError, match=r"= \(n, 8, 1\) action sequences, got shape \(2, 9, 1\)"):
        make(Fixed(torch.zeros(2, T + 1, 1))).command(x)
    with pytest.raises(ValueError, match="returned 24 sequences, but only 23 of num_samples=24"):
        make(Fixed(torch.zeros(K, T, 1)), sample_null_action=True).command(x)
    fits = make(Fixed(torch.zeros(K * T)))
    fits.command(x)  # K sequences fill every sample (as in pytorch_mppi, reshaped to (n, T, nu))
    assert fits.specific_action_sampler.slice == slice(0, K)
    with pytest.raises(ValueError, match="lacks sample_trajectories, specific_dynamics, register_"):
        make(object())
    with pytest.raises(NotImplementedError, match="sample_trajectories"):
        make(compat.SpecificActionSampler()).command(x)
    make(pm_module.SpecificActionSampler())  # pytorch_mppi's own class is accepted as it is


@pytest.mark.parametrize("sigma", [0.0, 0.7, 1, 3.0])
def test_rbf_kernel_is_callable_as_in_pytorch_mppi(sigma):
    gen = torch.Generator().manual_seed(8)
    t = torch.randn(6, 2, generator=gen, dtype=F64)
    tk = torch.randn(4, 2, generator=gen, dtype=F64)
    k = compat.RBFKernel(sigma=sigma)(t, tk)
    torch.testing.assert_close(k, pm_module.RBFKernel(sigma=sigma)(t, tk), rtol=1e-15, atol=0)
    loop = [
        [math.exp(-float(((t[i] - tk[j]) ** 2).sum()) / (1e-8 + 2 * sigma**2)) for j in range(4)]
        for i in range(6)
    ]
    torch.testing.assert_close(k, torch.tensor(loop, dtype=F64), rtol=1e-13, atol=0)
    assert isinstance(compat.RBFKernel(), compat.TimeKernel)
    with pytest.raises(NotImplementedError):
        compat.TimeKernel()(t, tk)


def test_kmppi_deparameterize_matches_pytorch_mppi():
    kw = base(u_max=vec(2.0), num_support_pts=3)
    torch.manual_seed(0)
    ref = pm_module.KMPPI(pend_dyn, pend_cost, kernel=pm_module.RBFKernel(sigma=2.0), **kw)
    torch.manual_seed(0)
    ours = compat.KMPPI(pend_dyn, pend_cost, kernel=compat.RBFKernel(sigma=2.0), **kw)
    torch.testing.assert_close(ours.Tk, ref.Tk)
    torch.testing.assert_close(ours.Hs, ref.Hs)

    def same(got, want):
        for g, w in zip(got, want):
            torch.testing.assert_close(g, w, rtol=1e-10, atol=1e-12)

    gen = torch.Generator().manual_seed(9)
    theta = torch.randn(3, 1, generator=gen, dtype=F64)
    single = "deparameterize_to_trajectory_single"
    same(getattr(ours, single)(theta), getattr(ref, single)(theta))
    thetas = torch.randn(K, 3, 1, generator=gen, dtype=F64)
    u, k = ours.deparameterize_to_trajectory_batch(thetas)
    assert u.shape == (K, T, 1) and k.shape == (K, T, 3)
    same((u, k), ref.deparameterize_to_trajectory_batch(thetas))
    t = torch.linspace(0, T - 1, 15, dtype=F64)
    tk = ref.Tk[0]
    same(ours.do_kernel_interpolation(t, tk, theta), ref.do_kernel_interpolation(t, tk, theta))
    with pytest.raises(ValueError, match=r"theta must have shape \(3, 1\)"):
        ours.deparameterize_to_trajectory_single(torch.zeros(4, 1))
    with pytest.raises(ValueError, match=r"theta must have shape \(24, 3, 1\)"):
        ours.deparameterize_to_trajectory_batch(theta)
    # after planning, the plan is the deparameterized support values (as in pytorch_mppi)
    x = vec(2.5, 0.3)
    for _ in range(2):
        a, b = step_both(ref, ours, x, gen, scale=2.0)
        torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-9)
    plan, _ = ours.deparameterize_to_trajectory_single(ours.theta)
    torch.testing.assert_close(plan, ours.U, rtol=0, atol=0)
    torch.testing.assert_close(ours.U, ref.U, rtol=1e-9, atol=1e-9)


class Laplace(pm_module.TimeKernel):
    """A kernel a pytorch_mppi user wrote: ``exp(-|t - t'| / 2)``."""

    def __call__(self, t, tk):
        return torch.exp(-torch.cdist(t, tk, p=1) / 2.0)


class OurLaplace(compat.TimeKernel):
    def __call__(self, t, tk):
        return torch.exp(-(t[:, None] - tk).abs().sum(-1) / 2.0)


def test_kmppi_plans_with_a_users_time_kernel():
    kw = base(u_max=vec(2.0), num_support_pts=4)
    for kernel in (Laplace(), OurLaplace()):
        torch.manual_seed(0)
        ref = pm_module.KMPPI(pend_dyn, pend_cost, kernel=Laplace(), **kw)
        torch.manual_seed(0)
        ours = compat.KMPPI(pend_dyn, pend_cost, kernel=kernel, **kw)
        gen = torch.Generator().manual_seed(10)
        x = vec(2.5, 0.3)
        for _ in range(3):
            a, b = step_both(ref, ours, x, gen, scale=2.0)
            torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-9)
            torch.testing.assert_close(ours.omega, ref.omega, rtol=1e-8, atol=1e-12)
            torch.testing.assert_close(ours.theta, ref.theta, rtol=1e-9, atol=1e-9)
            x = PEND.dynamics(x[None], a[None])[0]
    with pytest.raises(ValueError, match="kernel must be a TimeKernel"):
        compat.KMPPI(pend_dyn, pend_cost, kernel="rbf", **kw)
    with pytest.raises(ValueError, match=r"num_support_pts must be an integer in \[2, horizon=8\]"):
        compat.KMPPI(pend_dyn, pend_cost, **base(num_support_pts=1))
    with pytest.raises(ValueError, match="ill-conditioned"):
        compat.KMPPI(pend_dyn, pend_cost, kernel=compat.RBFKernel(8.0), **base(num_support_pts=8))


class Pendulum:
    """A gym-style pendulum (``unwrapped.state``, ``step``, ``render``) that records its renders."""

    def __init__(self):
        self.unwrapped = types.SimpleNamespace(state=np.array([math.pi, 0.0]))
        self.renders = 0

    def step(self, u):
        x = torch.as_tensor(self.unwrapped.state)[None]
        u = torch.as_tensor(u, dtype=x.dtype)[None]
        self.unwrapped.state = PEND.dynamics(x, u)[0].numpy()
        return self.unwrapped.state, -float(PEND.cost(x, u)[0]), False, {}

    def render(self):
        self.renders += 1


def test_run_mppi_is_pytorch_mppis():
    runs = []
    for mod in (pm_module, compat):
        torch.manual_seed(3)
        ctrl = mod.MPPI(pend_dyn, pend_cost, **base(u_max=vec(2.0)))
        gen = torch.Generator().manual_seed(14)  # the same noise for both, command by command

        def noise(gen=gen):
            return torch.randn(K, T, 1, generator=gen, dtype=F64)

        if mod is pm_module:
            ctrl._sample_noise = lambda shape: noise()
        else:
            ctrl.controller.sample_perturbations = lambda: noise().unsqueeze(0)
        env, fits = Pendulum(), []
        refit = lambda d, fits=fits: fits.append(d.clone())  # noqa: E731
        total, data = mod.run_mppi(ctrl, env, refit, retrain_after_iter=6, iter=15)
        runs.append((total, data, fits, env.renders))
    (total_ref, data_ref, fits_ref, renders_ref), (total, data, fits, renders) = runs
    assert math.isclose(total, total_ref, rel_tol=1e-9) and renders == renders_ref == 15
    torch.testing.assert_close(data, data_ref)
    assert len(fits) == len(fits_ref) == 2
    for got, want in zip(fits, fits_ref):
        torch.testing.assert_close(got, want)


class GraphCount:
    """A ``torch.compile`` backend that counts the graphs it is given (and runs them eagerly)."""

    def __init__(self):
        self.graphs = 0

    def __call__(self, gm, example_inputs):
        self.graphs += 1
        return gm.forward


COMPILE = {
    "MPPI": (
        "MPPI",
        base(
            u_max=vec(2.0),
            sample_null_action=True,
            terminal_state_cost=lambda s, a: 5.0 * (s[..., -1, 0] ** 2),
        ),
    ),
    "MPPI specific actions": ("MPPI", base(u_max=vec(2.0))),
    "SMPPI": ("SMPPI", base(action_max=vec(1.0), delta_t=0.1)),
    "KMPPI": ("KMPPI", base(u_max=vec(2.0), num_support_pts=4)),
    "MPPI_Batched": ("MPPI_Batched", base(num_envs=3, u_max=vec(2.0))),
}


@pytest.mark.parametrize("case", list(COMPILE))
def test_compile_plans_as_pytorch_mppi_in_one_graph(case):
    cls, kw = COMPILE[case]
    ref_kw, our_kw = dict(kw), dict(kw)
    if case == "MPPI specific actions":
        ref_kw["specific_action_sampler"] = sampler_class(pm_module.SpecificActionSampler, False)()
        our_kw["specific_action_sampler"] = sampler_class(compat.SpecificActionSampler, False)()
    torch.manual_seed(0)
    ref = getattr(pm_module, cls)(pend_dyn, pend_cost, **ref_kw)
    torch.manual_seed(0)
    ours = getattr(compat, cls)(pend_dyn, pend_cost, **our_kw)
    ref.compile(backend="eager")
    counter = GraphCount()
    ours.compile(backend=counter, fullgraph=True)  # fullgraph: a graph break raises
    gen = torch.Generator().manual_seed(11)
    batched = cls == "MPPI_Batched"
    x = torch.tensor([[2.5, 0.3], [0.1, 0.0], [-3.0, 1.0]], dtype=F64) if batched else vec(2.5, 0.3)
    for i in range(3):
        info = None if batched else {"bias": 0.1 * i}
        a, b = step_both(ref, ours, x, gen, shift=i != 1, info=info)
        assert_same(ref, ours, a, b)
    assert counter.graphs == 1  # one graph for the whole round, no recompilation


@pytest.mark.slow
def test_compile_with_inductor_plans_as_pytorch_mppi():
    ref, ours = make_pair("MPPI", pend_dyn, pend_cost, **base(u_max=vec(2.0)))
    ref.compile()
    ours.compile()
    gen = torch.Generator().manual_seed(12)
    x = vec(2.5, 0.3)
    for _ in range(3):
        a, b = step_both(ref, ours, x, gen)
        torch.testing.assert_close(b, a, rtol=1e-7, atol=1e-9)
        torch.testing.assert_close(ours.U, ref.U, rtol=1e-7, atol=1e-9)


def test_docstring_examples_run():
    import doctest

    result = doctest.testmod(compat, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted >= 30, result
