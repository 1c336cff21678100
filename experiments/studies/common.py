"""What every study config shares: presets, validation helpers, JSON, a stable identity hash."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from typing import Any, ClassVar, Mapping, Sequence

from experiments.envs import get_env
from experiments.methods import METHODS, Context, get_method, normalize_range, resolve_params, search_space

__all__ = ["StudyConfig", "check_int", "check_envs", "check_methods", "identity_hash"]

# Fields that only change how a study runs, not what it computes (excluded from identities).
RUN_ONLY_FIELDS = ("heartbeat_interval", "grace_period", "mujoco_threads")


def check_int(name: str, value: Any, minimum: int) -> int:
    """``int(value)``; ValueError naming ``name`` unless it is an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not float(value).is_integer() or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_ints(name: str, values: Sequence[Any], minimum: int) -> tuple[int, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) or len(values) == 0:
        raise ValueError(f"{name} must be a non-empty list of integers >= {minimum}, got {values!r}")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v).is_integer() or v < minimum:
            raise ValueError(f"{name} must be integers >= {minimum}, got {v!r} in {list(values)!r}")
        out.append(int(v))
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has duplicates: {out}")
    return tuple(out)


def check_envs(envs: Sequence[str]) -> tuple[str, ...]:
    if isinstance(envs, str) or not envs:
        raise ValueError(f"envs must be a non-empty list of env ids, got {envs!r}")
    for e in envs:
        get_env(e)
    return tuple(envs)


def check_methods(methods: Sequence[str]) -> tuple[str, ...]:
    if isinstance(methods, str) or not methods:
        raise ValueError(f"methods must be a non-empty list of {list(METHODS)}, got {methods!r}")
    for m in methods:
        get_method(m)
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods has duplicates: {list(methods)}")
    return tuple(methods)


def check_fixed_params(fixed: Mapping[str, Mapping[str, Any]], envs: Sequence[str], horizons: Sequence[int]) -> dict:
    """Every ``{method: {param: value}}`` must lie in its range for each env's dt and horizon."""
    if not isinstance(fixed, Mapping):
        raise ValueError(f"fixed_params must be a mapping {{method: {{param: value}}}}, got {fixed!r}")
    for method, params in fixed.items():
        get_method(method)
        for env in envs:
            for h in horizons:
                try:
                    resolve_params(method, params, Context(get_env(env).dt, h))
                except ValueError as err:
                    raise ValueError(f"fixed_params[{method!r}] for {env} (dt={get_env(env).dt:g} s), H={h}: {err}") from None
    return {m: dict(p) for m, p in fixed.items()}


def check_search_space(overrides: Mapping[str, Mapping[str, Sequence]], methods, envs, horizon: int,
                       tune_temperature: bool) -> dict:
    """``{method: {param: [low, high]}}`` (or, for a per-control parameter such as ``sigma``, a
    list of ``[low, high]`` per control) valid for every env's dt at ``horizon``; returned as lists."""
    if not isinstance(overrides, Mapping):
        raise ValueError(f"search_space must be a mapping {{method: {{param: [low, high]}}}}, got {overrides!r}")
    norm = {}
    for method, ranges in overrides.items():
        get_method(method)
        norm[method] = {}
        for name, rng in ranges.items():
            try:
                norm[method][name] = normalize_range(name, rng)
            except ValueError as err:
                raise ValueError(f"search_space[{method!r}][{name!r}]: {err}") from None
    for method in methods:
        for env in envs:
            try:
                search_space(method, Context(get_env(env).dt, horizon), tune_temperature=tune_temperature,
                             overrides=norm.get(method, {}))
            except ValueError as err:
                raise ValueError(f"search space of {method} for {env} (dt={get_env(env).dt:g} s), H={horizon}: {err}") from None

    def as_list(r):
        return [as_list(x) for x in r] if isinstance(r, list) else [float(r[0]), float(r[1])]

    return {m: {k: as_list(v) for k, v in r.items()} for m, r in norm.items()}


def identity_hash(payload: Mapping[str, Any]) -> str:
    """First 10 hex digits of the SHA-1 of ``payload`` as canonical JSON."""
    return hashlib.sha1(json.dumps(payload, sort_keys=True, default=list).encode()).hexdigest()[:10]


class StudyConfig:
    """Mixin for study config dataclasses: presets, JSON round trip, env override.

    Subclasses define ``study`` (name) and ``PRESETS`` (``{"smoke": {...}, "paper": {...}}``,
    the field values of each preset; the dataclass defaults are the paper's).
    """

    study: ClassVar[str]
    PRESETS: ClassVar[dict[str, dict[str, Any]]]

    @classmethod
    def preset(cls, name: str, **overrides):
        """The preset ``name`` with ``overrides`` (unknown field names raise ValueError)."""
        if name not in cls.PRESETS:
            raise ValueError(f"unknown preset {name!r} for study {cls.study!r}; known: {list(cls.PRESETS)}")
        values = dict(cls.PRESETS[name])
        names = {f.name for f in dataclasses.fields(cls)}
        bad = set(overrides) - names
        if bad:
            raise ValueError(f"unknown config field(s) {sorted(bad)} for study {cls.study!r}; known: {sorted(names)}")
        values.update(overrides)
        return cls(**values)

    @classmethod
    def with_envs(cls, values: dict[str, Any], envs: Sequence[str]) -> dict[str, Any]:
        """Config values with the env list replaced (studies with per-env cases override this)."""
        return {**values, "envs": list(envs)}

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self), default=list))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]):
        names = {f.name for f in dataclasses.fields(cls)}
        bad = set(values) - names
        if bad:
            raise ValueError(f"unknown config field(s) {sorted(bad)} for study {cls.study!r}")
        return cls(**dict(values))

    def identity(self) -> dict[str, Any]:
        """The fields that determine the results (not how they are run)."""
        d = self.to_dict()
        for f in RUN_ONLY_FIELDS:
            d.pop(f, None)
        return d

    def budget(self) -> dict[str, Any]:
        """Numbers of episodes and simulated steps the config asks for (written to config.json)."""
        raise NotImplementedError


def finite_positive(name: str, value: Any) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v
