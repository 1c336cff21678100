"""Study configs as dataclasses: typed fields with ranges, docstrings as help, JSON, identity, CLI.

A config field is declared once, with its type, its range and its help::

    @dataclass
    class MyConfig(Config):
        eval_seeds: Annotated[int, Range(1)] = 100
        \"\"\"Evaluation episodes per cell.\"\"\"

:meth:`Config.__post_init__` checks every field against its annotation (one checker,
:func:`check_value`, for integers, floats, booleans, strings, optional values and tuples, with
the bounds of :class:`Range`); :func:`add_config_arguments` turns the same fields into
``argparse`` options whose help is the field's docstring and shows its default.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import hashlib
import inspect
import json
import math
import textwrap
import types
import typing
from typing import Annotated, Any, ClassVar, Mapping, Sequence

__all__ = [
    "Range",
    "Positive",
    "Unique",
    "Config",
    "check_value",
    "field_docs",
    "add_config_arguments",
    "identity_hash",
    "cli_overrides",
]


@dataclasses.dataclass(frozen=True)
class Range:
    """Closed bounds ``low <= value <= high`` of a number (of each entry of a tuple).

    Parameters
    ----------
    low, high : float, optional
        ``None``: unbounded on that side.
    open_low : bool
        ``low < value`` instead of ``low <= value``.
    """

    low: float | None = None
    high: float | None = None
    open_low: bool = False

    def describe(self) -> str:
        """The bounds in words (``">= 1"``, ``"in [0, 1]"``)."""
        lo = f"{'>' if self.open_low else '>='} {self.low:g}"
        if self.high is None:
            return lo
        if self.low is None:
            return f"<= {self.high:g}"
        return f"in {'(' if self.open_low else '['}{self.low:g}, {self.high:g}]"

    def contains(self, v: float) -> bool:
        """Whether ``v`` lies within the bounds."""
        above = self.low is None or (v > self.low if self.open_low else v >= self.low)
        return above and (self.high is None or v <= self.high)


#: ``> 0``.
Positive = Range(0.0, open_low=True)


@dataclasses.dataclass(frozen=True)
class Unique:
    """The entries of a tuple field must be distinct."""


def identity_hash(payload: Mapping[str, Any]) -> str:
    """First 10 hex digits of the SHA-1 of ``payload`` as canonical JSON."""
    return hashlib.sha1(json.dumps(payload, sort_keys=True, default=list).encode()).hexdigest()[:10]


def _split(hint) -> tuple[Any, list]:
    """``Annotated[T, *marks]`` -> ``(T, marks)``."""
    if typing.get_origin(hint) is Annotated:
        base, *marks = typing.get_args(hint)
        return base, marks
    return hint, []


def _optional(hint) -> tuple[Any, bool]:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return args[0], True
    return hint, False


def _check_scalar(name: str, value: Any, base, rng: Range | None) -> Any:
    if base is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value
    if base is int:
        ok = (
            not isinstance(value, bool)
            and isinstance(value, (int, float))
            and math.isfinite(value)
            and float(value).is_integer()
        )
        if not ok or (rng is not None and not rng.contains(value)):
            bound = f" {rng.describe()}" if rng is not None else ""
            raise ValueError(f"{name} must be an integer{bound}, got {value!r}")
        return int(value)
    if base is float:
        ok = (
            not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
        )
        if not ok or (rng is not None and not rng.contains(value)):
            bound = f" {rng.describe()}" if rng is not None else ""
            raise ValueError(f"{name} must be a finite number{bound}, got {value!r}")
        return float(value)
    if base is str:
        if not isinstance(value, str) or not value:
            raise ValueError(f"{name} must be a non-empty string, got {value!r}")
        return value
    return value  # dict, tuple of tuples, ...: checked by the config's own validate()


def check_value(name: str, value: Any, hint) -> Any:
    """``value`` checked against the annotation ``hint`` and cast (ValueError naming ``name``).

    Handles ``int``, ``float``, ``bool``, ``str``, ``X | None``, ``tuple[X, ...]`` (a non-empty
    list or tuple, returned as a tuple), each optionally ``Annotated`` with :class:`Range` (applied
    to every number) and :class:`Unique` (tuples).
    """
    base, marks = _split(hint)
    base, optional = _optional(base)
    if optional and value is None:
        return None
    base, more = _split(base)
    marks = marks + more
    rng = next((m for m in marks if isinstance(m, Range)), None)
    if typing.get_origin(base) is tuple:
        args = typing.get_args(base)
        item = args[0] if len(args) == 2 and args[1] is Ellipsis else Any
        if (
            isinstance(value, (str, bytes, Mapping))
            or not isinstance(value, Sequence)
            or len(value) == 0
        ):
            raise ValueError(f"{name} must be a non-empty list, got {value!r}")
        out = tuple(_check_item(name, v, item, rng, list(value)) for v in value)
        if any(isinstance(m, Unique) for m in marks) and len(set(out)) != len(out):
            raise ValueError(f"{name} has duplicates: {list(out)}")
        return out
    return _check_scalar(name, value, base, rng)


def _check_item(name, v, item, rng, whole):
    try:
        return _check_scalar(name, v, item, rng)
    except ValueError:
        kind = {
            int: "integers",
            float: "finite numbers",
            str: "non-empty strings",
            bool: "booleans",
        }.get(item, "values")
        bound = f" {rng.describe()}" if rng is not None else ""
        raise ValueError(f"{name} must be {kind}{bound}, got {v!r} in {whole!r}") from None


def field_docs(cls) -> dict[str, str]:
    """``{field: docstring}`` of a dataclass and its bases (the string literal after each field)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object or not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body
        for node, nxt in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


