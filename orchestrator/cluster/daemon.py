"""`etswarm daemon`: one per machine; it routes the machine's traffic and runs the processes placed on it.

The daemon keeps one Zenoh session in router mode for as long as it runs (its *lab router*): it
listens on loopback and on the endpoints the user names, connects to the orchestrators' endpoint
(`--connect`, retried for ever, so that it is there for every run that comes), declares its liveliness
token (etswarm-lab/daemons/<name>) and answers signed requests on a queryable (orchestrator/cluster/secret.py):

- `info`: its name, host, cores, slots and free slots, the runs it holds;
- `spawn`: a run's processes placed here. For each run it starts a *site router* (a process of its
  own, orchestrator/cluster/site_router.py: router mode, loopback only) with the run's users and access
  control, connected to the run's hub, and starts the processes as clients of it, a few at a time:
  each authenticates as its own user and may put only on its own keys (checked at this first hop);
  the site router's link to the hub may bring in only what the other machines' processes own.
  Cross-machine traffic flows site router to hub router;
- `status`: what became of one of its processes (exit code, the tail of its log);
- `end`: every process of the run gone, the site router closed, the exit codes in the reply.

A run's processes are also reaped when the run's orchestrator goes away (its liveliness token in the
run ends, or never appears) or when all of them have exited; each child gets SIGTERM from the kernel
if the daemon itself dies (the same exit-with-parent as local runs), so a killed daemon leaves nothing
running on its machine. The daemon obeys no request whose signature does not verify with the lab's
secret, which is how it refuses an orchestrator that does not authenticate.
"""
from __future__ import annotations

import dataclasses
import json
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.keys import Keys, LabKeys, check_name
from etswarm.contracts.lab import (
    REQUEST_TYPES,
    AskEnd,
    AskInfo,
    AskSpawn,
    AskStatus,
    DaemonInfo,
    Declined,
    Ended,
    Frames,
    LabReply,
    Placed,
    ProcessStatus,
    SiteNotice,
    Spawned,
)
from etswarm.contracts.messages import Refusal
from etswarm.orchestrator.cluster.auth import (
    Subject,
    access_control,
    merged,
    new_zid,
    private_folder,
    process_subjects,
    union,
    user_of,
    usrpwd,
    write_dictionary,
    write_private,
)
from etswarm.orchestrator.cluster.secret import LAB_RUN, LAB_USER, LabError, Nonces, Secret
from etswarm.orchestrator.ports import endpoint, reserve_port
from etswarm.orchestrator.processes import Process, reap, spawn
from etswarm.runtime.zenoh_setup import NETWORK_LEASE_S, close_within, lease_problem, open_session, zenoh_config

ORCHESTRATOR_WAIT_S = 60.0  # a run whose orchestrator never shows up in it is ended after this long
LINK_WAIT_S = 20.0  # a site router's link to the hub, before its processes start
ANSWER_S = 60.0  # a request's answer waits at most this long for the main thread
# Processes of a run still starting (started, not yet "up") at once, per core: a machine that starts a
# hundred Python processes together spends its cores on their imports all at once, starves the keep-alives
# of the links, and answers the spawn request late; the others wait their turn (Site.start_more).
STARTING_PER_CORE = 4
POLL_S = 0.2
CLOSE_S = 10.0  # the daemon's own session closing at its end, after which it exits without it (close_within)
ROUTER_EXIT_S = 5.0  # a site router closing its session (zenoh-python 1.10's session close was seen to hang at shutdown), then SIGKILL
ENDED_KEPT = 100


SITE_USER = "site"  # the user every daemon's site router presents to a run's hub (its password is the run's)


def refusal(why: str) -> bytes:
    """An unsigned refusal: the asker could not verify a signature made with a secret it lacks."""
    return codec.encode(Refusal(why))


