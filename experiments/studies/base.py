"""The study protocol: what the runner, the report and the CLI call, for every study alike.

A study is an object of a :class:`Study` subclass, registered in
:data:`experiments.studies.STUDIES`:

- ``Config``: its config dataclass (a :class:`StudyConfig`; presets ``smoke`` and ``paper``);
  the CLI derives its options from it;
- :meth:`Study.plan`: the work as an engine :class:`~experiments.engine.Plan` (tuning studies
  with their search spaces as Optuna distributions, grid keys evaluated once each);
- :meth:`Study.collect`: the tables of a finished plan, written to the results folder;
- :meth:`Study.render`: figures and Markdown of a results folder.

The helpers below check what several studies' configs share (task names, methods, fixed
parameters and search-space overrides against each task's dt and horizon).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Mapping, Sequence

from experiments.config import Config, Range
from experiments.engine import Plan
from experiments.methods import (
    METHOD_NAMES,
    Context,
    build_controller,
    check_settings,
    get_method,
    legacy_settings,
    normalize_range,
    resolve_params,
    search_space,
)
from experiments.tasks import get_task

__all__ = [
    "Study",
    "StudyConfig",
    "UnfinishedRun",
    "check_envs",
    "check_methods",
    "check_fixed_params",
    "check_search_space",
    "controller_for",
]


class UnfinishedRun(ValueError):
    """A results folder whose run has not finished: no result table yet (a long run between
    slices). ``report`` on a folder of studies skips such a folder and says so."""


@dataclass
class StudyConfig(Config):
    """Fields every study has: how the engine's workers keep their trials alive, and the planner
    settings that differ from the library's defaults."""

    heartbeat_interval: Annotated[int, Range(1)] = 30
    """Seconds between heartbeats of a running trial."""
    grace_period: Annotated[int, Range(2)] = 120
    """A RUNNING trial without heartbeat for this long is failed (its worker died) and redone."""
    planner_settings: dict = field(default_factory=dict)
    """JSON {method: {keyword: value}}: planner settings other than the library's defaults, for
    every planner of that method; sampler keywords under "sampler" (e.g. {"MPPI": {"shift_fill":
    "repeat"}}, {"LP-MPPI": {"sampler": {"truncate": true}}}). Recorded in config.json, so results
    replay whatever the library's defaults become."""

    def validate(self):
        if self.grace_period <= self.heartbeat_interval:
            raise ValueError(
                f"grace_period must be > heartbeat_interval={self.heartbeat_interval}, "
                f"got {self.grace_period}"
            )
        self.planner_settings = check_settings(self.planner_settings)

    @classmethod
    def from_record(cls, values: Mapping[str, Any]):
        """The config recorded in a results folder's ``config.json`` (its ``"config"``).

        A record without ``planner_settings`` is from before the field existed: its planners ran
        with :data:`experiments.methods.LEGACY_SETTINGS` (the MPPI family with
        ``shift_fill="repeat"``), which it gets here, so it replays and resumes as it ran.
        """
        values = dict(values)
        if "planner_settings" not in values and "planner_settings" in cls.field_names():
            methods = values.get("methods", METHOD_NAMES)
            if not isinstance(methods, (list, tuple)):
                methods = METHOD_NAMES
            values["planner_settings"] = legacy_settings(methods)
        return cls.from_dict(values)


class Study(ABC):
    """One study: config, plan, collect, render.

    Attributes
    ----------
    name : str
        Registry name (``python -m experiments run NAME``).
    about : str
        One line for ``--help`` and ``list``.
    Config : type
        Its :class:`StudyConfig` dataclass.
    max_workers : int or None
        Largest number of local workers that makes sense (1 for a timing study); None: any.
    """

    name: ClassVar[str]
    about: ClassVar[str]
    Config: ClassVar[type]
    max_workers: ClassVar[int | None] = None

    def config(
        self,
        preset: str = "smoke",
        overrides: Mapping[str, Any] | None = None,
        envs: Sequence[str] | None = None,
        methods: Sequence[str] | None = None,
    ):
        """The validated config of ``preset`` with field ``overrides``, tasks and methods
        replaced."""
        if preset not in self.Config.PRESETS:
            raise ValueError(
                f"unknown preset {preset!r} for study {self.name!r}; "
                f"known: {list(self.Config.PRESETS)}"
            )
        values = {**self.Config.PRESETS[preset], **dict(overrides or {})}
        if envs:
            values = self.with_envs(values, list(envs))
        if methods:
            if "methods" not in self.Config.field_names():
                raise ValueError(f"study {self.name!r} has no method choice")
            values["methods"] = list(methods)
        return self.Config.from_dict(values)

    def takes_envs(self) -> bool:
        """Whether ``--env`` (:meth:`with_envs`) applies to this study."""
        return "envs" in self.Config.field_names()

    def with_envs(self, values: dict[str, Any], envs: list[str]) -> dict[str, Any]:
        """Config values with the tasks replaced by ``envs`` (``--env``)."""
        if "envs" not in self.Config.field_names():
            raise ValueError(f"study {self.name!r} runs a fixed task; it takes no --env")
        return {**values, "envs": envs}

    @abstractmethod
    def plan(self, cfg) -> Plan:
        """The engine plan of ``cfg`` (built in every worker process)."""

    @abstractmethod
    def collect(self, cfg, storage, out_dir: str):
        """Write the tables of the finished plan to ``out_dir``; returns the main table
        (DataFrame)."""

    @abstractmethod
    def render(self, results_dir: str, name: str, out: str) -> list[str]:
        """Render the results folder ``results_dir`` into ``out`` (file names start with ``name``);
        returns the written files."""


