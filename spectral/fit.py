"""Fit white, colored and low-pass noise spectra to policy action spectra.

Each family's analytic spectrum is the one the planner's samplers report,
``lp.White / lp.Colored / lp.LowPass(...).psd(freqs, horizon=None)``. Parameters are chosen to
minimise the Euclidean norm of ``log10 S_family(f) - log10 S_policy(f)`` over the frequencies of the
band (``f = 0`` and the Nyquist frequency are always excluded: the colored spectrum is infinite at
0 and the Butterworth one is 0 at Nyquist). The level ``sigma`` enters as ``2 log10 sigma``, so it
is solved in closed form (the mean log ratio); the remaining parameters are searched on a grid and
refined with a bounded scalar minimiser: ``beta`` for colored noise, ``cutoff_hz`` for each
integer low-pass ``order`` in the search range (best order kept).

The paper says only that each family's parameters "minimize the norm between" the spectra, so a
second norm is offered: ``norm="linear"`` minimises ``||S_family - S_policy||_2`` on the linear
scale, where the level ``sigma^2`` is again closed form (a least-squares projection) and the
residual is reported relative to ``||S_policy||_2``. The log norm weighs every frequency alike
(a spectrum falling by decades toward Nyquist counts as much there as at its peak); the linear
norm is dominated by the frequencies where the policy's power is, such as a bump near 2 Hz.

Several agents of one env (other algorithms, seeds) are fitted side by side, so that a verdict
does not rest on one training run: each policy is an *agent*, named by its folder, and every
output is per agent; :func:`across_agents` counts, per env and norm, the agents each family fits
best. The uncertainty of each verdict from the finite number of episodes is a bootstrap over
them (:func:`bootstrap_verdict`: resample, average, refit; ``--bootstrap`` resamples).

CLI::

    python -m spectral.fit --env Ant-v5 Humanoid-v5 --seeds 100 --out spectral/results \
        --figure docs/figures/spectral.png --readme section.md
    python -m spectral.fit --policy spectral/policies/Ant-v5 spectral/policies/Ant-v5-ppo ... \
        --readme README.md  # env from each policy; the snippet between the README's markers

writes ``spectra.csv`` (tidy: env, agent, series, norm, joint, freq_hz, psd), ``fits.csv`` /
``fits.json`` (parameters and residuals per agent and family), the figure and the README snippet
(:func:`write_readme`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .policies import ALGOS

FAMILIES = ("white", "colored", "lowpass")
NORMS = ("log", "linear")


@dataclass
class FitResult:
    """Best fit of one noise family.

    Attributes:
        family: "white", "colored" or "lowpass".
        params: ``sigma`` plus ``beta`` (colored) or ``cutoff_hz`` and ``order`` (low-pass).
        residual_l2: ``||log10 S_fit - log10 S_policy||_2`` over the band (decades) for the log
            norm; ``||S_fit - S_policy||_2 / ||S_policy||_2`` (relative) for the linear norm.
        residual_rms: log norm: ``residual_l2 / sqrt(n_freqs)`` (decades per frequency); linear
            norm: the same relative error as ``residual_l2`` (RMS error over RMS of the policy PSD).
        n_freqs: number of frequencies in the band.
        sampler: the fitted ``torch_lpmppi`` sampler (its ``psd`` is the fitted spectrum).
        per_order: low-pass only: ``{order: (cutoff_hz, residual_l2)}`` for every order tried.
    """

    family: str
    params: dict[str, float]
    residual_l2: float
    residual_rms: float
    n_freqs: int
    sampler: Any = None
    per_order: dict[int, tuple[float, float]] = field(default_factory=dict)
    norm: str = "log"

    def psd(self, freqs_hz) -> np.ndarray:
        """Fitted analytic spectrum at ``freqs_hz (F,)`` -> ``(F,)``."""
        return self.sampler.psd(freqs_hz, horizon=None)


def band_mask(freqs: np.ndarray, dt: float, band: Sequence[float] | None = None) -> np.ndarray:
    """Boolean mask ``(F,)`` of frequencies used by the fit: ``lo <= f <= hi``, ``0 < f < Nyquist``."""
    freqs = np.asarray(freqs, dtype=np.float64)
    nyq = 0.5 / dt
    mask = (freqs > 0) & (freqs < nyq * (1 - 1e-9))
    if band is not None:
        lo, hi = float(band[0]), float(band[1])
        if not (0 <= lo < hi):
            raise ValueError(f"band=({lo}, {hi}) must satisfy 0 <= lo < hi")
        mask &= (freqs >= lo) & (freqs <= hi)
    if mask.sum() < 3:
        raise ValueError(f"band={band} keeps {int(mask.sum())} frequencies; at least 3 are needed")
    return mask


def _check_spectrum(freqs, psd, dt):
    freqs = np.asarray(freqs, dtype=np.float64)
    psd = np.asarray(psd, dtype=np.float64)
    if freqs.ndim != 1 or psd.shape != freqs.shape:
        raise ValueError(f"freqs and psd must both have shape (F,), got {freqs.shape} and {psd.shape}")
    if not dt > 0:
        raise ValueError(f"dt={dt} must be > 0")
    inner = (freqs > 0) & (freqs < 0.5 / dt * (1 - 1e-9))
    if not np.all(np.isfinite(psd[inner]) & (psd[inner] > 0)):
        raise ValueError("psd must be finite and > 0 at every frequency 0 < f < Nyquist (log spectra are fitted)")
    return freqs, psd


def _check_norm(norm: str) -> str:
    if norm not in NORMS:
        raise ValueError(f"norm={norm!r}; allowed: {', '.join(map(repr, NORMS))}")
    return norm


def _profile(target: np.ndarray, unit_psd: np.ndarray, norm: str = "log") -> tuple[float, float]:
    """Closed-form level for a unit-sigma model spectrum ``unit_psd (F,)``.

    ``target (F,)`` is the policy PSD. Returns ``(sigma, residual_l2)`` in the ``norm``'s units
    (see :class:`FitResult`); ``(nan, inf)`` when the model spectrum is not finite and positive.
    """
    unit_psd = np.asarray(unit_psd, dtype=np.float64)
    if not np.all(np.isfinite(unit_psd) & (unit_psd > 0)):
        return float("nan"), float("inf")
    if norm == "log":
        d = np.log10(target) - np.log10(unit_psd)
        c = d.mean()  # = log10 sigma^2
        return float(10 ** (c / 2)), float(np.linalg.norm(d - c))
    s2 = max(float(unit_psd @ target) / float(unit_psd @ unit_psd), 0.0)  # least-squares sigma^2
    return float(np.sqrt(s2)), float(np.linalg.norm(s2 * unit_psd - target) / np.linalg.norm(target))


class UnitSpectra:
    """Memo of the unit-sigma model spectra at one fit's band frequencies.

    A fit evaluates hundreds of model spectra, nearly all on fixed grids (``beta`` for colored
    noise, the log-cutoff grid of every low-pass order); refitting resamples of one spectrum
    (:func:`bootstrap_verdict`) reuses them instead of designing each Butterworth filter again.

    Parameters
    ----------
    freqs : ndarray, shape (F,)
        The band's frequencies [Hz] (``0 < f < Nyquist``).
    dt : float
        Sample period [s].
    """

    def __init__(self, freqs: np.ndarray, dt: float):
        self.freqs = np.asarray(freqs, dtype=np.float64)
        self.dt = float(dt)
        self._memo: dict[tuple, np.ndarray] = {}

    def check(self, freqs: np.ndarray, dt: float) -> "UnitSpectra":
        """Raise ValueError unless this memo was made for ``freqs`` and ``dt``."""
        if float(dt) != self.dt or not np.array_equal(np.asarray(freqs, dtype=np.float64), self.freqs):
            raise ValueError(f"unit spectra memo was made for dt={self.dt} and {self.freqs.size} band frequencies, "
                             f"not dt={dt} and these {np.size(freqs)}: one memo serves one band of one spectrum")
        return self

    def colored(self, beta: float) -> np.ndarray:
        """``lp.Colored(1, beta, dt).psd(freqs)``, shape (F,)."""
        import torch_lpmppi as lp

        key = ("colored", float(beta))
        if key not in self._memo:
            self._memo[key] = lp.Colored(1.0, beta=float(beta), dt=self.dt).psd(self.freqs)
        return self._memo[key]

    def lowpass(self, cutoff_hz: float, order: int) -> np.ndarray:
        """``lp.LowPass(1, cutoff_hz, order, dt).psd(freqs)``, shape (F,)."""
        import torch_lpmppi as lp

        key = ("lowpass", float(cutoff_hz), int(order))
        if key not in self._memo:
            self._memo[key] = lp.LowPass(1.0, cutoff_hz=float(cutoff_hz), order=int(order), dt=self.dt).psd(self.freqs)
        return self._memo[key]


def _refine(fun, grid: np.ndarray) -> tuple[float, float]:
    """Minimise ``fun`` over a 1-D grid, then refine between the best point's neighbours."""
    from scipy.optimize import minimize_scalar

    vals = np.array([fun(x) for x in grid])
    i = int(np.nanargmin(vals))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    best_x, best_v = grid[i], vals[i]
    if hi > lo:
        r = minimize_scalar(fun, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6 * max(1.0, abs(hi))})
        if r.fun <= best_v:
            best_x, best_v = float(r.x), float(r.fun)
    return float(best_x), float(best_v)


