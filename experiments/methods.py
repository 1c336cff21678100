"""The compared planners and their tunable parameters, as data.

Each method is a :class:`MethodSpec`: a planner class and a sampler class of :mod:`torch_lpmppi`
and a tuple of :class:`ParamSpec` (name, type, range, log scale, default, tuned or fixed); the
library's own defaults apply to everything else. Ranges that depend on
the problem are *capped* by a named bound of a :class:`Context` (``"cutoff_max"`` = 0.95 x Nyquist
of the env's dt, ``"horizon_minus_1"`` = H - 1), so the search space is data and there is no code
branch per method.

A parameter marked ``per_control`` (the perturbation scale ``sigma``) may also be given as one
value per control dimension (``sigma=[0.1, 2.0]`` for a car's [steer, accel]); a search-space
override that is a list of ``[low, high]`` pairs, one per control, tunes it per dimension as
``sigma[0], sigma[1], ...`` (see :func:`search_space` and :func:`unflatten_params`).

A study that needs a planner setting other than the library's default (a ``shift_fill``, a
sampler's draw option) records it in its config (``planner_settings``, :func:`check_settings`),
so its results replay from its ``config.json`` whatever the library's defaults become; results
recorded before that field existed ran with :data:`LEGACY_SETTINGS`.

>>> ctx = Context(dt=0.05, horizon=15)
>>> [round(b, 6) for b in METHODS["LP-MPPI"].param("cutoff_hz").bounds(ctx)]
[0.1, 9.5]
"""

from __future__ import annotations

import inspect
import json
import math
from dataclasses import dataclass
from typing import Any, Mapping

import torch_lpmppi as lp

__all__ = [
    "ParamSpec",
    "MethodSpec",
    "Context",
    "METHODS",
    "METHOD_NAMES",
    "DIAL_METHOD_NAMES",
    "build_controller",
    "get_method",
    "resolve_params",
    "search_space",
    "adapt_params",
    "unflatten_params",
    "normalize_range",
    "LEGACY_SETTINGS",
    "legacy_settings",
    "check_settings",
    "settings_identity",
]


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

    def bounds(
        self, ctx: Context, low: float | None = None, high: float | None = None
    ) -> tuple[float, float]:
        """Resolved search range ``(low, high)`` for ``ctx``; ``low``/``high`` override the nominal
        range (ValueError outside the valid range)."""
        lo = self.low if low is None else float(low)
        hi = self.high if high is None else float(high)
        if self.valid is not None and (low is not None or high is not None):
            vlo, vhi = self.valid
            if not (vlo <= lo and hi <= vhi):
                raise ValueError(
                    f"{self.name} search range [{lo:g}, {hi:g}] must lie in its valid range "
                    f"[{vlo:g}, {vhi:g}]"
                )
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
                    f"{self.name} upper bound {hi:g} exceeds its limit {cap:g} ({self.cap}) "
                    f"for dt={ctx.dt:g}, H={ctx.horizon}"
                )
            hi = min(hi, cap)
        if self.kind == "int":
            lo, hi = float(math.ceil(lo)), float(math.floor(hi))
        if not lo <= hi:
            raise ValueError(
                f"{self.name} has an empty range [{lo:g}, {hi:g}] for dt={ctx.dt:g}, "
                f"horizon={ctx.horizon}"
            )
        return lo, hi

    def _elementwise(self, value: Any, fn):
        """``fn`` applied to each entry of a per-control sequence, or to the scalar ``value``."""
        if _is_sequence(value):
            if not self.per_control:
                raise ValueError(f"{self.name} must be a single number, got {value!r}")
            if len(value) == 0:
                raise ValueError(
                    f"{self.name} must have one value per control dimension, got an empty {value!r}"
                )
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
            extra = (
                f" (0.95 x Nyquist = {ctx.cap('cutoff_max'):g} Hz for dt={ctx.dt:g})"
                if self.cap == "cutoff_max"
                else ""
            )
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
            raise ValueError(
                f"range of {name} must be [low, high] or a list of [low, high] per control, "
                f"got {rng!r}"
            )
        lo, hi = float(r[0]), float(r[1])
        if not lo <= hi:
            raise ValueError(f"range of {name} must have low <= high, got {list(r)!r}")
        return lo, hi

    if _is_sequence(rng) and len(rng) > 0 and all(_is_sequence(r) for r in rng):
        return [pair(r) for r in rng]
    return pair(rng)


