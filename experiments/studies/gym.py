"""The ``gym`` study: tune every method on every task (Optuna TPE), then evaluate the tuned
parameters over a grid of horizons H x sample counts N x seeds (the paper's Figure "gym").

Both stages are Optuna studies on one storage (see :mod:`experiments.engine`); the table
``results.csv`` has one row per (env, method, H, N, seed) episode. The ``smoothness`` study
(:mod:`experiments.studies.smoothness`) is this study on one cell with the controls stored.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import partial
from typing import Annotated, Any, ClassVar, Sequence

import numpy as np

from experiments import render
from experiments.config import Positive, Range, Unique, identity_hash
from experiments.engine import (
    GridTask,
    Plan,
    TuneTask,
    best_trial,
    complete_trials,
    grid_trials,
    key_string,
)
from experiments.episode import run_episode
from experiments.methods import (
    METHOD_NAMES,
    Context,
    adapt_params,
    search_space,
    settings_identity,
    unflatten_params,
)
from experiments.platform import platform_key
from experiments.studies.base import (
    Study,
    StudyConfig,
    UnfinishedRun,
    check_envs,
    check_fixed_params,
    check_methods,
    check_search_space,
    controller_for,
)
from experiments.tasks import get_task, make_task

__all__ = [
    "GymConfig",
    "GymStudy",
    "TunedStudy",
    "tune_study_name",
    "eval_study_name",
    "params_for",
    "paired_statistics_md",
]

GYM_ENVS = ("Ant-v5", "HalfCheetah-v5", "Hopper-v5", "Humanoid-v5")
TUNE_SEED_OFFSET = 10_000  # tuning episodes use seeds 10000, 10001, ...; evaluation 0, 1, ...


@dataclass
class GymConfig(StudyConfig):
    """Tune each method per env, evaluate over H x N x seeds.

    Preset ``paper`` (the dataclass defaults) states the paper's budget: 4 envs x 5 methods x
    100 TPE trials (1 episode of 1000 steps each, at H=15, N=100), then 4 x 5 x 12 (H, N) cells x
    100 seeds = 24000 evaluation episodes of 1000 steps (the paper averages 100 episodes).
    ``budget()`` gives the totals.
    """

    envs: Annotated[tuple[str, ...], Unique()] = GYM_ENVS
    """Task names (``python -m experiments list``)."""
    methods: Annotated[tuple[str, ...], Unique()] = METHOD_NAMES
    """Methods of the registry (``python -m experiments list``)."""
    horizons: Annotated[tuple[int, ...], Range(2), Unique()] = (5, 10, 15, 30)
    """Planning horizons H of the evaluation grid."""
    num_samples: Annotated[tuple[int, ...], Range(1), Unique()] = (10, 30, 100)
    """Sample counts N of the evaluation grid."""
    eval_seeds: Annotated[int, Range(1)] = 100
    """Evaluation episodes per (env, method, H, N): seeds 0 .. eval_seeds - 1."""
    episode_steps: Annotated[int, Range(1)] | None = None
    """Control steps per evaluation episode; none: the task's full episode (1000 for MuJoCo)."""
    tune_trials: Annotated[int, Range(1)] = 100
    """TPE trials per (env, method), in total over all workers."""
    tune_horizon: Annotated[int, Range(2)] = 15
    """H used while tuning."""
    tune_num_samples: Annotated[int, Range(1)] = 100
    """N used while tuning."""
    tune_episodes: Annotated[int, Range(1)] = 1
    """Episodes per tuning trial (seeds 10000, 10001, ...); the objective is their mean return."""
    tune_steps: Annotated[int, Range(1)] | None = None
    """Control steps per tuning episode; none: episode_steps."""
    tune_temperature: bool = False
    """Also tune the temperature (range [1e-3, 10], log); otherwise it is fixed at temperature."""
    temperature: Annotated[float, Positive] = 1e-2
    """Softmax temperature lambda when not tuned."""
    fixed_params: dict = field(default_factory=dict)
    """JSON {method: {param: value}}: use these instead of tuning that method."""
    search_space: dict = field(default_factory=dict)
    """JSON {method: {param: [low, high]}}: replace nominal tuning ranges (highs above caps
    raise)."""
    sampler_seed: Annotated[int, Range(0)] = 0
    """Seed of the TPE samplers (mixed with the worker index and trial count)."""
    startup_trials: Annotated[int, Range(0)] = 10
    """Random trials before TPE models the objective."""
    store_actions: bool = False
    """Keep every evaluation episode's applied controls (actions/*.npy, float32)."""
    mujoco_threads: Annotated[int, Range(1)] | None = 1
    """Threads of each MuJoCo rollout pool (per worker)."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(
            envs=("HalfCheetah-v5",),
            horizons=(5, 10),
            num_samples=(5, 10),
            eval_seeds=2,
            episode_steps=25,
            tune_trials=3,
            tune_horizon=10,
            tune_num_samples=10,
            tune_episodes=1,
            startup_trials=2,
            heartbeat_interval=5,
            grace_period=15,
        ),
    }

    def validate(self):
        super().validate()
        check_envs(self.envs)
        check_methods(self.methods)
        dts = [get_task(e).dt for e in self.envs]
        self.fixed_params = check_fixed_params(
            self.fixed_params, dts, self.horizons + (self.tune_horizon,)
        )
        tuned = [m for m in self.methods if m not in self.fixed_params]
        self.search_space = check_search_space(
            self.search_space, tuned, dts, self.tune_horizon, self.tune_temperature
        )
        # Every grid horizon must admit every method's parameters (e.g. SCP-MPPI needs H - 1 >= 4
        # knots).
        for m in self.methods:
            for e in self.envs:
                for h in self.horizons:
                    try:
                        search_space(m, Context(get_task(e).dt, h))
                    except ValueError as err:
                        raise ValueError(
                            f"horizons: H={h} is too short for {m} on {e}: {err}"
                        ) from None

    # -- derived -----------------------------------------------------------------------------
    def steps(self, env: str) -> int:
        """Control steps of an evaluation episode on ``env``."""
        return self.episode_steps if self.episode_steps is not None else get_task(env).max_steps

    def tuning_steps(self, env: str) -> int:
        """Control steps of a tuning episode on ``env``."""
        return self.tune_steps if self.tune_steps is not None else self.steps(env)

    def grid_keys(self) -> list[dict]:
        """Every evaluation episode ``{env, method, horizon, num_samples, seed}``."""
        return [
            dict(env=e, method=m, horizon=h, num_samples=n, seed=s)
            for e in self.envs
            for m in self.methods
            for h in self.horizons
            for n in self.num_samples
            for s in range(self.eval_seeds)
        ]

    def budget(self) -> dict[str, Any]:
        tuned = [m for m in self.methods if m not in self.fixed_params]
        tune_eps = len(self.envs) * len(tuned) * self.tune_trials * self.tune_episodes
        tune_sim = sum(
            self.tune_trials
            * self.tune_episodes
            * self.tuning_steps(e)
            * self.tune_horizon
            * self.tune_num_samples
            for e in self.envs
            for _ in tuned
        )
        keys = self.grid_keys()
        eval_sim = sum(self.steps(k["env"]) * k["horizon"] * k["num_samples"] for k in keys)
        return {
            "tuning_episodes": tune_eps,
            "evaluation_episodes": len(keys),
            "simulated_steps": int(tune_sim + eval_sim),
        }


def tune_study_name(cfg: GymConfig, env: str, method: str) -> str:
    """Name of the tuning study of (env, method); equal settings share it (gym and smoothness)."""
    payload = dict(
        env=env,
        method=method,
        horizon=cfg.tune_horizon,
        num_samples=cfg.tune_num_samples,
        episodes=cfg.tune_episodes,
        steps=cfg.tuning_steps(env),
        temperature=cfg.temperature,
        tune_temperature=cfg.tune_temperature,
        search_space=cfg.search_space.get(method, {}),
        sampler_seed=cfg.sampler_seed,
        **settings_identity(cfg.planner_settings, method),
    )
    return f"tune|{env}|{method}|{identity_hash(payload)}"


def eval_study_name(cfg: GymConfig, study: str, env: str, method: str) -> str:
    """Name of the grid study of (env, method): everything that changes an episode's result
    (steps, temperature, parameters or the tuning study they come from), not the grid's extent,
    so a larger grid or more seeds reuse the finished keys."""
    payload = dict(
        study=study,
        steps=cfg.steps(env),
        temperature=cfg.temperature,
        store_actions=cfg.store_actions,
        params=cfg.fixed_params[method]
        if method in cfg.fixed_params
        else tune_study_name(cfg, env, method),
        **settings_identity(cfg.planner_settings, method),
    )
    return f"{study}|eval|{env}|{method}|{identity_hash(payload)}"


class _Tasks:
    """The tasks of one worker process, built on first use."""

    def __init__(self, mujoco_threads):
        self.mujoco_threads = mujoco_threads
        self._tasks = {}

    def __call__(self, env: str):
        if env not in self._tasks:
            self._tasks[env] = make_task(env, mujoco_threads=self.mujoco_threads)
        return self._tasks[env]


def _tune_objective(cfg: GymConfig, tasks: _Tasks, env: str, method: str, flat: dict):
    task = tasks(env)
    full = {"temperature": cfg.temperature, **unflatten_params(flat)}
    returns, ms = [], []
    for i in range(cfg.tune_episodes):
        seed = TUNE_SEED_OFFSET + i
        ctrl = controller_for(
            task,
            method,
            full,
            cfg.tune_horizon,
            cfg.tune_num_samples,
            seed,
            planner_settings=cfg.planner_settings,
        )
        res = run_episode(task, ctrl, cfg.tuning_steps(env), seed)
        returns.append(float(res.total_return))
        ms.append(float(np.mean(res.plan_ms)))
    return float(np.mean(returns)), {"returns": returns, "ms_per_step": float(np.mean(ms))}


def params_for(cfg: GymConfig, storage, env: str, method: str, cache: dict | None = None) -> dict:
    """The parameters of ``method`` on ``env``: ``fixed_params`` or the best tuning trial's."""
    if cache is not None and (env, method) in cache:
        return cache[(env, method)]
    if method in cfg.fixed_params:
        p = {"temperature": cfg.temperature, **cfg.fixed_params[method]}
    else:
        p = {
            "temperature": cfg.temperature,
            **unflatten_params(best_trial(storage, tune_study_name(cfg, env, method)).params),
        }
    if cache is not None:
        cache[(env, method)] = p
    return p


