"""The trajectory-model protocol: what ``MPPI(model=...)`` calls to cost control sequences.

Examples
--------
A model of a point mass whose cost is the squared distance from the origin, summed over the
horizon:

>>> import torch, torch_lpmppi as lp
>>> from torch_lpmppi.models import TrajectoryModel
>>> class PointMass:
...     def rollout(self, state, U):  # state (B, 1), U (B, N, H, 1)
...         x = state[:, None, None, :].to(U) + U.cumsum(dim=2)  # (B, N, H, 1)
...         return (x**2).sum(dim=(2, 3))  # (B, N): the sum over the horizon
>>> isinstance(PointMass(), TrajectoryModel)
True
>>> ctrl = lp.MPPI(model=PointMass(), nu=1, horizon=10, num_samples=64, seed=0)
>>> ctrl(torch.tensor([[3.0]])).shape
torch.Size([1, 1])
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch

__all__ = ["TrajectoryModel"]


@runtime_checkable
class TrajectoryModel(Protocol):
    """A model that costs whole control sequences: ``rollout(state, U) -> J``.

    This is what :class:`~torch_lpmppi.MPPI` (and every controller built on it) calls with
    ``model=...``. The library's implementations are :class:`~torch_lpmppi.StepRollout` (a torch
    step function and running cost, looped over the horizon; what the step form builds),
    :class:`~torch_lpmppi.models.MujocoModel` (Gymnasium MuJoCo environments) and the
    quadruped's model, both on the shared
    :class:`~torch_lpmppi.models.mujoco.engine.RolloutEngine`. A plain function
    ``f(state, U) -> J`` with the same contract is accepted by the controller as well.

    ``isinstance(obj, TrajectoryModel)`` checks only that ``obj`` has a ``rollout`` method; the
    contract is :meth:`rollout`'s docstring (``tests/test_protocol.py`` checks every model of the
    library against it).

    Notes
    -----
    The same inputs give the same costs (``MPPI.reset(seed)`` reproduces a plan only then),
    unless the model is stochastic on purpose. The controller calls ``rollout`` from one thread,
    under ``torch.no_grad()``.
    """

    def rollout(self, state: Any, U: torch.Tensor) -> torch.Tensor:
        """Costs of ``N`` control sequences per problem.

        Parameters
        ----------
        state : Any
            The state given to ``plan`` / ``forward``, passed through unchanged: a tensor or
            pytree whose leaves have the batch size ``B`` first (the controller has checked that,
            and that they are finite). MuJoCo models take full physics states ``(B, nstate)``,
            NumPy or torch on any device.
        U : (B, N, H, nu) tensor
            ``N`` control sequences of ``H`` steps per problem, on the controller's device and
            in its dtype, already clipped to ``[u_min, u_max]``. It may be a non-contiguous view
            of a buffer the controller reuses in its next round: read it, copy what must be
            kept, never write to it.

        Returns
        -------
        J : (B, N) tensor
            On ``U``'s device and in ``U``'s dtype. ``J[b, i]`` is the **sum over the horizon**
            of the step costs of sequence ``i`` from ``state[b]``, ``sum_h c(x_h, u_h)``, plus
            the model's terminal cost if it has one; a model with terminal states (Gymnasium's
            ``terminated``) adds nothing after the terminating step (whose own cost counts).
            The sum, not the mean: the controller's ``temperature`` and its control-cost term
            are in units of the summed cost, so a mean would silently scale the temperature by
            ``H``.

            A sample the model cannot evaluate (a NaN control, a diverging or stopped
            simulation, an invalid start state) costs **NaN**, never a silently different finite
            number (not 0, not the cost up to the failure, not a large constant): the controller
            gives it zero weight and reports it (``PlanResult.costs`` is +inf there); a problem
            whose samples are all invalid keeps its nominal and is flagged
            (``PlanResult.all_invalid``).
        """
        ...  # pragma: no cover - a protocol has no behaviour
