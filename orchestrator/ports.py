"""Ports for a run's listeners, chosen where the kernel never puts the source of an outgoing connection.

A port from bind(0) lies in the kernel's ephemeral range, the range it also draws the source port of
every outgoing connection from. Between the orchestrator choosing a port and a child process
listening on it, any connection made meanwhile on this machine (the run's own processes connecting to
the hub, a connection retried at a port nobody listens on yet) can take it, and the child then cannot
listen for the whole run. A port outside that range is only ever taken by another listener, and a
socket bound to it until its listener is up (reserve_port) keeps even that away.
"""
from __future__ import annotations

import random
import socket
from pathlib import Path

EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")
DEFAULT_EPHEMERAL = (32768, 60999)  # Linux's default, where /proc does not say
LOWEST = 10000  # below: the registered ports of well-known services
AVOID = frozenset({7447})  # Zenoh's default port, where a user's own router may listen
TRIES = 200

_pick = random.SystemRandom()  # not the run's seed: which port a run listens on never enters its results


def ephemeral_range(path: Path = EPHEMERAL_RANGE) -> tuple[int, int]:
    try:
        low, high = (int(v) for v in path.read_text(encoding="ascii").split())
        return low, high
    except (OSError, ValueError):
        return DEFAULT_EPHEMERAL


def candidates(ephemeral: tuple[int, int]) -> list[int]:
    low, high = ephemeral
    return [p for p in (*range(LOWEST, min(low, 65536)), *range(max(high + 1, LOWEST), 65536)) if p not in AVOID]


def bindable(host: str, port: int) -> bool:
    """Whether a socket without SO_REUSEADDR can bind the port now: nothing bound or listening there, and
    no connection of an earlier listener on it in TIME_WAIT."""
    with socket.socket() as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def reserve_port(host: str = "127.0.0.1", ephemeral: tuple[int, int] | None = None) -> socket.socket:
    """A socket bound, with SO_REUSEADDR and not listening, to a free port outside the ephemeral range
    when the range leaves room for one. Keep it open until the port's listener is up: the listener
    binds beside it (Zenoh sets SO_REUSEADDR), while neither the kernel's choice of a source port nor
    another run's bind check can take the port meanwhile."""
    pool = candidates(ephemeral or ephemeral_range())
    for port in [*_pick.sample(pool, min(TRIES, len(pool))), 0]:  # 0: no room outside the range, the kernel's choice
        if port and not bindable(host, port):  # taken, or a reservation of another run
            continue
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError:
            sock.close()
            continue
        return sock
    raise OSError(f"no free port to listen on at {host}")


def free_port(host: str = "127.0.0.1", ephemeral: tuple[int, int] | None = None) -> int:
    """A port nothing is bound to, chosen as reserve_port chooses, for a listener that starts at once."""
    with reserve_port(host, ephemeral) as sock:
        return int(sock.getsockname()[1])


def endpoint(sock: socket.socket) -> str:
    """The tcp endpoint a socket from reserve_port is bound to."""
    host, port = sock.getsockname()[:2]
    return f"tcp/{host}:{port}"


def free_endpoint(host: str = "127.0.0.1") -> str:
    with reserve_port(host) as sock:
        return endpoint(sock)
