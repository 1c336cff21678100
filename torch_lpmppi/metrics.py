"""Smoothness metrics of applied control signals (the paper's Table: MSSD and MSGFD)."""

from __future__ import annotations

import numpy as np
import scipy.signal
import torch

__all__ = ["mssd", "msgfd"]


def _as_array(u) -> np.ndarray:
    a = u.detach().cpu().double().numpy() if torch.is_tensor(u) else np.asarray(u, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"controls must have shape (T,) or (T, nu), got {a.shape}")
    return a


def mssd(controls, dt: float = 1.0) -> float:
    """Mean Squared Second Derivative of an applied control signal.

    ``mean_{t, d} ((u[t+1, d] - 2 u[t, d] + u[t-1, d]) / dt**2) ** 2`` over the T - 2 interior
    steps and all nu dimensions.

    Parameters
    ----------
    controls : (T,) or (T, nu) array or tensor, T >= 3
    dt : float
        Control period in seconds. ``dt=1`` gives the mean squared second *difference*
        (per-sample units), the scale of the paper's Table (its values, about 0.4 to 2 for
        Ant-v5 controls in [-1, 1], match second differences, not derivatives in 1/s**2).

    Examples
    --------
    A control alternating between 0 and 1 has second differences of +-2:

    >>> from torch_lpmppi.metrics import mssd
    >>> mssd([0.0, 1.0, 0.0, 1.0, 0.0])
    4.0
    >>> mssd([0.0, 1.0, 0.0, 1.0, 0.0], dt=0.5)  # second derivative: (2 / 0.5**2)**2
    64.0
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    a = _as_array(controls)
    if a.shape[0] < 3:
        raise ValueError(f"MSSD needs at least 3 steps, got {a.shape[0]}")
    d2 = (a[2:] - 2.0 * a[1:-1] + a[:-2]) / dt**2
    return float(np.mean(d2**2))


def msgfd(controls, window_length: int = 11, polyorder: int = 3) -> float:
    """Mean Savitzky-Golay Filter Deviation: ``mean_{t, d} (u - savgol(u)) ** 2``.

    The smoothed copy is ``scipy.signal.savgol_filter(u, window_length, polyorder, axis=0)``
    (default ``mode="interp"``: the edges are fitted by one polynomial). Defaults: a window of
    11 steps (0.55 s at the Gymnasium MuJoCo dt = 0.05 s) and a cubic polynomial, so a signal
    that is locally cubic over half a second scores 0.

    Parameters
    ----------
    controls : (T,) or (T, nu) array or tensor, T >= window_length

    Examples
    --------
    A cubic is its own cubic Savitzky-Golay fit; noise is not:

    >>> import numpy as np
    >>> from torch_lpmppi.metrics import msgfd
    >>> msgfd(np.arange(20.0) ** 3) < 1e-12
    True
    >>> msgfd(np.random.default_rng(0).normal(size=(200, 2))) > 0.5
    True
    """
    a = _as_array(controls)
    if window_length % 2 == 0 or window_length <= polyorder:
        raise ValueError(
            f"window_length must be odd and > polyorder={polyorder}, got {window_length}"
        )
    if a.shape[0] < window_length:
        raise ValueError(
            f"MSGFD needs at least window_length={window_length} steps, got {a.shape[0]}"
        )
    smooth = scipy.signal.savgol_filter(a, window_length, polyorder, axis=0)
    return float(np.mean((a - smooth) ** 2))
