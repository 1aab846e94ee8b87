"""The distributed engine: one OS process per role, all talking over Zenoh.

The orchestrator's session is the run's hub (a listening peer, loopback by default). On the direct
data path (local runs) plant and netem listen on loopback too and every message crosses one link; on
the hub path (remote processes, a --zenoh-config) the hub forwards every message. It serves each
process its configuration from a queryable, waits for every liveliness token, says go, collects the
plant's telemetry and a tap of the inter-agent broadcasts, and ends the run: on the last report, on a
process that dies or stops answering (its token goes away: lease 1 s), on no progress for
`watchdog_s`, or on SIGINT/SIGTERM. Whatever happens, every process it started is gone when it returns.
"""
from __future__ import annotations

import queue
import secrets
import signal
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.admission import Facts, admit
from etswarm.contracts.errors import RunError
from etswarm.contracts.keys import Keys, new_run_id, process_of
from etswarm.contracts.messages import Control, Refusal
from etswarm.contracts.scenario import Scenario
from etswarm.orchestrator.auth import RunAuth
from etswarm.orchestrator.collector import Collector
from etswarm.orchestrator.configs import NETEM, hosts_of, role_configs
from etswarm.orchestrator.joining import announce, choose_data_path, not_ready
from etswarm.orchestrator.ports import endpoint, reserve_port
from etswarm.orchestrator.processes import Process, reap, spawn
from etswarm.orchestrator.record import Diverged, Recorder
from etswarm.orchestrator.signals import SIGNALS
from etswarm.orchestrator.supervisor import Supervisor
from etswarm.runtime.zenoh_setup import BLOCK, listen_problem, up_events, zenoh_config

STARTUP_TIMEOUT_S = 60.0
NETEM_REPORT_S = 10.0
CATCH_UP_S = 5.0


