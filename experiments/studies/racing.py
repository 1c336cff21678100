"""The ``racing`` study: the paper's F1TENTH time trial (task ``car``,
:mod:`experiments.tasks.racing`).

Per method and N, ``runs`` time trials of ``duration_s`` seconds start together at rest on the
start line (one batched controller); the score of a run is the distance covered along the
centerline. Parameters are the hand-tuned :data:`DEFAULT_PARAMS` (``tune_trials = 0``) or tuned
with TPE per (method, N) on short batches of the tuning seed, where a run that leaves the track
scores 0 (it would have crashed the real car).

Tables: ``distances.csv`` (one row per run), ``summary.json`` (per method and N), and with
tuning ``tuned_params.json``; ``lines.json`` keeps run 0's driven line per method at the largest N.
Report: ``<name>.md`` (the table), ``<name>_box.png`` (distance per run), ``<name>_line.png``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar

import numpy as np

import torch_lpmppi as lp
from experiments import render, stats
from experiments.config import Positive, Range, Unique
from experiments.episode import Episode
from experiments.studies.base import UnfinishedRun
from experiments.studies.batched import BatchedConfig, BatchedStudy
from experiments.tasks import make_task
from experiments.tasks.racing import RacingConfig

__all__ = ["RacingStudyConfig", "RacingStudy", "DEFAULT_PARAMS", "SEARCH_SPACE", "RACING_METHODS"]

RACING_METHODS = ("MPPI", "LP-MPPI", "ColoredMPPI", "SCP-MPPI", "SMPPI")

#: Hand-tuned per-method parameters (sigma per control: steering [rad], acceleration [m/s^2]; for
#: SMPPI sigma is on the control *derivative*, per second). Chosen by hand among 2-7 settings per
#: method on 10 s trials (4 runs, seed 1, N = 10 and 50); see experiments/README_racing.md.
DEFAULT_PARAMS: dict[str, dict] = {
    "MPPI": dict(temperature=0.5, sigma=[0.1, 2.0]),
    "LP-MPPI": dict(temperature=0.5, sigma=[0.1, 2.0], cutoff_hz=3.0, order=2),
    "ColoredMPPI": dict(temperature=0.5, sigma=[0.1, 2.0], beta=1.0),
    "SCP-MPPI": dict(temperature=0.5, sigma=[0.1, 2.0], num_knots=8),
    "SMPPI": dict(temperature=0.5, sigma=[2.0, 40.0], smoothness_weight=0.01),
}

#: Search ranges per method: sigma per control [steering rad, acceleration m/s^2] (SMPPI: of the
#: control derivative, per second); the other parameters keep the registry's ranges (cutoff <=
#: 0.95 x Nyquist = 9.5 Hz, knots <= H - 1 = 29).
SEARCH_SPACE: dict[str, dict] = {
    "MPPI": {"sigma": [[0.02, 0.4], [0.5, 8.0]]},
    "LP-MPPI": {"sigma": [[0.02, 0.4], [0.5, 8.0]]},
    "ColoredMPPI": {"sigma": [[0.02, 0.4], [0.5, 8.0]]},
    "SCP-MPPI": {"sigma": [[0.02, 0.4], [0.5, 8.0]]},
    "SMPPI": {"sigma": [[0.2, 8.0], [4.0, 160.0]]},
}


@dataclass
class RacingStudyConfig(BatchedConfig):
    """The time trial: per method and N, runs x duration_s seconds (defaults: the paper's protocol
    with the hand-tuned parameters; the paper tuned 50 TPE trials per method)."""

    methods: Annotated[tuple[str, ...], Unique()] = RACING_METHODS
    """Methods of the registry (python -m experiments list)."""
    num_samples: Annotated[tuple[int, ...], Range(1), Unique()] = (10, 50)
    """Sample counts N; every method is evaluated (and tuned) at each."""
    horizon: Annotated[int, Range(2)] = 30
    """Planning horizon H (planner steps of 50 ms)."""
    runs: Annotated[int, Range(1)] = 15
    """Time trials per (method, N), simulated as one batch."""
    params: dict = field(default_factory=lambda: {k: dict(v) for k, v in DEFAULT_PARAMS.items()})
    """JSON {method: {param: value}}: the evaluated parameters when tune_trials = 0; when tuning,
    the values of the parameters that are not searched (e.g. the temperature)."""
    search_space: dict = field(
        default_factory=lambda: {k: dict(v) for k, v in SEARCH_SPACE.items()}
    )
    """JSON {method: {param: [low, high]}} (sigma: one [low, high] per control): tuning ranges."""
    duration_s: Annotated[float, Positive] = 30.0
    """Length of an evaluated time trial [s]."""
    tune_duration_s: Annotated[float, Positive] = 10.0
    """Length of a tuning trial [s]."""
    compile: bool = False
    """torch.compile the planner's dynamics and cost (about 30 s once, then 2-4x faster on CPU)."""

    TASK: ClassVar[str] = "car"
    RUN_ONLY: ClassVar[tuple[str, ...]] = BatchedConfig.RUN_ONLY + ("compile",)
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "tuned": dict(tune_trials=50),
        "smoke": dict(
            methods=("MPPI", "LP-MPPI"),
            num_samples=(5,),
            runs=2,
            duration_s=0.5,
            tune_trials=2,
            tune_runs=1,
            tune_duration_s=0.3,
            startup_trials=1,
            heartbeat_interval=5,
            grace_period=15,
        ),
    }

    def episode_steps(self) -> int:
        return max(1, int(round(self.duration_s * RacingConfig().control_hz)))

    def tuning_steps(self) -> int:
        return max(1, int(round(self.tune_duration_s * RacingConfig().control_hz)))


