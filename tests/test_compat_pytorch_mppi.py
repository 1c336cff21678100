"""torch_lpmppi.compat.pytorch_mppi against the real pytorch_mppi package.

For each feature both get the *same sampled noise* (injected into both) and must compute the same
weights ``omega`` and the same updated plan; then both run closed loop on a pendulum swing-up and
a 2-D goal-reaching problem over several seeds and must reach the same quality.
"""

import math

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


def step_both(ref, ours, state, gen, shift=True, scale=1.0):
    """One command of each with the same injected noise; returns both actions."""
    e = scale * torch.randn(noise_shape(ref), generator=gen, dtype=ref.dtype) @ torch.linalg.cholesky(ref.noise_sigma).T
    e = e + ref.noise_mu
    ref._sample_noise = lambda shape, e=e: e.clone()
    batched = isinstance(ref, pm_module.MPPI_Batched)
    eps = e.unsqueeze(0).expand(ref.N, *e.shape) if batched else e.unsqueeze(0)
    ours.controller._perturbations = lambda eps=eps: eps.clone()
    a = ref.command(state, shift_nominal_trajectory=shift) if not batched else ref.command(state, shift)
    b = ours.command(state, shift_nominal_trajectory=shift) if not batched else ours.command(state, shift)
    return a, b


def assert_same(ref, ours, a, b):
    torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-9)
    if not isinstance(ref, pm_module.MPPI_Batched):
        torch.testing.assert_close(ours.omega, ref.omega, rtol=1e-8, atol=1e-12)
        torch.testing.assert_close(ours.cost_total, ref.cost_total, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(ours.U, ref.U, rtol=1e-9, atol=1e-9)


def base(nu=1, **kw):
    sigma = torch.eye(nu, dtype=torch.float64) if nu == 1 else torch.tensor([[1.0, 0.3], [0.3, 0.5]], dtype=torch.float64)
    return dict(nx=2, noise_sigma=sigma, num_samples=K, horizon=T, lambda_=0.5, **kw)


FEATURES = {
    "plain": dict(),
    "u_max only (symmetric)": dict(u_max=torch.tensor([1.5], dtype=torch.float64)),
    "u_min and u_max": dict(u_min=torch.tensor([-1.0], dtype=torch.float64), u_max=torch.tensor([2.0], dtype=torch.float64)),
    "u_scale": dict(u_scale=0.5, u_max=torch.tensor([3.0], dtype=torch.float64)),
    "u_init fill": dict(u_init=torch.tensor([0.4], dtype=torch.float64)),
    "U_init": dict(U_init=torch.linspace(-1, 1, T, dtype=torch.float64)[:, None]),
    "noise_mu": dict(noise_mu=torch.tensor([0.2], dtype=torch.float64)),
    "noise_abs_cost": dict(noise_abs_cost=True),
    "sample_null_action": dict(sample_null_action=True, u_max=torch.tensor([2.0], dtype=torch.float64)),
    "u_per_command": dict(u_per_command=3),
    "step_dependent": dict(step_dependent_dynamics=True),
    "terminal_state_cost": dict(terminal_state_cost=lambda s, a: 5.0 * (s[..., -1, 0] ** 2) + (a[..., 0] ** 2).sum(-1)),
    "rollout_samples": dict(rollout_samples=3, rollout_var_cost=0.7, rollout_var_discount=0.9,
                            terminal_state_cost=lambda s, a: (s[..., -1, 1] ** 2)),
}


def stepdep_dyn(x, u, t):
    return PEND.dynamics(x, u) + 0.01 * t


def stepdep_cost(x, u, t):
    return PEND.cost(x, u) * (1.0 + 0.1 * t)


def noisy_dyn(x, u):
    # "stochastic" but reproducible: each of the M*K rows gets its own offset (row order m-major)
    return PEND.dynamics(x, u) + 0.01 * torch.arange(x.shape[0], dtype=x.dtype)[:, None] / x.shape[0]


@pytest.mark.parametrize("feature", list(FEATURES))
def test_mppi_same_noise_same_weights_and_plan(feature):
    kw = base(**FEATURES[feature])
    dyn, cost = (stepdep_dyn, stepdep_cost) if feature == "step_dependent" else (pend_dyn, pend_cost)
    if feature == "rollout_samples":
        dyn = noisy_dyn
    ref, ours = make_pair("MPPI", dyn, cost, **kw)
    torch.testing.assert_close(ours.U, ref.U, rtol=1e-12, atol=1e-12)  # same initial draw from the global RNG
    gen = torch.Generator().manual_seed(1)
    x = torch.tensor([2.5, 0.3], dtype=torch.float64)
    for i in range(4):
        a, b = step_both(ref, ours, x, gen, shift=i != 1)
        assert_same(ref, ours, a, b)
        x = PEND.dynamics(x[None], (a if a.ndim == 1 else a[0])[None])[0]
    if "terminal" in feature or feature == "rollout_samples":
        torch.testing.assert_close(ours.states, ref.states)


def test_mppi_full_covariance_and_per_sample_start_states():
    ref, ours = make_pair("MPPI", point_dyn, point_cost, **base(nu=2, u_max=torch.tensor([1.0, 2.0], dtype=torch.float64)))
    gen = torch.Generator().manual_seed(2)
    starts = torch.randn(K, 2, generator=gen, dtype=torch.float64)
    for state in (torch.zeros(2, dtype=torch.float64), starts, np.array([0.5, -0.5])):
        a, b = step_both(ref, ours, state, gen)
        assert_same(ref, ours, a, b)


def test_smppi_same_noise_same_weights_and_plan():
    kw = base(u_min=torch.tensor([-3.0], dtype=torch.float64), u_max=torch.tensor([4.0], dtype=torch.float64),
              action_max=torch.tensor([1.0], dtype=torch.float64), w_action_seq_cost=0.3, delta_t=0.1,
              sample_null_action=True, u_scale=2.0)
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
        torch.testing.assert_close(b, a, rtol=1e-6, atol=1e-7)  # the reference kernel adds 1e-8 to 2 sigma^2
        torch.testing.assert_close(ours.omega, ref.omega, rtol=1e-5, atol=1e-8)
        torch.testing.assert_close(ours.theta, ref.theta, rtol=1e-6, atol=1e-7)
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
    ref, ours = make_pair("MPPI", pend_dyn, pend_cost, **base(u_init=torch.tensor([0.3], dtype=torch.float64),
                                                               u_max=torch.tensor([2.0], dtype=torch.float64)))
    assert ours.T == ref.T and ours.K == ref.K and ours.nu == ref.nu and ours.lambda_ == ref.lambda_
    torch.testing.assert_close(ours.u_min, ref.u_min.expand(1))
    torch.testing.assert_close(ours.u_init, ref.u_init)
    x = torch.tensor([1.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(ours.get_rollouts(x, num_rollouts=2), ref.get_rollouts(x, num_rollouts=2))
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
        kw = dict(nx=2, noise_sigma=torch.eye(1), num_samples=100, horizon=20, lambda_=1.0, u_max=torch.tensor([2.0]))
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
