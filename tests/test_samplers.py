"""Samplers against independent references (closed forms, scipy.signal, the colorednoise
package)."""

import numpy as np
import pytest
import scipy.interpolate
import scipy.linalg
import scipy.signal
import torch

import torch_lpmppi as lp


@pytest.mark.parametrize("order,cutoff", [(1, 1.0), (2, 3.0), (4, 0.5), (8, 6.0)])
def test_lowpass_zero_init_filtering_equals_scipy_sosfilt(order, cutoff):
    s = lp.LowPass(sigma=[0.7, 1.3], cutoff_hz=cutoff, order=order, dt=0.05, init="zero")
    z = torch.randn(6, 40, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    out = s.transform(z).numpy()
    sos = scipy.signal.butter(order, cutoff, fs=20.0, output="sos")
    ref = scipy.signal.sosfilt(sos, z.numpy(), axis=-2) * s.gain(40) * np.array([0.7, 1.3])
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10)


def test_lowpass_zero_init_mean_std_is_sigma_and_first_steps_explore_less():
    s = lp.LowPass(sigma=1.0, cutoff_hz=2.0, order=3, dt=0.05, init="zero")
    std = np.sqrt(s.variance(30))
    assert np.mean(std) == pytest.approx(1.0, abs=1e-12)
    assert std[0] < 0.5 * std[-1]


def _state_space_autocovariance(sos, lags):
    """Stationary autocovariance of the filter output from the discrete Lyapunov equation."""
    b, a = scipy.signal.sos2tf(sos)
    A, B, C, D = scipy.signal.tf2ss(b, a)
    P = scipy.linalg.solve_discrete_lyapunov(A, B @ B.T)
    r = [float((C @ P @ C.T + D @ D.T)[0, 0])]
    Ak = np.eye(A.shape[0])
    for _ in range(1, lags):
        r.append(float((C @ A @ Ak @ P @ C.T + C @ Ak @ B @ D.T)[0, 0]))
        Ak = A @ Ak
    return np.array(r)


@pytest.mark.parametrize("order,cutoff", [(1, 2.0), (2, 3.0), (5, 1.0)])
def test_lowpass_stationary_covariance_equals_lyapunov_solution(order, cutoff):
    s = lp.LowPass(sigma=1.0, cutoff_hz=cutoff, order=order, dt=0.05, init="stationary")
    h = 25
    r = _state_space_autocovariance(s.sos, h)
    lag = np.abs(np.arange(h)[:, None] - np.arange(h)[None, :])
    np.testing.assert_allclose(s.covariance(h), r[lag] / r[0], atol=1e-8)
    np.testing.assert_allclose(s.variance(h), 1.0, atol=1e-8)


def test_lowpass_empirical_periodogram_of_20k_draws_matches_psd():
    h, dt = 64, 0.05
    s = lp.LowPass(sigma=0.8, cutoff_hz=3.0, order=2, dt=dt, init="stationary")
    eps = s.sample(
        (20000,), h, nu=1, dtype=torch.float64, generator=torch.Generator().manual_seed(1)
    )[..., 0]
    f, pxx = scipy.signal.periodogram(eps.numpy(), fs=1 / dt, detrend=False, axis=-1)
    emp = pxx.mean(axis=0)
    ana = s.psd(f, horizon=h)
    band = ana > 1e-3 * ana.max()
    assert np.max(np.abs(emp[band] / ana[band] - 1)) < 0.06


def test_lowpass_welch_of_long_draws_matches_infinite_horizon_psd():
    dt = 0.05
    s = lp.LowPass(sigma=1.0, cutoff_hz=2.0, order=2, dt=dt, init="stationary")
    eps = s.sample(
        (400,), 1024, nu=1, dtype=torch.float64, generator=torch.Generator().manual_seed(2)
    )[..., 0]
    f, pxx = scipy.signal.welch(eps.numpy(), fs=1 / dt, nperseg=256, detrend=False, axis=-1)
    emp = pxx.mean(axis=0)
    ana = s.psd(f)
    band = (f > 0) & (f < 6.0)
    assert np.max(np.abs(emp[band] / ana[band] - 1)) < 0.1
    # Total power equals the variance (Parseval): integral of the one-sided density.
    fine = np.linspace(0, 10, 20001)
    assert np.trapezoid(s.psd(fine), fine) == pytest.approx(1.0, rel=1e-3)


def test_white_psd_is_flat_two_sigma_squared_dt():
    s = lp.White(sigma=1.5, dt=0.02)
    f = np.linspace(1, 24, 10)
    np.testing.assert_allclose(s.psd(f), 2 * 1.5**2 * 0.02)
    np.testing.assert_allclose(s.psd(f, horizon=16), 2 * 1.5**2 * 0.02, rtol=1e-12)