@dataclass
class Site:
    """One run's share of this machine: its site router (a process, orchestrator/cluster/site_router.py) and its processes."""

    run: str
    folder: Path
    router: subprocess.Popen[bytes]
    processes: list[Process]  # every process placed here; the ones waiting their turn have no popen yet
    started: float = field(default_factory=time.monotonic)
    listening: threading.Event = field(default_factory=threading.Event)
    orchestrator_seen: threading.Event = field(default_factory=threading.Event)
    orchestrator_gone: bool = False
    failed: str = ""  # the router's own words when its session could not open
    commands: dict[str, list[str]] = field(default_factory=dict)  # name -> its arguments, for its turn
    up: set[str] = field(default_factory=set)  # names whose "up" token the site router has seen (the reader thread adds)

    def read(self) -> None:
        """The router's notices (contracts/lab.py SiteNotice, framed), in a thread of their own until it ends;
        a frame that is not a notice is the site's failure, a frame too long for one ends the reading."""
        assert self.router.stdout is not None
        frames = Frames()
        while not frames.broken and (data := os.read(self.router.stdout.fileno(), 4096)):
            for one in frames.feed(data):
                try:
                    notice = codec.decode(one)
                except codec.DecodeError as exc:
                    self.failed = self.failed or f"it wrote what is not a notice ({exc})"
                    continue
                if isinstance(notice, SiteNotice):
                    self.take(notice)
        self.listening.set()  # it ended: nobody waits for it any longer
        self.orchestrator_seen.set()

    def take(self, notice: SiteNotice) -> None:
        if notice.what == "listening":
            self.listening.set()
        elif notice.what == "orchestrator seen":
            self.orchestrator_seen.set()
        elif notice.what == "orchestrator gone":
            self.orchestrator_gone = True
        elif notice.what == "up":
            self.up.add(notice.detail)
        elif notice.what == "failed":
            self.failed = notice.detail

    def start_more(self, at_once: int) -> list[Process]:
        """Start waiting processes while fewer than `at_once` are starting (started, neither up nor exited)."""
        starting = sum(1 for p in self.processes if p.popen is not None and p.name not in self.up and p.popen.poll() is None)
        out = []
        for proc in self.processes:
            if starting >= at_once:
                break
            if proc.popen is None:
                spawn(proc, self.commands[proc.name], self.folder / "logs")
                starting += 1
                out.append(proc)
        return out

    @property
    def waiting(self) -> list[Process]:
        return [p for p in self.processes if p.popen is None]

    def why_over(self) -> str | None:
        if self.orchestrator_gone:
            return "its orchestrator went away"
        if self.router.poll() is not None:
            return f"its site router exited with code {self.router.returncode}"
        if not self.orchestrator_seen.is_set() and time.monotonic() - self.started > ORCHESTRATOR_WAIT_S:
            return f"its orchestrator did not appear within {ORCHESTRATOR_WAIT_S:g} s"
        if all(p.popen is not None and p.popen.poll() is not None for p in self.processes):  # (none waiting its turn)
            return "all its processes exited"
        return None


