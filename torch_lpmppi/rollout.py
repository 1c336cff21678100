"""Dynamics protocols: how the controller turns control sequences into costs.

The controller only ever calls a *trajectory model*
``rollout(state, U: (B, N, H, nu)) -> J: (B, N)``. :class:`StepRollout` builds one from a torch
step function and a running cost, looping over the horizon with one vectorised call per step
over all ``M = B * N`` rows. A whole-trajectory simulator (MuJoCo,
:mod:`torch_lpmppi.models.mujoco`) implements ``rollout`` itself.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import torch
from torch import nn
from torch.utils import _pytree as pytree

from ._validation import check_int_at_least

__all__ = ["StepRollout", "expand_state"]

StepFn = Callable[[Any, torch.Tensor], Any]
CostFn = Callable[[Any, torch.Tensor], torch.Tensor]


def expand_state(state: Any, num_samples: int) -> Any:
    """Repeat every leaf ``(B, ...)`` of a state pytree to ``(B * N, ...)``, batch-major."""

    def rep(x):
        if not torch.is_tensor(x):
            return x
        b = x.shape[0]
        return (
            x.unsqueeze(1)
            .expand(b, num_samples, *x.shape[1:])
            .reshape(b * num_samples, *x.shape[1:])
        )

    return pytree.tree_map(rep, state)


class StepRollout(nn.Module):
    """Trajectory model from a step function: ``J = sum_h c(x_h, u_h) + phi(x_H)``.

    Parameters
    ----------
    dynamics : callable
        ``f(x, u) -> x_next`` with ``x`` a tensor ``(M, nx)`` or any pytree of ``(M, ...)``
        tensors and ``u: (M, nu)``; must return the same structure and shapes. With
        ``step_dependent=True`` it is called as ``f(x, u, t)`` (``t`` the int step 0..H-1).
    running_cost : callable
        ``c(x, u) -> (M,)`` (``c(x, u, t)`` with ``step_dependent``). By default evaluated on
        the state *before* applying ``u`` (the paper's ``sum_{h} c(x_{t+h}, u_{t+h})``).
    terminal_cost : callable, optional
        ``phi(x_H) -> (M,)`` on the state after the last control.
    cost_timing : {"before", "after"}
        ``"before"``: ``c(x_h, u_h)``; ``"after"``: ``c(x_{h+1}, u_h)``, the state the control
        leads to (pytorch_mppi's convention).
    step_dependent : bool
        Pass the step index ``t`` to ``dynamics`` and ``running_cost`` (time-varying references,
        moving obstacles).
    rollout_samples : int
        R >= 1 rollouts of every control sequence (stochastic dynamics: each call of
        ``dynamics`` may draw its own noise). The cost is the mean over the R rollouts plus
        ``rollout_var_cost * sum_h rollout_var_discount**h * Var_R[c_h]`` (unbiased variance of
        the step cost across the R rollouts).
    rollout_var_cost, rollout_var_discount : float
        Weight (>= 0) and per-step discount (in (0, 1]) of that variance penalty.

    Examples
    --------
    A single integrator from 0 under the control 1 for H = 4 steps costs 0 + 1 + 4 + 9:

    >>> import torch
    >>> from torch_lpmppi import StepRollout
    >>> model = StepRollout(lambda x, u: x + u, lambda x, u: (x ** 2).sum(1))
    >>> model(torch.zeros(2, 1), torch.ones(2, 3, 4, 1))  # state (B, nx), controls (B, N, H, nu)
    tensor([[14., 14., 14.],
            [14., 14., 14.]])
    """

    def __init__(
        self,
        dynamics: StepFn,
        running_cost: CostFn,
        terminal_cost: CostFn | None = None,
        *,
        cost_timing: str = "before",
        step_dependent: bool = False,
        rollout_samples: int = 1,
        rollout_var_cost: float = 0.0,
        rollout_var_discount: float = 0.95,
    ):
        super().__init__()
        if not callable(dynamics):
            raise ValueError(
                f"dynamics must be callable f(x, u) -> x_next, got {type(dynamics).__name__}"
            )
        if not callable(running_cost):
            raise ValueError(
                f"running_cost must be callable c(x, u) -> (M,), got {type(running_cost).__name__}"
            )
        if terminal_cost is not None and not callable(terminal_cost):
            raise ValueError(
                f"terminal_cost must be callable phi(x) -> (M,), got {type(terminal_cost).__name__}"
            )
        if cost_timing not in ("before", "after"):
            raise ValueError(
                "cost_timing must be 'before' (c(x_t, u_t)) or 'after' (c(x_t+1, u_t)), "
                f"got {cost_timing!r}"
            )
        self.rollout_samples = check_int_at_least("rollout_samples", rollout_samples, 1)
        if not (math.isfinite(float(rollout_var_cost)) and float(rollout_var_cost) >= 0):
            raise ValueError(f"rollout_var_cost must be finite and >= 0, got {rollout_var_cost!r}")
        if not 0 < float(rollout_var_discount) <= 1:
            raise ValueError(
                f"rollout_var_discount must lie in (0, 1], got {rollout_var_discount!r}"
            )
        self.dynamics = dynamics
        self.running_cost = running_cost
        self.terminal_cost = terminal_cost
        self.cost_timing = cost_timing
        self.step_dependent = bool(step_dependent)
        self.rollout_var_cost = float(rollout_var_cost)
        self.rollout_var_discount = float(rollout_var_discount)

    def forward(
        self,
        state: Any,
        controls: torch.Tensor,
        *,
        state_per_sample: bool = False,
        return_states: bool = False,
    ):
        """Costs ``(B, N)`` of control sequences ``controls: (B, N, H, nu)`` from ``state``.

        Parameters
        ----------
        state : pytree of (B, ...) tensors, or (B, N, ...) with ``state_per_sample``
            Start state per problem, or one start state per sample (e.g. draws from a belief).
        controls : (B, N, H, nu) tensor
        return_states : bool
            Also return the simulated states.

        Returns
        -------
        costs : (B, N) tensor
        states : pytree, only with ``return_states``
            Leaves ``(B, N, H+1, ...)`` (start state first), or ``(B, N, R, H+1, ...)`` for
            ``rollout_samples = R > 1``.
        """
        b, n, h, nu = controls.shape
        r = self.rollout_samples
        m = b * n
        x = _flatten_samples(state, n) if state_per_sample else expand_state(state, n)
        if r > 1:
            x = pytree.tree_map(
                lambda v: (
                    v.unsqueeze(0).expand(r, *v.shape).reshape(r * m, *v.shape[1:])
                    if torch.is_tensor(v)
                    else v
                ),
                x,
            )
        u_seq = controls.permute(2, 0, 1, 3).reshape(h, m, nu).unbind(0)
        total, var = None, None
        record = [x] if return_states else None
        before, timed, track_var = (
            self.cost_timing == "before",
            self.step_dependent,
            r > 1 and self.rollout_var_cost > 0,
        )
        f, cost = self.dynamics, self.running_cost
        for t, u in enumerate(u_seq):
            if r > 1:
                u = u.unsqueeze(0).expand(r, m, nu).reshape(r * m, nu)
            if before:
                c = cost(x, u, t) if timed else cost(x, u)
            x_next = f(x, u, t) if timed else f(x, u)
            _check_state(x_next, x)
            x = x_next
            if not before:
                c = cost(x, u, t) if timed else cost(x, u)
            _check_cost(c, r * m, "running_cost")
            total = c if total is None else total + c
            if track_var:
                v = c.reshape(r, m).var(dim=0) * self.rollout_var_discount**t
                var = v if var is None else var + v
            if record is not None:
                record.append(x)
        if self.terminal_cost is not None:
            c = self.terminal_cost(x)
            _check_cost(c, r * m, "terminal_cost")
            total = total + c
        if r > 1:
            total = total.reshape(r, m).mean(dim=0)
            if var is not None:
                total = total + self.rollout_var_cost * var
        costs = total.reshape(b, n)
        if record is None:
            return costs
        return costs, _stack_states(record, b, n, r)

    rollout = forward


def _flatten_samples(state: Any, num_samples: int) -> Any:
    """Per-sample start states: leaves ``(B, N, ...)`` to ``(B * N, ...)``."""

    def flat(v):
        if not torch.is_tensor(v):
            return v
        if v.ndim < 2 or v.shape[1] != num_samples:
            raise ValueError(
                f"per-sample state leaves must have shape (B, N, ...) with N = {num_samples}, "
                f"got {tuple(v.shape)}"
            )
        return v.reshape(v.shape[0] * num_samples, *v.shape[2:])

    return pytree.tree_map(flat, state)


def _stack_states(record: list, b: int, n: int, r: int) -> Any:
    """States ``[x_0 .. x_H]`` with leaves ``(R*B*N, ...)`` to ``(B, N, [R,] H+1, ...)``."""

    def stack(*leaves):
        if not torch.is_tensor(leaves[0]):
            return leaves[0]
        s = torch.stack(leaves, dim=0)  # (H+1, R*B*N, ...)
        s = s.reshape(s.shape[0], r, b, n, *s.shape[2:]).movedim(0, 3)  # (R, B, N, H+1, ...)
        return s.movedim(0, 2) if r > 1 else s[0]

    return pytree.tree_map(stack, *record)


def _check_cost(c: Any, m: int, name: str) -> None:
    if not torch.is_tensor(c) or c.shape != (m,):
        shape = tuple(c.shape) if torch.is_tensor(c) else type(c).__name__
        raise ValueError(
            f"{name} must return a tensor of shape (M,) = ({m},) with M = B*N, got {shape}"
        )


def _check_state(new: Any, old: Any) -> None:
    if torch.is_tensor(old):
        if not torch.is_tensor(new) or new.shape != old.shape:
            got = tuple(new.shape) if torch.is_tensor(new) else type(new).__name__
            raise ValueError(
                f"dynamics must return the next state with shape {tuple(old.shape)} (M, ...), "
                f"got {got}"
            )
        return
    new_leaves, new_spec = pytree.tree_flatten(new)
    old_leaves, old_spec = pytree.tree_flatten(old)
    if new_spec != old_spec:
        raise ValueError(
            "dynamics must return the same state structure as its input: "
            f"expected {old_spec}, got {new_spec}"
        )
    for a, o in zip(new_leaves, old_leaves):
        if torch.is_tensor(o) and (not torch.is_tensor(a) or a.shape != o.shape):
            got = tuple(a.shape) if torch.is_tensor(a) else type(a).__name__
            raise ValueError(
                f"dynamics returned a state leaf of shape {got}, expected {tuple(o.shape)}"
            )
