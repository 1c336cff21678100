"""The ``smoothness`` study: tuned methods on Ant-v5 at H=15, N=100; MSSD and MSGFD of the applied
controls per method (the paper's Table "smoothness") and a figure of the controls.

The gym study's plan and tables on a one-cell grid with the controls kept; with equal tuning
settings it reuses the gym study's tuning studies on a shared storage.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

import numpy as np

from experiments import render
from experiments.config import Range, Unique
from experiments.stats import paired_ratio
from experiments.studies.gym import GymConfig, TunedStudy, actions_file

__all__ = ["SmoothnessConfig", "SmoothnessStudy"]


@dataclass
class SmoothnessConfig(GymConfig):
    """Tuned methods on one (H, N) cell, applied controls stored.

    Preset ``paper``: Ant-v5, H=15, N=100, 100 TPE trials per method (as the gym paper preset, so a
    shared storage tunes once), 10 evaluation episodes of 1000 steps per method.
    """

    envs: Annotated[tuple[str, ...], Unique()] = ("Ant-v5",)
    """Task names (``python -m experiments list``)."""
    horizons: Annotated[tuple[int, ...], Range(2), Unique()] = (15,)
    """Planning horizons H of the evaluation grid."""
    num_samples: Annotated[tuple[int, ...], Range(1), Unique()] = (100,)
    """Sample counts N of the evaluation grid."""
    eval_seeds: Annotated[int, Range(1)] = 10
    """Evaluation episodes per (env, method, H, N): seeds 0 .. eval_seeds - 1."""
    store_actions: bool = True
    """Keep every evaluation episode's applied controls (actions/*.npy)."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        "smoke": dict(
            envs=("HalfCheetah-v5",),
            horizons=(10,),
            num_samples=(10,),
            eval_seeds=1,
            episode_steps=30,
            tune_trials=3,
            tune_horizon=10,
            tune_num_samples=10,
            startup_trials=2,
            heartbeat_interval=5,
            grace_period=15,
        ),
    }


