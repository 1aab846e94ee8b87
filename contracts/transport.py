"""Zenoh set-up shared by every process, and the thin shell a role process is built on.

Every session: multicast and gossip scouting off, explicit listen/connect endpoints, a 1 s lease (a
hung process is seen gone in about a second). The orchestrator's session is a listening peer, the
run's hub. Two data paths (docs/distributed.md):

- hub: every other process is a client of the hub, which forwards every message (notes/zenoh.md:
  peers behind a listening peer are not routed to each other). Works across machines, TLS, auth.
- direct: plant and netem are peers that listen too; every process connects to each process it
  talks to, so each message crosses one link and the hub forwards nothing. Local runs use it.

Readiness is two-stage on either path: a process declares its "up" token once subscribed, waits for
the "up" tokens of the processes it publishes to (their subscriptions travel on the same link, ahead
of the token), and only then declares its "alive" token, which the orchestrator waits for.

A role process is one loop over typed events from one queue: every subscription's callback decodes
its payload and queues (topic, message); a payload that fails to decode is counted and logged, never
raised. With ETSWARM_TIMING=DIR in its environment a process also writes DIR/<role>-<name>.json at
the end: when each sensing, actuation and round message was put and taken (bench/sample_phases.py).
The loop ends on an explicit stop: the orchestrator's stop message, the orchestrator's
liveliness token going away, SIGTERM/SIGINT, or (for processes it started) the orchestrator's death.
"""
from __future__ import annotations

import ctypes
import faulthandler
import json
import os
import queue
import re
import signal
import socket
import sys
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from etswarm.contracts import wire
from etswarm.contracts.keys import Keys, process_of

LEASE_MS = 1000
CONNECT_TIMEOUT_S = 30.0
MIN_WAIT_S = 1e-3  # shorter waits are polls every POLL_S (see Shell.next_event)
POLL_S = 50e-6
TIMED = ("sense", "actuate", "round")  # the message kinds whose times ETSWARM_TIMING records
DEFAULT_LISTEN = "tcp/127.0.0.1:0"
MODES = ("client", "peer")


def zenoh_config(mode: str, *, listen: list[str] | None = None, connect: list[str] | None = None,
                 file: str | Path | None = None) -> zenoh.Config:
    """A full config dict (notes/zenoh.md: insert_json5 refuses some keys, so build it whole).

    `file` is a user's JSON config (TLS, authentication, ...) merged under ours: its own listen and
    connect endpoints win over the command line's only when the command line gives none."""
    conf: dict[str, Any] = {}
    if file is not None:
        conf = json.loads(Path(file).read_text(encoding="utf-8"))
    conf["mode"] = mode
    conf.setdefault("scouting", {})
    conf["scouting"]["multicast"] = {"enabled": False}
    conf["scouting"]["gossip"] = {"enabled": False}
    conf["scouting"].setdefault("delay", 0)  # peers otherwise spend 500 ms scouting at open, with nothing to scout
    transport = conf.setdefault("transport", {})
    transport.setdefault("link", {}).setdefault("tx", {}).setdefault("lease", LEASE_MS)
    if listen:
        conf["listen"] = {"endpoints": list(listen)}
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
        if mode == "peer":  # a peer opens at once and keeps trying: a process started at the same time may listen a moment later
            conf["connect"]["retry"] = {"period_init_ms": 20, "period_max_ms": 500, "period_increase_factor": 2}
    return zenoh.Config.from_json5(json.dumps(conf))


