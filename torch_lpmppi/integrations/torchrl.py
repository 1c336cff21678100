"""torchrl integration: this library's planners inside torchrl.

Three pieces, each usable on its own:

* :class:`EnvTrajectoryModel` -- a trajectory model (``model(state, U) -> costs``) that scores
  control sequences by rolling out a batch-unlocked torchrl :class:`~torchrl.envs.EnvBase`
  (a ``ModelBasedEnvBase`` world model, or a stateless env such as torchrl's ``PendulumEnv``).
* :class:`LPMPPIPlanner` -- a :class:`~torchrl.modules.planners.MPCPlannerBase` that plans
  through such an env with any sampler of this library; a drop-in where torchrl code uses
  :class:`~torchrl.modules.planners.MPPIPlanner`.
* :class:`ControllerPolicy` -- any controller of this library (step or trajectory form) as a
  TensorDict policy for torchrl collectors: it reads an observation key and writes the action.

Both policies keep a warm start between calls and reset it per row where the input carries
``is_init`` (what torchrl's :class:`~torchrl.envs.transforms.InitTracker` writes at each episode
start), so a collector's build-time call and its automatic resets are handled row by row.
"""

from __future__ import annotations

import math
import warnings
from typing import Sequence

import torch
from tensordict import NestedKey, TensorDictBase, unravel_key
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules.planners import MPCPlannerBase

from ..controller import MPPI
from ..samplers import Sampler

__all__ = ["EnvTrajectoryModel", "LPMPPIPlanner", "ControllerPolicy"]


def _done_keys(env: EnvBase) -> list:
    """The env's ``done`` flags as read from a step's ``"next"`` sub-tensordict."""
    keys = [k for k in env.done_keys if (k if isinstance(k, str) else k[-1]) == "done"]
    return keys or list(env.done_keys)


def _bounds(env: EnvBase, nu: int) -> tuple:
    """``(u_min, u_max)`` of one action ``(nu,)`` from the env's action spec, ``(None, None)``
    where unbounded."""
    space = getattr(env.action_spec, "space", None)
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None:
        return None, None
    low, high = low.reshape(-1, nu), high.reshape(-1, nu)
    if not (bool((low == low[0]).all()) and bool((high == high[0]).all())):
        raise ValueError(
            "the env's action bounds differ between its batch rows; one controller needs one box"
        )
    return low[0], high[0]