class Launcher:
    def __init__(self, s: Scenario, d: Any, recorder: Recorder, *, out: Path, agents_per_process: int = 1,
                 listen: str | None = None, clock: str = "virtual", zenoh_file: str | None = None,
                 watchdog_s: float = 10.0, progress: Callable[[int], None] | None = None, run_id: str | None = None,
                 remote_agents: frozenset[int] = frozenset(), remote_roles: frozenset[str] = frozenset(),
                 join_timeout_s: float = 120.0, data_path: str = "auto") -> None:
        self.out = out
        self.clock = clock
        self._reserved: list[socket.socket] = []  # ports chosen for this run's listeners, held until the run ends
        self.listen = listen or self._reserve()
        self.connect = self.listen.replace("0.0.0.0", "127.0.0.1")
        self.zenoh_file = zenoh_file
        self.watchdog_s = watchdog_s
        self.keys = Keys(run_id or new_run_id())
        self.hosts = hosts_of(s, agents_per_process, remote_agents)
        self.processes: dict[tuple[str, str], Process] = {
            ("plant", "plant"): Process("plant", "plant", remote="plant" in remote_roles),
            NETEM: Process("netem", "netem", remote="netem" in remote_roles)}
        for host, ids in self.hosts.items():
            self.processes[("agent", host)] = Process("agent", host, ids, remote=any(i in remote_agents for i in ids))
        self.join_timeout_s = join_timeout_s
        self.data_path = choose_data_path(data_path, self.processes.values(), zenoh_file)
        # direct path: the endpoints plant and netem listen on, for the processes that talk to them
        self.endpoints = {"plant": self._reserve(), "netem": self._reserve()} if self.data_path == "direct" else {}
        self.token = secrets.token_hex(16)  # the run's capability: in every configuration, on every control and report
        self.facts = Facts.of(s, self.hosts, token=self.token)
        self.configs = {key: codec.encode(config) for key, config in role_configs(s, d, self.hosts, clock, self.token).items()}
        self.events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.collector = Collector(s, recorder, progress)
        self.supervisor = Supervisor(self.processes, self.collector, self.events,
                                     lambda: not_ready(self.processes.values(), self.listen, self.keys.run))
        self.control_sent = 0
        self.stop_sent = False
        # a local run authenticates every session with secrets of its own; remote joiners cannot know
        # them, so a run with remote processes authenticates only with the user's --zenoh-config
        self.authenticated = zenoh_file is None and not any(p.remote for p in self.processes.values())
        self.auth: RunAuth | None = None

    def _reserve(self) -> str:
        sock = reserve_port()
        self._reserved.append(sock)
        return endpoint(sock)

    # -- configuration ---------------------------------------------------------------------------
    def _links(self, role: str) -> list[str]:
        """The command-line arguments that give a local process its Zenoh links."""
        if self.data_path == "hub":
            return ["--connect", self.connect]
        listen = ["--listen", self.endpoints[role]] if role in self.endpoints else []
        talks_to = {"plant": [], "netem": ["plant"], "agent": ["plant", "netem"]}[role]
        connect = [arg for ep in [self.connect, *(self.endpoints[r] for r in talks_to)] for arg in ("--connect", ep)]
        return ["--mode", "peer", *listen, *connect]

    def _on_query(self, query: zenoh.Query) -> None:
        key = process_of(query.key_expr)
        payload = self.configs.get(key) or codec.encode(Refusal(f"no process {key[0]}/{key[1]} in run {self.keys.run}"))
        query.reply(query.key_expr, payload)

    # -- callbacks (zenoh threads) -> the event queue ----------------------------------------------------
    def _on_alive(self, sample: zenoh.Sample) -> None:
        self.events.put(("alive", (process_of(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)))

    def _tap(self, topic: str) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            msg, why = admit(topic, str(sample.key_expr), sample.payload.to_bytes(), self.facts)
            if why is None:
                self.events.put((topic, msg))
                return
            where, first = self.collector.dropped.note(str(sample.key_expr), self.keys.root)
            if first:
                print(f"orchestrator: dropped a payload on {where} ({why}); later ones on this key are only counted", file=sys.stderr)
        return on_sample

    # -- the run ---------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Run to the end; raises RunError (or Interrupted) with the recorder holding what was gathered."""
        old = {sig: signal.signal(sig, lambda signum, _f: self.events.put(("signal", signum))) for sig in SIGNALS}
        started = time.monotonic()
        try:
            if self.authenticated:
                listeners = {("plant", "plant"), NETEM} if self.data_path == "direct" else set()
                self.auth = RunAuth.create(self.out / ".auth", self.keys, {k: p.agents for k, p in self.processes.items()}, listeners)
            try:
                hub = zenoh.open(zenoh_config("peer", listen=[self.listen], file=self._zenoh_file("orchestrator", "main")))
            except zenoh.ZError as exc:  # the port is taken, or a --zenoh-config names files that are not there
                short = listen_problem(str(exc))
                raise RunError(f"the hub could not listen on {short}" if short != str(exc) else
                               f"the hub on {self.listen} could not open: {exc}") from None
            with hub as session:
                keep: list[Any] = [
                    session.declare_queryable(self.keys.config_all(), self._on_query),
                    session.liveliness().declare_subscriber(self.keys.alive_all(), self._on_alive, history=True),
                    session.liveliness().declare_subscriber(self.keys.up_all(), up_events(self.events.put), history=True),
                    session.declare_subscriber(self.keys.telemetry(), self._tap("telemetry")),
                    session.declare_subscriber(self.keys.report_all(), self._tap("report")),
                    session.declare_subscriber(self.keys.broadcast_all(), self._tap("bcast")),
                ]
                control = session.declare_publisher(self.keys.control(), congestion_control=BLOCK)
                keep.append(session.liveliness().declare_token(self.keys.alive("orchestrator", "main")))
                try:
                    self._spawn()
                    remote = any(p.remote for p in self.processes.values())
                    limit = self.join_timeout_s if remote else STARTUP_TIMEOUT_S
                    self.supervisor.await_ready(started + limit, limit)
                    ready_s = time.monotonic() - started
                    self._control(control, "go")
                    waiting = [k for k in self.processes if k != NETEM or self.clock != "wall"]
                    try:
                        self.supervisor.collect(waiting, self.watchdog_s)
                    except Diverged:  # its broadcasts up to there may still be on their way to the tap
                        self.supervisor.catch_up(CATCH_UP_S)
                        raise
                    if self.clock == "wall":  # netem routes until told the samples are over
                        self._control(control, "end")
                        self.supervisor.await_report(NETEM, NETEM_REPORT_S)
                    self._control(control, "stop", why="run complete")
                finally:
                    if not self.stop_sent:
                        try:
                            self._control(control, "stop", why="run ended")
                        except Exception:  # the session may be failing too; reap still ends every process
                            pass
                    reap(list(self.processes.values()))
                    for entity in reversed(keep):
                        entity.undeclare()
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
            for sock in self._reserved:
                sock.close()
            if self.auth is not None:
                self.auth.remove()
            self.collector.settle_events()
        return {"startup_s": round(ready_s, 3)}

    def _control(self, publisher: zenoh.Publisher, kind: str, why: str = "") -> None:
        publisher.put(codec.encode(Control(kind, why, self.token)))
        self.control_sent += 1
        self.stop_sent = self.stop_sent or kind == "stop"

    def _spawn(self) -> None:
        announce(self.processes.values(), self.listen, self.keys.run)
        for proc in self.processes.values():
            if not proc.remote:
                args = [*self._links(proc.role), "--run", self.keys.run, "--name", proc.name, "--exit-with-parent"]
                file = self._zenoh_file(proc.role, proc.name)
                spawn(proc, args + (["--zenoh-config", file] if file else []), self.out / "logs")

    def _zenoh_file(self, role: str, name: str) -> str | None:
        """The Zenoh settings of one process: the run's own secret, or the user's --zenoh-config."""
        return self.auth.file(role, name) if self.auth is not None else self.zenoh_file

    # -- what the run reports ------------------------------------------------------------------------
    def accounting(self) -> dict[str, Any]:
        out = self.collector.totals(self.control_sent, self.clock)
        reports = self.collector.reports
        out["processes"] = [{"role": p.role, "name": p.name, "agents": p.agents, "pid": p.popen.pid if p.popen else None,
                             "remote": p.remote, "exit_code": p.exit_code, "cpu_s": reports.get((p.role, p.name), {}).get("cpu_s")}
                            for p in self.processes.values()]
        out["hub"] = self.listen
        out["data_path"] = self.data_path
        out["authenticated"] = "run secret" if self.authenticated else ("--zenoh-config" if self.zenoh_file else "none")
        return out
