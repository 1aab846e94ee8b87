"""How to run a scenario: one typed object that `etswarm run`, `sweep` and `regress` share.

The command line fills it (`RunOptions.from_args`), other commands build it with their own values
(`RunOptions(engine="inprocess", quiet=True)`); `check()` refuses, with every problem named, values
that no run could use, before anything starts.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.contracts.keys import check_name
from etswarm.runtime.zenoh_setup import LEASE_S, NETWORK_LEASE_S, endpoint_parts, lease_problem, zenoh_file_problem

ENGINES = ("distributed", "inprocess")
CLOCKS = ("virtual", "wall", "event")


@dataclass(frozen=True)
class RunOptions:
    engine: str = "distributed"  # distributed: one OS process per role over Zenoh; inprocess: the same roles in one process
    clock: str = "virtual"  # virtual: lock-step, deterministic; event: the same samples, messages only at events; wall: paced at 1/dt
    agents_per_process: int = 1
    listen: str | None = None  # the hub's Zenoh endpoint (None: loopback, a free port)
    data_path: str = "auto"
    zenoh_config: str | None = None
    remote: str | None = None  # comma-separated follower ids that join from elsewhere
    remote_plant: bool = False
    remote_netem: bool = False
    join_timeout: float = 120.0
    run_id: str | None = None
    watchdog: float = 10.0
    threshold: str | None = None
    view: bool = False
    json: bool = False
    quiet: bool = False
    allow_long: bool = False  # more than contracts/scenario.py MAX_SAMPLES samples
    daemons: str | None = None  # "all" or comma-separated daemon names: the agents run on those daemons
    secret: str | None = None  # the lab's secret file, shared with the daemons
    trace: str = "auto"  # the trace's file: csv, npz, or auto (npz above orchestrator/outputs/tracefile.py CSV_LIMIT values)
    lease: float | None = None  # the Zenoh lease of every session of the run (None: LEASE_S, NETWORK_LEASE_S on daemons)

    @property
    def lease_s(self) -> float:
        if self.lease is not None:
            return self.lease
        return NETWORK_LEASE_S if self.daemons is not None else LEASE_S

    @property
    def daemon_names(self) -> list[str] | None:
        """None: no daemons; []: every daemon that connects; else the names asked for, in order."""
        if self.daemons is None:
            return None
        return [] if self.daemons.strip() == "all" else [n.strip() for n in self.daemons.split(",") if n.strip()]

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RunOptions:
        return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if hasattr(args, f.name)})

    def replace(self, **changes: Any) -> RunOptions:
        return dataclasses.replace(self, **changes)

    @property
    def remote_ids(self) -> frozenset[int]:
        return frozenset(int(v) for v in self.remote.split(",")) if self.remote else frozenset()

    @property
    def remote_roles(self) -> frozenset[str]:
        return frozenset(r for r in ("plant", "netem") if getattr(self, f"remote_{r}"))

    @property
    def has_remote(self) -> bool:
        return bool(self.remote_ids or self.remote_roles)

    def check(self) -> RunOptions:
        """Every problem with these options at once (ScenarioError, exit 2); the options when none."""
        problems = []
        if self.engine not in ENGINES:
            problems.append(Problem("--engine", self.engine, f"one of {', '.join(ENGINES)}"))
        if self.clock not in CLOCKS:
            problems.append(Problem("--clock", self.clock, f"one of {', '.join(CLOCKS)}"))
        if self.trace not in ("auto", "csv", "npz"):
            problems.append(Problem("--trace", self.trace, "one of auto, csv, npz"))
        if self.agents_per_process < 1:
            problems.append(Problem("--agents-per-process", self.agents_per_process, "an integer >= 1"))
        if not self.watchdog > 0:
            problems.append(Problem("--watchdog", self.watchdog, "a positive number of seconds"))
        if not self.join_timeout > 0:
            problems.append(Problem("--join-timeout", self.join_timeout, "a positive number of seconds"))
        if self.lease is not None and (problem := lease_problem(self.lease)) is not None:
            problems.append(Problem("--lease", self.lease, problem))
        if self.lease is not None and self.engine == "inprocess":
            problems.append(Problem("--lease", self.lease, "no value with --engine inprocess (it opens no Zenoh session)"))
        if self.engine == "inprocess" and self.agents_per_process != 1:
            problems.append(Problem("--agents-per-process", self.agents_per_process,
                                    "no value with --engine inprocess (one process holds every agent)"))
        if self.listen is not None:
            proto, _, port = endpoint_parts(self.listen)
            if proto not in ("tcp", "tls", "quic", "udp") or not port.isdigit() or not 0 < int(port) < 65536:
                problems.append(Problem("--listen", self.listen, "a Zenoh endpoint with its port, such as tcp/127.0.0.1:7447 (not port 0: "
                                                                 "the other processes must know it; without --listen a free one is chosen)"))
        if self.run_id is not None:
            try:
                check_name("--run-id", self.run_id)
            except ValueError as exc:
                problems.append(Problem("--run-id", self.run_id, str(exc).split(": ", 1)[1]))
        if self.zenoh_config is not None and (problem := zenoh_file_problem(self.zenoh_config)):
            problems.append(Problem("--zenoh-config", self.zenoh_config, problem))
        timing = os.environ.get("ETSWARM_TIMING")
        if timing and not Path(timing).is_dir():
            problems.append(Problem("ETSWARM_TIMING", timing, "an existing directory for the timing trace (docs/distributed.md), or unset"))
        if self.remote:
            try:
                self.remote_ids  # noqa: B018 - it parses
            except ValueError:
                problems.append(Problem("--remote", self.remote, "comma-separated follower ids such as 3,4"))
        if self.daemons is not None:
            problems += self._daemon_problems()
        if problems:
            raise ScenarioError(problems)
        return self

    def _daemon_problems(self) -> list[Problem]:
        out = []
        names = self.daemon_names or []
        for name in names:
            try:
                check_name("--daemons", name)
            except ValueError:
                out.append(Problem("--daemons", self.daemons, "all, or comma-separated daemon names (letters, digits, '_', '-')"))
                break
        if self.daemons is not None and self.daemons.strip() != "all" and not names:
            out.append(Problem("--daemons", self.daemons, "all, or comma-separated daemon names"))
        if len(set(names)) != len(names):
            out.append(Problem("--daemons", self.daemons, "each daemon once"))
        if self.secret is None:
            out.append(Problem("--secret", None, "the lab's secret file (the daemons' --secret), with --daemons"))
        if self.listen is None:
            out.append(Problem("--listen", None, "the endpoint the daemons connect to (their --connect), with --daemons"))
        if self.engine != "distributed":
            out.append(Problem("--engine", self.engine, "distributed, with --daemons"))
        if self.has_remote:
            out.append(Problem("--daemons", self.daemons, "no --remote, --remote-plant or --remote-netem beside it (daemons start every process)"))
        if self.data_path != "auto":
            out.append(Problem("--data-path", self.data_path, "auto with --daemons (a run on daemons flows router to router)"))
        return out


DEFAULTS = RunOptions()
