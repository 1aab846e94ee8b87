"""The lab's shared secret and what is built on it: the daemons' keys, their passwords, signed requests.

Every machine of a lab holds the same secret file (`--secret FILE`, 32 random bytes or more as text,
readable by its owner only). Nothing derived from it crosses the network in a form that gives it away:

- **passwords** (Zenoh usrpwd) are HMAC-SHA256(secret, run id, user): the orchestrator and a daemon
  compute the same password for every process of a run without sending it, and a run's passwords say
  nothing about another run's. The daemons' own sessions use the run id "lab".
- **requests** from the orchestrator to a daemon (spawn, end) and the daemon's replies are signed
  with HMAC-SHA256 over their bytes; a request carries the daemon it is for, a fresh nonce and the
  time, so that a request recorded on the wire cannot be replayed, nor sent to another daemon. A
  daemon obeys no request that does not verify: that is how it refuses an orchestrator that does not
  authenticate, whatever reached its router.

The wire format is msgpack `[body, mac]`, body a msgpack map; `open_signed` checks every field before
anything uses it (no payload can crash a daemon).
"""
from __future__ import annotations

import hashlib
import hmac
import secrets
import stat
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
from etswarm.contracts.errors import EtswarmError, Problem, ScenarioError
from etswarm.contracts.keys import check_name

LAB_RUN = "lab"  # the "run id" of the daemons' own passwords
LAB_USER = "lab-daemon"  # the user every daemon's own session presents
MIN_SECRET = 32  # characters of the secret file
FRESH_S = 120.0  # a request older (or newer) than this, by the daemon's clock, is refused
MAX_PAYLOAD = 1 << 20


class LabError(EtswarmError):
    """A signed message that does not verify, or is not what it says it is."""


@dataclass(frozen=True)
class Secret:
    value: bytes
    path: str

    @classmethod
    def load(cls, path: str | Path, field: str = "--secret") -> Secret:
        """The lab's secret from a file only its owner can read (ScenarioError names the field)."""
        p = Path(path)
        try:
            mode = p.stat().st_mode
            text = p.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError([Problem(field, str(path), f"a readable file holding the lab's secret ({exc})")]) from None
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise ScenarioError([Problem(field, str(path), f"a file only its owner may read (mode {stat.S_IMODE(mode):o}; "
                                                           f"chmod 600 {path})")])
        if len(text) < MIN_SECRET:
            raise ScenarioError([Problem(field, str(path), f"a secret of at least {MIN_SECRET} characters (it has {len(text)}; "
                                                           "make one with: openssl rand -hex 32 > FILE; chmod 600 FILE)")])
        return cls(text.encode("utf-8"), str(path))

    def password(self, run: str, user: str) -> str:
        digest = hmac.new(self.value, b"etswarm password\0" + run.encode() + b"\0" + user.encode(), hashlib.sha256).digest()
        return digest[:24].hex()

    def sign(self, body: dict[str, Any]) -> bytes:
        data = msgpack.packb(body, use_bin_type=True)
        return bytes(msgpack.packb([data, self._mac(data)], use_bin_type=True))

    def open_signed(self, payload: bytes) -> dict[str, Any]:
        """The body of a signed payload, or LabError saying why it is refused."""
        if len(payload) > MAX_PAYLOAD:
            raise LabError(f"a payload of {len(payload)} bytes (at most {MAX_PAYLOAD})")
        try:
            data, mac = msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except Exception as exc:  # noqa: BLE001 - anything from the wire
            raise LabError(f"not a signed etswarm message ({type(exc).__name__})") from None
        if not isinstance(data, bytes) or not isinstance(mac, bytes):
            raise LabError("not a signed etswarm message (expected [body, mac] as bytes)")
        if not hmac.compare_digest(mac, self._mac(data)):
            raise LabError("its signature does not verify with this lab's secret (a different --secret, or no secret at all)")
        try:
            body = msgpack.unpackb(data, raw=False, strict_map_key=True)
        except Exception:  # noqa: BLE001
            raise LabError("a signed body that is not msgpack") from None
        if not isinstance(body, dict):
            raise LabError("a signed body that is not a map")
        return body

    def _mac(self, data: bytes) -> bytes:
        return hmac.new(self.value, data, hashlib.sha256).digest()


def request(secret: Secret, kind: str, daemon: str, run: str, **fields: Any) -> tuple[bytes, str]:
    """A signed request for one daemon, and its nonce (the reply must carry it)."""
    nonce = secrets.token_hex(16)
    return secret.sign({"kind": kind, "daemon": daemon, "run": run, "nonce": nonce, "time": time.time(), **fields}), nonce


def reply(secret: Secret, nonce: str, **fields: Any) -> bytes:
    return secret.sign({"nonce": nonce, **fields})


def open_reply(secret: Secret, payload: bytes, nonce: str) -> dict[str, Any]:
    body = secret.open_signed(payload)
    if body.get("nonce") != nonce:
        raise LabError("a reply to another request")
    return body


class Nonces:
    """The nonces of the requests a daemon obeyed within FRESH_S: a replay is refused."""

    def __init__(self, limit: int = 100_000) -> None:
        self.seen: OrderedDict[str, float] = OrderedDict()
        self.limit = limit

    def check(self, body: dict[str, Any], daemon: str, now: float | None = None) -> tuple[str, str]:
        """(kind, run) of a verified request meant for `daemon`; LabError when it is stale, replayed or
        not for this daemon."""
        now = time.time() if now is None else now
        kind, target, run, nonce, sent = (body.get(k) for k in ("kind", "daemon", "run", "nonce", "time"))
        if not isinstance(kind, str) or not isinstance(run, str) or not isinstance(nonce, str) or len(nonce) > 64:
            raise LabError("a request without its kind, run id or nonce")
        try:
            check_name("run id", run)
        except ValueError as exc:
            raise LabError(str(exc)) from None
        if target != daemon:
            raise LabError(f"a request for daemon {target!r}, not for {daemon!r}")
        if not isinstance(sent, (int, float)) or not abs(now - sent) <= FRESH_S:
            raise LabError(f"a request sent more than {FRESH_S:g} s from this machine's time (a replay, or clocks apart)")
        while self.seen and (next(iter(self.seen.values())) < now - 2 * FRESH_S or len(self.seen) >= self.limit):
            self.seen.popitem(last=False)
        if nonce in self.seen:
            raise LabError("a request already obeyed (a replay)")
        self.seen[nonce] = now
        return kind, run

