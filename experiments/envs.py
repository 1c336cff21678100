"""Environments the studies can run: Gymnasium MuJoCo ids and torch-native models.

An env id maps to an :class:`EnvSpec` (data: control period ``dt``, kind, episode length), known
*before* any heavy import so a study config can be validated up front (unknown env, a cutoff
above Nyquist). :func:`make_runner` builds, lazily, the :class:`EpisodeRunner` a worker uses:

- Gymnasium MuJoCo ids (``Ant-v5``, ...): ``torch_lpmppi.models.mujoco.MujocoModel`` as the
  planner's model and ``experiments.episode.run_episode`` for the closed loop;
- ``Pendulum-torch``: the torch ``Pendulum-v1`` (:mod:`experiments.pendulum`);
- ``car``: the F1TENTH racing task of :mod:`experiments.racing` (torch single-track car and the
  paper's racing cost; imported lazily).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.episode import EpisodeResult

__all__ = ["EnvSpec", "ENVS", "get_env", "EpisodeRunner", "make_runner", "TorchEpisodeResult",
           "run_torch_episode", "TorchProblem"]


@dataclass(frozen=True)
class EnvSpec:
    """Static facts about an environment.

    Attributes
    ----------
    env_id : str
    kind : {"gym", "torch"}
    dt : float
        Control period in seconds (Gymnasium's ``env.dt``); checked against the model at run time.
    max_steps : int
        Length of a full episode (Gymnasium's ``max_episode_steps``).
    """

    env_id: str
    kind: str
    dt: float
    max_steps: int


ENVS: dict[str, EnvSpec] = {
    e.env_id: e
    for e in (
        EnvSpec("Ant-v5", "gym", 0.05, 1000),
        EnvSpec("HalfCheetah-v5", "gym", 0.05, 1000),
        EnvSpec("Hopper-v5", "gym", 0.008, 1000),
        EnvSpec("Humanoid-v5", "gym", 0.015, 1000),
        EnvSpec("Walker2d-v5", "gym", 0.008, 1000),
        EnvSpec("Swimmer-v5", "gym", 0.04, 1000),
        EnvSpec("InvertedPendulum-v5", "gym", 0.04, 1000),
        EnvSpec("InvertedDoublePendulum-v5", "gym", 0.05, 1000),
        EnvSpec("Pendulum-torch", "torch", 0.05, 200),
        EnvSpec("car", "torch", 0.05, 600),
    )
}


def get_env(env_id: str) -> EnvSpec:
    """The :class:`EnvSpec` of ``env_id``; ValueError naming the known ids otherwise."""
    if env_id not in ENVS:
        raise ValueError(f"unknown env {env_id!r}; known: {list(ENVS)}")
    return ENVS[env_id]


# Torch-model episodes return the same record as MuJoCo ones.
TorchEpisodeResult = EpisodeResult


@dataclass
class TorchProblem:
    """A torch-native control problem: step-form dynamics and cost plus its initial states.

    Attributes
    ----------
    dynamics : ``f(x: (M, nx), u: (M, nu)) -> (M, nx)``
    cost : ``c(x, u) -> (M,)`` on the state before ``u``; the env's reward is ``-c``
    initial_state : ``seed -> (nx,)`` float tensor
    nu, dt, u_min, u_max
    """

    dynamics: Callable
    cost: Callable
    initial_state: Callable[[int], torch.Tensor]
    nu: int
    dt: float
    u_min: Any
    u_max: Any


def smoothness(actions: np.ndarray) -> tuple[float, float]:
    """``(MSSD with dt=1, MSGFD)`` of an applied control signal ``(T, nu)``; NaN if too short."""
    a = np.asarray(actions, dtype=np.float64)
    m1 = lp.metrics.mssd(a) if len(a) >= 3 else math.nan
    m2 = lp.metrics.msgfd(a) if len(a) >= 11 else math.nan
    return m1, m2


def run_torch_episode(env_id: str, problem: TorchProblem, controller: lp.MPPI, steps: int, seed: int,
                      progress: bool = False) -> TorchEpisodeResult:
    """Closed loop on the torch model itself (perfect model): ``steps`` planning calls.

    ``controller.reset(seed)`` is called first; the initial state is ``problem.initial_state(seed)``.
    """
    from tqdm.auto import tqdm

    controller.reset(seed)
    dtype = controller.nominal.dtype
    x = problem.initial_state(int(seed)).to(dtype).reshape(1, -1)
    rewards, actions, plan_ms = [], [], []
    for _ in tqdm(range(int(steps)), desc=f"{env_id} seed {seed}", disable=not progress, leave=False):
        t0 = time.perf_counter()
        u = controller(x)
        plan_ms.append((time.perf_counter() - t0) * 1e3)
        rewards.append(-float(problem.cost(x, u)[0]))
        actions.append(u[0].detach().cpu().double().numpy())
        x = problem.dynamics(x, u)
    actions = np.asarray(actions).reshape(len(actions), -1)
    m1, m2 = smoothness(actions)
    rewards = np.asarray(rewards)
    return TorchEpisodeResult(env_id, int(seed), int(steps), float(rewards.sum()), rewards, actions,
                              np.asarray(plan_ms), m1, m2, False)


class EpisodeRunner:
    """What a worker needs to run episodes of one env.

    Attributes
    ----------
    env_id, nu, dt, u_min, u_max
    controller_kwargs : dict
        ``{"model": ...}`` or ``{"dynamics": ..., "running_cost": ...}`` for :func:`build_controller`.
    """

    def __init__(self, env_id: str, nu: int, dt: float, u_min, u_max, controller_kwargs: dict,
                 run: Callable[..., Any], close: Callable[[], None] | None = None):
        self.env_id, self.nu, self.dt, self.u_min, self.u_max = env_id, nu, dt, u_min, u_max
        self.controller_kwargs = controller_kwargs
        self._run, self._close = run, close

    def run(self, controller: lp.MPPI, steps: int, seed: int, progress: bool = False):
        """One episode -> an ``EpisodeResult``-like object (see :class:`TorchEpisodeResult`)."""
        return self._run(controller, steps, seed, progress)

    def close(self) -> None:
        if self._close is not None:
            self._close()


def _car_problem() -> TorchProblem:
    """The racing task of :mod:`experiments.racing` (F1TENTH oval, the paper's cost) as a
    :class:`TorchProblem`: the planner's single-track car (dt = 50 ms, five Euler sub-steps) and
    running cost, starting at rest on the start line (lateral offset drawn from the seed).

    The closed loop of :func:`run_torch_episode` runs the planner's own model (perfect model, one
    control per 50 ms step), which is what the overhead study times; the racing study itself
    (``python -m experiments.racing``) drives a mismatched car at 30 Hz.
    """
    from experiments.racing import RacingTask

    task = RacingTask()
    car = task.planner_car

    def initial_state(seed: int) -> torch.Tensor:
        return task.initial_state(1, int(seed))[0]

    return TorchProblem(car.dynamics, task.cost, initial_state, 2, float(car.dt),
                        [float(v) for v in car.u_min], [float(v) for v in car.u_max])


def _torch_runner(env_id: str, problem: TorchProblem) -> EpisodeRunner:
    if not math.isclose(float(problem.dt), get_env(env_id).dt, rel_tol=1e-9):
        raise ValueError(f"{env_id}: the model's dt={problem.dt} differs from the registry's dt={get_env(env_id).dt}")

    def run(controller, steps, seed, progress):
        return run_torch_episode(env_id, problem, controller, steps, seed, progress)

    return EpisodeRunner(env_id, problem.nu, problem.dt, problem.u_min, problem.u_max,
                         {"dynamics": problem.dynamics, "running_cost": problem.cost}, run)


def make_runner(env_id: str, mujoco_threads: int | None = 1) -> EpisodeRunner:
    """Build the :class:`EpisodeRunner` for ``env_id`` (imports MuJoCo or the car lazily)."""
    spec = get_env(env_id)
    if env_id == "Pendulum-torch":
        from experiments.pendulum import pendulum_problem

        return _torch_runner(env_id, pendulum_problem())
    if env_id == "car":
        return _torch_runner(env_id, _car_problem())
    from experiments.episode import run_episode
    from torch_lpmppi.models.mujoco import MujocoModel

    model = MujocoModel(env_id, num_threads=mujoco_threads)
    if not math.isclose(float(model.dt), spec.dt, rel_tol=1e-9):
        raise ValueError(f"{env_id}: the model's dt={model.dt} differs from the registry's dt={spec.dt}")

    def run(controller, steps, seed, progress):
        return run_episode(env_id, controller, steps, seed, model=model, progress=progress)

    return EpisodeRunner(env_id, int(model.nu), float(model.dt), np.asarray(model.u_low).tolist(),
                         np.asarray(model.u_high).tolist(), {"model": model}, run, model.close)
