"""How a planning round draws: reused memory, the truncated low-pass factor, and its stated
bound."""

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
import torch

import torch_lpmppi as lp


def _lyapunov_covariance(sos, horizon):
    """Stationary covariance (H, H) of the filter driven by unit white noise, normalised to unit
    variance, from the discrete Lyapunov equation of its state-space form (independent of the
    impulse-response route the sampler takes)."""
    A, B, C, D = scipy.signal.tf2ss(*scipy.signal.sos2tf(sos))
    P = scipy.linalg.solve_discrete_lyapunov(A, B @ B.T)
    # r[0] = C P C^T + D D^T; r[k] = C A^k P C^T + C A^(k-1) B D^T for k >= 1
    r = [float((C @ P @ C.T + D @ D.T)[0, 0])]
    Ak = np.eye(A.shape[0])
    for _ in range(1, horizon):
        r.append(float((C @ A @ Ak @ P @ C.T + C @ Ak @ B @ D.T)[0, 0]))
        Ak = A @ Ak
    r = np.array(r) / r[0]
    lag = np.abs(np.arange(horizon)[:, None] - np.arange(horizon)[None, :])
    return r[lag]


@pytest.mark.parametrize(
    "order,cutoff,horizon,expected_k",
    [(4, 1.0, 30, 18), (6, 2.0, 30, 19), (9, 3.5, 15, 12), (2, 3.0, 30, 30)],
)
@pytest.mark.parametrize("rtol", [float(np.finfo(np.float32).eps), 1e-5])
def test_truncated_lowpass_factor_is_within_the_stated_bound_of_the_lyapunov_covariance(
    order, cutoff, horizon, expected_k, rtol
):
    s = lp.LowPass(1.0, cutoff, order, 0.05)
    f = s.draw_factor(horizon, rtol=rtol)
    exact = _lyapunov_covariance(s.sos, horizon)
    err = np.linalg.norm(f @ f.T - exact, 2)
    assert err <= rtol * np.linalg.norm(exact, 2) + 1e-12
    # as few columns as the bound allows: every kept direction carries more than rtol * ||C||
    w = np.linalg.eigvalsh(exact)
    assert f.shape == (horizon, int((w > rtol * w[-1] * (1 + 1e-9)).sum()))
    if rtol < 1e-6:
        assert f.shape[1] == expected_k  # the numbers the docstring quotes
    if f.shape[1] == horizon:
        np.testing.assert_array_equal(
            f, s.unit_matrix(horizon)
        )  # nothing dropped: the exact square root


