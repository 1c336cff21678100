"""The probabilistic ensemble, trajectory sampling through it, planning through a learned model."""

import math

import numpy as np
import pytest
import torch

import torch_lpmppi as lp
from torch_lpmppi.models.ensemble import (
    DynamicsEnsemble,
    GaussianEnsemble,
    TrajectorySampling,
    gaussian_nll,
)


# -- the likelihood ----------------------------------------------------------------------------
def test_gaussian_nll_equals_minus_the_normal_log_density():
    g = torch.Generator().manual_seed(0)
    mean, logvar, target = (
        torch.randn(4, 7, 3, generator=g, dtype=torch.float64) for _ in range(3)
    )
    ref = -torch.distributions.Normal(mean, torch.exp(0.5 * logvar)).log_prob(target)
    torch.testing.assert_close(gaussian_nll(mean, logvar, target), ref)


def test_ensemble_nll_is_the_closed_form_on_normalised_deltas():
    g = torch.Generator().manual_seed(1)
    model = DynamicsEnsemble(
        3, 2, num_members=4, hidden=16, ignore_state_dims=[1], seed=0, dtype=torch.float64
    )
    x, u = (
        torch.randn(50, 3, generator=g, dtype=torch.float64),
        torch.randn(50, 2, generator=g, dtype=torch.float64),
    )
    xn = x + 0.3 * torch.randn(50, 3, generator=g, dtype=torch.float64)
    model.set_normalization(x, u, xn)
    with torch.no_grad():
        nll = model.nll(x, u, xn)
        # by hand: standardised inputs [x0, x2, u] and delta, per-member Normal log density
        z = torch.cat([x[:, [0, 2]], u], dim=1)
        z = (z - z.mean(0)) / z.std(0)
        d = xn - x
        t = (d - d.mean(0)) / d.std(0)
        mean, logvar = model.net(z.unsqueeze(0).expand(4, -1, -1))
        ref = (
            -torch.distributions.Normal(mean, torch.exp(0.5 * logvar)).log_prob(t).mean(dim=(1, 2))
        )
    torch.testing.assert_close(nll, ref)


def test_log_variance_is_soft_bounded_between_the_learned_limits():
    net = GaussianEnsemble(
        2, 3, num_members=2, hidden=8, min_logvar=-4.0, max_logvar=1.0, seed=0, dtype=torch.float64
    )
    with torch.no_grad():
        for big in (1e4, -1e4):
            net.biases[-1][..., 3:] = big
            _, logvar = net(torch.zeros(2, 5, 2, dtype=torch.float64))
            assert bool((logvar >= -4.0).all() and (logvar <= 1.0 + math.log(2) + 1e-9).all())
            torch.testing.assert_close(
                logvar, torch.full_like(logvar, 1.0 if big > 0 else -4.0), atol=0.7, rtol=0
            )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(nx=0, nu=1), "nx"),
        (dict(nx=2, nu=1, ignore_state_dims=[2]), "ignore_state_dims"),
        (dict(nx=2, nu=1, activation="gelu"), "activation"),
        (dict(nx=2, nu=1, min_logvar=1.0, max_logvar=0.0), "min_logvar"),
    ],
)
def test_bad_ensemble_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DynamicsEnsemble(**kwargs)


def test_fit_rejects_bad_data():
    model = DynamicsEnsemble(2, 1, num_members=2, hidden=8, seed=0)
    with pytest.raises(ValueError, match="NaN"):
        model.fit(
            torch.full((10, 2), float("nan")), torch.zeros(10, 1), torch.zeros(10, 2), epochs=1
        )
    with pytest.raises(ValueError, match=r"\(n, nu\)"):
        model.fit(torch.zeros(10, 2), torch.zeros(9, 1), torch.zeros(10, 2), epochs=1)
    with pytest.raises(ValueError, match="holdout"):
        model.fit(torch.zeros(10, 2), torch.zeros(10, 1), torch.zeros(10, 2), epochs=1, holdout=0.9)


# -- trajectory sampling: rows to members ---------------------------------------------------------
def _member_predictions(model, x, u):
    with torch.no_grad():
        mean, _ = model.predict(x, u)  # (E, M, nx)
    return mean