# -- checks shared by configs ---------------------------------------------------------------------
def check_envs(envs: Sequence[str]) -> tuple[str, ...]:
    """Every entry is a registered task (ValueError naming the known ones)."""
    for e in envs:
        get_task(e)
    return tuple(envs)


def check_methods(methods: Sequence[str]) -> tuple[str, ...]:
    """Every entry is a registered method."""
    for m in methods:
        get_method(m)
    return tuple(methods)


def check_fixed_params(
    fixed: Mapping[str, Mapping[str, Any]], dts: Sequence[float], horizons: Sequence[int]
) -> dict:
    """Every ``{method: {param: value}}`` must lie in its range for each dt and horizon."""
    if not isinstance(fixed, Mapping):
        raise ValueError(
            f"fixed_params must be a mapping {{method: {{param: value}}}}, got {fixed!r}"
        )
    for method, params in fixed.items():
        get_method(method)
        if not isinstance(params, Mapping):
            raise ValueError(
                f"fixed_params[{method!r}] must be a mapping {{param: value}}, got {params!r}"
            )
        for dt in dts:
            for h in horizons:
                try:
                    resolve_params(method, params, Context(dt, h))
                except ValueError as err:
                    raise ValueError(
                        f"fixed_params[{method!r}] for dt={dt:g} s, H={h}: {err}"
                    ) from None
    return {m: dict(p) for m, p in fixed.items()}


def check_search_space(
    overrides: Mapping[str, Mapping[str, Sequence]],
    methods: Sequence[str],
    dts: Sequence[float],
    horizon: int,
    tune_temperature: bool,
) -> dict:
    """``{method: {param: [low, high]}}`` (or, for a per-control parameter such as ``sigma``, a
    list of ``[low, high]`` per control) valid for every dt at ``horizon``; returned as lists."""
    if not isinstance(overrides, Mapping):
        raise ValueError(
            f"search_space must be a mapping {{method: {{param: [low, high]}}}}, got {overrides!r}"
        )
    norm = {}
    for method, ranges in overrides.items():
        get_method(method)
        norm[method] = {}
        for name, rng in ranges.items():
            try:
                norm[method][name] = normalize_range(name, rng)
            except ValueError as err:
                raise ValueError(f"search_space[{method!r}][{name!r}]: {err}") from None
    for method in methods:
        for dt in dts:
            try:
                search_space(
                    method,
                    Context(dt, horizon),
                    tune_temperature=tune_temperature,
                    overrides=norm.get(method, {}),
                )
            except ValueError as err:
                raise ValueError(
                    f"search space of {method} for dt={dt:g} s, H={horizon}: {err}"
                ) from None

    def as_list(r):
        return [as_list(x) for x in r] if isinstance(r, list) else [float(r[0]), float(r[1])]

    return {m: {k: as_list(v) for k, v in r.items()} for m, r in norm.items()}


def controller_for(
    task,
    method: str,
    params: Mapping[str, Any],
    horizon: int,
    num_samples: int,
    seed: int,
    batch_size: int = 1,
    *,
    planner_settings: Mapping[str, Any] | None = None,
    **extra,
):
    """``build_controller`` of ``method`` on ``task``'s model and control box, with the study's
    ``planner_settings`` ``{method: {...}}`` of ``method`` (none: the library's defaults);
    ``extra``: further controller keywords, e.g. Dial-MPC's ``iterations``."""
    return build_controller(
        method,
        params,
        nu=task.nu,
        horizon=horizon,
        num_samples=num_samples,
        dt=task.dt,
        u_min=task.u_min,
        u_max=task.u_max,
        batch_size=batch_size,
        seed=seed,
        settings=(planner_settings or {}).get(method),
        **task.controller_kwargs(),
        **extra,
    )
