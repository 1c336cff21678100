"""Gymnasium MuJoCo rewards as torch costs on *observations*, to plan through a learned model.

A learned world model predicts observations, so its cost must be a function of them. The
forward-progress reward of ``HalfCheetah-v5`` and ``Swimmer-v5``
(:class:`~torch_lpmppi.models.mujoco.rewards.RewardTerms`),

    r_k = forward_reward_weight * (x_{k+1} - x_k) / dt - ctrl_cost_weight * |a_k|^2,

needs the position ``x = qpos[0]``, which the default observation drops
(``exclude_current_positions_from_observation=True``) and no observed velocity replaces exactly
(``(x_{k+1} - x_k) / dt`` is the mean velocity over the ``frame_skip`` substeps, not ``qvel[0]`` at
either end). With ``exclude_current_positions_from_observation=False`` the observation starts with
``x``, and over a horizon the progress terms telescope:

    sum_{k<H} r_k = forward_reward_weight * (x_H - x_0) / dt - ctrl_cost_weight * sum_k |a_k|^2.

:class:`ForwardProgressCost` is that sum as the controller's step form wants it: a running cost
``ctrl_cost_weight * |u|^2`` and a terminal cost ``-forward_reward_weight * x_H / dt``. It equals
``-sum r_k`` up to ``forward_reward_weight * x_0 / dt``, the same for every sample, so the MPPI
weights are those of the exact return. (A learned model should not see ``x`` itself: the physics
is invariant to it; see ``DynamicsEnsemble(ignore_state_dims=[0])``.)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["ForwardProgressCost"]


@dataclass(frozen=True)
class ForwardProgressCost:
    """Forward progress minus a quadratic control cost, from observations that contain ``x``.

    Parameters
    ----------
    dt : float
        The environment's step ``frame_skip * timestep``.
    forward_reward_weight, ctrl_cost_weight : float
        The reward's weights.
    x_index : int
        Index of the position of progress in the observation.

    Examples
    --------
    >>> import torch
    >>> cost = ForwardProgressCost(dt=0.05, forward_reward_weight=1.0, ctrl_cost_weight=0.1)
    >>> obs, nxt, a = torch.zeros(1, 18), torch.zeros(1, 18), torch.ones(1, 6)
    >>> nxt[0, 0] = 0.02                     # moved 2 cm forward in one step
    >>> cost.rewards(obs, a, nxt)            # 0.02 / 0.05 - 0.1 * 6
    tensor([-0.2000])
    >>> cost.running_cost(obs, a) + cost.terminal_cost(nxt) - cost.terminal_cost(obs)
    tensor([0.2000])
    """

    dt: float
    forward_reward_weight: float = 1.0
    ctrl_cost_weight: float = 0.1
    x_index: int = 0

    def __post_init__(self):
        if not float(self.dt) > 0:
            raise ValueError(f"dt must be > 0, got {self.dt!r}")
        if not (isinstance(self.x_index, int) and self.x_index >= 0):
            raise ValueError(f"x_index must be an int >= 0, got {self.x_index!r}")

    @classmethod
    def from_env(cls, env) -> "ForwardProgressCost":
        """The cost of a made ``HalfCheetah-v5`` or ``Swimmer-v5`` with the positions observed.

        Parameters
        ----------
        env : gymnasium.Env
            Made with ``exclude_current_positions_from_observation=False``.

        Raises
        ------
        ValueError
            For another family (its reward has terms this cost lacks) or an observation without
            ``x``.
        """
        from .mujoco.rewards import HalfCheetahTerms, SwimmerTerms, terms_for

        terms = terms_for(env)
        if type(terms) not in (HalfCheetahTerms, SwimmerTerms):
            raise ValueError(
                "ForwardProgressCost models HalfCheetah-v5 and Swimmer-v5 only (forward progress "
                f"and control cost); {terms.env_id} has health or contact terms"
            )
        u = env.unwrapped
        if u._exclude_current_positions_from_observation:
            raise ValueError(
                f"the observation of {terms.env_id} excludes x = qpos[0], which the reward needs: "
                "make the env with exclude_current_positions_from_observation=False"
            )
        return cls(
            dt=float(u.dt),
            forward_reward_weight=terms.forward_reward_weight,
            ctrl_cost_weight=terms.ctrl_cost_weight,
        )

    def running_cost(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``(M, nobs), (M, nu) -> (M,)``: ``ctrl_cost_weight * |u|^2``."""
        return self.ctrl_cost_weight * (u * u).sum(dim=-1)

    def terminal_cost(self, x: torch.Tensor) -> torch.Tensor:
        """``(M, nobs) -> (M,)``: ``-forward_reward_weight * x / dt`` (the telescoped progress)."""
        return -self.forward_reward_weight * x[..., self.x_index] / self.dt

    def rewards(
        self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor
    ) -> torch.Tensor:
        """Rewards of steps ``(..., nobs), (..., nu), (..., nobs) -> (...)``, as ``env.step``'s."""
        progress = (next_obs[..., self.x_index] - obs[..., self.x_index]) / self.dt
        return self.forward_reward_weight * progress - self.ctrl_cost_weight * (
            actions * actions
        ).sum(dim=-1)
