"""The in-process bus: every role of a run in one process, deterministic, no thread, no encoding.

A put hands the message object to the inbox of every role whose subscription matches the key (Zenoh's
key-expression rules: `*` is one chunk, `**` any number), and to every tap, a plain callback the
orchestrator uses to watch telemetry, reports and broadcasts. The scheduler resumes each waiting
program, in a fixed order, with the events in its inbox, until every program has ended. Messages are
delivered in the order they were put, as Zenoh orders them per publisher: the protocol is the one
the processes run, so what the in-process engine computes is what the distributed engine computes.

A program that yields a number of seconds (the wall clock's, runtime/protocol.py `Paced`) is sent
("timeout", None) once that long has passed on the bus's clock without an event for it, as a process
is by its ZenohBus; when nobody has an event, the scheduler sleeps until the earliest such deadline
(simpy's real-time environment differs from its simulated one in the same way: only in how it waits).
The lock-step clocks never yield a number, so their runs are untouched by it and stay deterministic.
"""
from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable

from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Message, Report
from etswarm.runtime.admission import Dropped
from etswarm.runtime.bus import Crashed, Event, Role, RoleFailed, Stopped
from etswarm.runtime.driver import Driven

Tap = Callable[[str, Message], None]


def matches(pattern: str, key: str) -> bool:
    """Does the key expression `pattern` (chunks, `*`, `**`) match the concrete `key`?"""
    return _match(pattern.split("/"), key.split("/"))


def _match(p: list[str], k: list[str]) -> bool:
    if not p:
        return not k
    if p[0] == "**":
        return any(_match(p[1:], k[i:]) for i in range(len(k) + 1))
    return bool(k) and (p[0] == "*" or p[0] == k[0]) and _match(p[1:], k[1:])


class LocalEndpoint:
    """One role's handle on the in-process bus (the runtime.bus.Bus interface)."""

    def __init__(self, bus: LocalBus, role: str, name: str) -> None:
        self.bus = bus
        self.role = role
        self.name = name
        self.keys = bus.keys
        self.inbox: deque[Event] = deque()
        self.published: Counter[str] = Counter()
        self.decode_errors = Dropped()  # nothing is decoded here

    def put(self, key: str, message: Message, category: str) -> None:
        self.published[category] += 1
        self.bus.deliver(key, message)

    def push_back(self, event: Event) -> None:
        self.inbox.appendleft(event)


class LocalBus:
    def __init__(self, keys: Keys, clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep) -> None:
        self.keys = keys
        self.clock = clock  # what a program's timeouts are measured on
        self.sleep = sleep
        self._subscriptions: list[tuple[str, LocalEndpoint, str]] = []
        self._taps: list[tuple[str, Tap]] = []
        self._routes: dict[str, tuple[list[tuple[deque[Event], str]], list[Tap]]] = {}  # key -> (inboxes, taps), resolved once
        self._exact: dict[str, list[int]] | None = None  # subscriptions without a wildcard, by key (built at the first put)
        self._wild: list[int] = []

    def endpoint(self, role: str, name: str) -> LocalEndpoint:
        return LocalEndpoint(self, role, name)

    def subscribe(self, pattern: str, endpoint: LocalEndpoint, topic: str) -> None:
        self._subscriptions.append((pattern, endpoint, topic))
        self._routes.clear()
        self._exact = None

    def tap(self, pattern: str, callback: Tap) -> None:
        self._taps.append((pattern, callback))
        self._routes.clear()
        self._exact = None

    def deliver(self, key: str, message: Message) -> None:
        route = self._routes.get(key)
        if route is None:
            route = self._routes[key] = self._route(key)
        for inbox, topic in route[0]:
            inbox.append((topic, message))
        for tap in route[1]:
            try:
                tap(key, message)
            except BaseException as exc:  # the orchestrator's own (Diverged, Ctrl-C): through the role's code untouched
                raise _FromTap(exc) from exc

    def _route(self, key: str) -> tuple[list[tuple[deque[Event], str]], list[Tap]]:
        """Who gets a message put on `key`, in the order they subscribed: a subscription without a
        wildcard is looked up by its key, only the others are matched (a run of N agents has about N
        inbox keys and as many subscriptions: matching each against each costs N^2)."""
        if self._exact is None:
            self._exact = {}
            for n, (pattern, _, _) in enumerate(self._subscriptions):
                if "*" not in pattern:
                    self._exact.setdefault(pattern, []).append(n)
            self._wild = [n for n, (pattern, _, _) in enumerate(self._subscriptions) if "*" in pattern]
        chosen = sorted(self._exact.get(key, []) + [n for n in self._wild if matches(self._subscriptions[n][0], key)])
        return ([(self._subscriptions[n][1].inbox, self._subscriptions[n][2]) for n in chosen],
                [tap for pattern, tap in self._taps if matches(pattern, key)])

    def run(self, roles: list[tuple[LocalEndpoint, Role]]) -> None:
        """Drive every role's program to its end; each role's report is put on its report key.
        A program that waits with nothing left to happen anywhere is a protocol error: Stopped."""
        for endpoint, role in roles:
            for pattern, topic in role.subscriptions().items():
                self.subscribe(pattern, endpoint, topic)
        try:
            self._run(roles)
        except _FromTap as wrapped:
            raise wrapped.original from None

    def _run(self, roles: list[tuple[LocalEndpoint, Role]]) -> None:
        running: list[tuple[LocalEndpoint, Driven]] = []
        for endpoint, role in roles:
            driven = _started(endpoint, role, self.clock)
            if driven.done:
                _report(endpoint, role)
            else:
                running.append((endpoint, driven))
        while running:
            progressed = False
            for entry in running[:]:  # a copy: an ended program leaves the list
                endpoint, driven = entry
                inbox = endpoint.inbox
                if not inbox and not driven.expired():
                    continue
                try:
                    if not inbox:  # its wait is over with nothing for it
                        driven.timeout()
                    while inbox and not driven.done:
                        driven.send(inbox.popleft())
                except (Stopped, Crashed, _FromTap):
                    raise
                except Exception as exc:  # the role's own code (a model's agent, a user's rule): one line, not a traceback
                    raise RoleFailed(f"{endpoint.role}/{endpoint.name}", exc) from exc
                progressed = True
                if driven.done:
                    running.remove(entry)
                    _report(endpoint, driven.role)
            if not progressed and running:
                deadlines = [d.deadline for _, d in running if d.deadline is not None]
                if deadlines:
                    self.sleep(max(0.0, min(deadlines) - self.clock()))
                    continue
                waiting = ", ".join(f"{e.role}/{e.name}" for e, _ in running)
                raise Stopped(f"in-process run stuck: {waiting} wait for messages that nothing will send")


def _started(endpoint: LocalEndpoint, role: Role, clock: Callable[[], float]) -> Driven:
    """A role's program started: its own code (a model's agent, a user's rule) that raises is one line
    naming the role, not a traceback; the runtime's own stops and the orchestrator's pass."""
    try:
        return Driven(role, clock)
    except (Stopped, Crashed, _FromTap):
        raise
    except Exception as exc:
        raise RoleFailed(f"{endpoint.role}/{endpoint.name}", exc) from exc


class _FromTap(BaseException):
    def __init__(self, original: BaseException) -> None:
        super().__init__(repr(original))
        self.original = original


def _report(endpoint: LocalEndpoint, role: Role) -> None:
    body = role.report()
    endpoint.put(endpoint.keys.report(endpoint.role, endpoint.name), Report(endpoint.role, endpoint.name, body), "telemetry")
