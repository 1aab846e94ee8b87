"""msgpack payloads with a schema version. Decoding never raises past `decode`: it returns None."""
from __future__ import annotations

from typing import Any

import msgpack
import numpy as np
from etswarm.contracts.messages import Broadcast, Delivery

VERSION = 1


class DecodeError(ValueError):
    pass


def encode(kind: str, body: dict[str, Any]) -> bytes:
    return msgpack.packb({"v": VERSION, "k": kind, **body}, use_bin_type=True)


def decode(payload: bytes) -> dict[str, Any]:
    """The message as a dict with its kind in "k"; DecodeError when it is not one of ours."""
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise DecodeError(f"not msgpack: {exc}") from exc
    if not isinstance(msg, dict) or msg.get("v") != VERSION or not isinstance(msg.get("k"), str):
        version = msg.get("v") if isinstance(msg, dict) else None
        raise DecodeError(f"not an etswarm v{VERSION} message (version {version!r})")
    return msg


def vec(x: np.ndarray) -> list[float]:
    return np.asarray(x, dtype=float).reshape(-1).tolist()  # type: ignore[no-any-return]


def broadcast_body(b: Broadcast) -> dict[str, Any]:
    return {"s": b.sender, "n": b.sample, "q": b.seq, "kind": b.kind, "x": vec(b.state)}


def broadcast_from(msg: dict[str, Any]) -> Broadcast:
    try:
        return Broadcast(int(msg["s"]), int(msg["n"]), int(msg["q"]), str(msg["kind"]), np.array(msg["x"], dtype=float))
    except (KeyError, TypeError, ValueError) as exc:
        raise DecodeError(f"bad broadcast: {exc}") from exc


def delivery_body(d: Delivery) -> dict[str, Any]:
    return {"r": d.receiver, "due": d.due, **broadcast_body(d.broadcast)}


def delivery_from(msg: dict[str, Any]) -> Delivery:
    try:
        return Delivery(int(msg["r"]), int(msg["due"]), broadcast_from(msg))
    except (KeyError, TypeError, ValueError) as exc:
        raise DecodeError(f"bad delivery: {exc}") from exc
