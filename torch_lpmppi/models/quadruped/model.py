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
    """Trajectory model of a :class:`TrotTask` for the planner: the shared MuJoCo rollout engine
    (:class:`~torch_lpmppi.models.mujoco.engine.RolloutEngine`: threaded ``mujoco.rollout``, input
    checks, NaN and instability detection, output on ``U``'s device), reward recomputed from the
    rolled-out states and sensors.

    ``rollout(state, U) -> J (B, N)`` with ``state (B, nstate)`` full physics states
    (:meth:`QuadrupedEnv.get_state`) and actions ``U (B, N, H, 12)`` in [-1, 1]; ``J`` is minus the
    **sum** of the rewards over the H steps (the :class:`~torch_lpmppi.models.TrajectoryModel`
    contract), on ``U``'s device and in its dtype; a sample the simulation cannot carry (a NaN
    action, a diverging or stopped simulation, a non-finite start state) costs NaN. The public
    code's planning objective is the mean: Dial-MPC's weights, normalised by the costs' standard
    deviation, are the same for both (bit for bit when H is a power of two). As in the public code
    a rollout is not cut at a termination (the reward keeps penalising the fallen robot);
    :meth:`step_rewards` reports the per-step flags.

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

    Examples
    --------
    The cost of an action sequence is minus the rewards the env collects executing it:

    >>> import numpy as np, torch
    >>> from torch_lpmppi.models import QuadrupedEnv, QuadrupedModel
    >>> env = QuadrupedEnv("go2")
    >>> _ = env.reset()
    >>> model = QuadrupedModel("go2", num_threads=1)
    >>> state = torch.as_tensor(env.get_state())[None]  # (B=1, nstate)
    >>> J = model.rollout(state, torch.zeros(1, 2, 5, 12, dtype=torch.float64))  # N=2, H=5
    >>> J.shape, J.dtype
    (torch.Size([1, 2]), torch.float64)
    >>> rewards = [env.step(np.zeros(12))[1] for _ in range(5)]
    >>> bool(np.isclose(float(J[0, 0]), -sum(rewards)))
    True
    >>> model.close()
    """

    def __init__(self, task: str | TrotTask = "go2", num_threads: int | None = None):
        import mujoco

        from ..mujoco.engine import RolloutEngine

        self._mj = mujoco
        self.task = trot_task(task)
        if num_threads is None:
            num_threads = os.cpu_count() or 1
        if (
            isinstance(num_threads, bool)
            or not float(num_threads).is_integer()
            or int(num_threads) < 1
        ):
            raise ValueError(f"num_threads must be an integer >= 1, got {num_threads!r}")
        self.num_threads = int(num_threads)
        self.mj_model, self.torque_range = build_model(self.task, "position")
        self.layout = _Layout(self.task, self.mj_model)
        self.engine = RolloutEngine(self.mj_model, self.num_threads)
        self.nstate = self.layout.nstate
        self.nu = 12
        self.dt = self.task.dt
        self._data = mujoco.MjData(self.mj_model)
        m = self.mj_model
        self._feet_bodies = np.array([m.body(f"{leg}_foot").id for leg in FEET])
        self._calf_bodies = np.array([m.body(f"{leg}_calf").id for leg in FEET])

    def close(self) -> None:
        self.engine.close()

    def __del__(self):  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"QuadrupedModel(task={self.task.name!r}, num_threads={self.num_threads})"

    def _inputs(self, state, U, warmstart):
        if self.engine.closed:
            raise RuntimeError("QuadrupedModel was closed")
        return self.engine.inputs(state, U, self.nu, warmstart)

    def _targets(self, u: np.ndarray) -> np.ndarray:
        b, n, h, _ = u.shape
        return _action_to_targets(self.task, u.reshape(b * n, h, self.nu), self.layout.jrange)

    def simulate(self, state, U, warmstart=None, out=None) -> tuple[np.ndarray, np.ndarray]:
        """The physics alone: one threaded ``mujoco.rollout`` of the joint targets of ``U``
        (:meth:`RolloutEngine.run`), nothing else computed.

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
        x = self._inputs(state, U, warmstart)
        b, n, h, _ = x.U.shape
        rows, sub = b * n, self.task.substeps
        control = np.ascontiguousarray(np.repeat(self._targets(x.U), sub, axis=1))
        if out is None:
            out = (
                np.empty((rows, h * sub, self.nstate)),
                np.empty((rows, h * sub, self.mj_model.nsensordata)),
            )
        w = None if x.warmstart is None else np.ascontiguousarray(np.repeat(x.warmstart, n, axis=0))
        self.engine.run(
            np.ascontiguousarray(np.repeat(x.state, n, axis=0)),
            control,
            warmstart=w,
            state=out[0],
            sensordata=out[1],
        )
        return out

    def _step_rewards_np(self, x):
        b, n, h, _ = x.U.shape
        rows, sub, lay, m = b * n, self.task.substeps, self.layout, self.mj_model
        sim = self.engine.simulate(
            x.state, self._targets(x.U), substeps=sub, warmstart=x.warmstart, sensordata=True
        )
        ends, sens = (
            sim.ends,
            sim.sensordata,
        )  # ends (rows, h, nstate): the state after each control step
        qpos = ends[..., lay.qpos0 : lay.qpos0 + m.nq]
        qvel = ends[..., lay.qvel0 : lay.qvel0 + m.nv]
        tau = sens[:, sub - 1 :: sub][..., lay.tau]
        feet = np.empty((rows, h, 4))
        calf = np.empty((rows, h, 4))
        if h > 1:
            nxt = sens[
                :, sub::sub
            ]  # sensors of the first substep of steps 1..h-1: positions of the ends of steps 0..h-2
            feet[:, :-1] = nxt[..., lay.feet]
            calf[:, :-1] = nxt[..., lay.calves]
        d = self._data
        for r in range(rows):
            d.qpos[:] = qpos[r, -1]
            self._mj.mj_kinematics(m, d)
            feet[r, -1] = d.xpos[self._feet_bodies, 2]
            calf[r, -1] = d.xpos[self._calf_bodies, 2]
        k0 = lay.steps_of(x.state[:, lay.time0])
        steps = np.repeat(k0, n)[:, None] + np.arange(h)[None, :]
        with np.errstate(invalid="ignore", over="ignore"):
            _, reward, done = reward_terms(
                self.task, qpos, qvel, feet, calf, tau, steps, lay.limits
            )
        valid = self.engine.valid_steps(sim.real, x.bad, n)
        reward = np.where(valid, reward, np.nan)  # never a silently different finite number
        return reward.reshape(b, n, h), done.reshape(b, n, h), feet.reshape(b, n, h, 4)

    def step_rewards(self, state, U, warmstart=None):
        """Per-step rewards ``(B, N, H)`` float64 (NaN from a step the simulation could not carry
        on) and termination flags ``(B, N, H)`` bool, on the CPU.

        ``warmstart (B, nv)``: the solver warm-start of the start states
        (:meth:`QuadrupedEnv.get_warmstart`); default zero, which changes results only at the
        solver's tolerance.
        """
        r, done, _ = self._step_rewards_np(self._inputs(state, U, warmstart))
        return torch.from_numpy(r), torch.from_numpy(done)

    def rollout(self, state, U, warmstart=None) -> torch.Tensor:
        """Costs ``J (B, N)``: minus the sum of the per-step rewards over the horizon, on ``U``'s
        device and in its dtype (NaN for a sample the simulation could not carry)."""
        from ..mujoco.engine import trajectory_costs

        x = self._inputs(state, U, warmstart)
        r, _, _ = self._step_rewards_np(x)
        return self.engine.output(
            trajectory_costs(r.reshape(-1, r.shape[-1])).reshape(r.shape[:2]), x
        )