def _evaluate(cfg: GymConfig, tasks: _Tasks, cache: dict, key: dict, storage):
    env, method, h, n, seed = (
        key["env"],
        key["method"],
        key["horizon"],
        key["num_samples"],
        key["seed"],
    )
    task = tasks(env)
    params = adapt_params(method, params_for(cfg, storage, env, method, cache), Context(task.dt, h))
    ctrl = controller_for(task, method, params, h, n, seed, planner_settings=cfg.planner_settings)
    res = run_episode(task, ctrl, cfg.steps(env), seed)
    attrs = {**episode_result(res), "params": params}
    if cfg.store_actions:
        attrs["actions"] = pack_array(res.actions)
    return float(res.total_return), attrs


def episode_result(res) -> dict:
    """The per-episode numbers a results.csv row holds (return, smoothness, timing, length,
    termination, platform) of an :class:`experiments.episode.Episode`."""
    return {
        "return": float(res.total_return),
        "mssd": _num(res.mssd),
        "msgfd": _num(res.msgfd),
        "ms_per_step": float(np.mean(res.plan_ms)),
        "median_ms": float(np.median(res.plan_ms)),
        "steps": int(res.steps),
        "terminated": bool(res.terminated),
        "platform": platform_key(),
    }


def actions_file(env: str, method: str, horizon: int, num_samples: int, seed: int) -> str:
    """File name of one evaluation episode's applied controls under ``<results>/actions/``."""
    return f"{env}__{method}__H{int(horizon)}__N{int(num_samples)}__seed{int(seed)}.npy"