class EnvTrajectoryModel(nn.Module):
    """Score control sequences by rolling out a batch-unlocked torchrl env.

    For a state tensordict of batch size ``(B,)`` and controls ``U: (B, N, H, nu)``, each state is
    repeated for the ``N`` samples, the env is stepped ``H`` times on all ``B * N`` rows at once,
    and the cost of a sample is minus its summed reward. As in torchrl's planners, the reward of
    the step that first reports ``done`` counts and every later reward of that sample does not.
    A NaN reward makes the sample's cost NaN, which the controller treats as invalid (weight 0).

    Parameters
    ----------
    env : torchrl.envs.EnvBase
        A batch-unlocked env (``env.batch_locked`` is False) with ``batch_size=()``: a world model
        (``ModelBasedEnvBase``) or a stateless simulator whose tensordict carries the whole state.
    reward_key : NestedKey
        Where a step writes its reward, under ``"next"``.
    action_key : NestedKey
        Where the env reads the action.
    checked : bool
        Step with :meth:`EnvBase.step` (its per-call shape checks and ``done`` completion) instead
        of the env's own ``_step`` transition. The default ``False`` calls ``_step``: the same
        transition (transforms of a ``TransformedEnv`` included) without the per-call checks
        (docs/design.md, "torchrl"); a missing ``done`` entry then counts as not done.

    Examples
    --------
    >>> import torch
    >>> from torchrl.envs import PendulumEnv
    >>> from torch_lpmppi.integrations.torchrl import EnvTrajectoryModel
    >>> env = PendulumEnv()
    >>> model = EnvTrajectoryModel(env)
    >>> state = env.reset(env.gen_params(batch_size=[2]))
    >>> model(state, torch.zeros(2, 5, 10, 1)).shape
    torch.Size([2, 5])
    """

    def __init__(
        self,
        env: EnvBase,
        reward_key: NestedKey = "reward",
        action_key: NestedKey = "action",
        checked: bool = False,
    ):
        super().__init__()
        if not isinstance(env, EnvBase):
            raise ValueError(f"env must be a torchrl EnvBase, got {type(env).__name__}")
        if env.batch_locked:
            raise ValueError(
                "env is batch_locked: planning needs an env that steps any batch of states "
                "(a ModelBasedEnvBase or a stateless env)"
            )
        if env.batch_size != torch.Size([]):
            raise ValueError(
                f"env has batch_size={tuple(env.batch_size)}; planning steps it on a flat batch "
                "of B * N imagined states, so build the planning env with batch_size=() "
                "(as torchrl's planners need)"
            )
        self.env = env
        self.reward_key = unravel_key(reward_key)
        self.action_key = unravel_key(action_key)
        self.done_keys = _done_keys(env)
        self.checked = bool(checked)
        self.action_shape = tuple(env.action_spec.shape[len(env.batch_size) :])

    def forward(self, state: TensorDictBase, U: torch.Tensor) -> torch.Tensor:
        if U.ndim != 4 or state.batch_size.numel() != U.shape[0] or len(state.batch_size) != 1:
            raise ValueError(
                "state must have batch size (B,) and U shape (B, N, H, nu), "
                f"got {tuple(state.batch_size)} and {tuple(U.shape)}"
            )
        B, N, H, _ = U.shape
        td = state.unsqueeze(1).expand(B, N).reshape(B * N).clone(False)
        controls = U.reshape(B * N, H, *self.action_shape).to(self.env.action_spec.dtype)
        total = torch.zeros(B * N, dtype=U.dtype, device=U.device)
        alive = torch.ones(B * N, dtype=torch.bool, device=U.device)
        for h in range(H):
            td.set(self.action_key, controls[:, h])
            td = self.env.step(td).get("next") if self.checked else self.env._step(td)
            reward = td.get(self.reward_key).reshape(B * N, -1).sum(dim=1).to(U)
            total = total + torch.where(alive, reward, torch.zeros_like(reward))
            for key in self.done_keys:
                flag = td.get(key, None)
                if flag is not None:
                    alive = alive & ~flag.reshape(B * N, -1).any(dim=1)
        return -total.reshape(B, N)


def _reset_rows(controller: MPPI, tensordict: TensorDictBase, batch: int) -> None:
    """Reset the warm start of the rows whose ``is_init`` flag is set."""
    flag = tensordict.get("is_init", None)
    if flag is None:
        return
    rows = flag.reshape(batch, -1).any(dim=1).to(controller.nominal.device)
    if bool(rows.all()):
        controller.reset()
    elif bool(rows.any()):
        controller.reset(rows=rows)


