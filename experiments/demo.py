"""Main job: a short LP-MPPI vs MPPI comparison on a Gymnasium MuJoCo environment.

Both methods plan with the environment itself as the model (:class:`MujocoModel`, cost = minus
the Gymnasium reward) with the same number of samples, horizon, temperature, noise level and
seeds; they differ only in the perturbation: white (MPPI) or Butterworth low-pass (LP-MPPI).

    python -m experiments.demo                       # HalfCheetah-v5, 3 episodes x 200 steps
    python -m experiments.demo --env Ant-v5 --episodes 2 --steps 150

Prints a table (return mean +- std over episodes, MSSD, MSGFD, planning ms/step) and writes
``<out>/controls.png`` (the applied controls of both methods in the first episode, first 100
steps),
``<out>/controls.csv`` (the same numbers) and ``<out>/summary.csv`` (one row per episode).
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from dataclasses import asdict, dataclass
from typing import Annotated

import numpy as np
import torch

import torch_lpmppi as lp
from experiments.config import Config, Positive, Range, add_config_arguments, cli_overrides
from experiments.episode import Episode, run_episode


@dataclass
class DemoConfig(Config):
    """Configuration of the demo (written next to its results); its fields are the command line."""

    env: str = "HalfCheetah-v5"
    """Gymnasium MuJoCo environment id."""
    episodes: Annotated[int, Range(1)] = 3
    """Episodes per method (seeds 0 .. episodes-1, the same for both methods)."""
    steps: Annotated[int, Range(1)] = 200
    """Environment steps per episode."""
    num_samples: Annotated[int, Range(1)] = 50
    """Sampled control sequences N per planning step."""
    horizon: Annotated[int, Range(2)] = 20
    """Planning horizon H in environment steps (20 x 0.05 s = 1 s)."""
    temperature: Annotated[float, Positive] = 0.3
    """MPPI temperature lambda, in reward units (the cost is minus the summed reward)."""
    sigma: Annotated[float, Positive] = 0.8
    """Per-step standard deviation of the perturbation (actions lie in [-1, 1])."""
    cutoff_hz: Annotated[float, Positive] = 5.0
    """LP-MPPI Butterworth cutoff frequency (Nyquist is 10 Hz at dt = 0.05 s)."""
    order: Annotated[int, Range(1)] = 2
    """LP-MPPI Butterworth filter order."""
    out: str = "results/demo"
    """Output folder."""


def build(method: str, model, cfg: DemoConfig, seed: int) -> lp.MPPI:
    """The controller of ``method`` ("MPPI" or "LP-MPPI") planning with ``model``."""
    common = dict(model=model, nu=model.nu, horizon=cfg.horizon, num_samples=cfg.num_samples,
                  temperature=cfg.temperature, u_min=model.u_low.tolist(), u_max=model.u_high.tolist(), seed=seed)
    if method == "MPPI":
        return lp.MPPI(sampler=lp.White(cfg.sigma), **common)
    if method == "LP-MPPI":
        return lp.LPMPPI(sigma=cfg.sigma, cutoff_hz=cfg.cutoff_hz, order=cfg.order, dt=model.dt, **common)
    raise ValueError(f"method must be 'MPPI' or 'LP-MPPI', got {method!r}")


def summarize(results: dict[str, list[Episode]]) -> list[dict]:
    """One row per method: return mean/std, MSSD, MSGFD and planning time (means over episodes)."""
    rows = []
    for method, eps in results.items():
        ret = np.array([e.total_return for e in eps])
        rows.append({
            "method": method,
            "return_mean": float(ret.mean()),
            "return_std": float(ret.std(ddof=1)) if len(ret) > 1 else 0.0,
            "mssd": float(np.mean([e.mssd for e in eps])),
            "msgfd": float(np.mean([e.msgfd for e in eps])),
            "plan_ms": float(np.mean([e.plan_ms.mean() for e in eps])),
            "steps": float(np.mean([e.steps for e in eps])),
        })
    return rows


def format_table(rows: list[dict]) -> str:
    """:func:`summarize`'s rows as a fixed-width text table."""
    head = f"{'method':<9} {'return':>18} {'MSSD':>8} {'MSGFD':>8} {'plan ms/step':>13} {'steps':>6}"
    lines = [head, "-" * len(head)]
    for r in rows:
        ret = f"{r['return_mean']:.1f} +- {r['return_std']:.1f}"
        lines.append(f"{r['method']:<9} {ret:>18} {r['mssd']:>8.3f} {r['msgfd']:>8.4f} {r['plan_ms']:>13.1f} {r['steps']:>6.0f}")
    return "\n".join(lines)


