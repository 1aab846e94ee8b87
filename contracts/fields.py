"""Typed readers for raw TOML values that record a Problem instead of raising.

Each reader takes the raw table, the key, the key path for messages and a list to append problems to,
and returns the converted value or None when it is missing or wrong.
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from etswarm.contracts.errors import Problem

Table = Mapping[str, Any]
_MISSING = object()


def join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def did_you_mean(value: Any, choices: Any) -> str:
    """"did you mean 'estimate'? " for a string close to one of `choices`, else ""."""
    if not isinstance(value, str):
        return ""
    close = difflib.get_close_matches(value, sorted(map(str, choices)), n=1, cutoff=0.6)
    return f"did you mean {close[0]!r}? " if close else ""


def check_keys(table: Table, path: str, allowed: set[str], required: set[str], out: list[Problem]) -> None:
    """Unknown keys and missing required keys of one table."""
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), sorted(allowed), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}? " if close else ""
            out.append(Problem(join(path, key), table[key], f"unknown key; {hint}allowed keys here: {', '.join(sorted(allowed))}"))
    for key in sorted(required):
        if key not in table:
            out.append(Problem(join(path, key), "<missing>", "required key is missing"))


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def number(table: Table, key: str, path: str, out: list[Problem], *, default: Any = _MISSING,
           check: Callable[[float], bool] | None = None, expected: str = "a finite number") -> float | None:
    value = table.get(key, _MISSING)
    if value is _MISSING:
        return None if default is _MISSING else default
    if not is_number(value) or (check is not None and not check(float(value))):
        out.append(Problem(join(path, key), value, expected))
        return None
    return float(value)


def integer(table: Table, key: str, path: str, out: list[Problem], *, default: Any = _MISSING,
            minimum: int | None = None) -> int | None:
    value = table.get(key, _MISSING)
    if value is _MISSING:
        return None if default is _MISSING else default
    if not isinstance(value, int) or isinstance(value, bool) or (minimum is not None and value < minimum):
        bound = f" >= {minimum}" if minimum is not None else ""
        out.append(Problem(join(path, key), value, f"an integer{bound}"))
        return None
    return value


def boolean(table: Table, key: str, path: str, out: list[Problem], *, default: Any = _MISSING) -> bool | None:
    value = table.get(key, _MISSING)
    if value is _MISSING:
        return None if default is _MISSING else default
    if not isinstance(value, bool):
        out.append(Problem(join(path, key), value, "true or false"))
        return None
    return value


def string(table: Table, key: str, path: str, out: list[Problem], *, default: Any = _MISSING,
           choices: tuple[str, ...] | None = None) -> str | None:
    value = table.get(key, _MISSING)
    if value is _MISSING:
        return None if default is _MISSING else default
    if not isinstance(value, str) or (choices is not None and value not in choices):
        expected = f"{did_you_mean(value, choices)}one of {', '.join(repr(c) for c in choices)}" if choices else "a string"
        out.append(Problem(join(path, key), value, expected))
        return None
    return value


def matrix(value: Any, path: str, out: list[Problem], *, name: str) -> np.ndarray | None:
    """A list of equal-length rows of finite numbers, as a float array of 2 dimensions."""
    if (not isinstance(value, list) or not value
            or not all(isinstance(row, list) and row and all(is_number(v) for v in row) for row in value)):
        out.append(Problem(path, value, f"matrix {name} as a non-empty list of rows of finite numbers"))
        return None
    widths = {len(row) for row in value}
    if len(widths) != 1:
        out.append(Problem(path, value, f"matrix {name} with rows of equal length (found lengths {sorted(widths)})"))
        return None
    return np.array(value, dtype=float)


def vector(value: Any, path: str, out: list[Problem], *, length: int | None, name: str) -> np.ndarray | None:
    if not isinstance(value, list) or not value or not all(is_number(v) for v in value):
        out.append(Problem(path, value, f"{name} as a non-empty list of finite numbers"))
        return None
    if length is not None and len(value) != length:
        out.append(Problem(path, value, f"{name} of length {length} (the state dimension n of dynamics.A), found {len(value)}"))
        return None
    return np.array(value, dtype=float)


def table(raw: Table, key: str, path: str, out: list[Problem], *, required: bool) -> Table | None:
    value = raw.get(key, _MISSING)
    if value is _MISSING:
        if required and not any(p.path == join(path, key) and p.value == "<missing>" for p in out):  # said once
            out.append(Problem(join(path, key), "<missing>", "required table is missing"))
        return None
    if not isinstance(value, dict):
        out.append(Problem(join(path, key), value, "a table"))
        return None
    return value
