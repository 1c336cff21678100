"""One closed-loop episode: an MPPI-family controller plans with a :class:`MujocoModel` and acts
in a separate, real Gymnasium environment."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

import torch_lpmppi as lp

__all__ = ["EpisodeResult", "run_episode"]


@dataclass
class EpisodeResult:
    """What one episode produced.

    Attributes
    ----------
    env_id : str
    seed : int
        Seed of ``env.reset`` and of ``controller.reset``.
    steps : int
        Steps actually taken (fewer than asked if the episode terminated or was truncated).
    total_return : float
        Sum of the environment's rewards.
    rewards : (T,) float64
    actions : (T, nu) float64
        Actions passed to ``env.step``.
    plan_ms : (T,) float64
        Wall-clock time of each ``controller(state)`` call, in milliseconds.
    mssd : float
        Mean squared second difference of the actions (``lp.metrics.mssd`` with dt=1); NaN if T < 3.
    msgfd : float
        Mean Savitzky-Golay filter deviation (``lp.metrics.msgfd``, window 11); NaN if T < 11.
    terminated : bool
        Whether the episode ended by ``terminated`` (e.g. an unhealthy Ant).
    """

    env_id: str
    seed: int
    steps: int
    total_return: float
    rewards: np.ndarray
    actions: np.ndarray
    plan_ms: np.ndarray
    mssd: float
    msgfd: float
    terminated: bool


def _model_of(controller):
    owner = getattr(controller, "model", None)
    return owner if hasattr(owner, "get_state") else None


def run_episode(env_id: str, controller, steps: int, seed: int, model=None, progress: bool = False,
                env_kwargs: dict | None = None) -> EpisodeResult:
    """Run ``controller`` for up to ``steps`` steps in a fresh ``env_id`` environment.

    Parameters
    ----------
    env_id : str
        Gymnasium id; must equal ``model.env_id``.
    controller : lp.MPPI
        Built with ``model=MujocoModel(env_id, ...)`` and ``batch_size=1``; it receives the
        full physics state ``(1, nstate)`` (float64 tensor) each step and returns ``(1, nu)``.
        ``controller.reset(seed)`` is called first.
    steps : int
        Maximum number of environment steps (>= 1).
    seed : int
        Seed of the environment reset and of the controller.
    model : MujocoModel, optional
        The planner's model; default: the one the controller was built with. The real
        environment is ``model.make_env(**env_kwargs)``, a separate instance.
    progress : bool
        Show a tqdm progress bar.
    env_kwargs : dict, optional
        Extra keyword arguments of the real environment (e.g. ``render_mode``).
    """
    if isinstance(steps, bool) or not float(steps).is_integer() or int(steps) < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    steps = int(steps)
    if model is None:
        model = _model_of(controller)
        if model is None:
            raise ValueError("model must be given (a MujocoModel) when the controller was not built with model=MujocoModel(...)")
    if model.env_id != env_id:
        raise ValueError(f"env_id={env_id!r} differs from the model's env_id={model.env_id!r}")
    if getattr(controller, "batch_size", 1) != 1:
        raise ValueError(f"controller.batch_size must be 1 for an episode, got {controller.batch_size}")

    env = model.make_env(**(env_kwargs or {}))
    controller.reset(seed)
    env.reset(seed=seed)
    rewards, actions, plan_ms = [], [], []
    terminated = False
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, desc=f"{env_id} seed={seed}", leave=False)
    try:
        for _ in range(steps):
            state = torch.from_numpy(model.get_state(env))[None]
            t0 = time.perf_counter()
            u = controller(state)
            plan_ms.append((time.perf_counter() - t0) * 1e3)
            a = u[0].detach().to("cpu", torch.float64).numpy().copy()
            _, r, term, trunc, _ = env.step(a)
            rewards.append(float(r))
            actions.append(a)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(ret=f"{sum(rewards):.1f}", ms=f"{plan_ms[-1]:.0f}")
            if term or trunc:
                terminated = bool(term)
                break
    finally:
        if bar is not None:
            bar.close()
        env.close()

    acts = np.asarray(actions, dtype=np.float64).reshape(len(actions), model.nu)
    t = len(rewards)
    return EpisodeResult(
        env_id=env_id,
        seed=int(seed),
        steps=t,
        total_return=float(np.sum(rewards)),
        rewards=np.asarray(rewards, dtype=np.float64),
        actions=acts,
        plan_ms=np.asarray(plan_ms, dtype=np.float64),
        mssd=lp.metrics.mssd(acts, dt=1.0) if t >= 3 else float("nan"),
        msgfd=lp.metrics.msgfd(acts) if t >= 11 else float("nan"),
        terminated=terminated,
    )
