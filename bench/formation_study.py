"""Chapter 3's Stop-Go formation under intermittent sensing: convergence time and messages against the
link probability p and the redraw rate of the links, for the dissertation's every-sample sensing and
for the event-triggered publication ("moved": publish after moving more than `threshold`, or after
`heartbeat` silent samples; a neighbour's position counts as sensed for `hold` = heartbeat samples).

    .venv/bin/python bench/formation_study.py [--duration 100] [--seeds 1,2] [--jobs 2]

Every run is scenarios/formation_stopgo.toml on the in-process engine with netem's up/down process
changed (p_up, period = 1 / rate) and its seed (netem.seed) varied; the initial positions and the
obstacles stay the shipped ones. The table (markdown, on stdout) gives per setting the median over the
seeds of the time until the formation error stays within 10% of its initial value ("> T" when a seed
never got there), the inter-agent messages against every-sample sensing, and the runs' violations.
"""
from __future__ import annotations

import argparse
import copy
import statistics
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from etswarm.contracts.scenario import parse  # noqa: E402
from etswarm.orchestrator.engines.execute import execute, run_options  # noqa: E402
from etswarm.orchestrator.studies.executor import executor_named, ordered_map  # noqa: E402

P_UP = (0.3, 0.5, 0.7, 0.9, 1.0)  # at 1 Hz
RATES = (0.5, 5.0)  # Hz, at p = 0.5 (1 Hz is in the p sweep)
MOVED = {"publish": "moved", "threshold": 0.05, "heartbeat": 250}  # 0.05 distance units, 0.1 s


def one(args: tuple[dict[str, Any], float, float, int, str]) -> dict[str, Any]:
    raw, p_up, rate, seed, variant = args
    data = copy.deepcopy(raw)
    data["netem"] = {"updown": {"p_up": p_up, "period": 1.0 / rate}, "seed": seed}
    if variant == "moved":
        data["sensing"] = dict(MOVED)
    with tempfile.TemporaryDirectory() as tmp:
        results, _ = execute(run_options(engine="inprocess", quiet=True), parse(data, "study"), Path(tmp))
    return {"p_up": p_up, "rate": rate, "seed": seed, "variant": variant, "t10": results.time_to_10pct_s,
            "messages": results.total_messages(), "complete": results.complete, "violations": results.violations,
            "min_obstacle": (results.checks or {}).get("min_obstacle_distance", {}).get("value"),
            "max_pair": (results.checks or {}).get("max_pair_distance", {}).get("value")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--jobs", type=int, default=2, help="--executor local: parallel runs")
    ap.add_argument("--executor", default="local", help="local (a process pool) or dask://HOST:PORT (docs/studies.md)")
    args = ap.parse_args()
    with open(ROOT / "scenarios" / "formation_stopgo.toml", "rb") as fh:
        raw = tomllib.load(fh)
    raw["duration"] = args.duration
    seeds = [int(s) for s in args.seeds.split(",")]
    settings = [(p, 1.0) for p in P_UP] + [(0.5, r) for r in RATES]
    jobs = [(raw, p, r, seed, v) for p, r in settings for v in ("every_sample", "moved") for seed in seeds]
    done = ordered_map(executor_named(args.executor, args.jobs), one, jobs)
    T = args.duration
    print(f"formation_stopgo, {T:g} s, in-process, netem seeds {seeds}; medians over the seeds\n")
    print("| p_up | redraw Hz | sensing | time to 10% s | messages | vs every sample | violations |")
    print("|---|---|---|---|---|---|---|")
    for p, r in settings:
        base = None
        for v in ("every_sample", "moved"):
            rows = [d for d in done if d["p_up"] == p and d["rate"] == r and d["variant"] == v]
            times = [d["t10"] if d["t10"] is not None else float("inf") for d in rows]
            med = statistics.median(times)
            shown = f"> {T:g}" if med == float("inf") else f"{med:.1f}"
            shown += "" if all(t != float("inf") for t in times) else f" ({sum(t == float('inf') for t in times)} of {len(times)} not reached)"
            msgs = statistics.median(d["messages"] for d in rows)
            base = base or msgs
            bad = sum(len(d["violations"]) for d in rows)
            print(f"| {p:g} | {r:g} | {v} | {shown} | {msgs:,.0f} | {msgs / base:.4f} | {bad} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
