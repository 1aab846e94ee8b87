"""etswarm export DIR: the trace.csv of a run whose trace was written as trace.npz (orchestrator/outputs/tracefile.py)."""
from __future__ import annotations

import argparse
from pathlib import Path

from etswarm.contracts.errors import EXIT_OK, Problem, ScenarioError


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from etswarm.orchestrator.outputs.tracefile import CSV_LIMIT

    p = sub.add_parser("export", help="write a run's trace.csv from its trace.npz",
                       description=f"A run writes its trace as trace.npz above {CSV_LIMIT:,} values (samples x columns) unless "
                                   "run with --trace csv; this writes DIR/trace.csv from it, the same bytes --trace csv writes.")
    p.add_argument("dir", metavar="DIR", type=Path, help="the run's output folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from etswarm.orchestrator.outputs.tracefile import export_csv

    try:
        path = export_csv(args.dir)
    except (OSError, ValueError, KeyError) as exc:
        raise ScenarioError([Problem("DIR", str(args.dir), f"a run folder with a readable trace.npz ({exc})")]) from None
    print(path)
    return EXIT_OK
