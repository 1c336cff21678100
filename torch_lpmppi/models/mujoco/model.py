"""Gymnasium MuJoCo environments as an exact trajectory model for MPPI (cost = minus the reward).

:class:`MujocoModel` rolls out ``B x N`` control sequences of ``H`` environment steps from full
MuJoCo physics states and recomputes the Gymnasium ``*-v5`` reward of every step from the
simulated trajectory with the family's :mod:`~torch_lpmppi.models.mujoco.rewards` terms, so that
the per-step rewards and termination flags equal what ``env.step`` returns for the same actions
(the tests check this to a relative error of 1e-6 for every family in
:data:`~torch_lpmppi.models.mujoco.rewards.SUPPORTED_ENVS`).

How the trajectory is simulated
-------------------------------
The simulation, the input checks, the detection of invalid samples and the conversion of the
results to ``U``'s device and dtype are the shared
:class:`~torch_lpmppi.models.mujoco.engine.RolloutEngine`'s (:attr:`MujocoModel.engine`); the
model adds Gymnasium's rewards.

``env.step(a)`` sets ``data.ctrl = a`` (Gymnasium does not clip; MuJoCo clamps the control to
``ctrlrange`` inside the physics because these models are ``ctrllimited``), calls ``mj_step``
``frame_skip`` times and then ``mj_rnePostConstraint``, and reads the new state's ``qpos``/``qvel``
and, for some families, derived fields (:attr:`RewardTerms.derived <torch_lpmppi.models.mujoco.
rewards.RewardTerms.derived>`).

* Families whose reward needs the new state only run the whole horizon in one threaded
  ``mujoco.rollout`` call.
* After ``mj_step`` the derived fields (``xpos``, ``xipos``, ``cfrc_ext``) are not those of the
  new state: with the RK4 integrator of these models they belong to the last Runge-Kutta stage
  ``X3 = X0 + h F2`` of the last substep, and no sensor can report them (sensors are evaluated at
  X0 only). For such families each environment step is simulated as ``frame_skip - 1`` substeps
  on the threaded pool of ``mujoco.batch.Batch`` (its rows are whole ``mjSTATE_INTEGRATION``
  states, so the solver warm-start carries over exactly as inside ``env.step``), followed by the
  last substep, stepped with ``mj_step`` + ``mj_rnePostConstraint`` on an ``MjData`` whose
  derived fields are then read exactly as Gymnasium reads them. No substep is simulated twice.

Invalid samples
---------------
MuJoCo warns when a control is NaN (a huge one is clamped to ``ctrlrange`` first), when a
position, velocity or acceleration is NaN or huge (and then resets the simulation, zeroing
``ctrl`` for the rest of ``env.step``'s substeps), or when a buffer overflows. ``env.step``
carries on; ``mujoco.rollout`` and ``Batch.rollout`` stop the simulation and repeat its last
state. The model does not imitate MuJoCo's reset; the engine detects
(:mod:`~torch_lpmppi.models.mujoco.engine`, "Invalid samples"):

* a stopped ``mujoco.rollout`` simulation by a record whose time did not advance;
* a warning in the ``Batch`` substeps by the batch's per-simulation warning counters (zeroed
  before each call);
* a reset in the last substep by the zeroed ``ctrl`` of the new state;
* a control MuJoCo rejects (NaN or infinite), and a new state with a NaN or infinite entry.

The environment step that contains such an event and every later step of that sample are
*invalid*: their reward is NaN and their ``terminated`` flag False, so the cost of a sample still
alive there is NaN (MPPI's weights give it zero weight), never a silently different finite
number. Steps before it equal ``env.step``'s. A start state or warm-start with a NaN or infinite
entry makes the whole sample invalid. Detection errs only towards NaN: e.g. an Ant step whose
last substep reset is exact (its control cost reads the action), yet it is reported invalid.

The reference position of the first step is the one of the given state's own kinematics (what
``env.step`` uses right after ``reset``). Mid-episode, Gymnasium's stale position differs from
it by a sample-independent constant, which moves every sample's cost equally (the MPPI weights
do not change); pass ``start_x`` (see :meth:`MujocoModel.start_x`) to reproduce ``env.step``
exactly there too.

Termination: with ``terminate_when_unhealthy`` (Ant, Humanoid, Hopper, Walker2d) a sample whose
state becomes unhealthy after step ``k`` earns step ``k``'s reward (healthy reward 0) and
nothing afterwards: ``J = -sum_k alive_k r_k`` with ``alive_k`` = no termination before step
``k``. Simulation still runs to the end of the horizon (it is cheaper than compacting).

The warm-start of the constraint solver is not part of the full physics state; rollouts start
it from zero unless ``warmstart`` is given, which changes results only at the solver tolerance
(about 1e-12 with Newton; up to ~1e-7 with Humanoid's 50 PGS iterations).

Empty batches: ``B = 0`` or ``N = 0`` simulate nothing and return empty results of the right
shapes; ``H = 0`` returns no rewards and costs ``J = 0`` (plus ``terminal_cost`` of the start
states, NaN for an invalid start state).
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np
import torch

from ..._validation import check_int_at_least
from ..gym_env import gym_make
from .engine import RolloutEngine, RolloutInputs, _as_float64, trajectory_costs
from .rewards import SUPPORTED_ENVS, RewardTerms, terms_for

__all__ = ["MujocoModel"]


def _import_mujoco():
    """``(gymnasium, mujoco)``, or an ImportError that names the extra to install."""
    try:
        import gymnasium
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "torch_lpmppi.models.mujoco needs gymnasium and mujoco: pip install 'torch-lpmppi[gym]'"
        ) from exc
    return gymnasium, mujoco


class MujocoModel:
    """A Gymnasium MuJoCo ``*-v5`` environment as a batched trajectory model ``J = -sum rewards``.

    Parameters
    ----------
    env_id : str
        One of :data:`~torch_lpmppi.models.mujoco.rewards.SUPPORTED_ENVS` (any registered id
        whose entry point is exactly one of their environment classes works too).
    num_threads : int, optional
        Threads of the persistent ``mujoco.rollout`` pool (for the families that read derived
        fields: of the ``mujoco.batch`` pool and of the last-substep worker threads); default
        ``os.cpu_count()``. ``1`` runs everything on the calling thread.
    terminal_cost : callable, optional
        ``phi(final_states: (B, N, nstate) float64 tensor) -> (B, N)``, added to J.
    **env_kwargs
        Passed to ``gymnasium.make`` (e.g. ``ctrl_cost_weight=0.2``); the reward terms are read
        back from the created environment, so every kwarg the environment accepts is honoured.

    Attributes
    ----------
    env_id : str
    terms : RewardTerms
        The family's reward terms with the environment's weights and ranges.
    nu : int
        Action size.
    nstate : int
        Size of a full physics state (``mjSTATE_FULLPHYSICS``).
    dt : float
        ``env.dt = frame_skip * timestep``.
    frame_skip : int
    u_low, u_high : (nu,) ndarray
        The action box of ``env.action_space``.
    mj_model : mujoco.MjModel
        The compiled model the rollouts use (the internal environment's).
    engine : RolloutEngine
        The threaded simulation (:class:`~torch_lpmppi.models.mujoco.engine.RolloutEngine`);
        e.g. ``engine.run`` is the bare ``mujoco.rollout`` call, a floor for benchmarks.

    Notes
    -----
    A :class:`~torch_lpmppi.models.TrajectoryModel`: :meth:`rollout` returns the costs ``(B, N)``
    on ``U``'s device and in ``U``'s dtype (computed in float64, rounded once). A model is not
    safe to call from several Python threads at once (it owns its pools and scratch data); use
    one model per thread. :meth:`close` releases every thread it started.

    Examples
    --------
    >>> import torch
    >>> from torch_lpmppi.models import MujocoModel, TrajectoryModel
    >>> model = MujocoModel("HalfCheetah-v5", num_threads=1)
    >>> env = model.make_env()
    >>> _ = env.reset(seed=0)
    >>> state = model.get_state(env)[None]  # (B=1, nstate)
    >>> J = model.rollout(state, torch.zeros(1, 4, 10, model.nu))  # N=4 sequences, H=10 steps
    >>> J.shape, J.dtype, isinstance(model, TrajectoryModel)
    (torch.Size([1, 4]), torch.float32, True)
    >>> U = torch.zeros(1, 1, 10, model.nu, dtype=torch.float64)
    >>> U[0, 0, 3, 0] = float("nan")  # MuJoCo rejects it: the cost says so
    >>> torch.isnan(model.rollout(state, U)).item()
    True
    >>> model.close(); env.close()
    """

    def __init__(
        self,
        env_id: str,
        num_threads: int | None = None,
        terminal_cost: Callable | None = None,
        **env_kwargs,
    ):
        gym, mujoco = _import_mujoco()
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

        self._mujoco = mujoco
        if not isinstance(env_id, str):
            raise ValueError(f"env_id must be a Gymnasium id string, got {env_id!r}")
        if num_threads is None:
            num_threads = os.cpu_count() or 1
        num_threads = check_int_at_least("num_threads", num_threads, 1)
        if "frame_skip" in env_kwargs:
            check_int_at_least("frame_skip", env_kwargs["frame_skip"], 1)
        if terminal_cost is not None and not callable(terminal_cost):
            raise ValueError(
                "terminal_cost must be callable phi(final_states (B, N, nstate)) "
                f"-> (B, N), got {type(terminal_cost).__name__}"
            )
        try:
            env = gym_make(env_id, **env_kwargs)
        except gym.error.Error as exc:
            raise ValueError(
                f"env_id={env_id!r} is not a registered Gymnasium environment "
                f"({exc}); supported: {', '.join(SUPPORTED_ENVS)}"
            ) from exc
        except TypeError as exc:
            raise ValueError(
                f"env_kwargs={env_kwargs!r} are not accepted by {env_id!r}: {exc}"
            ) from exc
        try:
            if not isinstance(env.unwrapped, MujocoEnv):
                raise ValueError(
                    f"env_id={env_id!r} is not a MuJoCo environment; "
                    f"supported: {', '.join(SUPPORTED_ENVS)}"
                )
            self.terms: RewardTerms = terms_for(env)
        except ValueError:
            env.close()
            raise

        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.terminal_cost = terminal_cost
        self.num_threads = num_threads
        self._env = env
        u = env.unwrapped
        m = self.mj_model = u.model
        self.frame_skip = int(u.frame_skip)
        self.dt = float(u.dt)
        self.nu = int(m.nu)
        self.u_low = np.asarray(env.action_space.low, dtype=np.float64).copy()
        self.u_high = np.asarray(env.action_space.high, dtype=np.float64).copy()
        self.engine = RolloutEngine(m, num_threads)
        self._spec_state = self.engine.spec
        self.nstate = self.engine.nstate
        self._qpos0, self._qvel0 = self.engine.qpos0, self.engine.qvel0
        self._nq, self._nv = int(m.nq), int(m.nv)

    # -- environment helpers --------------------------------------------------------------
    def make_env(self, **kw):
        """A fresh environment of the model's id and kwargs.

        Parameters
        ----------
        **kw
            Extra ``gymnasium.make`` kwargs (e.g. ``render_mode``), over the model's ``env_kwargs``.

        Returns
        -------
        gymnasium.Env
            ``gym_make(env_id, **env_kwargs, **kw)``
            (see :func:`~torch_lpmppi.models.gym_env.gym_make`).
        """
        return gym_make(self.env_id, **{**self.env_kwargs, **kw})

    def get_state(self, env) -> np.ndarray:
        """Full physics state of a Gymnasium env instance.

        Returns
        -------
        (nstate,) float64 ndarray
            ``mjSTATE_FULLPHYSICS`` of ``env.unwrapped.data``.
        """
        u = env.unwrapped
        s = np.empty(self.nstate, dtype=np.float64)
        self._mujoco.mj_getState(u.model, u.data, s, self._spec_state)
        return s

    def set_state(self, env, state) -> None:
        """Write a full physics state into a Gymnasium env and run ``mj_forward``.

        Parameters
        ----------
        env : gymnasium.Env
        state : (nstate,) array
            ``mjSTATE_FULLPHYSICS`` (:meth:`get_state`).
        """
        u = env.unwrapped
        state = np.asarray(state, dtype=np.float64)
        self._mujoco.mj_setState(u.model, u.data, state, self._spec_state)
        self._mujoco.mj_forward(u.model, u.data)

    def get_warmstart(self, env) -> np.ndarray:
        """The constraint solver's warm-start of a Gymnasium env.

        Returns
        -------
        (nv,) float64 ndarray
            A copy of ``env.unwrapped.data.qacc_warmstart``.
        """
        return np.array(env.unwrapped.data.qacc_warmstart, dtype=np.float64)

    def start_x(self, env) -> float:
        """The position ``env.step`` will difference its next forward velocity from.

        Mid-episode this is Gymnasium's stale position (derived fields of the last ``mj_step``),
        which :meth:`step_rewards` cannot know from the state alone; pass it as ``start_x``.

        Returns
        -------
        float
            :meth:`RewardTerms.position <torch_lpmppi.models.mujoco.rewards.RewardTerms.position>`
            of ``env.unwrapped.data`` as it is now.
        """
        d = env.unwrapped.data
        return float(self.terms.position(d.qpos, {f: getattr(d, f) for f in self.terms.derived}))

    def close(self) -> None:
        """Stop every thread the model started and close the internal environment.

        Calling :meth:`rollout` or :meth:`step_rewards` afterwards raises ``RuntimeError``;
        closing twice is harmless.
        """
        self.engine.close()
        if self._env is not None:
            self._env.close()
            self._env = None

    def __del__(self):  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return (
            f"MujocoModel({self.env_id!r}, nu={self.nu}, dt={self.dt:g}, "
            f"frame_skip={self.frame_skip}, num_threads={self.num_threads})"
        )

    # -- input handling ------------------------------------------------------------------
    def _inputs(self, state, U, start_x, warmstart) -> tuple[RolloutInputs, np.ndarray]:
        """Validate and convert the inputs of :meth:`rollout` / :meth:`step_rewards`.

        Returns
        -------
        inputs : RolloutInputs
            :meth:`RolloutEngine.inputs <torch_lpmppi.models.mujoco.engine.RolloutEngine.inputs>`.
        x0 : (B,) ndarray
            Reference positions of the first step.
        """
        x = self.engine.inputs(state, U, self.nu, warmstart)
        b = x.U.shape[0]
        if start_x is not None:
            x0 = _as_float64(start_x).reshape(-1)
            if x0.shape != (b,):
                raise ValueError(f"start_x must have shape (B,) = ({b},), got {x0.shape}")
        else:
            x0 = self._positions_of_states(x.state)
        return x, x0

    def _positions_of_states(self, states: np.ndarray) -> np.ndarray:
        """Reference positions ``(B,)`` of states ``(B, nstate)``: their own kinematics (as after
        ``reset``)."""
        qpos = states[:, self._qpos0 : self._qpos0 + self._nq]
        derived = self.terms.derived
        if not derived:
            return self.terms.position(qpos, {})
        mj, m, d = self._mujoco, self.mj_model, self.engine.data
        fields = {f: np.empty((len(states), *getattr(d, f).shape)) for f in derived}
        for i, s in enumerate(states):
            mj.mj_setState(m, d, s, self._spec_state)
            mj.mj_kinematics(m, d)
            for f in derived:
                fields[f][i] = getattr(d, f)
        return self.terms.position(qpos, fields)

    # -- simulation ------------------------------------------------------------------------
    def _step_rewards_np(self, x: RolloutInputs, x0: np.ndarray):
        """Rewards ``(B, N, H)`` (NaN for invalid steps), termination flags ``(B, N, H)`` and
        end states ``(B, N, H, nstate)``."""
        u = x.U
        b, n, h, nu = u.shape
        if b * n * h == 0:
            empty = np.empty((b, n, h))
            return empty, np.zeros((b, n, h), dtype=bool), np.empty((b, n, h, self.nstate))
        actions = u.reshape(b * n, h, nu)
        sim = self.engine.simulate(
            x.state, actions, self.frame_skip, x.warmstart, derived=self.terms.derived
        )
        ends, derived = sim.ends, sim.derived
        qpos = ends[..., self._qpos0 : self._qpos0 + self._nq]
        qvel = ends[..., self._qvel0 : self._qvel0 + self._nv]
        pos = self.terms.position(qpos, derived)
        x_prev = np.concatenate([np.repeat(x0, n)[:, None], pos[:, :-1]], axis=1)
        reward, terminated = self.terms.step_rewards(
            x_prev, pos, self.dt, actions, qpos, qvel, derived
        )
        valid = self.engine.valid_steps(sim.real, x.bad, n)
        reward[~valid] = np.nan
        terminated &= valid
        ends = ends.reshape(b, n, h, self.nstate)
        return reward.reshape(b, n, h), terminated.reshape(b, n, h), ends

    # -- public API ------------------------------------------------------------------------
    @torch.no_grad()
    def step_rewards(self, state, U, start_x=None, warmstart=None):
        """Per-step Gymnasium rewards and termination flags of control sequences.

        Parameters
        ----------
        state : (B, nstate) or (nstate,) array or tensor
            Full physics states (:meth:`get_state`).
        U : (B, N, H, nu) tensor or array
            Actions as given to ``env.step`` (not clipped here: MuJoCo clamps the physics to
            ``ctrlrange`` and the control cost uses the action as given, like ``env.step``).
        start_x : (B,) array or tensor, optional
            The position the first forward velocity differences from (:meth:`start_x`);
            default: the state's own kinematics.
        warmstart : (B, nv) or (nv,) array or tensor, optional
            The constraint solver's ``qacc_warmstart`` (:meth:`get_warmstart`); default zero.
            It only matters at the solver's tolerance (Humanoid's 50 PGS iterations: ~1e-7).

        Returns
        -------
        rewards : (B, N, H) tensor on U's device, in U's dtype (float64 for a NumPy U)
            What ``env.step`` would return for each step if stepping continued after
            termination; NaN for invalid steps (module docstring, "Invalid samples").
        terminated : (B, N, H) bool tensor on U's device
            ``env.step``'s ``terminated`` flag of each step (False for invalid steps).

        Raises
        ------
        ValueError
            On shapes other than the above.
        RuntimeError
            After :meth:`close`.
        """
        x, x0 = self._inputs(state, U, start_x, warmstart)
        r, t, _ = self._step_rewards_np(x, x0)
        return self.engine.output(r, x), self.engine.output(t, x)

    @torch.no_grad()
    def rollout(self, state, U, start_x=None, warmstart=None) -> torch.Tensor:
        """Costs ``J = -sum_k alive_k r_k (+ terminal_cost)`` of control sequences.

        Parameters
        ----------
        state, U, start_x, warmstart
            As in :meth:`step_rewards`.

        Returns
        -------
        J : (B, N) tensor on U's device, in U's dtype (float64 for a NumPy U)
            ``alive_k`` is False after the first terminated step (that step's own reward still
            counts, as in an episode). NaN for a sample with an invalid step while alive.
            Computed in float64 and converted once.
        """
        x, x0 = self._inputs(state, U, start_x, warmstart)
        b, n, h, _ = x.U.shape
        r, t, ends = self._step_rewards_np(x, x0)
        J = trajectory_costs(r, t)
        if h == 0:
            J = np.where(x.bad[:, None], np.nan, J)
        J = torch.from_numpy(J)
        if self.terminal_cost is not None and b * n > 0:
            final = ends[:, :, -1] if h > 0 else np.repeat(x.state[:, None], n, axis=1)
            phi = self.terminal_cost(torch.from_numpy(np.ascontiguousarray(final)))
            phi = torch.as_tensor(phi, dtype=torch.float64)
            if phi.shape != J.shape:
                raise ValueError(
                    f"terminal_cost must return shape (B, N) = {tuple(J.shape)}, "
                    f"got {tuple(phi.shape)}"
                )
            J = J + phi.cpu()
        return self.engine.output(J.numpy(), x)

    __call__ = rollout