def pack_array(a) -> dict:
    """``a`` as float32 bytes, zlib-compressed and base64-encoded (a storage attribute of a fraction
    of the size of a JSON list: an episode of Humanoid-v5's 1000 x 17 controls takes about
    90 kB)."""
    import base64
    import zlib

    a = np.ascontiguousarray(a, dtype=np.float32)
    return {
        "dtype": "float32",
        "shape": list(a.shape),
        "zlib_b64": base64.b64encode(zlib.compress(a.tobytes(), 6)).decode(),
    }


def unpack_array(v) -> np.ndarray:
    """The array of :func:`pack_array` (or of a plain JSON list, as older storages hold it)."""
    import base64
    import zlib

    if isinstance(v, dict):
        return (
            np.frombuffer(zlib.decompress(base64.b64decode(v["zlib_b64"])), dtype=v["dtype"])
            .reshape(v["shape"])
            .copy()
        )
    return np.asarray(v, dtype=np.float64)


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


class TunedStudy(Study):
    """Tune per (env, method), evaluate the best parameters on a grid of episodes (gym,
    smoothness)."""

    Config: ClassVar[type] = GymConfig

    def plan(self, cfg: GymConfig) -> Plan:
        tasks, cache = _Tasks(cfg.mujoco_threads), {}
        tune = []
        for env in cfg.envs:
            for method in cfg.methods:
                if method in cfg.fixed_params:
                    continue
                space = search_space(
                    method,
                    Context(get_task(env).dt, cfg.tune_horizon),
                    tune_temperature=cfg.tune_temperature,
                    overrides={k: tuple(v) for k, v in cfg.search_space.get(method, {}).items()},
                )
                tune.append(
                    TuneTask(
                        tune_study_name(cfg, env, method),
                        cfg.tune_trials,
                        space,
                        partial(_tune_objective, cfg, tasks, env, method),
                        cfg.sampler_seed,
                        cfg.startup_trials,
                        label=f"{env} {method}",
                    )
                )
        evaluate = partial(_evaluate, cfg, tasks, cache)
        keys = cfg.grid_keys()
        grid = [
            GridTask(
                eval_study_name(cfg, self.name, env, method),
                [k for k in keys if k["env"] == env and k["method"] == method],
                evaluate,
                label=f"{env} {method}",
            )
            for env in cfg.envs
            for method in cfg.methods
        ]
        return Plan(tune, grid)

    def complete_envs(self, cfg: GymConfig, storage) -> list[str]:
        """The envs of ``cfg`` whose every evaluation episode (every method, H, N and seed) is
        done."""
        keys = cfg.grid_keys()
        have = {
            (e, m): grid_trials(storage, eval_study_name(cfg, self.name, e, m))
            for e in cfg.envs
            for m in cfg.methods
        }
        return [
            env
            for env in cfg.envs
            if all(key_string(k) in have[(env, k["method"])] for k in keys if k["env"] == env)
        ]

    def collect(self, cfg: GymConfig, storage, out_dir: str, envs: Sequence[str] | None = None):
        """Write ``results.csv`` (one row per episode), ``tuning.csv`` and, if stored,
        ``actions/*.npy``; ``envs`` limits them to those envs (default: every env of ``cfg``)."""
        import pandas as pd

        envs = list(cfg.envs) if envs is None else [e for e in cfg.envs if e in envs]
        trials = {
            (e, m): grid_trials(storage, eval_study_name(cfg, self.name, e, m))
            for e in envs
            for m in cfg.methods
        }
        rows = []
        for key in [k for k in cfg.grid_keys() if k["env"] in envs]:
            t = trials[(key["env"], key["method"])].get(key_string(key))
            if t is None:
                raise RuntimeError(
                    f"grid key {key} has no COMPLETE trial; rerun to finish the study"
                )
            a = t.user_attrs["result"]
            row = dict(
                study=self.name,
                env=key["env"],
                method=key["method"],
                horizon=key["horizon"],
                num_samples=key["num_samples"],
                seed=key["seed"],
                episode=key["seed"],
                **{"return": a["return"]},
                mssd=a["mssd"],
                msgfd=a["msgfd"],
                ms_per_step=a["ms_per_step"],
                median_ms=a["median_ms"],
                steps=a["steps"],
                terminated=a["terminated"],
                params=json.dumps(a["params"], sort_keys=True),
                trial=t.number,
                platform=a.get("platform", "unrecorded"),
            )
            row.update({f"param_{k}": v for k, v in a["params"].items()})
            rows.append(row)
            if "actions" in a:
                os.makedirs(os.path.join(out_dir, "actions"), exist_ok=True)
                name = actions_file(
                    key["env"], key["method"], key["horizon"], key["num_samples"], key["seed"]
                )
                np.save(os.path.join(out_dir, "actions", name), unpack_array(a["actions"]))
        df = pd.DataFrame(rows)
        df.to_csv(os.path.join(out_dir, "results.csv"), index=False)

        tuning = []
        for env in envs:
            for method in cfg.methods:
                if method in cfg.fixed_params:
                    tuning.append(
                        dict(
                            env=env,
                            method=method,
                            study_name="",
                            trials=0,
                            best_value=None,
                            params=json.dumps(cfg.fixed_params[method], sort_keys=True),
                        )
                    )
                    continue
                name = tune_study_name(cfg, env, method)
                best = best_trial(storage, name)
                tuning.append(
                    dict(
                        env=env,
                        method=method,
                        study_name=name,
                        trials=len(complete_trials(storage, name)),
                        best_value=best.value,
                        params=json.dumps(unflatten_params(best.params), sort_keys=True),
                    )
                )
        pd.DataFrame(tuning).to_csv(os.path.join(out_dir, "tuning.csv"), index=False)
        return df

    @staticmethod
    def results(results_dir: str):
        """``results.csv`` of a finished run as a DataFrame."""
        import pandas as pd

        path = os.path.join(results_dir, "results.csv")
        if not os.path.exists(path):
            raise UnfinishedRun(f"{results_dir} has no results.csv (the run has not finished)")
        return pd.read_csv(path)