@pytest.mark.parametrize("beta", [0.5, 1.0, 1.5, 2.0])
def test_colored_empirical_psd_slope_matches_minus_beta(beta):
    h = 256
    s = lp.Colored(sigma=1.0, beta=beta)
    eps = s.sample(
        (4000,), h, nu=1, dtype=torch.float64, generator=torch.Generator().manual_seed(3)
    )[..., 0]
    f, pxx = scipy.signal.periodogram(eps.numpy(), axis=-1)
    band = (f > 2.0 / h) & (f < 0.45)
    slope = np.polyfit(np.log(f[band]), np.log(pxx.mean(axis=0)[band]), 1)[0]
    assert slope == pytest.approx(-beta, abs=0.15)


@pytest.mark.parametrize("h", [16, 25])
def test_colored_covariance_agrees_with_colorednoise_package(h):
    colorednoise = pytest.importorskip("colorednoise")
    beta = 1.3
    ref = colorednoise.powerlaw_psd_gaussian(beta, (200000, h), random_state=0)
    ref = ref / ref.std()
    emp = np.cov(ref, rowvar=False)
    cov = lp.Colored(1.0, beta).covariance(h)
    np.testing.assert_allclose(np.diag(cov), 1.0, atol=1e-10)
    np.testing.assert_allclose(cov, emp, atol=0.02)


def test_spline_perturbation_is_a_natural_cubic_spline_through_its_knots():
    h, k = 20, 5
    s = lp.Spline(sigma=1.0, num_knots=k)
    m = s.unit_matrix(h)
    knots = np.linspace(0, h - 1, k)
    z = np.random.default_rng(0).standard_normal(k)
    curve = m @ z
    gain = m[0, 0]  # the first knot sits on step 0, where only its own basis function is 1
    ref = scipy.interpolate.CubicSpline(knots, z, bc_type="natural")(np.arange(h))
    np.testing.assert_allclose(curve, gain * ref, rtol=1e-10, atol=1e-12)
    assert np.mean(s.variance(h)) == pytest.approx(1.0)
    zt = torch.as_tensor(z)[:, None]
    np.testing.assert_allclose(s.transform(zt, horizon=h)[:, 0].numpy(), curve, rtol=1e-12)
    with pytest.raises(ValueError, match="needs horizon"):
        s.transform(zt)


