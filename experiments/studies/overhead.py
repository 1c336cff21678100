"""The ``overhead`` study: median planning time of each method relative to MPPI (the paper's
Table "time"), on a heavy model (Ant-v5, H=15, N=100) and a light one (the torch F1TENTH car,
H=30, N=10).

Timings must be comparable, so this study runs with one worker (``max_workers = 1``): one grid
key per (case, round); a round runs one closed-loop episode per method, the method order
rotated from round to round, with the same seed for all methods in a round. Before its first
timed round of a case, a process runs ``warmup_rounds`` untimed rounds (so a resumed run warms up
again). Keys finished before a kill are kept, as in every study.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar

import numpy as np

from experiments import render
from experiments.config import Positive, Range, Unique, check_value, identity_hash
from experiments.engine import GridTask, Plan, grid_trials, key_string
from experiments.episode import run_episode
from experiments.methods import METHOD_NAMES, Context, resolve_params, settings_identity
from experiments.studies.base import Study, StudyConfig, check_envs, check_methods, controller_for
from experiments.tasks import get_task, make_task

__all__ = ["OverheadConfig", "OverheadStudy", "summarize"]


@dataclass
class OverheadConfig(StudyConfig):
    """Planning time per control step, all methods side by side in one process.

    Preset ``paper``: Ant-v5 (H=15, N=100) and car (H=30, N=10), 200 steps x 5 timed rounds
    per method (after 1 warm-up round) = 1000 timed planning calls per method and env.
    """

    cases: tuple = (("Ant-v5", 15, 100), ("car", 30, 10))
    """JSON list of [env, H, N] triples."""
    methods: Annotated[tuple[str, ...], Unique()] = METHOD_NAMES
    """Methods to time; must include MPPI (the reference)."""
    steps: Annotated[int, Range(1)] = 200
    """Planning calls per episode."""
    rounds: Annotated[int, Range(1)] = 5
    """Timed episodes per method and env."""
    warmup_rounds: Annotated[int, Range(0)] = 1
    """Untimed episodes per method and env before the timed ones (per process)."""
    fixed_params: dict = field(default_factory=dict)
    """JSON {method: {param: value}}; other parameters take their defaults (timing hardly depends
    on them)."""
    temperature: Annotated[float, Positive] = 1e-2
    """Softmax temperature lambda."""
    seed: Annotated[int, Range(0)] = 0
    """Round r (warm-up rounds first) uses seed seed + r for every method."""
    mujoco_threads: Annotated[int, Range(1)] | None = 1
    """Threads of the MuJoCo rollout pool."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(
            cases=(("Ant-v5", 10, 10), ("car", 30, 10)),
            steps=15,
            rounds=2,
            warmup_rounds=1,
            heartbeat_interval=5,
            grace_period=15,
        ),
    }

    def validate(self):
        super().validate()
        if isinstance(self.cases, (str, bytes)) or not self.cases:
            raise ValueError(
                f"cases must be a non-empty list of (env, horizon, num_samples), got {self.cases!r}"
            )
        cases = []
        for c in self.cases:
            if isinstance(c, (str, bytes)) or len(c) != 3:
                raise ValueError(f"each case must be (env, horizon, num_samples), got {c!r}")
            env, h, n = c
            check_envs([env])
            cases.append(
                (
                    env,
                    check_value("horizon", h, Annotated[int, Range(2)]),
                    check_value("num_samples", n, Annotated[int, Range(1)]),
                )
            )
        self.cases = tuple(cases)
        check_methods(self.methods)
        if "MPPI" not in self.methods:
            raise ValueError(
                f"methods must include 'MPPI' (the reference), got {list(self.methods)}"
            )
        for method in self.methods:
            for env, h, _ in self.cases:
                try:
                    resolve_params(
                        method,
                        {"temperature": self.temperature, **self.fixed_params.get(method, {})},
                        Context(get_task(env).dt, h),
                    )
                except ValueError as err:
                    raise ValueError(
                        f"parameters of {method} for {env} (dt={get_task(env).dt:g} s), "
                        f"H={h}: {err}"
                    ) from None

    def budget(self) -> dict[str, Any]:
        eps = len(self.cases) * len(self.methods) * (self.rounds + self.warmup_rounds)
        return {
            "episodes": eps,
            "timed_planning_calls": len(self.cases) * len(self.methods) * self.rounds * self.steps,
        }


def _study_name(cfg: OverheadConfig, env: str, h: int, n: int) -> str:
    payload = dict(
        methods=list(cfg.methods),
        steps=cfg.steps,
        warmup_rounds=cfg.warmup_rounds,
        fixed_params=cfg.fixed_params,
        temperature=cfg.temperature,
        seed=cfg.seed,
    )
    for method in cfg.methods:
        payload.update(
            {f"{method} {k}": v for k, v in settings_identity(cfg.planner_settings, method).items()}
        )
    return f"overhead|{env}|H{h}|N{n}|{identity_hash(payload)}"


