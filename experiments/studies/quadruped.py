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
from typing import Annotated, Any, ClassVar

import numpy as np

from experiments.config import Positive, Range, Unique, identity_hash
from experiments.engine import GridTask, Plan, TuneTask, best_trial, grid_trials, key_string
from experiments.episode import run_episode
from experiments.methods import DIAL_METHOD_NAMES, Context, resolve_params, search_space, settings_identity
from experiments.studies.base import Study, StudyConfig, UnfinishedRun, controller_for
from experiments.tasks import make_task

__all__ = ["QuadrupedConfig", "QuadrupedStudy", "variant_label", "tune_study_name", "eval_study_name"]

TUNE_SEED_OFFSET = 10_000
ROBOTS = ("go2", "aliengo")
ROBOT_TITLES = {"go2": "Unitree Go2", "aliengo": "Unitree Aliengo (stand-in for the MAB Silver Badger)"}


def variant_label(method: str, cutoff_hz=None, order=None) -> str:
    """``"LP-Dial-MPC 3 Hz / 2"`` for a low-pass variant, else the method name."""
    if cutoff_hz is None or (isinstance(cutoff_hz, float) and np.isnan(cutoff_hz)):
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

    robots: Annotated[tuple[str, ...], Unique()] = ROBOTS
    """Quadruped tasks: go2 (Unitree Go2), aliengo (the MAB Silver Badger's stand-in)."""
    methods: Annotated[tuple[str, ...], Unique()] = DIAL_METHOD_NAMES
    """Dial-MPC, Colored Dial-MPC (tuned), LP-Dial-MPC (cutoff x order, not tuned)."""
    horizon: Annotated[int, Range(2)] = 16
    """Planning horizon H (steps of 0.02 s)."""
    num_samples: Annotated[int, Range(2)] = 256
    """Samples N per planning iteration (the nominal is one of them)."""
    iterations: Annotated[int, Range(1)] = 2
    """Diffusion iterations per control step."""
    first_iterations: Annotated[int, Range(1)] = 10
    """Diffusion iterations of an episode's first step (the public code's Ndiffuse_init)."""
    temperature: Annotated[float, Positive] = 0.05
    """Softmax temperature, in units of the rewards' standard deviation over the samples."""
    traj_factor: Annotated[float, Positive] = 0.5
    """Noise factor per diffusion iteration."""
    horizon_factor: Annotated[float, Positive] = 0.9
    """Noise factor per decision variable towards the start of the horizon."""
    episode_steps: Annotated[int, Range(1)] = 400
    """Control steps per evaluation episode (400 = 8 s, the public code's n_steps)."""
    eval_seeds: Annotated[int, Range(1)] = 10
    """Evaluation episodes per variant: planner seeds 0 .. eval_seeds - 1 (the robot starts at home)."""
    lp_sigma: Annotated[float, Positive] = 1.0
    """LP-Dial-MPC's sigma (not tuned; Dial-MPC's public default scale)."""
    lp_cutoffs: dict = field(default_factory=lambda: {"go2": [2.0, 3.0, 4.0], "aliengo": [3.0, 4.0, 5.0]})
    """JSON {robot: [cutoff Hz, ...]} of LP-Dial-MPC."""
    lp_orders: Annotated[tuple[int, ...], Range(1), Unique()] = (2, 3, 4)
    """Butterworth orders of LP-Dial-MPC."""
    tune_trials: Annotated[int, Range(1)] = 30
    """TPE trials per (robot, tuned method)."""
    tune_steps: Annotated[int, Range(1)] = 100
    """Control steps of a tuning episode (seed 10000); the objective is its mean reward."""
    tune_num_samples: Annotated[int, Range(2)] | None = None
    """N while tuning; none: num_samples."""
    startup_trials: Annotated[int, Range(0)] = 8
    """Random trials before TPE models the objective."""
    sampler_seed: Annotated[int, Range(0)] = 0
    """Seed of the TPE samplers."""
    fixed_params: dict = field(default_factory=dict)
    """JSON {method: {param: value}}: use these instead of tuning (Dial-MPC / Colored Dial-MPC)."""
    mujoco_threads: Annotated[int, Range(1)] | None = 1
    """Threads of each rollout pool (per worker)."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(robots=("go2", "aliengo"), num_samples=8, episode_steps=6, eval_seeds=1, first_iterations=2,
                      lp_cutoffs={"go2": [3.0], "aliengo": [4.0]}, lp_orders=(2,), tune_trials=2, tune_steps=4,
                      startup_trials=1, horizon=8, heartbeat_interval=5, grace_period=15),
    }

    def validate(self):
        super().validate()
        from torch_lpmppi.models.quadruped import TASKS

        if any(r not in TASKS for r in self.robots):
            raise ValueError(f"robots must be a non-empty list of {list(TASKS)}, got {list(self.robots)!r}")
        if any(m not in DIAL_METHOD_NAMES for m in self.methods):
            raise ValueError(f"methods must be a non-empty list of {list(DIAL_METHOD_NAMES)}, got {list(self.methods)!r}")
        if not isinstance(self.lp_cutoffs, dict) or any(r not in self.lp_cutoffs for r in self.robots):
            raise ValueError(f"lp_cutoffs must map every robot {list(self.robots)} to a list of cutoffs [Hz], got {self.lp_cutoffs!r}")
        self.lp_cutoffs = {r: [float(c) for c in v] for r, v in self.lp_cutoffs.items()}
        for r in self.robots:  # every variant's parameters in range (cutoff below 0.95 x Nyquist, ...)
            for v in self.variants(r):
                try:
                    resolve_params(v["method"], self.params_of(v), Context(0.02, self.horizon))
                except ValueError as err:
                    raise ValueError(f"lp_cutoffs[{r!r}] / lp_orders: {err}") from None
        for m, p in dict(self.fixed_params).items():
            if m not in self.methods or m == "LP-Dial-MPC":
                raise ValueError(f"fixed_params must map tuned methods {self.tuned_names()} to parameters, got {self.fixed_params!r}")
            resolve_params(m, p, Context(0.02, self.horizon))

    # -- derived -----------------------------------------------------------------------------
    def tuned_names(self) -> list[str]:
        return [m for m in self.methods if m != "LP-Dial-MPC"]

    def tuned(self) -> list[str]:
        return [m for m in self.tuned_names() if m not in self.fixed_params]

    def variants(self, robot: str) -> list[dict]:
        out = []
        for m in self.methods:
            if m == "LP-Dial-MPC":
                out += [dict(method=m, cutoff_hz=c, order=o) for c in self.lp_cutoffs[robot] for o in self.lp_orders]
            else:
                out.append(dict(method=m, cutoff_hz=None, order=None))
        return out

    def params_of(self, variant: dict) -> dict:
        """LP-Dial-MPC's fixed parameters of a variant (others: from tuning or fixed_params)."""
        if variant["method"] == "LP-Dial-MPC":
            return dict(sigma=self.lp_sigma, cutoff_hz=variant["cutoff_hz"], order=variant["order"])
        return dict(self.fixed_params.get(variant["method"], {}))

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
        first = (self.first_iterations - self.iterations) * self.horizon
        sim = (tune_eps * (self.tune_steps * per_step + first) * n_tune
               + len(keys) * (self.episode_steps * per_step + first) * self.num_samples)
        return {"tuning_episodes": tune_eps, "evaluation_episodes": len(keys),
                "planning_steps": tune_eps * self.tune_steps + len(keys) * self.episode_steps,
                "simulated_steps": int(sim)}


