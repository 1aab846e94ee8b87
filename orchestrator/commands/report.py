"""etswarm report DIR: PNG figures and a markdown summary of a run (needs the `report` extra)."""
from __future__ import annotations

import argparse
from pathlib import Path

from etswarm.contracts.errors import EXIT_OK
from etswarm.orchestrator.outputs.figures import FORMATS, write_comparison, write_report


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("report", help="write DIR/report/*.png and summary.md for a run folder",
                       description="Figures of a run in the manner of the dissertation (errors with the switching signal, "
                                   "error components relative to the leader, inter-event intervals over an event raster, "
                                   "messages against continuous broadcast, trajectories relative to the leader) and a "
                                   "markdown summary, in DIR/report/.")
    p.add_argument("dir", type=Path, metavar="DIR", help="a folder written by etswarm run")
    p.add_argument("--format", choices=FORMATS, default="png", help="figure format (default png; svg and pdf for papers)")
    p.add_argument("--compare", type=Path, nargs="+", default=None, metavar="OTHER",
                   help="run folders of the same model to overlay with DIR, in DIR/report/compare_*.<format> (a model that "
                        "compares runs: the arm's two switching signals per axis)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    paths = write_report(args.dir, args.format)
    if args.compare:
        paths += write_comparison([args.dir, *args.compare], args.format)
    for path in paths:
        print(path)
    return EXIT_OK