def _rms(res: float, n: int, norm: str) -> float:
    return res / np.sqrt(n) if norm == "log" else res


def fit_white(freqs, psd, dt: float, band=None, norm: str = "log") -> FitResult:
    """Fit ``lp.White(sigma, dt)``: level only.

    Parameters
    ----------
    freqs, psd : array_like, shape (F,)
        One-sided policy PSD at ``freqs`` [Hz].
    dt : float
        Sample period [s] (Nyquist is ``0.5 / dt``).
    band : (float, float), optional
        Frequency band of the fit [Hz] (default: all ``0 < f < Nyquist``).
    norm : {"log", "linear"}
        Norm minimised (see the module docstring).
    """
    import torch_lpmppi as lp

    norm = _check_norm(norm)
    freqs, psd = _check_spectrum(freqs, psd, dt)
    m = band_mask(freqs, dt, band)
    f, tgt = freqs[m], psd[m]
    sigma, res = _profile(tgt, lp.White(1.0, dt=dt).psd(f), norm)
    return FitResult("white", {"sigma": sigma}, res, _rms(res, m.sum(), norm), int(m.sum()),
                     lp.White(sigma, dt=dt), norm=norm)


def fit_colored(freqs, psd, dt: float, band=None, beta_range: tuple[float, float] = (0.0, 6.0),
                norm: str = "log", unit: UnitSpectra | None = None) -> FitResult:
    """Fit ``lp.Colored(sigma, beta, dt)``: level and exponent ``beta`` in ``beta_range``.

    Arguments as :func:`fit_white`; ``unit`` is a :class:`UnitSpectra` of the band to reuse across
    fits of resampled spectra (default: a new one).
    """
    import torch_lpmppi as lp

    norm = _check_norm(norm)
    freqs, psd = _check_spectrum(freqs, psd, dt)
    lo, hi = float(beta_range[0]), float(beta_range[1])
    if not 0 <= lo < hi:
        raise ValueError(f"beta_range=({lo}, {hi}) must satisfy 0 <= lo < hi")
    m = band_mask(freqs, dt, band)
    f, tgt = freqs[m], psd[m]
    unit = UnitSpectra(f, dt) if unit is None else unit.check(f, dt)

    def obj(beta):
        return _profile(tgt, unit.colored(beta), norm)[1]

    beta, _ = _refine(obj, np.linspace(lo, hi, 61))
    sigma, res = _profile(tgt, unit.colored(beta), norm)
    return FitResult("colored", {"sigma": sigma, "beta": beta}, res, _rms(res, m.sum(), norm), int(m.sum()),
                     lp.Colored(sigma, beta=beta, dt=dt), norm=norm)


