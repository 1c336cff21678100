"""The ``arm`` study: Franka Panda reaching (task ``arm``, :mod:`experiments.tasks.arm`).

Per method and N, ``runs`` arms reach ``runs`` random goals at once (one batched controller) for
``steps`` control steps of 50 ms; the score is minus the mean final end-effector distance.
Tables: ``reaching.csv`` (one row per arm: final and closest distance, MSSD of the joint
velocities per step and per second, largest joint-limit violation) and ``summary.json``.
Report: ``<name>.md``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar

import numpy as np

from experiments import render
from experiments.config import Range, Unique
from experiments.episode import Episode
from experiments.studies.base import UnfinishedRun
from experiments.studies.batched import BatchedConfig, BatchedStudy

__all__ = ["ArmStudyConfig", "ArmStudy", "DEFAULT_ARM_PARAMS"]

#: Hand-tuned on 8 arms x 60 steps, N = 64, seed 0 (7-8 settings each; sigma in rad/s).
DEFAULT_ARM_PARAMS = {
    "MPPI": dict(temperature=1.0, sigma=0.2),
    "LP-MPPI": dict(temperature=2.0, sigma=0.2, cutoff_hz=3.0, order=2),
}


@dataclass
class ArmStudyConfig(BatchedConfig):
    """Reaching: per method and N, runs arms x steps control steps (defaults: the README's run)."""

    num_samples: Annotated[tuple[int, ...], Range(1), Unique()] = (64,)
    """Sample counts N; every method is evaluated (and tuned) at each."""
    horizon: Annotated[int, Range(2)] = 20
    """Planning horizon H (steps of 50 ms)."""
    runs: Annotated[int, Range(1)] = 8
    """Arms (and goals) per (method, N), planned in one batched call."""
    params: dict = field(
        default_factory=lambda: {k: dict(v) for k, v in DEFAULT_ARM_PARAMS.items()}
    )
    """JSON {method: {param: value}}: the evaluated parameters when tune_trials = 0; when tuning,
    the values of the parameters that are not searched (e.g. the temperature)."""
    steps: Annotated[int, Range(3)] = 60
    """Control steps of an evaluated episode."""
    tune_steps: Annotated[int, Range(3)] = 40
    """Control steps of a tuning episode."""

    TASK: ClassVar[str] = "arm"
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(
            runs=2, steps=5, num_samples=(8,), horizon=10, heartbeat_interval=5, grace_period=15
        ),
    }

    def episode_steps(self) -> int:
        return self.steps

    def tuning_steps(self) -> int:
        return self.tune_steps


class ArmStudy(BatchedStudy):
    """``arm``: final distance to the goal and smoothness per method and N; report: one table."""

    name = "arm"
    about = (
        "Franka Panda reaching (task arm, pytorch-kinematics): final goal distance and MSSD, "
        "batched over arms"
    )
    Config = ArmStudyConfig

    def score(self, episodes: list[Episode]) -> float:
        """Minus the mean final end-effector distance [m]."""
        return -float(np.mean([e.info["distance"][-1] for e in episodes]))

    def record(self, task, episodes: list[Episode]) -> dict[str, Any]:
        dt = float(task.dt)
        return dict(
            final_distance_m=[float(e.info["distance"][-1]) for e in episodes],
            min_distance_m=[float(e.info["distance"].min()) for e in episodes],
            mssd_per_step=[e.mssd for e in episodes],
            mssd_per_s=[e.mssd / dt**4 for e in episodes],
            limit_violation=[float(e.info["limit_violation"].max()) for e in episodes],
            plan_ms=float(np.median(episodes[0].plan_ms)),
            dt=dt,
        )

    def write(self, cfg, out_dir: str, results: list[dict]):
        import pandas as pd

        rows, summary = [], []
        for r in results:
            res = r["result"]
            for b, d in enumerate(res["final_distance_m"]):
                rows.append(
                    dict(
                        method=r["method"],
                        num_samples=r["num_samples"],
                        arm=b,
                        final_distance_m=d,
                        min_distance_m=res["min_distance_m"][b],
                        mssd=res["mssd_per_step"][b],
                        mssd_per_s=res["mssd_per_s"][b],
                        limit_violation=res["limit_violation"][b],
                    )
                )
            summary.append(
                dict(
                    method=r["method"],
                    num_samples=r["num_samples"],
                    params=r["params"],
                    plan_ms=res["plan_ms"],
                    dt=res["dt"],
                )
            )
        df = pd.DataFrame(rows)
        df.to_csv(os.path.join(out_dir, "reaching.csv"), index=False, float_format="%.6g")
        with open(os.path.join(out_dir, "summary.json"), "w") as f:
            json.dump(dict(summary=summary, arms=cfg.runs, steps=cfg.steps), f, indent=2)
        return df

    def render(self, results_dir: str, name: str, out: str) -> list[str]:
        """``<name>.md``: final distance (median, mean, max) [mm], MSSD [rad^2/s^6] and the largest
        joint-limit violation per method and N."""
        import pandas as pd

        path = os.path.join(results_dir, "reaching.csv")
        if not os.path.exists(path):
            raise UnfinishedRun(f"{results_dir} has no reaching.csv (the run has not finished)")
        df = pd.read_csv(path)
        with open(os.path.join(results_dir, "summary.json")) as f:
            doc = json.load(f)
        plan = {(s["method"], int(s["num_samples"])): s["plan_ms"] for s in doc["summary"]}
        rows = []
        for (m, n), g in df.groupby(["method", "num_samples"], sort=False):
            d = g.final_distance_m * 1e3
            rows.append(
                [
                    m,
                    int(n),
                    f"{d.median():.1f}",
                    f"{d.mean():.1f}",
                    f"{d.max():.1f}",
                    f"{g.mssd_per_s.median():.3g}",
                    f"{g.limit_violation.max():.3g}",
                    f"{plan[(m, int(n))]:.1f}",
                ]
            )
        fp = os.path.join(out, f"{name}.md")
        with open(fp, "w") as f:
            f.write(f"# {name}: Panda reaching, {doc['arms']} arms x {doc['steps']} steps\n\n")
            f.write(
                render.markdown_table(
                    [
                        "method",
                        "N",
                        "final distance median [mm]",
                        "mean [mm]",
                        "max [mm]",
                        "MSSD median [rad^2/s^6]",
                        "max limit violation [rad]",
                        "plan [ms]",
                    ],
                    rows,
                )
            )
        return [fp]
