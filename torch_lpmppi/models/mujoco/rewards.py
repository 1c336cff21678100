"""The reward terms of Gymnasium's MuJoCo ``*-v5`` environments, one small object per family.

Every supported environment rewards a step ``a_k`` (taken from state ``s_k`` to ``s_{k+1}``) as

    r_k = forward_reward_weight * (x_{k+1} - x_k) / dt
          + healthy_reward * healthy(s_{k+1})
          - ctrl_cost_weight * |a_k|^2
          - contact_cost_k

and (with ``terminate_when_unhealthy``) terminates after a step whose new state is unhealthy.
The families differ only in

* the **position of progress** ``x``: ``qpos[0]`` (HalfCheetah, Hopper, Walker2d, Swimmer), the
  x of a body's ``xpos`` (Ant) or of the mass-weighted centre of mass of ``xipos`` (Humanoid);
* the **health conditions** (none for HalfCheetah and Swimmer);
* the **contact cost** (Ant and Humanoid, from ``cfrc_ext``);
* which **derived quantities** of ``MjData`` they read after ``mj_step``
  (:attr:`RewardTerms.derived`: ``xpos``, ``xipos``, ``cfrc_ext``), which tells the simulation in
  :class:`~torch_lpmppi.models.mujoco.MujocoModel` what it has to record.

Each class below states those facts for one family (read from Gymnasium's v5 sources) and reads
its weights and ranges back from an environment instance, so that every ``gymnasium.make``
kwarg is honoured. Only the exact Gymnasium classes are modelled: a user subclass may change the
reward, so :func:`terms_for` refuses it.

Array arguments carry any leading batch shape ``(...)`` (in the model: ``(M, H)``, with
``M = B * N`` samples and ``H`` steps); ``nq``, ``nv``, ``nu`` and ``nbody`` are the model's sizes.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field, fields
from typing import ClassVar, Mapping

import numpy as np

__all__ = [
    "RewardTerms",
    "HalfCheetahTerms",
    "SwimmerTerms",
    "HopperTerms",
    "Walker2dTerms",
    "AntTerms",
    "HumanoidTerms",
    "FAMILIES",
    "SUPPORTED_ENVS",
    "terms_for",
]

_RANGE = "tuple[float, float]"
_CONVERT = {"float": float, "bool": bool, _RANGE: lambda v: (float(v[0]), float(v[1]))}


@dataclass(frozen=True)
class RewardTerms:
    """Forward progress along ``qpos[0]`` minus a quadratic control cost (the base family).

    Parameters
    ----------
    forward_reward_weight : float
        Weight of the forward velocity ``(x_{k+1} - x_k) / dt``.
    ctrl_cost_weight : float
        Weight of ``|a_k|^2`` (the action as given, unclipped, as in ``env.step``).

    Attributes
    ----------
    env_id : str
        The Gymnasium id of the family (class attribute).
    env_class : (str, str)
        Module (under ``gymnasium.envs.mujoco``) and name of the exact environment class.
    derived : tuple of str
        ``MjData`` fields the reward reads after ``mj_step`` + ``mj_rnePostConstraint`` (empty:
        the new state's ``qpos``/``qvel`` suffice).
    """

    forward_reward_weight: float
    ctrl_cost_weight: float

    env_id: ClassVar[str] = ""
    env_class: ClassVar[tuple[str, str]] = ("", "")
    derived: ClassVar[tuple[str, ...]] = ()

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def gym_class(cls) -> type:
        """The exact Gymnasium environment class this family models (imports gymnasium)."""
        module, name = cls.env_class
        return getattr(importlib.import_module(f"gymnasium.envs.mujoco.{module}"), name)

    @classmethod
    def from_env(cls, env) -> "RewardTerms":
        """Read every field from a made environment (Gymnasium stores kwarg ``k`` as ``_k``).

        Parameters
        ----------
        env : gymnasium.Env
            An instance (wrapped or not) of :meth:`gym_class`.

        Returns
        -------
        RewardTerms
            The terms with the environment's weights and ranges.
        """
        u = env.unwrapped
        kwargs = {
            f.name: _CONVERT[f.type](getattr(u, "_" + f.name))
            for f in fields(cls)
            if f.type in _CONVERT
        }
        return cls(**kwargs, **cls._from_model(u))

    @classmethod
    def _from_model(cls, u) -> dict:
        """Fields that are not ``gymnasium.make`` kwargs, read from the unwrapped env (none)."""
        return {}

    # -- the reward ------------------------------------------------------------------------
    def position(self, qpos: np.ndarray, derived: Mapping[str, np.ndarray]) -> np.ndarray:
        """Position of progress ``x`` of states.

        Parameters
        ----------
        qpos : (..., nq) ndarray
            Generalised positions of the states.
        derived : mapping from str to ndarray
            The fields of :attr:`derived` as ``mj_step`` left them, each ``(..., nbody, 3 or 6)``.

        Returns
        -------
        (...) ndarray
        """
        return qpos[..., 0]

    def contact_cost(self, derived: Mapping[str, np.ndarray]) -> np.ndarray | None:
        """Contact cost of steps from their derived fields, or ``None`` without one.

        Parameters
        ----------
        derived : mapping from str to ndarray
            The fields of :attr:`derived`, each ``(..., nbody, 3 or 6)``.

        Returns
        -------
        (...) ndarray or None
        """
        return None

    def step_rewards(self, x_prev, x, dt: float, actions, qpos, qvel, derived):
        """Rewards and termination flags of steps, exactly as ``env.step`` computes them.

        Parameters
        ----------
        x_prev, x : (...) ndarray
            Position of progress before and after each step (see :meth:`position`).
        dt : float
            The environment's step ``frame_skip * timestep``.
        actions : (..., nu) ndarray
            The actions as given to ``env.step``.
        qpos : (..., nq) ndarray
            ``qpos`` of the state after each step.
        qvel : (..., nv) ndarray
            ``qvel`` of the state after each step.
        derived : mapping from str to ndarray
            :attr:`derived` fields of each step, each ``(..., nbody, 3 or 6)``.

        Returns
        -------
        reward : (...) float64 ndarray
        terminated : (...) bool ndarray
        """
        reward = self.forward_reward_weight * ((x - x_prev) / dt)
        reward -= self.ctrl_cost_weight * np.sum(np.square(actions), axis=-1)
        contact = self.contact_cost(derived)
        if contact is not None:
            reward -= contact
        return reward, np.zeros(reward.shape, dtype=bool)


@dataclass(frozen=True)
class HalfCheetahTerms(RewardTerms):
    """``HalfCheetah-v5``: forward progress of ``qpos[0]`` minus the control cost."""

    env_id: ClassVar[str] = "HalfCheetah-v5"
    env_class: ClassVar[tuple[str, str]] = ("half_cheetah_v5", "HalfCheetahEnv")


@dataclass(frozen=True)
class SwimmerTerms(RewardTerms):
    """``Swimmer-v5``: forward progress of ``qpos[0]`` minus the control cost."""

    env_id: ClassVar[str] = "Swimmer-v5"
    env_class: ClassVar[tuple[str, str]] = ("swimmer_v5", "SwimmerEnv")


@dataclass(frozen=True)
class _HealthTerms(RewardTerms):
    """A family with a health reward and (optionally) termination when unhealthy: adds
    ``healthy_reward * healthy(s_{k+1})`` to each step and terminates after an unhealthy one.

    Parameters
    ----------
    healthy_reward : float
        Reward of every step that ends in a healthy state.
    terminate_when_unhealthy : bool
        Whether a step that ends in an unhealthy state terminates the episode.
    healthy_z_range : (float, float)
        Range of the height the state must keep.
    """

    healthy_reward: float
    terminate_when_unhealthy: bool
    healthy_z_range: tuple[float, float]

    def healthy(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Health flags of states.

        Parameters
        ----------
        qpos : (..., nq) ndarray
        qvel : (..., nv) ndarray

        Returns
        -------
        (...) bool ndarray
        """
        raise NotImplementedError

    def step_rewards(self, x_prev, x, dt, actions, qpos, qvel, derived):
        reward, _ = super().step_rewards(x_prev, x, dt, actions, qpos, qvel, derived)
        healthy = self.healthy(qpos, qvel)
        reward += self.healthy_reward * healthy
        terminated = ~healthy if self.terminate_when_unhealthy else np.zeros_like(healthy)
        return reward, terminated


@dataclass(frozen=True)
class HopperTerms(_HealthTerms):
    """``Hopper-v5``: healthy while ``z = qpos[1]``, the angle ``qpos[2]`` and every other state
    component ``(qpos[2:], qvel)`` lie strictly inside their ranges."""

    healthy_angle_range: tuple[float, float]
    healthy_state_range: tuple[float, float]

    env_id: ClassVar[str] = "Hopper-v5"
    env_class: ClassVar[tuple[str, str]] = ("hopper_v5", "HopperEnv")

    def healthy(self, qpos, qvel):
        (zlo, zhi), (alo, ahi) = self.healthy_z_range, self.healthy_angle_range
        slo, shi = self.healthy_state_range
        z, angle = qpos[..., 1], qpos[..., 2]
        rest = np.concatenate([qpos[..., 2:], qvel], axis=-1)
        in_range = ((slo < rest) & (rest < shi)).all(-1)
        return (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi) & in_range


@dataclass(frozen=True)
class Walker2dTerms(_HealthTerms):
    """``Walker2d-v5``: healthy while ``z = qpos[1]`` and the angle ``qpos[2]`` lie strictly
    inside their ranges."""

    healthy_angle_range: tuple[float, float]

    env_id: ClassVar[str] = "Walker2d-v5"
    env_class: ClassVar[tuple[str, str]] = ("walker2d_v5", "Walker2dEnv")

    def healthy(self, qpos, qvel):
        (zlo, zhi), (alo, ahi) = self.healthy_z_range, self.healthy_angle_range
        z, angle = qpos[..., 1], qpos[..., 2]
        return (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi)


@dataclass(frozen=True)
class AntTerms(_HealthTerms):
    """``Ant-v5``: progress of ``xpos[main_body, 0]``; healthy while ``(qpos, qvel)`` is finite and
    ``zlo <= qpos[2] <= zhi`` (closed); contact cost
    ``contact_cost_weight * sum(clip(cfrc_ext, *contact_force_range)^2)``.

    Parameters
    ----------
    contact_cost_weight : float
    contact_force_range : (float, float)
        Per-component clip of ``cfrc_ext`` before squaring.
    main_body : int
        Body id whose ``xpos`` gives the forward velocity (the env's ``main_body``, resolved).
    """

    contact_cost_weight: float
    contact_force_range: tuple[float, float]
    main_body: int

    env_id: ClassVar[str] = "Ant-v5"
    env_class: ClassVar[tuple[str, str]] = ("ant_v5", "AntEnv")
    derived: ClassVar[tuple[str, ...]] = ("xpos", "cfrc_ext")

    @classmethod
    def _from_model(cls, u) -> dict:
        return {"main_body": int(u.model.body(u._main_body).id)}

    def position(self, qpos, derived):
        return derived["xpos"][..., self.main_body, 0]

    def healthy(self, qpos, qvel):
        zlo, zhi = self.healthy_z_range
        finite = np.isfinite(qpos).all(-1) & np.isfinite(qvel).all(-1)
        return finite & (zlo <= qpos[..., 2]) & (qpos[..., 2] <= zhi)

    def contact_cost(self, derived):
        lo, hi = self.contact_force_range
        forces = np.clip(derived["cfrc_ext"], lo, hi)
        return self.contact_cost_weight * np.sum(np.square(forces), axis=(-2, -1))


@dataclass(frozen=True)
class HumanoidTerms(_HealthTerms):
    """``Humanoid-v5``: progress of the x of the mass-weighted centre of mass of ``xipos``;
    healthy while ``zlo < qpos[2] < zhi``; contact cost
    ``clip(contact_cost_weight * sum(cfrc_ext^2), *contact_cost_range)``. (Its control cost reads
    ``data.ctrl``, which ``env.step`` sets to the action: the same number.)

    Parameters
    ----------
    contact_cost_weight : float
    contact_cost_range : (float, float)
        Clip of the total contact cost.
    body_mass : (nbody,) ndarray
        The model's body masses (read from the env's ``MjModel``).
    """

    contact_cost_weight: float
    contact_cost_range: tuple[float, float]
    body_mass: np.ndarray = field(compare=False, repr=False)

    env_id: ClassVar[str] = "Humanoid-v5"
    env_class: ClassVar[tuple[str, str]] = ("humanoid_v5", "HumanoidEnv")
    derived: ClassVar[tuple[str, ...]] = ("xipos", "cfrc_ext")

    @classmethod
    def _from_model(cls, u) -> dict:
        return {"body_mass": np.array(u.model.body_mass, dtype=np.float64)}

    def position(self, qpos, derived):
        xipos_x = derived["xipos"][..., 0]  # (..., nbody)
        return xipos_x @ self.body_mass / self.body_mass.sum()

    def healthy(self, qpos, qvel):
        zlo, zhi = self.healthy_z_range
        return (zlo < qpos[..., 2]) & (qpos[..., 2] < zhi)

    def contact_cost(self, derived):
        lo, hi = self.contact_cost_range
        cost = self.contact_cost_weight * np.sum(np.square(derived["cfrc_ext"]), axis=(-2, -1))
        return np.clip(cost, lo, hi)


#: The supported families, one per Gymnasium v5 environment class.
FAMILIES: tuple[type[RewardTerms], ...] = (
    AntTerms,
    HumanoidTerms,
    HalfCheetahTerms,
    HopperTerms,
    Walker2dTerms,
    SwimmerTerms,
)
#: Gymnasium ids :class:`~torch_lpmppi.models.mujoco.MujocoModel` models exactly.
SUPPORTED_ENVS: tuple[str, ...] = tuple(t.env_id for t in FAMILIES)


def terms_for(env) -> RewardTerms:
    """The reward terms of a made Gymnasium MuJoCo environment.

    Parameters
    ----------
    env : gymnasium.Env
        A made environment (wrapped or not).

    Returns
    -------
    RewardTerms
        The family's terms, with the environment's weights and ranges.

    Raises
    ------
    ValueError
        If the environment's class is not exactly one of the supported Gymnasium classes: a
        subclass of one (its reward may differ, so it is refused rather than modelled with the
        parent's reward) or another environment.
    """
    cls = type(env.unwrapped)
    for terms in FAMILIES:
        if cls is terms.gym_class():
            return terms.from_env(env)
    name = f"{cls.__module__}.{cls.__qualname__}"
    for terms in FAMILIES:
        parent = terms.gym_class()
        if issubclass(cls, parent):
            raise ValueError(
                f"env class {name} subclasses Gymnasium's {parent.__name__} ({terms.env_id}) and "
                f"may compute another reward, so MujocoModel does not model it; supported are the "
                f"exact classes of "
                f"{', '.join(SUPPORTED_ENVS)} (with any gymnasium.make kwargs)"
            )
    raise ValueError(
        f"env class {name} is a MuJoCo environment without a reward model here; supported: "
        f"{', '.join(SUPPORTED_ENVS)} (or their entry points with other kwargs)"
    )
