"""Gymnasium MuJoCo environments as an exact trajectory model for MPPI (cost = minus the reward).

:class:`MujocoModel` rolls out ``B x N`` control sequences of ``H`` environment steps from full
MuJoCo physics states with ``mujoco.rollout`` (a persistent pool of C threads), and recomputes
the Gymnasium ``*-v5`` reward of every step from the simulated trajectory, so that the per-step
rewards and termination flags equal what ``env.step`` returns for the same actions (the tests
check this to a relative error of 1e-6 for Ant, Humanoid, HalfCheetah, Hopper, Walker2d and
Swimmer).

How each reward term is reproduced
----------------------------------
``env.step(a)`` sets ``data.ctrl = a`` (Gymnasium does not clip; MuJoCo clamps the control to
``ctrlrange`` inside the physics because these models are ``ctrllimited``), calls
``mj_step`` ``frame_skip`` times and then ``mj_rnePostConstraint``, and reads:

* ``qpos``/``qvel`` of the new state: the forward progress of HalfCheetah, Hopper, Walker2d and
  Swimmer (``qpos[0]``) and every health check. These come straight from the rollout states.
* ``data.body(main_body).xpos`` (Ant) or the mass-weighted centre of mass of ``xipos``
  (Humanoid), and ``data.cfrc_ext`` (the contact costs of Ant and Humanoid). After ``mj_step``
  these *derived* quantities are not those of the new state: with the RK4 integrator of these
  models they belong to the last Runge-Kutta stage ``X3 = X0 + h F2`` of the last substep
  (with Euler they would belong to the state before the last substep), and no sensor can
  report them (sensors are evaluated at X0 only). ``mujoco.rollout`` returns states only, so for
  these two environments each environment step is simulated as ``frame_skip - 1`` substeps on
  the threaded pool of ``mujoco.batch.Batch`` (MuJoCo >= 4; its rows are whole
  ``mjSTATE_INTEGRATION`` states, so the solver warm-start carries over exactly as inside
  ``env.step``) followed by the last substep, stepped with ``mj_step`` +
  ``mj_rnePostConstraint`` on an ``MjData`` whose derived fields are then read exactly as
  Gymnasium reads them. No substep is simulated twice. The other four environments run the
  whole horizon in one ``mujoco.rollout`` call.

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
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

__all__ = ["MujocoModel", "SUPPORTED_ENVS", "gym_make"]

SUPPORTED_ENVS = ("Ant-v5", "Humanoid-v5", "HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Swimmer-v5")


def _import_mujoco():
    try:
        import gymnasium
        import mujoco
        from mujoco import rollout as mj_rollout
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "torch_lpmppi.models.mujoco needs gymnasium and mujoco: pip install 'torch-lpmppi[gym]'"
        ) from exc
    return gymnasium, mujoco, mj_rollout


#: MuJoCo compiler warnings that Gymnasium's own model files raise with MuJoCo >= 4 and that a
#: user can do nothing about; they are dropped instead of printed at every ``gymnasium.make``.
_UPSTREAM_COMPILER_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)


def _forward_mujoco_warning(message: str) -> None:
    """MuJoCo warning handler used while Gymnasium compiles a model (see :func:`gym_make`)."""
    if not any(message.startswith(w) for w in _UPSTREAM_COMPILER_WARNINGS):
        import warnings

        warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)


def gym_make(env_id: str, **kwargs):
    """``gymnasium.make(env_id, **kwargs)`` without the upstream MuJoCo deprecation noise.

    With MuJoCo >= 4, compiling Gymnasium's ``half_cheetah.xml`` prints a ``settotalmass``
    deprecation warning (and writes ``MUJOCO_LOG.TXT``) each time an environment is made. While
    the environment is made, MuJoCo's warnings go through a handler that drops that message and
    turns every other one into a Python ``RuntimeWarning``; the previous handler is restored.
    """
    import gymnasium as gym

    try:
        import mujoco
    except ImportError:  # not a MuJoCo environment then; gymnasium says so if it is one
        return gym.make(env_id, **kwargs)
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_forward_mujoco_warning)
    try:
        return gym.make(env_id, **kwargs)
    finally:
        mujoco.set_mju_user_warning(previous)


@dataclass(frozen=True)
class _RewardSpec:
    """The reward terms of one Gymnasium v5 environment family, read from the env instance."""

    family: str  # "ant" | "humanoid" | "half_cheetah" | "hopper" | "walker2d" | "swimmer"
    forward_reward_weight: float
    ctrl_cost_weight: float
    healthy_reward: float = 0.0
    terminate_when_unhealthy: bool = False
    healthy_z_range: tuple = (-np.inf, np.inf)
    healthy_angle_range: tuple = (-np.inf, np.inf)
    healthy_state_range: tuple = (-np.inf, np.inf)
    contact_cost_weight: float = 0.0
    contact_force_range: tuple = (-np.inf, np.inf)  # Ant: per-component clip of cfrc_ext
    contact_cost_range: tuple = (-np.inf, np.inf)  # Humanoid: clip of the total contact cost
    main_body: int = 1  # Ant: body id whose xpos gives the forward velocity

    @property
    def uses_derived(self) -> bool:
        """Whether the reward reads derived fields (xpos/xipos/cfrc_ext) after mj_step."""
        return self.family in ("ant", "humanoid")

    @property
    def has_health(self) -> bool:
        return self.family in ("ant", "humanoid", "hopper", "walker2d")


def _reward_spec(env, mujoco) -> _RewardSpec:
    from gymnasium.envs.mujoco import ant_v5, half_cheetah_v5, hopper_v5, humanoid_v5, swimmer_v5, walker2d_v5

    u = env.unwrapped
    known = (ant_v5.AntEnv, humanoid_v5.HumanoidEnv, half_cheetah_v5.HalfCheetahEnv, swimmer_v5.SwimmerEnv,
             hopper_v5.HopperEnv, walker2d_v5.Walker2dEnv)
    if not isinstance(u, known):
        raise ValueError(
            f"env {type(u).__name__} is a MuJoCo environment without a reward model here; supported: "
            f"{', '.join(SUPPORTED_ENVS)} (or their entry points with other kwargs)"
        )
    common = dict(forward_reward_weight=float(u._forward_reward_weight), ctrl_cost_weight=float(u._ctrl_cost_weight))
    if isinstance(u, ant_v5.AntEnv):
        return _RewardSpec(
            "ant", **common, healthy_reward=float(u._healthy_reward),
            terminate_when_unhealthy=bool(u._terminate_when_unhealthy),
            healthy_z_range=tuple(map(float, u._healthy_z_range)),
            contact_cost_weight=float(u._contact_cost_weight),
            contact_force_range=tuple(map(float, u._contact_force_range)),
            main_body=int(u.model.body(u._main_body).id),
        )
    if isinstance(u, humanoid_v5.HumanoidEnv):
        return _RewardSpec(
            "humanoid", **common, healthy_reward=float(u._healthy_reward),
            terminate_when_unhealthy=bool(u._terminate_when_unhealthy),
            healthy_z_range=tuple(map(float, u._healthy_z_range)),
            contact_cost_weight=float(u._contact_cost_weight),
            contact_cost_range=tuple(map(float, u._contact_cost_range)),
        )
    if isinstance(u, half_cheetah_v5.HalfCheetahEnv):
        return _RewardSpec("half_cheetah", **common)
    if isinstance(u, swimmer_v5.SwimmerEnv):
        return _RewardSpec("swimmer", **common)
    if isinstance(u, hopper_v5.HopperEnv):
        return _RewardSpec(
            "hopper", **common, healthy_reward=float(u._healthy_reward),
            terminate_when_unhealthy=bool(u._terminate_when_unhealthy),
            healthy_z_range=tuple(map(float, u._healthy_z_range)),
            healthy_angle_range=tuple(map(float, u._healthy_angle_range)),
            healthy_state_range=tuple(map(float, u._healthy_state_range)),
        )
    if isinstance(u, walker2d_v5.Walker2dEnv):
        return _RewardSpec(
            "walker2d", **common, healthy_reward=float(u._healthy_reward),
            terminate_when_unhealthy=bool(u._terminate_when_unhealthy),
            healthy_z_range=tuple(map(float, u._healthy_z_range)),
            healthy_angle_range=tuple(map(float, u._healthy_angle_range)),
        )
    raise AssertionError("unreachable")  # pragma: no cover


def _component_index(m, within: int, want: int, mujoco) -> np.ndarray:
    """Indices of the state components ``want`` inside a state vector of spec ``within``."""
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


class MujocoModel:
    """A Gymnasium MuJoCo ``*-v5`` environment as a batched trajectory model ``J = -sum rewards``.

    Parameters
    ----------
    env_id : str
        One of :data:`SUPPORTED_ENVS` (any registered id whose entry point is one of their
        environment classes works too).
    num_threads : int, optional
        Threads of the persistent ``mujoco.rollout`` pool (for Ant and Humanoid: of the
        ``mujoco.batch`` pool and of the last-substep worker threads); default ``os.cpu_count()``.
        ``1`` runs everything on the calling thread.
    terminal_cost : callable, optional
        ``phi(final_states: torch (B, N, nstate) float64) -> (B, N)``, added to J.
    **env_kwargs
        Passed to ``gymnasium.make`` (e.g. ``ctrl_cost_weight=0.2``); the reward terms are read
        back from the created environment, so every kwarg the environment accepts is honoured.

    Attributes
    ----------
    env_id, nu, nstate, dt (= env.dt), frame_skip, u_low (nu,), u_high (nu,) : the action box.
    spec : the reward terms read from the environment instance (weights, ranges, main body).
    mj_model : the compiled ``MjModel`` the rollouts use (the internal environment's).

    A model is not safe to call from several Python threads at once (it owns its pools and
    scratch data); use one model per thread.
    """

    def __init__(self, env_id: str, num_threads: int | None = None, terminal_cost: Callable | None = None, **env_kwargs):
        gym, mujoco, mj_rollout = _import_mujoco()
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

        self._mujoco = mujoco
        if not isinstance(env_id, str):
            raise ValueError(f"env_id must be a Gymnasium id string, got {env_id!r}")
        try:
            env = gym_make(env_id, **env_kwargs)
        except gym.error.Error as exc:
            raise ValueError(f"env_id={env_id!r} is not a registered Gymnasium environment ({exc}); supported: {', '.join(SUPPORTED_ENVS)}") from exc
        except TypeError as exc:
            raise ValueError(f"env_kwargs={env_kwargs!r} are not accepted by {env_id!r}: {exc}") from exc
        if not isinstance(env.unwrapped, MujocoEnv):
            env.close()
            raise ValueError(f"env_id={env_id!r} is not a MuJoCo environment; supported: {', '.join(SUPPORTED_ENVS)}")
        try:
            self.spec = _reward_spec(env, mujoco)
        except ValueError:
            env.close()
            raise
        if num_threads is None:
            num_threads = os.cpu_count() or 1
        if isinstance(num_threads, bool) or not float(num_threads).is_integer() or int(num_threads) < 1:
            raise ValueError(f"num_threads must be an integer >= 1, got {num_threads!r}")
        if terminal_cost is not None and not callable(terminal_cost):
            raise ValueError(f"terminal_cost must be callable phi(final_states (B, N, nstate)) -> (B, N), got {type(terminal_cost).__name__}")

        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs)
        self.terminal_cost = terminal_cost
        self.num_threads = int(num_threads)
        self._env = env
        u = env.unwrapped
        self.mj_model = u.model
        self.frame_skip = int(u.frame_skip)
        self.dt = float(u.dt)
        self.nu = int(u.model.nu)
        self.u_low = np.asarray(env.action_space.low, dtype=np.float64).copy()
        self.u_high = np.asarray(env.action_space.high, dtype=np.float64).copy()
        self._spec_state = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = int(mujoco.mj_stateSize(u.model, self._spec_state))
        m = u.model
        self._qpos0 = int(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME))
        self._qvel0 = self._qpos0 + m.nq
        self._nq, self._nv = int(m.nq), int(m.nv)
        self._body_mass = np.asarray(m.body_mass, dtype=np.float64).copy()

        pool_threads = 0 if self.num_threads == 1 else self.num_threads
        self._pool = mj_rollout.Rollout(nthread=pool_threads)
        self._datas = [mujoco.MjData(m) for _ in range(max(1, self.num_threads))]
        self._data = mujoco.MjData(m)  # the calling thread's scratch data (start-state kinematics, Batch rows)
        self._batch = None  # mujoco.batch.Batch for Ant/Humanoid, made on first use
        self._threads = None  # ThreadPoolExecutor for their last substeps, made on first use
        self._views = [(d.cfrc_ext, d.xpos, d.xipos) for d in self._datas]  # live views, made once
        integ = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self._full_in_integ = _component_index(m, integ, int(self._spec_state), mujoco)
        self._ctrl_in_integ = _component_index(m, integ, int(mujoco.mjtState.mjSTATE_CTRL), mujoco)

    # -- environment helpers --------------------------------------------------------------
    def make_env(self, **kw):
        """A fresh ``gymnasium.make(env_id, **env_kwargs, **kw)`` environment (see :func:`gym_make`)."""
        return gym_make(self.env_id, **{**self.env_kwargs, **kw})

    def get_state(self, env) -> np.ndarray:
        """Full physics state ``(nstate,)`` (``mjSTATE_FULLPHYSICS``) of a Gymnasium env instance."""
        u = env.unwrapped
        s = np.empty(self.nstate, dtype=np.float64)
        self._mujoco.mj_getState(u.model, u.data, s, self._spec_state)
        return s

    def set_state(self, env, state) -> None:
        """Write a full physics state ``(nstate,)`` into a Gymnasium env and run ``mj_forward``."""
        u = env.unwrapped
        self._mujoco.mj_setState(u.model, u.data, np.asarray(state, dtype=np.float64), self._spec_state)
        self._mujoco.mj_forward(u.model, u.data)

    def get_warmstart(self, env) -> np.ndarray:
        """The constraint solver's warm-start ``qacc_warmstart (nv,)`` of a Gymnasium env."""
        return np.array(env.unwrapped.data.qacc_warmstart, dtype=np.float64)

    def start_x(self, env) -> float:
        """The position ``env.step`` will difference its first forward velocity from (stale or not)."""
        d = env.unwrapped.data
        if self.spec.family == "ant":
            return float(d.xpos[self.spec.main_body, 0])
        if self.spec.family == "humanoid":
            return float(np.einsum("b,bj->j", self._body_mass, d.xipos)[0] / self._body_mass.sum())
        return float(d.qpos[0])

    def close(self) -> None:
        """Shut the thread pool down and close the internal environment."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        if self._threads is not None:
            self._threads.shutdown(wait=True)
            self._threads = None
        self._batch = None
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
    def _inputs(self, state, U, start_x, warmstart=None):
        if torch.is_tensor(U):
            device = U.device
            u = U.detach().to("cpu", torch.float64).numpy()
        else:
            device = torch.device("cpu")
            u = np.asarray(U, dtype=np.float64)
        if u.ndim != 4 or u.shape[-1] != self.nu:
            raise ValueError(f"U must have shape (B, N, H, nu) with nu={self.nu}, got {tuple(u.shape)}")
        b, n, h, _ = u.shape
        s = state.detach().to("cpu", torch.float64).numpy() if torch.is_tensor(state) else np.asarray(state, dtype=np.float64)
        if s.ndim == 1:
            s = s[None]
        if s.shape != (b, self.nstate):
            raise ValueError(f"state must have shape (B, nstate) = ({b}, {self.nstate}), got {tuple(s.shape)}")
        if start_x is not None:
            x0 = np.asarray(start_x.detach().cpu() if torch.is_tensor(start_x) else start_x, dtype=np.float64).reshape(-1)
            if x0.shape != (b,):
                raise ValueError(f"start_x must have shape (B,) = ({b},), got {x0.shape}")
        else:
            x0 = self._positions_of_states(s)
        warm = None
        if warmstart is not None:
            warm = np.asarray(warmstart.detach().cpu() if torch.is_tensor(warmstart) else warmstart, dtype=np.float64)
            warm = warm.reshape(1, -1) if warm.ndim == 1 else warm
            if warm.shape != (b, self._nv):
                raise ValueError(f"warmstart must have shape (B, nv) = ({b}, {self._nv}), got {warm.shape}")
        return s, u, x0, warm, device

    def _positions_of_states(self, states: np.ndarray) -> np.ndarray:
        """Reference x of states (B, nstate) from their own kinematics, as after ``reset``."""
        if not self.spec.uses_derived:
            return states[:, self._qpos0].copy()
        mj, m, d = self._mujoco, self.mj_model, self._data
        out = np.empty(states.shape[0])
        for i, s in enumerate(states):
            mj.mj_setState(m, d, s, self._spec_state)
            mj.mj_kinematics(m, d)
            out[i] = self._x_of_data(d)
        return out

    def _x_of_data(self, d) -> float:
        if self.spec.family == "ant":
            return d.xpos[self.spec.main_body, 0]
        return np.einsum("b,bj->j", self._body_mass, d.xipos)[0] / self._body_mass.sum()

    # -- simulation ------------------------------------------------------------------------
    def _run(self, models, start, warm, control, states) -> None:
        """One threaded ``mujoco.rollout`` call on preallocated C-contiguous float64 arrays."""
        if self._pool is None:
            raise RuntimeError("MujocoModel was closed")
        self._pool.rollout(
            models, self._datas, start, control, control_spec=self._mujoco.mjtState.mjSTATE_CTRL.value,
            skip_checks=True, nstep=control.shape[1], initial_warmstart=warm, state=states,
        )

    def _simulate(self, s0: np.ndarray, u: np.ndarray, warm0: np.ndarray | None = None):
        """Simulate M = B*N sequences; returns end-of-step states (M, H, nstate), x (M, H), contact (M, H)."""
        b, n, h, nu = u.shape
        m_rows = b * n
        fs = self.frame_skip
        ctrl = u.reshape(m_rows, h, nu)
        if not self.spec.uses_derived:
            start = np.ascontiguousarray(np.repeat(s0, n, axis=0))
            models = [self.mj_model] * m_rows
            control = np.ascontiguousarray(np.repeat(ctrl, fs, axis=1))
            states = np.empty((m_rows, h * fs, self.nstate))
            warm = None if warm0 is None else np.ascontiguousarray(np.repeat(warm0, n, axis=0))
            self._run(models, start, warm, control, states)
            ends = states[:, fs - 1 :: fs]
            return ends, ends[:, :, self._qpos0], None

        # Ant / Humanoid: per environment step, fs - 1 substeps on the threaded mujoco.batch pool
        # (whose rows are whole mjSTATE_INTEGRATION states, so the solver warm-start carries over
        # exactly as in env.step), then the last substep on an MjData whose derived fields (RK4
        # stage X3 of that substep) are read exactly as Gymnasium reads them.
        mj, m, d = self._mujoco, self.mj_model, self._data
        integ = mj.mjtState.mjSTATE_INTEGRATION
        spec = self._spec_state
        batch = self._batch_for(m_rows)
        rows = batch.state  # live (M, n_integration) view
        first = np.empty((b, rows.shape[1]))
        for j in range(b):
            mj.mj_resetData(m, d)
            mj.mj_setState(m, d, s0[j], spec)
            if warm0 is not None:
                d.qacc_warmstart[:] = warm0[j]
            mj.mj_getState(m, d, first[j], integ)
        rows[:] = np.repeat(first, n, axis=0)
        ends = np.empty((m_rows, h, self.nstate))
        xs = np.empty((m_rows, h))
        contact = np.empty((m_rows, h))
        cfrc = np.empty((m_rows, m.nbody, 6))
        xipos = np.empty((m_rows, m.nbody, 3)) if self.spec.family == "humanoid" else None
        use_xipos = self.spec.family == "humanoid"
        main = self.spec.main_body

        def last_substep(k: int, lo: int, hi: int, c: int) -> None:
            # mj_step releases the GIL, so the worker threads run this loop in parallel
            d, cfrc_d, xpos_d, xipos_d = self._datas[c], *self._views[c]
            for i in range(lo, hi):
                row = rows[i]
                mj.mj_setState(m, d, row, integ)  # includes ctrl = U[:, k]
                mj.mj_step(m, d)
                mj.mj_rnePostConstraint(m, d)
                mj.mj_getState(m, d, row, integ)
                cfrc[i] = cfrc_d
                if use_xipos:
                    xipos[i] = xipos_d
                else:
                    xs[i, k] = xpos_d[main, 0]

        nchunk = min(self.num_threads, m_rows)
        bounds = np.linspace(0, m_rows, nchunk + 1).astype(int)
        for k in range(h):
            if fs > 1:
                batch.rollout(fs - 1, control=np.repeat(ctrl[:, k, None], fs - 1, axis=1), record=())
            rows[:, self._ctrl_in_integ] = ctrl[:, k]
            if nchunk == 1:
                last_substep(k, 0, m_rows, 0)
            else:
                futures = [self._executor().submit(last_substep, k, bounds[c], bounds[c + 1], c) for c in range(nchunk)]
                for f in futures:
                    f.result()
            ends[:, k] = rows[:, self._full_in_integ]
            if use_xipos:
                xs[:, k] = np.einsum("b,mbj->mj", self._body_mass, xipos)[:, 0] / self._body_mass.sum()
            contact[:, k] = self._contact_cost(cfrc)
        return ends, xs, contact

    def _executor(self):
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

            self._batch = mj_batch.Batch(self.mj_model, nsim=nsim, nthread=self.num_threads)
        return self._batch

    def _contact_cost(self, cfrc: np.ndarray) -> np.ndarray:
        """Contact cost (M,) from cfrc_ext (M, nbody, 6)."""
        sp = self.spec
        if sp.family == "ant":
            lo, hi = sp.contact_force_range
            return sp.contact_cost_weight * np.sum(np.square(np.clip(cfrc, lo, hi)), axis=(1, 2))
        lo, hi = sp.contact_cost_range
        return np.clip(sp.contact_cost_weight * np.sum(np.square(cfrc), axis=(1, 2)), lo, hi)

    def _healthy(self, ends: np.ndarray) -> np.ndarray:
        """Health flags (M, H) of end-of-step states (M, H, nstate)."""
        sp = self.spec
        qpos = ends[..., self._qpos0 : self._qpos0 + self._nq]
        qvel = ends[..., self._qvel0 : self._qvel0 + self._nv]
        if sp.family == "ant":
            zlo, zhi = sp.healthy_z_range
            finite = np.isfinite(qpos).all(-1) & np.isfinite(qvel).all(-1)
            return finite & (zlo <= qpos[..., 2]) & (qpos[..., 2] <= zhi)
        if sp.family == "humanoid":
            zlo, zhi = sp.healthy_z_range
            return (zlo < qpos[..., 2]) & (qpos[..., 2] < zhi)
        z, angle = qpos[..., 1], qpos[..., 2]
        zlo, zhi = sp.healthy_z_range
        alo, ahi = sp.healthy_angle_range
        ok = (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi)
        if sp.family == "hopper":
            slo, shi = sp.healthy_state_range
            rest = np.concatenate([qpos[..., 2:], qvel], axis=-1)
            ok &= ((slo < rest) & (rest < shi)).all(-1)
        return ok

    def _step_rewards_np(self, s0, u, x0, warm):
        b, n, h, nu = u.shape
        ends, xs, contact = self._simulate(s0, u, warm)
        sp = self.spec
        x_prev = np.concatenate([np.repeat(x0, n)[:, None], xs[:, :-1]], axis=1)
        forward = sp.forward_reward_weight * ((xs - x_prev) / self.dt)
        ctrl_cost = sp.ctrl_cost_weight * np.sum(np.square(u.reshape(b * n, h, nu)), axis=-1)
        reward = forward - ctrl_cost
        if contact is not None:
            reward = reward - contact
        if sp.has_health:
            healthy = self._healthy(ends)
            reward = reward + healthy * sp.healthy_reward
            terminated = ~healthy if sp.terminate_when_unhealthy else np.zeros_like(healthy)
        else:
            terminated = np.zeros((b * n, h), dtype=bool)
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
        start_x : (B,), optional
            The position the first forward velocity differences from (:meth:`start_x`);
            default: the state's own kinematics.
        warmstart : (B, nv), optional
            The constraint solver's ``qacc_warmstart`` (:meth:`get_warmstart`); default zero.
            It only matters at the solver's tolerance (Humanoid's 50 PGS iterations: ~1e-7).

        Returns
        -------
        rewards : (B, N, H) float64 tensor on U's device
            What ``env.step`` would return for each step if stepping continued after termination.
        terminated : (B, N, H) bool tensor
            ``env.step``'s ``terminated`` flag of each step.
        """
        s0, u, x0, warm, device = self._inputs(state, U, start_x, warmstart)
        r, t, _ = self._step_rewards_np(s0, u, x0, warm)
        return torch.from_numpy(r).to(device), torch.from_numpy(t).to(device)

    @torch.no_grad()
    def rollout(self, state, U, start_x=None, warmstart=None) -> torch.Tensor:
        """Costs ``J = -sum_k alive_k r_k (+ terminal_cost)``, shape (B, N) float64 on U's device.

        ``state: (B, nstate)``; ``U: (B, N, H, nu)``; ``alive_k`` is False after the first
        terminated step (that step's own reward still counts, as in an episode).
        """
        s0, u, x0, warm, device = self._inputs(state, U, start_x, warmstart)
        r, t, ends = self._step_rewards_np(s0, u, x0, warm)
        done_before = np.concatenate([np.zeros_like(t[..., :1]), np.cumsum(t, axis=-1)[..., :-1] > 0], axis=-1)
        J = -np.where(done_before, 0.0, r).sum(-1)
        J = torch.from_numpy(J)
        if self.terminal_cost is not None:
            phi = self.terminal_cost(torch.from_numpy(np.ascontiguousarray(ends[:, :, -1])))
            phi = torch.as_tensor(phi, dtype=torch.float64)
            if phi.shape != J.shape:
                raise ValueError(f"terminal_cost must return shape (B, N) = {tuple(J.shape)}, got {tuple(phi.shape)}")
            J = J + phi.cpu()
        return J.to(device)

    __call__ = rollout
