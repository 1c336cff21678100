"""Main job: MPPI vs LP-MPPI on Ant-v5 with the parameters the studies tuned.

Both planners use the environment itself as the model (:class:`MujocoModel`, cost = minus the
Gymnasium reward), the same horizon, number of samples, temperature and seeds; they differ only in
the perturbation, white (MPPI) or Butterworth low-pass (LP-MPPI). Their parameters are not picked
by hand: they are the best tuning trials of a study shipped in ``docs/results/`` (default: the
``smoothness`` study, Optuna TPE with 24 trials per method on Ant-v5 at H=15, N=100; read from its
``tuning.csv`` and ``config.json``).

    python -m experiments.demo                      # Ant-v5, 3 seeds x 200 steps (10 s), H=15, N=30
    python -m experiments.demo --tuned docs/results/gym-ant --num-samples 100 --seeds 5

Prints a table (return mean +- std over seeds, MSSD, MSGFD, planning ms/step) and writes
``<out>/demo.png`` (two joints of the first seed over the first seconds, and the return of every
seed), ``<out>/controls.csv`` (the applied controls of the first seed), ``<out>/summary.csv`` (one
row per episode) and ``<out>/config.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np

from experiments.config import Config, Positive, Range, Unique, add_config_arguments, cli_overrides

__all__ = [
    "DemoConfig",
    "tuned_params",
    "tuned_settings",
    "run_demo",
    "summarize",
    "format_table",
    "main",
]

METHODS = ("MPPI", "LP-MPPI")
#: Default source of the tuned parameters, inside a checkout.
TUNED = Path(__file__).resolve().parents[1] / "docs" / "results" / "smoothness"


@dataclass
class DemoConfig(Config):
    """Configuration of the demo (written next to its results); its fields are the command line."""

    env: str = "Ant-v5"
    """Gymnasium MuJoCo environment id (the tuned study must cover it)."""
    tuned: str = str(TUNED)
    """Results folder of a study with tuning.csv and config.json (docs/results/<study> in a
    checkout)."""
    seeds: Annotated[int, Range(1)] = 3
    """Episodes per method (reset and controller seeds 0 .. seeds-1, the same for both methods)."""
    steps: Annotated[int, Range(1)] = 200
    """Environment steps per episode (200 x 0.05 s = 10 s on Ant-v5)."""
    horizon: Annotated[int, Range(2)] = 15
    """Planning horizon H in environment steps."""
    num_samples: Annotated[int, Range(1)] = 30
    """Sampled control sequences N per planning step."""
    workers: Annotated[int, Range(1)] = 2
    """Processes running episodes side by side (one MuJoCo thread each)."""
    plot_seconds: Annotated[float, Positive] = 2.5
    """Seconds of the first episode shown in the joint plot."""
    joints: Annotated[tuple[int, ...], Range(0), Unique()] = (0, 1)
    """Control dimensions shown in the plot (Ant-v5: 0 = hip_4, 1 = ankle_4)."""
    out: str = "results/demo"
    """Output folder."""

    def validate(self):
        if not 1 <= len(self.joints) <= 4:
            raise ValueError(f"joints must be 1 to 4 control indices, got {self.joints!r}")


def tuned_params(folder: str | os.PathLike, env: str, methods=METHODS) -> dict[str, dict]:
    """The best tuning trial's parameters of each method on ``env``, from a study's results folder.

    Reads ``tuning.csv`` (columns ``env, method, trials, best_value, params``) and the study's
    fixed ``temperature`` from ``config.json``. Returns
    ``{method: {param: value, "temperature": t}}``. Raises ValueError when the folder, the env or
    a method is missing.
    """
    folder = Path(folder)
    tuning, config = folder / "tuning.csv", folder / "config.json"
    if not tuning.is_file() or not config.is_file():
        raise ValueError(
            f"tuned={str(folder)!r} has no tuning.csv and config.json (a study's results "
            f"folder, e.g. docs/results/smoothness in a checkout)"
        )
    temperature = json.loads(config.read_text())["config"]["temperature"]
    with open(tuning) as f:
        rows = [r for r in csv.DictReader(f) if r["env"] == env]
    found = {r["method"]: {**json.loads(r["params"]), "temperature": temperature} for r in rows}
    missing = [m for m in methods if m not in found]
    if missing:
        raise ValueError(
            f"{tuning} has no tuned parameters of {missing} on env={env!r} "
            f"(it covers {sorted({r['method'] for r in rows}) or 'no method'} there)"
        )
    return {m: found[m] for m in methods}


def tuned_settings(folder: str | os.PathLike) -> dict[str, dict]:
    """The planner settings ``{method: {...}}`` the study in ``folder`` ran with (its recorded
    ``planner_settings``; :data:`experiments.methods.LEGACY_SETTINGS` for a study recorded before
    the field existed), so the demo's planners are the study's."""
    from experiments.studies import get_study

    meta = json.loads((Path(folder) / "config.json").read_text())
    return get_study(meta["study"]).Config.from_record(meta["config"]).planner_settings


# -- episodes ------------------------------------------------------------------------------------
_TASK = None


def _episode(job):
    """One episode ``(env, method, params, seed, steps, horizon, num_samples, settings)`` in this
    process."""
    global _TASK
    import torch

    from experiments.episode import run_episode
    from experiments.methods import build_controller
    from experiments.tasks import make_task

    env, method, params, seed, steps, horizon, num_samples, settings = job
    torch.set_num_threads(1)
    if _TASK is None or _TASK.name != env:
        _TASK = make_task(env, mujoco_threads=1)
    task = _TASK
    ctrl = build_controller(
        method,
        params,
        nu=task.nu,
        horizon=horizon,
        num_samples=num_samples,
        dt=task.dt,
        u_min=task.u_min,
        u_max=task.u_max,
        seed=seed,
        settings=settings,
        **task.controller_kwargs(),
    )
    res = run_episode(task, ctrl, steps, seed)
    return {
        "method": method,
        "seed": seed,
        "steps": int(res.steps),
        "return": float(res.total_return),
        "mssd": float(res.mssd),
        "msgfd": float(res.msgfd),
        "plan_ms": float(np.mean(res.plan_ms)),
        "terminated": bool(res.terminated),
        "actions": np.asarray(res.actions),
        "dt": float(task.dt),
    }


def run_demo(cfg: DemoConfig, progress: bool = True) -> tuple[list[dict], dict[str, dict]]:
    """Run every (method, seed) episode; returns ``(episodes, params)``."""
    from experiments.progress import progress as bar

    params, settings = tuned_params(cfg.tuned, cfg.env), tuned_settings(cfg.tuned)
    jobs = [
        (cfg.env, m, params[m], s, cfg.steps, cfg.horizon, cfg.num_samples, settings.get(m))
        for s in range(cfg.seeds)
        for m in METHODS
    ]
    with bar(total=len(jobs), desc="episodes", disable=not progress, unit="ep") as b:
        if cfg.workers == 1:
            episodes = []
            for job in jobs:
                episodes.append(_episode(job))
                b.update(1)
        else:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(min(cfg.workers, len(jobs))) as pool:
                episodes = []
                for ep in pool.imap(_episode, jobs):
                    episodes.append(ep)
                    b.update(1)
    return episodes, params


def summarize(episodes: list[dict]) -> list[dict]:
    """One row per method: return mean and sample std over seeds, mean MSSD, MSGFD and ms/step."""
    rows = []
    for m in dict.fromkeys(e["method"] for e in episodes):
        eps = [e for e in episodes if e["method"] == m]
        ret = np.array([e["return"] for e in eps])
        rows.append(
            {
                "method": m,
                "episodes": len(eps),
                "return_mean": float(ret.mean()),
                "return_std": float(ret.std(ddof=1)) if len(ret) > 1 else float("nan"),
                "mssd": float(np.mean([e["mssd"] for e in eps])),
                "msgfd": float(np.mean([e["msgfd"] for e in eps])),
                "plan_ms": float(np.mean([e["plan_ms"] for e in eps])),
            }
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """The summary as a Markdown table."""
    lines = [
        "| method | return (mean +- std over seeds) | MSSD | MSGFD | plan ms/step |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['return_mean']:.1f} +- {r['return_std']:.1f} "
            f"(n={r['episodes']}) | "
            f"{r['mssd']:.3f} | {r['msgfd']:.4f} | {r['plan_ms']:.1f} |"
        )
    return "\n".join(lines)


def _param_text(p: dict) -> str:
    return ", ".join(
        f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(p.items())
    )


def save_outputs(
    cfg: DemoConfig, episodes: list[dict], params: dict[str, dict], rows: list[dict]
) -> list[str]:
    """Write ``summary.csv``, ``controls.csv``, ``config.json`` and ``demo.png``; returns the
    paths."""
    os.makedirs(cfg.out, exist_ok=True)
    paths = [
        os.path.join(cfg.out, n) for n in ("summary.csv", "controls.csv", "config.json", "demo.png")
    ]
    with open(paths[0], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["method", "seed", "steps", "return", "mssd", "msgfd", "plan_ms_mean", "terminated"]
        )
        for e in episodes:
            w.writerow(
                [
                    e["method"],
                    e["seed"],
                    e["steps"],
                    e["return"],
                    e["mssd"],
                    e["msgfd"],
                    e["plan_ms"],
                    e["terminated"],
                ]
            )
    first = {m: next(e for e in episodes if e["method"] == m and e["seed"] == 0) for m in METHODS}
    dt = first["MPPI"]["dt"]
    nu = first["MPPI"]["actions"].shape[1]
    with open(paths[1], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "step", "time_s"] + [f"u{d}" for d in range(nu)])
        for m, e in first.items():
            for t, a in enumerate(e["actions"]):
                w.writerow([m, t, f"{t * dt:.4f}"] + [f"{x:.6f}" for x in a])
    with open(paths[2], "w") as f:
        json.dump({"config": cfg.to_dict(), "params": params, "summary": rows}, f, indent=2)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"MPPI": "tab:red", "LP-MPPI": "tab:blue"}
    joints = [j for j in cfg.joints if j < nu]
    fig = plt.figure(figsize=(11, 2.2 * len(joints) + 0.9))
    grid = fig.add_gridspec(len(joints), 2, width_ratios=(3.2, 1))
    shown = min(int(round(cfg.plot_seconds / dt)), *(len(e["actions"]) for e in first.values()))
    t = np.arange(shown) * dt
    for i, j in enumerate(joints):
        ax = fig.add_subplot(grid[i, 0])
        for m, e in first.items():
            ax.plot(
                t,
                e["actions"][:shown, j],
                "-o",
                lw=1.4,
                ms=2.8,
                color=colors[m],
                label=f"{m} (MSSD of this episode {e['mssd']:.2f})",
            )
        ax.set_ylabel(f"u{j} [normalised torque]" if cfg.env.startswith("Ant") else f"u{j}")
        ax.set_ylim(-1.08, 1.08)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.set_title(
                f"{cfg.env}: applied control of joint{'s' if len(joints) > 1 else ''} "
                f"{', '.join(map(str, joints))}, seed 0, first {shown * dt:g} s "
                f"(one dot per control step)",
                fontsize=10,
            )
            ax.legend(
                loc="lower left", bbox_to_anchor=(0.0, 1.12), ncol=2, fontsize=8, frameon=False
            )
        if i == len(joints) - 1:
            ax.set_xlabel("time [s]")
    ax = fig.add_subplot(grid[:, 1])
    for k, m in enumerate(METHODS):
        r = np.array([e["return"] for e in episodes if e["method"] == m])
        ax.scatter(
            np.full(len(r), k) + np.linspace(-0.08, 0.08, len(r)), r, color=colors[m], zorder=3
        )
        ax.errorbar(
            k + 0.25,
            r.mean(),
            yerr=r.std(ddof=1) if len(r) > 1 else 0,
            fmt="_",
            color="k",
            capsize=5,
            markersize=14,
        )
    ax.set_xticks(range(len(METHODS)), METHODS)
    ax.set_xlim(-0.5, len(METHODS) - 0.3)
    ax.set_ylabel(f"return over {cfg.steps} steps")
    ax.set_title(f"every seed (n={cfg.seeds}), mean +- std", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    fig.suptitle(
        f"H={cfg.horizon}, N={cfg.num_samples}; tuned by {Path(cfg.tuned).name}: "
        + "; ".join(
            f"{m}: {_param_text({k: v for k, v in p.items() if k != 'temperature'})}"
            for m, p in params.items()
        )
        + f"; temperature {params['MPPI']['temperature']:g}",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(paths[3], dpi=110)
    plt.close(fig)
    return paths


def parser() -> argparse.ArgumentParser:
    """The command line: one option per :class:`DemoConfig` field, defaults in ``--help``."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.demo", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--no-progress", action="store_true", help="hide the progress bar (default: shown)"
    )
    add_config_arguments(p, DemoConfig)
    return p


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    try:
        cfg = DemoConfig(**cli_overrides(a, DemoConfig))
        from experiments.tasks import get_task

        if get_task(cfg.env).kind != "mujoco":  # check before any work
            raise ValueError(f"env={cfg.env!r} is not a Gymnasium MuJoCo task")
        tuned_params(cfg.tuned, cfg.env)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    episodes, params = run_demo(cfg, progress=not a.no_progress)
    rows = summarize(episodes)
    paths = save_outputs(cfg, episodes, params, rows)
    print(
        f"\n{cfg.env}: {cfg.seeds} seeds x {cfg.steps} steps, H={cfg.horizon}, "
        f"N={cfg.num_samples}; parameters tuned by {cfg.tuned}:"
    )
    for m, p in params.items():
        print(f"  {m}: {_param_text(p)}")
    print(format_table(rows))
    print(f"\nwrote {', '.join(paths)} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
