"""What a run exposes: nothing listens beyond loopback unless the user says so (docs/multi-machine.md)."""
from __future__ import annotations

import os
import signal
import socket
import struct
from pathlib import Path
from typing import Any

import pytest

from tests.helpers import raw_report, report_body
from tests.test_distributed import _children_by_role, _start_and_reach, paused
from tests.zenoh_helpers import stop


def listening(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket of `pid` in LISTEN state, from /proc (IPv4 and IPv6)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for table, family in (("tcp", socket.AF_INET), ("tcp6", socket.AF_INET6)):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] != "0A" or fields[9] not in inodes:  # 0A: LISTEN
                continue
            address, port = fields[1].split(":")
            raw = bytes.fromhex(address)
            words = struct.unpack(f"<{len(raw) // 4}I", raw)  # /proc prints each 32-bit word in host order
            out.append((socket.inet_ntop(family, struct.pack(f">{len(words)}I", *words)), int(port, 16)))
    return out


def test_no_process_of_a_local_run_listens_beyond_loopback(tmp_path: Path) -> None:
    proc, _run_id, ctx = _start_and_reach(tmp_path, 200)
    try:
        pids = {"orchestrator/main": proc.pid, **_children_by_role(proc)}
        found = {who: listening(pid) for who, pid in pids.items()}
    finally:
        ctx.__exit__(None, None, None)
        stop(proc)
    assert found["orchestrator/main"] and found["plant/plant"] and found["netem/netem"], found  # the hub, and the direct path
    for who, sockets in found.items():
        for address, port in sockets:
            assert address == "127.0.0.1", f"{who} listens on {address}:{port}"
    assert all(not found[who] for who in found if who.startswith("agent/")), found  # hosts only connect


def _endpoints_of(pid: int) -> list[str]:
    cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    return [cmd[k + 1].decode() for k, arg in enumerate(cmd) if arg == b"--listen"]


def test_a_session_without_the_runs_secret_can_neither_connect_nor_read(tmp_path: Path) -> None:
    import json

    import zenoh
    from etswarm.runtime.zenoh_setup import zenoh_config

    from tests.zenoh_helpers import monitor_file, processes_of_run

    proc, run_id, ctx = _start_and_reach(tmp_path, 200)  # its watcher got in with the run's monitor credentials
    try:
        roles = _children_by_role(proc)
        listeners = [*_endpoints_of(roles["plant/plant"]), *_endpoints_of(roles["netem/netem"])]
        assert len(listeners) == 2
        hub_endpoint = f"tcp/127.0.0.1:{listening(proc.pid)[0][1]}"
        auth = monitor_file(tmp_path / "o")
        assert auth.stat().st_mode & 0o077 == 0 and auth.parent.stat().st_mode & 0o077 == 0  # the secret: its user's only
        wrong = tmp_path / "wrong.json"
        conf = json.loads(auth.read_text())
        conf["transport"]["auth"]["usrpwd"]["password"] = "guessed"
        wrong.write_text(json.dumps(conf))
        for endpoint in (hub_endpoint, *listeners):
            for file in (None, wrong):  # no credentials, a wrong password
                with pytest.raises(zenoh.ZError):
                    zenoh.open(zenoh_config("client", connect=[endpoint], file=file)).close()
        secret = conf["transport"]["auth"]["usrpwd"]["password"]
        for pid in [proc.pid, *roles.values()]:
            assert secret.encode() not in Path(f"/proc/{pid}/cmdline").read_bytes()  # never in ps
    finally:
        ctx.__exit__(None, None, None)
        stop(proc, signal.SIGTERM)  # an orderly end (exit 130): the run removes its secrets
    assert proc.returncode == 130
    assert not (tmp_path / "o" / ".auth").exists(), "the run's secrets outlived it"
    assert json.loads((tmp_path / "o" / "results.json").read_text())["authenticated"] == "run secret"
    assert processes_of_run(run_id) == []


def _forgeries(keys: Any) -> list[tuple[str, Any]]:
    """A message of every kind on a key agent host h0 (agent 1) does not own, each one that would
    change the run if it got through (docs/security.md)."""
    import numpy as np
    from etswarm.contracts.messages import Actuate, Broadcast, Broadcasts, Control, Delivery, Report, Round, Routed, Sense, Telemetry
    from etswarm.contracts.reports import NetemReport, PlantReport

    x = np.array([1e3, -1e3])
    forged = Broadcast(2, 250, 0, "trigger", x)
    return [*[(keys.broadcasts("h1"), Broadcasts(k, "h1", (Broadcast(2, k, k, "trigger", x),))) for k in range(240, 245)],
            (keys.telemetry(), Telemetry(3000, {i: x for i in range(5)}, 1)),
            (keys.report("plant", "plant"), Report("plant", "plant", PlantReport(rounds=1))),
            (keys.report("netem", "netem"), Report("netem", "netem", NetemReport())),
            (keys.sense("h1"), Sense(251, {2: x}, {0: x})), (keys.actuate("h1"), Actuate(251, "h1", {2: x[:1]}, {}, True)),
            (keys.round(), Round(251, {"h1": 3})), (keys.routed(), Routed(251, {2: 4})),
            (keys.inbox(3), Delivery(3, 252, forged)), (keys.control(), Control("stop", "forged"))]


