"""The Zenoh bus: one role in its own OS process, its session, liveliness and one queue of events.

Readiness is two-stage on either data path: a process declares its "up" token once subscribed, waits
for the "up" tokens of the processes it publishes to (their subscriptions travel on the same link,
ahead of the token), and only then declares its "alive" token, which the orchestrator waits for.

Every subscription's callback decodes its payload into a typed message (contracts/codec.py), checks
it against its key and the run (runtime/admission.py) and queues (topic, message); a payload that
fails either is dropped, counted per key and logged once per key with a sample of it, never raised.
A second go is ignored. With
ETSWARM_TIMING=DIR in its environment a process also writes DIR/<role>-<name>.json at the end: when
each sensing, actuation and round message was put and taken (bench/sample_phases.py). The program
ends on an explicit stop: the orchestrator's stop, the orchestrator's liveliness token going away,
SIGTERM/SIGINT, or (for processes it started) the orchestrator's death.
"""
from __future__ import annotations

import dataclasses
import json
import os
import queue
import resource
import signal
import sys
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Actuate, Broadcasts, Config, Message, Refusal, Report, Round, Routed, Sense
from etswarm.contracts.role_config import RoleConfig
from etswarm.runtime.admission import Dropped, Facts, admit
from etswarm.runtime.bus import TIMEOUT, Event, Role, Stopped, Wait
from etswarm.runtime.driver import Driven
from etswarm.runtime.zenoh_setup import BLOCK, CONNECT_TIMEOUT_S, listen_problem, open_session, unreachable_because, up_events, zenoh_config

CONFIG_WAIT_S = 60.0  # a machine starting a hundred processes answers late; a wrong run id is told after this
UP_KEYS_MAX = 8  # awaiting more processes than this (netem awaits every host): one subscriber on all "up" tokens
UP_TELL_S = 10.0  # a process still waiting for "up" tokens says which, this often
MIN_WAIT_S = 1e-3  # shorter waits are polls every POLL_S (see ZenohBus.next_event)
POLL_S = 50e-6
ORCHESTRATOR_GONE = "the orchestrator's liveliness token went away"  # (a Stopped's reason)
TIMED = ("sense", "actuate", "round", "bcast", "routed")  # the topics whose times ETSWARM_TIMING records
TIMED_TYPES: dict[type, str] = {Sense: "sense", Actuate: "actuate", Round: "round", Broadcasts: "bcast", Routed: "routed"}


