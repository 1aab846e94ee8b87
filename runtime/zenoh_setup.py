"""Zenoh session settings every etswarm process shares, and the diagnosis of a session that fails.

Every session: multicast and gossip scouting off, explicit listen/connect endpoints, and the run's
lease (`--lease`: 3 s locally, a hung process is seen gone in about three seconds; 10 s on daemons). The orchestrator's session is a listening peer, the
run's hub. Two data paths (docs/distributed.md):

- hub: every other process is a client of the hub, which forwards every message (a listening peer
  routes between clients, not between peers). Works across machines, TLS, auth.
- direct: plant and netem are peers that listen too; every process connects to each process it
  talks to, so each message crosses one link and the hub forwards nothing. Local runs use it.
"""
from __future__ import annotations

import functools
import json
import os
import re
import socket
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
from etswarm.contracts.errors import EXIT_BAD_INPUT, EtswarmError
from etswarm.contracts.keys import process_of

# Local runs: a hung process is seen gone within about 3 s. (1 s was seen to expire beside two busy
# loops: an agent host lost the orchestrator's token in the middle of a wall-clock run.)
LEASE_S = 3.0
# Daemons and runs on daemons (Zenoh's own default). Measured across namespaces on 2 cores: while a
# daemon starts 50-100 processes, keep-alives starve for over a second, links with a 1 s lease expire,
# their tokens vanish and the run cannot start (and a 4 s lease lost a daemon's link at 200 processes).
# A killed process or daemon is still seen at once: its TCP connections close.
NETWORK_LEASE_S = 10.0
MIN_LEASE_S, MAX_LEASE_S = 0.1, 3600.0


def lease_problem(value: object) -> str | None:
    """What is wrong with a lease in seconds (None: nothing), worded as what is expected."""
    if type(value) not in (int, float) or not MIN_LEASE_S <= value <= MAX_LEASE_S:  # type: ignore[operator]
        return f"a lease of {MIN_LEASE_S:g} to {MAX_LEASE_S:g} seconds"
    return None
CONNECT_TIMEOUT_S = 30.0
MODES = ("client", "peer")


@functools.cache
def zenoh_logs() -> None:
    """ETSWARM_ZENOH_LOG=warn (or debug, zenoh=trace, ...): Zenoh's own log on the process's stderr (its
    log file); set up once per process, at its first session's configuration."""
    level = os.environ.get("ETSWARM_ZENOH_LOG")
    if level:
        zenoh.init_log_from_env_or(level)


class ZenohSettingError(EtswarmError):
    """A Zenoh setting from the environment that Zenoh cannot read (it panics instead of raising)."""

    exit_code = EXIT_BAD_INPUT


def open_session(config: zenoh.Config) -> zenoh.Session:
    """zenoh.open(config). Zenoh reads ZENOH_RUNTIME (its runtime's threads, as RON) at the first session of a
    process and panics on a value it cannot parse (an empty one too): that becomes a ZenohSettingError naming
    the variable, its value and a valid example, instead of a Rust backtrace."""
    try:
        return zenoh.open(config)
    except BaseException as exc:  # pyo3's PanicException derives from BaseException and has no importable name
        value = os.environ.get("ZENOH_RUNTIME")
        if type(exc).__name__ != "PanicException" or value is None:
            raise
        why = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise ZenohSettingError(f"ZENOH_RUNTIME = {value!r}: Zenoh could not read it ({why}); unset it, or give its runtimes in "
                                "RON, e.g. ZENOH_RUNTIME='(rx: (worker_threads: 1))'") from None


def close_within(session: Any, seconds: float, before: Callable[[], None] | None = None) -> bool:
    """Close `session` (after `before`, e.g. undeclaring what it declared) within `seconds`: True when it
    closed. Zenoh's close can hang for ever (seen once on a daemon after a TLS run, as a process that
    ends with a session open hangs in its exit); a process whose own processes are all gone then exits
    without it (os._exit) instead of outliving its run, after saying so."""
    def close() -> None:
        try:
            if before is not None:
                before()
        finally:
            session.close()

    done = threading.Thread(target=close, name="close-session", daemon=True)
    done.start()
    done.join(seconds)
    return not done.is_alive()


