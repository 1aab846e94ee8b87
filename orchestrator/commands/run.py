"""etswarm run FILE: validate, run on the chosen engine, write results, print the summary."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from contracts.design import design, thresholds
from contracts.errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from contracts.scenario import THRESHOLDS, Scenario, load
from orchestrator import inprocess
from orchestrator.progress import ProgressBar
from orchestrator.record import Recorder, build_results, write_run
from orchestrator.summary import summary

ENGINES = ("distributed", "inprocess")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("run", help="run a scenario and write DIR/results.json, trace.csv, events.csv",
                       description="Validate a scenario, run it, write results atomically and print a per-agent summary.")
    p.add_argument("file", metavar="FILE", help="scenario TOML file")
    p.add_argument("--engine", choices=ENGINES, default="inprocess",
                   help="inprocess: one process, the reference loop; distributed: one OS process per role over Zenoh")
    p.add_argument("--out", metavar="DIR", type=Path, default=None, help="output folder (default runs/<scenario name>)")
    p.add_argument("--threshold", choices=THRESHOLDS, default=None,
                   help="override trigger.threshold: 'given' c_i or 'certified' c_i from sigma_i (4-20)")
    p.add_argument("--json", action="store_true", help="print results.json to stdout instead of the summary")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def prepare(args: argparse.Namespace) -> Scenario:
    s = load(args.file)
    if args.threshold is not None and s.trigger.rule == "estimate":
        s = s.with_threshold(args.threshold)
    return s


def run(args: argparse.Namespace) -> int:
    s = prepare(args)
    out: Path = args.out or Path("runs") / s.name
    d = design(s)
    c = thresholds(s, d) if s.trigger.rule == "estimate" else {}
    rec = Recorder(s)
    bar = ProgressBar(s.n_samples, s.name, enabled=None if not (args.quiet or args.json) else False)
    started = time.monotonic()
    complete, error, status = True, None, EXIT_OK
    extra: dict[str, Any] = {}
    try:
        network = inprocess.run(s, d, rec, progress=bar)
        extra.update(inprocess_messages(network))
    except KeyboardInterrupt:
        complete, error, status = False, f"interrupted at sample {rec.samples_done}", EXIT_INTERRUPTED
    finally:
        bar.close()
    extra["wall_time_s"] = round(time.monotonic() - started, 3)
    results = build_results(s, d, c, rec, engine="inprocess", complete=complete, error=error, extra=extra)
    write_run(out, results, rec)
    if args.json:
        print(json.dumps(results, indent=2))
    elif not args.quiet:
        print(summary(results))
        print(f"  results in {out}/results.json")
    return status if complete or status != EXIT_OK else EXIT_FAILED


def inprocess_messages(network: inprocess.Network) -> dict[str, Any]:
    per_link = {f"{a}->{b}": c.to_json() for (a, b), c in sorted(network.links.items())}
    return {"messages": {"per_link": per_link, "delivered": sum(c.delivered for c in network.links.values())}}