def fit_lowpass(freqs, psd, dt: float, band=None, orders: Iterable[int] = range(1, 11),
                cutoff_range: tuple[float, float] | None = None, grid_points: int = 48,
                norm: str = "log", unit: UnitSpectra | None = None) -> FitResult:
    """Fit ``lp.LowPass(sigma, cutoff_hz, order, dt)``.

    For every integer ``order`` the cutoff is searched on a log grid over ``cutoff_range``
    (default: from a quarter of the lowest band frequency to 0.995 Nyquist) and refined; the order
    with the smallest residual wins. Other arguments as :func:`fit_white` and :func:`fit_colored`.
    """
    import torch_lpmppi as lp

    norm = _check_norm(norm)
    freqs, psd = _check_spectrum(freqs, psd, dt)
    orders = sorted({int(o) for o in orders})
    if not orders or orders[0] < 1:
        raise ValueError(f"orders={orders} must be integers >= 1")
    m = band_mask(freqs, dt, band)
    f, tgt = freqs[m], psd[m]
    unit = UnitSpectra(f, dt) if unit is None else unit.check(f, dt)
    nyq = 0.5 / dt
    if cutoff_range is None:
        cutoff_range = (f[0] / 4, 0.995 * nyq)
    clo, chi = float(cutoff_range[0]), float(cutoff_range[1])
    if not 0 < clo < chi < nyq:
        raise ValueError(f"cutoff_range=({clo}, {chi}) must satisfy 0 < lo < hi < Nyquist={nyq:g}")
    grid = np.linspace(np.log(clo), np.log(chi), grid_points)
    per_order: dict[int, tuple[float, float]] = {}
    for order in orders:
        def obj(logc, order=order):
            return _profile(tgt, unit.lowpass(float(np.exp(logc)), order), norm)[1]

        logc, res = _refine(obj, grid)
        per_order[order] = (float(np.exp(logc)), float(res))
    order = min(per_order, key=lambda o: per_order[o][1])
    cutoff = per_order[order][0]
    sigma, res = _profile(tgt, unit.lowpass(cutoff, order), norm)
    return FitResult("lowpass", {"sigma": sigma, "cutoff_hz": cutoff, "order": order}, res,
                     _rms(res, m.sum(), norm), int(m.sum()), lp.LowPass(sigma, cutoff_hz=cutoff, order=order, dt=dt),
                     per_order, norm=norm)


def fit_all(freqs, psd, dt: float, band=None, orders: Iterable[int] = range(1, 11),
            norm: str = "log", unit: UnitSpectra | None = None) -> dict[str, FitResult]:
    """Fit the three families; returns ``{"white": ..., "colored": ..., "lowpass": ...}``."""
    return {"white": fit_white(freqs, psd, dt, band, norm=norm),
            "colored": fit_colored(freqs, psd, dt, band, norm=norm, unit=unit),
            "lowpass": fit_lowpass(freqs, psd, dt, band, orders=orders, norm=norm, unit=unit)}


def bootstrap_verdict(spec, norm: str = "log", n_boot: int = 100, seed: int = 0, band=None,
                      orders: Iterable[int] = range(1, 11), progress: bool = False) -> dict[str, Any]:
    """Uncertainty of a spectrum's verdict: refit resamples of its episodes.

    Each of ``n_boot`` replicates draws ``E`` of the spectrum's ``E`` episodes with replacement,
    averages their PSDs (``spec.psd_episodes``) and fits the three families as :func:`fit_all`
    does; the residual ratios' 2.5 and 97.5 percentiles are the 95 % interval, and ``best_share``
    is the share of replicates each family fits best.

    Parameters
    ----------
    spec : PolicySpectrum
        With ``psd_episodes`` of shape ``(E, F)``, ``E >= 2``.
    norm : {"log", "linear"}
    n_boot : int
        Replicates, >= 1.
    seed : int
        Seed of the resampling (``numpy.random.default_rng``).
    band, orders
        As :func:`fit_all`.

    Returns
    -------
    dict
        ``n_boot, seed, episodes, lowpass_vs_colored_ci, lowpass_vs_white_ci`` (``[lo, hi]``) and
        ``best_share`` (``{family: share}`` over :data:`FAMILIES`).
    """
    norm = _check_norm(norm)
    per = np.asarray(spec.psd_episodes, dtype=np.float64)
    if per.ndim != 2 or per.shape[1] != np.size(spec.freqs) or per.shape[0] < 2:
        raise ValueError(f"spec.psd_episodes has shape {per.shape}; a bootstrap over episodes needs (E, F) with "
                         f"E >= 2 episodes and F = {np.size(spec.freqs)} frequencies")
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot={n_boot!r} must be an integer >= 1")
    orders = list(orders)
    freqs = np.asarray(spec.freqs, dtype=np.float64)
    m = band_mask(freqs, spec.dt, band)
    unit = UnitSpectra(freqs[m], spec.dt)
    rng = np.random.default_rng(seed)
    n_ep = per.shape[0]
    ratios = np.empty((int(n_boot), 2))
    best = {f: 0 for f in FAMILIES}
    reps = range(int(n_boot))
    if progress:
        from torch_lpmppi._progress import progress as tqdm

        reps = tqdm(reps, desc=f"bootstrap {spec.env_id} {norm}", unit="fit", mininterval=2.0)
    for b in reps:
        fits = fit_all(freqs, per[rng.integers(0, n_ep, n_ep)].mean(axis=0), spec.dt, band, orders, norm, unit)
        res = {f: fits[f].residual_l2 for f in FAMILIES}
        ratios[b] = res["lowpass"] / res["colored"], res["lowpass"] / res["white"]
        best[min(res, key=res.get)] += 1
    lo, hi = np.percentile(ratios, [2.5, 97.5], axis=0)
    return {"n_boot": int(n_boot), "seed": int(seed), "episodes": n_ep,
            "lowpass_vs_colored_ci": [float(lo[0]), float(hi[0])],
            "lowpass_vs_white_ci": [float(lo[1]), float(hi[1])],
            "best_share": {f: best[f] / int(n_boot) for f in FAMILIES}}