def test_vector_sigma_scales_each_dimension():
    s = lp.White(sigma=[0.5, 2.0])
    eps = s.sample((50000,), 4, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    np.testing.assert_allclose(eps.std(dim=(0, 1)).numpy(), [0.5, 2.0], rtol=0.02)
    assert s.psd([0.25]).shape == (1, 2)


def test_sample_same_generator_seed_gives_same_noise():
    s = lp.LowPass(1.0, 2.0, 2, 0.05)
    a = s.sample((3, 4), 10, nu=2, generator=torch.Generator().manual_seed(7))
    b = s.sample((3, 4), 10, nu=2, generator=torch.Generator().manual_seed(7))
    assert torch.equal(a, b) and a.shape == (3, 4, 10, 2)


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: lp.LowPass(1.0, cutoff_hz=10.0, order=2, dt=0.05), r"cutoff_hz.*\(0, 10\).*10"),
        (lambda: lp.LowPass(1.0, cutoff_hz=-1.0, order=2, dt=0.05), "cutoff_hz"),
        (lambda: lp.LowPass(1.0, cutoff_hz=2.0, order=0, dt=0.05), "order must be an integer >= 1"),
        (lambda: lp.LowPass(1.0, cutoff_hz=2.0, order=2.5, dt=0.05), "order"),
        (lambda: lp.LowPass(0.0, cutoff_hz=2.0, order=2, dt=0.05), "sigma must be finite and > 0"),
        (lambda: lp.LowPass(1.0, cutoff_hz=2.0, order=2, dt=0.05, init="warm"), "init"),
        (lambda: lp.White(sigma=[1.0, -1.0]), "sigma"),
        (lambda: lp.Colored(1.0, beta=-1.0), "beta"),
        (lambda: lp.Spline(1.0, num_knots=1), "num_knots"),
        (lambda: lp.Spline(1.0, num_knots=12).matrix(10), "num_knots must be <= horizon=10"),
        (lambda: lp.White(1.0).matrix(1), "horizon must be an integer >= 2"),
    ],
)
def test_sampler_rejects_bad_parameters_with_named_error(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_spline_has_no_infinite_horizon_spectrum():
    with pytest.raises(NotImplementedError):
        lp.Spline(1.0, 4).psd([0.1])
    assert lp.Spline(1.0, 4).psd([0.1, 0.2], horizon=20).shape == (2,)


# -- the bound sampler: one sampling API, state = the specification ------------------------------
FAMILIES = [
    lp.White([0.5, 2.0], dt=0.05),
    lp.LowPass([0.5, 2.0], cutoff_hz=3.0, order=2, dt=0.05),
    lp.LowPass([0.5, 2.0], cutoff_hz=1.0, order=3, dt=0.05, init="zero"),
    lp.Colored([0.5, 2.0], beta=1.5, dt=0.05),
    lp.Spline([0.5, 2.0], num_knots=5, dt=0.05),
]


@pytest.mark.parametrize("spec", FAMILIES, ids=repr)
def test_bound_sample_is_sigma_times_the_unit_matrix_applied_to_the_generators_normals(spec):
    h = 12
    bound = spec.bind(h, dtype=torch.float64)
    eps = bound.sample((3, 4), torch.Generator().manual_seed(5))
    assert eps.shape == (3, 4, h, 2)
    # Reference: the same normals, drawn step by step in the documented (K, *batch, nu) order.
    k = spec.unit_matrix(h).shape[1]
    z = torch.randn(
        (k, 3, 4, 2), generator=torch.Generator().manual_seed(5), dtype=torch.float64
    ).numpy()
    m = spec.unit_matrix(h)
    ref = np.zeros((3, 4, h, 2))
    for i in range(3):
        for j in range(4):
            for d in range(2):
                ref[i, j, :, d] = spec.sigma[d].item() * (m @ z[:, i, j, d])
    np.testing.assert_allclose(eps.numpy(), ref, rtol=1e-12, atol=1e-12)
    # The unbound shorthand is the same draw.
    again = spec.sample((3, 4), h, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    assert torch.equal(again, eps)


@pytest.mark.parametrize("spec", FAMILIES, ids=repr)
def test_sampler_config_rebuilds_an_equal_sampler(spec):
    again = lp.Sampler.from_config(spec.family(), spec.config())
    assert again == spec and type(again) is type(spec) and repr(again) == repr(spec)
    np.testing.assert_array_equal(again.unit_matrix(10), spec.unit_matrix(10))
    assert lp.White(1.0) != lp.White(2.0)


def test_bound_sampler_keeps_its_own_copy_and_rederives_tensors_after_to():
    spec = lp.LowPass(1.0, cutoff_hz=2.0, order=2, dt=0.05)
    bound = spec.bind(16, 1, dtype=torch.float64)
    spec.sigma.fill_(7.0)  # later changes to the user's object do not reach the bound copy
    assert float(bound.scale) == 1.0 and float(bound.spec.sigma) == 1.0
    fresh = bound.spec.bind(16, 1, dtype=torch.float64)
    bound.to(torch.float16).to(
        torch.float64
    )  # derived from the float64 spec, not from float16 values
    assert torch.equal(bound.mix, fresh.mix) and bound.mix.dtype == torch.float64
    assert set(bound.state_dict()) == {
        "_extra_state"
    }  # the specification only; tensors are derived


def test_bound_sampler_state_dict_rebinds_to_the_loaded_specification():
    a = lp.LowPass(0.4, cutoff_hz=2.0, order=3, dt=0.05).bind(10, 1)
    b = lp.White(1.0).bind(10, 1)
    b.load_state_dict(a.state_dict())
    assert b.spec == a.spec and "LowPass" in repr(b)
    assert torch.equal(b.mix, a.mix) and torch.equal(b.scale, a.scale)
    g1, g2 = torch.Generator().manual_seed(0), torch.Generator().manual_seed(0)
    assert torch.equal(a.sample((5,), g1), b.sample((5,), g2))
    with pytest.raises(ValueError, match="bound to horizon=10, this sampler to horizon=12"):
        lp.White(1.0).bind(12, 1).load_state_dict(a.state_dict())
    with pytest.raises(ValueError, match="nu=1, this sampler to nu=2"):
        lp.White(1.0).bind(10, 2).load_state_dict(a.state_dict())


def test_sigma_given_as_a_covariance_matrix_is_explained():
    with pytest.raises(
        ValueError, match=r"sigma is the per-dimension standard deviation.*\(2, 2\) matrix"
    ):
        lp.White(torch.eye(2))
    with pytest.raises(ValueError, match="sigma must be a number"):
        lp.White("big")
