"""Gymnasium ``Pendulum-v1`` dynamics and cost, written in batched torch."""

from __future__ import annotations

import math

import torch

__all__ = ["Pendulum"]


class Pendulum:
    """The classic swing-up, exactly as Gymnasium's ``Pendulum-v1`` (g=10, m=1, l=1, dt=0.05).

    State ``x: (M, 2)`` is ``(theta, theta_dot)`` with theta = 0 upright; control
    ``u: (M, 1)`` is the torque, clipped to ``[-2, 2]``; the speed is clipped to ``[-8, 8]``.
    The cost of a step is Gymnasium's negative reward
    ``angle_normalize(theta)**2 + 0.1 theta_dot**2 + 0.001 u**2``, on the state before the step.

    Examples
    --------
    Hanging down (theta = pi) costs pi**2; at rest upright with full torque the pole starts to turn:

    >>> import torch
    >>> from torch_lpmppi.models import Pendulum
    >>> p = Pendulum()
    >>> x = torch.tensor([[torch.pi, 0.0], [0.0, 0.0]])
    >>> u = torch.tensor([[0.0], [2.0]])
    >>> p.cost(x, u)
    tensor([9.8696e+00, 4.0000e-03])
    >>> p.dynamics(x, u)[1]
    tensor([0.0150, 0.3000])
    """

    g = 10.0
    m = 1.0
    l = 1.0  # noqa: E741 (the pendulum length, Gymnasium's name)
    dt = 0.05
    max_speed = 8.0
    max_torque = 2.0
    nx = 2
    nu = 1

    def dynamics(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``(M, 2), (M, 1) -> (M, 2)``."""
        th, thdot = x[:, 0], x[:, 1]
        torque = u[:, 0].clamp(-self.max_torque, self.max_torque)
        acc = 3.0 * self.g / (2.0 * self.l) * torch.sin(th) + 3.0 / (self.m * self.l**2) * torque
        new_thdot = (thdot + acc * self.dt).clamp(-self.max_speed, self.max_speed)
        new_th = th + new_thdot * self.dt
        return torch.stack((new_th, new_thdot), dim=1)

    def cost(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``(M, 2), (M, 1) -> (M,)``."""
        th = torch.remainder(x[:, 0] + math.pi, 2.0 * math.pi) - math.pi
        torque = u[:, 0].clamp(-self.max_torque, self.max_torque)
        return th**2 + 0.1 * x[:, 1] ** 2 + 0.001 * torque**2
