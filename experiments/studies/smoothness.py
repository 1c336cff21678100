"""The ``smoothness`` study: tuned methods on Ant-v5 at H=15, N=100; MSSD and MSGFD of the applied
controls per method (the paper's Table "smoothness") and a figure of the controls.

Same engine and tables as :mod:`experiments.studies.gym` (a one-cell grid with the controls kept);
with equal tuning settings it reuses the gym study's tuning studies on a shared storage.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from experiments.engine import Plan
from experiments.studies.gym import GymConfig, make_plan

__all__ = ["SmoothnessConfig", "build_plan"]


@dataclass
class SmoothnessConfig(GymConfig):
    """Tuned methods on one (H, N) cell, applied controls stored.

    Preset ``paper``: Ant-v5, H=15, N=100, 100 TPE trials per method (as the gym paper preset, so a
    shared storage tunes once), 10 evaluation episodes of 1000 steps per method.
    """

    study: ClassVar[str] = "smoothness"
    envs: tuple = ("Ant-v5",)
    horizons: tuple = (15,)
    num_samples: tuple = (100,)
    eval_seeds: int = 10
    store_actions: bool = True

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(envs=("HalfCheetah-v5",), horizons=(10,), num_samples=(10,), eval_seeds=1, episode_steps=30,
                      tune_trials=3, tune_horizon=10, tune_num_samples=10, startup_trials=2,
                      heartbeat_interval=5, grace_period=15),
    }


def build_plan(config: dict) -> Plan:
    """Engine factory: ``"experiments.studies.smoothness:build_plan"``."""
    return make_plan(SmoothnessConfig.from_dict(config))
