"""etswarm agent|plant|netem --connect ENDPOINT --run RUN_ID: join a run from another machine."""
from __future__ import annotations

import argparse

from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.orchestrator.engines.role_configs import remote_host
from etswarm.runtime.process import lease_seconds, positive_seconds
from etswarm.runtime.zenoh_setup import CONNECT_TIMEOUT_S, LEASE_S, zenoh_file_problem

ROLES = ("agent", "plant", "netem")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    for role in ROLES:
        p = sub.add_parser(role, help=f"join a run as its {role}{' (one follower)' if role == 'agent' else ''} from another machine",
                           description=f"Connect to a run's hub, receive this {role}'s configuration from the orchestrator "
                                       "(a Zenoh queryable), take part in the run and leave when it ends.")
        p.add_argument("--connect", required=True, action="append", metavar="ENDPOINT",
                       help="the hub, e.g. tcp/HOST:7447 (the orchestrator's --listen)")
        p.add_argument("--run", required=True, metavar="RUN_ID", help="the run id the orchestrator printed")
        if role == "agent":
            p.add_argument("--id", required=True, type=int, help="the follower id this process runs (one of --remote)")
        p.add_argument("--zenoh-config", default=None, metavar="FILE", help="Zenoh JSON config (TLS, user/password)")
        p.add_argument("--connect-timeout", type=positive_seconds, default=CONNECT_TIMEOUT_S, metavar="SECONDS",
                       help=f"how long to keep trying to reach the hub, for a process started before the orchestrator (default {CONNECT_TIMEOUT_S:g})")
        p.add_argument("--lease", type=lease_seconds, default=LEASE_S, metavar="SECONDS",
                       help=f"the Zenoh lease, the run's --lease (default {LEASE_S:g}; the join command the orchestrator prints has it)")
        p.set_defaults(func=run, role=role)


def run(args: argparse.Namespace) -> int:
    if args.zenoh_config and (problem := zenoh_file_problem(args.zenoh_config)):
        raise ScenarioError([Problem("--zenoh-config", args.zenoh_config, problem)])
    name = remote_host(args.id) if args.role == "agent" else args.role
    argv = [arg for ep in args.connect for arg in ("--connect", ep)] + ["--run", args.run, "--name", name,
                                                                         "--connect-timeout", str(args.connect_timeout), "--lease", f"{args.lease:g}"]
    if args.zenoh_config:
        argv += ["--zenoh-config", args.zenoh_config]
    if args.role == "agent":
        from etswarm.agent.host import main
    elif args.role == "plant":
        from etswarm.plant.role import main
    else:
        from etswarm.netem.role import main
    return main(argv)