#: The planner settings of every study recorded before ``config.json`` held ``planner_settings``
#: (until 2026-12-21): the MPPI family filled the receding horizon's new last step by repeating the
#: last control (``shift_fill="repeat"``, the library's default when those results were computed;
#: it now defaults to ``"zero"``); Dial-MPC and its variants used the library's defaults. A
#: recorded config without the field replays with these (:func:`legacy_settings`).
LEGACY_SETTINGS: dict[str, dict[str, Any]] = {
    m: {"shift_fill": "repeat"} for m in ("MPPI", "LP-MPPI", "ColoredMPPI", "SMPPI", "SCP-MPPI")
}


@dataclass(frozen=True)
class MethodSpec:
    """A planner: the library classes that build it and its parameters.

    Attributes
    ----------
    name : str
        Registry name (``"LP-MPPI"``).
    planner : type
        The controller class (:class:`torch_lpmppi.MPPI`, :class:`~torch_lpmppi.SMPPI`,
        :class:`~torch_lpmppi.DialMPC`).
    sampler : type
        The perturbation family (:class:`torch_lpmppi.LowPass`, ...), built with the parameters
        its constructor takes (and ``dt``) and passed as ``sampler=``; every other parameter
        (``temperature``, ``smoothness_weight``) goes to ``planner``.
    params : tuple of ParamSpec
        The parameters, named as the constructors' keywords.
    """

    name: str
    planner: type
    sampler: type
    params: tuple[ParamSpec, ...]

    def param(self, name: str) -> ParamSpec:
        """The :class:`ParamSpec` called ``name`` (ValueError naming the known ones)."""
        for p in self.params:
            if p.name == name:
                return p
        raise ValueError(
            f"{self.name} has no parameter {name!r}; known: {[p.name for p in self.params]}"
        )

    def sampler_keywords(self) -> set[str]:
        """Keywords of :attr:`sampler`'s constructor."""
        return set(inspect.signature(self.sampler).parameters)

    def planner_keywords(self) -> set[str]:
        """Keywords of :attr:`planner`'s constructor and of the :class:`torch_lpmppi.MPPI` it
        extends."""
        names: set[str] = set()
        for cls in self.planner.__mro__:
            if isinstance(cls, type) and issubclass(cls, lp.MPPI):
                names |= {
                    k
                    for k, p in inspect.signature(cls.__init__).parameters.items()
                    if p.kind is not p.VAR_KEYWORD and k != "self"
                }
        return names


# sigma is in the units of the control (its derivative's per second for SMPPI): searched in
# [0.1, 20] by default, any value in [1e-6, 1e6] accepted (a study with other units passes its
# own search range, e.g. the racing car's steering in rad and acceleration in m/s^2).
_SIGMA = ParamSpec(
    "sigma", "float", 0.1, 20.0, log=True, default=1.0, per_control=True, valid=(1e-6, 1e6)
)
_TEMPERATURE = ParamSpec("temperature", "float", 1e-3, 10.0, log=True, default=1e-2, tuned=False)

