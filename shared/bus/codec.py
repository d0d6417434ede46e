"""Wire format: msgpack maps with a schema version, numpy arrays as (dtype, shape, bytes).

A message on the wire is the msgpack map ::

    {"v": SCHEMA_VERSION, "type": "<tag>", "body": {<field>: <value>, ...}}

where an array value is the map ``{"dtype": "float32", "shape": [K, 4], "data": <bytes>}``
(little-endian, C order; dtypes limited to :data:`ARRAY_DTYPES`) and a nested message is its
body map. Message classes subclass :class:`Message` with a type tag
(``class Scene(Message, tag="scene")``); they are frozen dataclasses whose field annotations
say what is accepted (``Annotated[np.ndarray, ArraySpec("float32", (None, 4))]``).

Compatibility rule: adding a field *with a default* is compatible (old receivers ignore
unknown fields, new receivers fill in the default); anything else bumps :data:`SCHEMA_VERSION`.

:func:`decode` checks the size before parsing and raises :class:`WireError`, and only
``WireError``, for any bad input. Constructing a message in code validates and coerces the
same fields (float64 lines become float32, lists become tuples) and raises ``ValueError``.
Arrays held by a message are read-only.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, TypeVar, Union, dataclass_transform

import msgpack
import numpy as np

from shared.bus.keys import InvalidIdError, validate_id

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 4 * 1024 * 1024
"""Default size limit of one encoded message (bytes), checked before decoding."""

ARRAY_DTYPES: dict[str, np.dtype] = {
    "float32": np.dtype("<f4"),
    "float64": np.dtype("<f8"),
    "int32": np.dtype("<i4"),
    "int64": np.dtype("<i8"),
    "uint8": np.dtype("u1"),
    "bool": np.dtype("?"),
}
MAX_ARRAY_NDIM = 8
_INT64 = (-(2**63), 2**63 - 1)


class WireError(ValueError):
    """Bytes that are not a valid message of the expected type."""


class FieldError(ValueError):
    """A field value that does not fit its annotation (raised on construction)."""


# --- field annotations ----------------------------------------------------------------------


@dataclass(frozen=True)
class ArraySpec:
    """An array field: dtype name (None: any of ARRAY_DTYPES) and shape (None: any dim)."""

    dtype: str | None = None
    shape: tuple[int | None, ...] | None = None
    finite: bool = True

    def describe(self) -> str:
        dims = (
            "any shape"
            if self.shape is None
            else "shape (" + ", ".join("*" if d is None else str(d) for d in self.shape) + ")"
        )
        return f"{self.dtype or 'numeric'} array of {dims}"


@dataclass(frozen=True)
class Range:
    """Inclusive bounds of an int or float field."""

    lo: float | None = None
    hi: float | None = None


@dataclass(frozen=True)
class OneOf:
    """A str field restricted to a set of values."""

    choices: tuple[str, ...]


@dataclass(frozen=True)
class MaxLen:
    """Longest str / tuple accepted."""

    n: int


@dataclass(frozen=True)
class IdCheck:
    """A str field that must be a safe key chunk (see keys.validate_id)."""


@dataclass(frozen=True)
class AllowNonFinite:
    """A float field that may hold nan / inf."""


# --- the message base class and registry ----------------------------------------------------

_REGISTRY: dict[str, type[Message]] = {}
_Conv = Callable[[Any, bool], Any]  # (value, from_wire) -> validated value


@dataclass_transform(frozen_default=True, eq_default=False, field_specifiers=(dataclasses.field,))
class Message:
    """Base of every wire message: subclass with ``class X(Message, tag="x")``."""

    TYPE: ClassVar[str]
    _converters: ClassVar[dict[str, _Conv] | None]
    #: set on every subclass, each made a dataclass in __init_subclass__ (so that
    #: dataclasses.fields takes a message class or message: a type checker cannot see it)
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def __init_subclass__(cls, *, tag: str, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if tag in _REGISTRY:
            raise TypeError(f"message tag {tag!r} already used by {_REGISTRY[tag].__name__}")
        cls.TYPE = tag
        cls._converters = None  # compiled on first use: later classes may be referenced
        dataclasses.dataclass(frozen=True, eq=False)(cls)
        _REGISTRY[tag] = cls

    def __post_init__(self) -> None:
        for name, conv in _converters(type(self)).items():
            try:
                object.__setattr__(self, name, conv(getattr(self, name), False))
            except FieldError as e:
                raise FieldError(f"{self.TYPE}.{name}: {e}") from None
        self._check()

    def _check(self) -> None:
        """Cross-field validation; override in a message class (raise FieldError)."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _values_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    __hash__ = None  # type: ignore[assignment]


def message_types() -> dict[str, type[Message]]:
    """Every registered message class by tag."""
    return dict(_REGISTRY)


