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
from etswarm.runtime.zenoh_setup import endpoint_parts, zenoh_file_problem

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
        if self.agents_per_process < 1:
            problems.append(Problem("--agents-per-process", self.agents_per_process, "an integer >= 1"))
        if not self.watchdog > 0:
            problems.append(Problem("--watchdog", self.watchdog, "a positive number of seconds"))
        if not self.join_timeout > 0:
            problems.append(Problem("--join-timeout", self.join_timeout, "a positive number of seconds"))
        if self.engine == "inprocess" and self.clock == "wall":
            problems.append(Problem("--clock", self.clock, "'virtual' or 'event' with --engine inprocess (the wall clock needs processes)"))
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
        if problems:
            raise ScenarioError(problems)
        return self


DEFAULTS = RunOptions()
