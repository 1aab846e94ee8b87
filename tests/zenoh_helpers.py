"""Helpers for tests that drive real runs: a client session on a run's hub, process discovery."""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.keys import Keys
from etswarm.orchestrator.ports import free_endpoint
from etswarm.runtime.zenoh_setup import zenoh_config


def etswarm(*args: str, **kw: Any) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "etswarm.orchestrator", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def descendants(pid: int) -> list[int]:
    """Every live process whose parent chain leads to pid (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                if fields[0] != "Z":
                    parents[int(entry.name)] = int(fields[1])
            except OSError:
                continue
    out, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        out += kids
        frontier += kids
    return out


def processes_of_run(run_id: str) -> list[int]:
    """Live processes whose command line names this run id."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if run_id in cmd and "--run" in cmd and state != "Z":
                found.append(int(entry.name))
    return found


class Watcher:
    """A client on a run's hub that sees its liveliness tokens and its plant telemetry."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.session, self.keys = session, keys
        self.events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.sample = -1
        self._keep = [
            session.liveliness().declare_subscriber(keys.alive_all(), lambda s: self.events.put(("alive", str(s.key_expr))), history=True),
            session.declare_subscriber(keys.telemetry(), self._on_telemetry),
        ]

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:  # a fuzzing test puts garbage on this key too
            self.events.put(("telemetry", codec.decode(sample.payload.to_bytes())))
        except codec.DecodeError:
            pass

    def wait_sample(self, at_least: int, timeout: float = 60.0) -> int:
        deadline = time.monotonic() + timeout
        while self.sample < at_least:
            try:
                topic, msg = self.events.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"run did not reach sample {at_least} (at {self.sample})") from None
            if topic == "telemetry":
                self.sample = max(self.sample, msg.sample)
        return self.sample

    def close(self) -> None:
        for e in self._keep:
            e.undeclare()


def monitor_file(out: Path) -> Path:
    """The credentials a local run makes for tools that watch it (orchestrator/cluster/auth.py)."""
    return out / ".auth" / "monitor-main.json"


@contextmanager
def watch(endpoint: str, run_id: str, out: Path | None = None, timeout: float = 30.0) -> Iterator[Watcher]:
    """Connect to a run's hub as soon as it listens (a client fails at once when nothing listens),
    with the run's monitor credentials when `out` (its output folder) is given."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            file = monitor_file(out) if out is not None else None
            if file is not None and not file.exists():
                raise zenoh.ZError("no credentials yet")
            session = zenoh.open(zenoh_config("client", connect=[endpoint], file=file))
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)  # polling a port that is not listening yet: nothing to wait on
    try:
        w = Watcher(session, Keys(run_id))
        yield w
        w.close()
    finally:
        session.close()


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGKILL) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
    proc.communicate(timeout=30)


__all__ = ["descendants", "etswarm", "free_endpoint", "monitor_file", "processes_of_run", "stop", "watch"]