def zenoh_config(mode: str, *, listen: list[str] | None = None, connect: list[str] | None = None,
                 file: str | Path | None = None, lease_s: float | None = None) -> zenoh.Config:
    """A full config dict (zenoh-python 1.10: Config.insert_json5 refuses some keys, so it is built whole).

    `file` is a user's JSON config (TLS, authentication, ...) merged under ours: its own listen and
    connect endpoints win over the command line's only when the command line gives none. `lease_s`
    (the run's lease) wins over the file's lease, which wins over LEASE_S."""
    zenoh_logs()
    conf: dict[str, Any] = {}
    if file is not None:
        conf = json.loads(Path(file).read_text(encoding="utf-8"))
    conf["mode"] = mode
    conf.setdefault("scouting", {})
    conf["scouting"]["multicast"] = {"enabled": False}
    conf["scouting"]["gossip"] = {"enabled": False}
    conf["scouting"].setdefault("delay", 0)  # peers otherwise spend 500 ms scouting at open, with nothing to scout
    transport = conf.setdefault("transport", {})
    tx = transport.setdefault("link", {}).setdefault("tx", {})
    if lease_s is not None:
        tx["lease"] = round(lease_s * 1000)
    else:
        tx.setdefault("lease", round(LEASE_S * 1000))
    if listen:
        conf["listen"] = {"endpoints": list(listen)}
    elif "listen" not in conf:  # Zenoh's peer default listens on tcp/[::]:<random>, every interface: never
        conf["listen"] = {"endpoints": []}
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
        if mode in ("peer", "router"):  # opens at once and keeps trying: the other end may listen a moment later (or next run)
            conf["connect"]["retry"] = {"period_init_ms": 20, "period_max_ms": 500, "period_increase_factor": 2}
    return zenoh.Config.from_json5(json.dumps(conf))


def zenoh_file_problem(file: str | Path) -> str | None:
    """What is wrong with a --zenoh-config file (None: Zenoh accepts it merged under ours)."""
    try:
        conf = json.loads(Path(file).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return f"a readable JSON file ({exc})"
    if not isinstance(conf, dict):
        return f"a JSON object of Zenoh settings, not a {type(conf).__name__}"
    try:
        zenoh_config("peer", file=file)
    except (zenoh.ZError, TypeError, AttributeError) as exc:
        return f"a configuration Zenoh accepts ({exc})"
    return None


def listen_problem(error: str) -> str:
    """Zenoh's listener error in short: "tcp/127.0.0.1:41721: Address already in use (os error 98)"."""
    found = re.search(r"bound to (\S+?): \[.*?: (.*?\(os error \d+\))", error)
    return f"{found[1]}: {found[2]}" if found else error


def endpoint_parts(endpoint: str) -> tuple[str, str, str]:
    """(protocol, host, port) of a Zenoh endpoint such as tcp/127.0.0.1:7447?opt#cfg; "" where absent."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
    return proto, host, port


def unreachable_because(endpoint: str) -> str:
    """Why a Zenoh session could not be opened to an endpoint, as far as a plain TCP connection can
    tell: Zenoh's own error is the same whether nothing listens or the hub refused the session."""
    proto, host, port = endpoint_parts(endpoint)
    if proto not in ("tcp", "tls") or not port.isdigit():
        return "unreachable"
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=1.0):
            pass
    except OSError as exc:
        return f"nothing accepts connections there ({exc.strerror or exc})"
    return ("something listens there but refused the Zenoh session (wrong or missing credentials or TLS "
            "settings in --zenoh-config, or not a Zenoh endpoint)")


def up_events(put: Callable[[tuple[str, Any]], None]) -> Callable[[zenoh.Sample], None]:
    """A liveliness callback that passes ("up", (role, name)) to `put` for every "up" token declared."""
    def on_up(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            put(("up", process_of(sample.key_expr)))
    return on_up


BLOCK = zenoh.CongestionControl.BLOCK