def save_outputs(cfg: DemoConfig, results: dict[str, list[Episode]], dt: float) -> None:
    """Write ``summary.csv``, ``controls.csv``, ``config.csv`` and ``controls.png`` to ``cfg.out``.

    Parameters
    ----------
    cfg : DemoConfig
    results : {method: list of Episode}
    dt : float
        Control period [s] (the time axis of the controls).
    """
    os.makedirs(cfg.out, exist_ok=True)
    with open(os.path.join(cfg.out, "summary.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "seed", "steps", "return", "mssd", "msgfd", "plan_ms_mean", "terminated"])
        for method, eps in results.items():
            for e in eps:
                w.writerow([method, e.seed, e.steps, e.total_return, e.mssd, e.msgfd, e.plan_ms.mean(), e.terminated])
    first = {m: eps[0] for m, eps in results.items()}
    nu = next(iter(first.values())).actions.shape[1]
    with open(os.path.join(cfg.out, "controls.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "step", "time_s"] + [f"u{d}" for d in range(nu)])
        for m, e in first.items():
            for t, a in enumerate(e.actions):
                w.writerow([m, t, t * dt] + [f"{x:.6f}" for x in a])
    with open(os.path.join(cfg.out, "config.csv"), "w", newline="") as f:
        w = csv.writer(f)
        for k, v in asdict(cfg).items():
            w.writerow([k, v])

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nu, 1, figsize=(9, 1.5 * nu + 1), sharex=True, squeeze=False)
    colors = {"MPPI": "tab:red", "LP-MPPI": "tab:blue"}
    shown = min(len(e.actions) for e in first.values())
    shown = min(shown, 100)  # the first 5 s at dt = 0.05: individual steps stay visible
    for d in range(nu):
        ax = axes[d, 0]
        for m, e in first.items():
            t = np.arange(shown) * dt
            ax.plot(t, e.actions[:shown, d], lw=1.0, color=colors.get(m), label=f"{m} (MSSD {e.mssd:.2f})")
        ax.set_ylabel(f"u{d}")
        ax.set_ylim(-1.1, 1.1)
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=2)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{cfg.env}: applied controls, episode seed {first['MPPI'].seed} (N={cfg.num_samples}, H={cfg.horizon})")
    fig.tight_layout()
    fig.savefig(os.path.join(cfg.out, "controls.png"), dpi=110)
    plt.close(fig)


def main(argv=None) -> list[dict]:
    """Run the demo; returns :func:`summarize`'s rows."""
    p = argparse.ArgumentParser(description="LP-MPPI vs MPPI on a Gymnasium MuJoCo environment (the env is the model)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars (default: shown)")
    add_config_arguments(p, DemoConfig)
    a = p.parse_args(argv)
    cfg = DemoConfig(**cli_overrides(a, DemoConfig))
    torch.set_num_threads(1)
    from experiments.tasks.mujoco import MujocoTask

    t0 = time.perf_counter()
    task = MujocoTask(cfg.env, num_threads=None)
    model = task.model
    results: dict[str, list[Episode]] = {"MPPI": [], "LP-MPPI": []}
    try:
        from tqdm.auto import tqdm

        jobs = [(m, s) for s in range(cfg.episodes) for m in results]
        for method, seed in tqdm(jobs, desc="episodes", disable=a.no_progress):
            ctrl = build(method, model, cfg, seed)
            results[method].append(run_episode(task, ctrl, cfg.steps, seed, progress=not a.no_progress))
    finally:
        task.close()
    rows = summarize(results)
    save_outputs(cfg, results, model.dt)
    print(f"\n{cfg.env}: {cfg.episodes} episodes x {cfg.steps} steps, N={cfg.num_samples}, H={cfg.horizon}, "
          f"lambda={cfg.temperature:g}, sigma={cfg.sigma:g}, LP cutoff {cfg.cutoff_hz:g} Hz order {cfg.order}, "
          f"dt={model.dt:g} s (MSSD with dt=1: per-step second differences)")
    print(format_table(rows))
    print(f"\nwrote {cfg.out}/controls.png, controls.csv, summary.csv, config.csv ({time.perf_counter() - t0:.0f} s)")
    return rows


if __name__ == "__main__":
    main()
