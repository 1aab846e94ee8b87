"""A role's OS process: `python -P -m etswarm.<role> --connect ENDPOINT --run RUN_ID --name NAME`."""
from __future__ import annotations

import argparse
import ctypes
import faulthandler
import os
import shutil
import signal
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np
from etswarm.contracts.role_config import RoleConfig
from etswarm.runtime.bus import Crashed, Role, Stopped, describe_failure
from etswarm.runtime.parent import process_state
from etswarm.runtime.zenoh_bus import ORCHESTRATOR_GONE, ZenohBus
from etswarm.runtime.zenoh_setup import CONNECT_TIMEOUT_S, LEASE_S, MODES, lease_problem, zenoh_file_problem


def exit_with_parent() -> None:
    """In a child started by the orchestrator: get SIGTERM when the parent dies (Linux prctl)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def positive_seconds(text: str) -> float:
    """argparse type of a timeout: its error names the value and what is expected."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive number of seconds")
    return value


def lease_seconds(text: str) -> float:
    """argparse type of a Zenoh lease (--lease), zenoh_setup.lease_problem's range."""
    value = positive_seconds(text)
    if (problem := lease_problem(value)) is not None:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {problem}")
    return value


def run_role(role: str, argv: list[str] | None, build: Callable[[ZenohBus, RoleConfig], Role]) -> int:
    """`python -m etswarm.<role>`: parse the common arguments, open the bus, fetch the configuration,
    build the role and serve it until the run ends."""
    p = argparse.ArgumentParser(prog=f"python -m etswarm.{role}", description=f"etswarm {role} process")
    p.add_argument("--connect", required=True, action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint of the run's hub, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--run", required=True, metavar="RUN_ID", help="the run id the orchestrator printed")
    p.add_argument("--name", required=True, help="this process's name in the run (e.g. h0 for an agent host)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="Zenoh JSON config (TLS, authentication)")
    p.add_argument("--mode", choices=MODES, default="client",
                   help="client (default): everything through the hub; peer: direct links to every --connect endpoint")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="peer mode: also listen here, for the processes that connect to this one directly")
    p.add_argument("--connect-timeout", type=positive_seconds, default=CONNECT_TIMEOUT_S, metavar="SECONDS",
                   help=f"how long to keep trying to reach the hub (default {CONNECT_TIMEOUT_S:g})")
    p.add_argument("--lease", type=lease_seconds, default=LEASE_S, metavar="SECONDS",
                   help=f"the Zenoh lease: a link silent this long is closed (default {LEASE_S:g}; use the run's, printed with the join command)")
    p.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.zenoh_config and (problem := zenoh_file_problem(args.zenoh_config)):
        p.error(f"--zenoh-config {args.zenoh_config}: expected {problem}")
    if args.listen and args.mode != "peer":
        p.error(f"--listen {args.listen[0]}: expected together with --mode peer (a client only connects)")
    faulthandler.register(signal.SIGUSR1)  # kill -USR1 PID prints every thread's stack to the log
    np.seterr(over="ignore", invalid="ignore")  # a diverging run is reported by the orchestrator, not by warnings in every log
    if args.exit_with_parent:
        exit_with_parent()
    try:
        with ZenohBus(role, args.name, args.run, args.connect, args.zenoh_config, args.mode, args.listen, args.connect_timeout,
                      lease_s=args.lease) as bus:
            config = bus.fetch_config()  # (the codec checked every field: a configuration it cannot read stops the process, naming it)
            role_object = build(bus, config)
            profile_dir = os.environ.get("ETSWARM_PROFILE")
            if not profile_dir:
                return bus.serve(role_object)
            import cProfile  # ETSWARM_PROFILE=DIR: where this process's time goes, DIR/<role>-<name>.prof (pstats)

            profiler = cProfile.Profile()
            try:
                return profiler.runcall(bus.serve, role_object)
            finally:
                profiler.dump_stats(os.path.join(profile_dir, f"{role}-{args.name}.prof"))
    except Crashed as crash:  # a scripted fault: end as a crashed process does, at once
        print(f"{role}/{args.name}: {crash}", file=sys.stderr, flush=True)
        os._exit(Crashed.CRASH_EXIT)
    except Stopped as stop:
        print(f"{role}/{args.name}: {stop.reason}", file=sys.stderr)
        # a SIGKILLed orchestrator: its children see the parent-death signal or its token go, whichever
        # comes first (on a loaded machine either); the first to leave removes the run's credentials
        if stop.reason.startswith(("signal", ORCHESTRATOR_GONE)) and args.exit_with_parent and args.zenoh_config:
            remove_orphaned_credentials(Path(args.zenoh_config))
        return 0 if stop.reason.startswith("stop from orchestrator") else 1
    except Exception as exc:  # the role's own code raised (a model, a user's rule): the traceback, then one line
        traceback.print_exc()
        print(f"{role}/{args.name}: failed: {describe_failure(exc)}", file=sys.stderr, flush=True)
        return 1


def remove_orphaned_credentials(config: Path, wait_s: float = 3.0) -> None:
    """A child ended by a signal, or by its orchestrator's liveliness token going away, whose orchestrator
    died (SIGKILL: it could not clean up) removes the run's credentials folder, DIR/.auth, on its way out
    (the kernel closes a dying process's sockets before it sends the parent-death signal, so on a loaded
    machine every child may see the token go first): the passwords of a run that no longer exists do
    not stay behind. The parent-death signal can come while the parent is still exiting (its other
    threads), so the parent is given `wait_s` to be gone; one that is still alive is not (its SIGTERM
    was the orchestrator's own teardown). Only a folder named .auth holding this file."""
    expected = os.environ.get("ETSWARM_PARENT_PID", "")
    folder = config.parent
    if not expected.isdigit() or folder.name != ".auth" or not config.is_file():
        return
    deadline = time.monotonic() + wait_s
    while not _gone(int(expected)):
        if time.monotonic() > deadline:
            return
        time.sleep(0.02)
    shutil.rmtree(folder, ignore_errors=True)


def _gone(parent: int) -> bool:
    """The process that started us has exited (we were reparented, or it is a zombie or gone)."""
    return os.getppid() != parent or process_state(parent) in (None, "Z", "X")
