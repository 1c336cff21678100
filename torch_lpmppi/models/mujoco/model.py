"""Gymnasium MuJoCo environments as an exact trajectory model for MPPI (cost = minus the reward).

:class:`MujocoModel` rolls out ``B x N`` control sequences of ``H`` environment steps from full
MuJoCo physics states and recomputes the Gymnasium ``*-v5`` reward of every step from the
simulated trajectory with the family's :mod:`~torch_lpmppi.models.mujoco.rewards` terms, so that
the per-step rewards and termination flags equal what ``env.step`` returns for the same actions
(the tests check this to a relative error of 1e-6 for every family in
:data:`~torch_lpmppi.models.mujoco.rewards.SUPPORTED_ENVS`).

How the trajectory is simulated
-------------------------------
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
state. The model does not imitate MuJoCo's reset; it detects:

* a stopped ``mujoco.rollout`` simulation by a record whose time did not advance;
* a warning in the ``Batch`` substeps by the batch's per-simulation warning counters (zeroed
  before each call);
* a reset in the last substep by the zeroed ``ctrl`` of the new state.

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
from .rewards import SUPPORTED_ENVS, RewardTerms, terms_for

__all__ = ["MujocoModel"]


def _import_mujoco():
    """``(gymnasium, mujoco, mujoco.rollout)``, or an ImportError that names the extra to install."""
    try:
        import gymnasium
        import mujoco
        from mujoco import rollout as mj_rollout
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "torch_lpmppi.models.mujoco needs gymnasium and mujoco: pip install 'torch-lpmppi[gym]'"
        ) from exc
    return gymnasium, mujoco, mj_rollout


def _component_index(m, within: int, want: int, mujoco) -> np.ndarray:
    """Indices of the state components ``want`` inside a state vector of spec ``within``.

    Returns
    -------
    (mj_stateSize(m, want),) intp ndarray
    """
    idx, offset = [], 0
    for bit in range(int(mujoco.mjtState.mjNSTATE)):
        flag = 1 << bit
        if not within & flag:
            continue
        size = int(mujoco.mj_stateSize(m, flag))
        if want & flag:
            idx.extend(range(offset, offset + size))
        offset += size
    if offset != mujoco.mj_stateSize(m, within):  # pragma: no cover - guards the layout assumption
        raise RuntimeError("unexpected MuJoCo state layout")
    return np.asarray(idx, dtype=np.intp)


def _as_float64(x) -> np.ndarray:
    """A float64 NumPy array (on the CPU) of an array-like or tensor."""
    if torch.is_tensor(x):
        return x.detach().to("cpu", torch.float64).numpy()
    return np.asarray(x, dtype=np.float64)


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

    Notes
    -----
    A model is not safe to call from several Python threads at once (it owns its pools and
    scratch data); use one model per thread. :meth:`close` releases every thread it started.
    """

    def __init__(self, env_id: str, num_threads: int | None = None, terminal_cost: Callable | None = None, **env_kwargs):
        gym, mujoco, mj_rollout = _import_mujoco()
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
            raise ValueError(f"terminal_cost must be callable phi(final_states (B, N, nstate)) -> (B, N), got {type(terminal_cost).__name__}")
        try:
            env = gym_make(env_id, **env_kwargs)
        except gym.error.Error as exc:
            raise ValueError(f"env_id={env_id!r} is not a registered Gymnasium environment ({exc}); supported: {', '.join(SUPPORTED_ENVS)}") from exc
        except TypeError as exc:
            raise ValueError(f"env_kwargs={env_kwargs!r} are not accepted by {env_id!r}: {exc}") from exc
        try:
            if not isinstance(env.unwrapped, MujocoEnv):
                raise ValueError(f"env_id={env_id!r} is not a MuJoCo environment; supported: {', '.join(SUPPORTED_ENVS)}")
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
        self._spec_state = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = int(mujoco.mj_stateSize(m, self._spec_state))
        self._qpos0 = int(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME))  # time is component 0
        self._qvel0 = self._qpos0 + m.nq
        self._nq, self._nv = int(m.nq), int(m.nv)

        self._pool = mj_rollout.Rollout(nthread=0 if num_threads == 1 else num_threads)
        self._datas = [mujoco.MjData(m) for _ in range(num_threads)]
        self._data = mujoco.MjData(m)  # the calling thread's scratch data (start-state kinematics, Batch rows)
        self._default_state = np.empty(self.nstate)  # stands in for invalid start states (never reported)
        mujoco.mj_getState(m, self._data, self._default_state, self._spec_state)
        self._batch = None  # mujoco.batch.Batch for the derived-field families, made on first use
        self._threads = None  # ThreadPoolExecutor for their last substeps, made on first use
        self._views = [[getattr(d, f) for f in self.terms.derived] for d in self._datas]  # live views, made once
        integ = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self._full_in_integ = _component_index(m, integ, int(self._spec_state), mujoco)
        self._ctrl_in_integ = _component_index(m, integ, int(mujoco.mjtState.mjSTATE_CTRL), mujoco)
        self._closed = False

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
            ``gym_make(env_id, **env_kwargs, **kw)`` (see :func:`~torch_lpmppi.models.gym_env.gym_make`).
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
        self._mujoco.mj_setState(u.model, u.data, np.asarray(state, dtype=np.float64), self._spec_state)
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
        self._closed = True
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        if self._threads is not None:
            self._threads.shutdown(wait=True)
            self._threads = None
        self._batch = None  # its threads stop when it is freed
        if self._env is not None:
            self._env.close()
            self._env = None

    def __del__(self):  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"MujocoModel({self.env_id!r}, nu={self.nu}, dt={self.dt:g}, frame_skip={self.frame_skip}, num_threads={self.num_threads})"

    # -- input handling ------------------------------------------------------------------
    def _inputs(self, state, U, start_x, warmstart):
        """Validate and convert the inputs of :meth:`rollout` / :meth:`step_rewards`.

        Returns
        -------
        s0 : (B, nstate) ndarray
        u : (B, N, H, nu) ndarray
        x0 : (B,) ndarray
            Reference positions of the first step.
        warm : (B, nv) ndarray or None
        bad : (B,) bool ndarray
            Start states (or warm-starts) with a NaN or infinite entry.
        device : torch.device
            U's device (the outputs go there).
        """
        if self._closed:
            raise RuntimeError("MujocoModel was closed")
        device = U.device if torch.is_tensor(U) else torch.device("cpu")
        u = _as_float64(U)
        if u.ndim != 4 or u.shape[-1] != self.nu:
            raise ValueError(f"U must have shape (B, N, H, nu) with nu={self.nu}, got {tuple(u.shape)}")
        b = u.shape[0]
        s = _as_float64(state)
        if s.ndim == 1:
            s = s[None]
        if s.shape != (b, self.nstate):
            raise ValueError(f"state must have shape (B, nstate) = ({b}, {self.nstate}), got {tuple(s.shape)}")
        bad = ~np.isfinite(s).all(axis=1)
        warm = None
        if warmstart is not None:
            warm = _as_float64(warmstart)
            warm = warm.reshape(1, -1) if warm.ndim == 1 else warm
            if warm.shape != (b, self._nv):
                raise ValueError(f"warmstart must have shape (B, nv) = ({b}, {self._nv}), got {warm.shape}")
            bad |= ~np.isfinite(warm).all(axis=1)
        if bad.any():  # simulate a harmless stand-in: the sample is reported invalid anyway
            s = np.where(bad[:, None], self._default_state, s)
            if warm is not None:
                warm = np.where(bad[:, None], 0.0, warm)
        if start_x is not None:
            x0 = _as_float64(start_x).reshape(-1)
            if x0.shape != (b,):
                raise ValueError(f"start_x must have shape (B,) = ({b},), got {x0.shape}")
        else:
            x0 = self._positions_of_states(s)
        return s, u, x0, warm, bad, device

    def _positions_of_states(self, states: np.ndarray) -> np.ndarray:
        """Reference positions ``(B,)`` of states ``(B, nstate)`` from their own kinematics, as after ``reset``."""
        qpos = states[:, self._qpos0 : self._qpos0 + self._nq]
        derived = self.terms.derived
        if not derived:
            return self.terms.position(qpos, {})
        mj, m, d = self._mujoco, self.mj_model, self._data
        fields = {f: np.empty((len(states), *getattr(d, f).shape)) for f in derived}
        for i, s in enumerate(states):
            mj.mj_setState(m, d, s, self._spec_state)
            mj.mj_kinematics(m, d)
            for f in derived:
                fields[f][i] = getattr(d, f)
        return self.terms.position(qpos, fields)

    # -- simulation ------------------------------------------------------------------------
    def _simulate(self, s0: np.ndarray, u: np.ndarray, warm0: np.ndarray | None):
        """Simulate the ``M = B * N`` control sequences.

        Parameters
        ----------
        s0 : (B, nstate) ndarray
        u : (B, N, H, nu) ndarray
        warm0 : (B, nv) ndarray or None

        Returns
        -------
        ends : (M, H, nstate) ndarray
            State after each environment step.
        derived : dict from str to (M, H, nbody, 3 or 6) ndarray
            The family's derived fields as each step's last ``mj_step`` left them (empty dict
            for families without).
        real : (M, H) bool ndarray
            False for a step in which MuJoCo stopped or reset the simulation (module docstring,
            "Invalid samples").
        """
        if self.terms.derived:
            return self._simulate_split(s0, u, warm0)
        b, n, h, nu = u.shape
        m_rows, fs = b * n, self.frame_skip
        start = np.ascontiguousarray(np.repeat(s0, n, axis=0))
        control = np.ascontiguousarray(np.repeat(u.reshape(m_rows, h, nu), fs, axis=1))
        states = np.empty((m_rows, h * fs, self.nstate))
        warm = None if warm0 is None else np.ascontiguousarray(np.repeat(warm0, n, axis=0))
        self._pool.rollout(
            [self.mj_model] * m_rows, self._datas, start, control,
            control_spec=self._mujoco.mjtState.mjSTATE_CTRL.value, skip_checks=True, nstep=h * fs,
            initial_warmstart=warm, state=states,
        )
        times = states[:, :, 0]
        advanced = times != np.concatenate([start[:, :1], times[:, :-1]], axis=1)  # (M, H * fs)
        return states[:, fs - 1 :: fs], {}, advanced.reshape(m_rows, h, fs).all(axis=-1)

    def _simulate_split(self, s0: np.ndarray, u: np.ndarray, warm0: np.ndarray | None):
        """:meth:`_simulate` for families that read derived fields: per environment step,
        ``frame_skip - 1`` substeps on the threaded ``mujoco.batch`` pool, then the last substep
        on an ``MjData`` whose derived fields (RK4 stage X3 of that substep) are read exactly as
        Gymnasium reads them."""
        b, n, h, nu = u.shape
        m_rows, fs = b * n, self.frame_skip
        mj, m, d = self._mujoco, self.mj_model, self._data
        integ = mj.mjtState.mjSTATE_INTEGRATION
        ctrl = u.reshape(m_rows, h, nu)
        batch = self._batch_for(m_rows)
        rows = batch.state  # live (M, n_integration) view
        first = np.empty((b, rows.shape[1]))
        for j in range(b):
            mj.mj_resetData(m, d)
            mj.mj_setState(m, d, s0[j], self._spec_state)
            if warm0 is not None:
                d.qacc_warmstart[:] = warm0[j]
            mj.mj_getState(m, d, first[j], integ)
        rows[:] = np.repeat(first, n, axis=0)
        ends = np.empty((m_rows, h, self.nstate))
        by_step = {f: np.empty((h, m_rows, *getattr(d, f).shape)) for f in self.terms.derived}  # (H, M, ...)
        outs = list(by_step.values())
        real = np.ones((m_rows, h), dtype=bool)
        warnings = batch.warning  # live (M, mjNWARNING, 2) counters (lastinfo, number)

        def last_substep(k: int, lo: int, hi: int, c: int) -> None:
            # mj_step releases the GIL, so the worker threads run this loop in parallel
            d = self._datas[c]
            pairs = list(zip([out[k] for out in outs], self._views[c]))  # (M, ...) destination, live source
            for i in range(lo, hi):
                row = rows[i]
                mj.mj_setState(m, d, row, integ)  # includes ctrl = U[:, k]
                mj.mj_step(m, d)
                mj.mj_rnePostConstraint(m, d)
                mj.mj_getState(m, d, row, integ)
                for dst, src in pairs:
                    dst[i] = src

        nchunk = min(self.num_threads, m_rows)
        bounds = np.linspace(0, m_rows, nchunk + 1).astype(int)
        for k in range(h):
            if fs > 1:
                warnings[:] = 0  # so that any warning is a rise, which stops the simulation
                batch.rollout(fs - 1, control=np.repeat(ctrl[:, k, None], fs - 1, axis=1), record=())
                real[:, k] = ~warnings[:, :, 1].any(axis=1)
            rows[:, self._ctrl_in_integ] = ctrl[:, k]
            if nchunk == 1:
                last_substep(k, 0, m_rows, 0)
            else:
                futures = [self._executor().submit(last_substep, k, bounds[c], bounds[c + 1], c) for c in range(nchunk)]
                for f in futures:
                    f.result()
            # MuJoCo's reset zeroes ctrl (and a NaN control is unequal to itself): env.step's
            # reward of this step may then differ (Humanoid's control cost reads data.ctrl)
            real[:, k] &= (rows[:, self._ctrl_in_integ] == ctrl[:, k]).all(axis=1)
            ends[:, k] = rows[:, self._full_in_integ]
        return ends, {f: np.swapaxes(a, 0, 1) for f, a in by_step.items()}, real

    def _executor(self):
        """The thread pool of the last substeps (``num_threads`` workers), made on first use."""
        if self._threads is None:
            from concurrent.futures import ThreadPoolExecutor

            self._threads = ThreadPoolExecutor(max_workers=self.num_threads, thread_name_prefix="lpmppi-mujoco")
        return self._threads

    def _batch_for(self, nsim: int):
        """The cached ``mujoco.batch.Batch`` of ``nsim`` simulations (rebuilt when nsim changes)."""
        if self._batch is None or self._batch.nsim != nsim:
            try:
                from mujoco import batch as mj_batch
            except ImportError as exc:  # pragma: no cover - depends on the installation
                raise ImportError(
                    f"{self.env_id} needs mujoco.batch (MuJoCo >= 4.0) to carry the solver warm-start "
                    f"exactly; installed: mujoco {getattr(self._mujoco, '__version__', '?')}"
                ) from exc

            self._batch = None  # free the old pool's threads before starting the new one
            self._batch = mj_batch.Batch(self.mj_model, nsim=nsim, nthread=self.num_threads)
        return self._batch

    def _step_rewards_np(self, s0, u, x0, warm, bad):
        """Rewards ``(B, N, H)``, termination flags ``(B, N, H)`` and end states ``(B, N, H, nstate)``."""
        b, n, h, nu = u.shape
        if b * n * h == 0:
            return np.empty((b, n, h)), np.zeros((b, n, h), dtype=bool), np.empty((b, n, h, self.nstate))
        ends, derived, real = self._simulate(s0, u, warm)
        qpos = ends[..., self._qpos0 : self._qpos0 + self._nq]
        qvel = ends[..., self._qvel0 : self._qvel0 + self._nv]
        x = self.terms.position(qpos, derived)
        x_prev = np.concatenate([np.repeat(x0, n)[:, None], x[:, :-1]], axis=1)
        reward, terminated = self.terms.step_rewards(x_prev, x, self.dt, u.reshape(b * n, h, nu), qpos, qvel, derived)
        valid = np.logical_and.accumulate(real, axis=1) & ~np.repeat(bad, n)[:, None]
        reward[~valid] = np.nan
        terminated &= valid
        return reward.reshape(b, n, h), terminated.reshape(b, n, h), ends.reshape(b, n, h, self.nstate)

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
        rewards : (B, N, H) float64 tensor on U's device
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
        s0, u, x0, warm, bad, device = self._inputs(state, U, start_x, warmstart)
        r, t, _ = self._step_rewards_np(s0, u, x0, warm, bad)
        return torch.from_numpy(r).to(device), torch.from_numpy(t).to(device)

    @torch.no_grad()
    def rollout(self, state, U, start_x=None, warmstart=None) -> torch.Tensor:
        """Costs ``J = -sum_k alive_k r_k (+ terminal_cost)`` of control sequences.

        Parameters
        ----------
        state, U, start_x, warmstart
            As in :meth:`step_rewards`.

        Returns
        -------
        J : (B, N) float64 tensor on U's device
            ``alive_k`` is False after the first terminated step (that step's own reward still
            counts, as in an episode). NaN for a sample with an invalid step while alive.
        """
        s0, u, x0, warm, bad, device = self._inputs(state, U, start_x, warmstart)
        b, n, h, _ = u.shape
        r, t, ends = self._step_rewards_np(s0, u, x0, warm, bad)
        done_before = np.concatenate([np.zeros_like(t[..., :1]), np.cumsum(t, axis=-1)[..., :-1] > 0], axis=-1)
        J = -np.where(done_before, 0.0, r).sum(-1)
        if h == 0:
            J = np.where(bad[:, None], np.nan, J)
        J = torch.from_numpy(J)
        if self.terminal_cost is not None and b * n > 0:
            final = ends[:, :, -1] if h > 0 else np.repeat(s0[:, None], n, axis=1)
            phi = self.terminal_cost(torch.from_numpy(np.ascontiguousarray(final)))
            phi = torch.as_tensor(phi, dtype=torch.float64)
            if phi.shape != J.shape:
                raise ValueError(f"terminal_cost must return shape (B, N) = {tuple(J.shape)}, got {tuple(phi.shape)}")
            J = J + phi.cpu()
        return J.to(device)

    __call__ = rollout