@pytest.mark.parametrize("num_samples, members", [(6, 3), (4, 3), (5, 5)])
def test_ts1_rollout_follows_one_member_per_sample_like_a_step_by_step_loop(num_samples, members):
    """The controller's own rollout (rows laid out by the controller) against a per-sample loop."""
    B, H, nx, nu = 2, 4, 3, 2
    model = DynamicsEnsemble(nx, nu, num_members=members, hidden=16, seed=0, dtype=torch.float64)
    ts = TrajectorySampling(model, num_samples=num_samples, sample=False)
    ctrl = lp.MPPI(
        ts,
        lambda x, u: (x**2).sum(1),
        nu=nu,
        horizon=H,
        num_samples=num_samples,
        batch_size=B,
        dtype=torch.float64,
        seed=0,
    )
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(B, nx, generator=g, dtype=torch.float64)
    U = torch.randn(B, num_samples, H, nu, generator=g, dtype=torch.float64)
    states, _ = ctrl.rollouts(x0, U)  # (B, N, H+1, nx)
    for b in range(B):
        for n in range(num_samples):
            e = n % members  # TS-1: sample n follows member n % E
            x = x0[b : b + 1]
            for t in range(H):
                x = _member_predictions(model, x, U[b, n, t : t + 1])[e]
                torch.testing.assert_close(states[b, n, t + 1], x[0])


def test_ts1_particles_of_a_sample_visit_every_member():
    B, N, R, E, H, nx, nu = 2, 3, 3, 3, 3, 2, 1
    model = DynamicsEnsemble(nx, nu, num_members=E, hidden=8, seed=1, dtype=torch.float64)
    ts = TrajectorySampling(model, num_samples=N, rollout_samples=R, sample=False)
    ctrl = lp.MPPI(
        ts,
        lambda x, u: (x**2).sum(1),
        nu=nu,
        horizon=H,
        num_samples=N,
        batch_size=B,
        rollout_samples=R,
        dtype=torch.float64,
        seed=0,
    )
    g = torch.Generator().manual_seed(2)
    x0 = torch.randn(B, nx, generator=g, dtype=torch.float64)
    U = torch.randn(B, N, H, nu, generator=g, dtype=torch.float64)
    states, _ = ctrl.rollouts(x0, U)  # (B, N, R, H+1, nx)
    for b in range(B):
        for n in range(N):
            finals = []
            for r in range(R):
                x = x0[b : b + 1]
                for t in range(H):
                    x = _member_predictions(model, x, U[b, n, t : t + 1])[(n + r) % E]
                torch.testing.assert_close(states[b, n, r, H], x[0])
                finals.append(x[0])
            assert len({tuple(f.tolist()) for f in finals}) == R  # R different members


def test_tsinf_draws_a_member_per_row_and_step_uniformly():
    E, N = 4, 50
    model = DynamicsEnsemble(2, 1, num_members=E, hidden=8, seed=0, dtype=torch.float64)
    ts = TrajectorySampling(model, num_samples=N, mode="tsinf", sample=False, seed=0)
    x = torch.randn(4 * N, 2, dtype=torch.float64)
    u = torch.randn(4 * N, 1, dtype=torch.float64)
    preds = _member_predictions(model, x, u)  # (E, M, nx)
    picks = []
    for _ in range(20):
        y = ts(x, u)
        match = (preds - y.unsqueeze(0)).abs().amax(
            -1
        ) < 1e-12  # (E, M): which member gave each row
        assert bool((match.sum(0) == 1).all())
        picks.append(match.float().argmax(0))
    freq = torch.bincount(torch.cat(picks), minlength=E).double() / (20 * 4 * N)
    assert float((freq - 1 / E).abs().max()) < 0.03
    assert not all(torch.equal(picks[0], p) for p in picks[1:])  # redrawn every step


def test_sampling_adds_the_members_gaussian_noise():
    model = DynamicsEnsemble(1, 1, num_members=2, hidden=8, seed=0, dtype=torch.float64)
    with torch.no_grad():
        model.net.biases[-1][..., 1:] = 0.0  # raw log-variance of the normalised delta ~ 0
        model.out_std.fill_(0.5)
    ts = TrajectorySampling(model, num_samples=2, sample=True, seed=0)
    x, u = torch.zeros(20000, 1, dtype=torch.float64), torch.zeros(20000, 1, dtype=torch.float64)
    with torch.no_grad():
        mean, var = model.predict(x, u)
    y = ts(x, u)
    rows = ts.members(20000)
    for e in range(2):
        ye = y[rows == e, 0]
        assert abs(float(ye.mean() - mean[e, 0, 0])) < 0.02
        assert abs(float(ye.var() / var[e, 0, 0]) - 1) < 0.05


