"""The OS processes of a run: starting them, telling what became of one, and ending every one.

Each local process gets its own session (process group) and log file; whatever happens, `reap`
leaves none running: it waits a grace period for the stop to be obeyed, then SIGTERM, then SIGKILL,
and kills at once a process known to hang (a SIGSTOPped process obeys nothing).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from etswarm.runtime.parent import process_state

STOP_GRACE_S = 2.0
EXIT_WAIT_S = 3.0  # a process whose liveliness token went away (and that is not stopped) is given this long to be seen exiting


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
    hung: bool = False  # its liveliness lease ran out while it still runs
    exit_code: int | None = None
    remote: bool = False  # joins from elsewhere (etswarm agent|plant|netem --connect ...); not started here
    machine: str = ""  # the daemon that runs it (etswarm run --daemons); "" when started here or joining by hand
    pid: int | None = None  # its pid on its daemon's machine

    @property
    def key(self) -> tuple[str, str]:
        return self.role, self.name

    def describe(self) -> str:
        who = f"{self.role} process {self.name}"
        if self.agents:
            who += f" (agent{'s' if len(self.agents) > 1 else ''} {', '.join(map(str, self.agents))})"
        if self.popen is not None:
            who += f", pid {self.popen.pid}"
        if self.machine:
            who += f", on daemon {self.machine}" + (f" pid {self.pid}" if self.pid else "")
        if self.remote:
            who += ", remote"
        return who

    def join_command(self, endpoint: str, run_id: str, lease_s: float) -> str:
        who = f" --id {self.agents[0]}" if self.role == "agent" else ""
        return f"etswarm {self.role} --connect {endpoint} --run {run_id}{who} --lease {lease_s:g}"

    def gone(self, wait: float = 0.0) -> tuple[str, str]:
        """What became of a process whose liveliness token went away: its exit (code or signal, and the
        tail of its log) once it is seen to have exited within `wait`, or that it stopped answering."""
        if self.popen is not None and not self.stopped():
            try:
                self.popen.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                pass
        code = self.popen.poll() if self.popen is not None else None
        if code is None:
            self.hung = self.popen is not None
            return "stopped answering (its liveliness lease ran out)", ""
        return self.exit_description(code)

    def stopped(self) -> bool:
        """Stopped by a signal (SIGSTOP, SIGTSTP: state T in /proc): it cannot be exiting."""
        return self.popen is not None and process_state(self.popen.pid) in ("T", "t")

    def exit_description(self, code: int) -> tuple[str, str]:
        """("exited with code 3" or "was killed by SIGKILL", ": the | last lines | of its log")."""
        how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        tail = self.log_tail()
        return how, (f": {' | '.join(tail)}" if tail else "")

    def log_tail(self, lines: int = 3) -> list[str]:
        if self.log is None or not self.log.exists():
            return []
        return self.log.read_text(errors="replace").strip().splitlines()[-lines:]


def spawn(proc: Process, args: list[str], logs: Path) -> None:
    """Start `python -P -m etswarm.<role> ARGS`: -P keeps the working folder off sys.path, so that a
    user's plant.py or agent.py there cannot stand in for etswarm's modules."""
    logs.mkdir(parents=True, exist_ok=True)
    proc.log = logs / f"{proc.role}-{proc.name}.log"
    cmd = [sys.executable, "-P", "-m", f"etswarm.{proc.role}", *args]
    with open(proc.log, "wb") as log:
        proc.popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                      start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1", "ETSWARM_PARENT_PID": str(os.getpid())})


def reap(processes: list[Process]) -> None:
    """Every process gone: a hung one is killed at once; the others get STOP_GRACE_S to obey the stop,
    then SIGTERM, then SIGKILL."""
    procs = [p for p in processes if p.popen is not None]
    for p in procs:
        if p.hung:
            _signal(p, signal.SIGKILL)
    deadline = time.monotonic() + STOP_GRACE_S
    for sig in (None, signal.SIGTERM, signal.SIGKILL):
        for p in procs:
            if sig is not None:
                _signal(p, sig)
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


def _signal(p: Process, sig: int) -> None:
    assert p.popen is not None
    if p.popen.poll() is None:
        try:
            os.killpg(p.popen.pid, sig)
        except ProcessLookupError:
            pass
