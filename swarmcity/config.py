"""Frozen-dataclass configuration: declare, load from TOML tables, validate, override.

Every configuration section in SwarmCity is a ``@dataclass(frozen=True)`` whose fields are declared
with :func:`param`, which carries the default, the allowed range or choices and a one-line doc::

    @dataclass(frozen=True)
    class BatteryParams:
        endurance_s: float = param(1200.0, lo=1.0, doc="flight time on a full battery")

:func:`from_mapping` builds such a dataclass from a plain mapping (a TOML table), checking unknown
keys, types and ranges, and raising :class:`~swarmcity.errors.ConfigError` naming the source, the
dotted field and what was expected. :func:`apply_overrides` applies ``section.field=value`` strings
the same way. :func:`to_mapping` turns a config back into plain data (for the log).

A section that derives from :class:`Config` checks its fields (types, ranges, finiteness, its own
``validate()``) in ``__post_init__``, so a config made with :func:`dataclasses.replace` or by
calling the class directly is validated exactly like one loaded from TOML: the numerical kernels
can rely on validated values. Numbers must be finite unless the field's default is infinite
(``inf`` meaning "no limit", e.g. the radio range) or it is declared with ``inf_ok=True``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from swarmcity.errors import ConfigError

T = TypeVar("T")

_MISSING = dataclasses.MISSING


def param(
    default: Any = _MISSING,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: Iterable[Any] | None = None,
    doc: str = "",
    factory: Any = _MISSING,
    inf_ok: bool | None = None,
) -> Any:
    """Declare a validated configuration field.

    ``lo``/``hi`` bound numbers (inclusive unless ``lo_open``/``hi_open``) and, for tuples of
    numbers, every element. ``choices`` restricts the value to a set. ``factory`` is a default
    factory for nested dataclasses. ``inf_ok`` allows ``inf`` (never NaN); by default only a
    field whose default is infinite (``inf`` = "no limit") accepts it.
    """
    if inf_ok is None:
        inf_ok = isinstance(default, float) and math.isinf(default)
    meta = {
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "choices": tuple(choices) if choices is not None else None,
        "doc": doc,
        "inf_ok": inf_ok,
    }
    if factory is not _MISSING:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if dataclasses.is_dataclass(tp):
        return "a table"
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (tuple, list):
        args = [a for a in get_args(tp) if a is not Ellipsis]
        inner = _type_name(args[0]) if args else "values"
        return f"a list of {inner.removeprefix('a ').removeprefix('an ')}s"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp) if a is not type(None)) + (
            " (or omitted)" if type(None) in get_args(tp) else ""
        )
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, source: str, field: str) -> Any:
    """Check ``value`` against the type ``tp``; return it converted (int->float, list->tuple)."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, source, field)
            except ConfigError as exc:
                errors.append(exc)
        raise ConfigError(source, field, f"expected {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(source, field, f"expected {_type_name(tp)}, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, field, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, field, f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, field, f"expected a number, got {value!r}")
        try:
            value = float(value)
        except OverflowError:
            raise ConfigError(source, field, f"expected a finite number, got {value!r}") from None
        if math.isnan(value):
            raise ConfigError(source, field, "expected a number, got NaN")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, field, f"expected a string, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, field, f"expected {_type_name(tp)}, got {value!r}")
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_coerce(v, args[0], source, f"{field}[{i}]") for i, v in enumerate(value)]
        elif args:
            if len(args) != len(value):
                raise ConfigError(
                    source, field, f"expected a list of {len(args)} values, got {len(value)}"
                )
            items = [
                _coerce(v, a, source, f"{field}[{i}]")
                for i, (v, a) in enumerate(zip(value, args, strict=True))
            ]
        else:
            items = list(value)
        return tuple(items)
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(source, field, f"expected a table, got {value!r}")
        return from_mapping(tp, value, source=source, prefix=field)
    return value


