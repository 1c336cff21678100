"""The exact trajectory model of a trot task for the planner (threaded ``mujoco.rollout``)."""

from __future__ import annotations

import os

import numpy as np
import torch

from .env import _action_to_targets, _Layout
from .robots import FEET, build_model
from .task import TrotTask, reward_terms, trot_task

__all__ = ["QuadrupedModel"]


class QuadrupedModel:
    """Trajectory model of a :class:`TrotTask` for the planner: threaded ``mujoco.rollout``, reward
    recomputed from the rolled-out states and sensors.

    ``rollout(state, U) -> J (B, N)`` with ``state (B, nstate)`` full physics states
    (:meth:`QuadrupedEnv.get_state`) and actions ``U (B, N, H, 12)`` in [-1, 1]; ``J`` is minus the
    mean reward over the H steps (the public code's planning objective; its weights are invariant
    to the 1/H). As in the public code a rollout is not cut at a termination (the reward keeps
    penalising the fallen robot); :meth:`step_rewards` reports the per-step flags.

    Per step ``k`` of a rollout the reward reads the state after the step (from the rollout's
    states), the foot and knee heights of that state (the ``framepos`` sensors of the next
    substep, which MuJoCo evaluates at exactly that state; for the last step one
    ``mj_kinematics`` per row) and the actuator torque of the step's last substep (its
    ``actuatorfrc`` sensor): what :meth:`QuadrupedEnv.step` reads.

    Parameters
    ----------
    task : str or TrotTask
    num_threads : int, optional
        Threads of the persistent rollout pool (default: CPU count).
    """

    def __init__(self, task: str | TrotTask = "go2", num_threads: int | None = None):
        import mujoco
        from mujoco import rollout as mj_rollout

        self._mj = mujoco
        self.task = trot_task(task)
        if num_threads is None:
            num_threads = os.cpu_count() or 1
        if isinstance(num_threads, bool) or not float(num_threads).is_integer() or int(num_threads) < 1:
            raise ValueError(f"num_threads must be an integer >= 1, got {num_threads!r}")
        self.num_threads = int(num_threads)
        self.mj_model, self.torque_range = build_model(self.task, "position")
        self.layout = _Layout(self.task, self.mj_model)
        self.nstate = self.layout.nstate
        self.nu = 12
        self.dt = self.task.dt
        self._pool = mj_rollout.Rollout(nthread=0 if self.num_threads == 1 else self.num_threads)
        self._datas = [mujoco.MjData(self.mj_model) for _ in range(self.num_threads)]
        self._data = mujoco.MjData(self.mj_model)
        m = self.mj_model
        self._feet_bodies = np.array([m.body(f"{leg}_foot").id for leg in FEET])
        self._calf_bodies = np.array([m.body(f"{leg}_calf").id for leg in FEET])

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self):  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"QuadrupedModel(task={self.task.name!r}, num_threads={self.num_threads})"

    def _inputs(self, state, U, warmstart):
        s0 = np.asarray(state.detach().cpu() if torch.is_tensor(state) else state, dtype=np.float64)
        if s0.ndim != 2 or s0.shape[1] != self.nstate:
            raise ValueError(f"state must have shape (B, nstate) = (B, {self.nstate}), got {s0.shape}")
        u = np.asarray(U.detach().cpu() if torch.is_tensor(U) else U, dtype=np.float64)
        if u.ndim != 4 or u.shape[0] != s0.shape[0] or u.shape[3] != self.nu:
            raise ValueError(f"U must have shape (B, N, H, 12) with B = {s0.shape[0]}, got {u.shape}")
        warm = None
        if warmstart is not None:
            warm = np.asarray(warmstart.detach().cpu() if torch.is_tensor(warmstart) else warmstart, dtype=np.float64)
            if warm.shape != (s0.shape[0], self.mj_model.nv):
                raise ValueError(f"warmstart must have shape (B, nv) = ({s0.shape[0]}, {self.mj_model.nv}), got {warm.shape}")
        return s0, u, warm

    def simulate(self, state, U, warmstart=None, out=None) -> tuple[np.ndarray, np.ndarray]:
        """The physics alone: one threaded ``mujoco.rollout`` of the joint targets of ``U``.

        Parameters
        ----------
        state : (B, nstate) array or tensor
            Full physics start states (:meth:`QuadrupedEnv.get_state`).
        U : (B, N, H, 12) array or tensor
            Actions in [-1, 1].
        warmstart : (B, nv), optional
            Solver warm-start of the start states.
        out : (states, sensordata), optional
            Preallocated ``(B N, H substeps, nstate)`` and ``(B N, H substeps, nsensordata)``
            float64 arrays to fill (a benchmark's floor allocates them once).

        Returns
        -------
        states, sensordata : (B N, H substeps, nstate), (B N, H substeps, nsensordata) float64
            Every substep's end state and its sensors, as ``mujoco.rollout`` returns them.
        """
        s0, u, warm = self._inputs(state, U, warmstart)
        return self._simulate_np(s0, u, warm, out)

    def _simulate_np(self, s0, u, warm, out=None):
        b, n, h, _ = u.shape
        rows, sub, m = b * n, self.task.substeps, self.mj_model
        if self._pool is None:
            raise RuntimeError("QuadrupedModel was closed")
        targets = _action_to_targets(self.task, u.reshape(rows, h, self.nu), self.layout.jrange)
        control = np.ascontiguousarray(np.repeat(targets, sub, axis=1))
        start = np.ascontiguousarray(np.repeat(s0, n, axis=0))
        if out is None:
            states, sens = np.empty((rows, h * sub, self.nstate)), np.empty((rows, h * sub, m.nsensordata))
        else:
            states, sens = out
        w = None if warm is None else np.ascontiguousarray(np.repeat(warm, n, axis=0))
        self._pool.rollout([m] * rows, self._datas, start, control, control_spec=self._mj.mjtState.mjSTATE_CTRL.value,
                           skip_checks=True, nstep=h * sub, initial_warmstart=w, state=states, sensordata=sens)
        return states, sens

    def _step_rewards_np(self, s0, u, warm):
        b, n, h, _ = u.shape
        rows, sub, lay, m = b * n, self.task.substeps, self.layout, self.mj_model
        states, sens = self._simulate_np(s0, u, warm)
        ends = states[:, sub - 1 :: sub]  # (rows, h, nstate): the state after each control step
        qpos = ends[..., lay.qpos0 : lay.qpos0 + m.nq]
        qvel = ends[..., lay.qvel0 : lay.qvel0 + m.nv]
        tau = sens[:, sub - 1 :: sub][..., lay.tau]
        feet = np.empty((rows, h, 4))
        calf = np.empty((rows, h, 4))
        if h > 1:
            nxt = sens[:, sub::sub]  # sensors of the first substep of steps 1..h-1: positions of the ends of steps 0..h-2
            feet[:, :-1] = nxt[..., lay.feet]
            calf[:, :-1] = nxt[..., lay.calves]
        d = self._data
        for r in range(rows):
            d.qpos[:] = qpos[r, -1]
            self._mj.mj_kinematics(m, d)
            feet[r, -1] = d.xpos[self._feet_bodies, 2]
            calf[r, -1] = d.xpos[self._calf_bodies, 2]
        k0 = lay.steps_of(s0[:, lay.time0])
        steps = np.repeat(k0, n)[:, None] + np.arange(h)[None, :]
        _, reward, done = reward_terms(self.task, qpos, qvel, feet, calf, tau, steps, lay.limits)
        return reward.reshape(b, n, h), done.reshape(b, n, h), feet.reshape(b, n, h, 4)

    def step_rewards(self, state, U, warmstart=None):
        """Per-step rewards ``(B, N, H)`` float64 and termination flags ``(B, N, H)`` bool.

        ``warmstart (B, nv)``: the solver warm-start of the start states
        (:meth:`QuadrupedEnv.get_warmstart`); default zero, which changes results only at the
        solver's tolerance.
        """
        s0, u, warm = self._inputs(state, U, warmstart)
        r, done, _ = self._step_rewards_np(s0, u, warm)
        return torch.from_numpy(r), torch.from_numpy(done)

    def rollout(self, state, U, warmstart=None) -> torch.Tensor:
        """Costs ``J (B, N)``: minus the mean per-step reward over the horizon."""
        s0, u, warm = self._inputs(state, U, warmstart)
        r, _, _ = self._step_rewards_np(s0, u, warm)
        return torch.from_numpy(-r.mean(axis=2))
