"""The compared planners and their tunable parameters, as data.

Each method is a :class:`MethodSpec`: a constructor from :mod:`torch_lpmppi` and a tuple of
:class:`ParamSpec` (name, type, range, log scale, default, tuned or fixed). Ranges that depend on
the problem are *capped* by a named bound of a :class:`Context` (``"cutoff_max"`` = 0.95 x Nyquist
of the env's dt, ``"horizon_minus_1"`` = H - 1), so the search space is data and there is no code
branch per method.

A parameter marked ``per_control`` (the perturbation scale ``sigma``) may also be given as one
value per control dimension (``sigma=[0.1, 2.0]`` for a car's [steer, accel]); a search-space
override that is a list of ``[low, high]`` pairs, one per control, tunes it per dimension as
``sigma[0], sigma[1], ...`` (see :func:`search_space` and :func:`unflatten_params`).

>>> ctx = Context(dt=0.05, horizon=15)
>>> [round(b, 6) for b in METHODS["LP-MPPI"].param("cutoff_hz").bounds(ctx)]
[0.1, 9.5]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import torch_lpmppi as lp

__all__ = ["ParamSpec", "MethodSpec", "Context", "METHODS", "METHOD_NAMES", "DIAL_METHOD_NAMES", "build_controller", "get_method",
           "resolve_params", "search_space", "adapt_params", "unflatten_params", "normalize_range"]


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
    per_control : bool
        The value may be a sequence, one entry per control dimension, each checked against the
        range (returned as a list).
    valid : (low, high), optional
        Range a *given* value (and a search-range override) must lie in, when wider than the
        nominal search range: a perturbation scale's useful values depend on the units of the
        controls (a car's acceleration in m/s^2 vs. a MuJoCo torque in [-1, 1]). ``None``: the
        nominal range. ``cap`` applies to it too.
    """

    name: str
    kind: str
    low: float
    high: float
    log: bool = False
    default: float = 1.0
    tuned: bool = True
    cap: str | None = None
    per_control: bool = False
    valid: tuple[float, float] | None = None

    def bounds(self, ctx: Context, low: float | None = None, high: float | None = None) -> tuple[float, float]:
        """Resolved search range ``(low, high)`` for ``ctx``; ``low``/``high`` override the nominal
        range (ValueError outside the valid range)."""
        lo = self.low if low is None else float(low)
        hi = self.high if high is None else float(high)
        if self.valid is not None and (low is not None or high is not None):
            vlo, vhi = self.valid
            if not (vlo <= lo and hi <= vhi):
                raise ValueError(f"{self.name} search range [{lo:g}, {hi:g}] must lie in its valid range [{vlo:g}, {vhi:g}]")
        return self._resolve(lo, hi, ctx, user_high=high is not None)

    def valid_bounds(self, ctx: Context) -> tuple[float, float]:
        """Range a given value must lie in for ``ctx`` (``valid`` or the nominal range, capped)."""
        if self.valid is None:
            return self.bounds(ctx)
        return self._resolve(float(self.valid[0]), float(self.valid[1]), ctx, user_high=False)

    def _resolve(self, lo: float, hi: float, ctx: Context, user_high: bool) -> tuple[float, float]:
        if self.cap is not None:
            cap = ctx.cap(self.cap)
            if user_high and hi > cap:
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

    def _elementwise(self, value: Any, fn):
        """``fn`` applied to each entry of a per-control sequence, or to the scalar ``value``."""
        if _is_sequence(value):
            if not self.per_control:
                raise ValueError(f"{self.name} must be a single number, got {value!r}")
            if len(value) == 0:
                raise ValueError(f"{self.name} must have one value per control dimension, got an empty {value!r}")
            return [fn(v) for v in value]
        return fn(value)

    def check(self, value: Any, ctx: Context) -> float | int | list:
        """Return ``value`` cast to the parameter's type; ValueError outside the resolved range.

        A ``per_control`` parameter also accepts a sequence ``(nu,)``, checked entry by entry.
        """
        return self._elementwise(value, lambda v: self._check_one(v, ctx))

    def _check_one(self, value: Any, ctx: Context) -> float | int:
        lo, hi = self.valid_bounds(ctx)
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

    def clip(self, value: Any, ctx: Context) -> float | int | list:
        """``value`` clipped into the valid range for ``ctx`` (for reusing tuned values at another
        H); entry by entry for a per-control sequence."""
        lo, hi = self.valid_bounds(ctx)

        def one(x):
            v = min(max(float(x), lo), hi)
            return int(round(v)) if self.kind == "int" else v

        return self._elementwise(value, one)


