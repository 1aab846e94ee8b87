"""The one wire encoding of contracts/messages.py: msgpack maps with a schema version and a kind tag.

`encode(message)` gives bytes; `decode(payload)` gives the typed message back, every field checked for
its type, or raises DecodeError (never anything else): a payload off the wire can be dropped and
counted, never crash a process. Floats travel as IEEE doubles, so a state decodes bit for bit.
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from typing import Any

import msgpack
import numpy as np
from etswarm.contracts import bounded
from etswarm.contracts.bounded import DecodeError
from etswarm.contracts.columns import BroadcastColumns, DeliveryColumns, delivery_columns
from etswarm.contracts.lab import LAB_KINDS, LabMessage
from etswarm.contracts.messages import (
    CONTROLS,
    KINDS,
    Actuate,
    Advance,
    Advances,
    Ahead,
    Broadcast,
    Broadcasts,
    Config,
    Control,
    Delivery,
    Inputs,
    InputsBatch,
    Message,
    Refusal,
    Report,
    Round,
    Routed,
    Sense,
    Telemetries,
    Telemetry,
)
from etswarm.contracts.reports import REPORTS, loaded
from etswarm.contracts.role_config import RoleConfig
from etswarm.contracts.rows import SMALL, Rows

# 3: Control and Report carry the run's capability token; 4: vectors by agent as columns (_vecs); 5: the lab's messages;
# 6: integer columns and per-agent counts as int32 binaries; 7: report and configuration bodies as declared types
# (contracts/reports.py, contracts/role_config.py)
VERSION = 7

__all__ = ["DecodeError", "decode", "encode"]


# -- field checks (each raises DecodeError naming the field) -----------------------------------------
INT_BOUND = 1 << 31  # samples, agent ids and sequence numbers of a run are below it (the event record holds them as int32)


def _int(msg: dict[Any, Any], key: str, low: int = 0, high: int = INT_BOUND) -> int:
    value = msg.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value < high:
        raise DecodeError(f"field {key!r}: expected an integer >= {low} and below {high}, found {value!r:.60}")
    return value


def _str(msg: dict[Any, Any], key: str, choices: tuple[str, ...] | None = None) -> str:
    value = msg.get(key)
    if not isinstance(value, str) or (choices is not None and value not in choices):
        raise DecodeError(f"field {key!r}: expected {'one of ' + ', '.join(choices) if choices else 'a string'}, found {value!r:.60}")
    return value


def _vec(value: Any, where: str) -> np.ndarray:
    """A state or input: a non-empty list of numbers. inf and nan pass: a diverging run's true states
    leave the floating-point range, and the plant's telemetry must carry them for the orchestrator to
    end the run as diverged (a broadcast dropped here would leave netem waiting for it)."""
    if not isinstance(value, list) or not value or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise DecodeError(f"{where}: expected a non-empty list of numbers, found {value!r:.60}")
    return np.array(value, dtype=float)


def _map(msg: dict[Any, Any], key: str, value_of: Callable[[Any, str], Any], key_type: type = int) -> dict[Any, Any]:
    value = msg.get(key)
    if not isinstance(value, dict):
        raise DecodeError(f"field {key!r}: expected a map, found {value!r:.60}")
    out = {}
    for k, v in value.items():
        if not isinstance(k, key_type) or isinstance(k, bool) or (isinstance(k, int) and k < 0):
            raise DecodeError(f"field {key!r}: expected {key_type.__name__} keys, found {k!r:.60}")
        out[k] = value_of(v, f"field {key!r}[{k!r}]")
    return out


def _count(value: Any, where: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise DecodeError(f"{where}: expected a count >= 0, found {value!r:.60}")
    return value


def _counts_body(counts: Mapping[int, int]) -> dict[str, Any] | Mapping[int, int]:
    """Counts by agent id: a map up to SMALL of them, else two integer columns (ids, counts)."""
    if len(counts) <= SMALL:
        return counts
    return {"i": _int_bytes(np.fromiter(counts.keys(), dtype=np.int64, count=len(counts))),
            "n": _int_bytes(np.fromiter(counts.values(), dtype=np.int64, count=len(counts)))}


def _counts(msg: dict[Any, Any], key: str) -> dict[int, int]:
    """Counts by agent id in either form of `_counts_body`: ids distinct, counts >= 0."""
    value = msg.get(key)
    if isinstance(value, dict) and set(value) == {"i", "n"} and not any(isinstance(k, int) for k in value):
        where = f"field {key!r}"
        ids = _ids(value, where)
        return dict(zip(ids.tolist(), _ints(value, "n", where, len(ids)).tolist(), strict=True))
    return _map(msg, key, _count)


MAX_WIDTH = 1 << 16  # the longest state or input vector a columnar map may claim


def _vecs(states: Mapping[int, np.ndarray]) -> dict[str, Any] | dict[int, list[float]]:
    """Vectors by agent id. Vectors of one length travel as columns: the ids, the length and the
    float64 values of all of them as one little-endian binary (one msgpack object for 256 agents instead
    of 256 lists); others as a map of lists."""
    if isinstance(states, Rows) and len(states) > SMALL:
        matrix = states.matrix
    else:
        vectors = list(states.values())
        if len(vectors) <= SMALL or any(np.ndim(x) != 1 or len(x) != len(vectors[0]) for x in vectors):
            return {i: np.asarray(x, dtype=float).tolist() for i, x in states.items()}
        matrix = np.array(vectors, dtype=float)
    ids = list(states.ids) if isinstance(states, Rows) else list(states.keys())
    return {"i": _int_bytes(np.asarray(ids, dtype=np.int64)), "w": int(matrix.shape[1]), "v": np.ascontiguousarray(matrix, dtype="<f8").tobytes()}


def _vec_map(msg: dict[Any, Any], key: str) -> Mapping[int, np.ndarray]:
    """A map of vectors by agent id, in either form of `_vecs`; the columnar one decodes to Rows."""
    value = msg.get(key)
    if isinstance(value, dict) and set(value) == {"i", "w", "v"} and not any(isinstance(k, int) for k in value):
        width, data = value["w"], value["v"]
        ids = _ids(value, f"field {key!r}").tolist()
        if not isinstance(width, int) or isinstance(width, bool) or not 1 <= width <= MAX_WIDTH:
            raise DecodeError(f"field {key!r}.w: expected a vector length 1..{MAX_WIDTH}, found {width!r:.60}")
        if not isinstance(data, bytes) or len(data) != 8 * width * len(ids):
            raise DecodeError(f"field {key!r}.v: expected {8 * width * len(ids)} bytes of float64, "
                              f"found {len(data) if isinstance(data, bytes) else type(data).__name__}")
        matrix = np.frombuffer(data, dtype="<f8").astype(float).reshape(len(ids), width)  # a copy: writable, native order
        matrix.flags.writeable = False
        return Rows(tuple(ids), matrix)
    return _map(msg, key, _vec)


# -- one encoder and one decoder per message type ----------------------------------------------------
def _broadcast_body(b: Broadcast) -> dict[str, Any]:
    return {"s": b.sender, "n": b.sample, "q": b.seq, "kind": b.kind, "x": b.state.tolist()}


def _broadcast(m: dict[Any, Any]) -> Broadcast:
    return Broadcast(_int(m, "s"), _int(m, "n"), _int(m, "q"), _str(m, "kind", KINDS), _vec(m.get("x"), "field 'x'"))


def _body(message: Message | LabMessage) -> tuple[str, dict[str, Any]]:
    lab = LAB_KINDS.get(type(message))
    if lab is not None:  # contracts/lab.py: each field declared with its type and bound
        return lab, bounded.dump(message)
    if isinstance(message, Broadcast):
        return "bcast", _broadcast_body(message)
    if isinstance(message, Broadcasts):
        if not len(message.items):
            return "bcasts", {"n": message.sample, "h": message.host, "b": []}
        c = BroadcastColumns.of(message.sample, message.items, len(message.items[0].state))
        return "bcasts", {"n": message.sample, "h": message.host, "bc": {"s": _int_bytes(c.senders), "q": _int_bytes(c.seqs),
                                                                        "k": _int_bytes(c.kinds), **_matrix(c.states)}}
    if isinstance(message, Delivery):
        return "dlv", {"r": message.receiver, "due": message.due, **_broadcast_body(message.broadcast)}
    if isinstance(message, Sense):
        return "sense", {"n": message.sample, "x": _vecs(message.states), "L": _vecs(message.leaders)}
    if isinstance(message, Actuate):
        return "actuate", {"n": message.sample, "h": message.host, "u": _vecs(message.inputs), "c": _counts_body(message.counts),
                           "final": message.final}
    if isinstance(message, Round):
        return "round", {"n": message.sample, "c": message.counts}
    if isinstance(message, Routed):
        body: dict[str, Any] = {"n": message.sample, "c": _counts_body(message.counts), "due": list(message.due)}
        if len(message.deliveries):
            d = delivery_columns(message.deliveries, len(message.deliveries[0].broadcast.state))
            body["dc"] = {"r": _int_bytes(d.receivers), "s": _int_bytes(d.senders), "q": _int_bytes(d.seqs), "k": _int_bytes(d.kinds),
                          "t": _int_bytes(d.sent), "due": _int_bytes(d.due), **_matrix(d.states)}
        if message.tight:
            body["tight"] = list(message.tight)
        if message.sensed:
            body["xs"] = _vecs(message.sensed)
        if message.asks:
            body["asks"] = list(message.asks)
        return "routed", body
    if isinstance(message, Telemetry):
        return "telemetry", _telemetry_body(message)
    if isinstance(message, Telemetries):
        return "telemetries", {"items": [_telemetry_body(t) for t in message.items]}
    if isinstance(message, Ahead):
        ahead: dict[str, Any] = {"a": message.after, "h": message.host, "next": message.next, "b": [_broadcast_body(b) for b in message.broadcasts]}
        if message.states:
            ahead["x"] = _vecs(message.states)
        return "ahead", ahead
    if isinstance(message, InputsBatch):
        return "inputs_batch", {"h": message.host, "items": [_inputs_body(m) for m in message.items]}
    if isinstance(message, Advances):
        return "advances", {"items": [_advance_body(m) for m in message.items]}
    if isinstance(message, Control):
        return message.kind, {"why": message.why, "t": message.token}
    if isinstance(message, Report):
        return "report", {"role": message.role, "name": message.name, "body": bounded.dump(message.body), "t": message.token}
    if isinstance(message, Config):
        return "config", {"body": bounded.dump(message.body), "await": [list(a) for a in message.awaits]}
    if isinstance(message, Refusal):
        return "error", {"why": message.why}
    raise TypeError(f"not an etswarm message: {type(message).__name__}")


def _inputs_body(m: Inputs) -> dict[str, Any]:
    return {"a": m.after, "h": m.host, "u": {i: [since, u.tolist()] for i, (since, u) in m.inputs.items()},
            "p": {i: [k, x.tolist()] for i, (k, x) in m.predicted.items()}}


def _advance_body(m: Advance) -> dict[str, Any]:
    return {"n": m.sample, "c": m.counts, "r": list(m.reports)}


def _items(m: dict[Any, Any]) -> list[dict[Any, Any]]:
    items = m.get("items")
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        raise DecodeError(f"field 'items': expected a list of maps, found {items!r:.60}")
    return items


def _telemetry_body(t: Telemetry) -> dict[str, Any]:
    return {"n": t.sample, "x": _vecs(t.states), "b": t.broadcasts_before}


def _telemetry(m: dict[Any, Any]) -> Telemetry:
    return Telemetry(_int(m, "n"), _vec_map(m, "x"), _int(m, "b", high=1 << 62))


def _telemetries(m: dict[Any, Any]) -> Telemetries:
    items = m.get("items")
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        raise DecodeError(f"field 'items': expected a list of telemetry maps, found {items!r:.60}")
    return Telemetries(tuple(_telemetry(t) for t in items))


def _rows(value: Any, where: str) -> tuple[int, np.ndarray]:
    """[since, rows]: inputs over samples since, since + 1, ... (one non-empty row of numbers each)."""
    if not isinstance(value, list) or len(value) != 2 or not isinstance(value[1], list):
        raise DecodeError(f"{where}: expected [sample, rows], found {value!r:.60}")
    since = _count(value[0], f"{where}[0]")
    rows = [_vec(row, f"{where}[1]") for row in value[1]]
    if rows and any(r.shape != rows[0].shape for r in rows):
        raise DecodeError(f"{where}: rows of different lengths")
    return since, np.array(rows, dtype=float).reshape(len(rows), rows[0].shape[0] if rows else 0)


def _at(value: Any, where: str) -> tuple[int, np.ndarray]:
    if not isinstance(value, list) or len(value) != 2:
        raise DecodeError(f"{where}: expected [sample, state], found {value!r:.60}")
    return _count(value[0], f"{where}[0]"), _vec(value[1], f"{where}[1]")


def _ahead(m: dict[Any, Any]) -> Ahead:
    broadcasts = m.get("b")
    if not isinstance(broadcasts, list) or not all(isinstance(b, dict) for b in broadcasts):
        raise DecodeError(f"field 'b': expected a list of broadcasts, found {broadcasts!r:.60}")
    return Ahead(_int(m, "a"), _str(m, "h"), _int(m, "next"), tuple(_broadcast(b) for b in broadcasts), _vec_map(m, "x") if "x" in m else {})


def _matrix(states: np.ndarray) -> dict[str, Any]:
    return {"w": int(states.shape[1]), "x": np.ascontiguousarray(states, dtype="<f8").tobytes()}


SHORT_COLUMN = 32  # up to this many integers, a column is packed and unpacked by struct: the same bytes, a few us less


def _int_bytes(column: np.ndarray) -> bytes:
    """An integer column as one little-endian int32 binary, decoded and bounded as a whole, not number
    by number (every value of a column is an id, a sample, a sequence number or a kind: 0 <= v < 2^31).
    A short column (a round's few deliveries, the common case) goes through a list: numpy's min, max and
    conversion cost about 4.5 us a column whatever its length, struct about 1.2 us for one value."""
    values = column.tolist() if len(column) <= SHORT_COLUMN else None
    if values is not None:
        low, high = (min(values), max(values)) if values else (0, 0)
    else:
        low, high = int(column.min()), int(column.max())
    if not (0 <= low and high < INT_BOUND):
        raise ValueError(f"a column of integers from {low} to {high}: expected each in 0 .. 2^31 - 1")
    return struct.pack(f"<{len(values)}i", *values) if values is not None else np.ascontiguousarray(column, dtype="<i4").tobytes()


def _ints(table: dict[Any, Any], key: str, where: str, count: int | None, high: int | None = None) -> np.ndarray:
    """An integer column of `_int_bytes`: `count` of them (any number if None), each >= 0 and below `high` (2^31 if None)."""
    value, top = table.get(key), high if high is not None else INT_BOUND
    column = None
    if isinstance(value, bytes) and len(value) % 4 == 0 and (count is None or len(value) == 4 * count):
        if len(value) <= 4 * SHORT_COLUMN:  # (as _int_bytes: struct for a short column)
            values = struct.unpack(f"<{len(value) // 4}i", value)
            if not values or (min(values) >= 0 and max(values) < top):
                column = np.array(values, dtype=np.int64)
        else:
            column = np.frombuffer(value, dtype="<i4").astype(np.int64)  # a copy: writable, native order
            if not (int(column.min()) >= 0 and int(column.max()) < top):
                column = None
    if column is None:
        expected = f"{count} integers" if count is not None else "integers"
        found = f"{len(value)} bytes" if isinstance(value, bytes) else f"{value!r:.60}"
        raise DecodeError(f"{where}.{key}: expected {expected} >= 0 and below {top} as little-endian int32 bytes, found {found}")
    return column


def _ids(table: dict[Any, Any], where: str) -> np.ndarray:
    """The agent ids of a columnar map (`table["i"]`), each once."""
    ids = _ints(table, "i", where, None)
    if len(np.unique(ids)) != len(ids):
        raise DecodeError(f"{where}.i: an agent id twice in {ids.tolist()!r:.60}")
    return ids


def _states_of(table: dict[Any, Any], where: str, count: int) -> np.ndarray:
    width, data = table.get("w"), table.get("x")
    if not isinstance(width, int) or isinstance(width, bool) or not 1 <= width <= MAX_WIDTH:
        raise DecodeError(f"{where}.w: expected a vector length 1..{MAX_WIDTH}, found {width!r:.60}")
    if not isinstance(data, bytes) or len(data) != 8 * width * count:
        raise DecodeError(f"{where}.x: expected {8 * width * count} bytes of float64, "
                          f"found {len(data) if isinstance(data, bytes) else type(data).__name__}")
    states = np.frombuffer(data, dtype="<f8").astype(float).reshape(count, width)
    states.flags.writeable = False
    return states


def _table(m: dict[Any, Any], key: str) -> dict[Any, Any]:
    table = m.get(key)
    if not isinstance(table, dict):
        raise DecodeError(f"field {key!r}: expected a map of columns, found {table!r:.60}")
    return table


def _broadcasts(m: dict[Any, Any]) -> Broadcasts:
    if "bc" in m:  # columns
        c, where = _table(m, "bc"), "field 'bc'"
        senders = _ints(c, "s", where, None)
        n = len(senders)
        sample = _int(m, "n")
        return Broadcasts(sample, _str(m, "h"), BroadcastColumns(sample, senders, _ints(c, "q", where, n),
                                                                 _ints(c, "k", where, n, len(KINDS)).astype(np.int8), _states_of(c, where, n)))
    items = m.get("b")
    if not isinstance(items, list) or not all(isinstance(b, dict) for b in items):
        raise DecodeError(f"field 'b': expected a list of broadcasts, found {items!r:.60}")
    return Broadcasts(_int(m, "n"), _str(m, "h"), tuple(_broadcast(b) for b in items))


def _inputs(m: dict[Any, Any]) -> Inputs:
    return Inputs(_int(m, "a"), _str(m, "h"), _map(m, "u", _rows), _map(m, "p", _at))


def _advance(m: dict[Any, Any]) -> Advance:
    reports = m.get("r")
    if not isinstance(reports, list) or not all(isinstance(h, str) for h in reports):
        raise DecodeError(f"field 'r': expected a list of host names, found {reports!r:.60}")
    return Advance(_int(m, "n"), _map(m, "c", _count, str), tuple(reports))


def _actuate(m: dict[Any, Any]) -> Actuate:
    final = m.get("final")
    if not isinstance(final, bool):
        raise DecodeError(f"field 'final': expected true or false, found {final!r:.60}")
    return Actuate(_int(m, "n"), _str(m, "h"), _vec_map(m, "u"), _counts(m, "c"), final)


def _routed(m: dict[Any, Any]) -> Routed:
    due = _naturals(m, "due", "sample numbers", required=True)
    tight, sensed, asks = tuple(_naturals(m, "tight", "agent ids")), _vec_map(m, "xs") if "xs" in m else {}, tuple(_naturals(m, "asks", "agent ids"))
    if "dc" in m:  # columns
        c, where = _table(m, "dc"), "field 'dc'"
        receivers = _ints(c, "r", where, None)
        n = len(receivers)
        columns = DeliveryColumns(receivers, _ints(c, "s", where, n), _ints(c, "q", where, n), _ints(c, "k", where, n, len(KINDS)).astype(np.int8),
                                  _ints(c, "t", where, n), _ints(c, "due", where, n), _states_of(c, where, n))
        return Routed(_int(m, "n"), _counts(m, "c"), tuple(due), columns, tight, sensed, asks)
    deliveries = m.get("d", [])
    if not isinstance(deliveries, list) or not all(isinstance(d, dict) for d in deliveries):
        raise DecodeError(f"field 'd': expected a list of deliveries, found {deliveries!r:.60}")
    return Routed(_int(m, "n"), _counts(m, "c"), tuple(due), tuple(_delivery(d) for d in deliveries), tight, sensed, asks)


def _naturals(m: dict[Any, Any], key: str, what: str, required: bool = False) -> list[int]:
    """A list of integers >= 0 and below the codec's bound (absent and not required: empty)."""
    value = m.get(key) if required else m.get(key, [])
    if not isinstance(value, list) or not all(isinstance(k, int) and not isinstance(k, bool) and 0 <= k < INT_BOUND for k in value):
        raise DecodeError(f"field {key!r}: expected a list of {what}, found {value!r:.60}")
    return value


def _delivery(m: dict[Any, Any]) -> Delivery:
    return Delivery(_int(m, "r"), _int(m, "due"), _broadcast(m))


def _report(m: dict[Any, Any]) -> Report:
    """The envelope checked strictly (a report of no role, or of no name, is no report); a body wrong
    in any field is refused whole, and the Report says why (contracts/reports.py)."""
    role = _str(m, "role", tuple(REPORTS))
    body, wrong = loaded(role, m.get("body"))
    return Report(role, _str(m, "name"), body, _str(m, "t"), wrong)


def _config(m: dict[Any, Any]) -> Config:
    body, awaits = bounded.load(RoleConfig, m.get("body"), "configuration"), m.get("await")
    if not isinstance(awaits, list) or not all(isinstance(a, list) and len(a) == 2 and all(isinstance(x, str) for x in a) for a in awaits):
        raise DecodeError(f"field 'await': expected a list of [role, name], found {awaits!r:.60}")
    return Config(body, tuple((a[0], a[1]) for a in awaits))


_ROLE_DECODERS: dict[str, Callable[[dict[Any, Any]], Message]] = {
    "bcast": _broadcast,
    "bcasts": _broadcasts,
    "dlv": _delivery,
    "sense": lambda m: Sense(_int(m, "n"), _vec_map(m, "x"), _vec_map(m, "L")),
    "actuate": _actuate,
    "round": lambda m: Round(_int(m, "n"), _map(m, "c", _count, str)),
    "routed": _routed,
    "telemetry": _telemetry,
    "telemetries": _telemetries,
    "ahead": _ahead,
    "inputs_batch": lambda m: InputsBatch(_str(m, "h"), tuple(_inputs(t) for t in _items(m))),
    "advances": lambda m: Advances(tuple(_advance(t) for t in _items(m))),
    **{kind: (lambda m, kind=kind: Control(kind, _str(m, "why"), _str(m, "t"))) for kind in CONTROLS},  # type: ignore[misc]
    "report": _report,
    "config": _config,
    "error": lambda m: Refusal(_str(m, "why")),
}
_LAB_DECODERS = {kind: (lambda m, cls=cls: bounded.load(cls, m)) for cls, kind in LAB_KINDS.items()}
if set(_ROLE_DECODERS) & set(_LAB_DECODERS):  # a kind is one message's only
    raise TypeError(f"message kinds of both the run and the lab: {sorted(set(_ROLE_DECODERS) & set(_LAB_DECODERS))}")
DECODERS: dict[str, Callable[[dict[Any, Any]], Message | LabMessage]] = {**_ROLE_DECODERS, **_LAB_DECODERS}


def encode(message: Message | LabMessage) -> bytes:
    kind, body = _body(message)
    return msgpack.packb({"v": VERSION, "k": kind, **body}, use_bin_type=True)  # type: ignore[no-any-return]


def decode(payload: bytes) -> Message | LabMessage:
    """The typed message of a payload; DecodeError when it is not a well-formed etswarm message."""
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise DecodeError(f"not msgpack: {exc}") from exc
    if not isinstance(msg, dict) or msg.get("v") != VERSION:
        version = msg.get("v") if isinstance(msg, dict) else None
        raise DecodeError(f"not an etswarm v{VERSION} message (version {version!r:.40})")
    kind = msg.get("k")
    decoder = DECODERS.get(kind) if isinstance(kind, str) else None
    if decoder is None:
        raise DecodeError(f"unknown message kind {msg.get('k')!r:.40}")
    try:
        return decoder(msg)
    except DecodeError:
        raise
    except Exception as exc:  # a field of an unexpected shape that a check above did not foresee
        raise DecodeError(f"bad {msg['k']} message: {exc}") from exc
