"""Table and figure helpers shared by the studies' renderers (no study knowledge here)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = [
    "markdown_table",
    "reward_grid",
    "improvement_pct",
    "pooled_returns",
    "figure",
    "heat",
    "percent_norm",
    "REFERENCE",
]

#: The method every other is compared with.
REFERENCE = "LP-MPPI"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub Markdown table."""

    def cell(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = [
        "| " + " | ".join(map(str, header)) + " |",
        "|" + "|".join("---" for _ in header) + "|",
    ]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def reward_grid(df, env: str, method: str):
    """Mean return over seeds as a DataFrame indexed by horizon (rows) x num_samples (columns)."""
    d = df[(df.env == env) & (df.method == method)]
    return (
        d.pivot_table(index="horizon", columns="num_samples", values="return", aggfunc="mean")
        .sort_index()
        .sort_index(axis=1)
    )


def improvement_pct(ref, base):
    """``100 * (ref - base) / |base|``: positive where ``ref`` has the higher return."""
    return 100.0 * (ref - base) / abs(base)


def pooled_returns(df, env: str, ref: str) -> list[list]:
    """Rows ``[method, mean, s.e.m., episodes, improvement of ref over it in %]`` over every cell
    and seed of ``env``."""
    d = df[df.env == env]
    ref_mean = float(d[d.method == ref]["return"].mean())
    rows = []
    for method in dict.fromkeys(d.method):
        r = d[d.method == method]["return"]
        sem = float(r.std(ddof=1) / np.sqrt(len(r))) if len(r) > 1 else float("nan")
        rows.append(
            [
                method,
                float(r.mean()),
                sem,
                len(r),
                float(improvement_pct(ref_mean, float(r.mean()))),
            ]
        )
    return rows


def figure():
    """``matplotlib.pyplot`` on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def heat(ax, grid, title, cmap, norm, fmt, colorbar: str | None = None):
    """Draw ``grid`` (a DataFrame, rows H, columns N) as an annotated heatmap on ``ax``.

    Every cell is annotated with its true value (``fmt``), whatever the colour scale (``norm``)
    does to it; ``colorbar`` labels a colour bar beside the panel (None: no bar).
    """
    im = ax.imshow(grid.values, cmap=cmap, norm=norm, aspect="auto")
    ax.set_xticks(range(grid.shape[1]), [str(c) for c in grid.columns])
    ax.set_yticks(range(grid.shape[0]), [str(i) for i in grid.index])
    ax.set_xlabel("N (samples)")
    ax.set_ylabel("H (steps)")
    ax.set_title(title, fontsize=9)
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            v = grid.values[i, j]
            r, g, b, _ = im.cmap(im.norm(v)) if np.isfinite(v) else (1, 1, 1, 1)
            color = (
                "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
            )  # readable on the cell
            ax.text(
                j,
                i,
                "nan" if not np.isfinite(v) else fmt.format(v),
                ha="center",
                va="center",
                fontsize=7,
                color=color,
            )
    if colorbar is not None:
        bar = ax.figure.colorbar(im, ax=ax, fraction=0.08, pad=0.03)
        if hasattr(
            norm, "linthresh"
        ):  # symmetric log: ticks at 0 and +-linthresh, +-10 linthresh, ...
            from matplotlib.ticker import FuncFormatter

            steps = [
                norm.linthresh * 10**k
                for k in range(8)
                if norm.linthresh * 10**k <= norm.vmax * 1.0001
            ]
            bar.set_ticks(sorted([0.0] + steps + [-v for v in steps]))
            bar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:+g}" if v else "0"))
            bar.ax.minorticks_off()
        bar.set_label(colorbar, fontsize=8)
        bar.ax.tick_params(labelsize=7)
    return im


def percent_norm(values, linear_pct: float = 10.0):
    """A symmetric-log colour scale for relative improvements in %: linear within
    ``+-linear_pct``, logarithmic beyond, symmetric around 0 up to the largest magnitude.

    One outlier cell (+3000 %) then spans a few decades of the bar instead of making +90 %
    look neutral; the cells are annotated with their true values anyway.
    """
    from matplotlib.colors import SymLogNorm

    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    lim = max(float(np.abs(finite).max()) if finite.size else 0.0, 2 * linear_pct)
    return SymLogNorm(linthresh=linear_pct, linscale=1.0, vmin=-lim, vmax=lim, base=10)
