"""The agent: a planner of the library acting in a Gymnasium environment, ``act(obs) -> action``."""

from __future__ import annotations

import inspect
import time
from typing import Any

import numpy as np
import torch
from torch.utils import _pytree as pytree

from ..controller import MPPI, SMPPI
from ..dial import DialMPC, NodeSpline
from ..samplers import Colored, Kernel, LowPass, Sampler, Spline, White

__all__ = ["Agent", "PLANNERS", "check_wrappers"]

#: Planner names of :meth:`Agent.from_env`: ``name -> (controller class, sampler class)``.
PLANNERS: dict[str, tuple[type, type]] = {
    "mppi": (MPPI, White),
    "lpmppi": (MPPI, LowPass),
    "colored": (MPPI, Colored),
    "scp": (MPPI, Spline),
    "kernel": (MPPI, Kernel),
    "smppi": (SMPPI, White),
    "dial": (DialMPC, NodeSpline),
    "lp-dial": (DialMPC, LowPass),
    "colored-dial": (DialMPC, Colored),
}
_ALIASES = {
    "lp-mppi": "lpmppi",
    "coloredmppi": "colored",
    "colored-mppi": "colored",
    "scp-mppi": "scp",
    "scpmppi": "scp",
    "dial-mpc": "dial",
    "lp-dial-mpc": "lp-dial",
    "colored-dial-mpc": "colored-dial",
}

#: Wrappers that change neither the actions the simulator receives nor the rewards it returns.
_NEUTRAL_WRAPPERS = {
    "TimeLimit",
    "OrderEnforcing",
    "PassiveEnvChecker",
    "RecordEpisodeStatistics",
    "RecordVideo",
    "RenderCollection",
    "HumanRendering",
    "FrameStackObservation",
}
#: Wrappers of other packages known to change neither: rl_zoo3 replaces Gymnasium's TimeLimit by
#: this subclass (process-wide, once imported), which only sets ``truncated`` and
#: ``info["TimeLimit.truncated"]`` differently.
_NEUTRAL_FOREIGN = {("rl_zoo3.gym_patches", "PatchedTimeLimit")}
#: ``gymnasium.make`` kwargs that only concern rendering (the exact model does not render).
_RENDER_KWARGS = {
    "render_mode",
    "width",
    "height",
    "camera_id",
    "camera_name",
    "default_camera_config",
    "max_geom",
    "visual_options",
}


def _wrapper_chain(env) -> list:
    chain = []
    while hasattr(env, "env") and env is not getattr(env, "unwrapped", env):
        chain.append(env)
        env = env.env
    return chain


def check_wrappers(env) -> None:
    """Raise ``ValueError`` if a wrapper of ``env`` may change its actions or rewards.

    The exact MuJoCo model simulates the unwrapped environment: it applies the planned actions
    as they are and sums the unwrapped rewards. Observation wrappers and the bookkeeping wrappers
    ``gymnasium.make`` adds (``TimeLimit``, ``OrderEnforcing``, ``PassiveEnvChecker``, and
    ``RecordEpisodeStatistics``, ``RecordVideo``, ...) are fine; ``ActionWrapper`` and
    ``RewardWrapper`` subclasses (``ClipAction``, ``RescaleAction``, ``TransformReward``, ...),
    ``NormalizeReward``, ``RepeatAction`` and any other wrapper that overrides ``step`` are not.

    Parameters
    ----------
    env : gymnasium.Env

    Raises
    ------
    ValueError
        Naming the wrapper, what it changes and the way out.

    Examples
    --------
    >>> import gymnasium as gym, torch_lpmppi as lp
    >>> lp.gym.check_wrappers(gym.wrappers.NormalizeObservation(gym.make("Swimmer-v5")))
    >>> lp.gym.check_wrappers(gym.wrappers.ClipAction(gym.make("Swimmer-v5")))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: env is wrapped in ClipAction, which changes the actions; the exact model ...
    """
    import gymnasium as gym

    for w in _wrapper_chain(env):
        name = type(w).__name__
        if (
            isinstance(w, gym.ObservationWrapper)
            or (name in _NEUTRAL_WRAPPERS and type(w).__module__.startswith("gymnasium"))
            or (type(w).__module__, name) in _NEUTRAL_FOREIGN
        ):
            continue
        if isinstance(w, gym.ActionWrapper):
            why = "changes the actions"
        elif isinstance(w, gym.RewardWrapper):
            why = "changes the rewards"
        elif any(
            "step" in vars(c)
            for c in type(w).__mro__
            if c is not gym.Wrapper and issubclass(c, gym.Wrapper)
        ):
            why = "overrides step (it may change the actions or rewards)"
        else:
            continue
        u = env.unwrapped
        env_name = u.spec.id if u.spec is not None else type(u).__name__
        raise ValueError(
            f"env is wrapped in {name}, which {why}; the exact model simulates the unwrapped "
            f"environment {env_name} and cannot plan for it. Plan in the env without that "
            f"wrapper, or pass check_wrappers=False if it changes neither "
            f"(wrappers: {env})"
        )


