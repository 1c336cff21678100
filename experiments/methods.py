"""The compared planners and their tunable parameters, as data.

Each method is a :class:`MethodSpec`: a constructor from :mod:`torch_lpmppi` and a tuple of
:class:`ParamSpec` (name, type, range, log scale, default, tuned or fixed). Ranges that depend on
the problem are *capped* by a named bound of a :class:`Context` (``"cutoff_max"`` = 0.95 x Nyquist
of the env's dt, ``"horizon_minus_1"`` = H - 1), so the search space is data and there is no code
branch per method.

>>> ctx = Context(dt=0.05, horizon=15)
>>> [round(b, 6) for b in METHODS["LP-MPPI"].param("cutoff_hz").bounds(ctx)]
[0.1, 9.5]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import torch_lpmppi as lp

__all__ = ["ParamSpec", "MethodSpec", "Context", "METHODS", "METHOD_NAMES", "build_controller",
           "resolve_params", "search_space", "adapt_params", "suggest_params"]


@dataclass(frozen=True)
class Context:
    """What a parameter range may depend on.

    Attributes
    ----------
    dt : float
        Control period of the environment in seconds (Nyquist = 1 / (2 dt)).
    horizon : int
        Planning horizon H.
    """

    dt: float
    horizon: int

    def cap(self, name: str) -> float:
        """The value of a named upper bound."""
        caps = {
            "cutoff_max": 0.95 * 0.5 / self.dt,  # strictly below Nyquist
            "horizon_minus_1": float(self.horizon - 1),
        }
        if name not in caps:
            raise ValueError(f"unknown cap {name!r}; known: {sorted(caps)}")
        return caps[name]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a method.

    Attributes
    ----------
    name : str
        Keyword of the constructor (``sigma``, ``cutoff_hz``, ...).
    kind : {"float", "int"}
    low, high : float
        Nominal range; ``high`` is lowered to ``Context.cap(cap)`` when ``cap`` is set.
    log : bool
        Search on a log scale.
    default : float
        Value used when the parameter is not given (clipped into the resolved range).
    tuned : bool
        Searched by the tuner by default; ``False`` means fixed at ``default`` unless a study
        asks to tune it (temperature).
    cap : str, optional
        Name of a context bound that caps ``high``.
    """

    name: str
    kind: str
    low: float
    high: float
    log: bool = False
    default: float = 1.0
    tuned: bool = True
    cap: str | None = None

    def bounds(self, ctx: Context, low: float | None = None, high: float | None = None) -> tuple[float, float]:
        """Resolved ``(low, high)`` for ``ctx``; ``low``/``high`` override the nominal range."""
        lo = self.low if low is None else float(low)
        hi = self.high if high is None else float(high)
        if self.cap is not None:
            cap = ctx.cap(self.cap)
            if high is not None and hi > cap:
                raise ValueError(
                    f"{self.name} upper bound {hi:g} exceeds its limit {cap:g} ({self.cap}) for dt={ctx.dt:g}, H={ctx.horizon}"
                )
            hi = min(hi, cap)
        if self.kind == "int":
            lo, hi = float(math.ceil(lo)), float(math.floor(hi))
        if not lo <= hi:
            raise ValueError(
                f"{self.name} has an empty range [{lo:g}, {hi:g}] for dt={ctx.dt:g}, horizon={ctx.horizon}"
            )
        return lo, hi

    def check(self, value: Any, ctx: Context) -> float | int:
        """Return ``value`` cast to the parameter's type; ValueError outside the resolved range."""
        lo, hi = self.bounds(ctx)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name} must be a number, got {value!r}") from None
        if self.kind == "int" and not v.is_integer():
            raise ValueError(f"{self.name} must be an integer, got {value!r}")
        if not (math.isfinite(v) and lo <= v <= hi):
            extra = f" (0.95 x Nyquist = {ctx.cap('cutoff_max'):g} Hz for dt={ctx.dt:g})" if self.cap == "cutoff_max" else ""
            raise ValueError(f"{self.name} must lie in [{lo:g}, {hi:g}]{extra}, got {value!r}")
        return int(v) if self.kind == "int" else v

    def clip(self, value: float, ctx: Context) -> float | int:
        """``value`` clipped into the resolved range (for reusing tuned values at another H)."""
        lo, hi = self.bounds(ctx)
        v = min(max(float(value), lo), hi)
        return int(round(v)) if self.kind == "int" else v


