"""Small helpers that turn bad input into clear ``ValueError`` messages."""

from __future__ import annotations

import math
from typing import Any

import torch


def check_positive(name: str, value: Any) -> None:
    """Raise ``ValueError`` unless every element of ``value`` is a finite number > 0."""
    try:
        t = (
            torch.as_tensor(value, dtype=torch.float64)
            if not torch.is_tensor(value)
            else value.detach()
        )
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{name} must be a finite number > 0, got {_show(value)}") from None
    if t.numel() == 0 or not bool(torch.isfinite(t).all()) or not bool((t > 0).all()):
        raise ValueError(f"{name} must be finite and > 0, got {_show(value)}")


def check_int_at_least(name: str, value: Any, minimum: int) -> int:
    """Return ``int(value)``; raise ``ValueError`` unless it is an integer >= ``minimum``."""
    try:
        ok = not isinstance(value, bool) and float(value).is_integer() and int(value) >= minimum
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {_show(value)}")
    return int(value)


def check_frequency(name: str, value: float, dt: float) -> float:
    """Raise unless ``0 < value < Nyquist = 1 / (2 dt)``; return it as float."""
    nyquist = 0.5 / dt
    v = float(value)
    if not math.isfinite(v) or v <= 0 or v >= nyquist:
        raise ValueError(
            f"{name} must lie in (0, Nyquist) = (0, {nyquist:g}) Hz for dt={dt:g} s, "
            f"got {_show(value)}"
        )
    return v


def _show(value: Any) -> str:
    if torch.is_tensor(value):
        return (
            repr(value.tolist()) if value.numel() <= 8 else f"tensor of shape {tuple(value.shape)}"
        )
    return repr(value)
