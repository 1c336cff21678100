"""Dial-MPC's annealing schedule against a step-by-step reference loop; the node spline against its
defining properties."""

import numpy as np
import pytest
import scipy.interpolate
import torch

import torch_lpmppi as lp
from torch_lpmppi.dial import ColoredDialMPC, DialMPC, LPDialMPC, NodeSpline, annealing_scales

B, N, H, NU = 2, 8, 10, 2


class Quadratic:
    """Trajectory model: J = sum_h |u_h - target_h|**2 (numpy, so the reference can reuse it)."""

    def __init__(self):
        t = np.arange(H)[:, None]
        self.target = np.concatenate([np.sin(0.5 * t), 0.5 * np.cos(0.3 * t)], axis=1)

    def cost(self, u):
        return ((u - self.target) ** 2).sum(axis=(-1, -2))

    def rollout(self, state, U):
        return torch.as_tensor(self.cost(U.double().numpy()))


def test_annealing_scales_closed_form():
    s = annealing_scales(3, 5, 0.5, 0.9)
    for i in range(3):
        for d in range(5):
            want = 0.0 if d == 0 else 0.5**i * 0.9 ** (5 - 1 - d)
            assert s[i, d] == pytest.approx(want, rel=1e-15, abs=0)
    with pytest.raises(ValueError, match="traj_factor"):
        annealing_scales(2, 5, -1.0)


def test_node_spline_interpolates_and_reproduces_quadratics():
    sp = NodeSpline(1.0, num_nodes=5, degree=2)
    S = sp.unit_matrix(16)
    nodes = sp.node_steps(16)
    assert S.shape == (16, 5)
    # FITPACK's interpolating quadratic spline, evaluated independently on one node vector
    y = np.array([0.3, -1.0, 0.4, 0.9, -0.2])
    ref = scipy.interpolate.InterpolatedUnivariateSpline(nodes, y, k=2)(np.arange(16.0))
    np.testing.assert_allclose(S @ y, ref, atol=1e-12)
    # a quadratic polynomial is reproduced exactly; the node values are interpolated
    poly = lambda t: 0.2 - 0.1 * t + 0.03 * t**2  # noqa: E731
    np.testing.assert_allclose(S @ poly(nodes), poly(np.arange(16.0)), atol=1e-10)
    # the refit after a shift: the spline through all 16 controls, read at the nodes,
    # interpolated back
    u = np.random.default_rng(1).normal(size=16)
    at_nodes = scipy.interpolate.InterpolatedUnivariateSpline(np.arange(16.0), u, k=2)(nodes)
    back = scipy.interpolate.InterpolatedUnivariateSpline(nodes, at_nodes, k=2)(np.arange(16.0))
    np.testing.assert_allclose(sp.projection(16) @ u, back, atol=1e-10)
    with pytest.raises(ValueError, match="num_nodes"):
        NodeSpline(1.0, num_nodes=2, degree=2)


def _reference_plan(
    sampler, nominal, gen_state, iterations, sigma, temperature=0.05, traj=0.5, hor=0.9
):
    """Step-by-step Dial-MPC update in numpy loops; draws the same standard normals as the
    controller."""
    g = torch.Generator()
    g.set_state(gen_state)
    model = Quadratic()
    base = sampler.unit_matrix(H)
    on_nodes = isinstance(sampler, NodeSpline)
    k_dim = base.shape[1]
    nominal = nominal.copy()
    for i in range(iterations):
        z = torch.randn((k_dim, B, N, NU), generator=g, dtype=torch.float64).numpy()
        eps = np.zeros((B, N, H, NU))
        for b in range(B):
            for n in range(1, N):  # sample 0 is the nominal
                for h in range(H):
                    for d in range(NU):
                        acc = 0.0
                        for k in range(k_dim):
                            if on_nodes:
                                scale = 0.0 if k == 0 else traj**i * hor ** (k_dim - 1 - k)
                                acc += base[h, k] * scale * z[k, b, n, d]
                            else:
                                acc += base[h, k] * z[k, b, n, d]
                        if not on_nodes:
                            acc *= 0.0 if h == 0 else traj**i * hor ** (H - 1 - h)
                        eps[b, n, h, d] = sigma * acc
        cand = np.clip(nominal[:, None] + eps, -1.0, 1.0)
        rewards = -model.cost(cand)  # (B, N)
        for b in range(B):
            r = rewards[b]
            logits = (r - r[0]) / r.std() / temperature
            w = np.exp(logits - logits.max())
            w /= w.sum()
            nominal[b] = np.einsum("n,nhd->hd", w, cand[b])
    return nominal