def zenoh_file_problem(file: str | Path) -> str | None:
    """What is wrong with a --zenoh-config file (None: Zenoh accepts it merged under ours)."""
    try:
        conf = json.loads(Path(file).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return f"a readable JSON file ({exc})"
    if not isinstance(conf, dict):
        return f"a JSON object of Zenoh settings, not a {type(conf).__name__}"
    try:
        zenoh_config("peer", file=file)
    except (zenoh.ZError, TypeError, AttributeError) as exc:
        return f"a configuration Zenoh accepts ({exc})"
    return None


def listen_problem(error: str) -> str:
    """Zenoh's listener error in short: "tcp/127.0.0.1:41721: Address already in use (os error 98)"."""
    found = re.search(r"bound to (\S+?): \[.*?: (.*?\(os error \d+\))", error)
    return f"{found[1]}: {found[2]}" if found else error


def endpoint_parts(endpoint: str) -> tuple[str, str, str]:
    """(protocol, host, port) of a Zenoh endpoint such as tcp/127.0.0.1:7447?opt#cfg; "" where absent."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
    return proto, host, port


def unreachable_because(endpoint: str) -> str:
    """Why a Zenoh session could not be opened to an endpoint, as far as a plain TCP connection can
    tell: Zenoh's own error is the same whether nothing listens or the hub refused the session."""
    proto, host, port = endpoint_parts(endpoint)
    if proto not in ("tcp", "tls") or not port.isdigit():
        return "unreachable"
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=1.0):
            pass
    except OSError as exc:
        return f"nothing accepts connections there ({exc.strerror or exc})"
    return ("something listens there but refused the Zenoh session (wrong or missing credentials or TLS "
            "settings in --zenoh-config, or not a Zenoh endpoint)")


