"""The distributed engine: one OS process per role, all talking over Zenoh.

The orchestrator's session is the run's hub (a listening peer, loopback by default). On the direct
data path (local runs) plant and netem listen on loopback too and every message crosses one link; on
the hub path (remote processes, a --zenoh-config) the hub forwards every message. It serves each
process its configuration from a queryable, waits for every liveliness token, says go, collects the
plant's telemetry and a tap of the inter-agent broadcasts, and ends the run: on the last report, on a
process that dies or stops answering (its token goes away: within the lease, 3 s), on no progress for
`watchdog_s`, or on SIGINT/SIGTERM. Whatever happens, every process it started is gone when it returns.
"""
from __future__ import annotations

import json
import queue
import secrets
import signal
import socket
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.errors import RunError
from etswarm.contracts.keys import LAB_ROOT, Keys, LabKeys, process_of
from etswarm.contracts.lab import Placed, ProcessStatus, Spawned
from etswarm.contracts.messages import Control, Refusal
from etswarm.contracts.placement import LOCAL, PlacementTable
from etswarm.contracts.reports import AgentReport, RoleReport
from etswarm.contracts.scenario import Scenario
from etswarm.orchestrator.cluster.auth import RunAuth, Subject, any_agent, merged_owned, union
from etswarm.orchestrator.cluster.client import Fleet
from etswarm.orchestrator.cluster.daemon import SITE_USER
from etswarm.orchestrator.cluster.placement import place
from etswarm.orchestrator.cluster.secret import LAB_RUN, LAB_USER, Secret
from etswarm.orchestrator.engines.collector import Collector
from etswarm.orchestrator.engines.remote import announce, choose_data_path, not_ready
from etswarm.orchestrator.engines.role_configs import NETEM, hosts_of, role_configs
from etswarm.orchestrator.engines.run_options import RunOptions
from etswarm.orchestrator.engines.supervisor import Supervisor
from etswarm.orchestrator.outputs.record import Diverged, Recorder
from etswarm.orchestrator.ports import endpoint, reserve_port
from etswarm.orchestrator.processes import EXIT_WAIT_S, Process, reap, spawn
from etswarm.orchestrator.signals import SIGNALS
from etswarm.runtime.admission import Facts, admit
from etswarm.runtime.zenoh_setup import BLOCK, ZenohSettingError, listen_problem, open_session, up_events, zenoh_config

STARTUP_TIMEOUT_S = 60.0
NETEM_REPORT_S = 10.0
CATCH_UP_S = 5.0
END_S = 15.0  # a daemon's reap: the stop's grace, SIGTERM, SIGKILL
END_PER_PROCESS_S = 0.25  # and the exits of its processes, which end together on the machine's cores (200 took over 15 s on 2)
DAEMON_GONE_S = 1.5  # a process gone with its daemon: the daemon's token follows within this