def task_identity(robot: str) -> dict:
    """Every parameter of ``robot``'s task (gains, weights, termination): part of the study names,
    so that trials of a changed task are never resumed as this one's."""
    import dataclasses

    from torch_lpmppi.models.quadruped import get_task

    d = dataclasses.asdict(get_task(robot))
    d.pop("description", None)
    return d


def tune_study_name(cfg: QuadrupedConfig, robot: str, method: str) -> str:
    payload = dict(robot=robot, method=method, steps=cfg.tune_steps, planner=cfg.planner_kwargs(tuning=True),
                   sampler_seed=cfg.sampler_seed, task=task_identity(robot), **settings_identity(cfg.planner_settings, method))
    return f"quadruped|tune|{robot}|{method}|{identity_hash(payload)}"


def eval_study_name(cfg: QuadrupedConfig, robot: str, method: str) -> str:
    params = cfg.fixed_params.get(method) or (tune_study_name(cfg, robot, method) if method in cfg.tuned() else cfg.lp_sigma)
    payload = dict(steps=cfg.episode_steps, planner=cfg.planner_kwargs(), params=params, task=task_identity(robot),
                   **settings_identity(cfg.planner_settings, method))
    return f"quadruped|eval|{robot}|{method}|{identity_hash(payload)}"


