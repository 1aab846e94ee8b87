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

import os
import queue
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.design import Design
from etswarm.contracts.errors import RunError
from etswarm.contracts.keys import Keys, new_run_id, process_of
from etswarm.contracts.messages import Broadcast, Control, Refusal, Report, Telemetry
from etswarm.contracts.scenario import Scenario
from etswarm.orchestrator.collector import Collector
from etswarm.orchestrator.configs import hosts_of, role_configs
from etswarm.orchestrator.ports import endpoint, reserve_port
from etswarm.orchestrator.record import Recorder
from etswarm.orchestrator.signals import SIGNALS, Interrupted
from etswarm.runtime.zenoh_setup import BLOCK, listen_problem, up_events, zenoh_config

STARTUP_TIMEOUT_S = 60.0
STOP_GRACE_S = 2.0
DATA_PATHS = ("auto", "direct", "hub")


@dataclass
class Process:
    role: str
    name: str
    agents: list[int] = field(default_factory=list)
    popen: subprocess.Popen[bytes] | None = None
    log: Path | None = None
    up: bool = False  # subscriptions declared; may still wait for the processes it talks to
    ready: bool = False
    reported: bool = False
    exit_code: int | None = None
    remote: bool = False  # joins from elsewhere (etswarm agent|plant|netem --connect ...); not started here

    def describe(self) -> str:
        who = f"{self.role} process {self.name}"
        if self.agents:
            who += f" (agent{'s' if len(self.agents) > 1 else ''} {', '.join(map(str, self.agents))})"
        if self.popen is not None:
            who += f", pid {self.popen.pid}"
        if self.remote:
            who += ", remote"
        return who

    def join_command(self, endpoint: str, run_id: str) -> str:
        who = f"--id {self.agents[0]}" if self.role == "agent" else ""
        return f"etswarm {self.role} --connect {endpoint} --run {run_id} {who}".strip()


def hub_only_because(remote: bool, zenoh_file: str | None) -> str | None:
    """Why a run has to take the hub path (None: the direct path works): remote processes reach the run
    through the hub only, and a --zenoh-config's TLS or authentication covers the hub's link only."""
    if zenoh_file:
        return "--zenoh-config (its TLS or authentication covers the hub's link only)"
    if remote:
        return "remote processes (they reach the run through the hub)"
    return None


