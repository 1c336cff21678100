"""Gymnasium MuJoCo environments as an exact, threaded trajectory model for MPPI.

* :class:`MujocoModel` (:mod:`.model`): batched rollouts from full physics states, costs
  ``J = -sum rewards`` and per-step rewards equal to ``env.step``'s.
* :mod:`.rewards`: the reward terms of each supported environment family
  (:class:`~.rewards.RewardTerms` and one subclass per family), :data:`SUPPORTED_ENVS`.
* :func:`gym_make` lives in :mod:`torch_lpmppi.models.gym_env` (re-exported here), which code that
  only needs environments can import without this package.

Importing this package needs neither gymnasium nor mujoco; making a model does.
"""

from ..gym_env import gym_make
from .model import MujocoModel
from .rewards import SUPPORTED_ENVS, RewardTerms, terms_for

__all__ = ["MujocoModel", "SUPPORTED_ENVS", "RewardTerms", "terms_for", "gym_make"]
