"""Bounded field types: every field of a message decoded by schema has a type and a bound.

The role messages of contracts/messages.py have hand-written decoders in contracts/codec.py (they are
hot and columnar). The lab's messages (contracts/lab.py: daemon requests and replies, site-router
notices) are rare and many-shaped, so each declares its fields here, one `Field` per field, and
contracts/codec.py encodes and decodes them from that declaration: a value of the wrong type, out of
its bound, too long or missing raises DecodeError naming the field, so no payload can crash the
process that reads it.
"""
from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass
from typing import Any, ClassVar, Protocol

from etswarm.contracts.errors import EtswarmError


class DecodeError(EtswarmError, ValueError):
    """A payload off the wire that is not a message of this schema: dropped and counted, never raised past a bus."""


class Field(Protocol):
    def load(self, value: Any, where: str) -> Any:
        """The checked value of a decoded field (DecodeError naming `where` otherwise)."""

    def dump(self, value: Any) -> Any:
        """What msgpack encodes for the value."""


def _found(value: Any) -> str:
    return f"{value!r:.60}"


@dataclass(frozen=True)
class Text:
    """A string of at most `longest` characters, one of `choices`, or matching `pattern`."""

    longest: int = 200
    choices: tuple[str, ...] | None = None
    pattern: str | None = None
    what: str = "a string"

    def load(self, value: Any, where: str) -> str:
        if (not isinstance(value, str) or len(value) > self.longest or (self.choices is not None and value not in self.choices)
                or (self.pattern is not None and not re.fullmatch(self.pattern, value))):
            expected = f"one of {', '.join(self.choices)}" if self.choices else f"{self.what} of at most {self.longest} characters"
            raise DecodeError(f"{where}: expected {expected}, found {_found(value)}")
        return value

    def dump(self, value: Any) -> Any:
        return value


@dataclass(frozen=True)
class Blob:
    """Bytes, at most `longest` of them."""

    longest: int

    def load(self, value: Any, where: str) -> bytes:
        if not isinstance(value, bytes) or len(value) > self.longest:
            raise DecodeError(f"{where}: expected at most {self.longest} bytes, found {type(value).__name__} {_found(value)[:40]}")
        return value

    def dump(self, value: Any) -> Any:
        return value


NAME = Text(64, pattern=r"[A-Za-z0-9_-]{1,64}", what="a name of letters, digits, '_' or '-'")  # contracts/keys.py check_name
HEX = Text(64, pattern=r"[0-9a-f]{1,64}", what="lowercase hex")


@dataclass(frozen=True)
class Int:
    low: int = 0
    high: int = 1 << 31  # exclusive

    def load(self, value: Any, where: str) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or not self.low <= value < self.high:
            raise DecodeError(f"{where}: expected an integer >= {self.low} and below {self.high}, found {_found(value)}")
        return value

    def dump(self, value: Any) -> Any:
        return value


@dataclass(frozen=True)
class Real:
    """A finite number in [low, high]; an integer on the wire is taken as a float."""

    low: float = -math.inf
    high: float = math.inf

    def load(self, value: Any, where: str) -> float:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or not self.low <= value <= self.high:
            raise DecodeError(f"{where}: expected a finite number from {self.low:g} to {self.high:g}, found {_found(value)}")
        return float(value)

    def dump(self, value: Any) -> Any:
        return value


@dataclass(frozen=True)
class Maybe:
    """The inner field, or nil."""

    inner: Field

    def load(self, value: Any, where: str) -> Any:
        return None if value is None else self.inner.load(value, where)

    def dump(self, value: Any) -> Any:
        return None if value is None else self.inner.dump(value)


@dataclass(frozen=True)
class Seq:
    """At most `longest` items of the inner field, as a tuple."""

    inner: Field
    longest: int = 10_000

    def load(self, value: Any, where: str) -> tuple[Any, ...]:
        if not isinstance(value, list) or len(value) > self.longest:
            raise DecodeError(f"{where}: expected a list of at most {self.longest} items, found {_found(value)}")
        return tuple(self.inner.load(v, f"{where}[{i}]") for i, v in enumerate(value))

    def dump(self, value: Any) -> Any:
        return [self.inner.dump(v) for v in value]


