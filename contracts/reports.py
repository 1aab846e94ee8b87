"""What each role's report at its end may hold: every field with a type and a bound (pure).

A report travels as a Report (contracts/messages.py) whose body is a map; the orchestrator turns the
bodies into results.json's counts. A process of the run holds the run's token, so a broken or
compromised one can put any map there; `checked(role, body)` is the one door through which a body
reaches the counts: each known field of the role is checked against its type and bound, an unknown
field is dropped, and what was wrong is returned, naming the field, the value and what is expected.
The orchestrator then ends the run as incomplete naming the process (orchestrator/engines/collector.py), instead
of crashing on a string where a count belongs or writing a count no run can produce.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from etswarm.contracts.errors import EtswarmError

COUNT_BOUND = 1 << 53  # counts above this are no count of a run (and no longer exact as floats in JSON)
SECONDS_BOUND = 1e9  # cpu_s, max_lag_s
CATEGORIES = ("inter_agent", "sensing", "actuation", "barrier", "telemetry")
DEPTH_BOUND = 8  # nesting of a model's own plant checks
ITEMS_BOUND = 100_000  # values in a model's own plant checks

Check = Callable[[Any, str], Any]  # (value, field path) -> the value to keep; raises Wrong


class Wrong(EtswarmError, ValueError):
    """A report's field that is not of its type or out of its bound (caught here, returned as a violation)."""


def _count(value: Any, where: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < COUNT_BOUND:
        raise Wrong(f"field {where}: expected a count 0..2^53, found {_short(value)}")
    return value


def _maybe_count(value: Any, where: str) -> int | None:
    return None if value is None else _count(value, where)


def _seconds(value: Any, where: str) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not (math.isfinite(value) and 0 <= value < SECONDS_BOUND):
        raise Wrong(f"field {where}: expected a finite number of seconds 0..1e9, found {_short(value)}")
    return float(value)


def _counts_by(key_check: Callable[[Any], bool], what: str, size: int = 100_000) -> Check:
    def check(value: Any, where: str) -> dict[Any, int]:
        if not isinstance(value, dict) or len(value) > size:
            raise Wrong(f"field {where}: expected a map of {what} to counts, found {_short(value)}")
        for k in value:
            if not key_check(k):
                raise Wrong(f"field {where}: expected {what} as keys, found {_short(k)}")
        return {k: _count(v, f"{where}.{k}") for k, v in value.items()}
    return check


def _name(k: Any) -> bool:
    return isinstance(k, str) and 0 < len(k) <= 256


def _agent(k: Any) -> bool:
    return isinstance(k, int) and not isinstance(k, bool) and 0 <= k < (1 << 31)


PUBLISHES = {"plant": ("sensing", "barrier", "telemetry"), "netem": ("inter_agent", "barrier"),
             "agent": ("inter_agent", "actuation", "barrier")}  # what each role puts: a count of another is no count of its


def _published(role: str) -> Check:
    mine = PUBLISHES[role]
    return _counts_by(lambda k: k in mine, f"the categories {'an' if role[0] in 'aeiou' else 'a'} {role} publishes ({', '.join(mine)})")


def _received(value: Any, where: str) -> dict[str, dict[str, int]]:
    """The plant's count of what it received: {"actuation": {host: n}}."""
    if not isinstance(value, dict) or set(value) - {"actuation"}:
        raise Wrong(f"field {where}: expected {{\"actuation\": {{host: count}}}}, found {_short(value)}")
    return {"actuation": _counts_by(_name, "host names", size=1 << 20)(value.get("actuation", {}), f"{where}.actuation")}


def _agents(value: Any, where: str) -> list[int]:
    if not isinstance(value, list) or len(value) > (1 << 20) or not all(_agent(i) for i in value):
        raise Wrong(f"field {where}: expected a list of agent ids, found {_short(value)}")
    return value


def _per_link(value: Any, where: str) -> dict[str, dict[str, Any]]:
    if not isinstance(value, dict) or len(value) > (1 << 22) or not all(_name(k) for k in value):
        raise Wrong(f"field {where}: expected a map of links \"i->j\" to their counts, found {_short(value)}")
    out = {}
    for link, counts in value.items():
        at = f"{where}.{link}"
        if not isinstance(counts, dict):
            raise Wrong(f"field {at}: expected the link's counts, found {_short(counts)}")
        kept: dict[str, Any] = {key: _count(counts.get(key), f"{at}.{key}") for key in ("sent", "delivered", "dropped", "delayed", "duplicated")}
        kept["dropped_by"] = _counts_by(_name, "drop causes", 16)(counts.get("dropped_by"), f"{at}.dropped_by")
        out[link] = kept
    return out


def _link_drops(value: Any, where: str) -> dict[str, dict[str, int]]:
    if not isinstance(value, dict) or not all(_name(k) for k in value):
        raise Wrong(f"field {where}: expected a map of links to drop causes, found {_short(value)}")
    return {link: _counts_by(_name, "drop causes", 16)(causes, f"{where}.{link}") for link, causes in value.items()}


def _events(value: Any, where: str) -> dict[str, bytes]:
    if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, bytes) for k, v in value.items()):
        raise Wrong(f"field {where}: expected packed event columns, found {_short(value)}")
    return value


