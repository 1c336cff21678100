"""The ``overhead`` study: median planning time of each method relative to MPPI (the paper's
Table "time"), on a heavy model (Ant-v5, H=15, N=100) and a light one (the torch F1TENTH car,
H=30, N=10).

Timings must be comparable, so this study runs in one process (no Optuna, no workers): for
each env, every round runs one closed-loop episode per method, the method order rotated from
round to round, with the same seed for all methods in a round; warm-up rounds are discarded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, ClassVar, Sequence

import numpy as np

from experiments.envs import get_env, make_runner
from experiments.methods import METHOD_NAMES, Context, build_controller, resolve_params
from experiments.studies.common import StudyConfig, check_envs, check_int, check_methods, finite_positive

__all__ = ["OverheadConfig", "run_overhead", "summarize"]


@dataclass
class OverheadConfig(StudyConfig):
    """Planning time per control step, all methods side by side in one process.

    Preset ``paper``: Ant-v5 (H=15, N=100) and car (H=30, N=10), 200 steps x 5 timed rounds
    per method (after 1 warm-up round) = 1000 timed planning calls per method and env.
    """

    study: ClassVar[str] = "overhead"

    cases: tuple = (("Ant-v5", 15, 100), ("car", 30, 10))
    """``(env, H, N)`` triples."""
    methods: tuple = METHOD_NAMES
    """Methods to time; must include MPPI (the reference)."""
    steps: int = 200
    """Planning calls per episode."""
    rounds: int = 5
    """Timed episodes per method and env."""
    warmup_rounds: int = 1
    """Untimed episodes per method and env before the timed ones."""
    fixed_params: dict = field(default_factory=dict)
    """``{method: {param: value}}``; other parameters take their defaults (timing hardly depends on them)."""
    temperature: float = 1e-2
    """Softmax temperature lambda."""
    seed: int = 0
    """Round r uses seed ``seed + r`` for every method."""
    mujoco_threads: int | None = 1
    """Threads of the MuJoCo rollout pool."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(cases=(("Ant-v5", 10, 10), ("car", 30, 10)), steps=15, rounds=2, warmup_rounds=1),
    }

    def __post_init__(self):
        if isinstance(self.cases, (str, bytes)) or not self.cases:
            raise ValueError(f"cases must be a non-empty list of (env, horizon, num_samples), got {self.cases!r}")
        cases = []
        for c in self.cases:
            if len(c) != 3:
                raise ValueError(f"each case must be (env, horizon, num_samples), got {c!r}")
            env, h, n = c
            check_envs([env])
            cases.append((env, check_int("horizon", h, 2), check_int("num_samples", n, 1)))
        self.cases = tuple(cases)
        self.methods = check_methods(self.methods)
        if "MPPI" not in self.methods:
            raise ValueError(f"methods must include 'MPPI' (the reference), got {list(self.methods)}")
        self.steps = check_int("steps", self.steps, 1)
        self.rounds = check_int("rounds", self.rounds, 1)
        self.warmup_rounds = check_int("warmup_rounds", self.warmup_rounds, 0)
        self.temperature = finite_positive("temperature", self.temperature)
        self.seed = check_int("seed", self.seed, 0)
        if self.mujoco_threads is not None:
            self.mujoco_threads = check_int("mujoco_threads", self.mujoco_threads, 1)
        for method in self.methods:
            for env, h, _ in self.cases:
                try:
                    resolve_params(method, {"temperature": self.temperature, **self.fixed_params.get(method, {})},
                                   Context(get_env(env).dt, h))
                except ValueError as err:
                    raise ValueError(f"parameters of {method} for {env} (dt={get_env(env).dt:g} s), H={h}: {err}") from None

    @classmethod
    def with_envs(cls, values: dict[str, Any], envs: Sequence[str]) -> dict[str, Any]:
        """Cases for ``envs``: an env's own (H, N) from the preset if it has one, else the first case's."""
        cases = [tuple(c) for c in values.get("cases", cls.cases)]
        by_env = {c[0]: c for c in cases}
        _, h0, n0 = cases[0]
        return {**values, "cases": [by_env.get(e, (e, h0, n0)) for e in envs]}

    def budget(self) -> dict[str, Any]:
        eps = len(self.cases) * len(self.methods) * (self.rounds + self.warmup_rounds)
        return {"episodes": eps, "timed_planning_calls": len(self.cases) * len(self.methods) * self.rounds * self.steps}


def run_overhead(cfg: OverheadConfig, out_dir: str, progress: bool = True):
    """Time every method; write ``overhead.csv`` (one row per timed planning call) and
    ``overhead_summary.csv``. Returns ``(raw, summary)`` DataFrames."""
    import pandas as pd
    import torch
    from tqdm.auto import tqdm

    torch.set_num_threads(1)
    rows = []
    total = sum(len(cfg.methods) * (cfg.rounds + cfg.warmup_rounds) for _ in cfg.cases)
    with tqdm(total=total, desc="overhead", disable=not progress) as bar:
        for env, h, n in cfg.cases:
            runner = make_runner(env, cfg.mujoco_threads)
            try:
                for r in range(cfg.warmup_rounds + cfg.rounds):
                    k = r % len(cfg.methods)
                    order = cfg.methods[k:] + cfg.methods[:k]
                    seed = cfg.seed + r
                    for method in order:
                        bar.set_postfix_str(f"{env} {method}")
                        params = {"temperature": cfg.temperature, **cfg.fixed_params.get(method, {})}
                        ctrl = build_controller(method, params, nu=runner.nu, horizon=h, num_samples=n, dt=runner.dt,
                                                u_min=runner.u_min, u_max=runner.u_max, seed=seed, **runner.controller_kwargs)
                        res = runner.run(ctrl, cfg.steps, seed)
                        if r >= cfg.warmup_rounds:
                            for step, ms in enumerate(np.asarray(res.plan_ms)):
                                rows.append(dict(env=env, method=method, horizon=h, num_samples=n,
                                                 round=r - cfg.warmup_rounds, step=step, plan_ms=float(ms)))
                        bar.update(1)
            finally:
                runner.close()
    raw = pd.DataFrame(rows)
    summary = summarize(raw)
    raw.to_csv(os.path.join(out_dir, "overhead.csv"), index=False)
    summary.to_csv(os.path.join(out_dir, "overhead_summary.csv"), index=False)
    return raw, summary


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