@dataclass(frozen=True)
class Table:
    """A map of at most `longest` entries, keys and values each checked."""

    key: Field
    value: Field
    longest: int = 10_000

    def load(self, value: Any, where: str) -> dict[Any, Any]:
        if not isinstance(value, dict) or len(value) > self.longest:
            raise DecodeError(f"{where}: expected a map of at most {self.longest} entries, found {_found(value)}")
        return {self.key.load(k, f"{where} key"): self.value.load(v, f"{where}[{k!r:.40}]") for k, v in value.items()}

    def dump(self, value: Any) -> Any:
        return {self.key.dump(k): self.value.dump(v) for k, v in value.items()}


@dataclass(frozen=True)
class Plain:
    """Plain data (maps with string keys, or with integer keys below 2^31 too where `integer_keys`; lists,
    strings, floats (inf and nan too), integers of magnitude below `integers`, booleans, nil), at most
    `depth` deep and `items` values in all: a model's own checks, a scenario's tables, an agent's
    configuration."""

    depth: int
    items: int
    integers: int = 1 << 53
    integer_keys: bool = False

    def load(self, value: Any, where: str) -> Any:
        seen = [0]

        def walk(v: Any, depth: int, at: str) -> Any:
            seen[0] += 1
            if seen[0] > self.items:
                raise DecodeError(f"{where}: expected at most {self.items:,} values")
            if depth > self.depth:
                raise DecodeError(f"{at}: expected plain data at most {self.depth} deep")
            if v is None or isinstance(v, (bool, str, float)) or (isinstance(v, int) and abs(v) < self.integers):
                return v
            if isinstance(v, list):
                return [walk(x, depth + 1, f"{at}[]") for x in v]
            if isinstance(v, dict) and all(isinstance(k, str) or (self.integer_keys and type(k) is int and abs(k) < 1 << 31) for k in v):
                return {k: walk(x, depth + 1, f"{at}[{k!r}]") for k, x in v.items()}
            raise DecodeError(f"{at}: expected plain data (maps, lists, strings, numbers), found {_found(v)}")

        return walk(value, 0, where)

    def dump(self, value: Any) -> Any:
        return value


class Declared(Protocol):
    """A dataclass whose fields are declared for the wire: FIELDS names a Field per dataclass field."""

    FIELDS: ClassVar[Mapping[str, Field]]


@dataclass(frozen=True)
class Of:
    """A nested declared dataclass, as a map of its fields."""

    cls: type

    def load(self, value: Any, where: str) -> Any:
        return load(self.cls, value, where)

    def dump(self, value: Any) -> Any:
        return dump(value)


def load(cls: type, value: Any, where: str = "message") -> Any:
    """An instance of the declared dataclass `cls` from a decoded map: every field present, checked, and
    no other key."""
    declared: Mapping[str, Field] = cls.FIELDS  # type: ignore[attr-defined]
    if not isinstance(value, dict):
        raise DecodeError(f"{where}: expected a map, found {_found(value)}")
    extra = [k for k in value if k not in declared and k not in ("v", "k")]
    if extra:
        raise DecodeError(f"{where}: unknown field {extra[0]!r:.40}; expected {', '.join(declared)}")
    missing = [name for name in declared if name not in value]
    if missing:
        raise DecodeError(f"{where}: field {missing[0]!r} is missing")
    return cls(**{name: f.load(value[name], f"field {name!r}" if where == "message" else f"{where}.{name}") for name, f in declared.items()})


def dump(message: Any) -> dict[str, Any]:
    """The map of a declared dataclass's fields."""
    declared: Mapping[str, Field] = type(message).FIELDS
    return {name: f.dump(getattr(message, name)) for name, f in declared.items()}


def check_declared(cls: type) -> type:
    """A class decorator: the dataclass's fields and its FIELDS agree (a declaration cannot drift)."""
    assert is_dataclass(cls), cls
    names = [f.name for f in fields(cls)]
    declared = list(cls.FIELDS)  # type: ignore[attr-defined]
    if names != declared:
        raise TypeError(f"{cls.__name__}: fields {names} but FIELDS declares {declared}")
    return cls
