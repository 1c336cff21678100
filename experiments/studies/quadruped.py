"""The ``quadruped`` study (the paper's Figure "quadruped"): Dial-MPC, Colored Dial-MPC and
LP-Dial-MPC walking a simulated Unitree Go2 and the Aliengo (the MAB Silver Badger's stand-in).

Dial-MPC and Colored Dial-MPC are tuned with Optuna TPE per robot (tuning episodes use seeds
10000, 10001, ...); LP-Dial-MPC is *not* tuned: it runs over cutoff x order (the paper's
robustness point: {2, 3, 4} Hz on the Go2, {3, 4, 5} Hz on the second robot, orders {2, 3, 4}).
Then every variant runs ``eval_seeds`` full-length closed-loop episodes. The planners' common
settings are the paper's: H = 16, N = 256, temperature 0.05, factors 0.9 / 0.5, 2 diffusion steps
(the first plan of an episode 10, as in the public code).

Same engine, storage, workers and resume as the other studies; ``results.csv`` has one row per
episode (mean reward per step, MSSD/MSGFD of the applied actions, terminations), ``traces.npz`` the
foot heights of every episode for the gait figure.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import partial
from typing import Any, ClassVar

import numpy as np

from experiments.engine import GridTask, Plan, TuneTask, best_trial, grid_trials, key_string
from experiments.studies.common import StudyConfig, check_int, check_ints, finite_positive, identity_hash

__all__ = ["QuadrupedConfig", "build_plan", "collect", "variant_label"]

TUNE_SEED_OFFSET = 10_000
ROBOTS = ("go2", "aliengo")


def variant_label(method: str, cutoff_hz=None, order=None) -> str:
    """``"LP-Dial-MPC 3 Hz / 2"`` for a low-pass variant, else the method name."""
    if cutoff_hz is None:
        return method
    return f"{method} {cutoff_hz:g} Hz / {int(order)}"


@dataclass
class QuadrupedConfig(StudyConfig):
    """Tune Dial-MPC and Colored Dial-MPC, run LP-Dial-MPC over cutoff x order, evaluate seeds.

    Preset ``paper`` (the dataclass defaults) states the paper-like budget: 2 robots; 30 TPE
    trials of one 100-step episode per tuned method; 10 episodes of 400 steps (8 s, the public
    code's length) per variant, 11 variants per robot, at N = 256. ``budget()`` gives the totals;
    the README states what fitted this 2-core machine.
    """

    study: ClassVar[str] = "quadruped"

    robots: tuple = ROBOTS
    """Tasks of :data:`torch_lpmppi.models.quadruped.TASKS`."""
    methods: tuple = ("Dial-MPC", "Colored Dial-MPC", "LP-Dial-MPC")
    horizon: int = 16
    num_samples: int = 256
    iterations: int = 2
    first_iterations: int = 10
    temperature: float = 0.05
    traj_factor: float = 0.5
    horizon_factor: float = 0.9
    episode_steps: int = 400
    eval_seeds: int = 10
    lp_sigma: float = 1.0
    """LP-Dial-MPC's sigma (not tuned; Dial-MPC's public default scale)."""
    lp_cutoffs: dict = field(default_factory=lambda: {"go2": [2.0, 3.0, 4.0], "aliengo": [3.0, 4.0, 5.0]})
    lp_orders: tuple = (2, 3, 4)
    tune_trials: int = 30
    tune_steps: int = 100
    tune_num_samples: int | None = None
    """N while tuning; None: ``num_samples``."""
    startup_trials: int = 8
    sampler_seed: int = 0
    fixed_params: dict = field(default_factory=dict)
    """``{method: {param: value}}``: use these instead of tuning (Dial-MPC / Colored Dial-MPC)."""
    mujoco_threads: int | None = 1
    heartbeat_interval: int = 30
    grace_period: int = 120

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(robots=("go2", "aliengo"), num_samples=8, episode_steps=6, eval_seeds=1, first_iterations=2,
                      lp_cutoffs={"go2": [3.0], "aliengo": [4.0]}, lp_orders=(2,), tune_trials=2, tune_steps=4,
                      startup_trials=1, horizon=8, heartbeat_interval=5, grace_period=15),
    }

    def __post_init__(self):
        from experiments.quadruped import METHODS, SEARCH_SPACES
        from torch_lpmppi.models.quadruped import TASKS

        if isinstance(self.robots, str) or not self.robots or any(r not in TASKS for r in self.robots):
            raise ValueError(f"robots must be a non-empty list of {list(TASKS)}, got {self.robots!r}")
        self.robots = tuple(self.robots)
        if isinstance(self.methods, str) or not self.methods or any(m not in METHODS for m in self.methods):
            raise ValueError(f"methods must be a non-empty list of {list(METHODS)}, got {self.methods!r}")
        self.methods = tuple(self.methods)
        self.horizon = check_int("horizon", self.horizon, 2)
        self.num_samples = check_int("num_samples", self.num_samples, 2)
        self.iterations = check_int("iterations", self.iterations, 1)
        self.first_iterations = check_int("first_iterations", self.first_iterations, 1)
        for name in ("temperature", "traj_factor", "horizon_factor", "lp_sigma"):
            setattr(self, name, finite_positive(name, getattr(self, name)))
        self.episode_steps = check_int("episode_steps", self.episode_steps, 1)
        self.eval_seeds = check_int("eval_seeds", self.eval_seeds, 1)
        if not isinstance(self.lp_cutoffs, dict) or any(r not in self.lp_cutoffs for r in self.robots):
            raise ValueError(f"lp_cutoffs must map every robot {list(self.robots)} to a list of cutoffs [Hz], got {self.lp_cutoffs!r}")
        nyquist = 0.5 / 0.02
        cut = {}
        for r in self.robots:
            vals = [float(c) for c in self.lp_cutoffs[r]]
            if not vals or any(not 0 < c < nyquist for c in vals):
                raise ValueError(f"lp_cutoffs[{r!r}] must be cutoffs in (0, {nyquist:g}) Hz, got {self.lp_cutoffs[r]!r}")
            cut[r] = vals
        self.lp_cutoffs = cut
        self.lp_orders = check_ints("lp_orders", self.lp_orders, 1)
        self.tune_trials = check_int("tune_trials", self.tune_trials, 1)
        self.tune_steps = check_int("tune_steps", self.tune_steps, 1)
        if self.tune_num_samples is not None:
            self.tune_num_samples = check_int("tune_num_samples", self.tune_num_samples, 2)
        self.startup_trials = check_int("startup_trials", self.startup_trials, 0)
        self.sampler_seed = check_int("sampler_seed", self.sampler_seed, 0)
        if not isinstance(self.fixed_params, dict) or any(m not in SEARCH_SPACES for m in self.fixed_params):
            raise ValueError(f"fixed_params must map tuned methods {list(SEARCH_SPACES)} to parameters, got {self.fixed_params!r}")
        if self.mujoco_threads is not None:
            self.mujoco_threads = check_int("mujoco_threads", self.mujoco_threads, 1)
        self.heartbeat_interval = check_int("heartbeat_interval", self.heartbeat_interval, 1)
        self.grace_period = check_int("grace_period", self.grace_period, self.heartbeat_interval + 1)

    @classmethod
    def with_envs(cls, values, envs):
        return {**values, "robots": list(envs)}

    # -- derived -----------------------------------------------------------------------------
    def tuned(self) -> list[str]:
        from experiments.quadruped import SEARCH_SPACES

        return [m for m in self.methods if m in SEARCH_SPACES and m not in self.fixed_params]

    def variants(self, robot: str) -> list[dict]:
        out = []
        for m in self.methods:
            if m == "LP-Dial-MPC":
                out += [dict(method=m, cutoff_hz=c, order=o) for c in self.lp_cutoffs[robot] for o in self.lp_orders]
            else:
                out.append(dict(method=m, cutoff_hz=None, order=None))
        return out

    def grid_keys(self) -> list[dict]:
        return [dict(robot=r, **v, seed=s) for r in self.robots for v in self.variants(r) for s in range(self.eval_seeds)]

    def planner_kwargs(self, tuning: bool = False) -> dict:
        n = self.tune_num_samples if (tuning and self.tune_num_samples is not None) else self.num_samples
        return dict(horizon=self.horizon, num_samples=n, iterations=self.iterations,
                    first_iterations=self.first_iterations, temperature=self.temperature,
                    traj_factor=self.traj_factor, horizon_factor=self.horizon_factor)

    def budget(self) -> dict[str, Any]:
        n_tune = self.tune_num_samples or self.num_samples
        tune_eps = len(self.robots) * len(self.tuned()) * self.tune_trials
        keys = self.grid_keys()
        per_step = self.iterations * self.horizon
        sim = (tune_eps * (self.tune_steps * per_step + (self.first_iterations - self.iterations) * self.horizon) * n_tune
               + len(keys) * (self.episode_steps * per_step + (self.first_iterations - self.iterations) * self.horizon)
               * self.num_samples)
        return {"tuning_episodes": tune_eps, "evaluation_episodes": len(keys),
                "planning_steps": tune_eps * self.tune_steps + len(keys) * self.episode_steps,
                "simulated_steps": int(sim)}


def tune_study_name(cfg: QuadrupedConfig, robot: str, method: str) -> str:
    payload = dict(robot=robot, method=method, steps=cfg.tune_steps, planner=cfg.planner_kwargs(tuning=True),
                   sampler_seed=cfg.sampler_seed)
    return f"quadruped|tune|{robot}|{method}|{identity_hash(payload)}"


def eval_study_name(cfg: QuadrupedConfig, robot: str, method: str) -> str:
    params = cfg.fixed_params.get(method) or (tune_study_name(cfg, robot, method) if method in cfg.tuned() else cfg.lp_sigma)
    payload = dict(steps=cfg.episode_steps, planner=cfg.planner_kwargs(), params=params)
    return f"quadruped|eval|{robot}|{method}|{identity_hash(payload)}"


class _Robots:
    """One (model, env) per robot and worker process, built on first use."""

    def __init__(self, threads):
        self.threads = threads
        self._made = {}

    def __call__(self, robot: str):
        if robot not in self._made:
            from torch_lpmppi.models.quadruped import QuadrupedEnv, QuadrupedModel

            self._made[robot] = (QuadrupedModel(robot, num_threads=self.threads or 1), QuadrupedEnv(robot))
        return self._made[robot]


def _episode(cfg, robots, robot, method, params, steps, seed, tuning=False):
    from experiments.quadruped import build_planner, run_episode

    model, env = robots(robot)
    ctrl = build_planner(method, params, model, seed=seed, **cfg.planner_kwargs(tuning))
    return run_episode(env, ctrl, steps, seed)


def _tune_objective(cfg, robots, robot, method, params):
    ep = _episode(cfg, robots, robot, method, params, cfg.tune_steps, TUNE_SEED_OFFSET, tuning=True)
    return ep.mean_reward, {"ms_per_step": float(np.mean(ep.plan_ms)), "first_termination": ep.first_termination}


def params_for(cfg: QuadrupedConfig, storage, robot: str, key: dict) -> dict:
    from experiments.quadruped import DEFAULTS

    method = key["method"]
    if method == "LP-Dial-MPC":
        return dict(sigma=cfg.lp_sigma, cutoff_hz=key["cutoff_hz"], order=key["order"])
    if method in cfg.fixed_params:
        return {**DEFAULTS[method], **cfg.fixed_params[method]}
    return {**DEFAULTS[method], **best_trial(storage, tune_study_name(cfg, robot, method)).params}


def _evaluate(cfg, robots, key, storage):
    params = params_for(cfg, storage, key["robot"], key)
    ep = _episode(cfg, robots, key["robot"], key["method"], params, cfg.episode_steps, key["seed"])
    attrs = {"mean_reward": ep.mean_reward, "return": float(np.sum(ep.rewards)), "mssd": ep.mssd, "msgfd": ep.msgfd,
             "ms_per_step": float(np.mean(ep.plan_ms)), "first_termination": ep.first_termination,
             "terminated_steps": ep.terminated_steps, "distance": float(ep.base[-1, 0]), "params": params,
             "feet_z": np.round(ep.feet_z, 5).tolist(), "feet_target": np.round(ep.feet_target, 5).tolist(),
             "rewards": ep.rewards.tolist()}
    for name in ("mssd", "msgfd"):
        attrs[name] = attrs[name] if np.isfinite(attrs[name]) else None
    return ep.mean_reward, attrs


def make_plan(cfg: QuadrupedConfig) -> Plan:
    from experiments.quadruped import SEARCH_SPACES

    robots = _Robots(cfg.mujoco_threads)

    def space(m):  # at most one node per planned step
        return {k: (kind, lo, min(hi, cfg.horizon) if k == "num_nodes" else hi, log)
                for k, (kind, lo, hi, log) in SEARCH_SPACES[m].items()}

    tune = [TuneTask(tune_study_name(cfg, r, m), cfg.tune_trials, space(m),
                     partial(_tune_objective, cfg, robots, r, m), cfg.sampler_seed, cfg.startup_trials, label=f"{r} {m}")
            for r in cfg.robots for m in cfg.tuned()]
    keys = cfg.grid_keys()
    grid = [GridTask(eval_study_name(cfg, r, m), [k for k in keys if k["robot"] == r and k["method"] == m],
                     partial(_evaluate, cfg, robots), label=f"{r} {m}") for r in cfg.robots for m in cfg.methods]
    return Plan(tune, grid)


def build_plan(config: dict) -> Plan:
    """Engine factory: ``"experiments.studies.quadruped:build_plan"``."""
    return make_plan(QuadrupedConfig.from_dict(config))


def collect(cfg: QuadrupedConfig, storage, out_dir: str):
    """Write ``results.csv`` (one row per episode), ``tuning.csv`` and ``traces.npz``; return the DataFrame."""
    import pandas as pd

    trials = {(r, m): grid_trials(storage, eval_study_name(cfg, r, m)) for r in cfg.robots for m in cfg.methods}
    rows, traces = [], {}
    for key in cfg.grid_keys():
        t = trials[(key["robot"], key["method"])].get(key_string(key))
        if t is None:
            raise RuntimeError(f"grid key {key} has no COMPLETE trial; rerun to finish the study")
        a = t.user_attrs["result"]
        label = variant_label(key["method"], key["cutoff_hz"], key["order"])
        rows.append(dict(study=cfg.study, robot=key["robot"], method=key["method"], variant=label,
                         cutoff_hz=key["cutoff_hz"], order=key["order"], seed=key["seed"], mean_reward=a["mean_reward"],
                         **{"return": a["return"]}, mssd=a["mssd"], msgfd=a["msgfd"], ms_per_step=a["ms_per_step"],
                         first_termination=a["first_termination"], terminated_steps=a["terminated_steps"],
                         distance=a["distance"], params=json.dumps(a["params"], sort_keys=True), trial=t.number))
        tag = f"{key['robot']}|{label}|{key['seed']}"
        traces[tag + "|feet_z"] = np.asarray(a["feet_z"])
        traces[tag + "|feet_target"] = np.asarray(a["feet_target"])
        traces[tag + "|rewards"] = np.asarray(a["rewards"])
    df = pd.DataFrame(rows)
    df.to_csv(os.path.join(out_dir, "results.csv"), index=False)
    np.savez_compressed(os.path.join(out_dir, "traces.npz"), **traces)
    tuning = []
    for r in cfg.robots:
        for m in cfg.methods:
            if m in cfg.tuned():
                name = tune_study_name(cfg, r, m)
                best = best_trial(storage, name)
                tuning.append(dict(robot=r, method=m, study_name=name, best_value=best.value,
                                   params=json.dumps(best.params, sort_keys=True)))
            elif m in cfg.fixed_params:
                tuning.append(dict(robot=r, method=m, study_name="", best_value=None,
                                   params=json.dumps(cfg.fixed_params[m], sort_keys=True)))
    pd.DataFrame(tuning).to_csv(os.path.join(out_dir, "tuning.csv"), index=False)
    return df