class Launcher:
    def __init__(self, s: Scenario, d: Design, recorder: Recorder, *, out: Path, agents_per_process: int = 1,
                 listen: str | None = None, clock: str = "virtual", zenoh_file: str | None = None,
                 watchdog_s: float = 10.0, progress: Callable[[int], None] | None = None, run_id: str | None = None,
                 remote_agents: frozenset[int] = frozenset(), remote_roles: frozenset[str] = frozenset(),
                 join_timeout_s: float = 120.0, data_path: str = "auto") -> None:
        self.s, self.d, self.rec = s, d, recorder
        self.out = out
        self.clock = clock
        self._reserved: list[socket.socket] = []  # ports chosen for this run's listeners, held until the run ends
        self.listen = listen or self._reserve()
        self.connect = self.listen.replace("0.0.0.0", "127.0.0.1")
        self.zenoh_file = zenoh_file
        self.watchdog_s = watchdog_s
        self.progress = progress
        self.keys = Keys(run_id or new_run_id())
        self.hosts = hosts_of(s, agents_per_process, remote_agents)
        self.processes: dict[tuple[str, str], Process] = {
            ("plant", "plant"): Process("plant", "plant", remote="plant" in remote_roles),
            ("netem", "netem"): Process("netem", "netem", remote="netem" in remote_roles)}
        for host, ids in self.hosts.items():
            self.processes[("agent", host)] = Process("agent", host, ids, remote=any(i in remote_agents for i in ids))
        self.join_timeout_s = join_timeout_s
        self.data_path = self.choose_data_path(data_path)
        # direct path: the endpoints plant and netem listen on, for the processes that talk to them
        self.endpoints = {"plant": self._reserve(), "netem": self._reserve()} if self.data_path == "direct" else {}
        self.configs = {key: codec.encode(config) for key, config in role_configs(s, d, self.hosts, clock).items()}
        self.events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.collector = Collector(s, recorder, progress)
        self.control_sent = 0
        self.stop_sent = False

    def _reserve(self) -> str:
        sock = reserve_port()
        self._reserved.append(sock)
        return endpoint(sock)

    def choose_data_path(self, asked: str) -> str:
        """direct when every process runs here on plain links; hub otherwise (hub_only_because)."""
        why = hub_only_because(any(p.remote for p in self.processes.values()), self.zenoh_file)
        if asked == "direct" and why:
            raise ValueError(f"--data-path direct: not possible with {why}; expected --data-path hub or auto")
        if asked == "auto":
            return "hub" if why else "direct"
        return asked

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
            try:
                self.events.put((topic, codec.decode(sample.payload.to_bytes())))
            except codec.DecodeError as exc:
                print(f"orchestrator: dropped undecodable payload on {sample.key_expr}: {exc}", file=sys.stderr)
        return on_sample

    # -- the run ---------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Run to the end; raises RunError (or Interrupted) with `self.rec` holding what was gathered."""
        old = {sig: signal.signal(sig, lambda signum, _f: self.events.put(("signal", signum))) for sig in SIGNALS}
        started = time.monotonic()
        try:
            try:
                hub = zenoh.open(zenoh_config("peer", listen=[self.listen], file=self.zenoh_file))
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
                    self._await_ready(started)
                    ready_s = time.monotonic() - started
                    self._control(control, "go")
                    self._collect()
                    if self.clock == "wall":
                        self._control(control, "end")
                        self._collect_netem()
                    self._control(control, "stop", why="run complete")
                finally:
                    if not self.stop_sent:
                        try:
                            self._control(control, "stop", why="run ended")
                        except Exception:  # the session may be failing too; _reap still ends every process
                            pass
                    self._reap()
                    for entity in reversed(keep):
                        entity.undeclare()
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
            for sock in self._reserved:
                sock.close()
            self.collector.settle_events()
        return {"startup_s": round(ready_s, 3)}

    def _control(self, publisher: zenoh.Publisher, kind: str, why: str = "") -> None:
        publisher.put(codec.encode(Control(kind, why)))
        self.control_sent += 1
        self.stop_sent = self.stop_sent or kind == "stop"

    def _spawn(self) -> None:
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        remote = [p for p in self.processes.values() if p.remote]
        if remote:
            print(f"etswarm: run {self.keys.run} on {self.listen}: waiting for {len(remote)} remote process(es) to join:",
                  file=sys.stderr)
            for proc in remote:
                print(f"  {proc.join_command(self.listen, self.keys.run)}", file=sys.stderr)
        for proc in self.processes.values():
            if proc.remote:
                continue
            proc.log = logs / f"{proc.role}-{proc.name}.log"
            cmd = [sys.executable, "-P", "-m", f"etswarm.{proc.role}", *self._links(proc.role), "--run", self.keys.run,
                   "--name", proc.name, "--exit-with-parent"]
            if self.zenoh_file:
                cmd += ["--zenoh-config", self.zenoh_file]
            with open(proc.log, "wb") as log:
                proc.popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                              start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def _await_ready(self, started: float) -> None:
        limit = self.join_timeout_s if any(p.remote for p in self.processes.values()) else STARTUP_TIMEOUT_S
        deadline = started + limit
        while not all(p.ready for p in self.processes.values()):
            self._step(timeout=0.2, phase="start-up")
            if time.monotonic() > deadline:
                raise RunError(f"start-up: not ready within {limit:g} s: {'; '.join(self._not_ready())}")

    def _not_ready(self) -> list[str]:
        """Who the start-up is waiting for: a process that is up only waits for another one."""
        why = []
        for p in self.processes.values():
            if p.ready:
                continue
            if p.up:
                why.append(f"{p.describe()}: up, waiting for the processes it talks to")
            elif p.remote:
                why.append(f"{p.describe()}: has not joined ({p.join_command(self.listen, self.keys.run)})")
            else:
                why.append(f"{p.describe()}: did not come up")
        return sorted(why, key=lambda line: ": up, waiting" in line)  # the cause first

    def _collect(self) -> None:
        last = time.monotonic()
        waiting = [k for k in self.processes if k != ("netem", "netem") or self.clock == "virtual"]
        while not (all(self.processes[k].reported for k in waiting) and self.collector.final_seen):
            before = self.collector.sample
            self._step(timeout=0.2, phase="run")
            now = time.monotonic()
            if self.collector.sample != before:
                last = now
            elif now - last > self.watchdog_s:
                raise RunError(f"no progress for {self.watchdog_s:.0f} s at sample {self.collector.sample}: the run is stuck")

    def _collect_netem(self) -> None:
        deadline = time.monotonic() + 10.0
        while not self.processes[("netem", "netem")].reported:
            self._step(timeout=0.2, phase="end")
            if time.monotonic() > deadline:
                raise RunError("netem did not report within 10 s after the end of the run")

    def _step(self, timeout: float, phase: str) -> None:
        try:
            topic, msg = self.events.get(timeout=timeout)
        except queue.Empty:
            self._check_exits(phase)
            return
        if topic == "telemetry" and isinstance(msg, Telemetry):
            self.collector.telemetry(msg)
        elif topic == "bcast" and isinstance(msg, Broadcast):
            self.collector.broadcast(msg)
        elif topic == "report" and isinstance(msg, Report):
            key = self.collector.report(msg)
            if key in self.processes:
                self.processes[key].reported = True
        elif topic == "alive":
            key, present = msg
            proc = self.processes.get(key)
            if proc is None:
                return
            if present:
                proc.ready = True
            elif not proc.reported:
                code = proc.popen.poll() if proc.popen else None
                how = f"exited with code {code}" if code is not None else "stopped answering (its liveliness lease ran out)"
                raise RunError(f"{proc.describe()} {how} at sample {self.collector.sample} during {phase}")
        elif topic == "up":
            proc = self.processes.get(msg)
            if proc is not None:
                proc.up = True
        elif topic == "signal":
            raise Interrupted(msg)

    def _check_exits(self, phase: str) -> None:
        for proc in self.processes.values():
            if proc.popen is not None and not proc.reported and proc.popen.poll() is not None:
                tail = proc.log.read_text(errors="replace").strip().splitlines()[-3:] if proc.log else []
                raise RunError(f"{proc.describe()} exited with code {proc.popen.returncode} at sample {self.collector.sample} "
                               f"during {phase}" + (f": {' | '.join(tail)}" if tail else ""))

    def _reap(self) -> None:
        """Every process gone: wait for the stop to be obeyed, then SIGTERM, then SIGKILL."""
        procs = [p for p in self.processes.values() if p.popen is not None]
        deadline = time.monotonic() + STOP_GRACE_S
        for sig in (None, signal.SIGTERM, signal.SIGKILL):
            for p in procs:
                assert p.popen is not None
                if p.popen.poll() is None and sig is not None:
                    try:
                        os.killpg(p.popen.pid, sig)
                    except ProcessLookupError:
                        pass
            for p in procs:
                assert p.popen is not None
                try:
                    p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
            if all(p.popen is not None and p.popen.poll() is not None for p in procs):
                break
            deadline = time.monotonic() + 1.0
        for p in procs:
            assert p.popen is not None
            p.exit_code = p.popen.poll()

    # -- what the run reports ------------------------------------------------------------------------
    def accounting(self) -> dict[str, Any]:
        out = self.collector.totals(self.control_sent, self.clock)
        reports = self.collector.reports
        out["processes"] = [{"role": p.role, "name": p.name, "agents": p.agents, "pid": p.popen.pid if p.popen else None,
                             "remote": p.remote, "exit_code": p.exit_code, "cpu_s": reports.get((p.role, p.name), {}).get("cpu_s")}
                            for p in self.processes.values()]
        out["hub"] = self.listen
        out["data_path"] = self.data_path
        return out