def up_events(events: queue.SimpleQueue[tuple[str, Any]]) -> Callable[[zenoh.Sample], None]:
    """A liveliness callback that queues ("up", (role, name)) for every "up" token declared."""
    def on_up(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            events.put(("up", process_of(sample.key_expr)))
    return on_up


def exit_with_parent() -> None:
    """In a child started by the orchestrator: get SIGTERM when the parent dies (Linux prctl)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Stopped(Exception):
    """The process was told to stop (or lost its orchestrator); `reason` says which."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


BLOCK = zenoh.CongestionControl.BLOCK


class Shell:
    """Session, configuration, liveliness and the event queue of one role process."""

    def __init__(self, role: str, name: str, run: str, connect: list[str], zenoh_file: str | None = None,
                 mode: str = "client", listen: list[str] | None = None, connect_timeout: float = CONNECT_TIMEOUT_S) -> None:
        self.role = role
        self.connect = list(connect)
        self.connect_timeout = connect_timeout
        self.name = name
        self.keys = Keys(run)
        self.events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.held: deque[tuple[str, Any]] = deque()  # events taken ahead of their turn, served first
        self.decode_errors = 0
        self.published: Counter[str] = Counter()  # messages this process sent, per category
        self.awaited: set[tuple[str, str]] = set()  # processes whose "up" token must be seen before this one is alive
        self._config = zenoh_config(mode, connect=connect, listen=listen, file=zenoh_file)
        self._session: zenoh.Session | None = None
        self._keep: list[Any] = []  # declared entities, kept alive until close
        self._publishers: dict[str, zenoh.Publisher] = {}
        timing = os.environ.get("ETSWARM_TIMING")
        if timing and not Path(timing).is_dir():
            raise Stopped(f"ETSWARM_TIMING={timing!r}: expected an existing directory for the timing trace, or unset")
        self._timing_file = Path(timing) / f"{role}-{name}.json" if timing else None
        self.timing: dict[str, list[Any]] = {"put": [], "take": []}  # [kind, n, before, after] / [topic, n, final, arrived, taken]

    # -- lifecycle -------------------------------------------------------------------------------
    def __enter__(self) -> Shell:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda signum, _frame: self.events.put(("signal", signum)))
        self._session = self._open(self.connect_timeout)
        self.subscribe(self.keys.control(), "control")
        self._keep.append(self.session.liveliness().declare_subscriber(
            self.keys.alive("orchestrator", "main"), self._on_orchestrator, history=True))
        return self

    def _open(self, timeout: float) -> zenoh.Session:
        """A client fails at once when nothing listens yet: a process that joins from another machine
        may start before the orchestrator, so keep trying for a while."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return zenoh.open(self._config)
            except zenoh.ZError as exc:
                if "listener" in str(exc):  # its own endpoint is taken: waiting would not free it
                    raise Stopped(f"could not listen on {listen_problem(str(exc))}") from None
                if time.monotonic() > deadline:
                    why = "; ".join(f"{ep}: {unreachable_because(ep)}" for ep in self.connect)
                    raise Stopped(f"could not connect within {timeout:g} s: {why}") from None
                try:  # wait, but wake for SIGTERM / SIGINT
                    topic, _ = self.events.get(timeout=0.25)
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
        assert self._session is not None, "use the shell inside a with block"
        return self._session

    # -- plumbing --------------------------------------------------------------------------------
    def fetch_config(self, timeout: float = 20.0) -> dict[str, Any]:
        """Ask the orchestrator's queryable for this process's configuration."""
        deadline = time.monotonic() + timeout
        key = self.keys.config(self.role, self.name)
        while time.monotonic() < deadline:
            for reply in self.session.get(key, timeout=2.0):
                if reply.ok is not None:
                    msg = wire.decode(reply.ok.payload.to_bytes())
                    if msg["k"] == "error":
                        raise Stopped(f"orchestrator refused configuration: {msg['why']}")
                    self.awaited = {(str(role), str(name)) for role, name in msg.get("await", [])}
                    return msg
            self._raise_if_stopped(0.2)
        raise Stopped(f"no configuration for {self.role}/{self.name} at {key} within {timeout:.0f} s")

    def subscribe(self, key: str, topic: str) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = wire.decode(sample.payload.to_bytes())
            except wire.DecodeError as exc:
                self.decode_errors += 1
                if self.decode_errors <= 10:
                    print(f"{self.role}/{self.name}: dropped undecodable payload on {sample.key_expr}: {exc}", file=sys.stderr)
                return
            if self._timing_file is not None and topic in TIMED:
                msg["_arrived"] = time.perf_counter()
            self.events.put((topic, msg))

        self._keep.append(self.session.declare_subscriber(key, on_sample))

    def publisher(self, key: str) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key, congestion_control=BLOCK)
            self._keep.append(pub)
        return pub

    def put(self, key: str, kind: str, body: dict[str, Any], category: str) -> None:
        before = time.perf_counter()
        self.publisher(key).put(wire.encode(kind, body))
        if self._timing_file is not None and kind in TIMED:
            self.timing["put"].append([kind, body["n"], before, time.perf_counter()])
        self.published[category] += 1

    def ready(self) -> None:
        """Declare "up" (subscriptions in place), wait for the "up" of every process this one publishes
        to, then declare "alive": from then on nothing this process sends can miss its subscriber."""
        liveliness = self.session.liveliness()
        missing = set(self.awaited)
        watch = None
        if missing:
            watch = liveliness.declare_subscriber(self.keys.up_all(), up_events(self.events), history=True)
        self._keep.append(liveliness.declare_token(self.keys.up(self.role, self.name)))
        early: list[tuple[str, Any]] = []
        while missing:
            topic, msg = self.next_event(up=True)
            if topic == "up":
                missing.discard(tuple(msg))
            else:
                early.append((topic, msg))
        if watch is not None:
            watch.undeclare()
        self.held.extend(early)
        self._keep.append(liveliness.declare_token(self.keys.alive(self.role, self.name)))

    def _on_orchestrator(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self.events.put(("orchestrator-gone", None))

    # -- the loop --------------------------------------------------------------------------------
    def next_event(self, timeout: float | None = None, up: bool = False) -> tuple[str, Any]:
        """The next event other than control; raises Stopped on stop, signal or lost orchestrator.
        "up" tokens (seen again through a second link, or late) are skipped unless `up`."""
        if self.held:
            return self.held.popleft()
        while True:
            try:
                if timeout is not None and timeout < MIN_WAIT_S:
                    topic, msg = self._poll(timeout)
                else:
                    topic, msg = self.events.get(timeout=timeout)
            except queue.Empty:
                return "timeout", None
            if topic == "up" and not up:
                continue
            if self._timing_file is not None and topic in TIMED:
                self.timing["take"].append([topic, msg["n"], msg.get("final"), msg.pop("_arrived"), time.perf_counter()])
            return self._unless_stop(topic, msg)

    def _poll(self, timeout: float) -> tuple[str, Any]:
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

    @staticmethod
    def _unless_stop(topic: str, msg: Any) -> tuple[str, Any]:
        """The event as (topic, message), control messages by their kind; Stopped for a stop."""
        if topic == "control":
            if msg["k"] == "stop":
                raise Stopped(f"stop from orchestrator ({msg.get('why', 'run ended')})")
            return msg["k"], msg
        if topic == "signal":
            raise Stopped(f"signal {signal.Signals(msg).name}")
        if topic == "orchestrator-gone":
            raise Stopped("the orchestrator's liveliness token went away")
        return topic, msg

    def _raise_if_stopped(self, wait: float) -> None:
        """While waiting for something else: raise on a stop, keep any other event for later."""
        try:
            topic, msg = self.events.get(timeout=wait)
        except queue.Empty:
            return
        self.held.append(self._unless_stop(topic, msg))

    def wait_for(self, topic: str) -> dict[str, Any]:
        """Block until `topic` arrives, keeping every other event, in order, for next_event.

        Zenoh orders messages per publisher only: the plant's first sensing may arrive before the
        orchestrator's go that made the plant send it."""
        early: list[tuple[str, Any]] = []
        while True:
            got, msg = self.next_event()
            if got == topic:
                self.held.extend(early)
                return msg
            early.append((got, msg))

    def serve(self, subscriptions: dict[str, str], body: Callable[[], None], report: Callable[[], dict[str, Any]]) -> int:
        """The life of every role process: subscribe (key -> topic), declare the liveliness token, wait
        for the orchestrator's go, run `body`, publish the report, then linger until the stop."""
        for key, topic in subscriptions.items():
            self.subscribe(key, topic)
        self.ready()
        self.wait_for("go")
        body()
        self.put(self.keys.report(self.role, self.name), "report", report(), "telemetry")
        self.linger()
        return 0

    def linger(self) -> None:
        """After this process's report: drop late events until the orchestrator's stop (raises Stopped)."""
        while True:
            self.next_event()


