"""The in-process bus's scheduler: events in order, timeouts for programs that yield a wait (the wall
clock's), the wall clock in-process end to end."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Report
from etswarm.contracts.reports import AgentReport
from etswarm.orchestrator.cli import main
from etswarm.runtime.admission import Facts
from etswarm.runtime.bus import Program, Stopped
from etswarm.runtime.local_bus import LocalBus

from tests.helpers import raw, write


class FakeClock:
    """Time that passes only when the scheduler sleeps: a test of timeouts that no load can upset."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


class Scripted:
    """A role whose program is given: it subscribes to `topic` on `key`."""

    def __init__(self, key: str, topic: str, program: Any) -> None:
        self.key, self.topic, self._program = key, topic, program
        self.seen: list[tuple[str, Any]] = []

    def subscriptions(self) -> dict[str, str]:
        return {self.key: self.topic}

    def run(self) -> Program:
        return self._program(self)  # type: ignore[no-any-return]

    def report(self) -> dict[str, Any]:
        return {"seen": len(self.seen)}

    @property
    def facts(self) -> Facts:
        raise NotImplementedError


def test_a_program_that_yields_a_wait_is_timed_out_once_it_has_passed_and_events_come_first() -> None:
    clock = FakeClock()
    bus = LocalBus(Keys("t"), clock=clock, sleep=clock.sleep)
    pinger_ep, waiter_ep = bus.endpoint("agent", "p"), bus.endpoint("agent", "w")

    def waiter(role: Scripted) -> Program:
        for wait in (0.5, 0.25, None):
            event = yield wait
            role.seen.append((event[0], clock.now))

    def pinger(role: Scripted) -> Program:
        pinger_ep.put("t/ping", Report("agent", "p", AgentReport()), "barrier")  # before anyone waits: the waiter gets it, no timeout
        yield 2.0
        pinger_ep.put("t/ping", Report("agent", "p", AgentReport()), "barrier")  # at 100 + 0.25 + 2.0, after the waiter's timeout at 0.25 s

    w = Scripted("t/ping", "ping", waiter)
    bus.run([(pinger_ep, Scripted("t/none", "none", pinger)), (waiter_ep, w)])
    assert w.seen == [("ping", 100.0), ("timeout", 100.25), ("ping", 102.0)]
    assert clock.slept == [0.25, 1.75]


def test_programs_that_wait_for_ever_with_nothing_to_come_are_a_stuck_run() -> None:
    clock = FakeClock()
    bus = LocalBus(Keys("t"), clock=clock, sleep=clock.sleep)

    def forever(role: Scripted) -> Program:
        yield None

    with pytest.raises(Stopped, match="in-process run stuck: agent/a wait for messages that nothing will send"):
        bus.run([(bus.endpoint("agent", "a"), Scripted("t/x", "x", forever))])
    assert clock.slept == []


def test_the_wall_clock_runs_in_process(tmp_path: Path) -> None:
    """Paced at 1/dt on the in-process scheduler: every sample run, netem told the end, the wall clock's
    counts reported, the same broadcasts as the virtual clock on this ideal network within a few."""
    data = raw("consensus_fixed")
    data["duration"] = 0.5
    path = write(tmp_path, data)
    for clock in ("wall", "virtual"):
        assert main(["run", str(path), "--engine", "inprocess", "--clock", clock, "--out", str(tmp_path / clock), "--quiet"]) == 0
    wall, virtual = (json.loads((tmp_path / c / "results.json").read_text()) for c in ("wall", "virtual"))
    assert wall["complete"] and wall["clock"] == "wall" and wall["samples"] == virtual["samples"] == 500
    assert set(wall["wall"]) == {"late_samples", "missing_inputs", "max_lag_s"}
    assert wall["wall_time_s"] >= 0.5  # paced: no faster than real time
    assert wall["messages"]["broadcasts"] > 0
    if wall["wall"]["late_samples"] <= 0.05 * wall["samples"]:  # it kept up (a busy machine makes samples late, and counts differ)
        assert abs(wall["messages"]["broadcasts"] - virtual["messages"]["broadcasts"]) <= 0.25 * virtual["messages"]["broadcasts"]
