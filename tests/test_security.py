"""What a run exposes: nothing listens beyond loopback unless the user says so (docs/multi-machine.md)."""
from __future__ import annotations

import os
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