class RacingStudy(BatchedStudy):
    """``racing``: distance in the time trial per method and N; report: box plot, driven lines,
    table."""

    name = "racing"
    about = (
        "F1TENTH oval time trial (task car): distance in duration_s per run, hand-tuned or "
        "TPE-tuned"
    )
    Config = RacingStudyConfig

    def make_task(self, cfg):
        return make_task("car", compile=cfg.compile)

    def score(self, episodes: list[Episode]) -> float:
        """Mean distance, a run that left the track scoring 0."""
        return float(
            np.mean([0.0 if e.info["off_track"].any() else e.total_return for e in episodes])
        )

    def record(self, task, episodes: list[Episode]) -> dict[str, Any]:
        e0 = episodes[0]
        return dict(
            distances_m=[e.total_return for e in episodes],
            off_track_per_run=[int(e.info["off_track"].sum()) for e in episodes],
            mssd_per_run=[e.mssd for e in episodes],
            mssd_steer_per_run=[
                lp.metrics.mssd(e.actions[:, 0]) if e.steps >= 3 else math.nan for e in episodes
            ],
            plan_ms=float(np.median(e0.plan_ms)),
            track_length_m=float(task.track.length),
            line=dict(
                x=e0.info["x"].tolist(), y=e0.info["y"].tolist(), speed=e0.info["speed"].tolist()
            ),
        )

    def write(self, cfg, out_dir: str, results: list[dict]):
        import pandas as pd

        rows, summary, lines = [], [], {}
        n_max = max(cfg.num_samples)
        for r in results:
            res = r["result"]
            d = np.asarray(res["distances_m"])
            for b in range(len(d)):
                rows.append(
                    dict(
                        method=r["method"],
                        num_samples=r["num_samples"],
                        run=b,
                        distance_m=d[b],
                        laps=d[b] / res["track_length_m"],
                        off_track_steps=res["off_track_per_run"][b],
                        mssd=res["mssd_per_run"][b],
                        mssd_steer=res["mssd_steer_per_run"][b],
                    )
                )
            summary.append(
                dict(
                    method=r["method"],
                    num_samples=r["num_samples"],
                    median_m=float(np.median(d)),
                    mean_m=float(d.mean()),
                    min_m=float(d.min()),
                    max_m=float(d.max()),
                    off_track_steps=int(sum(res["off_track_per_run"])),
                    mssd_median=float(np.median(res["mssd_per_run"])),
                    mssd_steer_median=float(np.median(res["mssd_steer_per_run"])),
                    plan_ms=res["plan_ms"],
                )
            )
            if r["num_samples"] == n_max:
                lines[r["method"]] = res["line"]
        df = pd.DataFrame(rows)
        df.to_csv(os.path.join(out_dir, "distances.csv"), index=False, float_format="%.6g")
        with open(os.path.join(out_dir, "summary.json"), "w") as f:
            json.dump(
                dict(method_params=_params(results), summary=summary, tuned=cfg.tune_trials > 0),
                f,
                indent=2,
            )
        with open(os.path.join(out_dir, "lines.json"), "w") as f:
            json.dump(dict(num_samples=n_max, duration_s=cfg.duration_s, lines=lines), f)
        return df

    def render(self, results_dir: str, name: str, out: str) -> list[str]:
        """``<name>.md`` (median, mean, min, max distance, off-track steps, MSSD per method and N),
        ``<name>_box.png`` and, when ``lines.json`` is there, ``<name>_line.png``."""
        import pandas as pd

        path = os.path.join(results_dir, "distances.csv")
        if not os.path.exists(path):
            raise UnfinishedRun(f"{results_dir} has no distances.csv (the run has not finished)")
        df = pd.read_csv(path)
        plan_ms = {}
        sp = os.path.join(results_dir, "summary.json")
        if os.path.exists(sp):
            with open(sp) as f:
                plan_ms = {
                    (s["method"], int(s["num_samples"])): s.get("plan_ms")
                    for s in json.load(f)["summary"]
                }
        order = [m for m in RACING_METHODS if m in set(df.method)] + [
            m for m in dict.fromkeys(df.method) if m not in RACING_METHODS
        ]
        rows = []
        for n in sorted(df.num_samples.unique()):
            for m in order:
                g = df[(df.method == m) & (df.num_samples == n)]
                if len(g) == 0:
                    continue
                ms = plan_ms.get((m, int(n)))
                rows.append(
                    [
                        m,
                        int(n),
                        f"{g.distance_m.median():.2f}",
                        f"{g.distance_m.mean():.2f}",
                        f"{g.distance_m.min():.2f}",
                        f"{g.distance_m.max():.2f}",
                        int(g.off_track_steps.sum()),
                        f"{g.mssd.median():.4g}",
                        f"{g.mssd_steer.median():.3g}",
                        "-" if ms is None else f"{ms:.1f}",
                    ]
                )
        # LP-MPPI's median minus each baseline's, paired by run (the same start state)
        diff_rows = []
        if "LP-MPPI" in order:
            for n in sorted(df.num_samples.unique()):
                ref = df[(df.method == "LP-MPPI") & (df.num_samples == n)].sort_values("run")
                for m in order:
                    g = df[(df.method == m) & (df.num_samples == n)].sort_values("run")
                    if m == "LP-MPPI" or len(g) < 2 or list(g.run) != list(ref.run):
                        continue
                    d, (lo, hi) = stats.paired_median_difference(
                        ref.distance_m.values, g.distance_m.values
                    )
                    diff_rows.append([m, int(n), len(g), f"{d:+.2f}", f"[{lo:+.2f}, {hi:+.2f}]"])
        md = os.path.join(out, f"{name}.md")
        with open(md, "w") as f:
            f.write(
                f"# {name}: distance covered per run (median over runs), off-track steps, MSSD\n\n"
            )
            f.write(
                render.markdown_table(
                    [
                        "method",
                        "N",
                        "median [m]",
                        "mean [m]",
                        "min [m]",
                        "max [m]",
                        "off-track steps",
                        "MSSD (median)",
                        "steering MSSD (median)",
                        "plan [ms]",
                    ],
                    rows,
                )
            )
            if diff_rows:
                f.write(
                    "\nLP-MPPI's median distance minus the baseline's, runs paired by index (the "
                    "same start state), with the 95 % paired bootstrap interval (10,000 resamples "
                    "of the runs):\n\n"
                )
                f.write(
                    render.markdown_table(
                        ["baseline", "N", "runs", "LP-MPPI - baseline [m]", "95 % interval"],
                        diff_rows,
                    )
                )
        plt = render.figure()
        ns = sorted(df.num_samples.unique())
        fig, axes = plt.subplots(1, len(ns), figsize=(3.2 * len(ns) + 1, 3.2), squeeze=False)
        for ax, n in zip(axes[0], ns):
            ax.boxplot(
                [df[(df.method == m) & (df.num_samples == n)].distance_m.values for m in order]
            )
            ax.set_xticks(range(1, len(order) + 1), order)
            ax.set_title(f"N = {n}")
            ax.set_ylabel("distance [m]" if n == ns[0] else "")
            ax.tick_params(axis="x", labelrotation=30, labelsize=8)
            ax.grid(axis="y", alpha=0.3)
        fig.tight_layout()
        box = os.path.join(out, f"{name}_box.png")
        fig.savefig(box, dpi=110)
        plt.close(fig)
        files = [md, box]
        lp_path = os.path.join(results_dir, "lines.json")
        if os.path.exists(lp_path):
            with open(lp_path) as f:
                doc = json.load(f)
            files.append(self._plot_lines(doc, os.path.join(out, f"{name}_line.png")))
        return files

    @staticmethod
    def _plot_lines(doc: dict, path: str) -> str:
        from experiments.tasks.racing import RacingTask  # the track's boundaries

        plt = render.figure()
        inner, outer, center = (b.numpy() for b in RacingTask().track.boundaries())
        lines = doc["lines"]
        k = len(lines)
        cols = min(k, 3)
        nrows = math.ceil(k / cols)
        fig, axes = plt.subplots(
            nrows, cols, figsize=(3.0 * cols + 1.2, 1.9 * nrows + 0.5), squeeze=False
        )
        vmax = max(max(v["speed"]) for v in lines.values())
        sc = None
        for ax, (label, v) in zip(axes.flat, lines.items()):
            ax.plot(inner[:, 0], inner[:, 1], "k-", lw=1.0)
            ax.plot(outer[:, 0], outer[:, 1], "k-", lw=1.0)
            ax.plot(center[:, 0], center[:, 1], "k:", lw=0.6)
            sc = ax.scatter(v["x"], v["y"], c=v["speed"], s=0.6, cmap="viridis", vmin=0, vmax=vmax)
            ax.set_aspect("equal")
            ax.set_title(label, fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
        for ax in list(axes.flat)[k:]:
            ax.axis("off")
        if sc is not None:
            fig.colorbar(sc, ax=axes, label="speed [m/s]", shrink=0.8)
        fig.suptitle(
            f"driven line of run 0, N = {doc['num_samples']}, {doc['duration_s']:g} s", fontsize=10
        )
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path


def _params(results: list[dict]) -> dict:
    out: dict = {}
    for r in results:
        out.setdefault(r["method"], {})[str(r["num_samples"])] = r["params"]
    return out
