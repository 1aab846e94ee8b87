"""etswarm report DIR: PNG figures and a markdown summary of a run (needs the `report` extra)."""
from __future__ import annotations

import argparse
from pathlib import Path

from etswarm.contracts.errors import EXIT_OK
from etswarm.orchestrator.report import write_report


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("report", help="write DIR/report/*.png and summary.md for a run folder",
                       description="Figures of a run in the manner of the dissertation (errors, error components or states, "
                                   "event raster, messages over time, trajectories) and a markdown summary, in DIR/report/.")
    p.add_argument("dir", type=Path, metavar="DIR", help="a folder written by etswarm run")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for path in write_report(args.dir):
        print(path)
    return EXIT_OK
