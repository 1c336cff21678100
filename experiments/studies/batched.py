"""Studies of one batched task (racing, arm): per method and N, ``runs`` episodes stepped together
by one controller of ``batch_size = runs``, with the parameters fixed by hand or tuned first.

:class:`BatchedStudy` is the plan and the bookkeeping; a subclass names its task and says how a
batch of episodes scores (the tuning objective) and what it records. With ``tune_trials = 0``
the given ``params`` are evaluated; otherwise one TPE study per (method, N) is tuned on batches
of the tuning seed ``10000 + seed`` and its best parameters are evaluated on ``seed``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import partial
from typing import Annotated, Any, ClassVar

import numpy as np

from experiments.config import Range, Unique, identity_hash
from experiments.engine import (
    GridTask,
    Plan,
    TuneTask,
    best_trial,
    complete_trials,
    grid_trials,
    key_string,
)
from experiments.episode import Episode, run_episodes
from experiments.methods import Context, search_space, settings_identity, unflatten_params
from experiments.studies.base import (
    Study,
    StudyConfig,
    check_fixed_params,
    check_methods,
    check_search_space,
    controller_for,
)
from experiments.tasks import get_task, make_task

__all__ = ["BatchedConfig", "BatchedStudy", "TUNE_SEED_OFFSET"]

#: Tuning batches use seed ``TUNE_SEED_OFFSET + seed`` (start states and controller noise): the
#: evaluated runs are never the ones the parameters were chosen on.
TUNE_SEED_OFFSET = 10_000


@dataclass
class BatchedConfig(StudyConfig):
    """What a batched study's config shares (subclasses set the defaults and add the episode
    length)."""

    methods: Annotated[tuple[str, ...], Unique()] = ("MPPI", "LP-MPPI")
    """Methods of the registry (python -m experiments list)."""
    num_samples: Annotated[tuple[int, ...], Range(1), Unique()] = (10,)
    """Sample counts N; every method is evaluated (and tuned) at each."""
    horizon: Annotated[int, Range(2)] = 20
    """Planning horizon H."""
    runs: Annotated[int, Range(1)] = 8
    """Episodes per (method, N), stepped together by one controller (batch_size = runs)."""
    seed: Annotated[int, Range(0)] = 0
    """Seed of the evaluated batch (start states and controller); tuning uses 10000 + seed."""
    params: dict = field(default_factory=dict)
    """JSON {method: {param: value}}: the evaluated parameters when tune_trials = 0; when tuning,
    the values of the parameters that are not searched (e.g. the temperature)."""
    tune_trials: Annotated[int, Range(0)] = 0
    """TPE trials per (method, N); 0: evaluate params as given."""
    tune_runs: Annotated[int, Range(1)] = 4
    """Episodes in a tuning batch; the objective is their mean score."""
    tune_temperature: bool = False
    """Also tune the temperature (range [1e-3, 10], log)."""
    search_space: dict = field(default_factory=dict)
    """JSON {method: {param: [low, high]}} (sigma: one [low, high] per control): tuning ranges
    replacing the registry's."""
    sampler_seed: Annotated[int, Range(0)] = 0
    """Seed of the TPE samplers."""
    startup_trials: Annotated[int, Range(0)] = 10
    """Random trials before TPE models the objective (at most tune_trials)."""

    #: The task every episode runs on (a key of ``experiments.tasks.TASKS``).
    TASK: ClassVar[str] = ""

    def validate(self):
        super().validate()
        check_methods(self.methods)
        dt = get_task(self.TASK).dt
        self.params = check_fixed_params(self.params, [dt], [self.horizon])
        self.search_space = check_search_space(
            self.search_space, self.methods, [dt], self.horizon, self.tune_temperature
        )

    def episode_steps(self) -> int:
        """Control steps of an evaluated episode."""
        raise NotImplementedError

    def tuning_steps(self) -> int:
        """Control steps of a tuning episode."""
        raise NotImplementedError

    def budget(self) -> dict[str, Any]:
        cells = len(self.methods) * len(self.num_samples)
        return {
            "tuning_episodes": cells * self.tune_trials * self.tune_runs,
            "evaluation_episodes": cells * self.runs,
            "control_steps": cells
            * (
                self.tune_trials * self.tune_runs * self.tuning_steps()
                + self.runs * self.episode_steps()
            ),
        }


