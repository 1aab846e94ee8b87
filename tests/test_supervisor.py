"""The orchestrator's supervisor alone, fed scripted events (no Zenoh): start-up, the end of a run,
and what it says of a process that exited, was killed or hangs; reaping leaves nothing running."""
from __future__ import annotations

import queue
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from etswarm.contracts.errors import RunError
from etswarm.contracts.messages import Report, Telemetry
from etswarm.contracts.reports import REPORTS
from etswarm.contracts.scenario import parse
from etswarm.orchestrator.engines.collector import Collector
from etswarm.orchestrator.engines.remote import not_ready
from etswarm.orchestrator.engines.supervisor import Supervisor
from etswarm.orchestrator.outputs.record import Recorder
from etswarm.orchestrator.processes import Process, reap
from etswarm.orchestrator.signals import Interrupted

from tests.helpers import small


def setup(*extra: Process) -> tuple[Supervisor, queue.SimpleQueue[tuple[str, Any]], dict[tuple[str, str], Process]]:
    s = parse(small(0.002))
    procs = {p.key: p for p in (Process("plant", "plant"), Process("netem", "netem"), Process("agent", "h0", [1, 2, 3, 4]), *extra)}
    events: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
    sup = Supervisor(procs, Collector(s, Recorder(s)), events, lambda: not_ready(procs.values(), "tcp/127.0.0.1:7447", "r1", 1.0))
    return sup, events, procs


