"""The distributed engine with real processes and real Zenoh sessions on loopback."""
from __future__ import annotations

import contextlib
import copy
import csv
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from etswarm.orchestrator import ports as port_choice
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.ports import AVOID, LOWEST, bindable, ephemeral_range, free_port, reserve_port
from etswarm.runtime.zenoh_setup import LEASE_S, zenoh_config

from tests.helpers import SCENARIOS, diverging, raw, small, write
from tests.zenoh_helpers import descendants, etswarm, free_endpoint, processes_of_run, stop, watch


def run(path: Path, out: Path, *extra: str, engine: str = "distributed") -> dict[str, Any]:
    assert main(["run", str(path), "--engine", engine, "--out", str(out), "--quiet", *extra]) == 0
    return json.loads((out / "results.json").read_text())


def short(name: str, duration: float) -> dict[str, Any]:
    data = copy.deepcopy(raw(name))
    data["duration"] = duration
    if "topology" in data and "schedule" in data["topology"]:
        data["topology"]["schedule"] = [e for e in data["topology"]["schedule"] if e["t"] < duration]
    return data


@pytest.mark.parametrize("name, duration, per_process, data_path", [
    ("consensus_fixed", 3.0, 1, "direct"), ("consensus_switching", 3.3, 1, "direct"), ("containment", 3.0, 3, "direct"),
    ("consensus_switching", 3.0, 2, "hub")])