class ZenohBus:
    """Session, configuration, liveliness and the event queue of one role process."""

    def __init__(self, role: str, name: str, run: str, connect: list[str], zenoh_file: str | None = None,
                 mode: str = "client", listen: list[str] | None = None, connect_timeout: float = CONNECT_TIMEOUT_S,
                 lease_s: float | None = None) -> None:
        self.role = role
        self.connect = list(connect)
        self.connect_timeout = connect_timeout
        self.name = name
        self.keys = Keys(run)
        self.events: queue.SimpleQueue[tuple[str, Any, float]] = queue.SimpleQueue()  # (topic, message, arrival)
        self.held: deque[Event] = deque()  # events taken ahead of their turn, served first
        self.decode_errors = Dropped()  # payloads dropped, per key (below the run's root)
        self.facts = Facts.bare()  # what admission knows: the token once configured, the run once the role is built
        self.went = False  # the first go was taken: later ones are ignored
        self.published: Counter[str] = Counter()
        self.awaited: set[tuple[str, str]] = set()  # processes whose "up" token must be seen before this one is alive
        self._config = zenoh_config(mode, connect=connect, listen=listen, file=zenoh_file, lease_s=lease_s)
        self._session: zenoh.Session | None = None
        self._keep: list[Any] = []  # declared entities, kept alive until close
        self._publishers: dict[str, zenoh.Publisher] = {}
        timing = os.environ.get("ETSWARM_TIMING")
        if timing and not Path(timing).is_dir():
            raise Stopped(f"ETSWARM_TIMING={timing!r}: expected an existing directory for the timing trace, or unset")
        self._timing_file = Path(timing) / f"{role}-{name}.json" if timing else None
        # [kind, n, before, after] / [topic, n, final, arrived, taken] / [topic, n, callback called, decoded, bytes]
        self.timing: dict[str, list[Any]] = {"put": [], "take": [], "decode": []}

    # -- lifecycle -------------------------------------------------------------------------------
    def __enter__(self) -> ZenohBus:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda signum, _frame: self._queue(("signal", signum)))
        self._session = self._open(self.connect_timeout)
        self.subscribe(self.keys.control(), "control")
        self._keep.append(self.session.liveliness().declare_subscriber(
            self.keys.alive("orchestrator", "main"), self._on_orchestrator, history=True))
        return self

    def _queue(self, event: Event) -> None:
        self.events.put((event[0], event[1], 0.0))

    def _open(self, timeout: float) -> zenoh.Session:
        """A client fails at once when nothing listens yet: a process that joins from another machine
        may start before the orchestrator, so keep trying for a while."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return open_session(self._config)
            except zenoh.ZError as exc:
                if "listener" in str(exc):  # its own endpoint is taken: waiting would not free it
                    raise Stopped(f"could not listen on {listen_problem(str(exc))}") from None
                if time.monotonic() > deadline:
                    why = "; ".join(f"{ep}: {unreachable_because(ep)}" for ep in self.connect)
                    raise Stopped(f"could not connect within {timeout:g} s: {why}") from None
                try:  # wait, but wake for SIGTERM / SIGINT
                    topic, _, _ = self.events.get(timeout=0.25)
                    if topic == "signal":
                        raise Stopped("signal while connecting") from None
                except queue.Empty:
                    pass

    def __exit__(self, *exc: object) -> None:
        for entity in reversed(self._keep):
            try:
                entity.undeclare()
            except Exception:  # already gone with a dying session
                pass
        self._keep.clear()
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._timing_file is not None:
            self._timing_file.write_text(json.dumps(self.timing), encoding="utf-8")

    @property
    def session(self) -> zenoh.Session:
        assert self._session is not None, "use the bus inside a with block"
        return self._session

    # -- plumbing --------------------------------------------------------------------------------
    def fetch_config(self, timeout: float = CONFIG_WAIT_S) -> RoleConfig:
        """Ask the orchestrator's queryable for this process's configuration."""
        deadline = time.monotonic() + timeout
        key = self.keys.config(self.role, self.name)
        while time.monotonic() < deadline:
            for reply in self.session.get(key, timeout=2.0):
                if reply.ok is None:
                    continue
                try:
                    msg = codec.decode(reply.ok.payload.to_bytes())
                except codec.DecodeError as exc:
                    raise Stopped(f"the configuration at {key} could not be read: {exc}") from None
                if isinstance(msg, Refusal):
                    raise Stopped(f"orchestrator refused configuration: {msg.why}")
                if isinstance(msg, Config):
                    self.awaited = set(msg.awaits)
                    self.facts = dataclasses.replace(self.facts, token=msg.body.token)
                    return msg.body
            self._raise_if_stopped(0.2)
        raise Stopped(f"no configuration for {self.role}/{self.name} at {key} within {timeout:.0f} s")

    def subscribe(self, key: str, topic: str) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            called = time.perf_counter()
            payload = sample.payload.to_bytes()
            msg, why = admit(topic, str(sample.key_expr), payload, self.facts)
            if why is None:
                arrived = time.perf_counter()
                if self._timing_file is not None and topic in TIMED:
                    self.timing["decode"].append([topic, msg.sample, called, arrived, len(payload)])  # type: ignore[union-attr]
                self.events.put((topic, msg, arrived))
                return
            where, first = self.decode_errors.note(str(sample.key_expr), self.keys.root)
            if first:
                print(f"{self.role}/{self.name}: dropped a payload on {where} ({why}; first bytes {payload[:32].hex()}); "
                      "later ones on this key are only counted", file=sys.stderr)

        self._keep.append(self.session.declare_subscriber(key, on_sample))

    def publisher(self, key: str) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key, congestion_control=BLOCK)
            self._keep.append(pub)
        return pub

    def put(self, key: str, message: Message, category: str) -> None:
        before = time.perf_counter()
        self.publisher(key).put(codec.encode(message))
        kind = TIMED_TYPES.get(type(message)) if self._timing_file is not None else None
        if kind is not None:
            self.timing["put"].append([kind, message.sample, before, time.perf_counter()])  # type: ignore[union-attr]
        self.published[category] += 1

    def push_back(self, event: Event) -> None:
        self.held.appendleft(event)

    def ready(self) -> None:
        """Declare "up" (subscriptions in place), wait for the "up" of every process this one publishes
        to, then declare "alive": from then on nothing this process sends can miss its subscriber."""
        liveliness = self.session.liveliness()
        missing = set(self.awaited)
        # the awaited tokens only: an agent host awaits plant and netem, so a run of n processes moves
        # O(n) tokens at start-up, not every process's to every process (O(n^2) through the routers)
        keys = [self.keys.up(*key) for key in sorted(missing)] if len(missing) <= UP_KEYS_MAX else [self.keys.up_all()]
        watches = [liveliness.declare_subscriber(key, up_events(self._queue), history=True) for key in keys]
        self._keep.append(liveliness.declare_token(self.keys.up(self.role, self.name)))
        early: list[Event] = []
        told = time.monotonic() + UP_TELL_S
        while missing:
            topic, msg = self.next_event(timeout=UP_TELL_S, up=True)
            if topic == "up":
                missing.discard(tuple(msg))
            elif topic != TIMEOUT[0]:
                early.append((topic, msg))
            if missing and time.monotonic() > told:
                told = time.monotonic() + UP_TELL_S
                print(f"{self.role}/{self.name}: still waiting for the \"up\" token of {', '.join('/'.join(m) for m in sorted(missing))}",
                      file=sys.stderr, flush=True)
        for watch in watches:
            watch.undeclare()
        self.held.extend(early)
        self._keep.append(liveliness.declare_token(self.keys.alive(self.role, self.name)))

    def _on_orchestrator(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._queue(("orchestrator-gone", None))

    # -- the loop --------------------------------------------------------------------------------
    def next_event(self, timeout: Wait = None, up: bool = False) -> Event:
        """The next event other than control; raises Stopped on stop, signal or lost orchestrator.
        "up" tokens (seen again through a second link, or late) are skipped unless `up`."""
        if self.held:
            return self.held.popleft()
        while True:
            try:
                if timeout is not None and timeout < MIN_WAIT_S:
                    topic, msg, arrived = self._poll(timeout)
                else:
                    topic, msg, arrived = self.events.get(timeout=timeout)
            except queue.Empty:
                return TIMEOUT
            if topic == "up" and not up:
                continue
            if self._timing_file is not None and topic in TIMED:
                self.timing["take"].append([topic, msg.sample, getattr(msg, "final", None), arrived, time.perf_counter()])
            event = self._unless_stop(topic, msg)
            if event is not None:
                return event

    def _poll(self, timeout: float) -> tuple[str, Any, float]:
        """A SimpleQueue.get with a timeout of microseconds was seen never to return: look every POLL_S
        until `timeout` has passed (a timeout of 0 looks once); queue.Empty when nothing came."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.events.get_nowait()
            except queue.Empty:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise
                time.sleep(min(left, POLL_S))

    def _unless_stop(self, topic: str, msg: Any) -> Event | None:
        """The event as (topic, message), control messages by their kind (None: a second go, ignored);
        Stopped for a stop."""
        if topic == "control":
            if msg.kind == "stop":
                raise Stopped(f"stop from orchestrator ({msg.why or 'run ended'})")
            if msg.kind == "go":
                if self.went:
                    return None
                self.went = True
            return msg.kind, msg
        if topic == "signal":
            raise Stopped(f"signal {signal.Signals(msg).name}")
        if topic == "orchestrator-gone":
            raise Stopped(ORCHESTRATOR_GONE)
        return topic, msg

    def _raise_if_stopped(self, wait: float) -> None:
        """While waiting for something else: raise on a stop, keep any other event for later."""
        try:
            topic, msg, _ = self.events.get(timeout=wait)
        except queue.Empty:
            return
        event = self._unless_stop(topic, msg)
        if event is not None:
            self.held.append(event)

    def wait_for(self, topic: str) -> Any:
        """Block until `topic` arrives, keeping every other event, in order, for next_event.

        Zenoh orders messages per publisher only: the plant's first sensing may arrive before the
        orchestrator's go that made the plant send it."""
        early: list[Event] = []
        while True:
            got, msg = self.next_event()
            if got == topic:
                self.held.extend(early)
                return msg
            early.append((got, msg))

    def serve(self, role: Role) -> int:
        """The life of every role process: subscribe, declare the liveliness token, wait for the
        orchestrator's go, drive the role's program, publish its report, then linger until the stop."""
        self.facts = dataclasses.replace(role.facts, token=self.facts.token)
        for key, topic in role.subscriptions().items():
            self.subscribe(key, topic)
        self.ready()
        self.wait_for("go")
        driven = Driven(role)  # (its waits are the event queue's timeouts: next_event)
        while not driven.done:
            driven.send(self.next_event(timeout=driven.wait))
        rss_mb = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)  # Linux: ru_maxrss in KiB
        report = Report(self.role, self.name, dataclasses.replace(role.report(), max_rss_mb=rss_mb), self.facts.token or "")
        self.put(self.keys.report(self.role, self.name), report, "telemetry")
        self.linger()
        return 0

    def linger(self) -> None:
        """After this process's report: drop late events until the orchestrator's stop (raises Stopped)."""
        while True:
            self.next_event()

