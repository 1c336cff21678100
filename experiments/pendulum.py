"""The torch ``Pendulum-v1`` as a small, real closed-loop study environment (``"Pendulum-torch"``)."""

from __future__ import annotations

import math

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.envs import TorchEpisodeResult, TorchProblem, run_torch_episode

__all__ = ["pendulum_problem", "run_pendulum_episode"]


def pendulum_problem() -> TorchProblem:
    """Dynamics, cost and Gymnasium's initial-state distribution (theta ~ U[-pi, pi], theta_dot ~ U[-1, 1])."""
    pend = lp.models.Pendulum()

    def initial_state(seed: int) -> torch.Tensor:
        rng = np.random.default_rng(seed)
        return torch.as_tensor(rng.uniform([-math.pi, -1.0], [math.pi, 1.0]), dtype=torch.float64)

    return TorchProblem(pend.dynamics, pend.cost, initial_state, 1, pend.dt, -pend.max_torque, pend.max_torque)


def run_pendulum_episode(controller: lp.MPPI, steps: int, seed: int, progress: bool = False) -> TorchEpisodeResult:
    """Closed-loop swing-up with ``controller`` (step form on the torch pendulum, batch_size=1).

    Returns
    -------
    TorchEpisodeResult
        ``total_return`` (sum of Gymnasium rewards ``-cost``), ``rewards (T,)``,
        ``actions (T, 1)``, ``plan_ms (T,)``, ``mssd``, ``msgfd``.
    """
    return run_torch_episode("Pendulum-torch", pendulum_problem(), controller, steps, seed, progress)
