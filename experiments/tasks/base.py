"""The task protocol: what a closed-loop episode needs from a control problem.

A task is a problem definition (the torch pendulum, the racing car on its track, the Panda arm,
a Gymnasium MuJoCo env): the planner's model (``controller_kwargs``), the control box and the
simulated system the controller acts on (``reset``, ``step``). Studies never look inside a task;
:func:`experiments.episode.run_episodes` runs any of them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Annotated, Any

import numpy as np

from experiments.config import Range, check_value

__all__ = ["Task"]


class Task(ABC):
    """A control problem the episode runner can drive.

    Attributes
    ----------
    name : str
        Registry name (``experiments.tasks.TASKS``).
    nu : int
        Control dimension.
    dt : float
        The planner's step in seconds (the Nyquist limit of a low-pass cutoff is ``1 / (2 dt)``).
    u_min, u_max : list of float, (nu,)
        Control bounds.
    batched : bool
        Whether ``reset(batch > 1)`` is allowed: several independent episodes stepped together
        with one controller of ``batch_size = batch``.
    """

    name: str
    nu: int
    dt: float
    u_min: list
    u_max: list
    batched: bool = True

    @abstractmethod
    def controller_kwargs(self) -> dict[str, Any]:
        """The planner's model for ``experiments.methods.build_controller``: ``{"model": ...}`` or
        ``{"dynamics": f, "running_cost": c}`` (plus e.g. ``terminal_cost``)."""

    @abstractmethod
    def reset(self, batch: int, seed: int):
        """Start ``batch`` episodes from the start states drawn with ``seed``; returns the state the
        controller receives (a ``(batch, nx)`` tensor or a pytree of them)."""

    @abstractmethod
    def step(self, state, u) -> tuple[Any, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Apply ``u: (batch, nu)``; returns ``(state, reward (batch,), done (batch,) bool, info)``.

        ``info`` maps names to ``(batch,)`` arrays recorded per step (e.g. an off-track flag).
        """

    def close(self) -> None:
        """Release simulators and thread pools."""

    def check_batch(self, batch: int) -> int:
        """``batch`` as an int; ValueError unless >= 1 (and 1 for an unbatched task)."""
        batch = check_value("batch", batch, Annotated[int, Range(1)])
        if batch > 1 and not self.batched:
            raise ValueError(
                f"task {self.name!r} runs one episode at a time; batch must be 1, got {batch}"
            )
        return batch