@dataclass(frozen=True)
class MethodSpec:
    """A planner: its constructor and its parameters.

    Attributes
    ----------
    name : str
    factory : callable
        ``factory(dynamics, running_cost, **params, **controller_kwargs) -> lp.MPPI``.
    params : tuple of ParamSpec
    needs_dt : bool
        Pass ``dt=`` (the env's control period) to the factory.
    rename : mapping
        Parameter name -> factory keyword, when they differ.
    description : str
    """

    name: str
    factory: Callable[..., lp.MPPI]
    params: tuple[ParamSpec, ...]
    needs_dt: bool = True
    rename: Mapping[str, str] = field(default_factory=dict)
    description: str = ""

    def param(self, name: str) -> ParamSpec:
        for p in self.params:
            if p.name == name:
                return p
        raise ValueError(f"{self.name} has no parameter {name!r}; known: {[p.name for p in self.params]}")


def _mppi(dynamics=None, running_cost=None, *, sigma, dt=None, **kw):
    return lp.MPPI(dynamics, running_cost, sampler=lp.White(sigma, dt=1.0 if dt is None else dt), **kw)


def _smppi(dynamics=None, running_cost=None, *, sigma, smoothness_weight, dt, dv_max=1e9, **kw):
    # dv_max: lp.SMPPI's default (None -> inf) is rejected by its own check, so "unbounded" is
    # passed as a large finite bound on the control derivative.
    return lp.SMPPI(dynamics, running_cost, dt=dt, smoothness_weight=smoothness_weight, dv_max=dv_max,
                    sampler=lp.White(sigma, dt=dt), **kw)


_SIGMA = ParamSpec("sigma", "float", 0.1, 20.0, log=True, default=1.0)
_TEMPERATURE = ParamSpec("temperature", "float", 1e-3, 10.0, log=True, default=1e-2, tuned=False)

METHODS: dict[str, MethodSpec] = {
    m.name: m
    for m in (
        MethodSpec("MPPI", _mppi, (_SIGMA, _TEMPERATURE), description="white Gaussian perturbations"),
        MethodSpec(
            "LP-MPPI", lp.LPMPPI,
            (_SIGMA,
             ParamSpec("cutoff_hz", "float", 0.1, 10.0, log=True, default=3.0, cap="cutoff_max"),
             ParamSpec("order", "int", 1, 10, default=2),
             _TEMPERATURE),
            description="Butterworth low-pass filtered perturbations",
        ),
        MethodSpec(
            "ColoredMPPI", lp.ColoredMPPI,
            (_SIGMA, ParamSpec("beta", "float", 0.1, 10.0, default=1.0), _TEMPERATURE),
            description="colored 1/f^beta perturbations",
        ),
        MethodSpec(
            "SMPPI", _smppi,
            (ParamSpec("sigma", "float", 0.1, 20.0, log=True, default=1.0),  # of the control derivative
             ParamSpec("smoothness_weight", "float", 1e-3, 10.0, log=True, default=1.0),
             _TEMPERATURE),
            description="perturbed control derivative (input lifting) + smoothness cost; sigma is the derivative's",
        ),
        MethodSpec(
            "SCP-MPPI", lp.SCPMPPI,
            (_SIGMA, ParamSpec("num_knots", "int", 4, 1000, default=4, cap="horizon_minus_1"), _TEMPERATURE),
            description="perturbations through cubic-spline knots",
        ),
    )
}
METHOD_NAMES: tuple[str, ...] = tuple(METHODS)