def _is_sequence(value: Any) -> bool:
    """A list/tuple/array of values (not a string, not a 0-d array)."""
    if isinstance(value, (str, bytes)):
        return False
    if hasattr(value, "ndim"):  # numpy / torch
        return value.ndim > 0
    return isinstance(value, (list, tuple))


def normalize_range(name: str, rng: Any) -> tuple | list:
    """A search-space override as data: ``(low, high)`` or, per control, ``[(low, high), ...]``.

    ValueError naming ``name`` unless every pair has two numbers with ``low <= high``.
    """

    def pair(r):
        if not _is_sequence(r) or len(r) != 2 or any(_is_sequence(v) for v in r):
            raise ValueError(f"range of {name} must be [low, high] or a list of [low, high] per control, got {rng!r}")
        lo, hi = float(r[0]), float(r[1])
        if not lo <= hi:
            raise ValueError(f"range of {name} must have low <= high, got {list(r)!r}")
        return lo, hi

    if _is_sequence(rng) and len(rng) > 0 and all(_is_sequence(r) for r in rng):
        return [pair(r) for r in rng]
    return pair(rng)


#: ``shift_fill`` of the MPPI family's planners in every study: "repeat", the library default when
#: the committed results in ``docs/results`` were computed, so they reproduce. (The library now
#: defaults to "zero" for MPPI, which only differs on unbounded problems; every study here is
#: bounded.) Dial-MPC and its variants keep their own "zero" (:attr:`MethodSpec.shift_fill`).
STUDY_SHIFT_FILL = "repeat"


@dataclass(frozen=True)
class MethodSpec:
    """A planner: its constructor and its parameters.

    Attributes
    ----------
    name : str
        Registry name (``"LP-MPPI"``).
    factory : callable
        ``factory(dynamics, running_cost, *, dt, **params, **controller_kwargs) -> lp.MPPI``;
        ``dt`` is the task's planner step.
    params : tuple of ParamSpec
        The parameters, named as the factory's keywords.
    shift_fill : {"repeat", "zero"}
        What :func:`build_controller` fills the receding horizon's last step with, unless the
        caller passes ``shift_fill``: :data:`STUDY_SHIFT_FILL` for the MPPI family; "zero" for
        Dial-MPC and its variants, as Dial-MPC's public code (``shift``: roll the controls, set
        the last to zeros) and :class:`torch_lpmppi.DialMPC`'s default.
    """

    name: str
    factory: Callable[..., lp.MPPI]
    params: tuple[ParamSpec, ...]
    shift_fill: str = STUDY_SHIFT_FILL

    def __post_init__(self):
        if self.shift_fill not in ("repeat", "zero"):
            raise ValueError(f"shift_fill of {self.name!r} must be 'repeat' or 'zero', got {self.shift_fill!r}")

    def param(self, name: str) -> ParamSpec:
        """The :class:`ParamSpec` called ``name`` (ValueError naming the known ones)."""
        for p in self.params:
            if p.name == name:
                return p
        raise ValueError(f"{self.name} has no parameter {name!r}; known: {[p.name for p in self.params]}")


def _mppi(dynamics=None, running_cost=None, *, sigma, dt, **kw):
    return lp.MPPI(dynamics, running_cost, sampler=lp.White(sigma, dt=dt), **kw)


def _smppi(dynamics=None, running_cost=None, *, sigma, smoothness_weight, dt, dv_max=1e9, **kw):
    # dv_max: lp.SMPPI's default (None -> inf) is rejected by its own check, so "unbounded" is
    # passed as a large finite bound on the control derivative.
    return lp.SMPPI(dynamics, running_cost, dt=dt, smoothness_weight=smoothness_weight, dv_max=dv_max,
                    sampler=lp.White(sigma, dt=dt), **kw)


# sigma is in the units of the control (its derivative's per second for SMPPI): searched in
# [0.1, 20] by default, any value in [1e-6, 1e6] accepted (a study with other units passes its
# own search range, e.g. the racing car's steering in rad and acceleration in m/s^2).
_SIGMA = ParamSpec("sigma", "float", 0.1, 20.0, log=True, default=1.0, per_control=True, valid=(1e-6, 1e6))
_TEMPERATURE = ParamSpec("temperature", "float", 1e-3, 10.0, log=True, default=1e-2, tuned=False)