class _Tasks:
    """The quadruped tasks of one worker process, built on first use."""

    def __init__(self, threads):
        self.threads = threads
        self._made = {}

    def __call__(self, robot: str):
        if robot not in self._made:
            self._made[robot] = make_task(robot, mujoco_threads=self.threads)
        return self._made[robot]


def _episode(cfg, tasks, robot, method, params, steps, seed, tuning=False):
    task = tasks(robot)
    kw = cfg.planner_kwargs(tuning)
    h, n = kw.pop("horizon"), kw.pop("num_samples")
    ctrl = controller_for(task, method, {"temperature": kw.pop("temperature"), **params}, h, n, seed,
                          planner_settings=cfg.planner_settings, **kw)
    return run_episode(task, ctrl, steps, seed)


def _summary(ep) -> dict:
    fallen = np.flatnonzero(ep.info["fallen"])
    return {"mean_reward": float(np.mean(ep.rewards)), "return": float(ep.total_return),
            "mssd": ep.mssd if np.isfinite(ep.mssd) else None, "msgfd": ep.msgfd if np.isfinite(ep.msgfd) else None,
            "ms_per_step": float(np.mean(ep.plan_ms)), "first_termination": int(fallen[0]) if len(fallen) else None,
            "terminated_steps": int(len(fallen)), "distance": float(ep.info["base"][-1, 0])}


def _tune_objective(cfg, tasks, robot, method, params):
    ep = _episode(cfg, tasks, robot, method, params, cfg.tune_steps, TUNE_SEED_OFFSET, tuning=True)
    s = _summary(ep)
    return s["mean_reward"], {"ms_per_step": s["ms_per_step"], "first_termination": s["first_termination"]}


def params_for(cfg: QuadrupedConfig, storage, key: dict) -> dict:
    """The planner parameters of a grid key: LP's variant, ``fixed_params`` or the best tuning trial."""
    method = key["method"]
    params = cfg.params_of(key)
    if method in cfg.tuned():
        params = dict(best_trial(storage, tune_study_name(cfg, key["robot"], method)).params)
    resolved = resolve_params(method, params, Context(0.02, cfg.horizon))
    return {k: v for k, v in resolved.items() if k != "temperature"}  # the temperature is the config's


def _evaluate(cfg, tasks, key, storage):
    params = params_for(cfg, storage, key)
    ep = _episode(cfg, tasks, key["robot"], key["method"], params, cfg.episode_steps, key["seed"])
    attrs = {**_summary(ep), "params": params, "feet_z": np.round(ep.info["feet_z"], 5).tolist(),
             "feet_target": np.round(ep.info["feet_target"], 5).tolist(), "rewards": ep.rewards.tolist()}
    return attrs["mean_reward"], attrs