def test_bound_sampler_draws_fewer_normals_where_the_dtype_cannot_resolve_the_rest():
    assert (
        lp.LowPass(0.7, 1.0, 4, 0.05).bind(30, 1, dtype=torch.float32).num_normals == 30
    )  # exact by default
    s = lp.LowPass(0.7, 1.0, 4, 0.05, truncate=True)
    b32, b64 = s.bind(30, 1, dtype=torch.float32), s.bind(30, 1, dtype=torch.float64)
    assert (b32.num_factors, b32.num_normals) == (30, 18) and b64.num_normals == 30
    assert b32.to(torch.float64).num_normals == 30  # re-derived for the new dtype
    # transform keeps the exact square root (H normals in, the same map as the specification)
    z = torch.randn(4, 30, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    np.testing.assert_allclose(
        b64.transform(z).numpy(), 0.7 * (s.unit_matrix(30) @ z.numpy()), atol=1e-12
    )
    # the draws of the truncated factor: covariance sigma^2 C within Monte Carlo error
    eps = b32.sample((100000,), torch.Generator().manual_seed(1))[..., 0].double().numpy()
    emp = eps.T @ eps / len(eps)
    exact = 0.49 * _lyapunov_covariance(s.sos, 30)
    assert np.abs(emp - exact).max() < 0.02  # standard error about 0.49 * sqrt(2 / 1e5) = 0.002


SAMPLERS = [
    lp.White(0.5),
    lp.White([0.5, 2.0]),
    lp.LowPass(0.8, 3.0, 2, 0.05),
    lp.LowPass([0.3, 1.1], 2.0, 3, 0.05, init="zero"),
    lp.Colored(1.2, 1.0),
    lp.Spline([1.0, 0.4], 5),
]


@pytest.mark.parametrize("sampler", SAMPLERS, ids=repr)
def test_sample_reused_draws_the_numbers_of_sample_into_the_same_memory(sampler):
    b = sampler.bind(12, 2)
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    fresh = [b.sample((2, 5), g1) for _ in range(2)]
    first = b.sample_reused((2, 5), g2)
    assert torch.equal(first, fresh[0])
    ptr = first.data_ptr()
    second = b.sample_reused((2, 5), g2)
    assert second.data_ptr() == ptr and torch.equal(second, fresh[1])
    assert b.sample_reused((3, 5), g2).shape == (
        3,
        5,
        12,
        2,
    )  # another shape: new memory, right shape
    # the same distribution as the textbook formula scale * (mix @ z) with z from torch.randn
    z = torch.randn((b.num_factors, 2, 5, 2), generator=torch.Generator().manual_seed(3))
    mix = torch.eye(12) if b.mix is None else b.mix
    ref = (mix @ z.reshape(b.num_factors, -1)).reshape(12, 2, 5, 2).movedim(0, -2) * b.scale
    torch.testing.assert_close(fresh[0], ref, rtol=1e-5, atol=1e-6)


def _pendulum_controller(sampler, **kw):
    pend = lp.models.Pendulum()
    return lp.MPPI(
        pend.dynamics,
        pend.cost,
        nu=1,
        horizon=15,
        num_samples=64,
        batch_size=3,
        sampler=sampler,
        u_min=-2.0,
        u_max=2.0,
        seed=5,
        **kw,
    )


@pytest.mark.parametrize("sampler", [lp.White(1.0), lp.LowPass(1.0, 3.0, 2, 0.05)], ids=repr)
def test_a_round_in_reused_memory_plans_what_fresh_tensors_plan(sampler):
    """The plan equals Algorithm 1 computed step by step from fresh draws of the same generator."""
    ctrl = _pendulum_controller(sampler)
    x = torch.tensor([[math.pi, 0.0], [1.0, 0.5], [-0.5, 2.0]])
    gen = torch.Generator().manual_seed(5)
    nominal = ctrl.nominal.clone()
    results = []
    for _ in range(3):
        eps = ctrl.noise.sample((3, 64), gen)
        u = torch.clamp(nominal[:, None] + eps, -2.0, 2.0)
        w = torch.softmax(-(lambda j: j - j.min(1, keepdim=True).values)(ctrl.model(x, u)), dim=1)
        nominal = (w[:, :, None, None] * u).sum(1)
        results.append(ctrl.plan(x))
        torch.testing.assert_close(results[-1].controls, nominal, rtol=1e-5, atol=1e-6)
        nominal = results[-1].controls.clone()
    # what a plan returned is the caller's: later rounds do not write into it
    kept = results[0].controls.clone(), results[0].costs.clone(), results[0].weights.clone()
    ctrl.plan(x)
    assert all(
        torch.equal(a, b)
        for a, b in zip(kept, (results[0].controls, results[0].costs, results[0].weights))
    )


def test_per_dimension_bounds_still_clip_each_dimension():
    seen = []

    def model(state, U):  # trajectory form: records the candidates' range per dimension
        seen.append((U.amin(dim=(0, 1, 2)), U.amax(dim=(0, 1, 2))))
        return (U**2).sum(dim=(2, 3))

    ctrl = lp.MPPI(
        model=model,
        nu=2,
        horizon=6,
        num_samples=200,
        sampler=lp.White(5.0),
        u_min=[-1.0, -0.2],
        u_max=[1.0, 3.0],
        seed=0,
    )
    assert not isinstance(ctrl._clip[0], float)
    ctrl(torch.zeros(1, 1))
    lo, hi = seen[-1]
    torch.testing.assert_close(lo, torch.tensor([-1.0, -0.2]))
    torch.testing.assert_close(hi, torch.tensor([1.0, 3.0]))
    uniform = lp.MPPI(
        model=model,
        nu=2,
        horizon=6,
        num_samples=200,
        sampler=lp.White(5.0),
        u_min=-1.0,
        u_max=1.0,
        seed=0,
    )
    assert uniform._clip == (-1.0, 1.0)
    uniform(torch.zeros(1, 1))
    assert float(seen[-1][0].min()) == -1.0 and float(seen[-1][1].max()) == 1.0


def test_returned_rollouts_are_not_overwritten_by_the_next_round():
    ctrl = _pendulum_controller(lp.LowPass(1.0, 3.0, 2, 0.05))
    x = torch.tensor([[math.pi, 0.0], [1.0, 0.5], [-0.5, 2.0]])
    first = ctrl.plan(x, return_rollouts=True)
    kept = first.candidates.clone()
    ctrl.plan(x, return_rollouts=True)
    assert torch.equal(first.candidates, kept)
    assert float(kept.abs().max()) <= 2.0 and kept.shape == (3, 64, 15, 1)


@pytest.mark.parametrize(
    "sampler",
    [
        lp.White(cov=[[1.0, 0.3], [0.3, 0.5]], mu=[0.2, -0.1]),
        lp.LowPass(cov=[[1.0, 0.3], [0.3, 0.5]], cutoff_hz=3.0, dt=0.05),
        lp.LowPass([0.5, 1.0], 3.0, 2, 0.05, mu=[1.0, 0.0]),
    ],
    ids=repr,
)
def test_sample_reused_keeps_the_mean_and_the_covariance_across_dimensions(sampler):
    b = sampler.bind(10, 2)
    fresh = b.sample((4, 3), torch.Generator().manual_seed(0))
    reused = b.sample_reused((4, 3), torch.Generator().manual_seed(0))
    torch.testing.assert_close(reused, fresh, rtol=0, atol=0)
    # and both are the documented map of the normals: transform(z) = across-dims(mix @ z)
    z = torch.randn((b.num_factors, 4, 3, 2), generator=torch.Generator().manual_seed(0)).movedim(
        0, -2
    )
    torch.testing.assert_close(fresh, b.transform(z), rtol=1e-5, atol=1e-6)


# -- draw="recursion": the Butterworth filter run step by step ---------------------------------

RECURSIONS = [
    (2, 3.0, "stationary"),
    (1, 2.0, "stationary"),
    (5, 1.0, "stationary"),
    (4, 1.0, "stationary"),
    (3, 2.0, "zero"),
    (2, 3.0, "zero"),
]


@pytest.mark.parametrize("order,cutoff,init", RECURSIONS)
def test_recursion_draw_has_exactly_the_matrix_draws_covariance(order, cutoff, init):
    """Closed form (the state covariance propagated through the cascade) against the covariance
    the matrix draw samples (the bound sampler's mix M M^T) and, stationary, against the Lyapunov
    solution of scipy's own state-space form: equal to 1e-10 in float64."""
    s = lp.LowPass(1.0, cutoff, order, 0.05, init=init, draw="recursion")
    for horizon in (8, 30):
        mix = s.bind(horizon, 1, dtype=torch.float64).mix.numpy()
        np.testing.assert_allclose(s.recursion_covariance(horizon), mix @ mix.T, rtol=0, atol=1e-10)
        np.testing.assert_allclose(
            s.recursion_covariance(horizon), s.covariance(horizon), rtol=0, atol=1e-10
        )
        if init == "stationary":
            np.testing.assert_allclose(
                s.recursion_covariance(horizon), _lyapunov_covariance(s.sos, horizon), atol=1e-8
            )


@pytest.mark.parametrize("order,cutoff,init", RECURSIONS)
def test_recursion_draw_filters_its_normals_as_scipy_sosfilt_does(order, cutoff, init):
    """The torch loop (eager in place, and functional) against scipy.signal.sosfilt started from the
    drawn state (zi = L z[:J], sosfilt's transposed direct form II state)."""
    s = lp.LowPass(1.0, cutoff, order, 0.05, init=init, draw="recursion")
    b = s.bind(20, 1, dtype=torch.float64)
    sos, factor = s.recursion(20)
    j = factor.shape[1]
    z = torch.randn(j + 20, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    zi = (factor @ z[:j].numpy()).reshape(len(sos), 2, 7)
    ref = scipy.signal.sosfilt(sos, z[j:].numpy(), axis=0, zi=zi)[0]
    np.testing.assert_allclose(b.filter_normals(z).numpy(), ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        b.filter_normals(z, out=torch.empty(20, 7, dtype=torch.float64)).numpy(),
        ref,
        rtol=0,
        atol=1e-12,
    )
    assert b.num_normals == j + 20 and (
        j == 0 if init == "zero" else order <= j <= order + order % 2
    )


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_recursion_draws_empirical_covariance_is_within_its_sampling_bound(dtype):
    """n = 40000 draws (H = 30): every entry of the empirical covariance within 5 standard errors
    sqrt((C_ij^2 + C_ii C_jj) / n) of sigma^2 C (Wishart second moments; over the 465 entries a
    false alarm has probability below 3e-4), and n tr(C^-1 S) / sigma^2 ~ chi2(n H) within 5 of its
    standard deviations sqrt(2 n H)."""
    sigma, h, n = 0.7, 30, 40000
    s = lp.LowPass(sigma, 3.0, 2, 0.05, draw="recursion")
    eps = (
        s.bind(h, 1, dtype=dtype)
        .sample((n,), torch.Generator().manual_seed(4))[..., 0]
        .double()
        .numpy()
    )
    c = sigma**2 * s.covariance(h)
    emp = eps.T @ eps / n
    se = np.sqrt((c**2 + np.outer(np.diag(c), np.diag(c))) / n)
    assert np.max(np.abs(emp - c) / se) < 5.0
    chi2 = n * np.trace(np.linalg.solve(c, emp))
    assert abs(chi2 - n * h) < 5.0 * np.sqrt(2.0 * n * h)
    # the bound is tight enough to see a wrong draw: the zero start's covariance fails it
    wrong = sigma**2 * lp.LowPass(1.0, 3.0, 2, 0.05, init="zero").covariance(h)
    assert abs(n * np.trace(np.linalg.solve(wrong, emp)) - n * h) > 5.0 * np.sqrt(2.0 * n * h)


def test_recursion_draws_periodogram_matches_the_psd():
    h, dt = 64, 0.05
    s = lp.LowPass(0.8, 3.0, 2, dt, draw="recursion")
    eps = s.sample(
        (20000,), h, nu=1, dtype=torch.float64, generator=torch.Generator().manual_seed(1)
    )[..., 0]
    f, pxx = scipy.signal.periodogram(eps.numpy(), fs=1 / dt, detrend=False, axis=-1)
    emp, ana = pxx.mean(axis=0), s.psd(f, horizon=h)
    band = ana > 1e-3 * ana.max()
    assert np.max(np.abs(emp[band] / ana[band] - 1)) < 0.06


def test_recursion_draw_is_a_recorded_setting_and_keeps_the_sampler_api():
    s = lp.LowPass([0.5, 1.0], 3.0, 2, 0.05, draw="recursion", mu=[0.1, 0.0])
    assert s.config()["draw"] == "recursion" and "draw" not in lp.LowPass(1.0).config()
    assert lp.Sampler.from_config(s.family(), s.config()) == s and s != lp.LowPass(
        [0.5, 1.0], 3.0, 2, 0.05, mu=[0.1, 0.0]
    )
    b = s.bind(12)
    fresh = b.sample((4, 3), torch.Generator().manual_seed(0))
    reused = b.sample_reused((4, 3), torch.Generator().manual_seed(0))
    assert torch.equal(fresh, reused) and fresh.shape == (4, 3, 12, 2)
    # the documented map: scale * filter(z) + mu, z in the (J + H, *batch, nu) order of sample
    z = torch.randn((b.num_normals, 4, 3, 2), generator=torch.Generator().manual_seed(0))
    ref = (
        b.filter_normals(z.reshape(b.num_normals, -1)).reshape(12, 4, 3, 2).movedim(0, -2) * b.scale
        + b.loc
    )
    torch.testing.assert_close(fresh, ref, rtol=0, atol=1e-6)
    ctrl = _pendulum_controller(lp.LowPass(1.0, 3.0, 2, 0.05, draw="recursion"))
    assert ctrl.plan(torch.zeros(3, 2)).controls.shape == (3, 15, 1)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"draw": "fir"}, "draw must be 'matrix' or 'recursion'"),
        ({"draw": "recursion", "truncate": True}, "truncate"),
    ],
)
def test_recursion_draw_rejects_what_it_cannot_do(kw, match):
    with pytest.raises(ValueError, match=match):
        lp.LowPass(1.0, 3.0, 2, 0.05, **kw)
    with pytest.raises(ValueError, match="draw='recursion'"):
        lp.LowPass(1.0).bind(10, 1).filter_normals(torch.zeros(10, 1))


