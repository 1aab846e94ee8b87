"""etswarm sweep FILE --set KEY=V1,V2 ...: run a grid of settings and tabulate the outcomes."""
from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from etswarm.contracts.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, ScenarioError
from etswarm.contracts.scenario import load, parse
from etswarm.orchestrator.commands.run import execute, run_options
from etswarm.orchestrator.record import write_atomic
from etswarm.orchestrator.results import Results
from etswarm.orchestrator.sweep import grid, outcome, parse_set, table, unused_keys
from etswarm.orchestrator.tracefile import read as read_trace


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("sweep", help="run a grid of settings (--set KEY=V1,V2) and write one table",
                       description="Run a scenario once per combination of --set values and write DIR/sweep.md and sweep.json: "
                                   "final error, time to 10% and 1% of the initial error, inter-agent messages. Every "
                                   "combination is validated before any runs.")
    p.add_argument("file", metavar="FILE", help="scenario TOML file")
    p.add_argument("--set", dest="sets", action="append", required=True, metavar="KEY=V1,V2",
                   help="a dotted scenario key and its values, e.g. netem.loss=0,0.1,0.3,0.5 (repeatable: a grid)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder, one sub-folder per setting")
    p.add_argument("--engine", choices=("inprocess", "distributed"), default="inprocess",
                   help="inprocess (default, runs in parallel) or distributed (one run at a time)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel in-process runs (default: cores)")
    p.set_defaults(func=run)


def _run_one(raw: dict[str, Any], source: str, out: str, engine: str, base_dir: str | None) -> Results:
    """One setting, through the same execute() as `etswarm run` (results, trace, events, run.rrd)."""
    results, _ = execute(run_options(engine=engine, quiet=True), parse(raw, source, base_dir=base_dir), Path(out))
    return results


def _progress(done: int, total: int, setting: dict[str, Any], res: Results) -> None:
    """One line on stderr per finished setting: a long sweep shows that it moves."""
    state = "complete" if res.complete else f"INCOMPLETE ({res.error})"
    what = ", ".join(f"{k}={v}" for k, v in setting.items())
    print(f"sweep: {done}/{total} {what}: {state}, {res.wall_time_s:.1f} s", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    base = load(args.file)
    sets = [parse_set(text) for text in args.sets]
    combos = grid(base.raw, sets)
    invalid = False
    agents: list[str] = []  # each combination's agent configurations, to find keys that change nothing
    for setting, raw in combos:
        try:
            s = parse(raw, f"{args.file} with {setting}", base_dir=base.base_dir)
            agents.append(json.dumps(s.model.agent_configs(s, s.model.design(s)), sort_keys=True, default=repr))
        except ScenarioError as exc:
            invalid = True
            for line in exc.lines():
                print(line, file=sys.stderr)
    if invalid:
        return EXIT_BAD_INPUT
    notes = unused_keys(sets, [setting for setting, _ in combos], agents)
    for line in notes:
        print(line, file=sys.stderr)
    folders = [args.out / "-".join(f"{k}={v}" for k, v in setting.items()).replace("/", "_") for setting, _ in combos]
    jobs = [(raw, f"{args.file} with {setting}", str(folder), args.engine, base.base_dir) for (setting, raw), folder in zip(combos, folders, strict=True)]
    results = []
    if args.engine == "inprocess":
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            for k, res in enumerate(pool.map(_run_one, *zip(*jobs, strict=True)), start=1):
                results.append(res)
                _progress(k, len(jobs), combos[k - 1][0], res)
    else:  # distributed runs share the machine's cores already: one at a time
        for k, job in enumerate(jobs, start=1):
            results.append(_run_one(*job))
            _progress(k, len(jobs), combos[k - 1][0], results[-1])
    rows = []
    for (setting, _), folder, res in zip(combos, folders, results, strict=True):
        trace = read_trace(folder)
        rows.append((setting, outcome(res, trace.data.tolist(), trace.header)))
    text = f"sweep of {base.name} ({args.engine} engine)\n\n" + table(rows) + "\n" + "".join(f"\n{line}\n" for line in notes)
    write_atomic(args.out / "sweep.md", text)
    write_atomic(args.out / "sweep.json", json.dumps([{"setting": s, **o} for s, o in rows], indent=2) + "\n")
    print(text, end="")
    return EXIT_OK if all(o["complete"] for _, o in rows) else EXIT_FAILED
