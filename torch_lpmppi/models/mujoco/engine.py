"""The threaded MuJoCo rollout engine under the library's MuJoCo trajectory models.

:class:`RolloutEngine` owns what every MuJoCo trajectory model needs and what each model used to
write for itself: the persistent thread pools, the conversion and checking of ``state``, ``U``
and ``warmstart``, the detection of samples the simulation could not carry, and the conversion of
the results back to ``U``'s device and dtype. A model adds what is its own: how actions become
MuJoCo controls, and the reward of each step. It then meets the
:class:`~torch_lpmppi.models.TrajectoryModel` protocol by construction.

The model's side, in full::

    engine = RolloutEngine(mj_model, num_threads)
    x = engine.inputs(state, U, nu=12, warmstart=warmstart)      # checks, float64 NumPy
    sim = engine.simulate(x.state, controls(x.U), substeps=4, warmstart=x.warmstart)
    reward = my_rewards(sim.ends, ...)                           # (M, H)
    reward[~engine.valid_steps(sim.real, x.bad, n)] = np.nan     # never a wrong finite number
    J = engine.output(trajectory_costs(reward), x)               # (B, N) on U's device and dtype

Invalid samples
---------------
MuJoCo warns when a control is NaN, when a position, velocity or acceleration is NaN or huge
(and then resets the simulation), or when a buffer overflows. ``mujoco.rollout`` and
``mujoco.batch.Batch.rollout`` then stop that simulation and repeat its last state. The engine
marks a control step *not real* when

* a substep of it did not advance the simulation time (a stopped ``mujoco.rollout``; a reset
  one starts again from time 0: only a reset in the first substep from time 0 looks normal),
* its control has a NaN or infinite entry, or one beyond ``mjMAXVAL`` on an actuator without
  ``ctrlrange`` (MuJoCo simulates that substep with zero control before it stops),
* a substep on the ``Batch`` pool raised a warning counter (zeroed before each call),
* the last substep on an ``MjData`` ended with a ``ctrl`` other than the one given (MuJoCo's
  reset zeroes it; a NaN control is unequal to itself; MuJoCo carries on after it), or
* the state after it has a NaN or infinite entry.

:meth:`RolloutEngine.valid_steps` turns that into the steps whose reward may be used: the ones
before the first step that is not real, of samples whose start state and warm-start are finite.
A model sets the reward of every other step to NaN, so a cost is NaN, never a silently different
finite number (the controller gives NaN costs zero weight).

Examples
--------
>>> import mujoco, numpy as np
>>> from torch_lpmppi.models.mujoco.engine import RolloutEngine
>>> m = mujoco.MjModel.from_xml_string(
...     "<mujoco><worldbody><body><joint name='x' type='slide'/><geom size='.1' mass='1'/></body>"
...     "</worldbody><actuator><motor joint='x'/></actuator></mujoco>")
>>> engine = RolloutEngine(m, num_threads=1)
>>> s0 = np.zeros((1, engine.nstate))
>>> sim = engine.simulate(s0, np.ones((3, 5, 1)), substeps=2)  # 3 samples of 5 steps
>>> sim.ends.shape, bool(sim.real.all())
((3, 5, 3), True)
>>> sim = engine.simulate(s0, np.full((1, 5, 1), np.nan))       # a NaN control stops it
>>> engine.valid_steps(sim.real, np.array([False]), 1)
array([[False, False, False, False, False]])
>>> engine.close()
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
import torch

from ..._validation import check_int_at_least

__all__ = ["RolloutEngine", "RolloutInputs", "Simulation", "trajectory_costs"]


class RolloutInputs(NamedTuple):
    """Checked inputs of a rollout call (:meth:`RolloutEngine.inputs`).

    Attributes
    ----------
    state : (B, nstate) float64 ndarray
        Start states; a row with a NaN or infinite entry (in it or in its warm-start) is replaced
        by the model's default state, which is simulated harmlessly and never reported.
    U : (B, N, H, nu) float64 ndarray
        The actions as given.
    warmstart : (B, nv) float64 ndarray or None
    bad : (B,) bool ndarray
        Start states (or warm-starts) with a NaN or infinite entry.
    device : torch.device
        ``U``'s device (CPU for a NumPy ``U``): where the outputs go.
    dtype : torch.dtype
        ``U``'s dtype if it is a floating tensor, else float64: the dtype of the outputs.
    """

    state: np.ndarray
    U: np.ndarray
    warmstart: np.ndarray | None
    bad: np.ndarray
    device: torch.device
    dtype: torch.dtype


class Simulation(NamedTuple):
    """What :meth:`RolloutEngine.simulate` returns, for ``M`` samples of ``H`` control steps.

    Attributes
    ----------
    ends : (M, H, nstate) float64 ndarray
        The state after each control step.
    real : (M, H) bool ndarray
        False for a control step MuJoCo stopped or reset (module docstring, "Invalid samples").
    sensordata : (M, H * substeps, nsensordata) float64 ndarray or None
        The sensors of every substep (``mujoco.rollout``'s, evaluated at the state the substep
        starts from), with ``sensordata=True``.
    derived : dict from str to (M, H, ...) float64 ndarray
        The requested ``MjData`` fields as each step's last ``mj_step`` (and
        ``mj_rnePostConstraint``) left them, as ``env.step`` of Gymnasium reads them.
    """

    ends: np.ndarray
    real: np.ndarray
    sensordata: np.ndarray | None
    derived: dict


def trajectory_costs(rewards: np.ndarray, terminated: np.ndarray | None = None) -> np.ndarray:
    """Costs ``J = -sum_k alive_k r_k`` over the last axis (the horizon).

    Parameters
    ----------
    rewards : (..., H) ndarray
        Per-step rewards, NaN for invalid steps.
    terminated : (..., H) bool ndarray, optional
        Per-step termination flags: ``alive_k`` is False after the first terminated step (that
        step's own reward still counts, as in an episode). Default: every step counts.

    Returns
    -------
    (...) ndarray
        NaN where a counted step is NaN.

    Examples
    --------
    >>> import numpy as np
    >>> trajectory_costs(np.array([[1.0, 2.0, 3.0]]), np.array([[False, True, False]]))
    array([-3.])
    """
    if terminated is None:
        return -rewards.sum(-1)
    ended = np.cumsum(terminated, axis=-1)[..., :-1] > 0
    done_before = np.concatenate([np.zeros_like(terminated[..., :1]), ended], axis=-1)
    return -np.where(done_before, 0.0, rewards).sum(-1)


def _import_mujoco():
    """``(mujoco, mujoco.rollout)``, or an ImportError that names the extra to install."""
    try:
        import mujoco
        from mujoco import rollout as mj_rollout
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("the MuJoCo models need mujoco: pip install 'torch-lpmppi[gym]'") from exc
    return mujoco, mj_rollout


def _as_float64(x) -> np.ndarray:
    """A float64 NumPy array (on the CPU) of an array-like or tensor."""
    if torch.is_tensor(x):
        return x.detach().to("cpu", torch.float64).numpy()
    return np.asarray(x, dtype=np.float64)


def _component_index(m, within: int, want: int, mujoco) -> np.ndarray:
    """Indices ``(mj_stateSize(m, want),)`` of components ``want`` in a state of spec ``within``."""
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


class RolloutEngine:
    """Threaded batched rollouts of one ``MjModel`` from full physics states.

    Parameters
    ----------
    mj_model : mujoco.MjModel
    num_threads : int, optional
        Threads of the persistent pools (``mujoco.rollout``; ``mujoco.batch`` and the last-substep
        workers when derived fields are read); default ``os.cpu_count()``. ``1`` runs everything
        on the calling thread.

    Attributes
    ----------
    mj_model : mujoco.MjModel
    num_threads : int
    spec : int
        ``mjSTATE_FULLPHYSICS``: the layout of every state the engine takes and returns.
    nstate : int
        ``mj_stateSize(mj_model, spec)``.
    nv : int
        Size of a warm-start (``qacc_warmstart``).
    qpos0, qvel0 : int
        Offsets of ``qpos`` and ``qvel`` in a state.
    data : mujoco.MjData
        Scratch data of the calling thread (e.g. for kinematics of start states).
    default_state : (nstate,) ndarray
        The state of a fresh ``MjData``: the stand-in simulated for invalid start states.

    Notes
    -----
    Not safe to call from several Python threads at once (it owns its pools and scratch data);
    use one engine per thread. :meth:`close` stops every thread it started.
    """

    def __init__(self, mj_model, num_threads: int | None = None):
        mujoco, mj_rollout = _import_mujoco()
        if num_threads is None:
            num_threads = os.cpu_count() or 1
        self.num_threads = check_int_at_least("num_threads", num_threads, 1)
        self._mj = mujoco
        m = self.mj_model = mj_model
        self.spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.nstate = int(mujoco.mj_stateSize(m, self.spec))
        self.nv = int(m.nv)
        self.qpos0 = int(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME))  # time comes first
        self.qvel0 = self.qpos0 + int(m.nq)
        self._pool = mj_rollout.Rollout(nthread=0 if self.num_threads == 1 else self.num_threads)
        self._datas = [mujoco.MjData(m) for _ in range(self.num_threads)]
        self.data = mujoco.MjData(m)
        self.default_state = np.empty(self.nstate)
        mujoco.mj_getState(m, self.data, self.default_state, self.spec)
        integ = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self._full_in_integ = _component_index(m, integ, self.spec, mujoco)
        self._ctrl_in_integ = _component_index(m, integ, int(mujoco.mjtState.mjSTATE_CTRL), mujoco)
        self._unlimited = ~np.asarray(m.actuator_ctrllimited, dtype=bool)  # (nu,)
        self._batch = None  # mujoco.batch.Batch of the split simulation, made on first use
        self._threads = None  # ThreadPoolExecutor of its last substeps, made on first use
        self._views = {}  # derived field names -> per-thread live views of those MjData fields
        self._closed = False

    # -- inputs and outputs ----------------------------------------------------------------
    def inputs(self, state, U, nu: int, warmstart=None) -> RolloutInputs:
        """Check and convert the inputs of a rollout.

        Parameters
        ----------
        state : (B, nstate) or (nstate,) array or tensor
            Full physics states (``mjSTATE_FULLPHYSICS``).
        U : (B, N, H, nu) tensor or array
        nu : int
            The model's action size.
        warmstart : (B, nv) or (nv,) array or tensor, optional

        Returns
        -------
        RolloutInputs

        Raises
        ------
        ValueError
            On other shapes.
        RuntimeError
            After :meth:`close`.
        """
        if self._closed:
            raise RuntimeError("the MuJoCo model was closed")
        if torch.is_tensor(U):
            device, dtype = U.device, (U.dtype if U.is_floating_point() else torch.float64)
        else:
            device, dtype = torch.device("cpu"), torch.float64
        u = _as_float64(U)
        if u.ndim != 4 or u.shape[-1] != nu:
            raise ValueError(f"U must have shape (B, N, H, nu) with nu={nu}, got {tuple(u.shape)}")
        b = u.shape[0]
        s = _as_float64(state)
        if s.ndim == 1:
            s = s[None]
        if s.shape != (b, self.nstate):
            raise ValueError(
                f"state must have shape (B, nstate) = ({b}, {self.nstate}), got {tuple(s.shape)}"
            )
        bad = ~np.isfinite(s).all(axis=1)
        warm = None
        if warmstart is not None:
            warm = _as_float64(warmstart)
            warm = warm.reshape(1, -1) if warm.ndim == 1 else warm
            if warm.shape != (b, self.nv):
                raise ValueError(
                    f"warmstart must have shape (B, nv) = ({b}, {self.nv}), got {warm.shape}"
                )
            bad |= ~np.isfinite(warm).all(axis=1)
        if bad.any():  # simulate a harmless stand-in: the sample is reported invalid anyway
            s = np.where(bad[:, None], self.default_state, s)
            if warm is not None:
                warm = np.where(bad[:, None], 0.0, warm)
        return RolloutInputs(s, u, warm, bad, device, dtype)

    @staticmethod
    def output(x: np.ndarray, inputs: RolloutInputs) -> torch.Tensor:
        """``x`` as a tensor on ``U``'s device; a floating ``x`` in ``U``'s dtype too."""
        t = torch.from_numpy(np.asarray(x))
        if t.is_floating_point():
            return t.to(device=inputs.device, dtype=inputs.dtype)
        return t.to(inputs.device)

    @staticmethod
    def valid_steps(real: np.ndarray, bad: np.ndarray, n: int) -> np.ndarray:
        """Steps ``(M, H)`` whose reward may be used: all before the first step that is not real,
        of samples whose start state is finite.

        Parameters
        ----------
        real : (M, H) bool ndarray
            :attr:`Simulation.real`.
        bad : (B,) bool ndarray
            :attr:`RolloutInputs.bad`.
        n : int
            Samples per start state, ``N = M / B``.
        """
        return np.logical_and.accumulate(real, axis=1) & ~np.repeat(bad, n)[:, None]

    # -- simulation ------------------------------------------------------------------------
    @property
    def pool(self):
        """The persistent ``mujoco.rollout.Rollout`` pool (None after :meth:`close`)."""
        return self._pool

    @property
    def datas(self) -> list:
        """One ``MjData`` per thread of :attr:`pool` (``mujoco.rollout``'s ``data`` argument)."""
        return self._datas

    def run(
        self,
        start: np.ndarray,
        control: np.ndarray,
        *,
        warmstart: np.ndarray | None = None,
        state: np.ndarray | None = None,
        sensordata: np.ndarray | None = None,
    ) -> None:
        """One threaded ``mujoco.rollout`` call: the bare simulation, nothing checked or converted.

        Parameters
        ----------
        start : (M, nstate) C-contiguous float64 ndarray
            One full physics state per row.
        control : (M, nstep, nu) C-contiguous float64 ndarray
            ``data.ctrl`` of every substep.
        warmstart : (M, nv) ndarray, optional
        state : (M, nstep, nstate) ndarray, optional
            Filled with the state after every substep.
        sensordata : (M, nstep, nsensordata) ndarray, optional
            Filled with the sensors of every substep.
        """
        if self._closed:
            raise RuntimeError("the MuJoCo model was closed")
        rows = start.shape[0]
        self._pool.rollout(
            [self.mj_model] * rows,
            self._datas,
            start,
            control,
            control_spec=self._mj.mjtState.mjSTATE_CTRL.value,
            skip_checks=True,
            nstep=control.shape[1],
            initial_warmstart=warmstart,
            state=state,
            sensordata=sensordata,
        )

    def simulate(
        self,
        state: np.ndarray,
        control: np.ndarray,
        substeps: int = 1,
        warmstart: np.ndarray | None = None,
        sensordata: bool = False,
        derived: tuple = (),
    ) -> Simulation:
        """Simulate ``M = B * N`` control sequences, ``N`` from each start state.

        Parameters
        ----------
        state : (B, nstate) float64 ndarray
            Full physics start states (:attr:`RolloutInputs.state`); sample ``i`` starts from
            row ``i // N``.
        control : (M, H, nu) float64 ndarray
            ``data.ctrl`` of each control step, held for its ``substeps`` ``mj_step`` calls.
        substeps : int
            ``mj_step`` calls per control step (Gymnasium's ``frame_skip``).
        warmstart : (B, nv) float64 ndarray, optional
            The solver warm-start of each start state; default zero.
        sensordata : bool
            Record the sensors of every substep (not with ``derived``).
        derived : tuple of str
            ``MjData`` fields (e.g. ``("xpos", "cfrc_ext")``) to read after each control step's
            last ``mj_step`` + ``mj_rnePostConstraint``, as ``env.step`` reads them. Needs
            ``mujoco.batch``: per control step, ``substeps - 1`` substeps run on its pool (whose
            rows are whole integration states, so the warm-start carries over exactly), the last
            one on an ``MjData`` per worker thread. No substep is simulated twice.

        Returns
        -------
        Simulation
        """
        if self._closed:
            raise RuntimeError("the MuJoCo model was closed")
        b, fs = state.shape[0], check_int_at_least("substeps", substeps, 1)
        if control.ndim != 3 or (b == 0 and control.shape[0]) or (b and control.shape[0] % b):
            raise ValueError(
                f"control must have shape (M, H, nu) with M a multiple of B = {b}, "
                f"got {control.shape}"
            )
        if derived and sensordata:
            raise ValueError("sensordata=True cannot be combined with derived fields")
        m_rows, h = control.shape[:2]
        if m_rows * h == 0:  # nothing to simulate (mujoco.rollout would crash on no rows)
            d, nsens = self.data, self.mj_model.nsensordata
            return Simulation(
                np.empty((m_rows, h, self.nstate)),
                np.ones((m_rows, h), dtype=bool),
                np.empty((m_rows, h * fs, nsens)) if sensordata else None,
                {f: np.empty((m_rows, h, *getattr(d, f).shape)) for f in derived},
            )
        if derived:
            return self._simulate_split(state, control, fs, warmstart, tuple(derived))
        n = m_rows // b
        start = np.ascontiguousarray(np.repeat(state, n, axis=0))
        ctrl = np.ascontiguousarray(np.repeat(control, fs, axis=1))
        states = np.empty((m_rows, h * fs, self.nstate))
        sens = np.empty((m_rows, h * fs, self.mj_model.nsensordata)) if sensordata else None
        warm = None if warmstart is None else np.ascontiguousarray(np.repeat(warmstart, n, axis=0))
        self.run(start, ctrl, warmstart=warm, state=states, sensordata=sens)
        times = states[:, :, 0]
        # a stopped simulation repeats its time, a reset one starts again from 0
        advanced = times > np.concatenate([start[:, :1], times[:, :-1]], axis=1)  # (M, H * fs)
        ends = states[:, fs - 1 :: fs]
        real = advanced.reshape(m_rows, h, fs).all(axis=-1) & np.isfinite(ends).all(axis=-1)
        real &= ~self._bad_control(control)
        return Simulation(ends, real, sens, {})

    def _bad_control(self, control: np.ndarray) -> np.ndarray:
        """``(M, H)``: steps whose control MuJoCo rejects (and replaces by zero for that substep
        without stopping it): a NaN or infinite entry, or one beyond ``mjMAXVAL`` on an actuator
        without ``ctrlrange`` (a limited one is clamped first)."""
        bad = ~np.isfinite(control)
        if self._unlimited.any():
            bad |= self._unlimited & (np.abs(control) > self._mj.mjMAXVAL)
        return bad.any(axis=-1)

    def _simulate_split(
        self, s0: np.ndarray, ctrl: np.ndarray, fs: int, warm0: np.ndarray | None, fields: tuple
    ) -> Simulation:
        """:meth:`simulate` with derived fields: per control step, ``fs - 1`` substeps on the
        threaded ``mujoco.batch`` pool, then the last substep on an ``MjData`` whose derived fields
        (with RK4, those of the stage ``X3`` of that substep) are read as Gymnasium reads them."""
        b, (m_rows, h) = s0.shape[0], ctrl.shape[:2]
        n = m_rows // b
        mj, m, d = self._mj, self.mj_model, self.data
        integ = mj.mjtState.mjSTATE_INTEGRATION
        batch = self._batch_for(m_rows)
        rows = batch.state  # live (M, n_integration) view
        first = np.empty((b, rows.shape[1]))
        for j in range(b):
            mj.mj_resetData(m, d)
            mj.mj_setState(m, d, s0[j], self.spec)
            if warm0 is not None:
                d.qacc_warmstart[:] = warm0[j]
            mj.mj_getState(m, d, first[j], integ)
        rows[:] = np.repeat(first, n, axis=0)
        ends = np.empty((m_rows, h, self.nstate))
        by_step = {f: np.empty((h, m_rows, *getattr(d, f).shape)) for f in fields}  # (H, M, ...)
        outs = list(by_step.values())
        real = np.ones((m_rows, h), dtype=bool)
        warnings = batch.warning  # live (M, mjNWARNING, 2) counters (lastinfo, number)
        views = self._views.get(fields)
        if views is None:
            views = self._views[fields] = [[getattr(dc, f) for f in fields] for dc in self._datas]

        def last_substep(k: int, lo: int, hi: int, c: int) -> None:
            # mj_step releases the GIL, so the worker threads run this loop in parallel
            d = self._datas[c]
            pairs = list(zip([out[k] for out in outs], views[c]))  # (M, ...) target, live source
            for i in range(lo, hi):
                row = rows[i]
                mj.mj_setState(m, d, row, integ)  # includes ctrl = control[:, k]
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
                held = np.repeat(ctrl[:, k, None], fs - 1, axis=1)
                batch.rollout(fs - 1, control=held, record=())
                real[:, k] = ~warnings[:, :, 1].any(axis=1)
            rows[:, self._ctrl_in_integ] = ctrl[:, k]
            if nchunk == 1:
                last_substep(k, 0, m_rows, 0)
            else:
                pool = self._executor()
                futures = [
                    pool.submit(last_substep, k, bounds[c], bounds[c + 1], c) for c in range(nchunk)
                ]
                for f in futures:
                    f.result()
            # MuJoCo's reset zeroes ctrl (and a NaN control is unequal to itself)
            real[:, k] &= (rows[:, self._ctrl_in_integ] == ctrl[:, k]).all(axis=1)
            ends[:, k] = rows[:, self._full_in_integ]
        real &= np.isfinite(ends).all(axis=-1) & ~self._bad_control(ctrl)
        return Simulation(ends, real, None, {f: np.swapaxes(a, 0, 1) for f, a in by_step.items()})

    def _executor(self):
        """The thread pool of the last substeps (``num_threads`` workers), made on first use."""
        if self._threads is None:
            from concurrent.futures import ThreadPoolExecutor

            self._threads = ThreadPoolExecutor(
                max_workers=self.num_threads, thread_name_prefix="lpmppi-mujoco"
            )
        return self._threads

    def _batch_for(self, nsim: int):
        """The cached ``mujoco.batch.Batch`` of ``nsim`` simulations (rebuilt when nsim changes)."""
        if self._batch is None or self._batch.nsim != nsim:
            try:
                from mujoco import batch as mj_batch
            except ImportError as exc:  # pragma: no cover - depends on the installation
                raise ImportError(
                    "reading derived fields needs mujoco.batch (MuJoCo >= 4.0) to carry the solver "
                    f"warm-start exactly; installed: mujoco {getattr(self._mj, '__version__', '?')}"
                ) from exc

            self._batch = None  # free the old pool's threads before starting the new one
            self._batch = mj_batch.Batch(self.mj_model, nsim=nsim, nthread=self.num_threads)
        return self._batch

    def close(self) -> None:
        """Stop every thread the engine started; later calls raise ``RuntimeError``. Idempotent."""
        self._closed = True
        if self._pool is not None:
            self._pool.close()
            self._pool = None
        if self._threads is not None:
            self._threads.shutdown(wait=True)
            self._threads = None
        self._batch = None  # its threads stop when it is freed

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def __del__(self):  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"RolloutEngine(nstate={self.nstate}, num_threads={self.num_threads})"