class QuadrupedStudy(Study):
    """``quadruped``: the paper's Figure "quadruped" (reward box plot), MSSD/MSGFD, gait picture."""

    name = "quadruped"
    about = ("Dial-MPC, Colored Dial-MPC (tuned) and LP-Dial-MPC (cutoff x order) walking a Go2 and an Aliengo "
             "(the Badger's stand-in) in closed loop (the paper's Figure 'quadruped')")
    Config = QuadrupedConfig

    def takes_envs(self) -> bool:
        return True

    def with_envs(self, values, envs):
        """``--env`` names the robots (``go2``, ``aliengo``)."""
        return {**values, "robots": envs}

    def plan(self, cfg: QuadrupedConfig) -> Plan:
        tasks = _Tasks(cfg.mujoco_threads)
        tune = [TuneTask(tune_study_name(cfg, r, m), cfg.tune_trials, search_space(m, Context(0.02, cfg.horizon)),
                         partial(_tune_objective, cfg, tasks, r, m), cfg.sampler_seed, cfg.startup_trials,
                         label=f"{r} {m}")
                for r in cfg.robots for m in cfg.tuned()]
        keys = cfg.grid_keys()
        grid = [GridTask(eval_study_name(cfg, r, m), [k for k in keys if k["robot"] == r and k["method"] == m],
                         partial(_evaluate, cfg, tasks), label=f"{r} {m}") for r in cfg.robots for m in cfg.methods]
        return Plan(tune, grid)

    def collect(self, cfg: QuadrupedConfig, storage, out_dir: str):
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
            rows.append(dict(study=self.name, robot=key["robot"], method=key["method"], variant=label,
                             cutoff_hz=key["cutoff_hz"], order=key["order"], seed=key["seed"],
                             mean_reward=a["mean_reward"], **{"return": a["return"]}, mssd=a["mssd"], msgfd=a["msgfd"],
                             ms_per_step=a["ms_per_step"], first_termination=a["first_termination"],
                             terminated_steps=a["terminated_steps"], distance=a["distance"],
                             params=json.dumps(a["params"], sort_keys=True), trial=t.number))
            tag = f"{key['robot']}|{label}|{key['seed']}"
            for name in ("feet_z", "feet_target", "rewards"):
                traces[f"{tag}|{name}"] = np.asarray(a[name])
        df = pd.DataFrame(rows)
        df.to_csv(os.path.join(out_dir, "results.csv"), index=False)
        np.savez_compressed(os.path.join(out_dir, "traces.npz"), **traces)
        tuning = []
        for r in cfg.robots:
            for m in cfg.tuned_names():
                if m in cfg.tuned():
                    name = tune_study_name(cfg, r, m)
                    best = best_trial(storage, name)
                    tuning.append(dict(robot=r, method=m, study_name=name, best_value=best.value,
                                       params=json.dumps(best.params, sort_keys=True)))
                else:
                    tuning.append(dict(robot=r, method=m, study_name="", best_value=None,
                                       params=json.dumps(cfg.fixed_params[m], sort_keys=True)))
        pd.DataFrame(tuning).to_csv(os.path.join(out_dir, "tuning.csv"), index=False)
        return df

    def render(self, results_dir: str, name: str, out: str) -> list[str]:
        """Reward box plot ``<name>_box.png``, gait picture ``<name>_gait.png``, table ``<name>.md``."""
        import pandas as pd

        from experiments.render import markdown_table

        path = os.path.join(results_dir, "results.csv")
        if not os.path.exists(path):
            raise UnfinishedRun(f"{results_dir} has no results.csv (the run has not finished)")
        df = pd.read_csv(path)
        with open(os.path.join(results_dir, "config.json")) as f:
            cfg = json.load(f)["config"]
        tpath = os.path.join(results_dir, "traces.npz")
        traces = dict(np.load(tpath)) if os.path.exists(tpath) else {}
        files = [_box(df, out, name)]
        gait = _gait(df, traces, out, name)
        md = [f"# {name}: Dial-MPC, Colored Dial-MPC and LP-Dial-MPC walking in closed loop\n\n",
              f"H = {cfg['horizon']}, N = {cfg['num_samples']}, {cfg['iterations']} diffusion iterations "
              f"({cfg['first_iterations']} on the first step), temperature {cfg['temperature']:g}, factors "
              f"{cfg['horizon_factor']:g} / {cfg['traj_factor']:g}; {cfg['episode_steps']} steps "
              f"({0.02 * cfg['episode_steps']:g} s) per episode, {cfg['eval_seeds']} seeds per variant. "
              "Reward: mean per step over the episode (higher is better; +- the standard error over seeds). "
              "Change: relative to Dial-MPC's mean reward, ``100 (R - R_Dial) / |R_Dial|``. MSSD/MSGFD of the "
              "applied actions (in [-1, 1], dt = 1). Flagged steps: mean number of steps the env flagged as "
              "terminal (upside down, a joint outside its target range (Go2) or joint limit (Aliengo), torso "
              "too low; the episode runs on, as in the public code); first flag: the median step of the first one. Distance: base x after the "
              "episode [m].\n"]
        for robot in dict.fromkeys(df.robot):
            md.append(f"\n## {ROBOT_TITLES.get(robot, robot)}\n\n")
            md.append(markdown_table(["variant", "reward", "change vs Dial-MPC", "MSSD", "MSGFD", "flagged steps",
                                      "first flag", "distance [m]", "episodes"], summary_rows(df, robot)))
        tuning = os.path.join(results_dir, "tuning.csv")
        if os.path.exists(tuning) and os.path.getsize(tuning) > 1:
            t = pd.read_csv(tuning)
            md.append("\n## Tuned parameters (best Optuna trial)\n\n")
            md.append(markdown_table(["robot", "method", "best tuning reward", "params"],
                                     [[r.robot, r.method, r.best_value, r.params] for r in t.itertuples()]))
        md.append(f"\n![reward box plot]({os.path.basename(files[0])})\n")
        if gait:
            md.append(f"\n![gait]({os.path.basename(gait)})\n")
            files.append(gait)
        p = os.path.join(out, f"{name}.md")
        with open(p, "w") as f:
            f.write("".join(md))
        return [p] + files