METHODS: dict[str, MethodSpec] = {
    m.name: m
    for m in (
        MethodSpec("MPPI", lp.MPPI, lp.White, (_SIGMA, _TEMPERATURE)),
        MethodSpec(
            "LP-MPPI",
            lp.MPPI,
            lp.LowPass,
            (
                _SIGMA,
                ParamSpec("cutoff_hz", "float", 0.1, 10.0, log=True, default=3.0, cap="cutoff_max"),
                ParamSpec("order", "int", 1, 10, default=2),
                _TEMPERATURE,
            ),
        ),
        MethodSpec(
            "ColoredMPPI",
            lp.MPPI,
            lp.Colored,
            (_SIGMA, ParamSpec("beta", "float", 0.1, 10.0, default=1.0), _TEMPERATURE),
        ),
        MethodSpec(
            "SMPPI",
            lp.SMPPI,
            lp.White,
            (
                _SIGMA,  # of the control derivative, per second
                ParamSpec("smoothness_weight", "float", 1e-3, 10.0, log=True, default=1.0),
                _TEMPERATURE,
            ),
        ),
        MethodSpec(
            "SCP-MPPI",
            lp.MPPI,
            lp.Spline,
            (
                _SIGMA,
                ParamSpec("num_knots", "int", 4, 1000, default=4, cap="horizon_minus_1"),
                _TEMPERATURE,
            ),
        ),
    )
}
#: The MPPI family of the gym, smoothness and overhead studies.
METHOD_NAMES: tuple[str, ...] = tuple(METHODS)

# Dial-MPC's noise is in action units of [-1, 1] (the public code's scale 1); temperature in units
# of the costs' standard deviation (0.05, the paper's). The annealing (iterations, factors) is
# passed by the study as controller keywords. Dial-MPC's own sampler: quadratic splines through
# num_nodes nodes (lp.NodeSpline's default degree 2).
_DIAL_SIGMA = ParamSpec("sigma", "float", 0.1, 3.0, log=True, default=1.0, valid=(1e-6, 1e6))
_DIAL_TEMPERATURE = ParamSpec(
    "temperature", "float", 1e-3, 10.0, log=True, default=0.05, tuned=False
)
for _m in (
    MethodSpec(
        "Dial-MPC",
        lp.DialMPC,
        lp.NodeSpline,
        (
            _DIAL_SIGMA,
            ParamSpec("num_nodes", "int", 3, 9, default=5, cap="horizon_minus_1"),
            _DIAL_TEMPERATURE,
        ),
    ),
    MethodSpec(
        "Colored Dial-MPC",
        lp.DialMPC,
        lp.Colored,
        (_DIAL_SIGMA, ParamSpec("beta", "float", 0.0, 4.0, default=1.0), _DIAL_TEMPERATURE),
    ),
    MethodSpec(
        "LP-Dial-MPC",
        lp.DialMPC,
        lp.LowPass,
        (
            ParamSpec(
                "sigma", "float", 0.1, 3.0, log=True, default=1.0, tuned=False, valid=(1e-6, 1e6)
            ),
            ParamSpec(
                "cutoff_hz",
                "float",
                0.1,
                10.0,
                log=True,
                default=3.0,
                cap="cutoff_max",
                tuned=False,
            ),
            ParamSpec("order", "int", 1, 10, default=2, tuned=False),
            _DIAL_TEMPERATURE,
        ),
    ),
):
    METHODS[_m.name] = _m
del _m
#: Dial-MPC and its variants (the quadruped study; :class:`torch_lpmppi.DialMPC`).
DIAL_METHOD_NAMES: tuple[str, ...] = ("Dial-MPC", "Colored Dial-MPC", "LP-Dial-MPC")

#: Keywords a study sets itself, never through ``planner_settings``.
_STUDY_KEYWORDS = frozenset(
    {
        "dynamics",
        "running_cost",
        "model",
        "terminal_cost",
        "nu",
        "horizon",
        "num_samples",
        "sampler",
        "u_min",
        "u_max",
        "batch_size",
        "seed",
        "generator",
        "dt",
        "dtype",
        "device",
    }
)