def test_recursion_draw_survives_dtype_moves_state_dicts_and_a_full_covariance():
    s = lp.LowPass(cov=[[1.0, 0.3], [0.3, 0.5]], cutoff_hz=3.0, dt=0.05, draw="recursion")
    b = s.bind(10, dtype=torch.float32)
    b64 = b.to(torch.float64)  # re-derived from the float64 specification
    assert b64.num_normals == 12 and b64._start_factor.dtype == torch.float64
    fresh = b64.sample((3000,), torch.Generator().manual_seed(0))
    assert torch.equal(fresh[:2], b64.sample_reused((3000,), torch.Generator().manual_seed(0))[:2])
    flat = fresh.reshape(3000, -1).numpy()  # (N, H * nu), step-major: covariance kron(C, S)
    exact = np.kron(s.covariance(10), np.array([[1.0, 0.3], [0.3, 0.5]]))
    assert (
        np.abs(flat.T @ flat / 3000 - exact).max() < 0.1
    )  # standard error <= sqrt(2 / 3000) = 0.026
    # loading its state_dict rebinds a matrix-draw sampler to the recursion draw (the recorded spec)
    other = lp.LowPass(1.0, 3.0, 2, 0.05).bind(10, 2)
    other.load_state_dict(b.state_dict())
    assert other.spec == s and other.num_normals == 12
