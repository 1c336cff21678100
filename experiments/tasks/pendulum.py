"""The torch ``Pendulum-v1`` swing-up as a task (``"Pendulum-torch"``): the planner's model is the
system itself (perfect model)."""

from __future__ import annotations

import math

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.tasks.base import Task

__all__ = ["PendulumTask"]


class PendulumTask(Task):
    """Gymnasium's ``Pendulum-v1`` in batched torch; reward = minus the cost of the state before
    the step.

    Start states follow Gymnasium's reset: ``theta ~ U[-pi, pi]``, ``theta_dot ~ U[-1, 1]``,
    drawn for all ``batch`` rows from ``numpy.random.default_rng(seed)``, unless ``start`` is given.

    Parameters
    ----------
    dtype : torch.dtype
        Dtype of the states the controller receives.
    start : (theta, theta_dot), optional
        A fixed start state of every episode (e.g. ``(pi, 0)``: hanging down at rest).
    """

    name = "Pendulum-torch"
    nu = 1

    def __init__(
        self, dtype: torch.dtype = torch.float32, start: tuple[float, float] | None = None
    ):
        self.model = lp.models.Pendulum()
        self.start = None if start is None else tuple(float(v) for v in start)
        if self.start is not None and (
            len(self.start) != 2 or not all(math.isfinite(v) for v in self.start)
        ):
            raise ValueError(f"start must be two finite numbers (theta, theta_dot), got {start!r}")
        self.dt = float(self.model.dt)
        self.u_min, self.u_max = [-self.model.max_torque], [self.model.max_torque]
        self.dtype = dtype

    def controller_kwargs(self):
        return {"dynamics": self.model.dynamics, "running_cost": self.model.cost}

    def reset(self, batch: int, seed: int) -> torch.Tensor:
        batch = self.check_batch(batch)
        if self.start is not None:
            return torch.tensor([self.start] * batch, dtype=self.dtype)
        rng = np.random.default_rng(int(seed))
        x = rng.uniform([-math.pi, -1.0], [math.pi, 1.0], size=(batch, 2))
        return torch.as_tensor(x, dtype=torch.float64).to(self.dtype)

    def step(self, state, u):
        reward = -self.model.cost(state, u).detach().double().cpu().numpy()
        nxt = self.model.dynamics(state, u)
        return nxt, reward, np.zeros(len(reward), dtype=bool), {}