def test_distributed_equals_inprocess_bit_for_bit(tmp_path: Path, name: str, duration: float, per_process: int, data_path: str) -> None:
    path = write(tmp_path, short(name, duration))
    ref = run(path, tmp_path / "ref", engine="inprocess")
    dist = run(path, tmp_path / "dist", "--agents-per-process", str(per_process), *(["--data-path", "hub"] if data_path == "hub" else []))
    assert dist["engine"] == "distributed" and dist["clock"] == "virtual" and dist["complete"]
    assert dist["data_path"] == data_path  # auto picks direct for a local run
    assert dist["lease_s"] == 3.0  # a hung process is seen gone within about three seconds
    for key in ("broadcasts", "switch_broadcasts", "final_error", "initial_error", "mean_interval_s", "min_interval_s"):
        assert dist[key] == ref[key], key
    assert (tmp_path / "dist" / "trace.csv").read_bytes() == (tmp_path / "ref" / "trace.csv").read_bytes()
    assert (tmp_path / "dist" / "events.csv").read_bytes() == (tmp_path / "ref" / "events.csv").read_bytes()
    assert dist["messages"]["per_link"] == ref["messages"]["per_link"]
    # inter-agent messages apart from plumbing
    n = dist["samples"]
    assert dist["messages"]["broadcasts"] == sum(ref["broadcasts"].values()) + sum(ref["switch_broadcasts"].values())
    hosts = -(-4 // per_process)
    # one provisional input per host and sample, a final one only after a delivery
    assert dist["plumbing"]["sensing"] == n * hosts
    assert n * hosts < dist["plumbing"]["actuation"] <= n * hosts + dist["messages"]["delivered"]
    # netem routes exactly the samples with a broadcast (no delay here); round and routed markers, the
    # end markers to every host and to netem, go and stop
    with open(tmp_path / "ref" / "events.csv") as f:
        samples_with_broadcasts = {row["sample"] for row in csv.DictReader(f)}
    assert dist["netem_rounds"] == len(samples_with_broadcasts)
    assert dist["plumbing"]["barrier"] == 2 * dist["netem_rounds"] + hosts + 1 + 2
    assert dist["decode_errors"] == 0
    assert all(p["exit_code"] == 0 for p in dist["processes"]) and len(dist["processes"]) == 2 + hosts


def test_a_diverging_run_ends_at_the_same_sample_in_both_engines_and_keeps_its_record(tmp_path: Path) -> None:
    """tests/helpers.py diverging(): the states grow like e^(100 t) with no broadcast to correct the
    estimates. Both engines stop where an error is first not finite, name it, write every file (JSON
    null for what is not finite) and agree on everything up to there; the report reads the run."""
    path = write(tmp_path, diverging())
    outs = {}
    for engine in ("inprocess", "distributed"):
        out = tmp_path / engine
        assert main(["run", str(path), "--engine", engine, "--out", str(out), "--quiet"]) == 1
        outs[engine] = json.loads((out / "results.json").read_text())  # strict JSON: parses without inf/nan
        res = outs[engine]
        assert res["complete"] is False and res["error"].startswith("the run diverged: the error of follower")
        assert 10 < res["samples"] < 8000 and f"by sample {res['samples']} " in res["error"]
        assert None in res["final_error"].values() and all(v is not None and v < 10 for v in res["initial_error"].values())
        assert (out / "run.rrd").stat().st_size > 0
    ref, dist = outs["inprocess"], outs["distributed"]
    for key in ("samples", "error", "broadcasts", "final_error", "initial_error"):
        assert dist[key] == ref[key], key
    for name in ("trace.csv", "events.csv"):
        assert (tmp_path / "distributed" / name).read_bytes() == (tmp_path / "inprocess" / name).read_bytes(), name
    assert main(["report", str(tmp_path / "inprocess")]) == 0
    assert "| not finite |" in (tmp_path / "inprocess" / "report" / "summary.md").read_text()


def test_direct_data_path_is_refused_where_it_cannot_work(tmp_path: Path) -> None:
    path = write(tmp_path, small(1.0))
    (conf := tmp_path / "zenoh.json").write_text("{}")  # a valid config: only its presence forces the hub path
    for extra in (["--remote", "3"], ["--remote-plant"], ["--zenoh-config", str(conf)]):
        proc = subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--data-path", "direct", *extra,
                               "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert "--data-path" in proc.stderr and "'direct'" in proc.stderr and "'hub' or 'auto'" in proc.stderr
    assert not (tmp_path / "o").exists()


def test_full_length_run_hosting_all_agents_in_one_process(tmp_path: Path) -> None:
    ref = run(SCENARIOS / "consensus_fixed.toml", tmp_path / "ref", engine="inprocess")
    dist = run(SCENARIOS / "consensus_fixed.toml", tmp_path / "dist", "--agents-per-process", "4")
    assert dist["broadcasts"] == ref["broadcasts"] and dist["final_error"] == ref["final_error"]
    assert [p["agents"] for p in dist["processes"] if p["role"] == "agent"] == [[1, 2, 3, 4]]


def test_timing_trace_records_every_sensing_and_actuation_in_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """ETSWARM_TIMING: each process writes when its sensing, actuation and round messages were put and
    taken; one clock for all of them, so every message is put before it arrives and arrives before it is taken."""
    path = write(tmp_path, small(1.0))
    timing = tmp_path / "timing"
    timing.mkdir()
    monkeypatch.setenv("ETSWARM_TIMING", str(timing))
    res = run(path, tmp_path / "out", "--agents-per-process", "2")
    assert sorted(f.name for f in timing.iterdir()) == ["agent-h0.json", "agent-h1.json", "netem-netem.json", "plant-plant.json"]
    plant = json.loads((timing / "plant-plant.json").read_text())
    n = res["samples"]
    first_put: dict[tuple[str, int], float] = {}  # sensing goes to h0, then to h1
    for kind, k, before, after in plant["put"]:
        assert before <= after
        first_put.setdefault((kind, k), before)
    assert sum(1 for kind, *_ in plant["put"] if kind == "sense") == 2 * (n + 1)  # both hosts, end marker included
    assert sum(1 for kind, *_ in plant["put"] if kind == "round") == res["netem_rounds"] + 1
    for host in ("h0", "h1"):
        agent = json.loads((timing / f"agent-{host}.json").read_text())
        taken = [(k, arrived, at) for topic, k, _final, arrived, at in agent["take"] if topic == "sense"]
        assert [k for k, *_ in taken] == list(range(n + 1))
        for k, arrived, at in taken:
            assert first_put[("sense", k)] <= arrived <= at
        provisional = {k: before for kind, k, before, _after in agent["put"] if kind == "actuate"}
        assert sorted(provisional) == list(range(n))
        for topic, k, _final, arrived, at in plant["take"]:
            if topic == "actuate" and k in provisional:
                assert arrived <= at


def test_a_timing_directory_that_does_not_exist_is_a_usage_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, small(1.0))
    monkeypatch.setenv("ETSWARM_TIMING", str(tmp_path / "nowhere"))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "ETSWARM_TIMING" in err and "nowhere" in err and "an existing directory" in err
    assert not (tmp_path / "out").exists()