class Config:
    """Base of every study config (a dataclass): typed fields checked on construction, presets,
    JSON round trip, identity.

    Subclasses are ``@dataclass`` classes; they set ``PRESETS`` (``{"smoke": {...}, "paper":
    {...}}``, field values of each preset; the dataclass defaults are the paper's) and may
    override :meth:`validate` for checks across fields.
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"paper": {}}
    #: Fields that change how a study runs, not what it computes (left out of :meth:`identity`).
    RUN_ONLY: ClassVar[tuple[str, ...]] = ("heartbeat_interval", "grace_period", "mujoco_threads")

    def __post_init__(self):
        hints = typing.get_type_hints(type(self), include_extras=True)
        for f in dataclasses.fields(self):
            setattr(self, f.name, check_value(f.name, getattr(self, f.name), hints[f.name]))
        self.validate()

    def validate(self) -> None:
        """Checks across fields (ValueError); the fields' own types and ranges are checked
        already."""

    @classmethod
    def field_names(cls) -> list[str]:
        """The dataclass fields in order."""
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]):
        """The config of ``values`` (unknown field names raise ValueError)."""
        bad = set(values) - set(cls.field_names())
        if bad:
            raise ValueError(
                f"unknown config field(s) {sorted(bad)} for {cls.__name__}; "
                f"known: {sorted(cls.field_names())}"
            )
        return cls(**dict(values))

    @classmethod
    def preset(cls, name: str, **overrides):
        """The preset ``name`` with field ``overrides``."""
        if name not in cls.PRESETS:
            raise ValueError(f"unknown preset {name!r}; known: {list(cls.PRESETS)}")
        return cls.from_dict({**cls.PRESETS[name], **overrides})

    def to_dict(self) -> dict[str, Any]:
        """The fields as JSON values (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self), default=list))

    def identity(self) -> dict[str, Any]:
        """The fields that determine the results (not how they are run)."""
        return {k: v for k, v in self.to_dict().items() if k not in self.RUN_ONLY}

    def budget(self) -> dict[str, Any]:
        """Numbers of episodes and steps the config asks for (written to ``config.json``)."""
        return {}


# -- command line ---------------------------------------------------------------------------------
def _json_or_text(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _item_parser(item):
    def parse(text: str):
        if text.lower() == "none":
            return None
        if item is int:
            try:
                return int(text)
            except ValueError:
                f = float(text)
                return (
                    int(f) if f.is_integer() else f
                )  # rejected with a clear message by check_value
        if item is float:
            return float(text)
        if item is str:
            return text
        return _json_or_text(text)

    return parse


def _fmt(v) -> str:
    if isinstance(v, (tuple, list)):
        return (
            " ".join(_fmt(x) for x in v)
            if all(not isinstance(x, (tuple, list, dict)) for x in v)
            else json.dumps(v)
        )
    if isinstance(v, dict):
        return json.dumps(v) if v else "{}"
    if v is None:
        return "none"
    return f"{v:g}" if isinstance(v, float) else str(v)


def add_config_arguments(
    parser: argparse.ArgumentParser, cls, skip: Sequence[str] = (), title: str | None = None
) -> None:
    """One ``--field-name`` option per field of the config dataclass ``cls``.

    The help is the field's docstring followed by its default per preset; numbers and strings
    parse as their type, ``tuple[X, ...]`` fields take several values, booleans are
    ``--name/--no-name``, ``None`` is written ``none`` and other fields (dicts) take JSON. Parsed
    values land in ``args.<field>`` only when given (``argparse.SUPPRESS`` default); pass them
    to the config as overrides, it checks them.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    cls : type
        A :class:`Config` dataclass.
    skip : sequence of str
        Fields without an option.
    title : str, optional
        Title of the option group.
    """
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls, include_extras=True)
    group = parser.add_argument_group(title or f"{cls.__name__} fields")
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        base, _ = _split(hints[f.name])
        base, optional = _optional(base)
        base, _ = _split(base)
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        per_preset = {p: vals[f.name] for p, vals in cls.PRESETS.items() if f.name in vals}
        shown = f"default: {_fmt(default)}" + "".join(
            f"; {p}: {_fmt(v)}" for p, v in per_preset.items() if _fmt(v) != _fmt(default)
        )
        help_text = f"{docs.get(f.name, '')} ({shown})".replace("%", "%%")
        flag = "--" + f.name.replace("_", "-")
        kw: dict[str, Any] = dict(dest=f.name, default=argparse.SUPPRESS, help=help_text)
        if base is bool:
            group.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
            continue
        if typing.get_origin(base) is tuple:
            args = typing.get_args(base)
            item = _split(args[0])[0] if len(args) == 2 and args[1] is Ellipsis else None
            simple = item in (int, float, str)
            if simple:
                group.add_argument(
                    flag, nargs="+", type=_item_parser(item), metavar=item.__name__.upper(), **kw
                )
            else:
                group.add_argument(flag, type=_json_or_text, metavar="JSON", **kw)
            continue
        if base in (int, float, str):
            group.add_argument(
                flag,
                type=_item_parser(base),
                metavar=base.__name__.upper() + ("|none" if optional else ""),
                **kw,
            )
        else:
            group.add_argument(flag, type=_json_or_text, metavar="JSON", **kw)


def cli_overrides(args: argparse.Namespace, cls) -> dict[str, Any]:
    """The config fields given on the command line (see :func:`add_config_arguments`)."""
    return {name: getattr(args, name) for name in cls.field_names() if hasattr(args, name)}