class BatchedStudy(Study):
    """Plan, collect and the parameter bookkeeping of a :class:`BatchedConfig` study.

    Subclasses define ``name``, ``about``, ``Config``, :meth:`make_task`, :meth:`score` and
    :meth:`record`, and :meth:`write` / :meth:`render` for their tables and figures.
    """

    Config: ClassVar[type] = BatchedConfig

    # -- hooks -------------------------------------------------------------------------------------
    def make_task(self, cfg):
        """The task of a worker process."""
        return make_task(cfg.TASK)

    def score(self, episodes: list[Episode]) -> float:
        """Tuning objective of a batch (maximised): the mean return by default."""
        return float(np.mean([e.total_return for e in episodes]))

    def record(self, task, episodes: list[Episode]) -> dict[str, Any]:
        """JSON-able results of an evaluated batch (stored with its grid trial)."""
        return {"returns": [e.total_return for e in episodes], "mssd": [e.mssd for e in episodes]}

    def write(self, cfg, out_dir: str, results: list[dict]) -> Any:
        """Write the tables of ``results`` (one ``{method, num_samples, params, tuning, result}``
        per cell); returns the main table."""
        raise NotImplementedError

    # -- parameters --------------------------------------------------------------------------------
    def space(self, cfg, method: str) -> dict:
        """The search space of ``method`` (Optuna distributions; per-control entries
        ``sigma[i]``)."""
        return search_space(
            method,
            Context(get_task(cfg.TASK).dt, cfg.horizon),
            tune_temperature=cfg.tune_temperature,
            overrides=cfg.search_space.get(method, {}),
        )

    def full_params(self, cfg, method: str, flat: dict | None = None) -> dict:
        """``params[method]`` updated with the (unflattened) tuned values ``flat``."""
        return {**cfg.params.get(method, {}), **unflatten_params(flat or {})}

    def tune_study_name(self, cfg, method: str, n: int) -> str:
        """Name of the tuning study of (method, N): equal settings resume the same study."""
        payload = dict(
            method=method,
            num_samples=int(n),
            horizon=cfg.horizon,
            steps=cfg.tuning_steps(),
            runs=cfg.tune_runs,
            seed=cfg.seed,
            fixed=cfg.params.get(method, {}),
            space={k: repr(d) for k, d in self.space(cfg, method).items()},
            sampler_seed=cfg.sampler_seed,
            **settings_identity(cfg.planner_settings, method),
        )
        return f"{self.name}|tune|{method}|N{int(n)}|{identity_hash(payload)}"

    def eval_study_name(self, cfg, method: str) -> str:
        payload = dict(
            steps=cfg.episode_steps(),
            runs=cfg.runs,
            seed=cfg.seed,
            horizon=cfg.horizon,
            params=cfg.params.get(method, {})
            if cfg.tune_trials == 0
            else [self.tune_study_name(cfg, method, n) for n in cfg.num_samples],
            **settings_identity(cfg.planner_settings, method),
        )
        return f"{self.name}|eval|{method}|{identity_hash(payload)}"

    def params_of(self, cfg, storage, method: str, n: int) -> dict:
        """The evaluated parameters of (method, N): given, or the best tuning trial's."""
        if cfg.tune_trials == 0:
            return self.full_params(cfg, method)
        return self.full_params(
            cfg, method, best_trial(storage, self.tune_study_name(cfg, method, n)).params
        )

    # -- protocol ----------------------------------------------------------------------------------
    def _objective(self, cfg, tasks: dict, method: str, n: int, flat: dict):
        task = tasks.setdefault("task", self.make_task(cfg))
        ctrl = controller_for(
            task,
            method,
            self.full_params(cfg, method, flat),
            cfg.horizon,
            n,
            TUNE_SEED_OFFSET + cfg.seed,
            cfg.tune_runs,
            planner_settings=cfg.planner_settings,
        )
        eps = run_episodes(
            task, ctrl, cfg.tuning_steps(), TUNE_SEED_OFFSET + cfg.seed, cfg.tune_runs
        )
        return self.score(eps), {"returns": [e.total_return for e in eps]}

    def _evaluate(self, cfg, tasks: dict, key: dict, storage):
        task = tasks.setdefault("task", self.make_task(cfg))
        method, n = key["method"], key["num_samples"]
        params = self.params_of(cfg, storage, method, n)
        ctrl = controller_for(
            task,
            method,
            params,
            cfg.horizon,
            n,
            cfg.seed,
            cfg.runs,
            planner_settings=cfg.planner_settings,
        )
        eps = run_episodes(task, ctrl, cfg.episode_steps(), cfg.seed, cfg.runs)
        return self.score(eps), {"params": params, **self.record(task, eps)}

    def keys(self, cfg, method: str) -> list[dict]:
        """The grid keys of ``method``: one per N."""
        return [dict(method=method, num_samples=n) for n in cfg.num_samples]

    def plan(self, cfg) -> Plan:
        tasks: dict = {}  # the task, built on first use in each worker process
        tune = (
            [
                TuneTask(
                    self.tune_study_name(cfg, m, n),
                    cfg.tune_trials,
                    self.space(cfg, m),
                    partial(self._objective, cfg, tasks, m, n),
                    cfg.sampler_seed,
                    min(cfg.startup_trials, cfg.tune_trials),
                    label=f"{m} N={n}",
                )
                for n in cfg.num_samples
                for m in cfg.methods
            ]
            if cfg.tune_trials > 0
            else []
        )
        grid = [
            GridTask(
                self.eval_study_name(cfg, m),
                self.keys(cfg, m),
                partial(self._evaluate, cfg, tasks),
                label=m,
            )
            for m in cfg.methods
        ]
        return Plan(tune, grid)

    def collect(self, cfg, storage, out_dir: str):
        results = []
        for m in cfg.methods:
            trials = grid_trials(storage, self.eval_study_name(cfg, m))
            for key in self.keys(cfg, m):
                t = trials.get(key_string(key))
                if t is None:
                    raise RuntimeError(
                        f"{self.name} key {key} has no COMPLETE trial; rerun to finish the study"
                    )
                res = t.user_attrs["result"]
                tuning = None
                if cfg.tune_trials > 0:
                    name = self.tune_study_name(cfg, m, key["num_samples"])
                    best = best_trial(storage, name)
                    tuning = dict(
                        study=name,
                        trials=len(complete_trials(storage, name)),
                        best_trial=int(best.number),
                        best_value=float(best.value),
                    )
                results.append(
                    dict(
                        method=m,
                        num_samples=key["num_samples"],
                        params=res["params"],
                        tuning=tuning,
                        result=res,
                    )
                )
        if cfg.tune_trials > 0:
            with open(os.path.join(out_dir, "tuned_params.json"), "w") as f:
                json.dump(
                    {
                        "search_space": {
                            m: {k: repr(d) for k, d in self.space(cfg, m).items()}
                            for m in cfg.methods
                        },
                        "tuned": _tuned(results),
                    },
                    f,
                    indent=2,
                )
        return self.write(cfg, out_dir, results)


def _tuned(results: list[dict]) -> dict:
    out: dict = {}
    for r in results:
        out.setdefault(r["method"], {})[str(r["num_samples"])] = dict(
            params=r["params"], **r["tuning"]
        )
    return out
