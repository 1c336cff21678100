"""Statistics of a reference method against a baseline over a grid of cells (the gym report).

The gym study evaluates every method on the same episodes: cell ``(H, N)`` x seed, and seed ``s``
gives every method the same start state. The comparisons here keep that pairing:

- the paper's statistic: the mean over cells of the per-cell relative improvement
  ``100 (mean_ref - mean_base) / |mean_base|`` of the cell means;
- pooled: the relative improvement of the means over all paired episodes, and the mean paired
  difference ``mean(R_ref - R_base)``;
- wins: the number of cells where the reference's mean is higher.

Uncertainty: a stratified paired bootstrap (the cells are the fixed design, the seeds the random
part): each resample draws, within every cell, its seeds with replacement, keeping both methods'
episodes of a drawn seed together; every statistic is recomputed on the resample and its
percentile interval reported. The win fraction also gets the Wilson score interval of ``k`` wins
in ``C`` cells (the cells seen as a sample of settings).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = [
    "Comparison",
    "bootstrap_paired",
    "compare",
    "paired_cells",
    "paired_median_difference",
    "paired_ratio",
    "wilson_interval",
    "percentile_interval",
]


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (no continuity correction).

    Parameters
    ----------
    k, n : int
        Successes and trials, ``0 <= k <= n``, ``n >= 1``.
    confidence : float
        Coverage in (0, 1).
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if not (isinstance(k, (int, np.integer)) and 0 <= k <= n):
        raise ValueError(f"k must be an integer in [0, n={n}], got {k!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    from statistics import NormalDist

    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def percentile_interval(samples: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """The ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles of ``samples`` (NaNs
    ignored)."""
    s = np.asarray(samples, dtype=np.float64)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return float("nan"), float("nan")
    lo, hi = np.quantile(s, [(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0])
    return float(lo), float(hi)


def _statistics(
    ref_means: np.ndarray, base_means: np.ndarray, weights: np.ndarray
) -> dict[str, np.ndarray]:
    """Statistics from cell means ``(..., C)`` and cell weights ``(C,)`` (episodes per cell /
    total)."""
    pooled_ref = ref_means @ weights
    pooled_base = base_means @ weights
    with np.errstate(divide="ignore", invalid="ignore"):
        cells_pct = 100.0 * (ref_means - base_means) / np.abs(base_means)
        pooled_pct = 100.0 * (pooled_ref - pooled_base) / np.abs(pooled_base)
    return {
        "pooled_ref": pooled_ref,
        "pooled_base": pooled_base,
        "pooled_pct": pooled_pct,
        "difference": pooled_ref - pooled_base,
        "cells_pct": cells_pct.mean(axis=-1),
        "win_fraction": (ref_means > base_means).mean(axis=-1),
    }


def _check_groups(ref: Sequence, base: Sequence) -> tuple[list[np.ndarray], list[np.ndarray]]:
    if len(ref) != len(base) or len(ref) == 0:
        raise ValueError(
            f"ref and base must hold the same number (>= 1) of cells, "
            f"got {len(ref)} and {len(base)}"
        )
    r = [np.asarray(x, dtype=np.float64).ravel() for x in ref]
    b = [np.asarray(x, dtype=np.float64).ravel() for x in base]
    for c, (x, y) in enumerate(zip(r, b)):
        if x.size == 0 or x.size != y.size:
            raise ValueError(
                f"cell {c}: ref and base need the same number (>= 1) of paired episodes, "
                f"got {x.size} and {y.size}"
            )
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError(f"cell {c}: returns must be finite")
    return r, b


def bootstrap_paired(
    ref: Sequence, base: Sequence, n_boot: int = 10_000, seed: int = 0
) -> dict[str, np.ndarray]:
    """Stratified paired bootstrap of :func:`compare`'s statistics.

    Parameters
    ----------
    ref, base : sequence of C arrays
        Per cell, the returns of the reference and of the baseline on the same seeds, in the same
        order: cell ``c`` is a pair of ``(n_c,)`` arrays.
    n_boot : int
        Resamples.
    seed : int
        Seed of the resampling generator.

    Returns
    -------
    dict of str to (n_boot,) float64
        ``pooled_ref``, ``pooled_base`` (mean returns over all episodes), ``pooled_pct``,
        ``difference`` (pooled_ref - pooled_base), ``cells_pct`` (mean of per-cell relative
        improvements) and ``win_fraction`` per resample.
    """
    r, b = _check_groups(ref, base)
    if not (isinstance(n_boot, (int, np.integer)) and n_boot >= 1):
        raise ValueError(f"n_boot must be an integer >= 1, got {n_boot!r}")
    rng = np.random.default_rng(seed)
    counts = np.array([x.size for x in r], dtype=np.float64)
    ref_means = np.empty((n_boot, len(r)))
    base_means = np.empty((n_boot, len(r)))
    for c, (x, y) in enumerate(zip(r, b)):
        idx = rng.integers(0, x.size, size=(n_boot, x.size))  # the same seeds for both methods
        ref_means[:, c] = x[idx].mean(axis=1)
        base_means[:, c] = y[idx].mean(axis=1)
    return _statistics(ref_means, base_means, counts / counts.sum())


@dataclass(frozen=True)
class Comparison:
    """The reference against one baseline over C cells (see :func:`compare`).

    Every ``*_ci`` is a ``(low, high)`` percentile bootstrap interval; ``wins_wilson`` the Wilson
    interval of the win fraction.
    """

    cells: int
    pairs: int
    min_seeds: int
    ref_mean: float
    base_mean: float
    pooled_pct: float
    pooled_pct_ci: tuple[float, float]
    difference: float
    difference_ci: tuple[float, float]
    cells_pct: float
    cells_pct_ci: tuple[float, float]
    wins: int
    wins_wilson: tuple[float, float]
    wins_ci: tuple[float, float]
    confidence: float
    n_boot: int


def compare(
    ref: Sequence, base: Sequence, confidence: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> Comparison:
    """The paper's statistic, the pooled paired comparison and the cell wins, with intervals.

    Parameters
    ----------
    ref, base : sequence of C arrays
        Per cell, paired ``(n_c,)`` returns of the reference and the baseline (same seeds, same
        order).
    confidence : float
        Coverage of every interval.
    n_boot, seed : int
        Bootstrap resamples and the generator's seed (:func:`bootstrap_paired`).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    r, b = _check_groups(ref, base)
    counts = np.array([x.size for x in r], dtype=np.float64)
    ref_means, base_means = np.array([x.mean() for x in r]), np.array([y.mean() for y in b])
    point = _statistics(ref_means, base_means, counts / counts.sum())
    boot = bootstrap_paired(r, b, n_boot, seed)
    wins = int((ref_means > base_means).sum())

    def ci(name):
        return percentile_interval(boot[name], confidence)

    return Comparison(
        cells=len(r),
        pairs=int(counts.sum()),
        min_seeds=int(counts.min()),
        ref_mean=float(point["pooled_ref"]),
        base_mean=float(point["pooled_base"]),
        pooled_pct=float(point["pooled_pct"]),
        pooled_pct_ci=ci("pooled_pct"),
        difference=float(point["difference"]),
        difference_ci=ci("difference"),
        cells_pct=float(point["cells_pct"]),
        cells_pct_ci=ci("cells_pct"),
        wins=wins,
        wins_wilson=wilson_interval(wins, len(r), confidence),
        wins_ci=ci("win_fraction"),
        confidence=confidence,
        n_boot=int(n_boot),
    )