def _plain(value: Any, where: str) -> Any:
    """A model's own plant checks: plain data (maps with string keys, lists, strings, numbers, booleans,
    None), at most DEPTH_BOUND deep and ITEMS_BOUND values."""
    seen = [0]

    def walk(v: Any, depth: int, at: str) -> Any:
        seen[0] += 1
        if seen[0] > ITEMS_BOUND:
            raise Wrong(f"field {where}: expected at most {ITEMS_BOUND:,} values")
        if depth > DEPTH_BOUND:
            raise Wrong(f"field {at}: expected plain data at most {DEPTH_BOUND} deep")
        if v is None or isinstance(v, (bool, str)) or (isinstance(v, int) and abs(v) < COUNT_BOUND):
            return v
        if isinstance(v, float):
            return v
        if isinstance(v, list):
            return [walk(x, depth + 1, f"{at}[]") for x in v]
        if isinstance(v, dict) and all(isinstance(k, str) for k in v):
            return {k: walk(x, depth + 1, f"{at}.{k}") for k, x in v.items()}
        raise Wrong(f"field {at}: expected plain data (maps, lists, strings, numbers), found {_short(v)}")

    return walk(value, 0, where)


def _megabytes(value: Any, where: str) -> float | None:
    if value is None:
        return None
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not (math.isfinite(value) and 0 <= value < 1e9):
        raise Wrong(f"field {where}: expected a finite number of megabytes, found {_short(value)}")
    return float(value)


COMMON: dict[str, Check] = {"cpu_s": _seconds, "max_rss_mb": _megabytes, "decode_errors": _counts_by(_name, "keys")}
FIELDS: dict[str, dict[str, Check]] = {
    "plant": {**COMMON, "published": _published("plant"), "leader_feed": _count, "rounds": _count, "predictions_checked": _count,
              "late_samples": _count, "missing_inputs": _count, "max_lag_s": _seconds, "received": _received,
              "checks": lambda v, w: None if v is None else _plain(v, w)},
    "netem": {**COMMON, "published": _published("netem"), "links": _per_link, "events": _events},
    "agent": {**COMMON, "published": _published("agent"), "agents": _agents, "applied": _count, "skipped_samples": _count, "samples_run_ahead": _maybe_count,
              "samples_rewound": _maybe_count, "stale": _counts_by(_agent, "agent ids"), "link_drops": _link_drops},
}


def checked(role: str, body: Any) -> tuple[dict[str, Any], list[str]]:
    """(the body with only its well-formed known fields, what was wrong with the others)."""
    fields = FIELDS.get(role)
    if fields is None:
        return {}, [f"a report of role {_short(role)}, not one of {', '.join(FIELDS)}"]
    if not isinstance(body, dict):
        return {}, [f"a report body that is {_short(body)}, not a map"]
    out: dict[str, Any] = {}
    wrong: list[str] = []
    for key, value in body.items():
        check = fields.get(key) if isinstance(key, str) else None
        if check is None:
            wrong.append(f"field {_short(key)}: not a field of a {role} report ({', '.join(fields)})")
            continue
        try:
            out[key] = check(value, key)
        except Wrong as exc:
            wrong.append(str(exc))
        except RecursionError:
            wrong.append(f"field {key}: nested too deep")
    return out, wrong


def _short(value: Any) -> str:
    try:
        text = repr(value)
    except (RecursionError, ValueError):
        text = f"a {type(value).__name__}"
    return text if len(text) <= 60 else text[:57] + "..."