class LPMPPIPlanner(MPCPlannerBase):
    """MPPI with this library's samplers as a torchrl planner.

    Plans through a batch-unlocked torchrl env (see :class:`EnvTrajectoryModel`) with
    :class:`torch_lpmppi.MPPI`: ``optim_steps`` importance-weighted updates of a nominal control
    sequence from ``num_candidates`` samples drawn by ``sampler`` (white noise, LP-MPPI's
    :class:`~torch_lpmppi.LowPass`, ...), bounded by the env's action spec. The weights are
    ``softmax(-cost / temperature)`` with cost = minus the horizon's summed reward.

    Unlike torchrl's ``MPPIPlanner``, the plan is kept between calls and shifted by one step
    (a receding-horizon warm start) unless ``warm_start=False``; rows whose input carries
    ``is_init = True`` start from the initial plan again. Note that ``temperature`` divides the
    cost here, where torchrl's planner multiplies the advantage.

    Parameters
    ----------
    env : torchrl.envs.EnvBase
        The batch-unlocked env to plan through, ``batch_size=()`` (its specs give the keys, the
        action shape and the bounds). The env the agent acts in may be another one, e.g. a
        batched real env.
    planning_horizon : int
        ``H``, steps per sampled sequence.
    num_candidates : int
        ``N``, sequences sampled per problem and update.
    sampler : torch_lpmppi.Sampler, optional
        The perturbation family; default :class:`~torch_lpmppi.White` ``(1.0)``.
    temperature : float
        Softmax temperature ``lambda > 0`` in reward units.
    optim_steps : int
        Updates per call.
    batch_size : int, optional
        Number of problems ``B`` per call (the flattened batch of the input tensordict);
        default 1.
    warm_start : bool
        Keep and shift the plan between calls (default), or start every call afresh.
    seed : int, optional
        Seeds the sampler's generator.
    checked : bool
        See :class:`EnvTrajectoryModel`.
    reward_key, action_key : NestedKey
        The env's reward and action entries.
    **controller_kwargs
        Passed to :class:`torch_lpmppi.MPPI` (e.g. ``include_nominal``, ``u_init``).

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> from torchrl.envs import PendulumEnv
    >>> from torch_lpmppi.integrations.torchrl import LPMPPIPlanner
    >>> env = PendulumEnv()
    >>> planner = LPMPPIPlanner(env, planning_horizon=20, num_candidates=64, temperature=1.0,
    ...                         sampler=lp.LowPass(1.0, cutoff_hz=2.0, order=2, dt=0.05), seed=0)
    >>> td = env.rollout(3, planner)
    >>> td["action"].shape
    torch.Size([3, 1])
    """

    def __init__(
        self,
        env: EnvBase,
        planning_horizon: int,
        num_candidates: int,
        *,
        sampler: Sampler | None = None,
        temperature: float = 1.0,
        optim_steps: int = 1,
        batch_size: int | None = None,
        warm_start: bool = True,
        seed: int | None = None,
        checked: bool = False,
        reward_key: NestedKey = ("next", "reward"),
        action_key: NestedKey = "action",
        **controller_kwargs,
    ):
        super().__init__(env=env, action_key=action_key)
        reward_key = unravel_key(reward_key)
        if isinstance(reward_key, tuple) and reward_key[0] == "next":
            reward_key = unravel_key(reward_key[1:])
        self.model = EnvTrajectoryModel(
            env, reward_key=reward_key, action_key=action_key, checked=checked
        )
        self.nu = max(1, math.prod(self.model.action_shape))
        self.batch = 1 if batch_size is None else int(batch_size)
        u_min, u_max = _bounds(env, self.nu)
        for name in ("u_min", "u_max"):
            if name in controller_kwargs:
                raise ValueError(f"{name} comes from the env's action spec; bound the spec instead")
        self.controller = MPPI(
            model=self.model,
            nu=self.nu,
            horizon=planning_horizon,
            num_samples=num_candidates,
            sampler=sampler,
            temperature=temperature,
            iterations=optim_steps,
            batch_size=self.batch,
            u_min=u_min,
            u_max=u_max,
            seed=seed,
            dtype=env.action_spec.dtype,
            device=env.device,
            **controller_kwargs,
        )
        self.warm_start = bool(warm_start)
        self.state_keys = list(self.in_keys)

    def planning(self, td: TensorDictBase) -> torch.Tensor:
        batch_shape = td.batch_size
        if batch_shape.numel() != self.batch:
            raise ValueError(
                f"the planner was built for batch_size={self.batch} problems but got a tensordict "
                f"of batch size {tuple(batch_shape)}; "
                f"build it with batch_size={batch_shape.numel()}"
            )
        if self.warm_start:
            _reset_rows(self.controller, td, self.batch)
        else:
            self.controller.reset()
        state = td.select(*self.state_keys).reshape(self.batch)
        result = self.controller.plan(state)
        if self.warm_start:
            self.controller.shift(1)
        return result.controls[:, 0].reshape(*batch_shape, *self.model.action_shape)


