"""etswarm run FILE --time continuous: the dissertation's continuous-time scheme, exactly, beside the
sampled run of the same scenario, for a model with that capability (RunsInContinuousTime: the linear model's
models/consensus/continuous_time.py; docs/distributed.md "Continuous time").

Prints, per follower, the broadcasts and the smallest and mean inter-event intervals of both, and the
certified lower bound (4-32) / (5-39); writes DIR/continuous.json and DIR/continuous_events.csv
(t, sender, kind), leaving a sampled run's results.json, if any, alone.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from etswarm.contracts.capabilities import RunsInContinuousTime
from etswarm.contracts.errors import EXIT_OK, Problem, ScenarioError
from etswarm.contracts.scenario import Scenario


def check(s: Scenario) -> None:
    if not isinstance(s.model, RunsInContinuousTime):
        raise ScenarioError([Problem("--time", "continuous", f"a model with a continuous-time scheme (RunsInContinuousTime, "
                                     f"contracts/capabilities.py); model {s.model.name!r} has none")], s.source)
    why = s.model.continuous_time_problem(s)
    if why is not None:
        raise ScenarioError([Problem("--time", "continuous", why)], s.source)


def run_continuous(s: Scenario, out: Path, grid_s: float, quiet: bool = False) -> dict[str, Any]:
    from etswarm.orchestrator.engines.execute import execute, run_options

    check(s)
    assert isinstance(s.model, RunsInContinuousTime)
    d = s.model.design(s)
    result = s.model.continuous_time(s, d, grid_s)
    sampled, _ = execute(run_options(engine="inprocess", quiet=True), s, out)
    metric = s.model.metric(s)
    final = metric.errors(result.final_states, s.topology.graph_at(s.n_samples - 1))
    rows: dict[str, Any] = {}
    for i in s.followers:
        iv = result.intervals(i)
        own = dict(result.agents.get(i, {}))
        rows[str(i)] = {"c": own.pop("c", None), "broadcasts": 1 + len(iv), "min_interval_s": min(iv) if iv else None,
                        "mean_interval_s": sum(iv) / len(iv) if iv else None, "final_error": final[i],
                        "sampled": {"broadcasts": sampled.broadcasts[str(i)] + sampled.switch_broadcasts.get(str(i), 0),
                                    "min_interval_s": sampled.min_interval_s.get(str(i)), "mean_interval_s": sampled.mean_interval_s.get(str(i)),
                                    "final_error": (sampled.final_error or {}).get(str(i))},
                        **own}
    threshold = (s.model.describe(s, d).get("threshold") or {}).get("mode")
    body = {"scenario": s.name, "time": "continuous", "duration_s": result.duration, "threshold": threshold, "grid_s": grid_s,
            "sampled_dt_s": s.dt, "agents": rows, "events": len(result.events)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "continuous.json").write_text(json.dumps(body, indent=2) + "\n")
    with open(out / "continuous_events.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "sender", "kind"])
        for t, i, kind in result.events:
            w.writerow([repr(t), i, kind])
    if not quiet:
        print(table(body))
        print(f"  results in {out}/continuous.json, {out}/continuous_events.csv")
    return body


def _ms(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v * 1e3:.4g}"


def _bound(v: float | None) -> str:
    return "-" if v is None else f"{v * 1e3:.3g}"


def table(body: dict[str, Any]) -> str:
    lines = [f"{body['scenario']}: continuous time (exact event instants; grid {body['grid_s']:g} s, brentq), {body['duration_s']:g} s, "
             f"threshold {body['threshold']}, beside the sampled run (dt = {body['sampled_dt_s'] * 1e3:g} ms)",
             "  agent  broadcasts  min ms    mean ms   | sampled: broadcasts  min ms  mean ms | certified bound (4-32) ms"]
    for i, r in body["agents"].items():
        sm = r["sampled"]
        lines.append(f"  {i:>5}  {r['broadcasts']:>10}  {_ms(r['min_interval_s']):>8}  {_ms(r['mean_interval_s']):>8}  |"
                     f"  {sm['broadcasts']:>19}  {_ms(sm['min_interval_s']):>6}  {_ms(sm['mean_interval_s']):>7} | {_bound(r.get('certified_bound_s'))}")
    return "\n".join(lines)


def main_from_run(s: Scenario, out: Path, grid_s: float, quiet: bool, as_json: bool) -> int:
    body = run_continuous(s, out, grid_s, quiet=quiet or as_json)
    if as_json:
        print(json.dumps(body, indent=2))
    return EXIT_OK