def positive_seconds(text: str) -> float:
    """argparse type of a timeout: its error names the value and what is expected."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive number of seconds")
    return value


def run_role(role: str, argv: list[str] | None, body: Callable[[Shell, dict[str, Any]], int]) -> int:
    """Parse the common process arguments, open the shell, fetch the config and run `body`."""
    import argparse

    p = argparse.ArgumentParser(prog=f"python -m etswarm.{role}", description=f"etswarm {role} process")
    p.add_argument("--connect", required=True, action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint of the run's hub, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--run", required=True, metavar="RUN_ID", help="the run id the orchestrator printed")
    p.add_argument("--name", required=True, help="this process's name in the run (e.g. h0 for an agent host)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="Zenoh JSON config (TLS, authentication)")
    p.add_argument("--mode", choices=MODES, default="client",
                   help="client (default): everything through the hub; peer: direct links to every --connect endpoint")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="peer mode: also listen here, for the processes that connect to this one directly")
    p.add_argument("--connect-timeout", type=positive_seconds, default=CONNECT_TIMEOUT_S, metavar="SECONDS",
                   help=f"how long to keep trying to reach the hub (default {CONNECT_TIMEOUT_S:g})")
    p.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.zenoh_config and (problem := zenoh_file_problem(args.zenoh_config)):
        p.error(f"--zenoh-config {args.zenoh_config}: expected {problem}")
    if args.listen and args.mode != "peer":
        p.error(f"--listen {args.listen[0]}: expected together with --mode peer (a client only connects)")
    faulthandler.register(signal.SIGUSR1)  # kill -USR1 PID prints every thread's stack to the log
    np.seterr(over="ignore", invalid="ignore")  # a diverging run is reported by the orchestrator, not by warnings in every log
    if args.exit_with_parent:
        exit_with_parent()
    try:
        with Shell(role, args.name, args.run, args.connect, args.zenoh_config, args.mode, args.listen, args.connect_timeout) as shell:
            config = shell.fetch_config()
            return body(shell, config)
    except Stopped as stop:
        print(f"{role}/{args.name}: {stop.reason}", file=sys.stderr)
        return 0 if stop.reason.startswith("stop from orchestrator") else 1
