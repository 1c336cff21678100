"""Opt-in controller features against step-by-step loops and closed forms."""

import math

import numpy as np
import pytest
import scipy.interpolate
import scipy.signal
import torch

import torch_lpmppi as lp

B, N, H, NU = 2, 5, 6, 2


def quad_model(state, U):
    return (U**2).sum(dim=(2, 3)) + state[:, :1]


def fixed_noise_controller(sampler, monkeypatch, **kw):
    rng = np.random.default_rng(0)
    eps = torch.as_tensor(rng.standard_normal((B, N, H, NU)))
    U0 = torch.as_tensor(rng.uniform(-0.5, 0.5, (B, H, NU)))
    ctrl = lp.MPPI(
        model=quad_model,
        nu=NU,
        horizon=H,
        num_samples=N,
        batch_size=B,
        sampler=sampler,
        U_init=U0,
        temperature=0.7,
        dtype=torch.float64,
        **kw,
    )
    monkeypatch.setattr(ctrl, "sample_perturbations", lambda: eps.clone())
    return ctrl, eps, U0


@pytest.mark.parametrize("kind", ["quadratic", "abs"])
def test_white_control_cost_is_lambda_u_sigma_inv_eps_per_step(kind, monkeypatch):
    sigma = np.array([0.5, 2.0])
    ctrl, eps, U0 = fixed_noise_controller(
        lp.White(sigma.tolist()), monkeypatch, control_cost=kind, u_min=-1.0, u_max=1.0
    )
    x = torch.zeros(B, 1, dtype=torch.float64)
    res = ctrl.plan(x)
    U, e_raw = U0.numpy(), eps.numpy()
    for b in range(B):
        for i in range(N):
            cand = np.clip(U[b] + e_raw[b, i], -1, 1)
            e = cand - U[b]  # the clipped perturbation
            e = np.abs(e) if kind == "abs" else e
            term = sum(0.7 * U[b, t] @ np.diag(1 / sigma**2) @ e[t] for t in range(H))
            assert float(res.costs[b, i]) == pytest.approx(float((cand**2).sum()) + term, rel=1e-12)


def test_time_correlated_control_cost_is_the_full_sequence_mahalanobis_product(monkeypatch):
    cov = np.array([[1.0, 0.3], [0.3, 0.5]])
    sampler = lp.LowPass(cutoff_hz=4.0, order=2, dt=0.05, cov=cov.tolist())
    ctrl, eps, U0 = fixed_noise_controller(
        sampler, monkeypatch, control_cost="quadratic", control_cost_rcond=1e-8
    )
    c = sampler.covariance(H)
    assert np.linalg.cond(c) < 1e8  # nothing truncated: the pseudo-inverse is the inverse
    full = np.kron(c, cov)  # covariance of the flattened (t-major) sequence
    res = ctrl.plan(torch.zeros(B, 1, dtype=torch.float64))
    for b in range(B):
        for i in range(N):
            e = eps[b, i].numpy()
            ref = 0.7 * U0[b].numpy().reshape(-1) @ np.linalg.solve(full, e.reshape(-1))
            assert float(res.costs[b, i]) - float(
                ((U0[b] + eps[b, i]) ** 2).sum()
            ) == pytest.approx(ref, rel=1e-9)


def test_spline_control_cost_on_its_rank_deficient_covariance_is_the_knot_space_product():
    # C = M M^T has rank K < H. For U = M a and e = M z (both in the noise's support) the
    # degenerate Gaussian's term is lambda a.z / sigma^2, independent of any inverse.
    h, k, sigma = 20, 5, 0.8
    s = lp.Spline(sigma, num_knots=k)
    bound = s.bind(h, 1, dtype=torch.float64)
    m = s.unit_matrix(h)
    rng = np.random.default_rng(1)
    a, z = rng.standard_normal(k), rng.standard_normal(k)
    time, dims = bound.precision()
    term = (m @ a) @ time.numpy() @ (m @ z) * float(dims[0, 0])
    assert term == pytest.approx(a @ z / sigma**2, rel=1e-8)


