"""etswarm sweep FILE --set KEY=V1,V2 ...: run a grid of settings and tabulate the outcomes."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from etswarm.contracts.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, Problem, ScenarioError
from etswarm.contracts.scenario import load, parse
from etswarm.orchestrator.outputs.record import write_atomic
from etswarm.orchestrator.outputs.results import Results
from etswarm.orchestrator.outputs.tracefile import read as read_trace
from etswarm.orchestrator.studies.executor import RunTask, etswarm_version, executor_named, folder_modules
from etswarm.orchestrator.studies.study import run_study
from etswarm.orchestrator.studies.sweep import failed_outcome, grid, outcome, parse_set, table, unused_keys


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
    add_executor_arguments(p)
    p.set_defaults(func=run)


def add_executor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", default="local", metavar="WHERE",
                   help="local (default: a process pool, --jobs N) or dask://HOST:PORT, an existing Dask scheduler "
                        "(dask+tls://HOST:PORT over TLS; pip install 'etswarm[cluster]'; docs/studies.md)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="--executor local: parallel runs (default: cores)")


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
    repeated = unused_keys(sets, [setting for setting, _ in combos], agents, base.raw)
    if repeated:  # every row that differs only there would be one run repeated: refused, nothing runs
        raise ScenarioError([Problem("--set", setting, f"a value that reaches the agents; {why}") for setting, why in repeated])
    keys = ["-".join(f"{k}={v}" for k, v in setting.items()).replace("/", "_") for setting, _ in combos]
    modules, version = folder_modules(base.base_dir), etswarm_version()
    tasks = [RunTask(key, raw, f"{args.file} with {setting}", modules, version, args.engine)
             for key, (setting, raw) in zip(keys, combos, strict=True)]
    # distributed runs share the machine's cores already: one at a time, unless a cluster takes them
    executor = executor_named(args.executor, args.jobs if args.engine == "inprocess" or args.executor != "local" else 1)
    outcomes: dict[str, dict[str, Any]] = {}
    settings = {key: setting for key, (setting, _) in zip(keys, combos, strict=True)}

    def point_done(key: str, results: dict[str, Any]) -> None:
        """The table as far as it goes: a row per finished point, in the grid's order, rewritten as each finishes."""
        trace = read_trace(args.out / key)
        outcomes[key] = outcome(Results.from_json(results), trace.data.tolist(), trace.header)
        rows_so_far = [(settings[k], outcomes[k]) for k in keys if k in outcomes]
        write_atomic(args.out / "sweep.md", f"sweep of {base.name} ({args.engine} engine), {len(rows_so_far)} of {len(keys)} "
                                            f"points so far\n\n" + table(rows_so_far) + "\n")

    study = run_study(tasks, args.out, executor, "sweep", on_done=point_done)
    if study.interrupted:
        return EXIT_INTERRUPTED
    if study.lost is not None:
        return EXIT_FAILED
    for key, why in sorted(study.failed.items()):
        print(f"sweep: {key}: FAILED ({why})", file=sys.stderr)
    folders = [args.out / key for key in keys]
    results = [Results.from_json(study.done[key]) if key in study.done else None for key in keys]
    rows = []
    for (setting, _), folder, res in zip(combos, folders, results, strict=True):
        if res is None:
            rows.append((setting, failed_outcome(study.failed[folder.name])))
            continue
        trace = read_trace(folder)
        rows.append((setting, outcome(res, trace.data.tolist(), trace.header)))
    text = f"sweep of {base.name} ({args.engine} engine)\n\n" + table(rows) + "\n"
    write_atomic(args.out / "sweep.md", text)
    write_atomic(args.out / "sweep.json", json.dumps([{"setting": s, **o} for s, o in rows], indent=2) + "\n")
    print(text, end="")
    return EXIT_OK if all(o["complete"] for _, o in rows) else EXIT_FAILED