def legacy_settings(methods) -> dict[str, dict[str, Any]]:
    """The :data:`LEGACY_SETTINGS` of ``methods``: what a study recorded without
    ``planner_settings`` ran with."""
    return {m: dict(LEGACY_SETTINGS[m]) for m in methods if m in LEGACY_SETTINGS}


def check_settings(settings: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Planner settings ``{method: {keyword: value, "sampler": {keyword: value}}}`` checked against
    the constructors' keywords (ValueError naming the method, the keyword and the allowed ones).

    A method's top-level keywords go to its planner class (``shift_fill``, ``include_nominal``,
    ...), those under ``"sampler"`` to its sampler class (``init``, ``truncate``, ...); neither may
    name a tuned parameter (``sigma``, ...) or what a study sets itself (``horizon``, ``dt``, ...).

    >>> check_settings({"LP-MPPI": {"shift_fill": "repeat", "sampler": {"truncate": True}}})
    {'LP-MPPI': {'shift_fill': 'repeat', 'sampler': {'truncate': True}}}
    """
    if not isinstance(settings, Mapping):
        raise ValueError(
            f"planner_settings must be a mapping {{method: {{keyword: value}}}}, got {settings!r}"
        )
    out = {}
    for method, kw in settings.items():
        spec = get_method(method)
        if not isinstance(kw, Mapping):
            raise ValueError(
                f"planner_settings[{method!r}] must be a mapping {{keyword: value}}, got {kw!r}"
            )
        params = {p.name for p in spec.params}
        sampler = kw.get("sampler", {})
        if not isinstance(sampler, Mapping):
            raise ValueError(
                f"planner_settings[{method!r}]['sampler'] must be a mapping "
                f"{{keyword: value}}, got {sampler!r}"
            )
        planner_ok = spec.planner_keywords() - params - _STUDY_KEYWORDS
        sampler_ok = spec.sampler_keywords() - params - _STUDY_KEYWORDS
        for where, given, allowed in (
            (spec.planner.__name__, set(kw) - {"sampler"}, planner_ok),
            (spec.sampler.__name__, set(sampler), sampler_ok),
        ):
            bad = sorted(given - allowed)
            if bad:
                raise ValueError(
                    f"planner_settings[{method!r}]: {bad} are no settings of {where}; "
                    f"allowed: {sorted(allowed)}"
                )
        out[method] = json.loads(json.dumps(dict(kw)))
    return out


def settings_identity(settings: Mapping[str, Any], method: str) -> dict[str, Any]:
    """What ``method``'s planner settings add to the identity (name) of a study: nothing when they
    are its :data:`LEGACY_SETTINGS` (the names of studies from before settings were recorded stay
    what they were), else ``{"planner_settings": settings of method}``."""
    mine = dict(settings.get(method, {}))
    return {} if mine == LEGACY_SETTINGS.get(method, {}) else {"planner_settings": mine}


def get_method(method: str) -> MethodSpec:
    """The :class:`MethodSpec` named ``method``; ValueError naming the known ones otherwise."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {list(METHODS)}")
    return METHODS[method]


def resolve_params(
    method: str, params: Mapping[str, Any] | None, ctx: Context
) -> dict[str, float | int]:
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
        raise ValueError(
            f"unknown parameter(s) {sorted(unknown)} for {method}; "
            f"known: {[p.name for p in spec.params]}"
        )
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


