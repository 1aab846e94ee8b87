"""The orchestrator's side of the daemons a run uses: who is there, signed requests, who went away.

Daemons connect to the hub (a router) and declare etswarm-lab/daemons/<name>; the fleet watches those
tokens (a daemon that dies is seen gone within its lease, at once when its process is killed),
and asks each daemon by its queryable with requests signed with the lab's secret (orchestrator/cluster/secret.py).
A reply that does not verify, or a daemon that refuses, ends the run with the daemon's own words.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.errors import RunError
from etswarm.contracts.keys import LabKeys
from etswarm.contracts.lab import DaemonInfo, Declined, Ended, LabReply
from etswarm.contracts.messages import Refusal
from etswarm.orchestrator.cluster.secret import LabError, Secret, open_reply, request

SETTLE_S = 1.5  # --daemons all: every daemon seen is taken once no new one has come for this long
ASK_S = 30.0
UNROUTED_S = 0.5  # a query that came back empty sooner than this reached no queryable
RETRY_S = 0.1
R = TypeVar("R", bound=LabReply)


class Fleet:
    def __init__(self, session: zenoh.Session, secret: Secret, run: str, on_gone: Callable[[str], None]) -> None:
        self.session = session
        self.secret = secret
        self.run = run
        self.on_gone = on_gone  # called (Zenoh's thread) with the name of a daemon whose token went away
        self.present: dict[str, float] = {}  # name -> when it was first seen
        self.gone: set[str] = set()
        self.changed = threading.Condition()
        self.info: dict[str, DaemonInfo] = {}
        self.used: list[str] = []
        self.subscriber = session.liveliness().declare_subscriber(LabKeys.daemons(), self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = LabKeys.name_of(sample.key_expr)
        with self.changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self.present.setdefault(name, time.monotonic())
                self.gone.discard(name)
            else:
                self.present.pop(name, None)
                self.gone.add(name)
            self.changed.notify_all()
        if sample.kind != zenoh.SampleKind.PUT:
            self.on_gone(name)

    def discover(self, wanted: list[str] | None, limit: float, endpoint: str) -> list[str]:
        """The daemons of the run: each of `wanted` (in that order), or with None every daemon that is
        there once no new one has come for SETTLE_S; RunError naming who is missing after `limit` s."""
        deadline = time.monotonic() + limit
        with self.changed:
            while True:
                now = time.monotonic()
                if wanted is not None and all(w in self.present for w in wanted):
                    found = list(wanted)
                    break
                if wanted is None and self.present and now - max(self.present.values()) >= SETTLE_S:
                    found = sorted(self.present)
                    break
                if now > deadline:
                    missing = [w for w in wanted if w not in self.present] if wanted is not None else []
                    who = (f"daemon(s) {', '.join(missing)} did not connect" if wanted is not None else "no daemon connected")
                    seen = f" (connected: {', '.join(sorted(self.present))})" if self.present else ""
                    raise RunError(f"start-up: {who} to {endpoint} within {limit:g} s{seen}; start one on each machine with "
                                   f"`etswarm daemon --connect {endpoint} --secret FILE --name NAME` (the same secret file; a daemon "
                                   "with another secret is refused by this hub and refuses this orchestrator)")
                self.changed.wait(timeout=0.1)
        for name in found:
            self.info[name] = self.ask(name, "info", DaemonInfo)
        self.used = found
        return found

    def ask(self, daemon: str, kind: str, expected: type[R], timeout: float = ASK_S, **fields: Any) -> R:
        """A signed request of `kind` (contracts/lab.py REQUESTS, with its fields) to one daemon and its
        verified reply of type `expected` (RunError when it refuses, does not answer, or answers something else)."""
        deadline = time.monotonic() + timeout
        while True:
            payload, nonce = request(self.secret, kind, daemon, self.run, **fields)
            sent = time.monotonic()
            for reply in self.session.get(LabKeys.query(daemon, kind), payload=payload, timeout=max(0.1, deadline - sent)):
                if reply.ok is None:
                    continue
                data = reply.ok.payload.to_bytes()
                try:
                    answer = open_reply(self.secret, data, nonce)
                except LabError as exc:
                    raise RunError(f"daemon {daemon}: {_refusal(data) or f'its reply to {kind} is refused: {exc}'}") from None
                if isinstance(answer, Declined):
                    raise RunError(answer.why)
                if not isinstance(answer, expected):
                    raise RunError(f"daemon {daemon}: a {type(answer).__name__} in reply to {kind}")
                return answer
            # no reply at once: the hub did not know the daemon's queryable yet (its token can arrive
            # first); a request that waited its time out was delivered, or lost, and is not sent twice
            if time.monotonic() - sent > UNROUTED_S or time.monotonic() + RETRY_S > deadline or daemon in self.gone:
                raise RunError(f"daemon {daemon} did not answer its {kind} request within {timeout:g} s")
            time.sleep(RETRY_S)

    def gone_within(self, name: str, timeout: float) -> bool:
        """Whether daemon `name`'s token goes away (or went) within `timeout` seconds."""
        with self.changed:
            return self.changed.wait_for(lambda: name in self.gone, timeout)

    def end_all(self, timeout: Callable[[str], float]) -> dict[str, Ended | str]:
        """Ask every daemon of the run to end it (each reaps its processes, within `timeout(name)` s);
        what each said, or why not ("gone": its token went away)."""
        out: dict[str, Ended | str] = {}
        for name in self.used:
            if name in self.gone:
                out[name] = "gone"
                continue
            try:
                out[name] = self.ask(name, "end", Ended, timeout=timeout(name))
            except RunError as exc:
                out[name] = str(exc)
        return out

    def close(self) -> None:
        self.subscriber.undeclare()


def _refusal(data: bytes) -> str | None:
    """The words of an unsigned refusal (a daemon that could not verify us cannot sign for us)."""
    try:
        msg = codec.decode(data)
    except codec.DecodeError:
        return None
    return msg.why if isinstance(msg, Refusal) else None
