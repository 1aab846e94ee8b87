"""etswarm regress BASELINE.json FILE...: fail when inter-agent messages or errors exceed a baseline."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from etswarm.contracts.errors import EXIT_FAILED, EXIT_OK, Problem, ScenarioError
from etswarm.contracts.scenario import load
from etswarm.orchestrator.engines.execute import run_options
from etswarm.orchestrator.outputs.record import write_atomic
from etswarm.orchestrator.outputs.results import Results
from etswarm.orchestrator.studies.executor import RunDone, RunTask, etswarm_version, executor_named, folder_modules, run_task
from etswarm.orchestrator.studies.regress import BASELINE_SCHEMA, compare, entry, per_clock, tolerances
from etswarm.orchestrator.studies.study import write_files


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("regress", help="run scenarios and fail (exit 1) when messages or final errors exceed a baseline",
                       description="Run each scenario and compare every follower's inter-agent messages and final error with "
                                   "BASELINE.json. Exit 0 when within tolerance, 1 on a regression (with a readable diff), "
                                   "2 on bad input. --update rewrites the baseline from these runs.")
    p.add_argument("baseline", type=Path, metavar="BASELINE.json",
                   help="the baseline file (written by --update; commit it)")
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario TOML files")
    p.add_argument("--update", action="store_true", help="write this run's numbers as the new baseline")
    p.add_argument("--engine", choices=("distributed", "inprocess"), default="distributed",
                   help="distributed (default) or inprocess: the counts are the same on the virtual clock")
    p.add_argument("--clock", choices=("virtual", "event", "wall"), default="virtual",
                   help="virtual (default, exact counts), event (the virtual clock's counts, exactly, paid per event: the "
                        "virtual clock's baseline and tolerance apply) or wall (tolerances default to 5%% and 0.25)")
    p.add_argument("--agents-per-process", type=int, default=1, metavar="K",
                   help="distributed engine: host K agents per OS process")
    p.add_argument("--tolerance", type=int, default=None, metavar="N",
                   help="messages an agent may exceed its baseline by (default 0 on the virtual clock)")
    p.add_argument("--tolerance-pct", type=float, default=None, metavar="P",
                   help="percent an agent may exceed its baseline by (default 0 virtual, 5 wall)")
    p.add_argument("--error-tolerance", type=float, default=None, metavar="REL",
                   help="relative increase of a final error allowed (default 1e-9 virtual, 0.25 wall)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="keep each run's output in DIR/<scenario>")
    p.add_argument("--executor", default="local", metavar="WHERE",
                   help="local (default: here, --jobs at a time) or dask://HOST:PORT, an existing Dask scheduler (docs/studies.md)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="--executor local: scenarios run at a time (default 1: a distributed run uses the machine's cores)")
    p.set_defaults(func=run)


def _baseline(path: Path, update: bool) -> dict[str, Any]:
    if not path.exists():
        if update:
            return {"schema": BASELINE_SCHEMA, "scenarios": {}}
        raise ScenarioError([Problem("BASELINE.json", str(path), "an existing baseline file (create one with --update)")])
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # ValueError: not JSON, or not UTF-8
        raise ScenarioError([Problem("BASELINE.json", str(path), f"a readable JSON baseline ({exc})")]) from exc
    tolerance = data.get("tolerance", {}) if isinstance(data, dict) else None
    if (not isinstance(data, dict) or data.get("schema") != BASELINE_SCHEMA or not isinstance(data.get("scenarios"), dict)
            or not isinstance(tolerance, dict) or not all(isinstance(t, dict) for t in per_clock(tolerance).values())):
        expected = f"a baseline with schema {BASELINE_SCHEMA}, a scenarios table and tolerance tables per clock"
        raise ScenarioError([Problem("BASELINE.json", str(path), expected)])
    return data


def run(args: argparse.Namespace) -> int:
    for name, value in (("--tolerance", args.tolerance), ("--tolerance-pct", args.tolerance_pct), ("--error-tolerance", args.error_tolerance)):
        if value is not None and value < 0:
            raise ScenarioError([Problem(name, value, "a number >= 0")])
    baseline = _baseline(args.baseline, args.update)
    scenarios = [load(f) for f in args.files]  # every file valid before anything runs
    first: dict[str, Path] = {}
    for s, file in zip(scenarios, args.files, strict=True):
        if s.name in first:  # the baseline is keyed by name: the second would overwrite the first
            raise ScenarioError([Problem("FILE", str(file), f"a scenario whose name is not also that of {first[s.name]} "
                                                            f"({s.name!r}; the baseline is keyed by scenario name)")])
        first[s.name] = file
    missing = [s.name for s in scenarios if s.name not in baseline["scenarios"]]
    if missing and not args.update:
        raise ScenarioError([Problem("BASELINE.json", str(args.baseline), f"an entry for {name} (add it with --update)") for name in missing])
    stored = baseline.get("tolerance", {})
    counts_of = "virtual" if args.clock == "event" else args.clock  # the event clock's counts are the virtual clock's
    tol = tolerances(stored, counts_of, messages=args.tolerance, messages_pct=args.tolerance_pct, error_rel=args.error_tolerance)
    run_options(engine=args.engine, clock=args.clock, agents_per_process=args.agents_per_process, quiet=True)  # checked here
    options = {"clock": args.clock, "agents_per_process": args.agents_per_process}
    version = etswarm_version()
    tasks = [RunTask(s.name, s.raw, str(file), folder_modules(s.base_dir), version, args.engine, options, recording=args.out is not None)
             for s, file in zip(scenarios, args.files, strict=True)]
    status = EXIT_OK
    executor = executor_named(args.executor, args.jobs)
    print(f"regress: {len(tasks)} scenario{'s' if len(tasks) != 1 else ''} on {executor.name}", file=sys.stderr, flush=True)
    finished: dict[str, Results] = {}
    try:
        for k, (key, done, exc) in enumerate(executor.map_unordered(run_task, tasks, [t.key for t in tasks]), start=1):
            if exc is not None:
                raise exc
            assert isinstance(done, RunDone)
            if args.out is not None:
                write_files(args.out / key, done)
            finished[key] = Results.from_json(done.results)
            print(f"regress: {k}/{len(tasks)} {key} done", file=sys.stderr, flush=True)
    finally:
        executor.close()
    for s, file in zip(scenarios, args.files, strict=True):  # the report in the files' order, whatever finished first
        results = finished[s.name]
        if args.update and not results.complete:  # a failed run is no baseline: keep what was there
            print(f"{s.name}: NOT updated, the run did not complete: {results.error}")
            status = EXIT_FAILED
            continue
        if args.update:
            baseline["scenarios"][s.name] = entry(results, file)
            print(f"{s.name}: baseline updated ({sum(entry(results, file)['messages'].values())} messages)")
            continue
        ok, lines = compare(s.name, baseline["scenarios"][s.name], results, tol)
        print(f"{s.name}: {'ok' if ok else 'REGRESSION'}")
        for line in lines:
            print(line)
        if not ok:
            status = EXIT_FAILED
    if args.update:
        baseline["tolerance"] = {**per_clock(stored), counts_of: {"messages": tol.messages, "messages_pct": tol.messages_pct,
                                                                   "error_rel": tol.error_rel}}
        write_atomic(args.baseline, json.dumps(baseline, indent=2, sort_keys=True) + "\n")
        print(f"wrote {args.baseline}")
    elif status != EXIT_OK:
        print(f"etswarm: regression against {args.baseline} (tolerance: {tol.messages} messages or {tol.messages_pct:g}% per agent, "
              f"final error +{100 * tol.error_rel:g}%)", file=sys.stderr)
    return status

