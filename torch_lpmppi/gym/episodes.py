"""Closed-loop episodes of an :class:`~torch_lpmppi.gym.Agent`: returns, controls, smoothness."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

import numpy as np

from .. import metrics

__all__ = ["Episode", "run_episode", "run_episodes", "smoothness"]


def smoothness(actions) -> tuple[float, float]:
    """``(MSSD with dt = 1, MSGFD)`` of an applied control signal ``(T, nu)``.

    :func:`torch_lpmppi.metrics.mssd` (second differences, ``dt = 1``) and
    :func:`torch_lpmppi.metrics.msgfd` (window 11, cubic), NaN where the signal is too short for
    the metric (MSSD needs 3 steps, MSGFD 11).

    Examples
    --------
    >>> import numpy as np
    >>> smoothness(np.zeros((20, 2)))
    (0.0, 0.0)
    >>> smoothness(np.zeros((5, 2)))[1]
    nan
    """
    a = np.asarray(actions, dtype=np.float64)
    mssd = metrics.mssd(a, dt=1.0) if len(a) >= 3 else math.nan
    msgfd = metrics.msgfd(a) if len(a) >= 11 else math.nan
    return mssd, msgfd


@dataclass
class Episode:
    """One closed-loop episode.

    Attributes
    ----------
    env_index : int
        Row of the vector env (0 for a single env).
    seed : int or None
        The seed of the :func:`run_episodes` call (of the agent and of ``env.reset``; a vector
        env seeds its env ``i`` with ``seed + i``, and episodes after an autoreset continue the
        envs' random streams).
    start : int
        The env step at which the episode started.
    steps : int
        Steps recorded (T).
    total_return : float
        Sum of the rewards.
    rewards : (T,) float64 ndarray
    actions : (T, nu) float64 ndarray
        The actions applied.
    plan_ms : (T,) float64 ndarray
        Milliseconds of each planning call (of the whole batch; 0 for the queued controls of a
        ``u_per_command > 1`` plan).
    mssd, msgfd : float
        Smoothness of ``actions`` (:func:`smoothness`; NaN when too short).
    terminated, truncated : bool
        How the env ended the episode; both False if ``max_steps`` ended it first.
    info : dict of (T, ...) ndarray
        The numeric entries of the env's per-step ``info`` (e.g. ``reward_ctrl``), where
        every step of the episode had them.

    Examples
    --------
    >>> import gymnasium as gym, torch_lpmppi as lp
    >>> env = gym.make("Swimmer-v5")
    >>> agent = lp.gym.Agent.from_env(env, "mppi", horizon=8, num_samples=8, seed=0, num_threads=1)
    >>> ep = lp.gym.run_episode(agent, env, seed=0, max_steps=5)
    >>> ep.steps, ep.rewards.shape, ep.actions.shape, ep.terminated
    (5, (5,), (5, 2), False)
    >>> agent.close(); env.close()
    """

    env_index: int
    seed: int | None
    start: int
    steps: int
    total_return: float
    rewards: np.ndarray
    actions: np.ndarray
    plan_ms: np.ndarray
    mssd: float
    msgfd: float
    terminated: bool
    truncated: bool
    info: dict = field(default_factory=dict)

    @property
    def done(self) -> bool:
        """Whether the env ended the episode (terminated or truncated)."""
        return self.terminated or self.truncated


class _Recorder:
    """One row's episode in the making."""

    def __init__(self, row: int, start: int):
        self.row, self.start = int(row), int(start)
        self.rewards, self.actions, self.plan_ms, self.info = [], [], [], {}

    def add(self, reward, action, ms, info: dict) -> None:
        self.rewards.append(float(reward))
        self.actions.append(np.asarray(action, dtype=np.float64))
        self.plan_ms.append(float(ms))
        for k, v in info.items():
            self.info.setdefault(k, []).append(v)

    def episode(self, seed, terminated: bool, truncated: bool) -> Episode:
        n = len(self.rewards)
        actions = np.stack(self.actions) if n else np.empty((0, 0))
        mssd, msgfd = smoothness(actions)
        info = {k: np.asarray(v) for k, v in self.info.items() if len(v) == n}
        return Episode(
            self.row,
            seed,
            self.start,
            n,
            float(np.sum(self.rewards)),
            np.asarray(self.rewards, dtype=np.float64),
            actions,
            np.asarray(self.plan_ms, dtype=np.float64),
            mssd,
            msgfd,
            bool(terminated),
            bool(truncated),
            info,
        )


def _autoreset_mode(env) -> str | None:
    """``"NextStep"``, ``"SameStep"`` or ``"Disabled"`` of a vector env; None for a single env."""
    if not hasattr(env, "num_envs"):
        return None
    mode = getattr(env, "metadata", {}).get("autoreset_mode", "NextStep")  # Gymnasium's default
    mode = getattr(mode, "value", mode)
    if mode not in ("NextStep", "SameStep", "Disabled"):
        raise ValueError(f"unknown autoreset_mode {mode!r} of the vector env")
    return mode


def _row_info(info: dict, batch: int, vector: bool) -> list[dict]:
    """The numeric entries of each row's ``info`` (scalars, or arrays of a batched env's rows)."""
    rows = [{} for _ in range(batch)]
    for k, v in info.items():
        if k.startswith("_") or k in ("final_obs", "final_info", "episode"):
            continue
        a = np.asarray(v) if isinstance(v, (np.ndarray, np.generic, int, float, bool)) else None
        if a is None or a.dtype.kind not in "biuf":
            continue
        if not vector:
            rows[0][k] = a
        elif a.ndim >= 1 and a.shape[0] == batch:
            mask = info.get("_" + k)
            for b in range(batch):
                if mask is None or bool(np.asarray(mask)[b]):
                    rows[b][k] = a[b]
    return rows


def run_episodes(
    agent,
    env,
    *,
    seed: int | None = None,
    max_steps: int | None = None,
    progress: bool = False,
    desc: str | None = None,
) -> list[Episode]:
    """Run ``agent`` in ``env`` from ``agent.reset(seed)`` and ``env.reset(seed=seed)``.

    A single env runs one episode (until it ends, or ``max_steps``). A vector env steps all its
    envs with the agent's one batched controller, as its ``autoreset_mode`` says:

    * ``NextStep`` (Gymnasium's default): the step after an env's episode ends resets that env
      (its action is ignored, nothing is recorded), and the next plan of that row starts afresh
      (``agent.act(obs, reset_rows=...)``); runs ``max_steps`` vector steps;
    * ``SameStep``: the observation that ends an episode is already the next one's first, so
      the row's plan is reset for the next step; runs ``max_steps`` vector steps;
    * ``Disabled``: one episode per env; a finished env is not recorded any more (a Gymnasium
      vector env is reset there with ``reset_mask`` so it can keep stepping); ends when all
      are finished or after ``max_steps``.

    Parameters
    ----------
    agent : Agent
    env : gymnasium.Env or gymnasium.vector.VectorEnv
        The env the agent acts in (only its ``reset(seed=...)`` and ``step(actions)`` are used).
    seed : int, optional
        Seeds the agent and the env's reset.
    max_steps : int, optional
        Most env steps (needed for a vector env that autoresets).
    progress : bool
        Show a progress bar (mean return of the running episodes, last planning time).
    desc : str, optional
        Its label.

    Returns
    -------
    list of Episode
        Ordered by env index, then start step; unfinished episodes (``max_steps``) included.

    Examples
    --------
    >>> import gymnasium as gym, torch_lpmppi as lp
    >>> env = gym.make("Swimmer-v5")
    >>> agent = lp.gym.Agent.from_env(env, "lpmppi", horizon=10, num_samples=16, cutoff_hz=3.0,
    ...                               seed=0, num_threads=1)
    >>> ep = lp.gym.run_episode(agent, env, seed=0, max_steps=20)
    >>> ep.steps, ep.actions.shape, bool(ep.total_return > 0)
    (20, (20, 2), True)
    >>> agent.close(); env.close()
    """
    if max_steps is not None and (
        isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps < 1
    ):
        raise ValueError(f"max_steps must be an integer >= 1 or None, got {max_steps!r}")
    mode = _autoreset_mode(env)
    vector = mode is not None
    if mode in ("NextStep", "SameStep") and max_steps is None:
        raise ValueError(f"max_steps is needed: a vector env with autoreset_mode={mode} never ends")
    batch = int(env.num_envs) if vector else 1
    if agent.num_envs != batch:
        raise ValueError(
            f"agent.num_envs must equal the env's number of envs {batch}, got {agent.num_envs}"
        )
    agent.reset(seed)
    obs, _ = env.reset(seed=seed)
    live = [_Recorder(b, 0) for b in range(batch)]
    out: list[Episode] = []
    finished = np.zeros(batch, dtype=bool)  # Disabled / single env: rows whose one episode is over
    resetting = np.zeros(batch, dtype=bool)  # NextStep: rows whose env resets in this step
    starts = None
    bar = None
    if progress:
        from .._progress import progress as tqdm

        total = (
            max_steps
            if max_steps is not None
            else getattr(getattr(env, "spec", None), "max_episode_steps", None)
        )
        bar = tqdm(total=total, desc=desc, leave=False)
    step = 0
    try:
        while max_steps is None or step < max_steps:
            a = agent.act(obs, reset_rows=starts)
            ms = agent.plan_ms
            obs, r, term, trunc, info = env.step(a)
            step += 1
            r, term, trunc = (np.asarray(x).reshape(batch) for x in (r, term, trunc))
            infos = _row_info(info, batch, vector)
            actions = np.asarray(a, dtype=np.float64).reshape(batch, -1)
            record = ~finished & ~resetting
            for b in np.flatnonzero(record):
                live[b].add(r[b], actions[b], ms, infos[b])
            ended = record & (term.astype(bool) | trunc.astype(bool))
            for b in np.flatnonzero(ended):
                out.append(live[b].episode(seed, term[b], trunc[b]))
                live[b] = _Recorder(b, step + (1 if mode == "NextStep" else 0))
            if bar is not None:  # postfix without a redraw (a log file gets one line per interval)
                running = [np.sum(x.rewards) for x in live if x.rewards]
                running = running or [out[-1].total_return if out else 0.0]
                bar.set_postfix(ret=f"{float(np.mean(running)):.1f}", ms=f"{ms:.0f}", refresh=False)
                bar.update(1)
            if mode == "NextStep":
                starts, resetting = (resetting if resetting.any() else None), ended
            elif mode == "SameStep":
                starts = ended if ended.any() else None
            else:
                finished |= ended
                if finished.all():
                    break
                if ended.any() and mode == "Disabled" and _is_gymnasium_vector(env):
                    obs, _ = env.reset(options={"reset_mask": ended})
    finally:
        if bar is not None:
            bar.close()
    for b in range(batch):
        if not finished[b] and live[b].rewards:
            out.append(live[b].episode(seed, False, False))
    return sorted(out, key=lambda e: (e.env_index, e.start))


def _is_gymnasium_vector(env) -> bool:
    gym = sys.modules.get("gymnasium")
    return gym is not None and isinstance(env, gym.vector.VectorEnv)


def run_episode(
    agent,
    env,
    *,
    seed: int | None = None,
    max_steps: int | None = None,
    progress: bool = False,
    desc: str | None = None,
) -> Episode:
    """One episode of a single env (:func:`run_episodes`, the list's one element).

    Examples
    --------
    >>> import gymnasium as gym, torch_lpmppi as lp
    >>> env = gym.make("Swimmer-v5")
    >>> agent = lp.gym.Agent.from_env(env, "lpmppi", horizon=8, num_samples=8, cutoff_hz=3.0,
    ...                               seed=0, num_threads=1)
    >>> lp.gym.run_episode(agent, env, seed=0, max_steps=3).actions.shape
    (3, 2)
    >>> agent.close(); env.close()
    """
    if hasattr(env, "num_envs"):
        raise ValueError("run_episode runs a single env; use run_episodes for a vector env")
    return run_episodes(agent, env, seed=seed, max_steps=max_steps, progress=progress, desc=desc)[0]