def search_space(
    method: str,
    ctx: Context,
    *,
    tune_temperature: bool = False,
    overrides: Mapping[str, Any] | None = None,
) -> dict:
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
        raise ValueError(
            f"search-space override for unknown parameter(s) {sorted(unknown)} of {method}"
        )
    space = {}
    for p in spec.params:
        if not (p.tuned or (tune_temperature and p.name == "temperature") or p.name in overrides):
            continue
        rng = overrides.get(p.name, (None, None))
        if isinstance(rng, list):
            if not p.per_control:
                raise ValueError(
                    f"{p.name} of {method} is a single number; its override must be one "
                    f"[low, high], got {rng}"
                )
            entries = [(f"{p.name}[{i}]", r) for i, r in enumerate(rng)]
        else:
            entries = [(p.name, rng)]
        for name, (lo, hi) in entries:
            lo, hi = p.bounds(ctx, lo, hi)
            if p.log and lo <= 0:
                raise ValueError(
                    f"{name} is searched on a log scale; its low bound must be > 0, got {lo:g}"
                )
            space[name] = (
                IntDistribution(int(lo), int(hi), log=p.log)
                if p.kind == "int"
                else FloatDistribution(lo, hi, log=p.log)
            )
    return space


def unflatten_params(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Group per-control entries ``name[i]`` of a search-space draw into lists
    ``name: [v0, v1, ...]``.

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
            raise ValueError(
                f"per-control entries of {name!r} must be indexed 0..{len(entries) - 1}, "
                f"got {sorted(entries)}"
            )
        out[name] = [entries[i] for i in range(len(entries))]
    return out


def build_controller(
    method: str,
    params: Mapping[str, Any] | None = None,
    *,
    model=None,
    dynamics=None,
    running_cost=None,
    nu: int,
    horizon: int,
    num_samples: int,
    dt: float,
    u_min,
    u_max,
    batch_size: int = 1,
    seed: int = 0,
    settings: Mapping[str, Any] | None = None,
    **extra,
) -> lp.MPPI:
    """Build the planner ``method`` with ``params`` (missing ones take their defaults).

    ``MethodSpec.planner(..., sampler=MethodSpec.sampler(<its params>, dt=dt,
    **settings["sampler"]), <other params>, **settings, **extra)``: the library's constructors,
    with the library's defaults for everything not given.

    Parameters
    ----------
    method : a key of :data:`METHODS`
    params : mapping
        Values of the method's :class:`ParamSpec` s, checked against their ranges for
        ``Context(dt, horizon)`` (ValueError outside, e.g. a cutoff at or above 0.95 x Nyquist).
    model : trajectory model (``rollout(state, U: (B, N, H, nu)) -> (B, N)``), or
    dynamics, running_cost : step form ``f(x: (M, nx), u: (M, nu))``, ``c(x, u) -> (M,)``.
    nu, horizon, num_samples, dt, u_min, u_max, batch_size, seed
        As in :class:`torch_lpmppi.MPPI`; ``dt`` is the env's control period.
    settings : mapping, optional
        This method's planner settings that differ from the library's defaults (a study's
        ``planner_settings[method]``, see :func:`check_settings`): planner keywords, and sampler
        keywords under ``"sampler"``.
    **extra
        Further planner keywords the caller sets (``terminal_cost``, ``iterations``, ...); a
        keyword both here and in ``settings`` is a ValueError.
    """
    spec = get_method(method)
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    settings = dict(check_settings({method: settings or {}})[method])
    sampler_settings = settings.pop("sampler", {})
    both = sorted(set(settings) & set(extra))
    if both:
        raise ValueError(f"{both} given both as planner settings of {method} and by the caller")
    kw = resolve_params(method, params, Context(float(dt), int(horizon)))
    takes = spec.sampler_keywords()
    sampler = spec.sampler(
        **{k: v for k, v in kw.items() if k in takes}, dt=float(dt), **sampler_settings
    )
    planner_kw = {k: v for k, v in kw.items() if k not in takes}
    if "dt" in spec.planner_keywords():
        planner_kw["dt"] = float(dt)  # SMPPI integrates its lifted input with it
    if model is not None:
        planner_kw["model"] = model
    return spec.planner(
        dynamics,
        running_cost,
        sampler=sampler,
        nu=nu,
        horizon=horizon,
        num_samples=num_samples,
        u_min=u_min,
        u_max=u_max,
        batch_size=batch_size,
        seed=seed,
        **planner_kw,
        **settings,
        **extra,
    )
