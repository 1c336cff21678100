"""The noise families' spectra fitted to one policy action spectrum: the fits and their bootstrap.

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

The uncertainty of a verdict from the finite number of episodes is a bootstrap over them
(:func:`bootstrap_verdict`: resample, average, refit). This module works on arrays and spectra
only; :mod:`spectral.fit` rolls the policies out and :mod:`spectral.report` writes the results.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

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
    """Boolean mask ``(F,)`` of frequencies used by the fit: ``lo <= f <= hi``,
    ``0 < f < Nyquist``."""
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
        raise ValueError(
            f"freqs and psd must both have shape (F,), got {freqs.shape} and {psd.shape}"
        )
    if not dt > 0:
        raise ValueError(f"dt={dt} must be > 0")
    inner = (freqs > 0) & (freqs < 0.5 / dt * (1 - 1e-9))
    if not np.all(np.isfinite(psd[inner]) & (psd[inner] > 0)):
        raise ValueError(
            "psd must be finite and > 0 at every frequency 0 < f < Nyquist (log spectra are fitted)"
        )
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
    return float(np.sqrt(s2)), float(
        np.linalg.norm(s2 * unit_psd - target) / np.linalg.norm(target)
    )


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
        if float(dt) != self.dt or not np.array_equal(
            np.asarray(freqs, dtype=np.float64), self.freqs
        ):
            raise ValueError(
                f"unit spectra memo was made for dt={self.dt} and {self.freqs.size} band "
                f"frequencies, not dt={dt} and these {np.size(freqs)}: one memo serves one band "
                "of one spectrum"
            )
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
            self._memo[key] = lp.LowPass(
                1.0, cutoff_hz=float(cutoff_hz), order=int(order), dt=self.dt
            ).psd(self.freqs)
        return self._memo[key]


def _refine(fun, grid: np.ndarray) -> tuple[float, float]:
    """Minimise ``fun`` over a 1-D grid, then refine between the best point's neighbours."""
    from scipy.optimize import minimize_scalar

    vals = np.array([fun(x) for x in grid])
    i = int(np.nanargmin(vals))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    best_x, best_v = grid[i], vals[i]
    if hi > lo:
        r = minimize_scalar(
            fun, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6 * max(1.0, abs(hi))}
        )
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
    return FitResult(
        "white",
        {"sigma": sigma},
        res,
        _rms(res, m.sum(), norm),
        int(m.sum()),
        lp.White(sigma, dt=dt),
        norm=norm,
    )


def fit_colored(
    freqs,
    psd,
    dt: float,
    band=None,
    beta_range: tuple[float, float] = (0.0, 6.0),
    norm: str = "log",
    unit: UnitSpectra | None = None,
) -> FitResult:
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
    return FitResult(
        "colored",
        {"sigma": sigma, "beta": beta},
        res,
        _rms(res, m.sum(), norm),
        int(m.sum()),
        lp.Colored(sigma, beta=beta, dt=dt),
        norm=norm,
    )


def fit_lowpass(
    freqs,
    psd,
    dt: float,
    band=None,
    orders: Iterable[int] = range(1, 11),
    cutoff_range: tuple[float, float] | None = None,
    grid_points: int = 48,
    norm: str = "log",
    unit: UnitSpectra | None = None,
) -> FitResult:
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
    return FitResult(
        "lowpass",
        {"sigma": sigma, "cutoff_hz": cutoff, "order": order},
        res,
        _rms(res, m.sum(), norm),
        int(m.sum()),
        lp.LowPass(sigma, cutoff_hz=cutoff, order=order, dt=dt),
        per_order,
        norm=norm,
    )


def fit_all(
    freqs,
    psd,
    dt: float,
    band=None,
    orders: Iterable[int] = range(1, 11),
    norm: str = "log",
    unit: UnitSpectra | None = None,
) -> dict[str, FitResult]:
    """Fit the three families; returns ``{"white": ..., "colored": ..., "lowpass": ...}``."""
    return {
        "white": fit_white(freqs, psd, dt, band, norm=norm),
        "colored": fit_colored(freqs, psd, dt, band, norm=norm, unit=unit),
        "lowpass": fit_lowpass(freqs, psd, dt, band, orders=orders, norm=norm, unit=unit),
    }


def bootstrap_verdict(
    spec,
    norm: str = "log",
    n_boot: int = 100,
    seed: int = 0,
    band=None,
    orders: Iterable[int] = range(1, 11),
    progress: bool = False,
) -> dict[str, Any]:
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
        raise ValueError(
            f"spec.psd_episodes has shape {per.shape}; a bootstrap over episodes needs (E, F) with "
            f"E >= 2 episodes and F = {np.size(spec.freqs)} frequencies"
        )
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
        from experiments.progress import progress as tqdm

        reps = tqdm(reps, desc=f"bootstrap {spec.env_id} {norm}", unit="fit", mininterval=2.0)
    for b in reps:
        fits = fit_all(
            freqs, per[rng.integers(0, n_ep, n_ep)].mean(axis=0), spec.dt, band, orders, norm, unit
        )
        res = {f: fits[f].residual_l2 for f in FAMILIES}
        ratios[b] = res["lowpass"] / res["colored"], res["lowpass"] / res["white"]
        best[min(res, key=res.get)] += 1
    lo, hi = np.percentile(ratios, [2.5, 97.5], axis=0)
    return {
        "n_boot": int(n_boot),
        "seed": int(seed),
        "episodes": n_ep,
        "lowpass_vs_colored_ci": [float(lo[0]), float(hi[0])],
        "lowpass_vs_white_ci": [float(lo[1]), float(hi[1])],
        "best_share": {f: best[f] / int(n_boot) for f in FAMILIES},
    }
