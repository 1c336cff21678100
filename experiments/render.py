"""Table and figure helpers shared by the studies' renderers (no study knowledge here)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["markdown_table", "reward_grid", "improvement_pct", "pooled_returns", "figure", "heat", "REFERENCE"]

#: The method every other is compared with.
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


def figure():
    """``matplotlib.pyplot`` on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def heat(ax, grid, title, cmap, norm, fmt):
    """Draw ``grid`` (a DataFrame, rows H, columns N) as an annotated heatmap on ``ax``."""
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
