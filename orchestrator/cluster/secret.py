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

On the wire a request or reply is a `Signed` message of the one codec (contracts/codec.py), holding the
encoded message and its MAC; `open_signed` verifies the MAC and decodes the message inside with every
field's type and bound checked (contracts/lab.py) before anything uses it: no payload can crash a daemon.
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

from etswarm.contracts import codec
from etswarm.contracts.bounded import DecodeError
from etswarm.contracts.errors import EtswarmError, Problem, ScenarioError
from etswarm.contracts.lab import REPLY_TYPES, REQUEST_TYPES, REQUESTS, Asked, LabReply, LabRequest, Signed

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

    def sign(self, message: LabRequest | LabReply) -> bytes:
        return self.seal(codec.encode(message))

    def seal(self, data: bytes) -> bytes:
        """Encoded bytes inside a Signed message (tests seal bytes that no typed message would encode)."""
        return codec.encode(Signed(data, self._mac(data)))

    def open_signed(self, payload: bytes) -> LabRequest | LabReply:
        """The request or reply inside a signed payload, every field checked (contracts/lab.py), or
        LabError saying why it is refused."""
        if len(payload) > MAX_PAYLOAD:
            raise LabError(f"a payload of {len(payload)} bytes (at most {MAX_PAYLOAD})")
        try:
            outer = codec.decode(payload)
        except DecodeError as exc:
            raise LabError(f"not a signed etswarm message ({exc})") from None
        if not isinstance(outer, Signed):
            raise LabError(f"not a signed etswarm message (a {type(outer).__name__})")
        if not hmac.compare_digest(outer.mac, self._mac(outer.body)):
            raise LabError("its signature does not verify with this lab's secret (a different --secret, or no secret at all)")
        try:
            inner = codec.decode(outer.body)
        except DecodeError as exc:
            raise LabError(f"a signed body that is not a lab message: {exc}") from None
        if not isinstance(inner, (*REQUEST_TYPES, *REPLY_TYPES)):
            raise LabError(f"a signed {type(inner).__name__}, not a lab request or reply")
        return inner  # type: ignore[return-value]

    def _mac(self, data: bytes) -> bytes:
        return hmac.new(self.value, data, hashlib.sha256).digest()


def request(secret: Secret, kind: str, daemon: str, run: str, **fields: Any) -> tuple[bytes, str]:
    """A signed request of `kind` (contracts/lab.py REQUESTS) for one daemon, and its nonce (the reply
    must carry it)."""
    asked = Asked(daemon, run, secrets.token_hex(16), time.time())
    return secret.sign(REQUESTS[kind](asked, **fields)), asked.nonce


def open_reply(secret: Secret, payload: bytes, nonce: str) -> LabReply:
    reply = secret.open_signed(payload)
    if not isinstance(reply, REPLY_TYPES):
        raise LabError(f"a {type(reply).__name__} where a reply belongs")
    if reply.nonce != nonce:
        raise LabError("a reply to another request")
    return reply


class Nonces:
    """The nonces of the requests a daemon obeyed within FRESH_S: a replay is refused."""

    def __init__(self, limit: int = 100_000) -> None:
        self.seen: OrderedDict[str, float] = OrderedDict()
        self.limit = limit

    def check(self, asked: Asked, daemon: str, now: float | None = None) -> None:
        """LabError when a verified request is stale, replayed or not for `daemon` (its fields' types and
        bounds were checked as it was decoded)."""
        now = time.time() if now is None else now
        if asked.daemon != daemon:
            raise LabError(f"a request for daemon {asked.daemon!r}, not for {daemon!r}")
        if not abs(now - asked.time) <= FRESH_S:
            raise LabError(f"a request sent more than {FRESH_S:g} s from this machine's time (a replay, or clocks apart)")
        while self.seen and (next(iter(self.seen.values())) < now - 2 * FRESH_S or len(self.seen) >= self.limit):
            self.seen.popitem(last=False)
        if asked.nonce in self.seen:
            raise LabError("a request already obeyed (a replay)")
        self.seen[asked.nonce] = now