class _Timer:
    """Tasks of one process and which cases it has warmed up."""

    def __init__(self, cfg: OverheadConfig):
        self.cfg, self.tasks, self.warm = cfg, {}, set()

    def round(self, env: str, h: int, n: int, r: int) -> dict[str, list[float]]:
        """Round ``r`` (counting warm-up rounds): one episode per method;
        ``{method: plan_ms (steps,)}``."""
        cfg = self.cfg
        if env not in self.tasks:
            self.tasks[env] = make_task(env, mujoco_threads=cfg.mujoco_threads)
        task = self.tasks[env]
        k = r % len(cfg.methods)
        out = {}
        for method in cfg.methods[k:] + cfg.methods[:k]:
            params = {"temperature": cfg.temperature, **cfg.fixed_params.get(method, {})}
            ctrl = controller_for(
                task, method, params, h, n, cfg.seed + r, planner_settings=cfg.planner_settings
            )
            out[method] = run_episode(task, ctrl, cfg.steps, cfg.seed + r).plan_ms.tolist()
        return out

    def __call__(self, key: dict, storage):
        env, h, n, r = key["env"], key["horizon"], key["num_samples"], key["round"]
        if (env, h, n) not in self.warm:
            for w in range(self.cfg.warmup_rounds):
                self.round(env, h, n, w)
            self.warm.add((env, h, n))
        times = self.round(env, h, n, self.cfg.warmup_rounds + r)
        return float(np.median(times["MPPI"])), {"plan_ms": times}


def summarize(raw):
    """Median planning time per (env, method) and its change relative to MPPI in percent.

    ``relative_pct = 100 * (median / median_MPPI - 1)`` (same env).
    """
    g = raw.groupby(["env", "horizon", "num_samples", "method"], sort=False)["plan_ms"]
    summary = g.median().rename("median_ms").reset_index()
    summary["calls"] = g.size().values
    ref = summary[summary.method == "MPPI"].set_index("env")["median_ms"]
    summary["relative_pct"] = 100.0 * (summary["median_ms"] / summary["env"].map(ref) - 1.0)
    return summary


class OverheadStudy(Study):
    """``overhead``: planning time per control step relative to MPPI; report: one table."""

    name = "overhead"
    about = (
        "planning time per control step of every method relative to MPPI (the paper's Table 'time')"
    )
    Config = OverheadConfig
    max_workers = 1

    def takes_envs(self) -> bool:
        return True

    def with_envs(self, values: dict[str, Any], envs: list[str]) -> dict[str, Any]:
        """Cases for ``envs``: an env's own (H, N) from the preset if it has one, else the first
        case's."""
        cases = [tuple(c) for c in values.get("cases", OverheadConfig.cases)]
        by_env = {c[0]: c for c in cases}
        _, h0, n0 = cases[0]
        return {**values, "cases": [by_env.get(e, (e, h0, n0)) for e in envs]}

    def keys(self, cfg: OverheadConfig, env: str, h: int, n: int) -> list[dict]:
        return [dict(env=env, horizon=h, num_samples=n, round=r) for r in range(cfg.rounds)]

    def plan(self, cfg: OverheadConfig) -> Plan:
        timer = _Timer(cfg)
        return Plan(
            grid=[
                GridTask(
                    _study_name(cfg, env, h, n),
                    self.keys(cfg, env, h, n),
                    timer,
                    label=f"{env} H={h} N={n}",
                )
                for env, h, n in cfg.cases
            ]
        )

    def collect(self, cfg: OverheadConfig, storage, out_dir: str):
        """Write ``overhead.csv`` (one row per timed planning call) and ``overhead_summary.csv``;
        returns the summary."""
        import pandas as pd

        rows = []
        for env, h, n in cfg.cases:
            trials = grid_trials(storage, _study_name(cfg, env, h, n))
            for key in self.keys(cfg, env, h, n):
                t = trials.get(key_string(key))
                if t is None:
                    raise RuntimeError(
                        f"overhead key {key} has no COMPLETE trial; rerun to finish the study"
                    )
                for method in cfg.methods:
                    for step, ms in enumerate(t.user_attrs["result"]["plan_ms"][method]):
                        rows.append(
                            dict(
                                env=env,
                                method=method,
                                horizon=h,
                                num_samples=n,
                                round=key["round"],
                                step=step,
                                plan_ms=float(ms),
                            )
                        )
        raw = pd.DataFrame(rows)
        summary = summarize(raw)
        raw.to_csv(os.path.join(out_dir, "overhead.csv"), index=False)
        summary.to_csv(os.path.join(out_dir, "overhead_summary.csv"), index=False)
        return summary

    def render(self, results_dir: str, name: str, out: str) -> list[str]:
        """Median planning time per method and relative to MPPI: ``<name>.md``."""
        import pandas as pd

        path = os.path.join(results_dir, "overhead_summary.csv")
        if not os.path.exists(path):
            raise ValueError(
                f"{results_dir} has no overhead_summary.csv (the run has not finished)"
            )
        summary = pd.read_csv(path)
        order = {m: i for i, m in enumerate(METHOD_NAMES)}
        methods = sorted(dict.fromkeys(summary.method), key=lambda m: order.get(m, len(order)))
        rows = []
        for env, g in summary.groupby("env", sort=False):
            g = g.set_index("method")
            h, n = int(g.horizon.iloc[0]), int(g.num_samples.iloc[0])
            rows.append(
                [f"{env} (H={h}, N={n})"]
                + [
                    f"{g.loc[m, 'median_ms']:.3g} ms ({g.loc[m, 'relative_pct']:+.1f}%)"
                    if m in g.index
                    else "-"
                    for m in methods
                ]
            )
        fp = os.path.join(out, f"{name}.md")
        with open(fp, "w") as f:
            f.write(f"# {name}: median planning time per control step, relative to MPPI\n\n")
            f.write(render.markdown_table(["env"] + methods, rows))
        return [fp]
