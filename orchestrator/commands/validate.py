"""etswarm validate FILE...: check scenarios without running anything."""
from __future__ import annotations

import argparse
import sys

from etswarm.contracts.errors import EXIT_BAD_INPUT, EXIT_OK, ScenarioError
from etswarm.contracts.scenario import load


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("validate", help="check scenario files; exit 0 when valid, 2 with one line per problem",
                       description="Check scenario files: every key, shape, assumption and given gain. "
                                   "Prints one line per problem (key path: value -- what is expected).")
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario TOML files")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    status = EXIT_OK
    for path in args.files:
        try:
            s = load(path)
        except ScenarioError as exc:
            for line in exc.lines():
                print(line, file=sys.stderr)
            status = EXIT_BAD_INPUT
            continue
        print(f"{path}: ok ({len(s.followers)} followers, {len(s.leaders)} leaders, {len(s.graphs)} graphs, "
              f"{s.n_samples} samples of {s.dt} s)")
    return status
