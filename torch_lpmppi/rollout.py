"""Dynamics protocols: how the controller turns control sequences into costs.

The controller only ever calls a *trajectory model* ``rollout(state, U: (B, N, H, nu)) -> J: (B, N)``.
:class:`StepRollout` builds one from a torch step function and a running cost, looping over the
horizon with one vectorised call per step over all ``M = B * N`` rows. A whole-trajectory
simulator (MuJoCo, :mod:`torch_lpmppi.models.mujoco`) implements ``rollout`` itself.
"""

from __future__ import annotations

from typing import Any, Callable

import torch
from torch import nn
from torch.utils import _pytree as pytree

__all__ = ["StepRollout", "expand_state"]

StepFn = Callable[[Any, torch.Tensor], Any]
CostFn = Callable[[Any, torch.Tensor], torch.Tensor]


def expand_state(state: Any, num_samples: int) -> Any:
    """Repeat every leaf ``(B, ...)`` of a state pytree to ``(B * N, ...)``, batch-major."""

    def rep(x):
        if not torch.is_tensor(x):
            return x
        b = x.shape[0]
        return x.unsqueeze(1).expand(b, num_samples, *x.shape[1:]).reshape(b * num_samples, *x.shape[1:])

    return pytree.tree_map(rep, state)


class StepRollout(nn.Module):
    """Trajectory model from a step function: ``J = sum_h c(x_h, u_h) + phi(x_H)``.

    Parameters
    ----------
    dynamics : callable
        ``f(x, u) -> x_next`` with ``x`` a tensor ``(M, nx)`` or any pytree of ``(M, ...)``
        tensors and ``u: (M, nu)``; must return the same structure and shapes.
    running_cost : callable
        ``c(x, u) -> (M,)``, evaluated on the state *before* applying ``u`` (the paper's
        ``sum_{h} c(x_{t+h}, u_{t+h})``).
    terminal_cost : callable, optional
        ``phi(x_H) -> (M,)`` on the state after the last control.
    """

    def __init__(self, dynamics: StepFn, running_cost: CostFn, terminal_cost: CostFn | None = None):
        super().__init__()
        if not callable(dynamics):
            raise ValueError(f"dynamics must be callable f(x, u) -> x_next, got {type(dynamics).__name__}")
        if not callable(running_cost):
            raise ValueError(f"running_cost must be callable c(x, u) -> (M,), got {type(running_cost).__name__}")
        if terminal_cost is not None and not callable(terminal_cost):
            raise ValueError(f"terminal_cost must be callable phi(x) -> (M,), got {type(terminal_cost).__name__}")
        self.dynamics = dynamics
        self.running_cost = running_cost
        self.terminal_cost = terminal_cost

    def forward(self, state: Any, controls: torch.Tensor) -> torch.Tensor:
        """Costs ``(B, N)`` of control sequences ``controls: (B, N, H, nu)`` from ``state: (B, ...)``."""
        b, n, h, nu = controls.shape
        m = b * n
        x = expand_state(state, n)
        u_seq = controls.permute(2, 0, 1, 3).reshape(h, m, nu).unbind(0)
        total = None
        for u in u_seq:
            c = self.running_cost(x, u)
            _check_cost(c, m, "running_cost")
            total = c if total is None else total + c
            x_next = self.dynamics(x, u)
            _check_state(x_next, x)
            x = x_next
        if self.terminal_cost is not None:
            c = self.terminal_cost(x)
            _check_cost(c, m, "terminal_cost")
            total = total + c
        return total.reshape(b, n)

    rollout = forward


def _check_cost(c: Any, m: int, name: str) -> None:
    if not torch.is_tensor(c) or c.shape != (m,):
        shape = tuple(c.shape) if torch.is_tensor(c) else type(c).__name__
        raise ValueError(f"{name} must return a tensor of shape (M,) = ({m},) with M = B*N, got {shape}")


def _check_state(new: Any, old: Any) -> None:
    if torch.is_tensor(old):
        if not torch.is_tensor(new) or new.shape != old.shape:
            got = tuple(new.shape) if torch.is_tensor(new) else type(new).__name__
            raise ValueError(f"dynamics must return the next state with shape {tuple(old.shape)} (M, ...), got {got}")
        return
    new_leaves, new_spec = pytree.tree_flatten(new)
    old_leaves, old_spec = pytree.tree_flatten(old)
    if new_spec != old_spec:
        raise ValueError(f"dynamics must return the same state structure as its input: expected {old_spec}, got {new_spec}")
    for a, o in zip(new_leaves, old_leaves):
        if torch.is_tensor(o) and (not torch.is_tensor(a) or a.shape != o.shape):
            got = tuple(a.shape) if torch.is_tensor(a) else type(a).__name__
            raise ValueError(f"dynamics returned a state leaf of shape {got}, expected {tuple(o.shape)}")
