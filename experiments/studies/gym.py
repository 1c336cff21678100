"""The ``gym`` study: tune every method on every env (Optuna TPE), then evaluate the tuned
parameters over a grid of horizons H x sample counts N x seeds (the paper's Figure "gym").

Both stages are Optuna studies on one storage (see :mod:`experiments.engine`); the table
``results.csv`` has one row per (env, method, H, N, seed) episode.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from experiments.engine import GridTask, Plan, TuneTask, best_trial, grid_trials, key_string
from experiments.envs import get_env, make_runner
from experiments.methods import METHOD_NAMES, Context, adapt_params, build_controller, search_space, unflatten_params
from experiments.studies.common import (StudyConfig, check_envs, check_fixed_params, check_int, check_ints,
                                        check_methods, check_search_space, finite_positive, identity_hash)

__all__ = ["GymConfig", "build_plan", "collect", "tune_study_name", "eval_study_name"]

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

    study: ClassVar[str] = "gym"

    envs: tuple = GYM_ENVS
    """Env ids (see :data:`experiments.envs.ENVS`)."""
    methods: tuple = METHOD_NAMES
    """Methods of :data:`experiments.methods.METHODS`."""
    horizons: tuple = (5, 10, 15, 30)
    """Planning horizons H of the evaluation grid."""
    num_samples: tuple = (10, 30, 100)
    """Sample counts N of the evaluation grid."""
    eval_seeds: int = 100
    """Evaluation episodes per (env, method, H, N): seeds 0 .. eval_seeds - 1."""
    episode_steps: int | None = None
    """Control steps per evaluation episode; None: the env's full episode (1000 for MuJoCo)."""
    tune_trials: int = 100
    """TPE trials per (env, method), in total over all workers."""
    tune_horizon: int = 15
    """H used while tuning."""
    tune_num_samples: int = 100
    """N used while tuning."""
    tune_episodes: int = 1
    """Episodes per tuning trial (seeds 10000, 10001, ...); the objective is their mean return."""
    tune_steps: int | None = None
    """Control steps per tuning episode; None: ``episode_steps``."""
    tune_temperature: bool = False
    """Also tune the temperature (range [1e-3, 10], log); otherwise it is fixed at ``temperature``."""
    temperature: float = 1e-2
    """Softmax temperature lambda when not tuned."""
    fixed_params: dict = field(default_factory=dict)
    """``{method: {param: value}}``: use these instead of tuning that method."""
    search_space: dict = field(default_factory=dict)
    """``{method: {param: [low, high]}}``: replace nominal tuning ranges (highs above caps raise)."""
    sampler_seed: int = 0
    """Seed of the TPE samplers (mixed with the worker index and trial count)."""
    startup_trials: int = 10
    """Random trials before TPE models the objective."""
    store_actions: bool = False
    """Keep every evaluation episode's applied controls (``actions/*.npy``)."""
    mujoco_threads: int | None = 1
    """Threads of each MuJoCo rollout pool (per worker)."""
    heartbeat_interval: int = 30
    """Seconds between heartbeats of a running trial."""
    grace_period: int = 120
    """A RUNNING trial without heartbeat for this long is failed (its worker died) and redone."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(envs=("HalfCheetah-v5",), horizons=(5, 10), num_samples=(5, 10), eval_seeds=2, episode_steps=25,
                      tune_trials=3, tune_horizon=10, tune_num_samples=10, tune_episodes=1, startup_trials=2,
                      heartbeat_interval=5, grace_period=15),
    }

    def __post_init__(self):
        self.envs = check_envs(self.envs)
        self.methods = check_methods(self.methods)
        self.horizons = check_ints("horizons", self.horizons, 2)
        self.num_samples = check_ints("num_samples", self.num_samples, 1)
        self.eval_seeds = check_int("eval_seeds", self.eval_seeds, 1)
        if self.episode_steps is not None:
            self.episode_steps = check_int("episode_steps", self.episode_steps, 1)
        self.tune_trials = check_int("tune_trials", self.tune_trials, 1)
        self.tune_horizon = check_int("tune_horizon", self.tune_horizon, 2)
        self.tune_num_samples = check_int("tune_num_samples", self.tune_num_samples, 1)
        self.tune_episodes = check_int("tune_episodes", self.tune_episodes, 1)
        if self.tune_steps is not None:
            self.tune_steps = check_int("tune_steps", self.tune_steps, 1)
        self.temperature = finite_positive("temperature", self.temperature)
        self.tune_temperature = bool(self.tune_temperature)
        self.store_actions = bool(self.store_actions)
        self.sampler_seed = check_int("sampler_seed", self.sampler_seed, 0)
        self.startup_trials = check_int("startup_trials", self.startup_trials, 0)
        if self.mujoco_threads is not None:
            self.mujoco_threads = check_int("mujoco_threads", self.mujoco_threads, 1)
        self.heartbeat_interval = check_int("heartbeat_interval", self.heartbeat_interval, 1)
        self.grace_period = check_int("grace_period", self.grace_period, self.heartbeat_interval + 1)
        self.fixed_params = check_fixed_params(self.fixed_params, self.envs, self.horizons + (self.tune_horizon,))
        tuned = [m for m in self.methods if m not in self.fixed_params]
        self.search_space = check_search_space(self.search_space, tuned, self.envs, self.tune_horizon, self.tune_temperature)
        # Every grid horizon must admit every method's parameters (e.g. SCP-MPPI needs H - 1 >= 4 knots).
        for m in self.methods:
            for e in self.envs:
                for h in self.horizons:
                    try:
                        search_space(m, Context(get_env(e).dt, h))
                    except ValueError as err:
                        raise ValueError(f"horizons: H={h} is too short for {m} on {e}: {err}") from None

    # -- derived -----------------------------------------------------------------------------
    def steps(self, env: str) -> int:
        return self.episode_steps if self.episode_steps is not None else get_env(env).max_steps

    def tuning_steps(self, env: str) -> int:
        return self.tune_steps if self.tune_steps is not None else self.steps(env)

    def grid_keys(self) -> list[dict]:
        return [dict(env=e, method=m, horizon=h, num_samples=n, seed=s)
                for e in self.envs for m in self.methods for h in self.horizons for n in self.num_samples
                for s in range(self.eval_seeds)]

    def budget(self) -> dict[str, Any]:
        tuned = [m for m in self.methods if m not in self.fixed_params]
        tune_eps = len(self.envs) * len(tuned) * self.tune_trials * self.tune_episodes
        tune_sim = sum(self.tune_trials * self.tune_episodes * self.tuning_steps(e) * self.tune_horizon * self.tune_num_samples
                       for e in self.envs for _ in tuned)
        keys = self.grid_keys()
        eval_sim = sum(self.steps(k["env"]) * k["horizon"] * k["num_samples"] for k in keys)
        return {"tuning_episodes": tune_eps, "evaluation_episodes": len(keys),
                "simulated_steps": int(tune_sim + eval_sim)}


def tune_study_name(cfg: GymConfig, env: str, method: str) -> str:
    """Name of the tuning study of (env, method); equal settings share it (gym and smoothness)."""
    payload = dict(env=env, method=method, horizon=cfg.tune_horizon, num_samples=cfg.tune_num_samples,
                   episodes=cfg.tune_episodes, steps=cfg.tuning_steps(env), temperature=cfg.temperature,
                   tune_temperature=cfg.tune_temperature, search_space=cfg.search_space.get(method, {}),
                   sampler_seed=cfg.sampler_seed)
    return f"tune|{env}|{method}|{identity_hash(payload)}"


def eval_study_name(cfg: GymConfig, env: str, method: str) -> str:
    """Name of the grid study of (env, method): everything that changes an episode's result
    (steps, temperature, parameters or the tuning study they come from), not the grid's extent,
    so a larger grid or more seeds reuse the finished keys."""
    payload = dict(study=cfg.study, steps=cfg.steps(env), temperature=cfg.temperature, store_actions=cfg.store_actions,
                   params=cfg.fixed_params[method] if method in cfg.fixed_params else tune_study_name(cfg, env, method))
    return f"{cfg.study}|eval|{env}|{method}|{identity_hash(payload)}"


class _Runners:
    """Episode runners of one worker process, built on first use."""

    def __init__(self, mujoco_threads):
        self.mujoco_threads = mujoco_threads
        self._runners = {}

    def __call__(self, env: str):
        if env not in self._runners:
            self._runners[env] = make_runner(env, self.mujoco_threads)
        return self._runners[env]


def _controller(runner, method: str, params: dict, horizon: int, num_samples: int, seed: int):
    return build_controller(method, params, nu=runner.nu, horizon=horizon, num_samples=num_samples, dt=runner.dt,
                            u_min=runner.u_min, u_max=runner.u_max, seed=seed, **runner.controller_kwargs)


def _tune_objective(cfg: GymConfig, runners: _Runners, env: str, method: str, params: dict):
    runner = runners(env)
    full = {"temperature": cfg.temperature, **params}
    returns, ms = [], []
    for i in range(cfg.tune_episodes):
        seed = TUNE_SEED_OFFSET + i
        ctrl = _controller(runner, method, full, cfg.tune_horizon, cfg.tune_num_samples, seed)
        res = runner.run(ctrl, cfg.tuning_steps(env), seed)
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
        p = {"temperature": cfg.temperature, **unflatten_params(best_trial(storage, tune_study_name(cfg, env, method)).params)}
    if cache is not None:
        cache[(env, method)] = p
    return p


def _evaluate(cfg: GymConfig, runners: _Runners, cache: dict, key: dict, storage):
    env, method, h, n, seed = key["env"], key["method"], key["horizon"], key["num_samples"], key["seed"]
    runner = runners(env)
    params = adapt_params(method, params_for(cfg, storage, env, method, cache), Context(runner.dt, h))
    ctrl = _controller(runner, method, params, h, n, seed)
    res = runner.run(ctrl, cfg.steps(env), seed)
    attrs = {"return": float(res.total_return), "mssd": _num(res.mssd), "msgfd": _num(res.msgfd),
             "ms_per_step": float(np.mean(res.plan_ms)), "median_ms": float(np.median(res.plan_ms)),
             "steps": int(len(res.rewards)), "terminated": bool(res.terminated), "params": params}
    if cfg.store_actions:
        attrs["actions"] = np.asarray(res.actions, dtype=np.float64).tolist()
    return float(res.total_return), attrs


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def make_plan(cfg: GymConfig) -> Plan:
    """The tuning tasks (methods without ``fixed_params``) and the evaluation grid of ``cfg``."""
    from functools import partial

    runners, cache = _Runners(cfg.mujoco_threads), {}
    tune = []
    for env in cfg.envs:
        for method in cfg.methods:
            if method in cfg.fixed_params:
                continue
            space = search_space(method, Context(get_env(env).dt, cfg.tune_horizon), tune_temperature=cfg.tune_temperature,
                                 overrides={k: tuple(v) for k, v in cfg.search_space.get(method, {}).items()})
            tune.append(TuneTask(tune_study_name(cfg, env, method), cfg.tune_trials, space,
                                 partial(_tune_objective, cfg, runners, env, method), cfg.sampler_seed,
                                 cfg.startup_trials, label=f"{env} {method}"))
    evaluate = partial(_evaluate, cfg, runners, cache)
    keys = cfg.grid_keys()
    grid = [GridTask(eval_study_name(cfg, env, method), [k for k in keys if k["env"] == env and k["method"] == method],
                     evaluate, label=f"{env} {method}") for env in cfg.envs for method in cfg.methods]
    return Plan(tune, grid)


def build_plan(config: dict) -> Plan:
    """Engine factory: ``"experiments.studies.gym:build_plan"``."""
    return make_plan(GymConfig.from_dict(config))


def collect(cfg: GymConfig, storage, out_dir: str):
    """Write ``results.csv`` (one row per episode), ``tuning.csv`` and, if stored, ``actions/*.npy``.

    Returns the results DataFrame.
    """
    import pandas as pd

    trials = {(e, m): grid_trials(storage, eval_study_name(cfg, e, m)) for e in cfg.envs for m in cfg.methods}
    rows = []
    for key in cfg.grid_keys():
        t = trials[(key["env"], key["method"])].get(key_string(key))
        if t is None:
            raise RuntimeError(f"grid key {key} has no COMPLETE trial; rerun to finish the study")
        a = t.user_attrs["result"]
        row = dict(study=cfg.study, env=key["env"], method=key["method"], horizon=key["horizon"],
                   num_samples=key["num_samples"], seed=key["seed"], episode=key["seed"], **{"return": a["return"]},
                   mssd=a["mssd"], msgfd=a["msgfd"], ms_per_step=a["ms_per_step"], median_ms=a["median_ms"],
                   steps=a["steps"], terminated=a["terminated"], params=json.dumps(a["params"], sort_keys=True),
                   trial=t.number)
        row.update({f"param_{k}": v for k, v in a["params"].items()})
        rows.append(row)
        if "actions" in a:
            os.makedirs(os.path.join(out_dir, "actions"), exist_ok=True)
            name = f"{key['env']}__{key['method']}__H{key['horizon']}__N{key['num_samples']}__seed{key['seed']}.npy"
            np.save(os.path.join(out_dir, "actions", name), np.asarray(a["actions"], dtype=np.float64))
    df = pd.DataFrame(rows)
    df.to_csv(os.path.join(out_dir, "results.csv"), index=False)

    tuning = []
    from optuna.trial import TrialState

    from experiments.engine import _load_study
    for env in cfg.envs:
        for method in cfg.methods:
            if method in cfg.fixed_params:
                tuning.append(dict(env=env, method=method, study_name="", trials=0, best_value=None,
                                   params=json.dumps(cfg.fixed_params[method], sort_keys=True)))
                continue
            name = tune_study_name(cfg, env, method)
            st = _load_study(storage, name)
            best = best_trial(storage, name)
            tuning.append(dict(env=env, method=method, study_name=name,
                               trials=len(st.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))),
                               best_value=best.value, params=json.dumps(unflatten_params(best.params), sort_keys=True)))
    pd.DataFrame(tuning).to_csv(os.path.join(out_dir, "tuning.csv"), index=False)
    return df