#: The name the methods use (their keyword ``check_wrappers`` shadows the function).
_check_wrappers = check_wrappers


def _exact_model_for(env, num_threads):
    """The exact :class:`~torch_lpmppi.models.mujoco.MujocoModel` of a single env, or ValueError."""
    from ..models.mujoco import MujocoModel

    spec = env.spec if env.spec is not None else env.unwrapped.spec
    if spec is None:
        raise ValueError(
            f"env {type(env.unwrapped).__name__} was not made by gymnasium.make (no env.spec), "
            "so the "
            "exact model cannot be made with its kwargs; make it with gymnasium.make(id, **kwargs)"
        )
    kwargs = {k: v for k, v in dict(spec.kwargs).items() if k not in _RENDER_KWARGS}
    try:
        return MujocoModel(spec.id, num_threads=num_threads, **kwargs)
    except ValueError as exc:
        raise ValueError(
            f"env {spec.id!r} has no exact model ({exc}); pass model= (a trajectory model "
            f"rollout(state, U) -> costs of the observations) or dynamics= and running_cost="
        ) from exc


def _check_model_matches(model, env) -> None:
    """The exact model simulates what ``env`` does (reward terms, frame skip, timestep, sizes)."""
    from ..models.mujoco import MujocoModel, terms_for

    if not isinstance(model, MujocoModel):
        return
    u = env.unwrapped
    mine = (
        model.terms,
        model.frame_skip,
        float(model.mj_model.opt.timestep),
        model.mj_model.nq,
        model.mj_model.nv,
        model.nu,
    )
    try:
        theirs = (
            terms_for(env),
            int(u.frame_skip),
            float(u.model.opt.timestep),
            u.model.nq,
            u.model.nv,
            u.model.nu,
        )
    except (ValueError, AttributeError) as exc:
        raise ValueError(f"the model {model!r} cannot run env {env}: {exc}") from exc
    if mine != theirs:
        raise ValueError(
            f"the model {model!r} simulates another environment than env {env}: (reward terms, "
            f"frame_skip, timestep, nq, nv, nu) = {mine} vs {theirs}; make the model with "
            "the env's gymnasium.make kwargs"
        )


def _unwrapped_dt(env):
    target = env.envs[0] if hasattr(env, "envs") else env
    dt = getattr(getattr(target, "unwrapped", target), "dt", None)
    if dt is None and hasattr(env, "get_attr"):
        try:
            dt = env.get_attr("dt")[0]
        except Exception:  # an async worker without the attribute
            dt = None
    return None if dt is None else float(dt)


