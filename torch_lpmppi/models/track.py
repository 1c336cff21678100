"""Oval race track (two straights joined by two semicircles) with batched Frenet helpers.

Centerline, driven counter-clockwise, centred at the origin: the bottom straight runs along
``y = -R`` from ``x = -S/2`` to ``x = S/2`` (``s = 0`` at its start, heading 0), then the right
semicircle about ``(S/2, 0)``, the top straight back along ``y = R``, and the left semicircle
about ``(-S/2, 0)``. Total length ``2 S + 2 pi R``. The lateral offset ``n`` is positive to the
left of the driving direction (towards the inside of the oval).
"""

from __future__ import annotations

import math

import torch

__all__ = ["OvalTrack"]


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles to ``[-pi, pi)``; any shape."""
    return torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi


class OvalTrack:
    """An oval track of given centerline length, corner radius and width.

    Parameters
    ----------
    length : float
        Centerline length [m] (default 14.2, the paper's track).
    radius : float
        Radius of the two semicircles' centerline [m] (default 1.5); the straights get
        ``S = (length - 2 pi radius) / 2 > 0``.
    width : float
        Track width ``T_w`` [m] (default 1.0); must be < 2 radius.

    Examples
    --------
    The paper's 14.2 m oval: a point 0.3 m inside the bottom straight's middle, in Frenet
    coordinates:

    >>> import torch
    >>> from torch_lpmppi.models import OvalTrack
    >>> track = OvalTrack()
    >>> s, n, theta = track.to_frenet(torch.tensor([0.0]), torch.tensor([-1.2]))
    >>> round(float(s), 4), round(float(n), 4)
    (1.1938, 0.3)
    >>> track.progress(torch.tensor([14.0]), torch.tensor([0.2]))  # across the finish line
    tensor([0.4000])
    """

    def __init__(self, length: float = 14.2, radius: float = 1.5, width: float = 1.0):
        for name, v in (("length", length), ("radius", radius), ("width", width)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if not length > 2 * math.pi * radius:
            raise ValueError(
                f"length must exceed 2 pi radius = {2 * math.pi * radius:g} m, got {length!r}"
            )
        if not width < 2 * radius:
            raise ValueError(f"width must be < 2 radius = {2 * radius:g} m, got {width!r}")
        self.length = float(length)
        self.radius = float(radius)
        self.width = float(width)
        self.straight = (self.length - 2 * math.pi * self.radius) / 2
        S, R = self.straight, self.radius
        # Segment boundaries in s.
        self.s1 = S
        self.s2 = S + math.pi * R
        self.s3 = 2 * S + math.pi * R

    # ------------------------------------------------------------------------------------
    def to_frenet(self, x: torch.Tensor, y: torch.Tensor):
        """Cartesian to Frenet: ``x, y: (...)`` -> ``s in [0, length), n, theta`` (each ``(...)``).

        ``s`` is the arc length of the nearest centerline point, ``n`` the signed lateral offset
        (left positive) and ``theta`` the centerline heading there, in ``[-pi, pi)``.
        """
        S, R = self.straight, self.radius
        half = S / 2
        # Straights.
        on_straight = x.abs() <= half
        bottom = y < 0
        s_bot = x + half
        s_top = self.s2 + (half - x)
        s_str = torch.where(bottom, s_bot, s_top)
        n_str = torch.where(bottom, y + R, R - y)
        th_str = torch.where(bottom, torch.zeros_like(x), torch.full_like(x, math.pi))
        # Right semicircle (x > S/2): angle phi in (-pi/2, pi/2).
        right = x > 0
        cx = torch.where(right, torch.full_like(x, half), torch.full_like(x, -half))
        dx, dy = x - cx, y
        rho = torch.sqrt(dx * dx + dy * dy)
        phi = torch.atan2(dy, dx)
        s_right = self.s1 + R * (phi + math.pi / 2)
        phi_left = torch.remainder(phi, 2 * math.pi)  # in (pi/2, 3pi/2) on the left corner
        s_left = self.s3 + R * (phi_left - math.pi / 2)
        s_arc = torch.where(right, s_right, s_left)
        n_arc = R - rho
        th_arc = torch.where(right, phi, phi_left) + math.pi / 2
        s = torch.where(on_straight, s_str, s_arc)
        n = torch.where(on_straight, n_str, n_arc)
        theta = wrap_angle(torch.where(on_straight, th_str, th_arc))
        return torch.remainder(s, self.length), n, theta

    def centerline(self, s: torch.Tensor):
        """Centerline point and heading at arc length ``s: (...)`` (any real, taken mod length).

        Returns ``x, y, theta, curvature``, each ``(...)``.
        """
        S, R = self.straight, self.radius
        half = S / 2
        s = torch.remainder(s, self.length)
        seg0 = s < self.s1
        seg1 = (s >= self.s1) & (s < self.s2)
        seg2 = (s >= self.s2) & (s < self.s3)
        # Bottom straight.
        x0, y0 = s - half, torch.full_like(s, -R)
        # Right arc.
        phi1 = (s - self.s1) / R - math.pi / 2
        x1, y1 = half + R * torch.cos(phi1), R * torch.sin(phi1)
        # Top straight.
        x2, y2 = half - (s - self.s2), torch.full_like(s, R)
        # Left arc.
        phi3 = (s - self.s3) / R + math.pi / 2
        x3, y3 = -half + R * torch.cos(phi3), R * torch.sin(phi3)

        def pick(a0, a1, a2, a3):
            return torch.where(seg0, a0, torch.where(seg1, a1, torch.where(seg2, a2, a3)))

        x = pick(x0, x1, x2, x3)
        y = pick(y0, y1, y2, y3)
        theta = wrap_angle(
            pick(
                torch.zeros_like(s),
                phi1 + math.pi / 2,
                torch.full_like(s, math.pi),
                phi3 + math.pi / 2,
            )
        )
        kappa = pick(
            torch.zeros_like(s),
            torch.full_like(s, 1 / R),
            torch.zeros_like(s),
            torch.full_like(s, 1 / R),
        )
        return x, y, theta, kappa

    def curvature(self, s: torch.Tensor) -> torch.Tensor:
        """Centerline curvature ``(...)`` at ``s: (...)`` (0 on straights, 1/R in corners)."""
        return self.centerline(s)[3]

    def to_cartesian(self, s: torch.Tensor, n: torch.Tensor):
        """Frenet to Cartesian: ``s, n: (...)`` -> ``x, y: (...)``."""
        cx, cy, theta, _ = self.centerline(s)
        return cx - n * torch.sin(theta), cy + n * torch.cos(theta)

    def progress(self, s_prev: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        """Signed arc length travelled from ``s_prev`` to ``s_next`` (wrapped to half a lap),
        ``(...)``."""
        half = self.length / 2
        return torch.remainder(s_next - s_prev + half, self.length) - half

    def boundaries(self, num: int = 400):
        """Inner and outer edges and the centerline for plotting: three ``(num, 2)`` tensors
        (float64)."""
        s = torch.linspace(0, self.length, num, dtype=torch.float64)
        out = []
        for n in (self.width / 2, -self.width / 2, 0.0):
            x, y = self.to_cartesian(s, torch.full_like(s, n))
            out.append(torch.stack((x, y), dim=1))
        return tuple(out)