def child(tmp_path: Path, code: str) -> Process:
    proc = Process("agent", "h1", [5])
    proc.log = tmp_path / "agent-h1.log"
    with open(proc.log, "wb") as log:
        proc.popen = subprocess.Popen([sys.executable, "-c", code], stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    return proc


def test_start_up_waits_for_every_alive_token_and_names_who_it_still_waits_for() -> None:
    sup, events, procs = setup()
    for key in procs:
        events.put(("up", key))
    for key in list(procs)[:2]:
        events.put(("alive", (key, True)))
    with pytest.raises(RunError, match=r"start-up: not ready within 0.5 s: agent process h0 \(agents 1, 2, 3, 4\): up, waiting"):
        sup.await_ready(deadline=time.monotonic() + 0.5, limit=0.5)  # takes what came, then says who is missing
    events.put(("alive", (("agent", "h0"), True)))
    sup.await_ready(deadline=float("inf"), limit=60)
    assert all(p.ready for p in procs.values())


def test_start_up_names_a_process_stopped_before_its_token_after_the_lease_not_after_the_limit(tmp_path: Path) -> None:
    proc = child(tmp_path, "import signal; signal.pause()")
    sup, events, procs = setup(proc)
    assert proc.popen is not None
    proc.popen.send_signal(signal.SIGSTOP)
    for key in procs:
        events.put(("up", key))
        if key != proc.key:
            events.put(("alive", (key, True)))
    try:
        with pytest.raises(RunError, match=r"start-up: agent process h1 \(agent 5\), pid \d+ is stopped \(SIGSTOP or SIGTSTP: state T\) "
                                           r"and showed no liveliness token for 0\.\d s; agent process h1 \(agent 5\), pid \d+: up, waiting"):
            sup.await_ready(deadline=float("inf"), limit=60, lease_s=0.5)
        assert proc.hung
    finally:
        reap(list(procs.values()))  # whatever the outcome: no stopped child outlives the test
    assert proc.exit_code == -signal.SIGKILL


def test_start_up_names_a_process_that_lags_far_behind_the_others(monkeypatch: pytest.MonkeyPatch) -> None:
    import etswarm.orchestrator.engines.supervisor as supervisor

    monkeypatch.setattr(supervisor, "STRAGGLER_S", 0.5)
    sup, events, procs = setup()
    for key in list(procs)[:2]:
        events.put(("alive", (key, True)))
    with pytest.raises(RunError, match=r"start-up: 2 of 3 processes ready, but agent process h0 \(agents 1, 2, 3, 4\) showed no "
                                       r"liveliness token within 0\.\d s of the last of them: agent process h0"):
        sup.await_ready(deadline=float("inf"), limit=60)


def test_the_run_ends_when_every_report_and_the_final_state_are_in() -> None:
    sup, events, procs = setup()
    states = {i: np.zeros(2) for i in range(5)}
    for k in (0, 1, 2):
        events.put(("telemetry", Telemetry(k, states)))
    for role, name in procs:  # each role counts only what it publishes (the plant its sensing)
        events.put(("report", Report(role, name, REPORTS[role](published={"sensing": 6} if role == "plant" else {"barrier": 2}))))
    sup.collect(list(procs), watchdog_s=60)
    assert sup.collector.final_seen and sup.collector.sample == 2 and all(p.reported for p in procs.values())
    assert sup.collector.totals(control_sent=1, clock="virtual")["plumbing"]["sensing"] == 6


def test_a_process_that_exited_is_named_with_its_exit_code_and_the_tail_of_its_log(tmp_path: Path) -> None:
    proc = child(tmp_path, "import sys; print('agent 5 crashed at sample 0 (scripted fault)'); sys.exit(3)")
    sup, events, _ = setup(proc)
    assert proc.popen is not None
    proc.popen.wait(timeout=60)
    events.put(("alive", (proc.key, False)))
    with pytest.raises(RunError) as err:
        sup.step(1.0, "run")
    assert str(err.value) == (f"agent process h1 (agent 5), pid {proc.popen.pid} exited with code 3 at sample 0 during run: "
                              "agent 5 crashed at sample 0 (scripted fault)")


def test_a_killed_process_is_named_with_its_signal(tmp_path: Path) -> None:
    proc = child(tmp_path, "import signal; signal.pause()")
    sup, events, _ = setup(proc)
    assert proc.popen is not None
    proc.popen.send_signal(signal.SIGKILL)
    proc.popen.wait(timeout=60)
    with pytest.raises(RunError, match="was killed by SIGKILL at sample 0 during start-up"):
        sup.step(0.0, "start-up")  # nothing queued: it looks at its children


def test_a_hung_process_is_said_to_have_stopped_answering_and_is_killed_at_once(tmp_path: Path) -> None:
    proc = child(tmp_path, "import signal; signal.pause()")
    sup, events, procs = setup(proc)
    assert proc.popen is not None
    proc.popen.send_signal(signal.SIGSTOP)
    events.put(("alive", (proc.key, False)))
    with pytest.raises(RunError, match=r"h1 \(agent 5\), pid \d+ stopped answering \(its liveliness lease ran out\)"):
        sup.step(1.0, "run")
    assert proc.hung
    reap(list(procs.values()))
    assert proc.exit_code == -signal.SIGKILL  # not SIGTERM: a stopped process cannot obey one


def test_a_signal_interrupts_the_run() -> None:
    sup, events, _ = setup()
    events.put(("signal", signal.SIGTERM))
    with pytest.raises(Interrupted):
        sup.step(1.0, "run")


def test_a_run_that_ends_early_waits_for_the_broadcasts_the_plant_counted() -> None:
    """Broadcasts reach the orchestrator's tap on other links than the plant's telemetry: when a run
    diverges at a sample, the broadcasts sent before it may still be on their way."""
    from etswarm.contracts.messages import Broadcast, Broadcasts

    sup, events, _ = setup()
    sup.collector.telemetry(Telemetry(2, {i: np.zeros(2) for i in range(5)}, broadcasts_before=2))
    events.put(("bcast", Broadcasts(0, "h0", (Broadcast(1, 0, 0, "initial", np.zeros(2)),))))
    events.put(("bcast", Broadcasts(1, "h1", (Broadcast(2, 1, 0, "initial", np.zeros(2)),))))
    events.put(("bcast", Broadcasts(2, "h2", (Broadcast(3, 2, 0, "initial", np.zeros(2)),))))  # of sample 2 itself: not waited for
    sup.catch_up(limit=60)
    assert sup.collector.tapped_before(2) == 2
    started = time.monotonic()
    sup.collector.broadcasts_before = 5  # more than will ever come: it gives up at its limit
    sup.catch_up(limit=0.2)
    assert time.monotonic() - started < 30


@pytest.mark.parametrize("role", ["plant", "netem", "agent"])
def test_a_role_whose_parent_died_before_it_started_ends_at_once(role: str) -> None:
    """The spawner's pid travels in ETSWARM_PARENT_PID; a role started with --exit-with-parent whose
    parent is not that process (it died between the fork and the role's first line) exits at once with
    code 3, instead of waiting a minute for a configuration nobody will serve."""
    import os

    from etswarm.runtime.parent import PARENT_GONE_EXIT

    cmd = [sys.executable, "-P", "-m", f"etswarm.{role}", "--connect", "tcp/127.0.0.1:9", "--run", "gone", "--name", "x", "--exit-with-parent"]
    started = time.monotonic()
    done = subprocess.run(cmd, env={**os.environ, "ETSWARM_PARENT_PID": "1"}, capture_output=True, timeout=120)
    assert done.returncode == PARENT_GONE_EXIT, done.stderr
    assert time.monotonic() - started < 60  # it did not wait for the configuration (a generous bound: the machine may be busy)