def get_method(method: str) -> MethodSpec:
    """The :class:`MethodSpec` named ``method``; ValueError naming the known ones otherwise."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {list(METHODS)}")
    return METHODS[method]


def resolve_params(method: str, params: Mapping[str, Any] | None, ctx: Context) -> dict[str, float | int]:
    """Every parameter of ``method``: given values checked against their ranges, defaults otherwise.

    Raises ValueError for an unknown method or parameter name or a value outside its range.
    """
    spec = get_method(method)
    params = dict(params or {})
    unknown = set(params) - {p.name for p in spec.params}
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)} for {method}; known: {[p.name for p in spec.params]}")
    out = {}
    for p in spec.params:
        out[p.name] = p.check(params[p.name], ctx) if p.name in params else p.clip(p.default, ctx)
    return out


def adapt_params(method: str, params: Mapping[str, Any], ctx: Context) -> dict[str, float | int]:
    """Like :func:`resolve_params` but clips out-of-range values into the range for ``ctx``.

    Used to evaluate parameters tuned at one horizon at another (SCP-MPPI knots <= H - 1).
    """
    spec = get_method(method)
    out = resolve_params(method, {}, ctx)
    for p in spec.params:
        if p.name in params:
            out[p.name] = p.clip(params[p.name], ctx)
    return out


def search_space(method: str, ctx: Context, *, tune_temperature: bool = False,
                 overrides: Mapping[str, tuple[float, float]] | None = None) -> dict[str, tuple[str, float, float, bool]]:
    """The tuned parameters of ``method``: ``{name: (kind, low, high, log)}`` resolved for ``ctx``.

    ``overrides`` replace nominal ranges (``{"cutoff_hz": (0.5, 5.0)}``); a high bound above a
    cap (e.g. cutoff at or above 0.95 x Nyquist) raises ValueError.
    """
    spec = get_method(method)
    overrides = dict(overrides or {})
    unknown = set(overrides) - {p.name for p in spec.params}
    if unknown:
        raise ValueError(f"search-space override for unknown parameter(s) {sorted(unknown)} of {method}")
    space = {}
    for p in spec.params:
        if not (p.tuned or (tune_temperature and p.name == "temperature") or p.name in overrides):
            continue
        lo, hi = overrides.get(p.name, (None, None))
        lo, hi = p.bounds(ctx, lo, hi)
        if p.log and lo <= 0:
            raise ValueError(f"{p.name} is searched on a log scale; its low bound must be > 0, got {lo:g}")
        space[p.name] = (p.kind, lo, hi, p.log)
    return space


def suggest_params(trial, space: Mapping[str, tuple[str, float, float, bool]]) -> dict[str, float | int]:
    """Draw one value per parameter of ``space`` from an Optuna ``trial``."""
    out = {}
    for name, (kind, lo, hi, log) in space.items():
        if kind == "int":
            out[name] = trial.suggest_int(name, int(lo), int(hi), log=log)
        else:
            out[name] = trial.suggest_float(name, lo, hi, log=log)
    return out


def build_controller(method: str, params: Mapping[str, Any] | None = None, *, model=None, dynamics=None,
                     running_cost=None, nu: int, horizon: int, num_samples: int, dt: float, u_min, u_max,
                     batch_size: int = 1, seed: int = 0, **extra) -> lp.MPPI:
    """Build the planner ``method`` with ``params`` (missing ones take their defaults).

    Parameters
    ----------
    method : one of :data:`METHOD_NAMES`
    params : mapping
        Values of the method's :class:`ParamSpec` s, checked against their ranges for
        ``Context(dt, horizon)`` (ValueError outside, e.g. a cutoff at or above 0.95 x Nyquist).
    model : trajectory model (``rollout(state, U: (B, N, H, nu)) -> (B, N)``), or
    dynamics, running_cost : step form ``f(x: (M, nx), u: (M, nu))``, ``c(x, u) -> (M,)``.
    nu, horizon, num_samples, dt, u_min, u_max, batch_size, seed
        As in :class:`torch_lpmppi.MPPI`; ``dt`` is the env's control period.
    **extra
        Further :class:`torch_lpmppi.MPPI` keywords (``terminal_cost``, ``iterations``, ...).
    """
    spec = get_method(method)
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    ctx = Context(float(dt), int(horizon))
    values = resolve_params(method, params, ctx)
    kw = {spec.rename.get(k, k): v for k, v in values.items()}
    if spec.needs_dt:
        kw["dt"] = float(dt)
    if model is not None:
        kw["model"] = model
    return spec.factory(dynamics, running_cost, nu=nu, horizon=horizon, num_samples=num_samples,
                        u_min=u_min, u_max=u_max, batch_size=batch_size, seed=seed, **kw, **extra)