def _check_range(value: Any, meta: Mapping[str, Any], source: str, field: str) -> None:
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        opts = ", ".join(repr(c) for c in choices)
        raise ConfigError(source, field, f"expected one of {opts}, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    values = _numbers(value)
    if not meta.get("inf_ok", False):
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(source, field, f"expected a finite number, got {v!r}")
    if lo is None and hi is None:
        return
    for v in values:
        bad_lo = lo is not None and (v <= lo if meta.get("lo_open") else v < lo)
        bad_hi = hi is not None and (v >= hi if meta.get("hi_open") else v > hi)
        if bad_lo or bad_hi:
            left = "(" if meta.get("lo_open") else "["
            right = ")" if meta.get("hi_open") else "]"
            rng = f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"
            raise ConfigError(source, field, f"expected a value in {rng}, got {v!r}")


def _numbers(value: Any) -> list[float | int]:
    """The numbers in a value: itself, or the elements of (nested) tuples; bools excluded."""
    if isinstance(value, (tuple, list)):
        return [v for item in value for v in _numbers(item)]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [value]
    return []


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


class Config:
    """Base of the configuration sections: every field is checked in ``__post_init__``.

    Derive a ``@dataclass(frozen=True)`` whose fields are declared with :func:`param` from this
    class; construction (directly, through :func:`from_mapping` or :func:`dataclasses.replace`)
    then checks types, ranges, finiteness and the class's own ``validate()``, raising
    :class:`ConfigError` naming the field (the caller adds the source and the dotted prefix).
    ``int`` values of ``float`` fields become floats, lists of tuple fields become tuples.
    """

    def __post_init__(self) -> None:
        check_fields(self)


def check_fields(obj: Any) -> None:
    """Check (and normalise in place) every field of the config dataclass ``obj``.

    Raises:
        ConfigError: naming the field (no source) and what was expected.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        value = getattr(obj, f.name)
        coerced = _coerce(value, hints[f.name], "", f.name)
        _check_range(coerced, f.metadata, "", f.name)
        if coerced is not value:
            object.__setattr__(obj, f.name, coerced)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        validate()


def from_mapping(cls: type[T], data: Mapping[str, Any], *, source: str = "", prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``, validating every key.

    Raises :class:`ConfigError` for unknown keys, wrong types, out-of-range values, and for what
    the class's own ``validate()`` method (if any) rejects.
    """
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(
            source, _join(prefix, unknown[0]), f"unknown field; known fields here: {known}"
        )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        dotted = _join(prefix, name)
        if name in data:
            value = _coerce(data[name], hints[name], source, dotted)
        elif f.default is not _MISSING:
            value = f.default
        elif f.default_factory is not _MISSING:
            value = f.default_factory()
        else:
            raise ConfigError(source, dotted, "is required")
        _check_range(value, f.metadata, source, dotted)
        kwargs[name] = value
    try:
        obj = cls(**kwargs)  # a Config checks itself (and calls validate()) in __post_init__
        validate = getattr(obj, "validate", None)
        if callable(validate) and not isinstance(obj, Config):
            validate()
    except ConfigError as exc:
        raise ConfigError(source or exc.source, _join(prefix, exc.field), exc.problem) from None
    return obj


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix and name else (prefix or name)


def to_mapping(obj: Any) -> Any:
    """Plain, TOML/JSON-friendly data for a config dataclass tree (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def parse_override_value(text: str) -> Any:
    """Parse the right-hand side of ``--set a.b=value`` as a TOML value, else as a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``section.field=value`` strings to a nested mapping (a copy is returned).

    Values are parsed as TOML (``3``, ``2.5``, ``true``, ``[1, 2]``, ``"text"``); a bare word is a
    string. Validation happens when the mapping is loaded with :func:`from_mapping`.
    """
    out = _deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ConfigError("--set", item, "expected section.field=value")
        key, text = item.split("=", 1)
        key = key.strip()
        parts = [p for p in key.split(".") if p]
        if not parts:
            raise ConfigError("--set", item, "expected section.field=value")
        node = out
        for p in parts[:-1]:
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise ConfigError("--set", key, f"'{p}' is a value, not a section")
            node = child
        node[parts[-1]] = parse_override_value(text.strip())
    return out


def _deepcopy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deepcopy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def read_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file; a missing file or a syntax error is a :class:`ConfigError`."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "", f"not valid TOML: {exc}") from None


def describe(cls: type) -> list[tuple[str, str, str]]:
    """(dotted name, default, doc) for every field of a config tree, for ``--help`` listings."""
    rows: list[tuple[str, str, str]] = []
    hints = get_type_hints(cls)

    def walk(c: type, prefix: str) -> None:
        h = get_type_hints(c)
        for f in dataclasses.fields(c):
            tp = h[f.name]
            name = _join(prefix, f.name)
            if dataclasses.is_dataclass(tp):
                walk(tp, name)
                continue
            default = f.default if f.default is not _MISSING else "(table)"
            rows.append((name, repr(default), f.metadata.get("doc", "")))

    del hints
    walk(cls, "")
    return rows
