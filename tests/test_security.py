"""What a run exposes: nothing listens beyond loopback unless the user says so (docs/multi-machine.md)."""
from __future__ import annotations

import os
import signal
import socket
import struct
from pathlib import Path

from tests.test_distributed import _children_by_role, _start_and_reach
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

    import pytest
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