# ----------------------------------------------------------------------------------------------
# outputs

def agent_label(policy) -> str:
    """Name of an agent in every output: its policy folder (``spectral/policies/Ant-v5-ppo`` ->
    ``Ant-v5-ppo``; the run folder of an rl-zoo3 layout, e.g. ``Ant-v5_1``)."""
    path = Path(policy.path)
    return path.parent.name if path.suffix == ".zip" else path.name


def spectra_rows(spec, fits: dict[str, FitResult], with_policy: bool = True, agent: str | None = None
                 ) -> list[dict[str, Any]]:
    """Tidy rows ``env, agent, series, norm, joint, freq_hz, psd``.

    ``series`` is "policy" or a family, ``norm`` the fit's norm (empty for the policy), ``joint``
    "mean" or a joint index. ``with_policy=False`` leaves the policy rows out (written once per
    agent). ``agent`` defaults to the env id.
    """
    agent = spec.env_id if agent is None else agent
    rows = []
    for k, f in enumerate(spec.freqs if with_policy else []):
        rows.append({"env": spec.env_id, "agent": agent, "series": "policy", "norm": "", "joint": "mean",
                     "freq_hz": f, "psd": spec.psd[k]})
        for j in range(spec.psd_joint.shape[1]):
            rows.append({"env": spec.env_id, "agent": agent, "series": "policy", "norm": "", "joint": str(j),
                         "freq_hz": f, "psd": spec.psd_joint[k, j]})
    fpos = spec.freqs[(spec.freqs > 0) & (spec.freqs < 0.5 / spec.dt)]
    for name, fr in fits.items():
        for f, p in zip(fpos, fr.psd(fpos)):
            rows.append({"env": spec.env_id, "agent": agent, "series": name, "norm": fr.norm, "joint": "mean",
                         "freq_hz": f, "psd": p})
    return rows


def fit_row(spec, fr: FitResult, band, meta: dict) -> dict[str, Any]:
    """One row of ``fits.csv``: the family's parameters, residual, spectrum settings and ``meta``
    (which names the ``agent``; the env id if it does not)."""
    return {"env": spec.env_id, "agent": meta.get("agent", spec.env_id), "norm": fr.norm, "family": fr.family, "sigma": fr.params["sigma"],
            "beta": fr.params.get("beta"), "cutoff_hz": fr.params.get("cutoff_hz"), "order": fr.params.get("order"),
            "residual_l2": fr.residual_l2, "residual_rms": fr.residual_rms, "n_freqs": fr.n_freqs,
            "band_lo_hz": None if band is None else band[0], "band_hi_hz": None if band is None else band[1],
            "dt": spec.dt, "nperseg": spec.nperseg, "episodes": len(spec.seeds),
            "skipped_episodes": len(spec.skipped_seeds), "mean_length": float(np.mean(spec.lengths)),
            "mean_return": float(np.mean(spec.returns)), "mean_length_all": float(np.mean(spec.lengths_all)),
            "mean_return_all": float(np.mean(spec.returns_all)), **{k: v for k, v in meta.items() if k != "agent"}}