@pytest.mark.parametrize("kind", ["nodes", "lowpass", "colored", "white"])
def test_plan_equals_step_by_step_reference(kind):
    sampler = {
        "nodes": NodeSpline(0.7, 5),
        "lowpass": lp.LowPass(0.7, 3.0, 2, 0.02),
        "colored": lp.Colored(0.7, 1.5),
        "white": lp.White(0.7),
    }[kind]
    ctrl = DialMPC(
        model=Quadratic(),
        sampler=sampler,
        nu=NU,
        horizon=H,
        num_samples=N,
        batch_size=B,
        iterations=2,
        first_iterations=3,
        u_min=-1,
        u_max=1,
        seed=4,
        dtype=torch.float64,
    )
    rng = np.random.default_rng(0)
    for call, iters in enumerate(
        (3, 2, 2)
    ):  # the first plan after construction runs first_iterations
        before = ctrl.nominal.numpy().copy()
        if call == 0:
            before = rng.uniform(-0.5, 0.5, before.shape)
            ctrl.nominal.copy_(torch.from_numpy(before))
        ref = _reference_plan(sampler, before, ctrl.generator.get_state(), iters, 0.7)
        res = ctrl.plan(torch.zeros(B, 1))
        np.testing.assert_allclose(res.controls.numpy(), ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(
            res.controls[:, 0].numpy(), np.clip(before[:, 0], -1, 1), rtol=1e-14, atol=1e-15
        )  # kept
        # shift: drop the first step, fill zero; with nodes project back onto the splines
        shifted = np.concatenate([ref[:, 1:], np.zeros((B, 1, NU))], axis=1)
        if kind == "nodes":
            shifted = np.einsum("hg,bgd->bhd", sampler.projection(H), shifted)
        ctrl.shift()
        np.testing.assert_allclose(ctrl.nominal.numpy(), shifted, rtol=1e-10, atol=1e-12)
    ctrl.reset()
    assert bool(ctrl.fresh.all())


def test_constructors_and_weights_are_scale_free():
    m = Quadratic()
    lpd = LPDialMPC(
        model=m, nu=NU, horizon=H, num_samples=N, cutoff_hz=3.0, order=3, dt=0.02, seed=0
    )
    col = ColoredDialMPC(model=m, nu=NU, horizon=H, num_samples=N, beta=1.0, seed=0)
    assert isinstance(lpd.sampler, lp.LowPass) and isinstance(col.sampler, lp.Colored)
    assert (
        float(lpd.temperature) == pytest.approx(0.05)
        and lpd.include_nominal
        and lpd.shift_mode == "zero"
    )
    # std-normalised weights do not change when the costs are scaled and shifted
    c = torch.tensor([[3.0, 1.0, 2.0, float("inf")] + [5.0] * (N - 4)])
    d1 = DialMPC(model=m, nu=NU, horizon=H, num_samples=N)
    _, w1, _ = d1.weights(c)
    _, w2, _ = d1.weights(10.0 * c - 7.0)
    torch.testing.assert_close(w1, w2)
    assert w1[0, 3] == 0 and torch.isclose(w1.sum(), torch.tensor(1.0))


def test_per_row_reset_reruns_first_iterations_on_that_row_only():
    kw = dict(
        model=Quadratic(),
        sampler=lp.White(0.7),
        nu=NU,
        horizon=H,
        num_samples=N,
        iterations=2,
        first_iterations=3,
        u_min=-1,
        u_max=1,
        dtype=torch.float64,
    )
    ctrl = DialMPC(batch_size=2, seed=1, **kw)
    ctrl.plan(torch.zeros(2, 1))
    ctrl.shift()
    warm = ctrl.nominal[0].clone()
    ctrl.reset(rows=torch.tensor([False, True]))
    assert ctrl.fresh.tolist() == [False, True]
    assert torch.equal(ctrl.nominal[1], ctrl.plan_init[1]) and torch.equal(ctrl.nominal[0], warm)
    draws = []
    for i in range(3):  # the rounds' annealed draws, as the controller makes them
        ctrl._round = i
        draws.append(ctrl.sample_perturbations().clone())
    it = iter(draws)
    ctrl.sample_perturbations = lambda: next(it).clone()
    got = ctrl.plan(torch.zeros(2, 1), return_rollouts=True)
    assert not bool(ctrl.fresh.any())
    fresh, kept = DialMPC(batch_size=1, **kw), DialMPC(batch_size=1, **kw)
    kept.nominal.copy_(warm[None])
    kept.fresh.zero_()
    for ref, row, rounds in ((fresh, 1, 3), (kept, 0, 2)):  # 3 rounds when reset, 2 when warm
        it_ref = iter([d[row : row + 1] for d in draws[:rounds]])
        ref.sample_perturbations = lambda it_ref=it_ref: next(it_ref).clone()
        want = ref.plan(torch.zeros(1, 1), return_rollouts=True)
        torch.testing.assert_close(got.controls[row], want.controls[0], rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(got.costs[row], want.costs[0], rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(got.weights[row], want.weights[0], rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(got.candidates[row], want.candidates[0], rtol=1e-12, atol=1e-12)


def test_bound_sampler_sample_mixed_is_transform_of_the_same_normals():
    """The public draw Dial-MPC uses: ``across_dims(mix @ z)`` with ``z`` from the generator."""
    cov = torch.tensor([[0.5, 0.2], [0.2, 0.3]], dtype=torch.float64)
    noise = lp.LowPass(1.0, 3.0, 2, 0.02, cov=cov, mu=[0.1, -0.2]).bind(H, NU, dtype=torch.float64)
    eps = noise.sample_mixed(noise.mix, (B, N), torch.Generator().manual_seed(8))
    g = torch.Generator().manual_seed(8)
    z = torch.randn((noise.num_factors, B, N, NU), generator=g, dtype=torch.float64)
    torch.testing.assert_close(eps, noise.transform(z.movedim(0, -2)), rtol=1e-12, atol=1e-12)
    tril = np.linalg.cholesky(cov.numpy())
    want = np.einsum("hk,kbnd->bnhd", noise.mix.numpy(), z.numpy()) @ tril.T
    np.testing.assert_allclose(eps.numpy(), want + np.array([0.1, -0.2]), rtol=1e-12, atol=1e-12)
    assert eps.shape == (B, N, H, NU) and eps.movedim(-2, 0).is_contiguous()  # time-major
    with pytest.raises(ValueError, match="mix"):
        noise.sample_mixed(noise.mix[0], (B, N))
