"""JSON records of a log: each record's fields are declared once, with the JSON properties they
are stored as; the JSON Schema written into the log and the codec (encode, decode) both follow
from that declaration.

A record is a frozen dataclass made with :func:`json_record`; each of its fields is a
:func:`column` of a *kind* (how the value is stored) and the JSON properties it fills::

    @json_record("/swarm/state", "swarmcity.SwarmState", "Per-drone state at one epoch ...")
    class SwarmState(Record):
        t_s: float = column("time")
        xy_m: FloatArray = column("xy", ("x", "true x, m"), ("y", "true y, m"))
        ...

Kinds (value in Python -> JSON):

========== ================================================ ====================================
kind       Python value                                     JSON
========== ================================================ ====================================
time       simulated time, s                                number ``t_s``
float      float                                            number
int, str,  int, str, bool                                   integer, string, boolean
bool
object     mapping of JSON values                           object
numbers    mapping name -> float (non-finite, None = null)  object of numbers or null
ints       (n,) int array                                   array of integers
floats     (n,) float array (NaN = null)                    array of numbers or null
strs       tuple of str                                     array of strings
bools      (n,) bool array                                  array of booleans
rgb        (n, 3) uint8 colours                             array of integers 0xRRGGBB
xy         (n, 2) float array                               two arrays (x, y), NaN = null
ij         (n, 2) int array                                 two arrays of integers (I, J)
raw        any JSON value (the record codes it itself)      as declared by ``schema=``
========== ================================================ ====================================

JSON has no NaN: a non-finite float is written as null (orjson does that for every float) and
read back as NaN. Records compare field by field, numpy arrays element-wise (NaN == NaN).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar, dataclass_transform

import numpy as np
import orjson
from numpy.typing import NDArray

from bridge.log.names import JSON_SCHEMA_DIALECT

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
R = TypeVar("R", bound="Record")

NUM: dict[str, Any] = {"type": "number"}
NUM_OR_NULL: dict[str, Any] = {"type": ["number", "null"]}
INT: dict[str, Any] = {"type": "integer"}
STR: dict[str, Any] = {"type": "string"}
BOOL: dict[str, Any] = {"type": "boolean"}
RGB: dict[str, Any] = {"type": "integer", "minimum": 0, "maximum": 0xFFFFFF}
TIME: dict[str, Any] = {"type": "number", "description": "simulated time, s"}


def dumps(obj: Any) -> bytes:
    """Compact UTF-8 JSON of ``obj`` (dicts, lists, str, int, float, bool, None, numpy scalars).

    orjson writes every float as its shortest round-trip form (``json.loads`` gives back the
    same float64), like ``float.__repr__``, at about a tenth of the cost of the ``json``
    module; the exponent is spelt ``1e-5`` rather than ``1e-05``; NaN and infinities become null.
    """
    try:
        return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)
    except orjson.JSONEncodeError as exc:  # pragma: no cover - a bug in a to_json()
        raise ValueError(f"cannot encode a log message as JSON: {exc}") from exc


def array(items: dict[str, Any], description: str) -> dict[str, Any]:
    """The JSON Schema of an array of ``items``."""
    return {"type": "array", "items": items, "description": description}


def schema_of(title: str, description: str, props: Mapping[str, Any]) -> dict[str, Any]:
    """A closed JSON Schema (every property required, no other) of an object."""
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": dict(props),
        "required": sorted(props),
        "additionalProperties": False,
    }


def xy_pairs(x: Sequence[Any], y: Sequence[Any], dtype: Any = np.float64) -> NDArray[Any]:
    """(n, 2) array from two columns (None -> NaN for floats)."""
    return np.array([x, y], dtype=dtype).T.reshape(-1, 2)


def pack_rgb(rgb: Any) -> IntArray:
    """(n, 3) uint8 RGB -> (n,) int 0xRRGGBB."""
    c = np.asarray(rgb, dtype=np.int64).reshape(-1, 3)
    return (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]


def unpack_rgb(packed: Any) -> NDArray[np.uint8]:
    """(n,) int 0xRRGGBB -> (n, 3) uint8 RGB."""
    p = np.asarray(packed, dtype=np.int64).reshape(-1)
    return np.stack([(p >> 16) & 255, (p >> 8) & 255, p & 255], axis=1).astype(np.uint8)


def _numbers(values: Mapping[str, Any]) -> dict[str, float | None]:
    return {k: None if v is None or not math.isfinite(v) else float(v) for k, v in values.items()}


def _pair_out(dtype: Any) -> Callable[[Any], list[list[Any]]]:
    def enc(v: Any) -> list[list[Any]]:
        a = np.asarray(v, dtype=dtype).reshape(-1, 2)
        return [a[:, 0].tolist(), a[:, 1].tolist()]

    return enc


def _one(enc: Callable[[Any], Any]) -> Callable[[Any], list[Any]]:
    return lambda v: [enc(v)]


#: kind -> (encode: value -> one JSON value per property, decode: JSON values -> value,
#: default JSON Schema of each property's value or of its array's items, is an array)
_KINDS: dict[str, tuple[Callable[[Any], list[Any]], Callable[..., Any], dict[str, Any], bool]] = {
    "time": (_one(float), lambda v: v, NUM, False),
    "float": (_one(float), lambda v: v, NUM, False),
    "int": (_one(int), lambda v: v, INT, False),
    "str": (_one(str), lambda v: v, STR, False),
    "bool": (_one(bool), lambda v: v, BOOL, False),
    "object": (_one(dict), dict, {"type": "object"}, False),
    "numbers": (
        _one(_numbers),
        dict,
        {"type": "object", "additionalProperties": NUM_OR_NULL},
        False,
    ),
    "raw": (_one(lambda v: v), lambda v: v, {}, False),
    "ints": (
        _one(lambda v: np.asarray(v, dtype=np.int64).tolist()),
        lambda v: np.array(v, dtype=np.int64).reshape(-1),
        INT,
        True,
    ),
    "floats": (
        _one(lambda v: np.asarray(v, dtype=np.float64).tolist()),
        lambda v: np.array(v, dtype=np.float64).reshape(-1),
        NUM_OR_NULL,
        True,
    ),
    "strs": (_one(list), tuple, STR, True),
    "bools": (
        _one(lambda v: np.asarray(v, dtype=bool).tolist()),
        lambda v: np.array(v, dtype=bool).reshape(-1),
        BOOL,
        True,
    ),
    "rgb": (_one(lambda v: pack_rgb(v).tolist()), unpack_rgb, RGB, True),
    "xy": (_pair_out(np.float64), xy_pairs, NUM, True),
    "ij": (_pair_out(np.int64), lambda x, y: xy_pairs(x, y, np.int64), INT, True),
}


@dataclass(frozen=True)
class Column:
    """How one field of a record is stored: its kind and its JSON properties (name, schema)."""

    kind: str
    props: tuple[tuple[str, dict[str, Any]], ...]


def column(
    kind: str,
    *props: str | tuple[str, str],
    item: dict[str, Any] | None = None,
    schema: dict[str, Any] | None = None,
    **field_kw: Any,
) -> Any:
    """A record field of ``kind`` stored as the JSON properties ``props``.

    Args:
        kind: see the module docstring.
        props: each a property name, or (name, description); by default the field's own name
            (given by :func:`json_record`); ``xy`` and ``ij`` take two.
        item: JSON Schema of the value (scalars) or of the array items, instead of the kind's.
        schema: the whole JSON Schema of the (single) property, as written.
        field_kw: passed to :func:`dataclasses.field` (``default``, ``default_factory``).
    """
    if kind not in _KINDS:
        raise ValueError(f"unknown column kind {kind!r}; expected one of {sorted(_KINDS)}")
    _, _, base, is_array = _KINDS[kind]
    out = []
    for p in props or ("",):  # "": named after the field (by json_record)
        name, doc = (p, "") if isinstance(p, str) else p
        if schema is not None:
            sch = schema
        elif is_array:
            sch = array(item if item is not None else base, doc)
        elif kind == "time":
            sch = TIME
        else:
            sch = dict(item if item is not None else base)
            if doc:
                sch["description"] = doc
        out.append((name, sch))
    return field(metadata={"column": Column(kind, tuple(out))}, **field_kw)


def array_equal_records(a: Any, b: Any) -> bool:
    """Field-wise equality of two records (dataclasses holding numpy arrays), NaN == NaN."""
    if type(a) is not type(b):
        return False
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            if x.shape != y.shape:
                return False
            if x.dtype.kind in "fc" or y.dtype.kind in "fc":
                if not np.array_equal(x, y, equal_nan=True):
                    return False
            elif not np.array_equal(x, y):
                return False
        elif dataclasses.is_dataclass(x) and not isinstance(x, type):
            if not array_equal_records(x, y):
                return False
        elif x != y:
            return False
    return True


class ArrayRecord:
    """Mixin of dataclasses holding numpy arrays: equality element-wise, NaN == NaN."""

    def __eq__(self, other: object) -> bool:
        return array_equal_records(self, other)

    __hash__ = None  # type: ignore[assignment]


class Record(ArrayRecord):
    """A JSON message of the log (made with :func:`json_record`): ``encode()`` gives the message
    bytes, valid against ``SCHEMA``; ``decode(bytes)`` the record."""

    TOPIC: ClassVar[str]
    SCHEMA_NAME: ClassVar[str]
    SCHEMA: ClassVar[dict[str, Any]]
    COLUMNS: ClassVar[tuple[tuple[str, Column], ...]]

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the record (properties in declaration order)."""
        out: dict[str, Any] = {}
        for name, col in self.COLUMNS:
            values = _KINDS[col.kind][0](getattr(self, name))
            for (prop, _), v in zip(col.props, values, strict=True):
                out[prop] = v
        return out

    @classmethod
    def from_json(cls: type[R], d: Mapping[str, Any]) -> R:
        """The record of a JSON object (the inverse of :meth:`to_json`)."""
        kw = {}
        for name, col in cls.COLUMNS:
            kw[name] = _KINDS[col.kind][1](*(d[p] for p, _ in col.props))
        return cls(**kw)

    def encode(self) -> bytes:
        """The JSON message bytes (UTF-8), valid against ``SCHEMA``."""
        return dumps(self.to_json())

    @classmethod
    def decode(cls: type[R], data: bytes) -> R:
        """The record from JSON message bytes."""
        return cls.from_json(orjson.loads(data))


@dataclass_transform(frozen_default=True, field_specifiers=(column, field))
def json_record(topic: str, schema_name: str, description: str) -> Callable[[type[R]], type[R]]:
    """Class decorator: a frozen dataclass record on ``topic``, its ``COLUMNS`` and its JSON
    Schema ``SCHEMA`` (titled ``schema_name``) made from the fields' :func:`column` declarations
    (a property named after a field unless the column names its own)."""

    def wrap(cls: type[R]) -> type[R]:
        cls = dataclass(frozen=True, eq=False)(cls)
        columns = []
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            col = f.metadata.get("column")
            if col is None:
                continue
            named = tuple((p or f.name, sch) for p, sch in col.props)
            columns.append((f.name, Column(col.kind, named)))
        cls.TOPIC = topic
        cls.SCHEMA_NAME = schema_name
        cls.COLUMNS = tuple(columns)
        props = {p: s for _, c in columns for p, s in c.props}
        cls.SCHEMA = schema_of(schema_name, description, props)
        return cls

    return wrap
