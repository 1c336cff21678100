"""A Gymnasium MuJoCo environment as a task: the planner's model is
:class:`torch_lpmppi.models.mujoco.MujocoModel` (the env's own physics and reward), the system is
a separate, real ``gymnasium`` environment of the same id."""

from __future__ import annotations

import numpy as np
import torch

from experiments.tasks.base import Task

__all__ = ["MujocoTask"]


class MujocoTask(Task):
    """One Gymnasium MuJoCo env id; one episode at a time (``batched = False``).

    The controller receives the full physics state ``(1, nstate)`` (float64) of the real env each
    step (``MujocoModel.get_state``); ``done`` is Gymnasium's ``terminated or truncated`` and
    ``info["terminated"]`` the ``terminated`` flag.

    Parameters
    ----------
    env_id : str
        A supported id (``torch_lpmppi.models.mujoco.SUPPORTED_ENVS``).
    num_threads : int, optional
        Threads of the model's rollout pool (``None``: MuJoCo's default).
    env_kwargs : dict, optional
        Extra keyword arguments of the real environment (e.g. ``render_mode``).
    """

    batched = False

    def __init__(self, env_id: str, num_threads: int | None = 1, env_kwargs: dict | None = None):
        from torch_lpmppi.models.mujoco import MujocoModel

        self.name = env_id
        self.model = MujocoModel(env_id, num_threads=num_threads)
        self.nu = int(self.model.nu)
        self.dt = float(self.model.dt)
        self.u_min = np.asarray(self.model.u_low).tolist()
        self.u_max = np.asarray(self.model.u_high).tolist()
        self.env_kwargs = dict(env_kwargs or {})
        self._env = None

    def controller_kwargs(self):
        return {"model": self.model}

    def _state(self) -> torch.Tensor:
        return torch.from_numpy(self.model.get_state(self._env))[None]

    def reset(self, batch: int, seed: int) -> torch.Tensor:
        self.check_batch(batch)
        if self._env is not None:  # a fresh env per episode, as a fresh gymnasium.make would run it
            self._env.close()
        self._env = self.model.make_env(**self.env_kwargs)
        self._env.reset(seed=int(seed))
        return self._state()

    def step(self, state, u):
        if self._env is None:
            raise RuntimeError("call reset() before step()")
        a = u[0].detach().to("cpu", torch.float64).numpy().copy()
        _, r, term, trunc, _ = self._env.step(a)
        return (
            self._state(),
            np.array([float(r)]),
            np.array([bool(term or trunc)]),
            {"terminated": np.array([bool(term)])},
        )

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
        self.model.close()
