"""World models for the planner: torch-native dynamics and (lazily imported) MuJoCo.

:class:`TrajectoryModel` is the protocol every trajectory model meets (what
``MPPI(model=...)`` calls).

``torch_lpmppi.models.MujocoModel``, ``QuadrupedEnv`` and ``QuadrupedModel`` are resolved on first
access, so importing the package does not need gymnasium or mujoco.
"""

from .car import CarParams, SingleTrackCar, TireParams
from .pendulum import Pendulum
from .protocol import TrajectoryModel
from .track import OvalTrack

__all__ = [
    "Pendulum",
    "SingleTrackCar",
    "CarParams",
    "TireParams",
    "OvalTrack",
    "MujocoModel",
    "QuadrupedEnv",
    "QuadrupedModel",
    "TrajectoryModel",
]


def __getattr__(name):
    if name == "MujocoModel":
        from .mujoco import MujocoModel

        return MujocoModel
    if name in ("QuadrupedEnv", "QuadrupedModel"):
        from . import quadruped

        return getattr(quadruped, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
