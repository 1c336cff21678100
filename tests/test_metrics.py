"""MSSD and MSGFD against hand-computed values and an independent polynomial-fit reference."""

import numpy as np
import pytest
import torch

from torch_lpmppi import metrics


def test_mssd_of_a_parabola_is_its_constant_second_derivative_squared():
    dt = 0.05
    t = np.arange(50) * dt
    u = np.stack([t**2, -3 * t**2 + t], axis=1)  # second derivatives 2 and -6
    assert metrics.mssd(u, dt=dt) == pytest.approx((2**2 + 6**2) / 2, rel=1e-9)
    assert metrics.mssd(torch.tensor(u), dt=dt) == pytest.approx(20.0, rel=1e-9)


def test_mssd_of_alternating_signal_with_unit_dt_is_sixteen():
    u = np.array([1.0, -1.0] * 10)
    assert metrics.mssd(u) == pytest.approx(16.0)  # |1 - 2(-1) + 1| = 4


def _savgol_reference(x, window, order):
    """Least-squares polynomial per window; edges from the first/last window's polynomial."""
    n, half = len(x), window // 2
    out = np.empty(n)
    idx = np.arange(window)
    for t in range(half, n - half):
        coef = np.polyfit(idx, x[t - half : t + half + 1], order)
        out[t] = np.polyval(coef, half)
    first = np.polyfit(idx, x[:window], order)
    last = np.polyfit(idx, x[-window:], order)
    out[:half] = np.polyval(first, idx[:half])
    out[n - half :] = np.polyval(last, idx[window - half :])
    return out


@pytest.mark.parametrize("window,order", [(11, 3), (7, 2)])
def test_msgfd_equals_polynomial_fit_reference(window, order):
    x = np.random.default_rng(0).standard_normal(60)
    ref = np.mean((x - _savgol_reference(x, window, order)) ** 2)
    assert metrics.msgfd(x, window_length=window, polyorder=order) == pytest.approx(ref, rel=1e-9)


def test_msgfd_of_a_cubic_is_zero_and_of_noise_is_positive():
    t = np.linspace(-1, 1, 40)
    assert metrics.msgfd(t**3 - t) < 1e-25
    assert metrics.msgfd(np.random.default_rng(1).standard_normal((40, 3))) > 0.1


def test_metrics_reject_short_or_misshaped_signals():
    with pytest.raises(ValueError, match="at least 3 steps"):
        metrics.mssd([1.0, 2.0])
    with pytest.raises(ValueError, match="window_length"):
        metrics.msgfd(np.zeros(5))
    with pytest.raises(ValueError, match="shape"):
        metrics.mssd(np.zeros((3, 3, 3)))