# -- rendering ----------------------------------------------------------------------------------
def _order(df):
    first = [v for v in ("Dial-MPC", "Colored Dial-MPC") if v in set(df.variant)]
    return first + sorted(v for v in dict.fromkeys(df.variant) if v not in first)


def summary_rows(df, robot: str) -> list[list]:
    """Per variant: mean reward +- s.e.m., change vs Dial-MPC in %, MSSD, MSGFD, flagged steps, first flag,
    distance, episodes."""
    d = df[df.robot == robot]
    base = d[d.variant == "Dial-MPC"].mean_reward.mean() if "Dial-MPC" in set(d.variant) else float("nan")
    rows = []
    for v in _order(d):
        g = d[d.variant == v]
        sem = g.mean_reward.std(ddof=1) / np.sqrt(len(g)) if len(g) > 1 else float("nan")
        change = 100.0 * (g.mean_reward.mean() - base) / abs(base) if np.isfinite(base) else float("nan")
        first = g.first_termination.dropna()
        rows.append([v, f"{g.mean_reward.mean():.4f} +- {sem:.4f}", f"{change:+.1f} %", f"{g.mssd.mean():.4g}",
                     f"{g.msgfd.mean():.4g}", f"{g.terminated_steps.mean():.0f}",
                     f"{first.median():.0f}" if len(first) else "-", f"{g.distance.mean():.2f}", len(g)])
    return rows


def _box(df, out: str, name: str) -> str:
    from experiments.render import figure

    plt = figure()
    robots = list(dict.fromkeys(df.robot))
    fig, axes = plt.subplots(1, len(robots), figsize=(6.5 * len(robots), 4.2), squeeze=False)
    for ax, robot in zip(axes[0], robots):
        d = df[df.robot == robot]
        order = _order(d)
        data = [d[d.variant == v].mean_reward.values for v in order]
        colors = ["#888888" if v == "Dial-MPC" else "#d62728" if v.startswith("Colored") else "#1f77b4" for v in order]
        bp = ax.boxplot(data, patch_artist=True, widths=0.6)
        for patch, c in zip(bp["boxes"], colors):
            patch.set_facecolor(c)
            patch.set_alpha(0.6)
        ax.set_xticks(range(1, len(order) + 1))
        ax.set_xticklabels([v.replace("LP-Dial-MPC ", "LP ").replace("Colored Dial-MPC", "Colored") for v in order],
                           rotation=60, ha="right", fontsize=8)
        ax.set_ylabel("mean reward per step")
        ax.set_title(ROBOT_TITLES.get(robot, robot), fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = os.path.join(out, f"{name}_box.png")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _gait(df, traces, out: str, name: str) -> str | None:
    from experiments.render import figure

    panels = []
    for robot in dict.fromkeys(df.robot):
        d = df[df.robot == robot]
        lp_rows = d[d.method == "LP-Dial-MPC"]
        best_lp = lp_rows.groupby("variant").mean_reward.mean().idxmax() if len(lp_rows) else None
        for v in [x for x in ("Dial-MPC", best_lp) if x is not None and x in set(d.variant)]:
            seed = int(d[d.variant == v].seed.min())
            key = f"{robot}|{v}|{seed}"
            if key + "|feet_z" in traces:
                panels.append((robot, v, seed, traces[key + "|feet_z"], traces[key + "|feet_target"]))
    if not panels:
        return None
    plt = figure()
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.1 * len(panels)), sharex=True, squeeze=False)
    colors = {"FL": "#1f77b4", "FR": "#ff7f0e", "RL": "#2ca02c", "RR": "#d62728"}
    for ax, (robot, v, seed, z, zt) in zip(axes[:, 0], panels):
        t = 0.02 * np.arange(1, len(z) + 1)
        for i, leg in enumerate(("FL", "FR", "RL", "RR")):
            if leg in ("FL", "FR"):  # the trot pairs FL+RR and FR+RL share a target
                ax.plot(t, zt[:, i], color=colors[leg], ls="--", lw=0.9, alpha=0.8, label=f"{leg} target")
            ax.plot(t, z[:, i], color=colors[leg], lw=1.0, label=f"{leg} foot")
        ax.set_ylabel("height [m]", fontsize=8)
        ax.set_title(f"{ROBOT_TITLES.get(robot, robot).split(' (')[0]}, {v}, seed {seed}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=6, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    path = os.path.join(out, f"{name}_gait.png")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