def test_a_zenoh_runtime_setting_zenoh_cannot_read_is_named_not_a_rust_panic(tmp_path: Path) -> None:
    """Zenoh panics on a ZENOH_RUNTIME it cannot parse (here an empty one) at a process's first session: the run
    ends at once, its results say which variable and how to fix it, and no process is left (a fresh
    orchestrator: Zenoh reads the variable once per process)."""
    path = write(tmp_path, small(1.0))
    env = {**os.environ, "ZENOH_RUNTIME": ""}
    done = subprocess.run([sys.executable, "-m", "etswarm.orchestrator.cli", "run", str(path), "--out", str(tmp_path / "out"), "--quiet"],
                          env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 1, done.stderr
    assert "etswarm: run failed: ZENOH_RUNTIME = '': Zenoh could not read it" in done.stderr and "PanicException" not in done.stderr
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    assert not results["complete"] and "ZENOH_RUNTIME" in results["error"]


def test_a_session_that_will_not_close_is_given_up_at_its_deadline_and_one_that_closes_is_closed() -> None:
    """A daemon's end (orchestrator/cluster/daemon.py): its own session closed within a deadline, after
    what it declared is undeclared; a close that hangs (seen once after a TLS run) is given up, so that
    the daemon exits instead of outliving its runs."""
    import threading

    from etswarm.runtime.zenoh_setup import close_within

    port = free_port()
    session = zenoh.open(zenoh_config("peer", listen=[f"tcp/127.0.0.1:{port}"]))
    token = session.liveliness().declare_token("etswarm/test/close")
    assert close_within(session, 60.0, token.undeclare) and session.is_closed()
    release, undeclared = threading.Event(), []

    class Stuck:
        def close(self) -> None:
            release.wait()

    try:
        assert not close_within(Stuck(), 0.5, lambda: undeclared.append(True))  # (it never closes until released)
        assert undeclared == [True]
    finally:
        release.set()


def test_two_runs_at_once_do_not_mix(tmp_path: Path) -> None:
    path = write(tmp_path, small(1.0))
    ref = run(path, tmp_path / "ref", engine="inprocess")
    procs = [etswarm("run", str(path), "--out", str(tmp_path / f"r{i}"), "--quiet") for i in range(2)]
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    for i in range(2):
        res = json.loads((tmp_path / f"r{i}" / "results.json").read_text())
        assert res["broadcasts"] == ref["broadcasts"] and res["final_error"] == ref["final_error"]
    a, b = (json.loads((tmp_path / f"r{i}" / "results.json").read_text())["run_id"] for i in range(2))
    assert a != b


def _start_and_reach(tmp_path: Path, sample: int, duration: float = 30.0, *extra: str) -> tuple[subprocess.Popen[str], str, Any]:
    path = write(tmp_path, small(duration))
    endpoint, run_id = free_endpoint(), f"fault-{tmp_path.name[-20:].replace('_', '-')}"
    proc = etswarm("run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--listen", endpoint, "--run-id", run_id, *extra)
    ctx = watch(endpoint, run_id, tmp_path / "o")
    w = ctx.__enter__()
    w.wait_sample(sample)
    return proc, run_id, ctx


@contextlib.contextmanager
def paused(proc: subprocess.Popen[str], role: str = "agent/h1") -> Iterator[None]:
    """The run held at a sample while the block runs: one of its processes stopped (SIGSTOP), so no
    sample can end, however long the block takes on a loaded machine (the run needs a --lease longer
    than that), then resumed."""
    pid = _children_by_role(proc)[role]
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


def _children_by_role(proc: subprocess.Popen[str]) -> dict[str, int]:
    roles = {}
    for pid in descendants(proc.pid):
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if b"-m" in cmd:
            role = cmd[cmd.index(b"-m") + 1].decode().removeprefix("etswarm.")
            name = cmd[cmd.index(b"--name") + 1].decode()
            roles[f"{role}/{name}"] = pid
    return roles


@pytest.mark.parametrize("victim, sig, words", [
    ("agent/h1", signal.SIGKILL, "agent process h1 (agent 2"),
    ("agent/h2", signal.SIGSTOP, "stopped answering (its liveliness lease ran out)"),
    ("plant/plant", signal.SIGKILL, "plant process plant"),
    ("netem/netem", signal.SIGKILL, "netem process netem"),
])
def test_a_dead_or_hung_process_ends_the_run(tmp_path: Path, victim: str, sig: int, words: str) -> None:
    proc, run_id, ctx = _start_and_reach(tmp_path, 300)
    try:
        roles = _children_by_role(proc)
        assert set(roles) == {"plant/plant", "netem/netem", "agent/h0", "agent/h1", "agent/h2", "agent/h3"}
        struck = time.monotonic()
        os.kill(roles[victim], sig)
        _, err = proc.communicate(timeout=30)
        detected = time.monotonic() - struck
    finally:
        ctx.__exit__(None, None, None)
        stop(proc)
    assert proc.returncode == 1, err
    assert words in err and "at sample" in err
    if sig == signal.SIGKILL:  # told as it is: killed, not "stopped answering"
        assert "was killed by SIGKILL at sample" in err, err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False and words in res["error"]
    assert 300 <= res["samples"] < 30000
    assert detected < LEASE_S + 1.0 + 4.0  # detection within the lease and a second, teardown of a stopped process within 4 s more
    assert processes_of_run(run_id) == [], "a process of the run survived"


def test_a_process_stopped_before_its_token_is_named_at_start_up_within_the_lease(tmp_path: Path) -> None:
    """Agent host h2 is stopped the moment it appears (long before it can open its session): start-up
    names it once it has been stopped for longer than the lease, not at the 60 s start-up limit, and
    no process of the run is left."""
    path = write(tmp_path, small(5.0))
    run_id = f"stopped-{tmp_path.name[-20:].replace('_', '-')}"
    proc = etswarm("run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--run-id", run_id)
    try:
        deadline = time.monotonic() + 120
        victim = None
        while victim is None:
            assert proc.poll() is None and time.monotonic() < deadline, "agent host h2 never started"
            for pid in descendants(proc.pid):
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                except OSError:
                    continue
                if b"etswarm.agent" in cmd and b"h2" in cmd:  # exec'd already (before: the orchestrator's own command line)
                    victim = pid
            time.sleep(0.005)
        struck = time.monotonic()
        os.kill(victim, signal.SIGSTOP)
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - struck
    finally:
        stop(proc)
    assert proc.returncode == 1, err
    assert "start-up: agent process h2 (agent 3), pid" in err and "is stopped (SIGSTOP or SIGTSTP: state T)" in err, err
    assert took < 40, f"named {took:.1f} s after it stopped: the start-up limit, not the lease"
    assert json.loads((tmp_path / "o" / "results.json").read_text())["complete"] is False
    assert processes_of_run(run_id) == [], "a process of the run survived"


def test_an_orchestrator_killed_mid_run_leaves_no_process_and_no_credentials(tmp_path: Path) -> None:
    """SIGKILL to the orchestrator: it cannot clean up. Its children get SIGTERM from the kernel (the
    parent-death signal), end, and the first of them to leave removes DIR/.auth: no process and no
    password of a run that no longer exists stays behind."""
    proc, run_id, ctx = _start_and_reach(tmp_path, 200, 30.0)
    try:
        assert (tmp_path / "o" / ".auth").is_dir()
        children = _children_by_role(proc)
        proc.kill()
        proc.wait(timeout=60)
    finally:
        ctx.__exit__(None, None, None)
    deadline = time.monotonic() + 120
    while any(Path(f"/proc/{pid}").exists() and b"etswarm" in Path(f"/proc/{pid}/cmdline").read_bytes() for pid in children.values()):
        assert time.monotonic() < deadline, "a child of the killed orchestrator still runs"
        time.sleep(0.1)
    while (tmp_path / "o" / ".auth").exists():
        assert time.monotonic() < deadline, f"{tmp_path / 'o' / '.auth'} left behind: {sorted(os.listdir(tmp_path / 'o' / '.auth'))}"
        time.sleep(0.1)
    assert processes_of_run(run_id) == []


def test_a_process_stalled_for_less_than_the_lease_does_not_end_the_run(tmp_path: Path) -> None:
    """A machine starting a hundred processes starves some of them for seconds: with --lease 8 an agent
    host stopped for 4 s (longer than the default lease, which would end the run: see above) resumes,
    and the run is the in-process one."""
    duration = 2.0  # (the stall holds the run wherever it is: lock-step, no sample ends without h2)
    proc, run_id, ctx = _start_and_reach(tmp_path, 300, duration, "--lease", "8")
    try:
        pid = _children_by_role(proc)["agent/h2"]
        os.kill(pid, signal.SIGSTOP)
        try:  # the stall: 4 s in which the run must not end (a lease that ran out would end it at once)
            with pytest.raises(subprocess.TimeoutExpired):
                proc.wait(timeout=4.0)
        finally:
            os.kill(pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=120)
    finally:
        ctx.__exit__(None, None, None)
        stop(proc)
    assert proc.returncode == 0, err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    ref = run(tmp_path / "s.toml", tmp_path / "ref", engine="inprocess")  # the scenario _start_and_reach wrote
    assert res["complete"] and res["lease_s"] == 8.0
    assert res["broadcasts"] == ref["broadcasts"] and res["messages"]["per_link"] == ref["messages"]["per_link"]
    assert (tmp_path / "o" / "events.csv").read_bytes() == (tmp_path / "ref" / "events.csv").read_bytes()
    assert processes_of_run(run_id) == []


@pytest.mark.parametrize("lease, words", [("0.01", "--lease: 0.01 -- a lease of 0.1 to 3600 seconds"),
                                          ("nan", "--lease: nan -- a lease of 0.1 to 3600 seconds")])
def test_a_lease_out_of_range_is_refused_before_anything_starts(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                 lease: str, words: str) -> None:
    path = write(tmp_path, small(1.0))
    assert main(["run", str(path), "--lease", lease, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert words in capsys.readouterr().err and not (tmp_path / "o").exists()
    assert main(["run", str(path), "--engine", "inprocess", "--lease", "5", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "--lease: 5.0 -- no value with --engine inprocess (it opens no Zenoh session)" in capsys.readouterr().err
    bad = subprocess.run([sys.executable, "-m", "etswarm.agent", "--connect", free_endpoint(), "--run", "x1", "--name", "h0", "--lease", "0"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "argument --lease: '0': expected a positive number of seconds" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "daemon", "--connect", free_endpoint(), "--secret", "x",
                          "--lease", "7200"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--lease: 7200.0 -- a lease of 0.1 to 3600 seconds" in bad.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_tear_everything_down(tmp_path: Path, sig: int) -> None:
    proc, run_id, ctx = _start_and_reach(tmp_path, 300)
    try:
        struck = time.monotonic()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - struck
    finally:
        ctx.__exit__(None, None, None)
        stop(proc)
    assert proc.returncode == 130, err
    assert took < 5.0
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False and "interrupted" in res["error"]
    assert processes_of_run(run_id) == []


def test_killing_the_orchestrator_takes_its_processes_with_it(tmp_path: Path) -> None:
    proc, run_id, ctx = _start_and_reach(tmp_path, 300)
    try:
        children = descendants(proc.pid)
        assert len(children) >= 6
        proc.kill()
        proc.communicate(timeout=30)
        deadline = time.monotonic() + 10
        while processes_of_run(run_id) and time.monotonic() < deadline:
            time.sleep(0.1)  # nothing to wait on: the processes are not ours to reap
    finally:
        ctx.__exit__(None, None, None)
    assert processes_of_run(run_id) == []


def test_processes_can_be_started_by_hand() -> None:
    for role in ("agent", "plant", "netem"):
        out = subprocess.run([sys.executable, "-m", f"etswarm.{role}", "--help"], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and "--connect" in out.stdout and "--run" in out.stdout


def test_a_process_without_a_hub_fails_clearly() -> None:
    endpoint = free_endpoint()
    start = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "etswarm.agent", "--connect", endpoint, "--run", "x1", "--name", "h0", "--connect-timeout", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and time.monotonic() - start < 20
    assert f"agent/h0: could not connect within 1 s: {endpoint}: nothing accepts connections there (Connection refused)" in out.stderr
    bad = subprocess.run([sys.executable, "-m", "etswarm.plant", "--connect", endpoint, "--run", "x1", "--name", "plant", "--connect-timeout", "0"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "argument --connect-timeout: '0': expected a positive number of seconds" in bad.stderr
    joined = subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "agent", "--connect", endpoint, "--run", "x1", "--id", "3",
                             "--connect-timeout", "soon"], capture_output=True, text=True, timeout=60)
    assert joined.returncode == 2 and "etswarm agent: error: argument --connect-timeout: 'soon': expected a positive" in joined.stderr


def test_a_listening_port_already_taken_ends_the_run_at_once_and_names_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The CI failure this guards against: the plant's port was taken before the plant listened, and the
    run waited 30 s for a "hub". Now the plant stops at once with the endpoint and the OS's reason,
    the run fails naming it, and no process of the run is left."""
    from etswarm.orchestrator.engines.launcher import Launcher

    reserve = Launcher._reserve
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        chosen: list[str] = []

        def plant_port_taken(self: Launcher) -> str:  # hub, plant, netem: the order Launcher reserves them
            chosen.append(endpoint if len(chosen) == 1 else reserve(self))
            return chosen[-1]

        monkeypatch.setattr(Launcher, "_reserve", plant_port_taken)
        path = write(tmp_path, small(1.0))
        start = time.monotonic()
        assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--run-id", "taken-port"]) == 1
        assert time.monotonic() - start < 15
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False
    assert "plant process plant" in res["error"] and f"could not listen on {endpoint}: Address already in use" in res["error"]
    assert processes_of_run("taken-port") == []


def test_a_hub_port_in_use_is_a_clear_failure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--listen on a port another program holds (it was a Zenoh traceback and no results.json)."""
    path = write(tmp_path, small(0.5))
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        assert main(["run", str(path), "--listen", endpoint, "--out", str(tmp_path / "o"), "--quiet"]) == 1
    why = f"the hub could not listen on {endpoint}: Address already in use (os error 98)"
    assert why in capsys.readouterr().err
    assert json.loads((tmp_path / "o" / "results.json").read_text())["error"] == why
    assert main(["run", str(path), "--listen", "tcp/127.0.0.1:0", "--out", str(tmp_path / "p"), "--quiet"]) == 2
    assert "--listen: 'tcp/127.0.0.1:0' -- a Zenoh endpoint with its port" in capsys.readouterr().err


def test_listening_ports_are_chosen_outside_the_ephemeral_range(monkeypatch: pytest.MonkeyPatch) -> None:
    """Outgoing connections take their source port from the ephemeral range, so a listening port
    chosen there can be taken before the process that should listen on it starts (a CI failure)."""
    low, high = ephemeral_range()
    ports = [free_port() for _ in range(200)]
    assert all(not low <= p <= high and p >= 1024 for p in ports) and len(set(ports)) > 100
    # a range that leaves exactly two candidates, P and P + 1: two ports free now, chosen here rather than
    # fixed (a run of the other test worker may have listened on a fixed one, its connections in TIME_WAIT)
    pick = random.Random(os.getpid())
    first = next(p for p in (pick.randrange(LOWEST, 30000) for _ in range(1000))
                 if not {p, p + 1} & AVOID and bindable("127.0.0.1", p) and bindable("127.0.0.1", p + 1))
    monkeypatch.setattr(port_choice, "LOWEST", first)
    only_two = (first + 2, 65535)  # candidates: [first, first + 2) below the range, none above it
    with socket.socket() as held:  # a port something is bound to is never handed out
        held.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        held.bind(("127.0.0.1", first))
        assert {free_port(ephemeral=only_two) for _ in range(20)} == {first + 1}
    assert LOWEST <= free_port(ephemeral=(first, 65535)) <= 65535  # no room outside: the kernel's choice
    with reserve_port(ephemeral=only_two) as held:  # a reserved port goes to nobody else, yet Zenoh listens on it
        port, other = held.getsockname()[1], {first: first + 1, first + 1: first}[held.getsockname()[1]]
        assert {free_port(ephemeral=only_two) for _ in range(20)} == {other}
        with zenoh.open(zenoh_config("peer", listen=[f"tcp/127.0.0.1:{port}"])):
            zenoh.open(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"])).close()  # a client opens only if it connects


@pytest.mark.parametrize("graph, n, per_process", [("random", 11, 4), ("grid", 12, 5)])
def test_generated_scenarios_match_inprocess_with_uneven_hosting(tmp_path: Path, graph: str, n: int, per_process: int) -> None:
    path = tmp_path / "g.toml"
    assert main(["generate", "--followers", str(n), "--graph", graph, "--seed", "5", "--duration", "1.5", "--c", "0.05", "--out", str(path)]) == 0
    ref = run(path, tmp_path / "ref", engine="inprocess")
    dist = run(path, tmp_path / "dist", "--agents-per-process", str(per_process))
    assert dist["broadcasts"] == ref["broadcasts"] and dist["final_error"] == ref["final_error"]
    assert (tmp_path / "dist" / "trace.csv").read_bytes() == (tmp_path / "ref" / "trace.csv").read_bytes()
    hosts = [p["agents"] for p in dist["processes"] if p["role"] == "agent"]
    assert sorted(i for h in hosts for i in h) == list(range(1, n + 1)) and max(map(len, hosts)) == per_process


def test_wall_clock_run_is_paced_and_reports_its_lateness(tmp_path: Path) -> None:
    path = write(tmp_path, small(3.0))
    ref = run(path, tmp_path / "ref", engine="inprocess")
    res = run(path, tmp_path / "wall", "--clock", "wall", "--agents-per-process", "4")
    assert res["clock"] == "wall" and res["complete"] and res["samples"] == 3000
    assert res["wall_time_s"] - res["startup_s"] >= 3.0  # paced at 1/dt, not faster
    assert set(res["wall"]) == {"late_samples", "missing_inputs", "max_lag_s"}
    assert 0 <= res["wall"]["missing_inputs"] <= 3000 * 4
    # How close the counts come to the virtual clock's depends on the machine's load (two busy loops
    # beside this test moved them to a quarter: hosts that fall behind skip samples), so that is
    # bench/wall_clock.py's to measure; here, what holds under any load: every follower broadcast, at
    # most once a sample, and the loop stayed closed (no error left the floating-point range).
    for i in ref["broadcasts"]:
        assert 1 <= res["broadcasts"][i] <= 3000
    assert all(e is not None and math.isfinite(e) for e in res["final_error"].values())
    from etswarm.orchestrator.outputs.results import Results
    from etswarm.orchestrator.outputs.summary import summary
    text = summary(Results.from_json(res))
    held = res["wall"]["missing_inputs"]
    assert f"{res['wall']['late_samples']} samples started more than dt late" in text
    assert f"{held} of 12000 follower-samples integrated with a held input" in text
    assert ("warning: inputs missed their period" in text) == (held > 0.05 * 12000)
    late = copy.deepcopy(res)
    late["wall"]["missing_inputs"] = 6000
    assert "warning: inputs missed their period on more than 5% of follower-samples" in summary(Results.from_json(late))


def test_generate_writes_valid_connected_scenarios(tmp_path: Path) -> None:
    from etswarm.contracts.scenario import load

    for graph in ("ring", "grid", "random"):
        path = tmp_path / f"{graph}.toml"
        assert main(["generate", "--followers", "64", "--graph", graph, "--seed", "1", "--out", str(path)]) == 0
        s = load(path)
        assert len(s.followers) == 64 and s.leaders == (0,) and s.graphs["G"].unreached_followers(s.followers) == []
        again = tmp_path / f"{graph}-again.toml"
        assert main(["generate", "--followers", "64", "--graph", graph, "--seed", "1", "--out", str(again)]) == 0
        assert again.read_text() == path.read_text()
    assert main(["generate", "--followers", "0", "--out", str(tmp_path / "x.toml")]) == 2
    kept = (tmp_path / "ring.toml").read_text()  # an existing file is not replaced without --force
    assert main(["generate", "--followers", "8", "--out", str(tmp_path / "ring.toml")]) == 2
    assert (tmp_path / "ring.toml").read_text() == kept
    assert main(["generate", "--followers", "8", "--out", str(tmp_path / "ring.toml"), "--force"]) == 0
    assert (tmp_path / "ring.toml").read_text() != kept


def test_a_run_started_from_a_folder_with_files_named_like_the_roles_is_not_shadowed(tmp_path: Path) -> None:
    """A robotics user's folder often holds plant.py or agent.py: the role processes are etswarm.<role>,
    started with -P, so neither the working folder nor a generic top-level name can stand in for them."""
    for name in ("plant", "agent", "netem", "contracts", "orchestrator", "runtime"):
        (tmp_path / f"{name}.py").write_text(f"raise SystemExit('the user\\'s {name}.py was imported')\n")
    path = write(tmp_path, small(0.5))
    script = Path(sys.executable).parent / "etswarm"
    proc = subprocess.run([str(script), "run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--agents-per-process", "2"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "out" / "results.json").read_text())["complete"]
    logs = "".join(p.read_text() for p in (tmp_path / "out" / "logs").iterdir())
    assert "was imported" not in logs + proc.stderr