class ControllerPolicy(TensorDictModuleBase):
    """A controller of this library as a TensorDict policy (e.g. for torchrl collectors).

    Reads ``observation_key`` (flattened to ``(B, nx)``), calls the controller (plan, first
    control, receding-horizon shift) and writes ``action_key``. Rows whose input carries
    ``is_init = True`` (torchrl's ``InitTracker`` transform) have their plan reset first, so the
    collector's build-time call and each episode start leave no stale warm start; without an
    ``InitTracker`` the caller resets the controller itself.

    Parameters
    ----------
    controller : torch_lpmppi.MPPI
        Any controller of this library, in the step form (``dynamics``, ``running_cost`` on the
        observation) or the trajectory form.
    observation_key : NestedKey
        The entry the controller plans from.
    action_key : NestedKey
        The entry the action is written to.
    action_shape : sequence of int, optional
        Shape of one action; default ``(nu,)``.

    Examples
    --------
    >>> import torch, torch_lpmppi as lp
    >>> from tensordict import TensorDict
    >>> from torch_lpmppi.integrations.torchrl import ControllerPolicy
    >>> f = lambda x, u: x + 0.1 * torch.cat([x[:, 1:], u], dim=1)
    >>> c = lambda x, u: x[:, 0] ** 2 + 0.01 * u[:, 0] ** 2
    >>> ctrl = lp.MPPI(f, c, nu=1, horizon=10, num_samples=32, batch_size=2, seed=0)
    >>> policy = ControllerPolicy(ctrl)
    >>> td = TensorDict(
    ...     {"observation": torch.ones(2, 2), "is_init": torch.ones(2, 1, dtype=torch.bool)}, [2]
    ... )
    >>> td = policy(td)
    >>> td["action"].shape
    torch.Size([2, 1])
    """

    def __init__(
        self,
        controller: MPPI,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        action_shape: Sequence[int] | None = None,
    ):
        super().__init__()
        if not isinstance(controller, MPPI):
            raise ValueError(
                f"controller must be a torch_lpmppi controller, got {type(controller).__name__}"
            )
        if controller.u_per_command != 1:
            raise ValueError(
                "ControllerPolicy applies one control per call; the controller has "
                f"u_per_command={controller.u_per_command}"
            )
        self.controller = controller
        self.in_keys = [unravel_key(observation_key)]
        self.out_keys = [unravel_key(action_key)]
        self.action_shape = (controller.nu,) if action_shape is None else tuple(action_shape)
        if math.prod(self.action_shape) != controller.nu:
            raise ValueError(
                f"action_shape={self.action_shape} does not hold nu={controller.nu} controls"
            )
        self._warned = False

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch_shape = tensordict.batch_size
        B = self.controller.batch_size
        if batch_shape.numel() != B:
            raise ValueError(
                f"the controller has batch_size={B} but the tensordict has batch size "
                f"{tuple(batch_shape)}"
            )
        if "is_init" not in tensordict.keys() and not self._warned:
            warnings.warn(
                "ControllerPolicy: the input has no 'is_init' entry, so episode starts cannot "
                "reset the warm start; append torchrl's InitTracker transform to the env, or call "
                "policy.controller.reset()",
                stacklevel=2,
            )
            self._warned = True
        _reset_rows(self.controller, tensordict, B)
        obs = tensordict.get(self.in_keys[0]).reshape(B, -1).to(self.controller.nominal.dtype)
        action = self.controller(obs)
        tensordict.set(self.out_keys[0], action.reshape(*batch_shape, *self.action_shape))
        return tensordict
