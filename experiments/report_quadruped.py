"""Report of the ``quadruped`` study: reward box plot (the paper's Figure "quadruped"), a Markdown
table with each variant's reward relative to Dial-MPC and the MSSD/MSGFD of the applied
actions, and the gait picture (foot heights against the trot schedule)."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["render_quadruped", "summary_rows"]

ROBOT_TITLES = {"go2": "Unitree Go2", "aliengo": "Unitree Aliengo (stand-in for the MAB Silver Badger)"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _order(df):
    first = [v for v in ("Dial-MPC", "Colored Dial-MPC") if v in set(df.variant)]
    return first + sorted(v for v in dict.fromkeys(df.variant) if v not in first)


def summary_rows(df, robot: str) -> list[list]:
    """Per variant: mean reward +- s.e.m., change vs Dial-MPC in %, MSSD, MSGFD, falls, distance, episodes."""
    d = df[df.robot == robot]
    base = d[d.variant == "Dial-MPC"].mean_reward.mean() if "Dial-MPC" in set(d.variant) else float("nan")
    rows = []
    for v in _order(d):
        g = d[d.variant == v]
        sem = g.mean_reward.std(ddof=1) / np.sqrt(len(g)) if len(g) > 1 else float("nan")
        change = 100.0 * (g.mean_reward.mean() - base) / abs(base) if np.isfinite(base) else float("nan")
        falls = int((g.first_termination.notna()).sum())
        rows.append([v, f"{g.mean_reward.mean():.4f} +- {sem:.4f}", f"{change:+.1f} %", f"{g.mssd.mean():.4g}",
                     f"{g.msgfd.mean():.4g}", f"{falls}/{len(g)}", f"{g.distance.mean():.2f}", len(g)])
    return rows


def _box(df, out: str, name: str) -> str:
    plt = _plt()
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
    plt = _plt()
    robots = list(dict.fromkeys(df.robot))
    panels = []
    for robot in robots:
        d = df[(df.robot == robot)]
        lp = d[d.method == "LP-Dial-MPC"]
        best_lp = lp.groupby("variant").mean_reward.mean().idxmax() if len(lp) else None
        for v in [x for x in ("Dial-MPC", best_lp) if x is not None and x in set(d.variant)]:
            seed = int(d[d.variant == v].seed.min())
            key = f"{robot}|{v}|{seed}"
            if key + "|feet_z" in traces:
                panels.append((robot, v, seed, traces[key + "|feet_z"], traces[key + "|feet_target"]))
    if not panels:
        return None
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.1 * len(panels)), sharex=True, squeeze=False)
    colors = {"FL": "#1f77b4", "FR": "#ff7f0e", "RL": "#2ca02c", "RR": "#d62728"}
    for ax, (robot, v, seed, z, zt) in zip(axes[:, 0], panels):
        t = 0.02 * np.arange(len(z))
        for i, leg in enumerate(("FL", "FR", "RL", "RR")):
            if leg in ("FL", "FR"):  # the two trot pairs: FL+RR and FR+RL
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


def render_quadruped(results_dir: str, name: str, out: str) -> list[str]:
    """Figures and ``<name>.md`` of one quadruped results folder; returns the written files."""
    import json

    import pandas as pd

    from experiments.report import markdown_table

    path = os.path.join(results_dir, "results.csv")
    if not os.path.exists(path):
        raise ValueError(f"{results_dir} has no results.csv (the run has not finished)")
    df = pd.read_csv(path)
    with open(os.path.join(results_dir, "config.json")) as f:
        meta = json.load(f)
    cfg = meta["config"]
    traces = dict(np.load(os.path.join(results_dir, "traces.npz"))) if os.path.exists(os.path.join(results_dir, "traces.npz")) else {}
    files = [_box(df, out, name)]
    gait = _gait(df, traces, out, name)
    md = [f"# {name}: Dial-MPC, Colored Dial-MPC and LP-Dial-MPC walking in closed loop\n\n",
          f"H = {cfg['horizon']}, N = {cfg['num_samples']}, {cfg['iterations']} diffusion iterations "
          f"({cfg['first_iterations']} on the first step), temperature {cfg['temperature']:g}, factors "
          f"{cfg['horizon_factor']:g} / {cfg['traj_factor']:g}; {cfg['episode_steps']} steps "
          f"({0.02 * cfg['episode_steps']:g} s) per episode, {cfg['eval_seeds']} seeds per variant. "
          "Reward: mean per step over the episode (higher is better; +- the standard error over seeds). "
          "Change: relative to Dial-MPC's mean reward, ``100 (R - R_Dial) / |R_Dial|``. MSSD/MSGFD of the "
          "applied actions (in [-1, 1], dt = 1). Falls: episodes in which the env flagged a termination "
          "(the episode ran on, as in the public code). Distance: base x after the episode [m].\n"]
    tuning = os.path.join(results_dir, "tuning.csv")
    for robot in dict.fromkeys(df.robot):
        md.append(f"\n## {ROBOT_TITLES.get(robot, robot)}\n\n")
        md.append(markdown_table(["variant", "reward", "change vs Dial-MPC", "MSSD", "MSGFD", "falls", "distance [m]",
                                  "episodes"], summary_rows(df, robot)))
    if os.path.exists(tuning):
        t = pd.read_csv(tuning)
        if len(t):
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
