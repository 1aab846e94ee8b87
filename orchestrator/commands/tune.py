"""etswarm tune FILE --target-error E: per-agent thresholds c_i that minimise messages at a given error."""
from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path
from typing import Any

from etswarm.contracts.errors import EXIT_BAD_INPUT, EXIT_OK, Problem, ScenarioError
from etswarm.contracts.scenario import load
from etswarm.contracts.toml_writer import dumps, with_table_replaced
from etswarm.orchestrator.outputs.results import Results
from etswarm.orchestrator.studies.executor import executor_named


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("tune", help="find per-agent thresholds c_i that minimise messages at a target error",
                       description="Find the per-follower c_i of the estimate trigger (4-20) that minimise the run's inter-agent "
                                   "messages while the final error (the largest follower error averaged over the last 10% of "
                                   "the run) stays at or below --target-error, and optionally the time to 10% at or below "
                                   "--target-t10: first the best single c by bisection, then SciPy's COBYLA on the "
                                   "per-agent c_i, every point an in-process run. Prints the saving against the best single c "
                                   "and writes the tuned scenario.")
    p.add_argument("file", metavar="FILE", help="scenario TOML file (trigger.rule = \"estimate\")")
    p.add_argument("--target-error", type=float, required=True, metavar="E", help="the largest final error allowed")
    p.add_argument("--target-t10", type=float, default=None, metavar="SECONDS", help="the largest time to 10%% allowed")
    p.add_argument("--max-runs", type=int, default=80, metavar="N", help="runs of the per-agent search (default 80)")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="FILE",
                   help="where the tuned scenario goes (default ./<name>_tuned.toml)")
    p.add_argument("--executor", default="local", metavar="WHERE",
                   help="local (default) or dask://HOST:PORT: where each run of the search executes (docs/studies.md)")
    p.set_defaults(func=run)


def _evaluate(raw: dict[str, Any], source: str, base_dir: str | None, executor: Any) -> Any:
    from etswarm.orchestrator.outputs.tracefile import read as read_trace
    from etswarm.orchestrator.studies.executor import RunTask, etswarm_version, folder_modules
    from etswarm.orchestrator.studies.study import run_one

    modules, version = folder_modules(base_dir), etswarm_version()
    count = iter(range(1, 1 << 30))

    def evaluate(c: dict[int, float]) -> tuple[int, float, float | None]:
        task = RunTask(f"tune-{next(count)}", with_c(raw, c), source, modules, version, recording=False)
        with tempfile.TemporaryDirectory() as tmp:
            done = run_one(task, executor, Path(tmp))
            trace = read_trace(Path(tmp))
        r = Results.from_json(done.results)
        t = trace.column("t").tolist()
        tail = [k for k, x in enumerate(t) if x >= 0.9 * t[-1]]
        err = max(sum(trace.column(f"error_{i}")[tail].tolist()) / len(tail) for i in r.broadcasts)
        return r.total_messages(), err, r.time_to_10pct_s

    return evaluate


def with_c(raw: dict[str, Any], c: dict[int, float]) -> dict[str, Any]:
    data = copy.deepcopy(raw)
    trigger = data.setdefault("trigger", {})
    trigger["threshold"] = "given"
    trigger.pop("c", None)
    agents = trigger.setdefault("agents", {})
    for i, v in c.items():
        agents.setdefault(str(i), {})["c"] = float(v)
    return data


def run(args: argparse.Namespace) -> int:
    from etswarm.orchestrator.studies.tune import Tuner

    s = load(args.file)
    described = s.model.describe(s, s.model.design(s))
    trigger = described.get("trigger")
    rule = trigger.get("rule") if isinstance(trigger, dict) else None
    if rule != "estimate":
        raise ScenarioError([Problem("trigger.rule", rule, "\"estimate\": tune sets its per-agent c_i")], s.source)
    if not args.target_error > 0:
        raise ScenarioError([Problem("--target-error", args.target_error, "a positive error")])
    given = (described.get("threshold") or {}).get("c") or {}
    values = [float(v) for v in given.values() if v]
    c0 = float(sum(values) / len(values)) if values else 0.01
    executor = executor_named(args.executor, 1)  # the search is sequential: one run at a time, here or on the cluster
    tuner = Tuner(_evaluate(s.raw, s.source, s.base_dir, executor), list(s.followers), args.target_error, args.target_t10)
    print(f"tune: {s.name}, target final error {args.target_error:g}"
          + (f", time to 10% {args.target_t10:g} s" if args.target_t10 else "") + f"; single c around {c0:.3g}", file=sys.stderr)
    print(f"tune: runs on {executor.name}", file=sys.stderr)
    try:
        c_single, single = tuner.single(c0)
        c_best, best = tuner.per_agent(c_single, args.max_runs)
    except ValueError as exc:
        print(f"etswarm tune: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        executor.close()
    saving = 100.0 * (single[0] - best[0]) / single[0] if single[0] else 0.0
    out = args.output or Path.cwd() / f"{s.name}_tuned.toml"
    header = (f"{s.name} with per-agent c_i from `etswarm tune --target-error {args.target_error:g}`: {best[0]} messages at final "
              f"error {best[1]:.6g}\n(best single c = {c_single:.6g}: {single[0]} messages; {saving:.1f}% fewer)")
    tuned = with_c(s.raw, c_best)
    try:  # the user's file with its [trigger] tables replaced, comments kept; else written whole
        original = Path(s.source).read_text(encoding="utf-8")
    except OSError:
        original = None
    text = with_table_replaced(original, "trigger", tuned, header) if original is not None else None
    out.write_text(text if text is not None else dumps(tuned, header))
    print(f"{s.name}: per-agent c_i: {best[0]} messages, final error {best[1]:.4g}"
          + (f", time to 10% {best[2]:.3g} s" if best[2] is not None else ""))
    print(f"  best single c = {c_single:.4g}: {single[0]} messages, final error {single[1]:.4g}; saving {saving:.1f}%")
    print("  c_i: " + ", ".join(f"{i}: {v:.4g}" for i, v in c_best.items()))
    print(f"  {against_conditions(c_best, described)}")
    print(f"  {len(tuner.seen)} runs; tuned scenario in {out}")
    return EXIT_OK


def against_conditions(c: dict[int, float], described: dict[str, Any]) -> str:
    """How the tuned c_i stand against the theorem's condition: the certified c_i of (4-20)/(4-57)/(5-22)
    (the design's), under which convergence is proven; above it, the run converged but nothing certifies it."""
    certified = (described.get("design") or {}).get("c_certified")
    if not isinstance(certified, dict) or not certified:
        return "against the theorems' conditions: this model's design certifies no threshold for the estimate rule"
    beyond = {i: v for i, v in c.items() if v > float(certified[str(i)])}
    if not beyond:
        return f"against the certified c_i of (4-20): all {len(c)} within (c_i <= certified c_i): convergence is certified"
    return (f"against the certified c_i of (4-20): {len(c) - len(beyond)} of {len(c)} within; beyond it (convergence seen, "
            "not certified): " + ", ".join(f"{i}: {v:.4g} > {float(certified[str(i)]):.4g}" for i, v in beyond.items()))