class SmoothnessStudy(TunedStudy):
    """``smoothness``: MSSD/MSGFD of tuned methods at one cell; report: table and controls
    figure."""

    name = "smoothness"
    about = (
        "MSSD/MSGFD of the applied controls of tuned methods at one (H, N) cell "
        "(the paper's Table 'smoothness')"
    )
    Config = SmoothnessConfig

    def render(self, results_dir: str, name: str, out: str) -> list[str]:
        """MSSD and MSGFD per method (mean +- std over episodes), ``<name>.md``, and the applied
        controls of one episode per method, ``<name>_<env>_controls.png``."""
        df = self.results(results_dir)
        md = [
            f"# {name}: smoothness of the applied controls\n",
            "MSSD: mean squared second difference (dt = 1); MSGFD: mean squared deviation from a "
            'Savitzky-Golay fit (window 11, cubic). Mean +- std over episodes. "x ref": the '
            "method's mean over the reference's on the seeds both ran (above 1: the reference is "
            "smoother), with its 95 % paired bootstrap interval over seeds.\n",
        ]
        files = []
        for env in dict.fromkeys(df.env):
            d = df[df.env == env]
            methods = list(dict.fromkeys(d.method))
            ref = render.REFERENCE if render.REFERENCE in methods else methods[0]
            rows = []
            for method, g in d.groupby("method", sort=False):
                rows.append(
                    [
                        method,
                        f"{g.mssd.mean():.4g} +- {g.mssd.std(ddof=0):.2g}",
                        self._ratio(d, ref, method, "mssd"),
                        f"{g.msgfd.mean():.4g} +- {g.msgfd.std(ddof=0):.2g}",
                        self._ratio(d, ref, method, "msgfd"),
                        f"{g['return'].mean():.4g}",
                        len(g),
                    ]
                )
            h, n = int(d.horizon.iloc[0]), int(d.num_samples.iloc[0])
            md.append(f"\n## {env} (H={h}, N={n}; reference {ref})\n\n")
            md.append(
                render.markdown_table(
                    ["method", "MSSD", "MSSD x ref", "MSGFD", "MSGFD x ref", "return", "episodes"],
                    rows,
                )
            )
            # Figure: the applied controls of the lowest seed per method.
            paths = []
            for m in methods:
                s = d[d.method == m].sort_values("seed").iloc[0]
                p = os.path.join(
                    results_dir, "actions", actions_file(env, m, s.horizon, s.num_samples, s.seed)
                )
                paths.append((m, int(s.seed), p))
            if all(os.path.exists(p) for _, _, p in paths):
                files.append(
                    self._controls_figure(
                        env, d, paths, os.path.join(out, f"{name}_{env}_controls.png")
                    )
                )
            else:
                md.append(
                    "\n(no stored controls: run with store_actions, or "
                    "`python -m experiments replay` the folder)\n"
                )
        fp = os.path.join(out, f"{name}.md")
        with open(fp, "w") as f:
            f.write("".join(md))
        return [fp] + files

    @staticmethod
    def _ratio(d, ref: str, method: str, metric: str) -> str:
        """``method``'s mean ``metric`` over ``ref``'s on their common seeds, with its 95 % paired
        bootstrap interval (:func:`experiments.stats.paired_ratio`); "-" for the reference itself
        and where :func:`~experiments.stats.paired_ratio` has no ratio (fewer than 2 shared seeds,
        a missing value, a zero mean)."""
        if method == ref:
            return "-"
        a = d[d.method == ref].set_index("seed")[metric]
        b = d[d.method == method].set_index("seed")[metric]
        common = a.index.intersection(b.index)
        try:
            ratio, (lo, hi) = paired_ratio(
                a.loc[common].to_numpy(np.float64), b.loc[common].to_numpy(np.float64)
            )
        except ValueError:
            return "-"
        return f"{ratio:.3g} [{lo:.3g}, {hi:.3g}]"

    #: Control dimensions shown in the controls figure, and its time window in seconds.
    FIGURE_JOINTS = (0, 1)
    FIGURE_SECONDS = 5.0

    def _controls_figure(self, env: str, d, paths, fp: str) -> str:
        """One row per method, one column per shown joint, the first :attr:`FIGURE_SECONDS` of the
        lowest seed's episode on a time axis in seconds."""
        from experiments.tasks import get_task

        plt = render.figure()
        try:
            dt, unit = get_task(env).dt, "s"
        except ValueError:  # not a registered task: the axis counts control steps
            dt, unit = 1.0, "steps"
        actions = {m: np.load(p) for m, _, p in paths}
        joints = [j for j in self.FIGURE_JOINTS if j < next(iter(actions.values())).shape[1]]
        # the env's own action units (Ant's torques lie in [-1, 1], Humanoid's in [-0.4, 0.4]): one
        # y range for all panels, from the largest |control| of the shown joints
        peak = max(float(np.abs(a[:, joints]).max(initial=0.0)) for a in actions.values()) or 1.0
        fig, axes = plt.subplots(
            len(paths),
            len(joints),
            figsize=(4.6 * len(joints), 1.45 * len(paths) + 0.8),
            sharex=True,
            sharey=True,
            squeeze=False,
        )
        for r, (m, seed, _) in enumerate(paths):
            a = actions[m]
            shown = min(len(a), int(round(self.FIGURE_SECONDS / dt)) if unit == "s" else 100)
            t = np.arange(shown) * dt
            mssd = float(d[(d.method == m) & (d.seed == seed)].mssd.iloc[0])
            for c, j in enumerate(joints):
                ax = axes[r, c]
                ax.plot(t, a[:shown, j], "-o", lw=1.0, ms=2.0, color=f"C{r}")
                ax.set_ylim(-1.1 * peak, 1.1 * peak)
                ax.grid(alpha=0.3)
                if c == 0:
                    ax.set_ylabel(f"{m}\nMSSD {mssd:.2f}", fontsize=8)
                if r == 0:
                    ax.set_title(f"control u{j} (the env's action units)", fontsize=9)
        for ax in axes[-1]:
            ax.set_xlabel(f"time [{unit}]")
        step = f"{dt * 1000:g} ms control step" if unit == "s" else "control step"
        fig.suptitle(
            f"{env}: applied controls of the seed-{paths[0][1]} episode, first {shown * dt:g} "
            f"{unit} (one dot per {step}; MSSD over the whole episode, all joints)",
            fontsize=9,
        )
        fig.tight_layout()
        fig.savefig(fp, dpi=130)
        plt.close(fig)
        return fp