METHODS: dict[str, MethodSpec] = {
    m.name: m
    for m in (
        MethodSpec("MPPI", _mppi, (_SIGMA, _TEMPERATURE)),
        MethodSpec(
            "LP-MPPI", lp.LPMPPI,
            (_SIGMA,
             ParamSpec("cutoff_hz", "float", 0.1, 10.0, log=True, default=3.0, cap="cutoff_max"),
             ParamSpec("order", "int", 1, 10, default=2),
             _TEMPERATURE),
        ),
        MethodSpec(
            "ColoredMPPI", lp.ColoredMPPI,
            (_SIGMA, ParamSpec("beta", "float", 0.1, 10.0, default=1.0), _TEMPERATURE),
        ),
        MethodSpec(
            "SMPPI", _smppi,
            (_SIGMA,  # of the control derivative, per second
             ParamSpec("smoothness_weight", "float", 1e-3, 10.0, log=True, default=1.0),
             _TEMPERATURE),
        ),
        MethodSpec(
            "SCP-MPPI", lp.SCPMPPI,
            (_SIGMA, ParamSpec("num_knots", "int", 4, 1000, default=4, cap="horizon_minus_1"), _TEMPERATURE),
        ),
    )
}
#: The MPPI family of the gym, smoothness and overhead studies.
METHOD_NAMES: tuple[str, ...] = tuple(METHODS)


def _dial(dynamics=None, running_cost=None, *, sigma, num_nodes, dt, **kw):
    return lp.DialMPC(dynamics, running_cost, sampler=lp.NodeSpline(sigma, num_nodes=num_nodes, degree=2, dt=dt), **kw)


def _lp_dial(dynamics=None, running_cost=None, *, sigma, cutoff_hz, order, dt, **kw):
    return lp.DialMPC(dynamics, running_cost, sampler=lp.LowPass(sigma, cutoff_hz, order, dt), **kw)


def _colored_dial(dynamics=None, running_cost=None, *, sigma, beta, dt, **kw):
    return lp.DialMPC(dynamics, running_cost, sampler=lp.Colored(sigma, beta, dt=dt), **kw)


# Dial-MPC's noise is in action units of [-1, 1] (the public code's scale 1); temperature in units
# of the costs' standard deviation (0.05, the paper's). The annealing (iterations, factors) is
# passed by the study as controller keywords.
_DIAL_SIGMA = ParamSpec("sigma", "float", 0.1, 3.0, log=True, default=1.0, valid=(1e-6, 1e6))
_DIAL_TEMPERATURE = ParamSpec("temperature", "float", 1e-3, 10.0, log=True, default=0.05, tuned=False)
for _m in (
    MethodSpec("Dial-MPC", _dial,
               (_DIAL_SIGMA, ParamSpec("num_nodes", "int", 3, 9, default=5, cap="horizon_minus_1"), _DIAL_TEMPERATURE),
               shift_fill="zero"),
    MethodSpec("Colored Dial-MPC", _colored_dial,
               (_DIAL_SIGMA, ParamSpec("beta", "float", 0.0, 4.0, default=1.0), _DIAL_TEMPERATURE), shift_fill="zero"),
    MethodSpec("LP-Dial-MPC", _lp_dial,
               (ParamSpec("sigma", "float", 0.1, 3.0, log=True, default=1.0, tuned=False, valid=(1e-6, 1e6)),
                ParamSpec("cutoff_hz", "float", 0.1, 10.0, log=True, default=3.0, cap="cutoff_max", tuned=False),
                ParamSpec("order", "int", 1, 10, default=2, tuned=False), _DIAL_TEMPERATURE), shift_fill="zero"),
):
    METHODS[_m.name] = _m
del _m
#: Dial-MPC and its variants (the quadruped study; :class:`torch_lpmppi.DialMPC`).
DIAL_METHOD_NAMES: tuple[str, ...] = ("Dial-MPC", "Colored Dial-MPC", "LP-Dial-MPC")


