"""etswarm daemon --connect ENDPOINT --secret FILE [--name NAME] [--slots N] [--listen ENDPOINT] [--lease S]."""
from __future__ import annotations

import argparse
import os
import socket
import sys
from pathlib import Path

from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.contracts.keys import check_name
from etswarm.runtime.zenoh_setup import NETWORK_LEASE_S, endpoint_parts, lease_problem, zenoh_file_problem


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("daemon", help="serve this machine to runs: a Zenoh router, and the processes runs place here",
                       description="Run a Zenoh router for this machine, announce it to the orchestrators at --connect, and start "
                                   "and reap the processes that runs (etswarm run --daemons ...) place here, run after run. "
                                   "It obeys only requests signed with the lab's --secret (docs/multi-machine.md).")
    p.add_argument("--connect", required=True, action="append", metavar="ENDPOINT",
                   help="where orchestrators listen (etswarm run --listen), e.g. tcp/10.0.0.1:7447; retried for ever")
    p.add_argument("--secret", required=True, metavar="FILE", help="the lab's shared secret (mode 600), the same on every machine")
    p.add_argument("--name", default=None, help="this daemon's name in runs (default: the host name); unique in the lab")
    p.add_argument("--slots", type=int, default=None, metavar="N", help="processes it runs at once (default 8 per core)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="also route on this interface's endpoint (loopback always); e.g. tcp/10.0.0.2:7448")
    p.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="Zenoh JSON settings merged into its routers (TLS between routers: docs/multi-machine.md)")
    p.add_argument("--lease", type=float, default=NETWORK_LEASE_S, metavar="SECONDS",
                   help=f"the Zenoh lease of its lab router's link (default {NETWORK_LEASE_S:g}); a run's own sessions use the run's --lease")
    p.add_argument("--state", type=Path, default=None, metavar="DIR",
                   help="where run logs and the runs' secrets live (default ~/.local/state/etswarm/daemon-NAME)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from etswarm.orchestrator.cluster.daemon import Daemon
    from etswarm.orchestrator.cluster.secret import Secret

    problems = []
    name = args.name or socket.gethostname().split(".")[0]
    try:
        check_name("--name", name)
    except ValueError as exc:
        problems.append(Problem("--name", name, str(exc).split(": ", 1)[1]))
    if args.slots is not None and args.slots < 1:
        problems.append(Problem("--slots", args.slots, "an integer >= 1"))
    for ep in [*args.connect, *(args.listen or [])]:
        proto, _, port = endpoint_parts(ep)
        if proto not in ("tcp", "tls", "quic") or not port.isdigit():
            problems.append(Problem("--connect" if ep in args.connect else "--listen", ep, "a Zenoh endpoint such as tcp/10.0.0.1:7447"))
    if (problem := lease_problem(args.lease)) is not None:
        problems.append(Problem("--lease", args.lease, problem))
    if args.zenoh_config and (problem := zenoh_file_problem(args.zenoh_config)):
        problems.append(Problem("--zenoh-config", args.zenoh_config, problem))
    if problems:
        raise ScenarioError(problems)
    secret = Secret.load(args.secret)
    daemon = Daemon(name, args.connect, secret, listen=args.listen, slots=args.slots, zenoh_file=args.zenoh_config, state=args.state,
                    lease_s=args.lease)
    code = daemon.serve()
    if daemon.unclosed:  # an interpreter exit with the session still open would hang: every process of its runs is gone
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
