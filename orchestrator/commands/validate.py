"""etswarm validate FILE...: check scenarios without running anything."""
from __future__ import annotations

import argparse
import sys

from etswarm.contracts.errors import EXIT_BAD_INPUT, EXIT_OK, ScenarioError
from etswarm.contracts.scenario import MAX_SAMPLES, load, warnings_of
from etswarm.orchestrator.outputs.summary import plural


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("validate", help="check scenario files; exit 0 when valid, 2 with one line per problem",
                       description="Check scenario files: every key, shape, assumption and given gain. "
                                   "Prints one line per problem (key path: value -- what is expected).")
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario TOML files")
    p.add_argument("--allow-long", action="store_true", help=f"accept more than {MAX_SAMPLES:,} samples")
    p.add_argument("--trust-folder", action="store_true",
                   help="import a model or rule of the scenario's own folder to check it (validate runs no code from there "
                        "otherwise; run always does)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    status = EXIT_OK
    for path in args.files:
        try:
            s = load(path, allow_long=args.allow_long, trust_folder=args.trust_folder)
        except ScenarioError as exc:
            for line in exc.lines():
                print(line, file=sys.stderr)
            status = EXIT_BAD_INPUT
            continue
        for line in warnings_of(s):
            print(f"{path}: warning: {line}", file=sys.stderr)
        agents = (f"{plural(len(s.followers), 'follower')}, {plural(len(s.leaders), 'leader')}" if s.model.needs_leader or s.leaders
                  else plural(len(s.agents), "agent"))  # a model without leaders: its agents are just agents
        print(f"{path}: ok ({agents}, {plural(len(s.graphs), 'graph')}, {s.n_samples:,} samples of {s.dt:g} s)")
    return status