def plot(results: list[tuple[Any, dict[str, FitResult]]], path: str | Path, band=None,
         agents: Sequence[str] | None = None, margin: float = 1.0) -> list[tuple[float, float]]:
    """Log-log figure, one panel per agent (rows) and norm (columns): policy PSD and the fitted spectra.

    ``results`` holds ``(spectrum, fits)`` per agent and norm; ``agents`` names the agent of each
    (default: its env id). Each panel's vertical range is the policy's, widened by ``margin``
    decades below its minimum and half a decade above the largest curve: a fit that falls far
    below the policy (a high-order low-pass beyond its cutoff, which the linear norm hardly
    penalises) leaves the panel at its lower edge instead of squashing the policy into a line.
    Returns each panel's ``(bottom, top)`` limits, row by row.
    """
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be a finite number of decades >= 0, got {margin!r}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = [spec.env_id for spec, _ in results] if agents is None else list(agents)
    if len(agents) != len(results):
        raise ValueError(f"agents has {len(agents)} entries but results has {len(results)}")
    columns = list(dict.fromkeys(agents))
    norms = list(dict.fromkeys(next(iter(fits.values())).norm for _, fits in results))
    fig, axes = plt.subplots(len(columns), len(norms), figsize=(4.6 * len(norms), 3.6 * len(columns)),
                             squeeze=False)
    styles = {"white": ("tab:gray", ":"), "colored": ("tab:pink", "--"), "lowpass": ("tab:blue", "-")}
    unit = {"log": "dec", "linear": "rel"}
    for agent, (spec, fits) in zip(agents, results):
        norm = next(iter(fits.values())).norm
        ax = axes[columns.index(agent)][norms.index(norm)]
        inner = (spec.freqs > 0) & (spec.freqs < 0.5 / spec.dt * (1 - 1e-9))  # the bins the fit can use
        ax.loglog(spec.freqs[inner], spec.psd[inner], color="k", lw=2.0, label="policy")
        fin = spec.freqs[inner]
        top = float(np.max(spec.psd[inner]))
        for name, fr in fits.items():
            c, ls = styles[name]
            p = fr.params
            res = f"(res {fr.residual_rms:.2f} {unit[norm]})"
            lab = {"white": f"white {res}",
                   "colored": f"colored beta={p.get('beta', 0):.2f} {res}",
                   "lowpass": f"low-pass {p.get('cutoff_hz', 0):.2f} Hz, n={p.get('order')} {res}"}[name]
            curve = fr.psd(fin)
            top = max(top, float(np.max(curve)))
            ax.loglog(fin, curve, color=c, ls=ls, lw=1.4, label=lab)
        ax.set_ylim(float(np.min(spec.psd[inner])) / 10.0 ** margin, top * 10.0 ** 0.5)
        if band is not None:
            ax.axvspan(band[0], band[1], color="0.9", zorder=-1)
        name = agent if agent.startswith(spec.env_id) else f"{spec.env_id} {agent}"  # folders name their env
        ax.set_title(f"{name} ({len(spec.seeds)} episodes), {norm} norm", fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("action PSD [unit$^2$/Hz]")
        ax.legend(fontsize=7, loc="best", framealpha=0.6)
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    limits = [tuple(float(v) for v in ax.get_ylim()) for row in axes for ax in row]
    plt.close(fig)
    return limits


def verdicts(rows: list[dict]) -> list[dict[str, Any]]:
    """Best family per (agent, norm) and the low-pass residual relative to the other families.

    Returns rows ``env, agent, norm, best, lowpass_vs_white, lowpass_vs_colored`` (ratios of
    residuals; below 1 means the low-pass spectrum fits better) and ``lowpass_is_white`` (its
    cutoff within 2 % of Nyquist, where the Butterworth spectrum is flat over the band: low-pass
    then says nothing beyond white noise).
    """
    out = []
    for key in dict.fromkeys((r["agent"], r["norm"]) for r in rows):
        by = {r["family"]: r for r in rows if (r["agent"], r["norm"]) == key}
        lp_row = by["lowpass"]
        nyq = 0.5 / float(lp_row["dt"])
        out.append({"env": lp_row["env"], "agent": key[0], "norm": key[1],
                    "best": min(by, key=lambda f: by[f]["residual_l2"]),
                    "lowpass_vs_white": lp_row["residual_l2"] / by["white"]["residual_l2"],
                    "lowpass_vs_colored": lp_row["residual_l2"] / by["colored"]["residual_l2"],
                    "lowpass_is_white": bool(lp_row["cutoff_hz"] >= 0.98 * nyq)})
    return out


def across_agents(verdict_rows: list[dict]) -> list[dict[str, Any]]:
    """Per (env, norm): how many agents each family fits best, and the range of the low-pass
    residual relative to colored noise's over the agents.

    ``verdict_rows`` are :func:`verdicts` rows. Returns rows ``env, norm, agents`` (their number),
    ``best`` (``{family: count}``, every family of :data:`FAMILIES`), ``lowpass_vs_colored_min`` and
    ``lowpass_vs_colored_max``.
    """
    out = []
    for key in dict.fromkeys((v["env"], v["norm"]) for v in verdict_rows):
        vs = [v for v in verdict_rows if (v["env"], v["norm"]) == key]
        ratios = [v["lowpass_vs_colored"] for v in vs]
        out.append({"env": key[0], "norm": key[1], "agents": len(vs),
                    "best": {f: sum(v["best"] == f for v in vs) for f in FAMILIES},
                    "lowpass_vs_colored_min": min(ratios), "lowpass_vs_colored_max": max(ratios)})
    return out


README_HEADING = "### Policy action spectra"
"""The first line of :func:`readme_section`'s snippet."""

README_MARKERS = ("<!-- spectral fit: spectral/results/fits.json as rendered by python -m spectral.fit --readme -->",
                  "<!-- /spectral fit -->")
"""The lines between which ``--readme README.md`` puts the snippet (without its heading)."""


def readme_section(rows: list[dict], figure: str, meta: dict, bootstrap: list[dict] | None = None) -> str:
    """Markdown snippet: figure link, the residual table, the verdict per norm and the policies used.

    ``bootstrap`` holds one :func:`bootstrap_verdict` result per (agent, norm) with its ``agent``
    and ``norm``; when given, the verdict table shows its intervals and shares.
    """
    algos = "/".join(sorted({str(r["algo"]).upper() for r in rows}))
    lines = [README_HEADING, "",
             f"Deterministic roll-outs of {algos} agents ({meta['seeds']} seeds per agent, Welch PSD with "
             f"nperseg={meta['nperseg']}, fs = 1/env.dt, averaged over joints and seeds). Each noise family's "
             "analytic spectrum (`lp.White/lp.Colored/lp.LowPass(...).psd(f)`) is fitted under two norms: "
             "`log`, the L2 norm of the log10 spectra over the band (`res` = that norm / sqrt(#freqs), "
             "decades RMS), and `linear`, the L2 norm of the spectra themselves (`res` = "
             "||S_fit - S_policy|| / ||S_policy||). `sigma` follows each sampler's convention: per-step "
             "std for white and low-pass noise, the level at Nyquist (equal to white noise of that sigma) "
             "for colored noise. Reproduce with `python -m spectral.fit " + meta["cli"] + "`.", "",
             f"![policy action spectra]({figure})", "",
             "| env | agent | norm | family | sigma | beta | cutoff [Hz] | order | res | L2 |",
             "|---|---|---|---|---|---|---|---|---|---|"]

    def fmt(v, spec):
        return "" if v is None else format(v, spec)

    for r in rows:
        lines.append(f"| {r['env']} | {r['agent']} | {r['norm']} | {r['family']} | {r['sigma']:.3g} | "
                     f"{fmt(r['beta'], '.2f')} | "
                     f"{fmt(r['cutoff_hz'], '.2f')} | {fmt(r['order'], 'd')} | {r['residual_rms']:.3f} | "
                     f"{r['residual_l2']:.3f} |")
    vs = verdicts(rows)
    boot = {(b["agent"], b["norm"]): b for b in bootstrap or []}
    head = "| env | agent | norm | best fit | low-pass / white | low-pass / colored | low-pass cutoff at Nyquist |"
    rule = "|---|---|---|---|---:|---:|---|"
    if boot:
        b0 = next(iter(boot.values()))
        lines += ["", "Best family per agent and norm (residual ratios below 1: low-pass fits better; in brackets "
                  f"the 95 % interval over {b0['n_boot']} bootstrap resamples of the agent's episodes, each refitted, "
                  "and the share of resamples each family fits best):", ""]
        head += " best fit in resamples (white / colored / low-pass) |"
        rule += "---|"
    else:
        lines += ["", "Best family per agent and norm (residual ratios below 1: low-pass fits better):", ""]
    lines += [head, rule]

    def ci(value, b, key):
        return f"{value:.3f}" if b is None else f"{value:.3f} [{b[key][0]:.3f}, {b[key][1]:.3f}]"

    for v in vs:
        b = boot.get((v["agent"], v["norm"]))
        line = (f"| {v['env']} | {v['agent']} | {v['norm']} | {v['best']} | "
                f"{ci(v['lowpass_vs_white'], b, 'lowpass_vs_white_ci')} | "
                f"{ci(v['lowpass_vs_colored'], b, 'lowpass_vs_colored_ci')} | "
                f"{'yes (= white)' if v['lowpass_is_white'] else 'no'} |")
        if boot:
            line += (" " + " / ".join(f"{100 * b['best_share'][f]:.0f} %" for f in FAMILIES) + " |"
                     if b is not None else "  |")
        lines.append(line)
    summary = across_agents(vs)
    if any(a["agents"] > 1 for a in summary):
        lines += ["", "Across agents (how many agents of the env each family fits best):", "",
                  "| env | norm | agents | low-pass best | colored best | white best | low-pass / colored |",
                  "|---|---|---:|---:|---:|---:|---|"]
        for a in summary:
            lo, hi = a["lowpass_vs_colored_min"], a["lowpass_vs_colored_max"]
            lines.append(f"| {a['env']} | {a['norm']} | {a['agents']} | {a['best']['lowpass']} | "
                         f"{a['best']['colored']} | {a['best']['white']} | "
                         + (f"{lo:.3f}" if a["agents"] == 1 else f"{lo:.3f} to {hi:.3f}") + " |")
    lines += ["", "Policies (all roll-outs; episodes shorter than nperseg are left out of the spectrum):", "",
              "| env | agent | algo | train steps | episodes used / rolled out | nperseg | mean length | mean return |",
              "|---|---|---|---|---|---|---|---|"]
    seen = set()
    for r in rows:
        agent = r["agent"]
        if agent in seen:
            continue
        seen.add(agent)
        n_all = r["episodes"] + r["skipped_episodes"]
        lines.append(f"| {r['env']} | {agent} | {str(r['algo']).upper()} | {r['train_steps']} | {r['episodes']} / "
                     f"{n_all} | {r['nperseg']} | {r['mean_length_all']:.0f} | {r['mean_return_all']:.0f} |")
    return "\n".join(lines) + "\n"


def run(envs: Sequence[str | None] | None, policies: Sequence[str | None] | None = None, seeds: int = 100,
        max_steps: int | None = None,
        nperseg: int | str | Sequence[int | str] = "auto", band: Sequence[float] | None = None, orders: Sequence[int] = range(1, 11),
        out: str | Path = "spectral/results", figure: str | Path | None = "docs/figures/spectral.png",
        readme: str | Path | None = None, progress: bool = True, cli: str = "",
        norms: Sequence[str] = NORMS, algo: str | None = None, bootstrap: int = 100,
        bootstrap_seed: int = 0) -> list[dict[str, Any]]:
    """Roll out, fit under every norm in ``norms`` and write all outputs; returns the fit rows.

    Each entry of ``policies`` is one agent, fitted in ``envs``' entry of the same index: an env id,
    or None for the env the policy was trained in (its ``<env>.json``, else the zip's name); an env
    may have several agents. ``policies=None`` takes the packaged policy of each env. Agents are
    named by :func:`agent_label`; two of one name are an error.

    ``algo`` picks the run when a policy is an rl-zoo3 log root (default: inferred per policy).

    ``nperseg`` is one Welch segment length for all agents or one per agent; "auto" picks the largest
    power of two <= 256 that 75% of the episodes reach (episodes shorter than ``nperseg`` are skipped).

    ``bootstrap`` resamples of each agent's episodes are refitted per norm
    (:func:`bootstrap_verdict`, seeded by ``bootstrap_seed``) for the verdicts' uncertainty; 0
    skips it (also for an agent with a single usable episode).
    """
    import torch

    from .policies import load_policy, packaged_policy_path
    from .psd import policy_spectrum

    torch.set_num_threads(1)
    if not envs and not policies:
        raise ValueError("envs and policies are both empty: pass the env ids, the policies, or both")
    if policies is None:
        policies = [None] * len(envs)
    if not envs:
        envs = [None] * len(policies)
    if len(policies) != len(envs):
        raise ValueError(f"policies has {len(policies)} entries but envs has {len(envs)}")
    if any(e is None and p is None for e, p in zip(envs, policies)):
        raise ValueError("an entry with neither env nor policy: pass the env id or the policy")
    if seeds < 1:
        raise ValueError(f"seeds={seeds} must be >= 1")
    if int(bootstrap) != bootstrap or bootstrap < 0:
        raise ValueError(f"bootstrap={bootstrap!r} must be an integer >= 0 (0: no bootstrap)")
    norms = [_check_norm(n) for n in dict.fromkeys(norms)]
    if not norms:
        raise ValueError("norms is empty; allowed: " + ", ".join(NORMS))
    npers = [nperseg] if isinstance(nperseg, (str, int, np.integer)) else list(nperseg)
    npers = [n if n == "auto" else int(n) for n in npers]
    if len(npers) == 1:
        npers = npers * len(envs)
    if len(npers) != len(envs):
        raise ValueError(f"nperseg has {len(npers)} entries but there are {len(envs)} agents")
    if readme is not None:
        _check_readme(Path(readme))  # before the roll-outs, not after them
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results, rows, spec_rows, agents = [], [], [], []  # agents: the agent of each entry of results
    boots = []  # one bootstrap_verdict per (agent, norm)
    pols, labels = [], []
    for env, path in zip(envs, policies):  # load all first: a bad policy fails before any roll-out
        pol = load_policy(packaged_policy_path(env) if path is None else path, algo=algo, env_id=env)
        name = agent_label(pol)
        if name in labels:
            raise ValueError(f"policies: two agents named {name!r} (the policy folder's name); "
                             "each agent needs a folder of its own")
        pols.append(pol)
        labels.append(name)
    for i, (pol, agent) in enumerate(zip(pols, labels)):
        env = pol.env_id
        print(f"[fit] {env} {agent}: {pol.describe()}", flush=True)
        t0 = time.time()
        spec = policy_spectrum(pol, env, seeds=seeds, max_steps=max_steps, nperseg=npers[i], progress=progress)
        t_roll = time.time() - t0
        for j, norm in enumerate(norms):
            t0 = time.time()
            fits = fit_all(spec.freqs, spec.psd, spec.dt, band=band, orders=orders, norm=norm)
            t_fit = time.time() - t0
            meta = {"agent": agent, "policy": str(pol.path), "algo": pol.algo, "train_steps": pol.meta.get("steps"),
                    "train_seed": pol.meta.get("seed"),
                    "vecnormalize": str(pol.vecnormalize_path) if pol.vecnormalize_path else None,
                    "rollout_s": round(t_roll, 1), "fit_s": round(t_fit, 2)}
            for fr in fits.values():
                rows.append(fit_row(spec, fr, band, meta))
            spec_rows += spectra_rows(spec, fits, with_policy=j == 0, agent=agent)
            results.append((spec, fits))
            agents.append(agent)
            if bootstrap and len(spec.seeds) >= 2:
                t0 = time.time()
                b = bootstrap_verdict(spec, norm, n_boot=bootstrap, seed=bootstrap_seed, band=band, orders=orders,
                                      progress=progress)
                boots.append({"env": env, "agent": agent, "norm": norm, **b, "bootstrap_s": round(time.time() - t0, 1)})
            if progress:
                print(f"[fit] {env} {agent} ({norm} norm): "
                      + ", ".join(f"{k} res={v.residual_rms:.3f}" for k, v in fits.items())
                      + f" (rollout {t_roll:.0f}s, fit {t_fit:.1f}s)", flush=True)
    _write_csv(out / "spectra.csv", spec_rows)
    _write_csv(out / "fits.csv", rows)
    nperseg_used = {agent: spec.nperseg for agent, (spec, _) in zip(agents, results)}
    per_order: dict[str, dict] = {}
    for agent, (spec, fits) in zip(agents, results):
        per_order.setdefault(agent, {})[fits["lowpass"].norm] = {
            str(o): {"cutoff_hz": c, "residual_l2": r} for o, (c, r) in fits["lowpass"].per_order.items()}
    vs = verdicts(rows)
    with open(out / "fits.json", "w") as f:
        json.dump({"fits": rows, "verdicts": vs, "across_agents": across_agents(vs), "lowpass_per_order": per_order,
                   "bootstrap": boots,
                   "settings": {"seeds": seeds, "max_steps": max_steps, "nperseg": npers,
                                "bootstrap": bootstrap, "bootstrap_seed": bootstrap_seed,
                                "nperseg_used": list(nperseg_used.values()),
                                "band": band, "orders": list(orders), "norms": norms,
                                "figure": None if figure is None else str(figure), "cli": cli}}, f, indent=2)
    if figure is not None:
        plot(results, figure, band=band, agents=agents)
    if readme is not None:
        write_readme(readme, out / "fits.json")
    return rows


def write_readme(readme: str | Path, fits_json: str | Path) -> bool:
    """Write the snippet of ``fits_json`` (:func:`section_from_fits`) into ``readme``; True if it changed.

    A file with :data:`README_MARKERS` (the repository's README) gets the snippet without its
    heading between them, the rest of the file untouched; any other path is written with the whole
    snippet, unless it is an existing file that is neither marked nor an earlier snippet (it
    starts with :data:`README_HEADING`), which is never overwritten.

    Raises
    ------
    ValueError
        If ``readme`` is such an existing file, or has only one of the markers.
    """
    from .records import replace_between

    p = Path(readme)
    marked = _check_readme(p)
    snippet = section_from_fits(fits_json)
    if marked:
        return replace_between(p, README_MARKERS, snippet.split("\n", 2)[2])
    old = p.read_text() if p.is_file() else None
    p.write_text(snippet)
    return snippet != old


def _check_readme(p: Path) -> bool:
    """Whether ``p`` has both :data:`README_MARKERS`; ValueError where :func:`write_readme` would refuse."""
    from .records import has_markers

    if not p.is_file():
        return False
    if has_markers(p, README_MARKERS):  # raises on a lone or misplaced marker
        return True
    if not p.read_text().startswith(README_HEADING):
        raise ValueError(f"readme={str(p)!r} exists, has no markers {README_MARKERS[0]!r} ... "
                         f"{README_MARKERS[1]!r} and is not a snippet of an earlier fit (it does not start with "
                         f"{README_HEADING!r}); add the markers where the snippet goes, or pass a new file")
    return False


def section_from_fits(fits_json: str | Path) -> str:
    """The README snippet of a fit, from its ``fits.json`` alone (no roll-outs): what ``--readme``
    writes, so a committed snippet can be checked against the committed results."""
    data = json.loads(Path(fits_json).read_text())
    st = data["settings"]
    return readme_section(data["fits"], st.get("figure") or "",
                          {"seeds": st["seeds"], "nperseg": "/".join(str(n) for n in st["nperseg_used"]),
                           "cli": st.get("cli", "")}, data.get("bootstrap"))


def _write_csv(path: Path, rows: list[dict]) -> None:
    import csv

    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m spectral.fit", description="Fit noise families to policy action spectra.",
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--env", nargs="+", default=None,
                   help="Gymnasium env id(s), e.g. Ant-v5 Humanoid-v5: one per --policy (None: each policy's "
                        "own env), or alone for the packaged policies")
    p.add_argument("--policy", nargs="+", default=None,
                   help="the agents: SB3 zip, policy folder, rl-zoo3 run folder, or zoo log root with --algo; "
                        "an env may have several (None: the packaged policy of each --env)")
    p.add_argument("--algo", default=None, choices=ALGOS,
                   help="algorithm of the agents: picks the run in a zoo log root (None: inferred)")
    p.add_argument("--seeds", type=int, default=100, help="episodes (reset seeds 0..n-1) per agent")
    p.add_argument("--max-steps", type=int, default=None, help="cap on episode length (None: env limit)")
    p.add_argument("--nperseg", nargs="+", default=["auto"],
                   help="Welch segment length: one value or one per agent; 'auto' (default): the largest "
                        "power of two <= 256 that 75%% of the episodes reach")
    p.add_argument("--band", nargs=2, type=float, default=None, metavar=("LO_HZ", "HI_HZ"),
                   help="frequency band of the fit (default: all 0 < f < Nyquist)")
    p.add_argument("--max-order", type=int, default=10, help="low-pass orders searched: 1..max-order")
    p.add_argument("--norm", nargs="+", choices=NORMS, default=list(NORMS),
                   help="norm(s) minimised by the fit: log10 spectra and/or linear spectra")
    p.add_argument("--out", default="spectral/results", help="folder for fits.csv, fits.json, spectra.csv")
    p.add_argument("--figure", default="docs/figures/spectral.png", help="log-log figure of the fits")
    p.add_argument("--readme", default=None,
                   help="write the Markdown snippet here: between the spectral-fit markers of a file that has "
                        "them (README.md), else as a file of its own")
    p.add_argument("--bootstrap", type=int, default=100,
                   help="resamples of each agent's episodes refitted for the verdicts' 95%% intervals (0: none)")
    p.add_argument("--bootstrap-seed", type=int, default=0, help="seed of the bootstrap resampling")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    a = p.parse_args(argv)
    try:
        a.nperseg = [n if n == "auto" else int(n) for n in a.nperseg]
    except ValueError:
        p.error(f"--nperseg {a.nperseg}: each value must be an integer or 'auto'")
    if a.max_order < 1:
        p.error(f"--max-order={a.max_order} must be >= 1")
    if a.bootstrap < 0:
        p.error(f"--bootstrap={a.bootstrap} must be >= 0 (0: no bootstrap)")
    if a.env is None and a.policy is None:
        p.error("pass --env, --policy or both")
    if a.env is not None and a.policy is not None and len(a.env) != len(a.policy):
        p.error(f"--env has {len(a.env)} ids but --policy has {len(a.policy)} agents: give one env per "
                "policy, or leave --env out to use each policy's own env")
    cli = " ".join(sys.argv[1:] if argv is None else argv)
    import gymnasium

    for env in a.env or []:
        try:
            gymnasium.spec(env)
        except gymnasium.error.Error as e:
            print(f"error: --env {env}: {e}", file=sys.stderr)
            return 2
    try:
        rows = run(a.env, a.policy, seeds=a.seeds, max_steps=a.max_steps, nperseg=a.nperseg, band=a.band,
                   orders=range(1, a.max_order + 1), out=a.out, figure=a.figure, readme=a.readme,
                   progress=not a.no_progress, cli=cli, norms=a.norm, algo=a.algo, bootstrap=a.bootstrap,
                   bootstrap_seed=a.bootstrap_seed)
    except (FileNotFoundError, ValueError) as e:  # user input: missing policy, unknown env, bad options, readme
        print(f"error: {e}", file=sys.stderr)
        return 2
    for r in rows:
        print(f"{r['env']:>12} {r['agent']:>22} {r['norm']:>6} {r['family']:>8} sigma={r['sigma']:.3g} beta={r['beta']} "
              f"cutoff={r['cutoff_hz']} order={r['order']} res_rms={r['residual_rms']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