class GymStudy(TunedStudy):
    """``gym``: tune + H x N grid of returns; report: heatmaps of LP-MPPI's relative improvement."""

    name = "gym"
    about = (
        "tune every method per env, then returns over an H x N x seeds grid "
        "(the paper's Figure 'gym')"
    )

    def render(self, results_dir: str, name: str, out: str) -> list[str]:
        """Per env, LP-MPPI's mean return over H x N and its relative improvement over each
        baseline, ``100 * (R_LP - R_B) / |R_B|`` (green where LP-MPPI wins): ``<name>_heatmaps.png``
        and ``<name>.md``."""
        df = self.results(results_dir)
        plt = render.figure()
        envs = list(dict.fromkeys(df.env))
        methods = list(dict.fromkeys(df.method))
        ref = render.REFERENCE if render.REFERENCE in methods else methods[0]
        baselines = [m for m in methods if m != ref]
        md = [
            f"# {name}: {ref} return over H x N and relative improvement over each baseline\n",
            "Relative improvement: `100 * (R_ref - R_base) / |R_base|` of the mean returns over "
            "seeds; positive (green) where the reference wins. The figure's colour scale is linear "
            "within +-10 % and logarithmic beyond, so one outlier cell cannot wash out the others; "
            "cells show the true values.\n",
        ]
        fig, axes = plt.subplots(
            len(envs),
            1 + len(baselines),
            figsize=(3.9 * (1 + len(baselines)), 3.0 * len(envs)),
            squeeze=False,
        )
        for r, env in enumerate(envs):
            g_ref = render.reward_grid(df, env, ref)
            render.heat(
                axes[r, 0],
                g_ref,
                f"{env}: {ref} return",
                "viridis",
                None,
                "{:.0f}" if g_ref.abs().max().max() >= 100 else "{:.2f}",
                colorbar="mean return over seeds",
            )
            md.append(f"\n## {env}\n\n{ref} mean return (rows H, columns N):\n\n")
            md.append(
                render.markdown_table(
                    ["H \\ N"] + list(g_ref.columns),
                    [[h] + list(g_ref.loc[h]) for h in g_ref.index],
                )
            )
            for c, base in enumerate(baselines, start=1):
                imp = render.improvement_pct(
                    g_ref, render.reward_grid(df, env, base).reindex_like(g_ref)
                )
                render.heat(
                    axes[r, c],
                    imp,
                    f"{env}: {ref} vs {base}",
                    "RdYlGn",
                    render.percent_norm(imp.values),
                    "{:+.1f}%",
                    colorbar="improvement [%] (log scale beyond +-10)",
                )
                md.append(
                    f"\nImprovement over {base} [%] (mean {np.nanmean(imp.values):+.2f}):\n\n"
                )
                md.append(
                    render.markdown_table(
                        ["H \\ N"] + list(imp.columns), [[h] + list(imp.loc[h]) for h in imp.index]
                    )
                )
            md.append(
                f"\nPooled over every (H, N) cell and seed of {env} (mean return +- standard "
                f"error of the mean; the last column is {ref}'s improvement over the method's "
                f"pooled mean):\n\n"
            )
            md.append(
                render.markdown_table(
                    ["method", "mean return", "s.e.m.", "episodes", f"{ref} vs it [%]"],
                    render.pooled_returns(df, env, ref),
                )
            )
            md.append(paired_statistics_md(df, env, ref, baselines))
        fig.tight_layout()
        files = [os.path.join(out, f"{name}_heatmaps.png"), os.path.join(out, f"{name}.md")]
        fig.savefig(files[0], dpi=130)
        plt.close(fig)
        with open(files[1], "w") as f:
            f.write("".join(md))
        return files