def get_method(method: str) -> MethodSpec:
    """The :class:`MethodSpec` named ``method``; ValueError naming the known ones otherwise."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {list(METHODS)}")
    return METHODS[method]


def resolve_params(method: str, params: Mapping[str, Any] | None, ctx: Context) -> dict[str, float | int]:
    """Every parameter of ``method``: given values checked against their ranges, defaults otherwise.

    Parameters
    ----------
    method : str
        A key of :data:`METHODS`.
    params : mapping, optional
        ``{name: value}`` (a ``per_control`` parameter may be a list, one value per control).
    ctx : Context
        The task's dt and the horizon the ranges depend on.

    Returns
    -------
    dict
        ``{name: value}`` for every parameter of the method.

    Raises
    ------
    ValueError
        For an unknown method or parameter name or a value outside its range.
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

    Parameters
    ----------
    method : str
    params : mapping
        Tuned values (missing ones take their defaults).
    ctx : Context
        The context to clip into.
    """
    spec = get_method(method)
    out = resolve_params(method, {}, ctx)
    for p in spec.params:
        if p.name in params:
            out[p.name] = p.clip(params[p.name], ctx)
    return out


def search_space(method: str, ctx: Context, *, tune_temperature: bool = False,
                 overrides: Mapping[str, Any] | None = None) -> dict:
    """The tuned parameters of ``method`` as Optuna distributions resolved for ``ctx``:
    ``{name: FloatDistribution | IntDistribution}`` (what the engine passes to
    ``study.ask(fixed_distributions=...)``).

    Parameters
    ----------
    method : str
    ctx : Context
    tune_temperature : bool
        Also search the (normally fixed) temperature.
    overrides : mapping, optional
        ``{name: (low, high)}`` replacing nominal ranges (see Notes).

    Notes
    -----
    ``overrides`` replace nominal ranges (``{"cutoff_hz": (0.5, 5.0)}``); a high bound above a
    cap (e.g. cutoff at or above 0.95 x Nyquist) raises ValueError. For a ``per_control``
    parameter an override may be a list of ranges, one per control dimension
    (``{"sigma": [(0.02, 0.5), (0.5, 8.0)]}``): it is searched as ``sigma[0]``, ``sigma[1]``, ...
    and :func:`unflatten_params` puts the draws back into a list.
    """
    from optuna.distributions import FloatDistribution, IntDistribution

    spec = get_method(method)
    overrides = {k: normalize_range(k, v) for k, v in dict(overrides or {}).items()}
    unknown = set(overrides) - {p.name for p in spec.params}
    if unknown:
        raise ValueError(f"search-space override for unknown parameter(s) {sorted(unknown)} of {method}")
    space = {}
    for p in spec.params:
        if not (p.tuned or (tune_temperature and p.name == "temperature") or p.name in overrides):
            continue
        rng = overrides.get(p.name, (None, None))
        if isinstance(rng, list):
            if not p.per_control:
                raise ValueError(f"{p.name} of {method} is a single number; its override must be one [low, high], got {rng}")
            entries = [(f"{p.name}[{i}]", r) for i, r in enumerate(rng)]
        else:
            entries = [(p.name, rng)]
        for name, (lo, hi) in entries:
            lo, hi = p.bounds(ctx, lo, hi)
            if p.log and lo <= 0:
                raise ValueError(f"{name} is searched on a log scale; its low bound must be > 0, got {lo:g}")
            space[name] = IntDistribution(int(lo), int(hi), log=p.log) if p.kind == "int" else \
                FloatDistribution(lo, hi, log=p.log)
    return space


def unflatten_params(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Group per-control entries ``name[i]`` of a search-space draw into lists ``name: [v0, v1, ...]``.

    >>> unflatten_params({"sigma[1]": 2.0, "sigma[0]": 0.1, "order": 2})
    {'order': 2, 'sigma': [0.1, 2.0]}
    """
    out: dict[str, Any] = {}
    vec: dict[str, dict[int, Any]] = {}
    for key, v in flat.items():
        if key.endswith("]") and "[" in key:
            name, _, idx = key[:-1].partition("[")
            if not idx.isdigit():
                raise ValueError(f"bad per-control parameter name {key!r}; expected name[index]")
            vec.setdefault(name, {})[int(idx)] = v
        else:
            out[key] = v
    for name, entries in vec.items():
        if name in out:
            raise ValueError(f"parameter {name!r} given both as a whole and per control")
        if sorted(entries) != list(range(len(entries))):
            raise ValueError(f"per-control entries of {name!r} must be indexed 0..{len(entries) - 1}, got {sorted(entries)}")
        out[name] = [entries[i] for i in range(len(entries))]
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
        ``shift_fill`` defaults to the method's :attr:`MethodSpec.shift_fill`.
    """
    spec = get_method(method)
    extra.setdefault("shift_fill", spec.shift_fill)
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    ctx = Context(float(dt), int(horizon))
    kw = resolve_params(method, params, ctx)
    kw["dt"] = float(dt)
    if model is not None:
        kw["model"] = model
    return spec.factory(dynamics, running_cost, nu=nu, horizon=horizon, num_samples=num_samples,
                        u_min=u_min, u_max=u_max, batch_size=batch_size, seed=seed, **kw, **extra)
