"""Render a study's results folder (or a folder of them) into paper-style figures and Markdown.

- ``gym``: per env, LP-MPPI's mean return over H x N and its relative improvement over each
  baseline, ``100 * (R_LP - R_B) / |R_B|`` (green where LP-MPPI wins): ``<name>_heatmaps.png``
  and ``<name>.md``;
- ``smoothness``: MSSD and MSGFD per method (mean +- std over episodes), ``<name>.md``, and the
  applied controls of one episode per method, ``<name>_controls.png``;
- ``overhead``: median planning time per method and relative to MPPI, ``<name>.md``;
- ``quadruped``: reward box plot, table vs Dial-MPC with MSSD/MSGFD, gait picture
  (:mod:`experiments.report_quadruped`).
"""

from __future__ import annotations

import json
import math
import os
from typing import Sequence

import numpy as np

__all__ = ["render_report", "improvement_pct", "reward_grid", "markdown_table"]

REFERENCE = "LP-MPPI"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub Markdown table."""
    def cell(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(map(str, header)) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def reward_grid(df, env: str, method: str):
    """Mean return over seeds as a DataFrame indexed by horizon (rows) x num_samples (columns)."""
    d = df[(df.env == env) & (df.method == method)]
    return d.pivot_table(index="horizon", columns="num_samples", values="return", aggfunc="mean").sort_index().sort_index(axis=1)


def improvement_pct(ref, base):
    """``100 * (ref - base) / |base|``: positive where ``ref`` has the higher return."""
    return 100.0 * (ref - base) / abs(base)


def pooled_returns(df, env: str, ref: str) -> list[list]:
    """Rows ``[method, mean, s.e.m., episodes, improvement of ref over it in %]`` over every cell and seed of ``env``."""
    d = df[df.env == env]
    ref_mean = float(d[d.method == ref]["return"].mean())
    rows = []
    for method in dict.fromkeys(d.method):
        r = d[d.method == method]["return"]
        sem = float(r.std(ddof=1) / np.sqrt(len(r))) if len(r) > 1 else float("nan")
        rows.append([method, float(r.mean()), sem, len(r), float(improvement_pct(ref_mean, float(r.mean())))])
    return rows


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _heat(ax, grid, title, cmap, norm, fmt):
    im = ax.imshow(grid.values, cmap=cmap, norm=norm, aspect="auto")
    ax.set_xticks(range(grid.shape[1]), [str(c) for c in grid.columns])
    ax.set_yticks(range(grid.shape[0]), [str(i) for i in grid.index])
    ax.set_xlabel("N")
    ax.set_ylabel("H")
    ax.set_title(title, fontsize=9)
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            v = grid.values[i, j]
            r, g, b, _ = im.cmap(im.norm(v)) if np.isfinite(v) else (1, 1, 1, 1)
            color = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"  # readable on the cell
            ax.text(j, i, "nan" if not np.isfinite(v) else fmt.format(v), ha="center", va="center", fontsize=7,
                    color=color)
    return im


def _gym(df, name: str, out: str) -> list[str]:
    from matplotlib.colors import TwoSlopeNorm

    plt = _figure()
    envs = list(dict.fromkeys(df.env))
    methods = list(dict.fromkeys(df.method))
    ref = REFERENCE if REFERENCE in methods else methods[0]
    baselines = [m for m in methods if m != ref]
    md = [f"# {name}: {ref} return over H x N and relative improvement over each baseline\n",
          "Relative improvement: `100 * (R_ref - R_base) / |R_base|` of the mean returns over seeds; "
          "positive (green) where the reference wins.\n"]
    fig, axes = plt.subplots(len(envs), 1 + len(baselines), figsize=(3.2 * (1 + len(baselines)), 2.8 * len(envs)),
                             squeeze=False)
    for r, env in enumerate(envs):
        g_ref = reward_grid(df, env, ref)
        _heat(axes[r, 0], g_ref, f"{env}: {ref} return", "viridis", None, "{:.0f}" if g_ref.abs().max().max() >= 100 else "{:.2f}")
        md.append(f"\n## {env}\n\n{ref} mean return (rows H, columns N):\n\n")
        md.append(markdown_table(["H \\ N"] + list(g_ref.columns), [[h] + list(g_ref.loc[h]) for h in g_ref.index]))
        for c, base in enumerate(baselines, start=1):
            imp = improvement_pct(g_ref, reward_grid(df, env, base).reindex_like(g_ref))
            lim = float(np.nanmax(np.abs(imp.values))) if np.isfinite(imp.values).any() else 1.0
            lim = lim if lim > 0 else 1.0
            _heat(axes[r, c], imp, f"{env}: vs {base} [%]", "RdYlGn", TwoSlopeNorm(0.0, -lim, lim), "{:+.1f}")
            md.append(f"\nImprovement over {base} [%] (mean {np.nanmean(imp.values):+.2f}):\n\n")
            md.append(markdown_table(["H \\ N"] + list(imp.columns), [[h] + list(imp.loc[h]) for h in imp.index]))
        md.append(f"\nPooled over every (H, N) cell and seed of {env} (mean return +- standard error of the mean; "
                  f"the last column is {ref}'s improvement over the method's pooled mean):\n\n")
        md.append(markdown_table(["method", "mean return", "s.e.m.", "episodes", f"{ref} vs it [%]"],
                                 pooled_returns(df, env, ref)))
    fig.tight_layout()
    files = [os.path.join(out, f"{name}_heatmaps.png"), os.path.join(out, f"{name}.md")]
    fig.savefig(files[0], dpi=130)
    plt.close(fig)
    with open(files[1], "w") as f:
        f.write("".join(md))
    return files


def _smoothness(df, name: str, out: str, results_dir: str) -> list[str]:
    plt = _figure()
    md = [f"# {name}: smoothness of the applied controls\n",
          "MSSD: mean squared second difference (dt = 1); MSGFD: mean squared deviation from a "
          "Savitzky-Golay fit (window 11, cubic). Mean +- std over episodes.\n"]
    files = []
    for env in dict.fromkeys(df.env):
        d = df[df.env == env]
        rows = []
        for method, g in d.groupby("method", sort=False):
            rows.append([method, f"{g.mssd.mean():.4g} +- {g.mssd.std(ddof=0):.2g}",
                         f"{g.msgfd.mean():.4g} +- {g.msgfd.std(ddof=0):.2g}", f"{g['return'].mean():.4g}", len(g)])
        h, n = int(d.horizon.iloc[0]), int(d.num_samples.iloc[0])
        md.append(f"\n## {env} (H={h}, N={n})\n\n")
        md.append(markdown_table(["method", "MSSD", "MSGFD", "return", "episodes"], rows))
        # Figure: the applied controls of the lowest seed per method.
        methods = list(dict.fromkeys(d.method))
        paths = []
        for m in methods:
            s = d[d.method == m].sort_values("seed").iloc[0]
            p = os.path.join(results_dir, "actions",
                             f"{env}__{m}__H{int(s.horizon)}__N{int(s.num_samples)}__seed{int(s.seed)}.npy")
            paths.append((m, int(s.seed), p))
        if all(os.path.exists(p) for _, _, p in paths):
            fig, axes = plt.subplots(len(methods), 1, figsize=(8, 1.6 * len(methods)), sharex=True, squeeze=False)
            for ax, (m, seed, p) in zip(axes[:, 0], paths):
                a = np.load(p)
                ax.plot(a, lw=0.8)
                ax.set_ylabel(m, fontsize=8)
            axes[0, 0].set_title(f"{env}: applied controls (seed {paths[0][1]}, all dimensions)", fontsize=9)
            axes[-1, 0].set_xlabel("control step")
            fig.tight_layout()
            fp = os.path.join(out, f"{name}_{env}_controls.png")
            fig.savefig(fp, dpi=130)
            plt.close(fig)
            files.append(fp)
        else:
            md.append("\n(no stored controls: run with store_actions)\n")
    fp = os.path.join(out, f"{name}.md")
    with open(fp, "w") as f:
        f.write("".join(md))
    return [fp] + files


def _overhead(summary, name: str, out: str) -> list[str]:
    from experiments.methods import METHOD_NAMES

    order = {m: i for i, m in enumerate(METHOD_NAMES)}
    methods = sorted(dict.fromkeys(summary.method), key=lambda m: order.get(m, len(order)))
    rows = []
    for env, g in summary.groupby("env", sort=False):
        g = g.set_index("method")
        h, n = int(g.horizon.iloc[0]), int(g.num_samples.iloc[0])
        rows.append([f"{env} (H={h}, N={n})"] + [f"{g.loc[m, 'median_ms']:.3g} ms ({g.loc[m, 'relative_pct']:+.1f}%)"
                                                 if m in g.index else "-" for m in methods])
    fp = os.path.join(out, f"{name}.md")
    with open(fp, "w") as f:
        f.write(f"# {name}: median planning time per control step, relative to MPPI\n\n")
        f.write(markdown_table(["env"] + methods, rows))
    return [fp]


def _study_dirs(results_dir: str) -> list[str]:
    if os.path.exists(os.path.join(results_dir, "config.json")):
        return [results_dir]
    subs = sorted(os.path.join(results_dir, d) for d in os.listdir(results_dir)
                  if os.path.exists(os.path.join(results_dir, d, "config.json")))
    if not subs:
        raise ValueError(f"{results_dir} is neither a study results folder (config.json) nor a folder of them")
    return subs


def render_report(results_dir: str, out: str | None = None) -> list[str]:
    """Render every study under ``results_dir`` into ``out`` (default ``<results_dir>/report``).

    Returns the written files.
    """
    import pandas as pd

    if not os.path.isdir(results_dir):
        raise ValueError(f"results folder {results_dir!r} does not exist")
    dirs = _study_dirs(results_dir)
    out = out or os.path.join(results_dir, "report")
    os.makedirs(out, exist_ok=True)
    files = []
    for d in dirs:
        with open(os.path.join(d, "config.json")) as f:
            study = json.load(f)["study"]
        name = os.path.basename(os.path.normpath(d)) if len(dirs) > 1 else study
        if study in ("gym", "smoothness"):
            path = os.path.join(d, "results.csv")
            if not os.path.exists(path):
                raise ValueError(f"{d} has no results.csv (the run has not finished)")
            df = pd.read_csv(path)
            files += _gym(df, name, out) if study == "gym" else _smoothness(df, name, out, d)
        elif study == "overhead":
            files += _overhead(pd.read_csv(os.path.join(d, "overhead_summary.csv")), name, out)
        elif study == "quadruped":
            from experiments.report_quadruped import render_quadruped

            files += render_quadruped(d, name, out)
        else:
            raise ValueError(f"{d}: unknown study {study!r}")
    with open(os.path.join(out, "README.md"), "w") as f:
        f.write("# Report\n\n" + "".join(f"- [{os.path.basename(p)}]({os.path.basename(p)})\n" for p in files))
    return files