def paired_statistics_md(
    df, env: str, ref: str, baselines, confidence: float = 0.95, n_boot: int = 10_000
) -> str:
    """Markdown: ``ref`` against each baseline on ``env``, paired by (H, N, seed) with bootstrap
    intervals (:func:`experiments.stats.compare`): the paper's mean of per-cell improvements, the
    pooled improvement and mean paired difference, and the cells ``ref`` wins."""
    from experiments.stats import compare, paired_cells

    pct = f"{100 * confidence:g} %"
    rows, notes = [], []

    def iv(lo, hi, fmt):
        return f"[{fmt.format(lo)}, {fmt.format(hi)}]"

    for base in baselines:
        cells, r, b, unpaired = paired_cells(df, env, ref, base)
        if not cells:
            notes.append(f"{base}: no episode shares (H, N, seed) with {ref}")
            continue
        c = compare(r, b, confidence=confidence, n_boot=n_boot)
        if unpaired:
            notes.append(f"{base}: {unpaired} episodes without a partner left out")
        rows.append(
            [
                base,
                f"{c.cells_pct:+.1f} {iv(*c.cells_pct_ci, '{:+.1f}')}",
                f"{c.pooled_pct:+.1f} {iv(*c.pooled_pct_ci, '{:+.1f}')}",
                f"{c.difference:+.1f} {iv(*c.difference_ci, '{:+.1f}')}",
                f"{c.ref_mean:.1f} / {c.base_mean:.1f}",
                f"{c.wins}/{c.cells}",
                iv(*c.wins_wilson, "{:.2f}"),
                iv(*c.wins_ci, "{:.2f}"),
                f"{c.pairs} ({c.min_seeds})",
            ]
        )
    head = (
        f"\n{ref} against each baseline, paired by seed (both on the same (H, N, seed) episodes); "
        f"in brackets {pct} percentile intervals of a stratified bootstrap ({n_boot} resamples of "
        f"the seeds within each (H, N) cell, a drawn seed bringing both methods' episodes):\n\n"
        f"- mean of cells: the paper's statistic, the mean of the per-cell relative improvements "
        f"[%];\n"
        f"- pooled: `100 (mean_ref - mean_base) / |mean_base|` over all paired episodes [%], and "
        f"the mean paired difference of returns;\n"
        f"- wins: cells where {ref}'s mean return is higher, with the Wilson interval of that "
        f"fraction (the cells as a sample of settings) and its bootstrap interval (the seeds' "
        f"noise only).\n\n"
    )
    table = render.markdown_table(
        [
            "baseline",
            "mean of cells [%]",
            "pooled [%]",
            "mean difference",
            f"pooled {ref} / base",
            f"{ref} wins",
            f"Wilson {pct}",
            f"bootstrap {pct}",
            "pairs (min seeds)",
        ],
        rows,
    )
    return head + table + "".join(f"\n{n}\n" for n in notes)
