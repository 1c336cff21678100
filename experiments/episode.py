"""The one closed-loop episode runner: any task, any MPPI-family controller, batched where the
task allows.

:func:`run_episodes` drives a task with :class:`torch_lpmppi.gym.Agent` and the library's episode
loop :func:`torch_lpmppi.gym.run_episodes`: the task becomes a batched env without autoreset
(:class:`TaskEnv`), the agent plans from the task's states as given. It returns one
:class:`Episode` per row of the batch, with the smoothness metrics of :mod:`torch_lpmppi.metrics`
(:func:`smoothness`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.config import Range, check_value
from torch_lpmppi.gym import smoothness

__all__ = ["Episode", "TaskEnv", "run_episodes", "run_episode", "smoothness"]


@dataclass
class Episode:
    """What one closed-loop episode produced.

    Attributes
    ----------
    task : str
        Task name.
    seed : int
        Seed of the task's reset and of ``controller.reset`` (one seed for a whole batch).
    run : int
        Row of the batch this episode was (0 when unbatched).
    steps : int
        Steps taken (fewer than asked if the episode ended: ``done``).
    total_return : float
        Sum of the rewards.
    rewards : (T,) float64
    actions : (T, nu) float64
        Controls applied to the task.
    plan_ms : (T,) float64
        Wall-clock time of each ``controller(state)`` call in milliseconds (the whole batch's call).
    mssd : float
        Mean squared second difference of the actions (``lp.metrics.mssd`` with dt = 1); NaN if
        T < 3.
    msgfd : float
        Mean Savitzky-Golay filter deviation (``lp.metrics.msgfd``, window 11); NaN if T < 11.
    terminated : bool
        Whether the task ended the episode with ``info["terminated"]`` (e.g. an unhealthy Ant).
    info : dict of (T,) arrays
        The task's per-step records (``Task.step``'s ``info``).
    """

    task: str
    seed: int
    run: int
    steps: int
    total_return: float
    rewards: np.ndarray
    actions: np.ndarray
    plan_ms: np.ndarray
    mssd: float
    msgfd: float
    terminated: bool
    info: dict = field(default_factory=dict)


class TaskEnv:
    """A task as a batched env in Gymnasium's vector API, without autoreset.

    ``reset(seed=s)`` is ``task.reset(batch, s)``; ``step(actions)`` applies ``actions (batch, nu)``
    (as a tensor of ``dtype`` and ``device``) with ``task.step`` and returns
    ``(state, reward, terminated, truncated, info)``: ``terminated`` is ``info["terminated"]``
    (False where the task records none), ``truncated`` the rest of the task's ``done``. A row
    that is done keeps being stepped (its results are not recorded): ``autoreset_mode`` is
    ``"Disabled"``. The "observation" is the task's state, which the agent plans from as given.
    """

    metadata = {"autoreset_mode": "Disabled"}

    def __init__(self, task, batch: int, dtype: torch.dtype = torch.float32, device=None):
        self.task, self.num_envs, self.dtype, self.device = task, int(batch), dtype, device
        self.state = None

    def reset(self, seed=None, options=None):
        self.state = self.task.reset(self.num_envs, seed)
        return self.state, {}

    def step(self, actions):
        u = torch.as_tensor(actions, dtype=self.dtype, device=self.device)
        self.state, r, d, info = self.task.step(self.state, u)
        done = np.asarray(d, dtype=bool).reshape(self.num_envs)
        term = np.asarray(
            info.get("terminated", np.zeros(self.num_envs, dtype=bool)), dtype=bool
        ).reshape(self.num_envs)
        return self.state, r, term, done & ~term, info


def run_episodes(
    task, controller, steps: int, seed: int, batch: int = 1, progress: bool = False
) -> list[Episode]:
    """Run ``batch`` episodes of ``task`` together with one controller.

    Parameters
    ----------
    task : experiments.tasks.Task
    controller : torch_lpmppi.MPPI
        Built on ``task.controller_kwargs()`` with ``batch_size = batch``; it receives the task's
        state each step and returns ``(batch, nu)``. ``controller.reset(seed)`` is called first.
    steps : int
        Maximum number of control steps (>= 1).
    seed : int
        Seed of the task's start states and of the controller.
    batch : int
        Episodes stepped together (1 for an unbatched task).
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    list of Episode
        One per batch row. A row that is ``done`` stops recording; the loop ends when all are.
    """
    steps = check_value("steps", steps, Annotated[int, Range(1)])
    batch = task.check_batch(batch)
    if getattr(controller, "batch_size", batch) != batch:
        raise ValueError(
            f"controller.batch_size must equal batch={batch}, got {controller.batch_size}"
        )
    nominal = getattr(controller, "nominal", None)
    env = TaskEnv(
        task,
        batch,
        nominal.dtype if nominal is not None else torch.float32,
        nominal.device if nominal is not None else None,
    )
    agent = lp.gym.Agent(controller)
    episodes = lp.gym.run_episodes(
        agent, env, seed=seed, max_steps=steps, progress=progress, desc=f"{task.name} seed={seed}"
    )
    return [
        Episode(
            task=task.name,
            seed=int(seed),
            run=e.env_index,
            steps=e.steps,
            total_return=e.total_return,
            rewards=e.rewards,
            actions=e.actions,
            plan_ms=e.plan_ms,
            mssd=e.mssd,
            msgfd=e.msgfd,
            terminated=e.terminated,
            info=e.info,
        )
        for e in episodes
    ]


def run_episode(task, controller, steps: int, seed: int, progress: bool = False) -> Episode:
    """One episode (``batch = 1``) of :func:`run_episodes`."""
    return run_episodes(task, controller, steps, seed, 1, progress)[0]