def test_control_cost_stays_finite_when_the_time_covariance_is_ill_conditioned():
    s = lp.LowPass(1.0, cutoff_hz=0.3, order=8, dt=0.05)
    h = 30
    w = np.linalg.eigvalsh(s.covariance(h))
    assert w.max() / max(w.min(), 1e-300) > 1e12  # what a plain inverse would face
    time, _ = s.bind(h, 1, dtype=torch.float64).precision(rcond=1e-4)
    assert bool(torch.isfinite(time).all())
    assert float(torch.linalg.matrix_norm(time, ord=2)) <= 1.0001 / (1e-4 * w.max())


def test_cost_timing_after_and_step_index_match_a_loop():
    ref_traj = torch.linspace(0, 1, 7, dtype=torch.float64)

    def f(x, u, t):
        return x + 0.1 * u + 0.01 * t

    def c(x, u, t):
        return ((x - ref_traj[t]) ** 2).sum(1) + 0.1 * (u**2).sum(1)

    def phi(x):
        return 2.0 * (x**2).sum(1)

    roll = lp.StepRollout(f, c, phi, cost_timing="after", step_dependent=True)
    U = torch.randn(2, 3, 6, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    x0 = torch.tensor([[0.5], [-0.2]], dtype=torch.float64)
    costs, states = roll(x0, U, return_states=True)
    for b in range(2):
        for i in range(3):
            x, j, xs = x0[b : b + 1], 0.0, [x0[b : b + 1]]
            for t in range(6):
                x = f(x, U[b, i, t][None], t)
                j += float(c(x, U[b, i, t][None], t))
                xs.append(x)
            j += float(phi(x))
            assert float(costs[b, i]) == pytest.approx(j, rel=1e-12)
            torch.testing.assert_close(states[b, i], torch.cat(xs))


def test_rollout_samples_give_mean_plus_discounted_variance_penalty():
    r, b, n, h = 3, 2, 4, 5
    g = torch.Generator().manual_seed(0)

    def f(x, u):
        return x + u + 0.3 * torch.randn(x.shape, generator=g, dtype=x.dtype)

    def c(x, u):
        return (x**2).sum(1)

    roll = lp.StepRollout(f, c, rollout_samples=r, rollout_var_cost=2.0, rollout_var_discount=0.8)
    U = 0.1 * torch.ones(b, n, h, 1, dtype=torch.float64)
    x0 = torch.tensor([[1.0], [-1.0]], dtype=torch.float64)
    costs = roll(x0, U)
    # Reference: replay the same noise draws, rollout-major rows (r, b, n).
    g.manual_seed(0)
    x = x0.repeat_interleave(n, 0).repeat(r, 1)
    per_step = []
    for t in range(h):
        per_step.append((x**2).sum(1).reshape(r, b * n))
        x = x + 0.1 + 0.3 * torch.randn(x.shape, generator=g, dtype=x.dtype)
    cs = torch.stack(per_step)  # (h, r, bn)
    mean = cs.sum(0).mean(0)
    var = sum(cs[t].var(0) * 0.8**t for t in range(h))
    torch.testing.assert_close(costs, (mean + 2.0 * var).reshape(b, n))


def test_per_sample_start_states_are_each_samples_own():
    ctrl = lp.MPPI(
        lambda x, u: x + u,
        lambda x, u: (x**2).sum(1),
        nu=1,
        horizon=3,
        num_samples=4,
        batch_size=2,
        state_per_sample=True,
        dtype=torch.float64,
        seed=0,
    )
    x = torch.arange(8, dtype=torch.float64).reshape(2, 4, 1)
    res = ctrl.plan(x, return_rollouts=True)
    torch.testing.assert_close(res.states[:, :, 0], x)
    U = res.candidates
    ref = (
        x[..., 0] ** 2
        + (x[..., 0] + U[:, :, 0, 0]) ** 2
        + (x[..., 0] + U[:, :, :2, 0].sum(-1)) ** 2
    )
    torch.testing.assert_close(res.costs, ref)


def test_noise_mean_and_full_covariance_after_the_time_mixing():
    cov = [[0.5, 0.2], [0.2, 1.0]]
    s = lp.LowPass(cutoff_hz=2.0, order=2, dt=0.05, mu=[0.3, -0.1], cov=cov)
    h = 8
    eps = s.sample((100000,), h, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    flat = eps.reshape(100000, -1).numpy()
    np.testing.assert_allclose(flat.mean(0), np.tile([0.3, -0.1], h), atol=0.01)
    np.testing.assert_allclose(
        np.cov(flat, rowvar=False), np.kron(s.covariance(h), np.array(cov)), atol=0.02
    )
    assert (
        s.nu == 2
        and s.config()["cov"] == cov
        and lp.Sampler.from_config(s.family(), s.config()) == s
    )
    with pytest.raises(ValueError, match="not both"):
        lp.White(2.0, cov=cov)
    with pytest.raises(ValueError, match="positive definite"):
        lp.White(cov=[[1.0, 2.0], [2.0, 1.0]])


def test_initial_plan_u_per_command_and_change_horizon():
    pend = lp.models.Pendulum()
    U0 = torch.linspace(-1, 1, 10).reshape(1, 10, 1)
    ctrl = lp.MPPI(
        pend.dynamics,
        pend.cost,
        nu=1,
        horizon=10,
        num_samples=16,
        U_init=U0,
        u_per_command=3,
        shift_fill="zero",
        seed=0,
    )
    assert torch.equal(ctrl.nominal, U0)
    x = torch.tensor([[1.0, 0.0]])
    plan = ctrl.plan(x).controls
    ctrl.nominal.copy_(U0)
    ctrl.reset(0)
    u = ctrl(x)
    assert u.shape == (1, 3, 1) and torch.equal(u, plan[:, :3])
    assert torch.equal(ctrl.nominal[:, :7], plan[:, 3:]) and torch.all(ctrl.nominal[:, 7:] == 0)
    ctrl.reset()
    assert torch.equal(ctrl.nominal, U0)
    ctrl.change_horizon(14)
    assert ctrl.horizon == 14 and ctrl.noise.horizon == 14 and ctrl.nominal.shape == (1, 14, 1)
    assert torch.equal(ctrl.nominal[:, :10], U0) and torch.all(ctrl.nominal[:, 10:] == 0)
    assert ctrl.plan(x).controls.shape == (1, 14, 1)
    ctrl.change_horizon(5)
    assert ctrl.nominal.shape == (1, 5, 1) and ctrl(x).shape == (1, 3, 1)
    with pytest.raises(ValueError, match="U_init must have shape"):
        lp.MPPI(pend.dynamics, pend.cost, nu=1, horizon=10, num_samples=4, U_init=torch.zeros(9, 1))
    with pytest.raises(ValueError, match="horizon must be >= u_per_command=3"):
        ctrl.change_horizon(2)


def test_smppi_change_horizon_extends_derivatives_with_zero():
    pend = lp.models.Pendulum()
    ctrl = lp.SMPPI(pend.dynamics, pend.cost, dt=0.05, nu=1, horizon=8, num_samples=16, seed=0)
    ctrl.plan(torch.tensor([[1.0, 0.0]]))
    a, v = ctrl.actions.clone(), ctrl.nominal.clone()
    ctrl.change_horizon(10)
    assert torch.equal(ctrl.actions[:, :8], a) and torch.equal(
        ctrl.actions[:, 8:], a[:, -1:].expand(1, 2, 1)
    )
    assert torch.equal(ctrl.nominal[:, :8], v) and torch.all(ctrl.nominal[:, 8:] == 0)


def test_return_rollouts_and_rollouts_helper_agree_with_a_loop():
    pend = lp.models.Pendulum()
    ctrl = lp.MPPI(
        pend.dynamics,
        pend.cost,
        nu=1,
        horizon=6,
        num_samples=8,
        u_min=-2,
        u_max=2,
        seed=0,
        dtype=torch.float64,
        sampler=lp.White(3.0),
    )
    x = torch.tensor([[2.0, 0.3]], dtype=torch.float64)
    nominal = ctrl.nominal.clone()
    res = ctrl.plan(x, return_rollouts=True)
    assert res.candidates.shape == (1, 8, 6, 1) and res.candidates.abs().max() <= 2
    assert res.states.shape == (1, 8, 7, 2)
    for i in range(8):
        xi, j = x, 0.0
        for t in range(6):
            j += float(pend.cost(xi, res.candidates[:, i, t]))
            xi = pend.dynamics(xi, res.candidates[:, i, t])
            torch.testing.assert_close(res.states[:, i, t + 1], xi)
        assert float(res.costs[0, i]) == pytest.approx(j, rel=1e-12)
    states, costs = ctrl.rollouts(x, res.controls)
    assert states.shape == (1, 7, 2) and costs.shape == (1,)
    states2, _ = ctrl.rollouts(x, res.candidates)
    torch.testing.assert_close(states2, res.states)
    assert not torch.equal(nominal, ctrl.nominal)


def test_kernel_sampler_is_rbf_interpolation_through_the_support_points():
    h, s_count, ell = 20, 6, 2.0
    k = lp.Kernel(0.7, num_support=s_count, length_scale=ell)
    m = k.unit_matrix(h)
    tk = np.linspace(0, h - 1, s_count)
    z = np.random.default_rng(0).standard_normal(s_count)
    ref = scipy.interpolate.RBFInterpolator(
        tk[:, None], z, kernel="gaussian", epsilon=1 / (math.sqrt(2) * ell), degree=-1
    )(np.arange(h, dtype=float)[:, None])
    np.testing.assert_allclose(m @ z, ref, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(k.variance(h)[[0, -1]], 1.0)  # passes through the support values
    eps = k.sample(
        (20000,), h, nu=1, dtype=torch.float64, generator=torch.Generator().manual_seed(2)
    )[..., 0]
    f, pxx = scipy.signal.periodogram(eps.numpy(), detrend=False, axis=-1)
    ana = k.psd(f, horizon=h)
    band = ana > 1e-3 * ana.max()
    assert np.max(np.abs(pxx.mean(0)[band] / ana[band] - 1)) < 0.08
    assert lp.Kernel(1.0).bind(10, 1).num_factors == 5  # KMPPI's default H // 2
    with pytest.raises(ValueError, match="ill-conditioned"):
        lp.Kernel(1.0, num_support=30, length_scale=10.0).unit_matrix(30)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(cost_timing="later"), "cost_timing must be 'before'"),
        (dict(rollout_samples=0), "rollout_samples must be an integer >= 1, got 0"),
        (dict(rollout_var_cost=-1.0), "rollout_var_cost must be finite and >= 0"),
        (dict(rollout_var_discount=1.5), r"rollout_var_discount must lie in \(0, 1\]"),
        (dict(control_cost="l2"), "control_cost must be None, 'quadratic' or 'abs', got 'l2'"),
        (dict(control_cost_rcond=0.0), "control_cost_rcond must be finite and > 0"),
        (dict(u_per_command=0), "u_per_command must be an integer >= 1"),
        (dict(u_per_command=11), "u_per_command must be <= horizon=10"),
        (dict(U_init=torch.full((10, 1), float("nan"))), "U_init must be finite"),
        (
            dict(U_init=torch.full((10, 1), 3.0), u_min=-1.0, u_max=1.0),
            r"U_init lies outside \[u_min, u_max\]",
        ),
    ],
)
def test_new_options_reject_bad_values_with_named_errors(kwargs, match):
    pend = lp.models.Pendulum()
    with pytest.raises(ValueError, match=match):
        lp.MPPI(pend.dynamics, pend.cost, nu=1, horizon=10, num_samples=4, **kwargs)


def test_step_form_options_are_refused_for_a_trajectory_model():
    with pytest.raises(
        ValueError, match=r"\['cost_timing', 'state_per_sample'\] apply to the step form"
    ):
        lp.MPPI(
            model=quad_model,
            nu=1,
            horizon=4,
            num_samples=4,
            cost_timing="after",
            state_per_sample=True,
        )
    ctrl = lp.MPPI(model=quad_model, nu=1, horizon=4, num_samples=4)
    with pytest.raises(ValueError, match="rollouts\\(\\) needs the step form"):
        ctrl.rollouts(torch.zeros(1, 1), torch.zeros(1, 4, 1))
