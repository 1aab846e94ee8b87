"""The orchestrator's watch over a distributed run: one queue of events (liveliness, telemetry, reports,
the broadcast tap, signals), fed by Zenoh callbacks, read here in the main thread.

It waits until every process is alive, then until every report and the final state are in, and ends
the run with a RunError that says what happened: a process that exited (its exit code or signal and
the tail of its log), one that stopped answering (its lease ran out), no progress for the watchdog's
time, or start-up that did not finish (naming who it waits for). No Zenoh here: a unit test feeds
the queue with scripted events.
"""
from __future__ import annotations

import queue
import time
from collections.abc import Callable
from typing import Any

from etswarm.contracts.errors import RunError
from etswarm.contracts.messages import Broadcasts, Report, Telemetries, Telemetry
from etswarm.orchestrator.engines.collector import Collector
from etswarm.orchestrator.processes import EXIT_WAIT_S, Process
from etswarm.orchestrator.signals import Interrupted

POLL_S = 0.2
STRAGGLER_S = 20.0  # start-up: a process not ready this long after the last one that became ready is named
# (or twice as long as the others took to come up, when that is longer: a loaded machine starts them slowly)


class Supervisor:
    def __init__(self, processes: dict[tuple[str, str], Process], collector: Collector,
                 events: queue.SimpleQueue[tuple[str, Any]], not_ready: Callable[[], list[str]],
                 explain: Callable[[Process], tuple[str, str]] | None = None) -> None:
        self.processes = processes
        self.explain = explain or (lambda proc: proc.gone(EXIT_WAIT_S))  # what became of a process whose token went away
        self.collector = collector
        self.events = events
        self.not_ready = not_ready  # who start-up still waits for, the cause first

    def await_ready(self, deadline: float, limit: float, lease_s: float = 3.0, stragglers: bool = True) -> None:
        """Until every process shows its liveliness token. RunError at the deadline, and before it: a
        process started here that is stopped (SIGSTOP, SIGTSTP) for longer than the lease, or (with
        `stragglers`: every process started here at once) processes still not ready STRAGGLER_S after
        the last one that became ready (at least twice as long as the others took), named with what
        start-up waits for."""
        started = last = time.monotonic()
        count = sum(p.ready for p in self.processes.values())
        stopped_since: dict[tuple[str, str], float] = {}
        while not all(p.ready for p in self.processes.values()):
            self.step(POLL_S, "start-up")
            now = time.monotonic()
            if now > deadline:
                raise RunError(f"start-up: not ready within {limit:g} s: {'; '.join(self.not_ready())}")
            ready = sum(p.ready for p in self.processes.values())
            if ready != count:
                count, last = ready, now
            for proc in self.processes.values():
                if proc.ready or not proc.stopped():
                    stopped_since.pop(proc.key, None)
                elif now - stopped_since.setdefault(proc.key, now) > lease_s:
                    proc.hung = True
                    raise RunError(f"start-up: {proc.describe()} is stopped (SIGSTOP or SIGTSTP: state T) and showed no liveliness "
                                   f"token for {now - stopped_since[proc.key]:.1f} s; {'; '.join(self.not_ready())}")
            if stragglers and count and now - last > max(STRAGGLER_S, 2.0 * (last - started)):
                late = [p.describe() for p in self.processes.values() if not p.ready]
                raise RunError(f"start-up: {count} of {len(self.processes)} processes ready, but {', '.join(late)} showed no "
                               f"liveliness token within {now - last:.1f} s of the last of them: {'; '.join(self.not_ready())}")

    def collect(self, waiting: list[tuple[str, str]], watchdog_s: float) -> None:
        """Until every process of `waiting` reported and the final state arrived; RunError when no
        sample completes for `watchdog_s`."""
        last = time.monotonic()
        while not (all(self.processes[k].reported for k in waiting) and self.collector.final_seen):
            before = self.collector.sample
            self.step(POLL_S, "run")
            now = time.monotonic()
            if self.collector.sample != before:
                last = now
            elif now - last > watchdog_s:
                raise RunError(f"no progress for {watchdog_s:.0f} s at sample {self.collector.sample}: the run is stuck")

    def await_report(self, key: tuple[str, str], limit: float) -> None:
        deadline = time.monotonic() + limit
        while not self.processes[key].reported:
            self.step(POLL_S, "end")
            if time.monotonic() > deadline:
                raise RunError(f"{key[0]} did not report within {limit:g} s after the end of the run")

    def catch_up(self, limit: float) -> None:
        """A run that ends early (it diverged) keeps the broadcasts of the samples it completed: wait, at
        most `limit` s, until the tap has every broadcast the plant said was sent before the last state."""
        deadline = time.monotonic() + limit
        while self.collector.tapped_before(self.collector.sample) < self.collector.broadcasts_before:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            try:
                topic, msg = self.events.get(timeout=left)
            except queue.Empty:
                return
            if topic == "bcast" and isinstance(msg, Broadcasts):
                self.collector.broadcasts(msg)

    def step(self, timeout: float, phase: str) -> None:
        try:
            topic, msg = self.events.get(timeout=timeout)
        except queue.Empty:
            self.check_exits(phase)
            return
        if topic == "telemetry" and isinstance(msg, (Telemetry, Telemetries)):
            self.collector.telemetry(msg)
        elif topic == "bcast" and isinstance(msg, Broadcasts):
            self.collector.broadcasts(msg)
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
                how, tail = self.explain(proc)
                raise RunError(f"{proc.describe()} {how} at sample {self.collector.sample} during {phase}{tail}")
        elif topic == "up":
            proc = self.processes.get(msg)
            if proc is not None:
                proc.up = True
        elif topic == "daemon":  # a daemon's token went away: the processes it ran ended with it
            lost = [p for p in self.processes.values() if p.machine == msg and not p.reported]
            if lost:
                names = ", ".join(f"{p.role} {p.name}" for p in lost)
                raise RunError(f"daemon {msg} went away at sample {self.collector.sample} during {phase}: "
                               f"{len(lost)} process(es) ran there ({names})")
        elif topic == "signal":
            raise Interrupted(msg)

    def check_exits(self, phase: str) -> None:
        for proc in self.processes.values():
            if proc.popen is not None and not proc.reported and (code := proc.popen.poll()) is not None:
                how, tail = proc.exit_description(code)
                raise RunError(f"{proc.describe()} {how} at sample {self.collector.sample} during {phase}{tail}")
