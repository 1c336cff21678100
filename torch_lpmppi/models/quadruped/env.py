"""The Gymnasium-style env of a trot task (the closed loop's "real" robot)."""

from __future__ import annotations

import numpy as np

from .robots import FEET, build_model
from .task import TrotTask, reward_terms, trot_targets, trot_task

__all__ = ["QuadrupedEnv"]


def _action_to_targets(task: TrotTask, action: np.ndarray, jrange: np.ndarray) -> np.ndarray:
    r = np.asarray(task.joint_targets)
    q = r[:, 0] + (np.asarray(action, dtype=np.float64) + 1.0) / 2.0 * (r[:, 1] - r[:, 0])
    return np.clip(q, jrange[:, 0], jrange[:, 1])


class _Layout:
    """Index bookkeeping shared by the env and the model."""

    def __init__(self, task: TrotTask, model):
        import mujoco

        self.task = task
        self.model = model
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = int(mujoco.mj_stateSize(model, self.spec))
        self.time0 = 0  # mjSTATE_TIME comes first
        self.qpos0 = int(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME))
        self.qvel0 = self.qpos0 + model.nq
        adr = model.sensor_adr
        self.feet = np.array([adr[model.sensor(f"{leg}_foot_pos").id] + 2 for leg in FEET])
        self.calves = np.array([adr[model.sensor(f"{leg}_calf_pos").id] + 2 for leg in FEET])
        self.tau = np.array(
            [adr[model.sensor(f"{model.actuator(i).name}_frc").id] for i in range(model.nu)]
        )
        joints = model.actuator_trnid[:, 0]
        self.jrange = np.array(model.jnt_range[joints], dtype=np.float64)
        self.jrange[~model.jnt_limited[joints].astype(bool)] = (-np.inf, np.inf)
        # the ranges whose violation terminates
        self.limits = (
            np.asarray(task.joint_targets, dtype=np.float64)
            if task.terminate_outside == "targets"
            else self.jrange
        )

    def steps_of(self, time: np.ndarray) -> np.ndarray:
        return np.rint(np.asarray(time) / self.task.dt).astype(np.int64)


class QuadrupedEnv:
    """Gymnasium-style env of a :class:`TrotTask` (the reference and the closed loop's "real"
    robot).

    ``reset(seed=None) -> (obs, info)``, ``step(action) -> (obs, reward, terminated, truncated,
    info)``, ``action_space`` / ``observation_space`` (``gymnasium.spaces.Box``). The observation is
    ``(qpos, qvel)`` (37,); ``info`` has ``step``, ``feet_z``, ``feet_target`` (the schedule at this
    step), the unweighted reward ``terms`` and ``tau``. Reset puts the robot at the model's ``home``
    keyframe at rest (the public code's reset; no randomness, ``seed`` is accepted for the API).
    Stepping on after a termination continues the physics (the caller ends the episode).

    Parameters
    ----------
    task : str or TrotTask
    max_steps : int
        Episode length; ``truncated`` is True at that step.
    actuation : "position" or "motor"
        ``"motor"`` runs the wheel's torque motors with the explicit PD law (re-evaluated every
        substep) in Python instead of the position actuators; for the equality test.

    Examples
    --------
    Hold the home pose (action 0) for a three-step episode:

    >>> import numpy as np
    >>> from torch_lpmppi.models import QuadrupedEnv
    >>> env = QuadrupedEnv("go2", max_steps=3)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space.shape
    ((37,), (12,))
    >>> for _ in range(3):
    ...     obs, reward, terminated, truncated, info = env.step(np.zeros(12))
    >>> terminated, truncated  # still standing; the episode ends at max_steps
    (False, True)
    """

    metadata = {"render_modes": []}

    def __init__(
        self, task: str | TrotTask = "go2", max_steps: int = 1000, actuation: str = "position"
    ):
        import gymnasium
        import mujoco

        self._mj = mujoco
        self.task = trot_task(task)
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        self.max_steps = max_steps
        self.actuation = actuation
        self.model, self.torque_range = build_model(self.task, actuation)
        self.layout = _Layout(self.task, self.model)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        self.dt = self.task.dt
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (12,), np.float64)
        self.observation_space = gymnasium.spaces.Box(
            -np.inf, np.inf, (self.model.nq + self.model.nv,), np.float64
        )
        self.home = np.array(self.model.key("home").qpos, dtype=np.float64)
        self._step = 0

    def reset(self, seed: int | None = None, options: dict | None = None):
        m, d = self.model, self.data
        self._mj.mj_resetData(m, d)
        d.qpos[:] = self.home
        d.ctrl[:] = self.home[7:] if self.actuation == "position" else 0.0
        self._mj.mj_forward(m, d)
        self._step = 0
        return self._obs(), {"step": 0}

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel])

    def targets(self, action) -> np.ndarray:
        """Joint targets ``(12,)`` of an action in [-1, 1] (clipped to the physical ranges)."""
        return _action_to_targets(self.task, action, self.layout.jrange)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (12,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be a finite (12,) array, got shape {a.shape}")
        m, d, task = self.model, self.data, self.task
        target = self.targets(a)
        for _ in range(task.substeps):
            if self.actuation == "position":
                d.ctrl[:] = target
            else:
                q, qd = d.qpos[7:], d.qvel[6:]
                d.ctrl[:] = np.clip(
                    task.kp * (target - q) - task.kd * qd,
                    self.torque_range[:, 0],
                    self.torque_range[:, 1],
                )
            self._mj.mj_step(m, d)
        tau = np.array(d.actuator_force)
        s = self._scratch
        s.qpos[:] = d.qpos
        self._mj.mj_kinematics(m, s)
        feet_z = np.array([s.xpos[m.body(f"{leg}_foot").id, 2] for leg in FEET])
        calf_z = np.array([s.xpos[m.body(f"{leg}_calf").id, 2] for leg in FEET])
        terms, reward, done = reward_terms(
            task, d.qpos, d.qvel, feet_z, calf_z, tau, self._step, self.layout.limits
        )
        info = {
            "step": self._step,
            "feet_z": feet_z,
            "feet_target": trot_targets(task, self._step * task.dt),
            "terms": {k: float(v) for k, v in terms.items()},
            "tau": tau,
            "targets": target,
        }
        self._step += 1
        return self._obs(), float(reward), bool(done), self._step >= self.max_steps, info

    def get_state(self) -> np.ndarray:
        """Full physics state ``(nstate,)`` (``mjSTATE_FULLPHYSICS``; its time gives the step
        count)."""
        s = np.empty(self.layout.nstate)
        self._mj.mj_getState(self.model, self.data, s, self.layout.spec)
        return s

    def set_state(self, state) -> None:
        """Put the simulation in ``state (nstate,)``, as :meth:`get_state` returns it, and run the
        forward kinematics; the step count (the gait's clock) follows from the state's time."""
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (self.layout.nstate,):
            raise ValueError(
                f"state must have shape (nstate,) = ({self.layout.nstate},), got {s.shape}"
            )
        if not np.isfinite(s).all():
            raise ValueError("state must be finite")
        self._mj.mj_setState(self.model, self.data, s, self.layout.spec)
        self._mj.mj_forward(self.model, self.data)
        self._step = int(np.rint(self.data.time / self.dt))

    def get_warmstart(self) -> np.ndarray:
        """The constraint solver's warm-start ``qacc_warmstart (nv,)``."""
        return np.array(self.data.qacc_warmstart)

    def close(self) -> None:
        pass