def test_rows_not_a_multiple_of_the_samples_are_refused():
    ts = TrajectorySampling(DynamicsEnsemble(2, 1, num_members=2, hidden=8, seed=0), num_samples=4)
    with pytest.raises(ValueError, match="multiple of num_samples"):
        ts(torch.zeros(6, 2), torch.zeros(6, 1))
    with pytest.raises(ValueError, match="mode"):
        TrajectorySampling(ts.model, num_samples=4, mode="ts2")


# -- training ---------------------------------------------------------------------------------
def test_training_on_a_linear_system_reaches_the_least_squares_error_and_the_noise_variance():
    rng = np.random.default_rng(0)
    nx, nu, n, sd = 3, 2, 2000, 0.05
    A = np.eye(nx) + 0.2 * rng.standard_normal((nx, nx))
    Bm = rng.standard_normal((nx, nu))
    x, u = rng.standard_normal((n, nx)), rng.uniform(-1, 1, (n, nu))
    xn = x @ A.T + u @ Bm.T + sd * rng.standard_normal((n, nx))
    train, test = slice(0, 1600), slice(1600, None)
    # independent reference: ordinary least squares on [x, u, 1]
    Z = np.hstack([x, u, np.ones((n, 1))])
    W, *_ = np.linalg.lstsq(Z[train], xn[train], rcond=None)
    lstsq_mse = float(((Z[test] @ W - xn[test]) ** 2).mean())

    model = DynamicsEnsemble(nx, nu, num_members=3, hidden=64, depth=2, seed=0)
    xt, ut, xnt = (torch.tensor(a[test], dtype=torch.float32) for a in (x, u, xn))
    model.set_normalization(*(torch.tensor(a[train], dtype=torch.float32) for a in (x, u, xn)))
    with torch.no_grad():
        before = float(((model.predict(xt, ut)[0] - xnt) ** 2).mean())
    fit = model.fit(
        x[train], u[train], xn[train], epochs=30, batch_size=128, lr=3e-3, holdout=0.1, seed=0
    )
    with torch.no_grad():
        mean, var = model.predict(xt, ut)
    after = float(((mean - xnt) ** 2).mean())
    assert fit.holdout_mse[fit.best_epoch] < 0.05 * fit.holdout_mse[0] or after < 0.05 * before
    assert after < 0.02 * before
    assert after < 2.0 * lstsq_mse, (after, lstsq_mse)  # lstsq_mse ~ sd**2
    # the variance head learned the noise level
    assert 0.5 < float(var.mean()) / sd**2 < 2.0


# -- planning through a learned pendulum --------------------------------------------------------
def _pendulum_episode(ctrl, steps=120):
    pend = lp.models.Pendulum()
    ctrl.reset(0)
    x = torch.tensor([[math.pi, 0.0]])
    costs = []
    for _ in range(steps):
        u = ctrl(x)
        costs.append(float(pend.cost(x, u)))
        x = pend.dynamics(x, u)
    return np.array(costs)


def test_planning_through_a_learned_pendulum_swings_it_up_like_the_exact_model():
    pend = lp.models.Pendulum()
    g = torch.Generator().manual_seed(0)
    n = 4000
    x = torch.stack(
        [(torch.rand(n, generator=g) * 4 - 2) * math.pi, (torch.rand(n, generator=g) * 2 - 1) * 8],
        dim=1,
    )
    u = (torch.rand(n, 1, generator=g) * 2 - 1) * 2
    xn = pend.dynamics(x, u)
    model = DynamicsEnsemble(2, 1, num_members=5, hidden=64, depth=2, angle_state_dims=[0], seed=0)
    with torch.no_grad():
        untrained = float(((model.predict(x[:500], u[:500])[0] - xn[:500]) ** 2).mean())
    fit = model.fit(x, u, xn, epochs=10, batch_size=64, lr=3e-3, seed=0)
    assert fit.holdout_mse[fit.best_epoch] < 0.05 * untrained
    N = 250
    common = dict(nu=1, horizon=30, num_samples=N, temperature=1.0, u_min=-2.0, u_max=2.0, seed=0)
    # each sample follows its member's mean (the pendulum is deterministic; PETS's sampling would
    # add the learned residual variance as noise)
    learned = lp.MPPI(TrajectorySampling(model, num_samples=N, sample=False), pend.cost, **common)
    exact = lp.MPPI(pend.dynamics, pend.cost, **common)
    c_learned, c_exact = _pendulum_episode(learned), _pendulum_episode(exact)
    assert c_exact[-30:].mean() < 0.05
    assert c_learned[-30:].mean() < 0.05  # upright and still, as the exact model
    assert c_learned.mean() < 1.3 * c_exact.mean()