class Daemon:
    def __init__(self, name: str, connect: list[str], secret: Secret, *, listen: list[str] | None = None, slots: int | None = None,
                 zenoh_file: str | None = None, state: Path | None = None, lease_s: float = NETWORK_LEASE_S) -> None:
        self.name = check_name("--name", name)
        self.lease_s = lease_s  # the lab router's; a run's site and processes use the run's lease
        self.connect = connect
        self.secret = secret
        self.slots = slots if slots is not None else default_slots()
        self.zenoh_file = zenoh_file
        self.user_conf: dict[str, Any] = json.loads(Path(zenoh_file).read_text(encoding="utf-8")) if zenoh_file else {}
        self.state = state or default_state(name)
        self.extra_listen = list(listen or [])
        self.sites: dict[str, Site] = {}
        self.ended: dict[str, Ended] = {}  # the last runs' exit codes, for an end asked after they ended
        self.requests: queue.SimpleQueue[tuple[str, bytes, threading.Event, list[bytes]]] = queue.SimpleQueue()
        self.nonces = Nonces()
        self.stopping: str | None = None
        self.unclosed = False  # its session would not close at the end: the process must exit with os._exit
        self.zid = new_zid()

    @property
    def free(self) -> int:
        return self.slots - sum(len(site.processes) for site in self.sites.values())

    def log(self, text: str) -> None:
        print(f"etswarm daemon {self.name}: {text}", file=sys.stderr, flush=True)

    # -- the lab router ----------------------------------------------------------------------------
    def _lab_config(self, listen: list[str]) -> zenoh.Config:
        private_folder(self.state)
        dictionary = self.state / "lab-users.txt"
        password = self.secret.password(LAB_RUN, LAB_USER)
        write_dictionary(dictionary, [(LAB_USER, password)])
        ours = {"id": self.zid, **usrpwd(LAB_USER, password, dictionary)}
        file = self.state / "lab.json"
        write_private(file, json.dumps(merged(self.user_conf, ours)))
        return zenoh_config("router", listen=listen, connect=self.connect, file=file, lease_s=self.lease_s)

    def serve(self) -> int:
        """Serve until SIGTERM or SIGINT; every process of every run is gone when it returns."""
        loopback = reserve_port()
        listen = [endpoint(loopback), *self.extra_listen]
        old = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
        try:
            try:
                session = open_session(self._lab_config(listen))
            finally:
                loopback.close()
            keep: list[Any] = []
            try:
                keep += [session.declare_queryable(LabKeys.query(self.name, "*"), self._on_query),
                         session.liveliness().declare_token(LabKeys.daemon(self.name))]
                self.log(f"up: router on {', '.join(listen)}, connecting to {', '.join(self.connect)}; {self.slots} slots, "
                         f"{os.cpu_count()} cores; state in {self.state}")
                try:
                    while self.stopping is None:
                        try:
                            kind, payload, done, out = self.requests.get(timeout=POLL_S)
                        except queue.Empty:
                            pass
                        else:
                            try:
                                out.append(self._answer(kind, payload))
                            except Exception as exc:  # noqa: BLE001 - a failure here (a disk full, a spawn) must not end the daemon
                                self.log(f"{kind} failed: {type(exc).__name__}: {exc}")
                                out.append(refusal(f"daemon {self.name}: {kind} failed: {type(exc).__name__}: {exc}"))
                            finally:
                                done.set()
                        self._tend()
                finally:
                    for run in list(self.sites):
                        self._end(run, f"the daemon is stopping ({self.stopping or 'error'})")
            finally:  # every run's processes are gone: nothing is lost if the session will not close
                def undeclare() -> None:
                    for entity in reversed(keep):
                        entity.undeclare()

                if not close_within(session, CLOSE_S, undeclare):
                    self.unclosed = True
                    self.log(f"its Zenoh session did not close within {CLOSE_S:g} s; the daemon exits without it")
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
        self.log(f"stopped ({self.stopping})")
        return 0

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.stopping = signal.Signals(signum).name

    def _on_query(self, query: zenoh.Query) -> None:
        """Zenoh's thread: hand the request to the main thread (processes are started there only, so
        that the kernel's exit-with-parent is tied to the thread that lives as long as the daemon)."""
        kind = str(query.key_expr).rsplit("/", 1)[-1]
        payload = query.payload.to_bytes() if query.payload is not None else b""
        done, out = threading.Event(), []  # type: ignore[var-annotated]
        self.requests.put((kind, payload, done, out))
        if done.wait(ANSWER_S) and out:
            query.reply(query.key_expr, out[0])

    # -- requests (main thread) --------------------------------------------------------------------
    def _answer(self, kind: str, payload: bytes) -> bytes:
        try:
            asked = self.secret.open_signed(payload)
            if not isinstance(asked, REQUEST_TYPES):
                raise LabError(f"a {type(asked).__name__}, not a request")
            self.nonces.check(asked.asked, self.name)
            if asked.KIND != kind:
                raise LabError(f"a {asked.KIND!r} request sent to the {kind!r} queryable")
        except LabError as exc:
            self.log(f"refused a {kind!r} request: {exc}")
            return refusal(f"daemon {self.name} refused the request: {exc}")
        nonce, run = asked.asked.nonce, asked.asked.run
        try:
            return self.secret.sign(self._obey(asked))
        except LabError as exc:
            self.log(f"refused {kind} for run {run}: {exc}")
            return self.secret.sign(Declined(nonce, f"daemon {self.name}: {exc}"))

    def _obey(self, asked: AskInfo | AskSpawn | AskStatus | AskEnd) -> LabReply:
        nonce, run = asked.asked.nonce, asked.asked.run
        if isinstance(asked, AskInfo):
            return self.info(nonce)
        if isinstance(asked, AskSpawn):
            existed = run in self.sites
            try:
                return self._spawn(asked)
            except Exception:
                if not existed and run in self.sites:  # this request's own site, part started: none of it stays
                    self._end(run, "its processes could not all be started")
                raise
        if isinstance(asked, AskStatus):
            return self._status(nonce, run, asked.process)
        return dataclasses.replace(self._end(run, "ended by its orchestrator"), nonce=nonce)

    def info(self, nonce: str = "0") -> DaemonInfo:
        return DaemonInfo(nonce, self.name, socket.gethostname()[:255], os.cpu_count() or 1, self.slots, self.free, self.zid,
                          tuple(sorted(self.sites)), os.getpid())

    def _spawn(self, asked: AskSpawn) -> Spawned:
        run = asked.asked.run
        here, everyone = _process_list(asked.processes, "processes"), _process_list(asked.everyone, "everyone")
        if (problem := lease_problem(asked.lease_s)) is not None:
            raise LabError(f"lease_s {asked.lease_s!r:.40}: expected the run's Zenoh lease, {problem}")
        if run in self.sites:
            raise LabError(f"run {run} already has processes here")
        if not here or not set(here) <= set(everyone):
            raise LabError("processes: expected a non-empty part of everyone")
        if len(here) > self.free:
            raise LabError(f"{len(here)} processes placed here, {self.free} of {self.slots} slots free (--slots)")
        site = self._open_site(run, here, everyone, asked.hub_zid, asked.lease_s)
        started = site.start_more(self.starting_at_once)
        waiting = f", {len(site.waiting)} waiting their turn" if site.waiting else ""
        self.log(f"run {run}: started {len(started)} processes ({', '.join(f'{p.role} {p.name}' for p in started)}){waiting}")
        return Spawned(asked.asked.nonce, socket.gethostname()[:255], pids(site))

    def _open_site(self, run: str, here: dict[tuple[str, str], list[int]], everyone: dict[tuple[str, str], list[int]],
                   hub_zid: str, lease_s: float) -> Site:
        keys = Keys(run)
        folder = self.state / "runs" / run
        auth = folder / ".auth"
        private_folder(auth, fresh=True)
        users = {key: (user_of(*key), self.secret.password(run, user_of(*key))) for key in here}
        dictionary = auth / "users.txt"
        write_dictionary(dictionary, list(users.values()))
        others = {key: agents for key, agents in everyone.items() if key not in here}  # behind the hub's link
        subjects = [*process_subjects(keys, here, {}),
                    Subject("hub", {"zids": [hub_zid]}, union(keys, {("orchestrator", "main"): [], **others}))]
        ours = {"id": new_zid(), "access_control": access_control([keys.root], subjects),
                **usrpwd(SITE_USER, self.secret.password(run, SITE_USER), dictionary)}
        write_private(auth / "router.json", json.dumps(merged(self.user_conf, ours)))
        port = reserve_port()
        ep = endpoint(port)
        logs = folder / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        try:
            with open(logs / "site-router.log", "wb") as log:
                router = subprocess.Popen([sys.executable, "-P", "-m", "etswarm.orchestrator.cluster.site_router", "--config", str(auth / "router.json"),
                                           "--listen", ep, *(a for e in self.connect for a in ("--connect", e)), "--run", run,
                                           "--lease", f"{lease_s:g}"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                                          start_new_session=True)
            site = Site(run, folder, router, [])
            threading.Thread(target=site.read, name=f"site-{run}", daemon=True).start()
            site.listening.wait(LINK_WAIT_S)  # the port is held until the router listens on it
        finally:
            port.close()
        # the processes start once the site router has the hub's declarations: the orchestrator's token through it
        if not site.orchestrator_seen.wait(LINK_WAIT_S) or site.failed or site.router.poll() is not None:
            _close_router(site)
            why = (f"could not open: {site.failed}" if site.failed else
                   f"did not reach the run's hub at {', '.join(self.connect)} within {LINK_WAIT_S:g} s")
            raise LabError(f"the site router for run {run} {why}")
        self.sites[run] = site  # from here on, whatever fails, _end reaps what was started
        for (role, name), agents in here.items():  # each started in its turn (Site.start_more)
            file = auth / f"{role}-{name}.json"
            write_private(file, json.dumps(usrpwd(*users[role, name])))  # a client of the site router, on loopback
            site.commands[name] = ["--connect", ep, "--run", run, "--name", name, "--zenoh-config", str(file), "--lease", f"{lease_s:g}",
                                   "--exit-with-parent"]
            site.processes.append(Process(role, name, agents))
        return site

    def _status(self, nonce: str, run: str, name: str) -> ProcessStatus:
        site = self.sites.get(run)
        proc = next((p for p in site.processes if p.name == name), None) if site else None
        if proc is None:
            raise LabError(f"no process {name!r} of run {run} here")
        if proc.popen is None:
            return ProcessStatus(nonce, None, f"waiting its turn to start ({self.starting_at_once} start at once here)", (), None)
        code = proc.popen.poll()
        return ProcessStatus(nonce, code, proc.exit_description(code)[0] if code is not None else "still running",
                             tuple(proc.log_tail(5)), proc.popen.pid)

    def _end(self, run: str, why: str) -> Ended:
        site = self.sites.pop(run, None)
        if site is None:  # ended already (its processes all exited after the stop): what they ended with
            return self.ended.get(run, Ended("0", {}, {}, {}))
        reap(site.processes)
        _close_router(site)
        shutil.rmtree(site.folder / ".auth", ignore_errors=True)
        codes = {p.name: p.exit_code for p in site.processes}
        never = f"; never started: {', '.join(p.name for p in site.waiting)}" if site.waiting else ""
        self.log(f"run {run} ended ({why}): exit codes {codes}{never}")
        self.ended[run] = Ended("0", codes, {p.name: tuple(p.log_tail(5)) for p in site.processes if p.exit_code}, pids(site))
        while len(self.ended) > ENDED_KEPT:
            self.ended.pop(next(iter(self.ended)))
        return self.ended[run]

    def _tend(self) -> None:
        for run, site in list(self.sites.items()):
            if (why := site.why_over()) is not None:
                self._end(run, why)
            elif site.waiting:
                site.start_more(self.starting_at_once)

    @property
    def starting_at_once(self) -> int:
        return STARTING_PER_CORE * (os.cpu_count() or 1)


def _close_router(site: Site) -> None:
    """End a site's router: its stdin closes (it closes its session and exits), SIGKILL if it lingers."""
    try:
        if site.router.stdin is not None:
            site.router.stdin.close()
        site.router.wait(timeout=ROUTER_EXIT_S)
    except subprocess.TimeoutExpired:
        site.router.kill()
        site.router.wait()
    except OSError:
        pass


def pids(site: Site) -> dict[str, int]:
    """The process ids of a site's processes started so far."""
    return {p.name: p.popen.pid for p in site.processes if p.popen is not None}


def _process_list(placed: tuple[Placed, ...], what: str) -> dict[tuple[str, str], list[int]]:
    """(role, name) -> agent ids of a request's processes (their fields were checked as it was decoded)."""
    out: dict[tuple[str, str], list[int]] = {}
    for p in placed:
        if (p.role, p.name) in out:
            raise LabError(f"{what}: {p.role} {p.name} twice")
        out[p.role, p.name] = list(p.agents)
    return out


def default_slots() -> int:
    """Processes a daemon runs at once unless told (--slots): 8 per core; a process hosts --agents-per-process agents."""
    return 8 * (os.cpu_count() or 1)


def default_state(name: str) -> Path:
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "etswarm" / f"daemon-{name}"