def _values_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
        )
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_values_equal(a[k], b[k]) for k in a)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_values_equal(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


# --- encode / decode ------------------------------------------------------------------------


def encode(msg: Message, *, max_bytes: int = MAX_PAYLOAD_BYTES) -> bytes:
    """Serialise a message; raises WireError if the result exceeds ``max_bytes``."""
    if not isinstance(msg, Message):
        raise TypeError(f"encode() takes a Message, got {type(msg).__name__}")
    payload: bytes = msgpack.packb(
        {"v": SCHEMA_VERSION, "type": msg.TYPE, "body": _body_to_wire(msg)}, use_bin_type=True
    )
    if len(payload) > max_bytes:
        raise WireError(f"{msg.TYPE} message is {len(payload)} bytes, over the {max_bytes} limit")
    return payload


_M = TypeVar("_M", bound=Message)


@typing.overload
def decode(payload: bytes, *, expected: type[_M], max_bytes: int = ...) -> _M: ...
@typing.overload
def decode(
    payload: bytes, *, expected: str | tuple[type[Message] | str, ...], max_bytes: int = ...
) -> Message: ...


def decode(
    payload: bytes,
    *,
    expected: type[Message] | str | tuple[type[Message] | str, ...],
    max_bytes: int = MAX_PAYLOAD_BYTES,
) -> Message:
    """Parse and validate one message of the expected type(s); raises WireError only.

    ``expected`` is a message class, a tag, or a tuple of them (e.g. ``(GoalStatus, ErrorReply)``).
    """
    wanted = _expected_tags(expected)
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise WireError(f"payload must be bytes, got {type(payload).__name__}")
    size = memoryview(payload).nbytes
    if size > max_bytes:
        raise WireError(f"payload of {size} bytes is over the {max_bytes} byte limit")
    try:
        top = msgpack.unpackb(payload, raw=False, strict_map_key=True, timestamp=0)
    except Exception as e:  # msgpack raises ValueError, TypeError, StackError, ...
        raise WireError(f"not a msgpack message: {type(e).__name__}: {e}") from None
    if not isinstance(top, dict):
        raise WireError(f"message must be a msgpack map, got {type(top).__name__}")
    version = top.get("v")
    if type(version) is not int:
        raise WireError("message has no integer schema version 'v'")
    if version != SCHEMA_VERSION:
        raise WireError(f"schema version {version} is not supported (expected {SCHEMA_VERSION})")
    tag = top.get("type")
    if not isinstance(tag, str):
        raise WireError("message has no string 'type'")
    if tag not in _REGISTRY:
        raise WireError(f"unknown message type {tag[:64]!r}")
    if tag not in wanted:
        raise WireError(f"expected {' or '.join(sorted(wanted))}, got {tag}")
    body = top.get("body")
    if not isinstance(body, dict):
        raise WireError(f"{tag}: 'body' must be a map")
    try:
        return _body_from_wire(_REGISTRY[tag], body)
    except WireError:
        raise
    except Exception as e:  # FieldError, or whatever a message's _check raises
        raise WireError(f"invalid {tag}: {e}") from None


def _expected_tags(expected: Any) -> set[str]:
    items = expected if isinstance(expected, tuple) else (expected,)
    tags = set()
    for item in items:
        tag = item.TYPE if isinstance(item, type) and issubclass(item, Message) else item
        if not isinstance(tag, str) or tag not in _REGISTRY:
            raise TypeError(f"decode(expected=...): {item!r} is not a registered message type")
        tags.add(tag)
    return tags


def _body_to_wire(msg: Message) -> dict[str, Any]:
    return {f.name: _to_wire(getattr(msg, f.name)) for f in dataclasses.fields(msg)}


def _to_wire(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return {
            "dtype": v.dtype.name,
            "shape": list(v.shape),
            "data": np.ascontiguousarray(v, dtype=ARRAY_DTYPES[v.dtype.name]).tobytes(),
        }
    if isinstance(v, Message):
        return _body_to_wire(v)
    if isinstance(v, tuple):
        return [_to_wire(x) for x in v]
    if isinstance(v, dict):
        return {k: _to_wire(x) for k, x in v.items()}
    return v


def _body_from_wire(cls: type[_M], body: dict[str, Any]) -> _M:
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in body:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise WireError(f"{cls.TYPE}: missing field {f.name!r}")
            continue
        try:
            kwargs[f.name] = _converters(cls)[f.name](body[f.name], True)
        except FieldError as e:
            raise WireError(f"{cls.TYPE}.{f.name}: {e}") from None
    return cls(**kwargs)


def array_from_descriptor(d: Any) -> np.ndarray:
    """A read-only array from its wire map ``{dtype, shape, data}``; raises FieldError."""
    if not isinstance(d, dict) or set(d) != {"dtype", "shape", "data"}:
        raise FieldError("expected an array map with exactly 'dtype', 'shape', 'data'")
    name, shape, data = d["dtype"], d["shape"], d["data"]
    if not isinstance(name, str) or name not in ARRAY_DTYPES:
        raise FieldError(f"array dtype {str(name)[:32]!r} not in {sorted(ARRAY_DTYPES)}")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_ARRAY_NDIM
        or not all(type(n) is int and 0 <= n < 2**40 for n in shape)
    ):
        raise FieldError(f"bad array shape (at most {MAX_ARRAY_NDIM} non-negative ints)")
    if not isinstance(data, bytes):
        raise FieldError("array data must be bytes")
    dtype = ARRAY_DTYPES[name]
    if math.prod(shape) * dtype.itemsize != len(data):
        raise FieldError(
            f"array of shape {tuple(shape)} {name} needs "
            f"{math.prod(shape) * dtype.itemsize} bytes, got {len(data)}"
        )
    if name == "bool" and data and max(data) > 1:
        raise FieldError("bool array holds bytes other than 0 and 1")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


# --- converters, compiled from the annotations ----------------------------------------------


def _converters(cls: type[Message]) -> dict[str, _Conv]:
    convs = cls.__dict__.get("_converters")
    if convs is None:
        hints = typing.get_type_hints(cls, include_extras=True)
        convs = {f.name: _compile(hints[f.name]) for f in dataclasses.fields(cls)}
        cls._converters = convs
    return convs


def _compile(tp: Any, metas: tuple[Any, ...] = ()) -> _Conv:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Annotated:
        return _compile(args[0], metas + tuple(tp.__metadata__))
    if origin in (Union, types.UnionType):
        if type(None) in args:
            rest = tuple(a for a in args if a is not type(None))
            inner = _compile(rest[0] if len(rest) == 1 else Union[rest], metas)  # noqa: UP007
            return lambda v, w: None if v is None else inner(v, w)
        return _union_conv(args, metas)
    if tp is bool:
        return _bool_conv
    if tp is int:
        return _int_conv(metas)
    if tp is float:
        return _float_conv(metas)
    if tp is str:
        return _str_conv(metas)
    if tp is np.ndarray:
        spec = next((m for m in metas if isinstance(m, ArraySpec)), ArraySpec())
        return _array_conv(spec)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return _tuple_conv(_compile(args[0]), metas)
    if origin is dict and args and args[0] is str:
        return _dict_conv(_compile(args[1]))
    if isinstance(tp, type) and issubclass(tp, Message):
        return _nested_conv(tp)
    raise TypeError(f"unsupported message field type {tp!r}")


def _bool_conv(v: Any, wire: bool) -> bool:
    if isinstance(v, bool | np.bool_):
        return bool(v)
    raise FieldError(f"expected bool, got {type(v).__name__}")


def _check_range(x: float, metas: tuple[Any, ...]) -> None:
    for m in metas:
        if isinstance(m, Range) and (
            (m.lo is not None and x < m.lo) or (m.hi is not None and x > m.hi)
        ):
            raise FieldError(f"{x!r} outside [{m.lo}, {m.hi}]")


def _int_conv(metas: tuple[Any, ...]) -> _Conv:
    def conv(v: Any, wire: bool) -> int:
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
            raise FieldError(f"expected int, got {type(v).__name__}")
        x = int(v)
        if not _INT64[0] <= x <= _INT64[1]:
            raise FieldError("int out of int64 range")
        _check_range(x, metas)
        return x

    return conv


def _float_conv(metas: tuple[Any, ...]) -> _Conv:
    finite = not any(isinstance(m, AllowNonFinite) for m in metas)

    def conv(v: Any, wire: bool) -> float:
        if isinstance(v, bool | np.bool_) or not isinstance(
            v, int | float | np.integer | np.floating
        ):
            raise FieldError(f"expected float, got {type(v).__name__}")
        x = float(v)
        if finite and not math.isfinite(x):
            raise FieldError(f"expected a finite float, got {x}")
        _check_range(x, metas)
        return x

    return conv


def _str_conv(metas: tuple[Any, ...]) -> _Conv:
    def conv(v: Any, wire: bool) -> str:
        if not isinstance(v, str):
            raise FieldError(f"expected str, got {type(v).__name__}")
        s = str(v)
        for m in metas:
            if isinstance(m, MaxLen) and len(s) > m.n:
                raise FieldError(f"string longer than {m.n} characters")
            if isinstance(m, OneOf) and s not in m.choices:
                raise FieldError(f"{s[:32]!r} is not one of {m.choices}")
            if isinstance(m, IdCheck):
                try:
                    validate_id(s)
                except InvalidIdError as e:
                    raise FieldError(str(e)) from None
        return s

    return conv


def _array_conv(spec: ArraySpec) -> _Conv:
    def conv(v: Any, wire: bool) -> np.ndarray:
        if wire:
            a = array_from_descriptor(v)
            if spec.dtype is not None and a.dtype.name != spec.dtype:
                raise FieldError(f"expected {spec.describe()}, got {a.dtype.name} {a.shape}")
        else:
            a = _coerce_array(v, spec)
        if spec.shape is not None and (
            a.ndim != len(spec.shape)
            or any(d is not None and n != d for n, d in zip(a.shape, spec.shape, strict=True))
        ):
            raise FieldError(f"expected {spec.describe()}, got shape {a.shape}")
        if spec.finite and a.dtype.kind == "f" and not np.isfinite(a).all():
            raise FieldError("array holds nan or inf")
        return a

    return conv


def _coerce_array(v: Any, spec: ArraySpec) -> np.ndarray:
    try:
        a = np.asarray(v)
    except Exception as e:
        raise FieldError(f"not an array: {e}") from None
    target = ARRAY_DTYPES.get(spec.dtype or a.dtype.name)
    if target is None:
        raise FieldError(f"array dtype {a.dtype} not in {sorted(ARRAY_DTYPES)}")
    if a.ndim > MAX_ARRAY_NDIM:
        raise FieldError(f"array has more than {MAX_ARRAY_NDIM} dimensions")
    if a.dtype != target and not (a.size == 0 or np.can_cast(a.dtype, target, "same_kind")):
        raise FieldError(f"cannot convert a {a.dtype} array to {target.name}")
    if a.dtype == target and not a.flags.writeable and a.flags.c_contiguous:
        return a  # already an immutable array of the right kind (e.g. just decoded)
    a = np.array(a, dtype=target, order="C", copy=True)
    a.flags.writeable = False
    return a


def _union_conv(args: tuple[Any, ...], metas: tuple[Any, ...]) -> _Conv:
    """A generic value: any of bool / int / float / ndarray named in the union."""
    allow_bool, allow_int = bool in args, int in args
    allow_float, allow_array = float in args, np.ndarray in args
    int_conv = _int_conv(metas)
    float_conv = _float_conv(metas + (AllowNonFinite(),))
    array_conv = _array_conv(ArraySpec(finite=False))

    def conv(v: Any, wire: bool) -> Any:
        if isinstance(v, bool | np.bool_):
            if allow_bool:
                return bool(v)
        elif isinstance(v, int | np.integer):
            if allow_int:
                return int_conv(v, wire)
            if allow_float:
                return float_conv(v, wire)
        elif isinstance(v, float | np.floating):
            if allow_float:
                return float_conv(v, wire)
        elif (isinstance(v, dict) if wire else isinstance(v, np.ndarray)) and allow_array:
            return array_conv(v, wire)
        raise FieldError(f"unexpected {type(v).__name__} value")

    return conv


def _tuple_conv(item: _Conv, metas: tuple[Any, ...]) -> _Conv:
    limit = next((m.n for m in metas if isinstance(m, MaxLen)), None)

    def conv(v: Any, wire: bool) -> tuple[Any, ...]:
        if not isinstance(v, list | tuple):
            raise FieldError(f"expected a list, got {type(v).__name__}")
        if limit is not None and len(v) > limit:
            raise FieldError(f"more than {limit} items")
        out = []
        for i, x in enumerate(v):
            try:
                out.append(item(x, wire))
            except FieldError as e:
                raise FieldError(f"[{i}]: {e}") from None
        return tuple(out)

    return conv


def _dict_conv(value: _Conv) -> _Conv:
    def conv(v: Any, wire: bool) -> dict[str, Any]:
        if not isinstance(v, Mapping):
            raise FieldError(f"expected a map, got {type(v).__name__}")
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                raise FieldError(f"map key {k!r} is not a str")
            try:
                out[k] = value(x, wire)
            except FieldError as e:
                raise FieldError(f"[{k[:32]!r}]: {e}") from None
        return out

    return conv


def _nested_conv(cls: type[Message]) -> _Conv:
    def conv(v: Any, wire: bool) -> Message:
        if wire:
            if not isinstance(v, dict):
                raise FieldError(f"expected a {cls.TYPE} map, got {type(v).__name__}")
            try:
                return _body_from_wire(cls, v)
            except WireError as e:
                raise FieldError(str(e)) from None
            except (ValueError, TypeError) as e:
                raise FieldError(f"invalid {cls.TYPE}: {e}") from None
        if type(v) is not cls:
            raise FieldError(f"expected {cls.__name__}, got {type(v).__name__}")
        return v

    return conv
