"""The one closed-loop episode runner: any task, any MPPI-family controller, batched where the task allows.

:func:`run_episodes` resets the controller and the task, then alternates ``u = controller(state)``
and ``task.step(state, u)`` for up to ``steps`` steps, and returns one :class:`Episode` per row of
the batch, with the smoothness metrics of :mod:`torch_lpmppi.metrics` (:func:`smoothness`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

import torch_lpmppi as lp
from experiments.config import Range, check_value

__all__ = ["Episode", "run_episodes", "run_episode", "smoothness"]


def smoothness(actions) -> tuple[float, float]:
    """``(MSSD with dt = 1, MSGFD)`` of an applied control signal ``(T, nu)``.

    NaN where the signal is too short for the metric (MSSD needs 3 steps, MSGFD its window of 11).
    """
    a = np.asarray(actions, dtype=np.float64)
    mssd = lp.metrics.mssd(a, dt=1.0) if len(a) >= 3 else math.nan
    msgfd = lp.metrics.msgfd(a) if len(a) >= 11 else math.nan
    return mssd, msgfd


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
        Mean squared second difference of the actions (``lp.metrics.mssd`` with dt = 1); NaN if T < 3.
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


def run_episodes(task, controller, steps: int, seed: int, batch: int = 1, progress: bool = False) -> list[Episode]:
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
        raise ValueError(f"controller.batch_size must equal batch={batch}, got {controller.batch_size}")
    controller.reset(seed)
    state = task.reset(batch, seed)
    rewards, actions, plan_ms, infos = [], [], [], []
    length = np.full(batch, steps)
    done = np.zeros(batch, dtype=bool)
    bar = None
    if progress:
        from experiments.progress import progress as tqdm

        bar = tqdm(total=steps, desc=f"{task.name} seed={seed}", leave=False)
    try:
        for t in range(steps):
            t0 = time.perf_counter()
            u = controller(state)
            plan_ms.append((time.perf_counter() - t0) * 1e3)
            state, r, d, info = task.step(state, u)
            rewards.append(np.asarray(r, dtype=np.float64))
            actions.append(u.detach().to("cpu").double().numpy().reshape(batch, -1))
            infos.append(info)
            newly = np.asarray(d, dtype=bool) & ~done
            length[newly] = t + 1
            done |= newly
            if bar is not None:
                bar.update(1)
                bar.set_postfix(ret=f"{float(np.sum(rewards, axis=0).mean()):.1f}", ms=f"{plan_ms[-1]:.0f}")
            if done.all():
                break
    finally:
        if bar is not None:
            bar.close()
    R = np.stack(rewards)  # (T, batch)
    A = np.stack(actions)  # (T, batch, nu)
    ms = np.asarray(plan_ms, dtype=np.float64)
    keys = infos[0].keys() if infos else ()
    out = []
    for b in range(batch):
        n = int(length[b])
        a = np.ascontiguousarray(A[:n, b])
        r = np.ascontiguousarray(R[:n, b])
        info = {k: np.asarray([np.asarray(i[k])[b] for i in infos[:n]]) for k in keys}
        mssd, msgfd = smoothness(a)
        out.append(Episode(task=task.name, seed=int(seed), run=b, steps=n, total_return=float(np.sum(r)),
                           rewards=r, actions=a, plan_ms=ms[:n], mssd=mssd, msgfd=msgfd,
                           terminated=bool(info["terminated"].any()) if "terminated" in info else False, info=info))
    return out


def run_episode(task, controller, steps: int, seed: int, progress: bool = False) -> Episode:
    """One episode (``batch = 1``) of :func:`run_episodes`."""
    return run_episodes(task, controller, steps, seed, 1, progress)[0]
