"""The studies: ``gym``, ``smoothness``, ``quadruped`` (tune + grid on the engine) and ``overhead`` (timing).

:data:`STUDIES` maps a name to its config class; :func:`experiments.runner.run_study` runs one.
"""

from experiments.studies.gym import GymConfig
from experiments.studies.overhead import OverheadConfig
from experiments.studies.quadruped import QuadrupedConfig
from experiments.studies.smoothness import SmoothnessConfig

STUDIES = {"gym": GymConfig, "smoothness": SmoothnessConfig, "overhead": OverheadConfig, "quadruped": QuadrupedConfig}

__all__ = ["STUDIES", "GymConfig", "SmoothnessConfig", "OverheadConfig", "QuadrupedConfig"]