@pytest.mark.parametrize("data_path", ["direct", "hub"])
def test_a_process_with_the_runs_secret_cannot_put_on_keys_it_does_not_own(tmp_path: Path, data_path: str) -> None:
    """Least privilege (Zenoh access control on every listener): agent host h0's credentials, on the
    hub and on plant's and netem's listeners, put a forged message of every kind on keys of other
    roles, declare a foreign liveliness token and ask for another process's configuration; the run
    ends complete with the counts and states of an undisturbed one (the in-process engine, bit for bit)."""
    import json

    import zenoh
    from etswarm.contracts import codec
    from etswarm.contracts.keys import Keys
    from etswarm.runtime.zenoh_setup import zenoh_config

    from tests.helpers import small, write

    proc, run_id, ctx = _start_and_reach(tmp_path, 200, 2.0, "--data-path", data_path, "--lease", "60")
    replies: list[Any] = []
    try:
        roles = _children_by_role(proc)
        endpoints = [f"tcp/127.0.0.1:{listening(proc.pid)[0][1]}", *_endpoints_of(roles["plant/plant"]), *_endpoints_of(roles["netem/netem"])]
        assert len(endpoints) == (3 if data_path == "direct" else 1)
        conf = json.loads((tmp_path / "o" / ".auth" / "agent-h0.json").read_text())
        conf.pop("id")  # its own Zenoh id would be the real h0's
        creds = tmp_path / "h0.json"
        creds.write_text(json.dumps(conf))
        keys = Keys(run_id)
        with paused(proc):  # the run mid-way however long the drill takes (a short run, a long lease)
            for endpoint in endpoints:
                with zenoh.open(zenoh_config("client", connect=[endpoint], file=creds)) as session:
                    token = session.liveliness().declare_token(keys.alive("plant", "plant"))
                    for key, message in _forgeries(keys):
                        session.put(key, codec.encode(message), congestion_control=zenoh.CongestionControl.BLOCK)
                    replies += [r for r in session.get(keys.config("agent", "h1"), timeout=5.0) if r.ok is not None]
                    token.undeclare()
        _, err = proc.communicate(timeout=120)
    finally:
        ctx.__exit__(None, None, None)
        stop(proc)
    assert proc.returncode == 0, err
    assert replies == [], "another process's configuration was served"
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    from etswarm.orchestrator.cli import main

    (tmp_path / "ref").mkdir()
    ref_path = write(tmp_path / "ref", small(2.0))
    assert main(["run", str(ref_path), "--engine", "inprocess", "--out", str(tmp_path / "ref" / "o"), "--quiet"]) == 0
    ref = json.loads((tmp_path / "ref" / "o" / "results.json").read_text())
    assert res["complete"] and res["samples"] == ref["samples"]
    for key in ("broadcasts", "switch_broadcasts", "final_error"):
        assert res[key] == ref[key], key
    assert res["messages"]["per_link"] == ref["messages"]["per_link"]
    assert (tmp_path / "o" / "trace.csv").read_bytes() == (tmp_path / "ref" / "o" / "trace.csv").read_bytes()


@pytest.mark.parametrize("body, words", [
    ({"published": {"sensing": 1_000_048_000}}, "agent h0's report: report body.published key: expected one of inter_agent, actuation, "
                                                "barrier, found 'sensing'"),
    ({"cpu_s": {"x": {"x": {"x": 1.0}}}, "applied": -211}, "agent h0's report: report body.cpu_s: expected a finite number from 0 to 1e+09"),
    ({"published": {"actuation": 1_000_000}}, "agent host h0 says it published 1000000 input messages; the plant received"),
])
def test_an_insiders_malformed_report_ends_the_run_incomplete_by_name(tmp_path: Path, body: dict[str, Any], words: str) -> None:
    """Agent host h0's own credentials and the run's token (h0 reads it from its own configuration), a
    malformed report on h0's own report key: the orchestrator writes every file, says the run is
    incomplete and names the process and the field (exit 1), instead of an internal error."""
    import json

    import zenoh
    from etswarm.contracts import codec
    from etswarm.contracts.keys import Keys
    from etswarm.contracts.messages import Config
    from etswarm.runtime.zenoh_setup import zenoh_config

    proc, run_id, ctx = _start_and_reach(tmp_path, 200, 2.0, "--lease", "60")
    try:
        conf = json.loads((tmp_path / "o" / ".auth" / "agent-h0.json").read_text())
        conf.pop("id")
        creds = tmp_path / "h0.json"
        creds.write_text(json.dumps(conf))
        keys = Keys(run_id)
        hub = f"tcp/127.0.0.1:{listening(proc.pid)[0][1]}"
        with paused(proc), zenoh.open(zenoh_config("client", connect=[hub], file=creds)) as session:  # before h0's own report, surely
            configs = [codec.decode(r.ok.payload.to_bytes()) for r in session.get(keys.config("agent", "h0"), timeout=10.0) if r.ok is not None]
            token = next(c.body.token for c in configs if isinstance(c, Config))
            session.put(keys.report("agent", "h0"), raw_report("agent", "h0", report_body("agent", **body), token),
                        congestion_control=zenoh.CongestionControl.BLOCK)
        _, err = proc.communicate(timeout=120)
    finally:
        ctx.__exit__(None, None, None)
        stop(proc)
    assert proc.returncode == 1, err
    assert "internal error" not in err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False and words in res["error"], res["error"]
    assert (tmp_path / "o" / "trace.csv").is_file() and (tmp_path / "o" / "events.csv").is_file()
