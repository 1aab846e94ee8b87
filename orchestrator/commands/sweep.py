"""etswarm sweep FILE --set KEY=V1,V2 ...: run a grid of settings and tabulate the outcomes."""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from contracts.design import design, thresholds
from contracts.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, RunError, ScenarioError
from contracts.scenario import load, parse
from orchestrator import inprocess
from orchestrator.commands.run import inprocess_messages
from orchestrator.record import Recorder, build_results, write_atomic, write_run
from orchestrator.sweep import grid, outcome, parse_set, table


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("sweep", help="run a grid of settings (--set KEY=V1,V2) and write one table",
                       description="Run a scenario once per combination of --set values and write DIR/sweep.md and sweep.json: "
                                   "final error, time to 10%% and 1%% of the initial error, inter-agent messages. Every "
                                   "combination is validated before any runs.")
    p.add_argument("file", metavar="FILE", help="scenario TOML file")
    p.add_argument("--set", dest="sets", action="append", required=True, metavar="KEY=V1,V2",
                   help="a dotted scenario key and its values, e.g. netem.loss=0,0.1,0.3,0.5 (repeatable: a grid)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder, one sub-folder per setting")
    p.add_argument("--engine", choices=("inprocess", "distributed"), default="inprocess",
                   help="inprocess (default, runs in parallel) or distributed (one run at a time)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel in-process runs (default: cores)")
    p.set_defaults(func=run)


def _run_inprocess(raw: dict[str, Any], source: str, out: str) -> dict[str, Any]:
    s = parse(raw, source)
    d = design(s)
    rec = Recorder(s)
    complete, error, extra = True, None, {}
    try:
        extra = inprocess_messages(inprocess.run(s, d, rec))
    except RunError as exc:
        complete, error = False, str(exc)
    c = thresholds(s, d) if s.trigger.rule == "estimate" else {}
    results = build_results(s, d, c, rec, engine="inprocess", complete=complete, error=error, extra=extra)
    write_run(Path(out), results, rec)
    return results


def _run_distributed(path: Path, out: Path) -> dict[str, Any]:
    subprocess.run([sys.executable, "-m", "orchestrator", "run", str(path), "--out", str(out), "--quiet"], check=False)
    return json.loads((out / "results.json").read_text())


def run(args: argparse.Namespace) -> int:
    base = load(args.file)
    sets = [parse_set(text) for text in args.sets]
    combos = grid(base.raw, sets)
    invalid = False
    for setting, raw in combos:
        try:
            parse(raw, f"{args.file} with {setting}")
        except ScenarioError as exc:
            invalid = True
            for line in exc.lines():
                print(line, file=sys.stderr)
    if invalid:
        return EXIT_BAD_INPUT
    folders = [args.out / "-".join(f"{k}={v}" for k, v in setting.items()).replace("/", "_") for setting, _ in combos]
    if args.engine == "inprocess":
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = [pool.submit(_run_inprocess, raw, args.file, str(folder)) for (_, raw), folder in zip(combos, folders, strict=True)]
            results = [f.result() for f in futures]
    else:
        from contracts.toml_writer import dumps

        results = []
        for (_, raw), folder in zip(combos, folders, strict=True):
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / "scenario.toml"
            write_atomic(path, dumps(raw))
            results.append(_run_distributed(path, folder))
    rows = []
    for (setting, _), folder, res in zip(combos, folders, results, strict=True):
        with open(folder / "trace.csv", newline="") as fh:
            reader = list(csv.reader(fh))
        rows.append((setting, outcome(res, reader[1:], reader[0])))
    text = f"sweep of {base.name} ({args.engine} engine)\n\n" + table(rows) + "\n"
    write_atomic(args.out / "sweep.md", text)
    write_atomic(args.out / "sweep.json", json.dumps([{"setting": s, **o} for s, o in rows], indent=2) + "\n")
    print(text, end="")
    return EXIT_OK if all(o["complete"] for _, o in rows) else EXIT_FAILED
