"""What is run over the tasks: the studies and their registry.

:data:`STUDIES` maps a name to a :class:`~experiments.studies.base.Study` object; the runner, the
report and the CLI only go through it (adding a study is one module and one line here).
:func:`build_plan` is the engine's plan factory (``"experiments.studies:build_plan"``), so that
worker processes rebuild a study's plan from its name and JSON config.
"""

from __future__ import annotations

from typing import Any, Mapping

from experiments.engine import Plan
from experiments.studies.arm import ArmStudy
from experiments.studies.base import Study, StudyConfig
from experiments.studies.gym import GymStudy
from experiments.studies.overhead import OverheadStudy
from experiments.studies.quadruped import QuadrupedStudy
from experiments.studies.racing import RacingStudy
from experiments.studies.smoothness import SmoothnessStudy

__all__ = ["STUDIES", "Study", "StudyConfig", "get_study", "build_plan"]

STUDIES: dict[str, Study] = {
    s.name: s
    for s in (
        GymStudy(),
        SmoothnessStudy(),
        OverheadStudy(),
        RacingStudy(),
        ArmStudy(),
        QuadrupedStudy(),
    )
}


def get_study(name: str) -> Study:
    """The registered study ``name``; ValueError naming the known ones otherwise."""
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; known: {list(STUDIES)}")
    return STUDIES[name]


def build_plan(study: str, config: Mapping[str, Any]) -> Plan:
    """Engine plan factory: the plan of ``study`` for its JSON ``config`` (as recorded in a
    ``config.json``: see :meth:`~experiments.studies.base.StudyConfig.from_record`)."""
    s = get_study(study)
    return s.plan(s.Config.from_record(config))
