"""World models for the planner: torch-native dynamics and (lazily imported) MuJoCo."""

from .car import CarParams, SingleTrackCar, TireParams
from .pendulum import Pendulum
from .track import OvalTrack

__all__ = ["Pendulum", "SingleTrackCar", "CarParams", "TireParams", "OvalTrack"]