class Agent:
    """A receding-horizon planner acting in a Gymnasium environment or vector environment.

    ``act(obs)`` plans from the observation (or, with an exact simulator model, from the env's
    simulator state), returns the first planned action and shifts the plan: the plan of the last
    step, shifted, warm-starts the next one. :meth:`reset` starts a new episode: the plan back to
    its initial value, the random stream reseeded; ``reset(rows=...)`` does it for some rows of a
    vector env only. Build one with :meth:`from_env`, or from a controller made by hand.

    Parameters
    ----------
    controller : MPPI
        Any controller of the library (``MPPI``, ``SMPPI``, ``DialMPC``, any sampler), or an
        object with ``batch_size``, ``reset(seed)`` and ``controller(state) -> (B, nu)``. Its
        ``batch_size`` must be the number of envs (1 for a single env).
    env : gymnasium.Env or gymnasium.vector.VectorEnv, optional
        The environment acted in. With it, observations are checked against its observation
        space and the actions returned as NumPy arrays of its action shape. If the controller's
        model reads simulator states (a model with ``get_state(env)``, such as
        :class:`~torch_lpmppi.models.mujoco.MujocoModel`), the agent plans from
        ``model.get_state(env)`` of each (sub-)environment, not from the observation (which
        omits, e.g., the position the reward differences); a vector env must then be a
        ``SyncVectorEnv`` (the states of an ``AsyncVectorEnv``'s workers cannot be read).
        Without ``env``, observations are passed to the controller as given (batched ``(B, ...)``).
    check_wrappers : bool
        With an exact model, refuse wrappers that change the actions or rewards
        (:func:`check_wrappers`).

    Attributes
    ----------
    controller : MPPI
    env : gymnasium.Env or None
    num_envs : int
        B, the controller's batch size.
    exact : bool
        Whether the agent plans from the simulator states of ``env``.
    plan_ms : float
        Wall-clock time of the last ``controller(state)`` call in milliseconds (0.0 when the
        last action came from the controls a ``u_per_command > 1`` plan returned earlier).
    model : object
        The controller's model (``controller.model``).

    Examples
    --------
    A controller built by hand on the env's exact model:

    >>> import gymnasium as gym, torch_lpmppi as lp
    >>> env = gym.make("Swimmer-v5")
    >>> model = lp.models.MujocoModel("Swimmer-v5", num_threads=1)
    >>> ctrl = lp.MPPI(model=model, nu=2, horizon=10, num_samples=16, u_min=-1, u_max=1, seed=0,
    ...                sampler=lp.LowPass(0.5, cutoff_hz=3.0, order=2, dt=model.dt))
    >>> agent = lp.gym.Agent(ctrl, env)
    >>> obs, _ = env.reset(seed=0)
    >>> agent.exact, agent.act(obs).shape
    (True, (2,))
    >>> model.close(); env.close()
    """

    def __init__(self, controller, env=None, *, check_wrappers: bool = True):
        self.controller = controller
        self.env = env
        self.num_envs = int(getattr(controller, "batch_size", 1))
        self.model = getattr(controller, "model", None)
        self.vector = env is not None and hasattr(env, "num_envs")
        self._owned = []  # what close() releases (the exact model from_env made)
        self._queue: list[torch.Tensor] = []
        self.plan_ms = 0.0
        self.exact = env is not None and callable(getattr(self.model, "get_state", None))
        if env is None:
            return
        n = int(env.num_envs) if self.vector else 1
        if self.num_envs != n:
            raise ValueError(
                f"controller.batch_size must equal the number of envs {n}, got {self.num_envs}"
            )
        space = env.single_action_space if self.vector else env.action_space
        if not (hasattr(space, "low") and hasattr(space, "shape") and len(space.shape) == 1):
            raise ValueError(
                "the planners act in a continuous Box action space of shape (nu,), "
                f"env.action_space is {space}"
            )
        nu = getattr(controller, "nu", space.shape[0])
        if space.shape != (nu,):
            raise ValueError(
                f"env actions have shape {space.shape} but the controller plans nu={nu}"
            )
        self.nu = int(nu)
        obs_space = env.single_observation_space if self.vector else env.observation_space
        self._obs_shape = getattr(obs_space, "shape", None)
        if self.vector and self._obs_shape is not None:
            self._obs_shape = (n, *self._obs_shape)
        if self.exact:
            if self.vector and not hasattr(env, "envs"):
                raise ValueError(
                    f"the exact model plans from each sub-environment's simulator state, which "
                    f"{type(env).__name__} does not expose; use gymnasium.vector.SyncVectorEnv"
                )
            for sub in self.sub_envs:
                if check_wrappers:
                    _check_wrappers(sub)
                _check_model_matches(self.model, sub)

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_env(
        cls,
        env,
        planner: str | type = "lpmppi",
        *,
        model: Any = None,
        dynamics=None,
        running_cost=None,
        sampler: Sampler | None = None,
        horizon: int = 15,
        num_samples: int = 100,
        seed: int | None = None,
        device=None,
        dtype: torch.dtype = torch.float32,
        num_threads: int | None = None,
        check_wrappers: bool = True,
        **kwargs,
    ) -> "Agent":
        """An agent for ``env`` planning with ``planner`` through its exact model or a given one.

        Parameters
        ----------
        env : gymnasium.Env or gymnasium.vector.VectorEnv
            The environment (a vector env: one batched controller, B = ``num_envs``).
        planner : str or controller class
            A name of :data:`PLANNERS` (``"mppi"``, ``"lpmppi"``, ``"colored"``, ``"scp"``,
            ``"kernel"``, ``"smppi"``, ``"dial"``, ``"lp-dial"``, ``"colored-dial"``), or a
            controller class (``lp.MPPI``, ``lp.SMPPI``, ``lp.DialMPC``, a subclass) used with
            ``sampler`` (or the class's default sampler).
        model : callable or object with ``rollout``, optional
            A trajectory model ``rollout(state, U: (B, N, H, nu)) -> J (B, N)`` of the
            observations (e.g. a learned ``nn.Module``, moved to ``device``). Default: the env's
            exact model, :class:`~torch_lpmppi.models.mujoco.MujocoModel`, for the supported
            Gymnasium MuJoCo envs (made with the env's ``gymnasium.make`` kwargs).
        dynamics, running_cost : callable, optional
            The step form instead: ``f(obs: (M, ...), u: (M, nu))`` and ``c(obs, u) -> (M,)``.
        sampler : Sampler, optional
            The perturbation family, overriding the planner name's.
        horizon, num_samples : int
            H and N.
        seed : int, optional
            Seed of the controller's random stream (:meth:`reset` reseeds it).
        device : str or torch.device, optional
            Where the controller, its sampler and a torch model run (e.g. ``"cuda"``). The exact
            MuJoCo model simulates on the CPU and returns its costs on this device.
        dtype : torch.dtype
            Of the controller and sampler (float32 by default; the exact model computes in float64).
        num_threads : int, optional
            Threads of the exact MuJoCo model (default ``os.cpu_count()``).
        check_wrappers : bool
            See :class:`Agent`.
        **kwargs
            Parameters of the sampler (``sigma``, ``cutoff_hz``, ``order``, ``beta``,
            ``num_knots``, ...; ``dt`` defaults to the env's ``dt``) and of the controller
            (``temperature``, ``iterations``, ``u_min``/``u_max`` (default: the action box),
            ``shift_fill``, ``smoothness_weight``, ...).

        Returns
        -------
        Agent

        Raises
        ------
        ValueError
            For an unknown planner, an env without an exact model and no ``model``, wrappers
            that change actions or rewards, or parameters the planner does not take.

        Examples
        --------
        >>> import gymnasium as gym, torch_lpmppi as lp
        >>> env = gym.make("Swimmer-v5")
        >>> agent = lp.gym.Agent.from_env(env, "lpmppi", horizon=10, num_samples=16, cutoff_hz=3.0,
        ...                               seed=0, num_threads=1)
        >>> obs, _ = env.reset(seed=0)
        >>> agent.act(obs).shape
        (2,)
        >>> agent.close(); env.close()
        """
        ctrl_cls, sampler_cls = cls._planner(planner)
        vector = hasattr(env, "num_envs")
        batch = int(env.num_envs) if vector else 1
        space = env.single_action_space if vector else env.action_space
        if not (hasattr(space, "low") and len(getattr(space, "shape", ())) == 1):
            raise ValueError(
                "the planners act in a continuous Box action space of shape (nu,), "
                f"env.action_space is {space}"
            )
        nu = int(space.shape[0])
        owned = None
        if model is None and dynamics is None and running_cost is None:
            first = env.envs[0] if vector and hasattr(env, "envs") else env
            if vector and not hasattr(env, "envs"):
                raise ValueError(
                    "the exact model needs the sub-environments' simulator states, which "
                    f"{type(env).__name__} "
                    "does not expose; use gymnasium.vector.SyncVectorEnv or pass model="
                )
            if check_wrappers:
                _check_wrappers(first)
            model = owned = _exact_model_for(first, num_threads)
        elif model is not None and (dynamics is not None or running_cost is not None):
            raise ValueError(
                "give either model= (trajectory form) or dynamics= and running_cost= (step form), "
                "not both"
            )
        try:
            dt = kwargs.pop("dt", None) or _unwrapped_dt(env)
            if sampler is None and sampler_cls is not None:
                sampler = cls._sampler(sampler_cls, kwargs, dt)
            lo, hi = (
                np.asarray(space.low, dtype=np.float64),
                np.asarray(space.high, dtype=np.float64),
            )
            kwargs.setdefault("u_min", lo.tolist() if np.isfinite(lo).any() else None)
            kwargs.setdefault("u_max", hi.tolist() if np.isfinite(hi).any() else None)
            if "dt" in inspect.signature(ctrl_cls).parameters:
                if dt is None:
                    raise ValueError(
                        f"{ctrl_cls.__name__} needs dt: the env has no dt attribute, "
                        "pass dt= (seconds per step)"
                    )
                kwargs["dt"] = dt
            if isinstance(model, torch.nn.Module) and device is not None:
                model = model.to(device)
            form = (
                dict(model=model)
                if model is not None
                else dict(dynamics=dynamics, running_cost=running_cost)
            )
            try:
                ctrl = ctrl_cls(
                    **form,
                    nu=nu,
                    horizon=horizon,
                    num_samples=num_samples,
                    sampler=sampler,
                    batch_size=batch,
                    seed=seed,
                    device=device,
                    dtype=dtype,
                    **kwargs,
                )
            except TypeError as exc:
                raise ValueError(
                    f"{ctrl_cls.__name__} with sampler {sampler!r} does not take these "
                    f"parameters: {exc}"
                ) from exc
            agent = cls(ctrl, env, check_wrappers=check_wrappers)
        except BaseException:
            if owned is not None:
                owned.close()
            raise
        if owned is not None:
            agent._owned.append(owned)
        return agent

    @staticmethod
    def _planner(planner) -> tuple[type, type | None]:
        if isinstance(planner, str):
            key = _ALIASES.get(planner.lower(), planner.lower())
            if key not in PLANNERS:
                raise ValueError(
                    f"unknown planner {planner!r}; known: {', '.join(PLANNERS)} or a controller "
                    "class"
                )
            return PLANNERS[key]
        if isinstance(planner, type) and issubclass(planner, MPPI):
            return planner, None
        raise ValueError(
            f"planner must be a name ({', '.join(PLANNERS)}) or an MPPI subclass, got {planner!r}"
        )

    @staticmethod
    def _sampler(sampler_cls: type, kwargs: dict, dt: float | None) -> Sampler:
        """A planner name's sampler from its own keywords in ``kwargs`` (removed there)."""
        names = [p for p in inspect.signature(sampler_cls).parameters if p not in ("self", "dt")]
        own = {k: kwargs.pop(k) for k in names if k in kwargs}
        if dt is not None:
            own["dt"] = dt
        elif sampler_cls in (LowPass,):
            raise ValueError(
                f"{sampler_cls.__name__} needs dt: the env has no dt attribute, "
                "pass dt= (seconds per step)"
            )
        return sampler_cls(**own)

    # -- the episode interface ----------------------------------------------------------------
    @property
    def sub_envs(self) -> list:
        """The envs whose states an exact model reads: ``[env]``, or a SyncVectorEnv's ``envs``."""
        if self.env is None:
            return []
        return list(self.env.envs) if self.vector else [self.env]

    def reset(self, seed: int | None = None, rows=None) -> None:
        """Start a new episode: the plan back to its initial value, the random stream reseeded.

        Parameters
        ----------
        seed : int, optional
            Reseeds the controller's generator (same seed, same episode).
        rows : (B,) bool mask or sequence of int, optional
            Reset only these rows of a batched controller (the envs of a vector env whose
            episode ended); the other rows' plans are kept. Needs ``u_per_command = 1``.
        """
        if rows is None:
            self._queue.clear()
            self.controller.reset(seed)
            return
        mask = np.asarray(rows)
        if mask.dtype == bool:
            if mask.shape != (self.num_envs,):
                raise ValueError(
                    f"rows as a mask must have shape (B,) = ({self.num_envs},), got {mask.shape}"
                )
            if not mask.any():
                return
        elif mask.size == 0:
            return
        if self._queue:
            raise ValueError(
                "reset(rows=...) needs u_per_command=1: the queued controls of the other rows "
                "would be misaligned with their shifted plans"
            )
        try:
            self.controller.reset(seed, rows=torch.as_tensor(mask))
        except TypeError as exc:
            raise ValueError(
                f"{type(self.controller).__name__}.reset takes no rows=: per-row reset needs "
                "MPPI.reset(seed, rows)"
            ) from exc

    def state(self, obs) -> Any:
        """The planner's state for ``obs``: the simulator states ``(B, nstate)`` of the env with an
        exact model, else the observation batched ``(B, ...)`` as a tensor of the controller's
        dtype and device (a pytree or tensor, without ``env``, as given)."""
        if obs is not None and self.env is not None and self._obs_shape is not None:
            shape = tuple(np.shape(obs))
            if shape != tuple(self._obs_shape):
                raise ValueError(
                    f"obs must have shape {tuple(self._obs_shape)} (the env's observation space), "
                    f"got {shape}"
                )
        if self.exact:
            return torch.from_numpy(np.stack([self.model.get_state(e) for e in self.sub_envs]))
        if obs is None:
            raise ValueError(
                "obs is None: without an exact simulator model the agent plans from the observation"
            )
        if self.env is None:
            return obs
        nominal = getattr(self.controller, "nominal", None)
        dtype = nominal.dtype if nominal is not None else torch.float32
        device = nominal.device if nominal is not None else None

        def tensor(v):
            return torch.as_tensor(
                np.asarray(v) if not torch.is_tensor(v) else v, dtype=dtype, device=device
            )

        state = pytree.tree_map(tensor, obs)
        if not self.vector:
            state = pytree.tree_map(lambda v: v.unsqueeze(0), state)
        return state

    def control(self, state) -> torch.Tensor:
        """The next controls ``(B, nu)`` (a tensor of the controller) from a planner state.

        Plans (``controller(state)``: the MPPI iterations, then the receding-horizon shift) or,
        after a ``u_per_command = k > 1`` plan, returns its next queued control.
        """
        if not self._queue:
            t0 = time.perf_counter()
            u = self.controller(state)
            self.plan_ms = (time.perf_counter() - t0) * 1e3
            self._queue = [u] if u.ndim == 2 else list(u.unbind(1))
        else:
            self.plan_ms = 0.0
        return self._queue.pop(0)

    def act(self, obs, reset_rows=None) -> np.ndarray:
        """The action for observation ``obs``.

        Parameters
        ----------
        obs : array
            The env's observation (``(B, ...)`` for a vector env). With an exact model it is
            only checked: the plan starts from the env's simulator state.
        reset_rows : (B,) bool mask or sequence of int, optional
            Rows whose episode starts with this observation: their plan is reset first (the
            ``reset(rows=...)`` of a vector env's autoreset, see :func:`run_episodes`).

        Returns
        -------
        (nu,) or (B, nu) float64 ndarray
            ``(B, nu)`` for a vector env or without ``env``.
        """
        if reset_rows is not None:
            self.reset(rows=reset_rows)
        u = self.control(self.state(obs))
        a = u.detach().to("cpu", torch.float64).numpy().reshape(self.num_envs, -1)
        return a[0] if self.env is not None and not self.vector else a

    __call__ = act

    def close(self) -> None:
        """Release what :meth:`from_env` made (the exact model's threads); the env stays open."""
        for m in self._owned:
            m.close()
        self._owned.clear()

    def __enter__(self) -> "Agent":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        env = (
            None
            if self.env is None
            else (self.env.spec.id if getattr(self.env, "spec", None) else type(self.env).__name__)
        )
        name = type(self.controller).__name__
        return f"Agent({name}, env={env!r}, num_envs={self.num_envs}, exact={self.exact})"