class Launcher:
    def __init__(self, s: Scenario, d: Any, recorder: Recorder, opts: RunOptions, *, out: Path, run_id: str,
                 progress: Callable[[int], None] | None = None, secret: Secret | None = None) -> None:
        """A distributed run of `s` as `opts` says (engine options: orchestrator/engines/run_options.py), its
        results into `out`; `secret`: the lab's, for a run on daemons."""
        self.s, self.d = s, d
        self.lease_s = opts.lease_s  # every session of the run, the hub's and its processes'; daemons are told it
        self.out = out
        self.clock = opts.clock
        self.per_process = opts.agents_per_process
        self._reserved: list[socket.socket] = []  # ports chosen for this run's listeners, held until the run ends
        self.listen = opts.listen or self._reserve()
        self.connect = self.listen.replace("0.0.0.0", "127.0.0.1")
        self.zenoh_file = opts.zenoh_config
        self.watchdog_s = opts.watchdog
        self.keys = Keys(run_id)
        self.join_timeout_s = opts.join_timeout
        self.token = secrets.token_hex(16)  # the run's capability: in every configuration, on every control and report
        self.events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.collector = Collector(s, recorder, progress)
        self.control_sent = 0
        self.stop_sent = False
        self.auth: RunAuth | None = None
        # on daemons (--daemons: [] for all of them) the agents' hosts are known once the daemons are
        self.daemons, self.secret = opts.daemon_names, secret
        self.fleet: Fleet | None = None
        self.table = s.placement or PlacementTable()
        self.endpoints: dict[str, str] = {}  # direct path: the endpoints plant and netem listen on
        if self.daemons is not None:
            self._on_daemons()
        else:
            self._here(opts)

    def _on_daemons(self) -> None:
        """A run on daemons: plant and netem where [placement] puts them, the agents' hosts once the
        daemons are known (`_place`), every link through routers, every session authenticated."""
        assert self.secret is not None, "--daemons needs the lab's secret"
        self.data_path = "routers"
        self.local = self._reserve()  # the hub's loopback endpoint, for the processes started here
        self._plan({}, {("plant", "plant"): self.table.plant, NETEM: self.table.netem})
        self.authenticated = True

    def _here(self, opts: RunOptions) -> None:
        """A run started here, some of its processes perhaps joining from elsewhere (--remote)."""
        self._plan(hosts_of(self.s, opts.agents_per_process, opts.remote_ids), {}, opts.remote_ids, opts.remote_roles)
        self.data_path = choose_data_path(opts.data_path, self.processes.values(), opts.zenoh_config)
        if self.data_path == "direct":
            self.endpoints = {"plant": self._reserve(), "netem": self._reserve()}
        # a local run authenticates every session with secrets of its own; remote joiners cannot know
        # them, so a run with remote processes authenticates only with the user's --zenoh-config
        self.authenticated = opts.zenoh_config is None and not any(p.remote for p in self.processes.values())

    def _plan(self, hosts: dict[str, list[int]], machine: dict[tuple[str, str], str],
              remote_agents: frozenset[int] = frozenset(), remote_roles: frozenset[str] = frozenset()) -> None:
        """The run's processes, what each is told, and the watch over them."""
        self.hosts = hosts
        self.processes: dict[tuple[str, str], Process] = {
            ("plant", "plant"): Process("plant", "plant", remote="plant" in remote_roles),
            NETEM: Process("netem", "netem", remote="netem" in remote_roles)}
        for host, ids in self.hosts.items():
            self.processes[("agent", host)] = Process("agent", host, ids, remote=any(i in remote_agents for i in ids))
        for key, where in machine.items():
            self.processes[key].machine = "" if where == LOCAL else where
        self.facts = Facts.of(self.s, self.hosts, token=self.token)
        self.configs = {key: codec.encode(config) for key, config in role_configs(self.s, self.d, self.hosts, self.clock, self.token).items()}
        self.supervisor = Supervisor(self.processes, self.collector, self.events,
                                     lambda: not_ready(self.processes.values(), self.listen, self.keys.run, self.lease_s), self._explain)

    def _reserve(self) -> str:
        sock = reserve_port()
        self._reserved.append(sock)
        return endpoint(sock)

    # -- configuration ---------------------------------------------------------------------------
    def _links(self, role: str) -> list[str]:
        """The command-line arguments that give a local process its Zenoh links."""
        if self.data_path == "routers":
            return ["--connect", self.local]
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
            if self.daemons is not None:
                self.auth = self._lab_auth()
            elif self.authenticated:
                listeners = {("plant", "plant"), NETEM} if self.data_path == "direct" else set()
                self.auth = RunAuth.create(self.out / ".auth", self.keys, {k: p.agents for k, p in self.processes.items()}, listeners)
            mode, listen = ("router", [self.listen, self.local]) if self.daemons is not None else ("peer", [self.listen])
            try:
                hub = open_session(zenoh_config(mode, listen=listen, file=self._zenoh_file("orchestrator", "main"), lease_s=self.lease_s))
            except zenoh.ZError as exc:  # the port is taken, or a --zenoh-config names files that are not there
                short = listen_problem(str(exc))
                raise RunError(f"the hub could not listen on {short}" if short != str(exc) else
                               f"the hub on {self.listen} could not open: {exc}") from None
            except ZenohSettingError as exc:  # ZENOH_RUNTIME that Zenoh cannot read: no process is started
                raise RunError(str(exc)) from None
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
                    if self.daemons is not None:
                        self._place(session, started)
                    self._spawn()
                    remote = any(p.remote or p.machine for p in self.processes.values())
                    limit = self.join_timeout_s if remote else STARTUP_TIMEOUT_S
                    self.supervisor.await_ready(started + limit, limit, self.lease_s, stragglers=not remote)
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
                    if self.fleet is not None:
                        self._end_on_daemons()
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
        announce(self.processes.values(), self.listen, self.keys.run, self.lease_s)
        for proc in self.processes.values():
            if not proc.remote and not proc.machine:
                args = [*self._links(proc.role), "--run", self.keys.run, "--name", proc.name, "--lease", f"{self.lease_s:g}",
                        "--exit-with-parent"]
                file = self._zenoh_file(proc.role, proc.name)
                spawn(proc, args + (["--zenoh-config", file] if file else []), self.out / "logs")

    # -- on daemons -----------------------------------------------------------------------------------
    def _lab_auth(self) -> RunAuth:
        """The hub's users and access control on daemons: every password derived from the lab's secret
        (orchestrator/cluster/secret.py), plant and netem as its own clients when they run here (each with its
        keys), the site routers as one user that may bring in what any agent host owns and what plant
        and netem own when [placement] puts them on a daemon, the daemons' own sessions on the lab's keys."""
        assert self.secret is not None
        secret, run = self.secret, self.keys.run
        hub_clients = {k: p.agents for k, p in self.processes.items() if not p.machine}  # plant and netem, unless placed on a daemon
        site = merged_owned(any_agent(self.keys), union(self.keys, {k: p.agents for k, p in self.processes.items() if p.machine}))
        lab = {"liveliness_token": [LabKeys.daemons()], "declare_queryable": [LabKeys.daemons_all()], "reply": [LabKeys.daemons_all()]}
        user_conf = json.loads(Path(self.zenoh_file).read_text(encoding="utf-8")) if self.zenoh_file else None
        return RunAuth.create(self.out / ".auth", self.keys, hub_clients, set(), password=lambda user: secret.password(run, user),
                              extra_users={SITE_USER: secret.password(run, SITE_USER), LAB_USER: secret.password(LAB_RUN, LAB_USER)},
                              extra_subjects=[Subject("site", {"usernames": [SITE_USER]}, site), Subject("lab", {"usernames": [LAB_USER]}, lab)],
                              roots=[self.keys.root, LAB_ROOT], merge=user_conf)

    def _place(self, session: zenoh.Session, started: float) -> None:
        """Find the daemons, place the agents' hosts on them, and have each start its share."""
        assert self.secret is not None and self.auth is not None and self.daemons is not None
        fleet = self.fleet = Fleet(session, self.secret, self.keys.run, lambda name: self.events.put(("daemon", name)))
        names = fleet.discover(self.daemons or None, max(1.0, started + self.join_timeout_s - time.monotonic()), self.listen)
        free = {n: fleet.info[n].free for n in names}
        placement, why = place(self.s.followers, self.table, names, free, self.per_process)
        if placement is None:
            raise RunError(f"placement: {why}")
        self._plan(placement.hosts, placement.machine)
        everyone = tuple(Placed(role, name, tuple(p.agents)) for (role, name), p in self.processes.items())
        for daemon, keys in placement.by_machine().items():
            if daemon == LOCAL:
                continue
            answer = fleet.ask(daemon, "spawn", Spawned, processes=tuple(Placed(r, n, tuple(self.processes[r, n].agents)) for r, n in keys),
                               everyone=everyone, hub_zid=self.auth.zid, lease_s=float(self.lease_s))
            for key in keys:
                self.processes[key].pid = answer.pids.get(key[1])

    def _explain(self, proc: Process) -> tuple[str, str]:
        """What became of a process on a daemon whose token went away: its daemon went away (seen
        within a lease), or the daemon's word on its exit."""
        if self.fleet is None or not proc.machine:
            return proc.gone(EXIT_WAIT_S)
        if self.fleet.gone_within(proc.machine, DAEMON_GONE_S):
            return f"ended with its daemon {proc.machine}, which went away", ""
        try:
            status = self.fleet.ask(proc.machine, "status", ProcessStatus, timeout=5.0, process=proc.name)
        except RunError as exc:
            return f"stopped answering ({exc})", ""
        return status.how, (f": {' | '.join(status.log[-3:])}" if status.log else "")

    def _end_on_daemons(self) -> None:
        """Every daemon of the run reaps its processes; their exit codes go into the results."""
        assert self.fleet is not None
        placed = Counter(p.machine for p in self.processes.values() if p.machine)
        for daemon, answer in self.fleet.end_all(lambda name: END_S + END_PER_PROCESS_S * placed[name]).items():
            if isinstance(answer, str):
                if answer != "gone":
                    print(f"orchestrator: {answer}", file=sys.stderr)
                continue
            for proc in self.processes.values():  # the pids: of those started after the spawn's answer too
                if proc.machine == daemon and (code := answer.exit_codes.get(proc.name)) is not None:
                    proc.exit_code = code
                if proc.machine == daemon and proc.pid is None:
                    proc.pid = answer.pids.get(proc.name)
        self.fleet.close()

    def _zenoh_file(self, role: str, name: str) -> str | None:
        """The Zenoh settings of one process: the run's own secret, or the user's --zenoh-config."""
        return self.auth.file(role, name) if self.auth is not None else self.zenoh_file

    # -- what the run reports ------------------------------------------------------------------------
    def accounting(self) -> dict[str, Any]:
        out = self.collector.totals(self.control_sent, self.clock)
        reports = self.collector.reports
        out["processes"] = [{"role": p.role, "name": p.name, "agents": p.agents, "pid": p.popen.pid if p.popen else p.pid,
                             "remote": p.remote, "machine": p.machine or LOCAL, "exit_code": p.exit_code,
                             "cpu_s": rep.cpu_s if (rep := reports.get((p.role, p.name))) is not None else None,
                             "max_rss_mb": rep.max_rss_mb if rep is not None else None,
                             **_run_ahead(rep)}
                            for p in self.processes.values()]
        if self.fleet is not None:
            out["daemons"] = {name: {"host": info.host, "cores": info.cores, "slots": info.slots,
                                     "processes": [p.name for p in self.processes.values() if p.machine == name],
                                     "agents": sorted(i for p in self.processes.values() if p.machine == name for i in p.agents)}
                              for name, info in self.fleet.info.items() if name in self.fleet.used}
        out["hub"] = self.listen
        out["data_path"] = self.data_path
        out["lease_s"] = self.lease_s
        out["authenticated"] = ("lab secret" if self.daemons is not None else "run secret" if self.authenticated
                                else "--zenoh-config" if self.zenoh_file else "none")
        return out


def _run_ahead(rep: RoleReport | None) -> dict[str, int]:
    """An agent host's work on the event clock: the samples it sensed ahead of the plant, and of those
    the samples it sensed again after a rewind (agent/lookahead.py)."""
    if isinstance(rep, AgentReport) and rep.samples_run_ahead is not None and rep.samples_rewound is not None:
        return {"samples_run_ahead": rep.samples_run_ahead, "samples_rewound": rep.samples_rewound}
    return {}
