"""World models for the planner: torch-native dynamics and (lazily imported) MuJoCo.

``torch_lpmppi.models.MujocoModel`` is resolved on first access, so importing the package does
not need gymnasium or mujoco.
"""

from .car import CarParams, SingleTrackCar, TireParams
from .pendulum import Pendulum
from .track import OvalTrack

__all__ = ["Pendulum", "SingleTrackCar", "CarParams", "TireParams", "OvalTrack", "MujocoModel"]


def __getattr__(name):
    if name == "MujocoModel":
        from .mujoco import MujocoModel

        return MujocoModel
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
