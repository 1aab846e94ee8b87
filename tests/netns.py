"""Machines made of Linux network namespaces, for tests and benchmarks of runs across machines.

`Machines(["o", "a", "b"])` makes one namespace per machine and a fifth-wheel "switch" namespace with a
bridge; each machine has one veth into the bridge with the address 127.102.0.<k> (route_localnet on,
so that 127.0.0.0/8 addresses cross the link). Only namespaces made here are touched; `close()`
deletes them, which deletes their links too. Needs root and iproute2 (`Machines.unavailable()` says why not).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

PREFIX = "127.102.0"
ROOT = Path(__file__).resolve().parent.parent


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=30)


class Machines:
    def __init__(self, names: list[str], tag: str | None = None) -> None:
        tag = tag or f"etm{os.getpid() % 100000}"
        self.ns = {name: f"{tag}{name}" for name in names}
        self.switch = f"{tag}sw"
        self.addr = {name: f"{PREFIX}.{k + 1}" for k, name in enumerate(names)}
        made: list[str] = []
        try:
            for ns in [self.switch, *self.ns.values()]:
                sh("ip", "netns", "add", ns)
                made.append(ns)
            sh("ip", "-n", self.switch, "link", "add", "br0", "type", "bridge")
            sh("ip", "-n", self.switch, "link", "set", "br0", "up")
            for k, (name, ns) in enumerate(self.ns.items()):
                sh("ip", "link", "add", f"p{k}", "netns", self.switch, "type", "veth", "peer", "name", "eth0", "netns", ns)
                sh("ip", "-n", self.switch, "link", "set", f"p{k}", "master", "br0")
                sh("ip", "-n", self.switch, "link", "set", f"p{k}", "up")
                sh("ip", "netns", "exec", ns, "sysctl", "-q", "-w", "net.ipv4.conf.all.route_localnet=1",
                   "net.ipv4.conf.eth0.route_localnet=1")
                sh("ip", "-n", ns, "addr", "add", f"{self.addr[name]}/24", "dev", "eth0")
                sh("ip", "-n", ns, "link", "set", "eth0", "up")
                sh("ip", "-n", ns, "link", "set", "lo", "up")
        except BaseException:
            for ns in made:
                subprocess.run(["ip", "netns", "del", ns], capture_output=True)
            raise

    @staticmethod
    def unavailable() -> str | None:
        """Why namespaces cannot be made here (None: they can)."""
        if sys.platform != "linux" or shutil.which("ip") is None:
            return "needs Linux and iproute2's ip command to make network namespaces"
        if os.geteuid() != 0:
            return "needs root to make network namespaces (ip netns add)"
        probe = f"etmprobe{os.getpid() % 100000}"
        made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
        if made.returncode != 0:
            return f"cannot make network namespaces here: {made.stderr.strip()}"
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
        return None

    def popen(self, machine: str, *args: str, log: Path | None = None, **kw: Any) -> subprocess.Popen[str]:
        """`python -m etswarm.orchestrator ARGS` on one machine (stdout and stderr to `log`, or piped)."""
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        out: Any = open(log, "w") if log is not None else subprocess.PIPE  # noqa: SIM115 - the child holds it
        cmd = ["ip", "netns", "exec", self.ns[machine], sys.executable, "-m", "etswarm.orchestrator", *args]
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT if log is not None else subprocess.PIPE, text=True, env=env, **kw)

    def link_counters(self, machine: str) -> dict[str, int]:
        """Packets and bytes through a machine's link (its eth0), both ways, from the kernel."""
        stats = Path("/sys/class/net/eth0/statistics")  # read inside the namespace
        out = subprocess.run(["ip", "netns", "exec", self.ns[machine], "sh", "-c",
                              f"cat {stats}/tx_packets {stats}/rx_packets {stats}/tx_bytes {stats}/rx_bytes"],
                             capture_output=True, text=True, check=True, timeout=10).stdout.split()
        tx_p, rx_p, tx_b, rx_b = (int(v) for v in out)
        return {"tx_packets": tx_p, "rx_packets": rx_p, "tx_bytes": tx_b, "rx_bytes": rx_b}

    def close(self) -> None:
        for ns in [*self.ns.values(), self.switch]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