def _paired_samples(ref, base, confidence: float, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """``ref`` and ``base`` as ``(n,)`` float64 arrays of the same ``n >= 2`` finite values;
    ``confidence`` in (0, 1)."""
    r = np.asarray(ref, dtype=np.float64).ravel()
    b = np.asarray(base, dtype=np.float64).ravel()
    if r.size < 2 or r.size != b.size:
        raise ValueError(
            f"ref and base must hold the same number (>= 2) of paired {unit}, "
            f"got {r.size} and {b.size}"
        )
    if not (np.isfinite(r).all() and np.isfinite(b).all()):
        raise ValueError("ref and base must be finite")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    return r, b


def paired_ratio(
    ref: Sequence[float],
    base: Sequence[float],
    confidence: float = 0.95,
    n_boot: int = 10_000,
    seed: int = 0,
) -> tuple[float, tuple[float, float]]:
    """The ratio of means ``mean(base) / mean(ref)`` of paired episodes, with its paired bootstrap
    interval.

    For a metric where lower is better (the smoothness report's MSSD), the ratio says how many times
    the baseline's value is the reference's: 9 means the reference is 9x smoother.

    Parameters
    ----------
    ref, base : (n,) array_like
        The metric of the reference and of the baseline on the same ``n >= 2`` seeds, in the same
        order; finite, with ``mean(ref) > 0``.
    confidence : float
        Coverage of the interval, in (0, 1).
    n_boot, seed : int
        Bootstrap resamples (seeds drawn with replacement, both methods' episodes of a drawn seed
        together) and the generator's seed.

    Returns
    -------
    ratio : float
        ``mean(base) / mean(ref)``.
    interval : (float, float)
        Percentile interval of the ratio over the resamples.
    """
    r, b = _paired_samples(ref, base, confidence, "episodes")
    boot = bootstrap_paired([r], [b], n_boot, seed)  # validates finiteness and n_boot
    if not r.mean() > 0.0:
        raise ValueError(f"mean(ref) must be > 0 for a ratio, got {r.mean()!r}")
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = boot["pooled_base"] / boot["pooled_ref"]
    return float(b.mean() / r.mean()), percentile_interval(ratios, confidence)


def paired_median_difference(
    ref: Sequence[float],
    base: Sequence[float],
    confidence: float = 0.95,
    n_boot: int = 10_000,
    seed: int = 0,
) -> tuple[float, tuple[float, float]]:
    """``median(ref) - median(base)`` of paired runs, with its paired bootstrap interval.

    The racing report's statistic: run ``i`` of every method starts from the same state, so a
    resample draws run indices with replacement and keeps both methods' runs of a drawn index.

    Parameters
    ----------
    ref, base : (n,) array_like
        The metric (distance) of the reference and of the baseline on the same ``n >= 2`` runs, in
        the same order; finite.
    confidence : float
        Coverage of the interval, in (0, 1).
    n_boot, seed : int
        Bootstrap resamples (``>= 1``) and the generator's seed.

    Returns
    -------
    difference : float
        ``median(ref) - median(base)``.
    interval : (float, float)
        Percentile interval of the difference over the resamples.
    """
    r, b = _paired_samples(ref, base, confidence, "runs")
    if not (isinstance(n_boot, (int, np.integer)) and n_boot >= 1):
        raise ValueError(f"n_boot must be an integer >= 1, got {n_boot!r}")
    idx = np.random.default_rng(seed).integers(0, r.size, size=(n_boot, r.size))
    diffs = np.median(r[idx], axis=1) - np.median(b[idx], axis=1)
    return float(np.median(r) - np.median(b)), percentile_interval(diffs, confidence)


def paired_cells(
    df, env: str, ref: str, base: str
) -> tuple[list[tuple[int, int]], list[np.ndarray], list[np.ndarray], int]:
    """The paired returns of ``ref`` and ``base`` on ``env`` per ``(horizon, num_samples)`` cell.

    Parameters
    ----------
    df : pandas.DataFrame
        A gym ``results.csv`` (columns env, method, horizon, num_samples, seed, return).

    Returns
    -------
    cells : list of (H, N)
        Cells where both methods have at least one common seed, sorted.
    ref, base : list of (n_c,) float64
        Their returns on the common seeds of each cell, in seed order.
    unpaired : int
        Episodes of either method without a partner (left out).
    """
    d = df[df.env == env]
    keys = ["horizon", "num_samples", "seed"]
    a = d[d.method == ref][keys + ["return"]]
    b = d[d.method == base][keys + ["return"]]
    for m, part in ((ref, a), (base, b)):
        if part.duplicated(keys).any():
            raise ValueError(f"{env} {m}: more than one episode per (horizon, num_samples, seed)")
    m = a.merge(b, on=keys, suffixes=("_ref", "_base")).sort_values(keys)
    unpaired = len(a) + len(b) - 2 * len(m)
    cells, rs, bs = [], [], []
    for (h, n), g in m.groupby(["horizon", "num_samples"], sort=True):
        cells.append((int(h), int(n)))
        rs.append(g["return_ref"].to_numpy(np.float64))
        bs.append(g["return_base"].to_numpy(np.float64))
    return cells, rs, bs, unpaired
