"""etswarm report DIR: PNG figures and a markdown summary of a run (needs the `report` extra)."""
from __future__ import annotations

import argparse
from pathlib import Path

from etswarm.contracts.errors import EXIT_OK
from etswarm.orchestrator.outputs.figures import FORMATS, write_report


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("report", help="write DIR/report/*.png and summary.md for a run folder",
                       description="Figures of a run in the manner of the dissertation (errors with the switching signal, "
                                   "error components relative to the leader, inter-event intervals over an event raster, "
                                   "messages against continuous broadcast, trajectories relative to the leader) and a "
                                   "markdown summary, in DIR/report/.")
    p.add_argument("dir", type=Path, metavar="DIR", help="a folder written by etswarm run")
    p.add_argument("--format", choices=FORMATS, default="png", help="figure format (default png; svg and pdf for papers)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for path in write_report(args.dir, args.format):
        print(path)
    return EXIT_OK
