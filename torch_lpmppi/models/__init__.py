"""World models for the planner: torch-native dynamics and (lazily imported) MuJoCo."""

from .pendulum import Pendulum

__all__ = ["Pendulum"]
