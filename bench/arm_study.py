"""Chapter 2's arm as a networked loop: tracking error against sensing loss and network delay for both
switching signals, and the event-triggered sensor's messages against its error.

    .venv/bin/python bench/arm_study.py [--jobs 2]

Every run is scenarios/arm_switch_1s.toml or arm_switch_3s.toml (20 s) on the in-process engine. Loss
applies to the sensing link 1->2 (q to the controller); a delay in ms (dt = 1 ms, so samples) to both
links, sensing and actuation; on top of both sits the one sample of transport every message has. The
error is measured after the 10 s transient: max |e| over both axes (the ultimate bound reached) and the
RMS of ||e||. The event-triggered sensor publishes q when some joint moved by more than the threshold
since the last published value, with a heartbeat of 100 ms.
"""
from __future__ import annotations

import argparse
import copy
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

LOSS = (0.0, 0.05, 0.10, 0.20)
DELAY_MS = (0, 2, 5, 10)
THRESHOLDS = (0.0, 0.0005, 0.001, 0.002, 0.005, 0.01)


def one(job: tuple[int, float, int, float, dict[str, Any]]) -> dict[str, Any]:
    """One point; the job carries the scenario's tables (a Dask worker elsewhere has no copy of them)."""
    period, loss, delay, threshold, raw = job
    data = copy.deepcopy(raw)
    links: dict[str, Any] = {}
    if loss or delay:
        links = {"1->2": {"loss": loss, "delay": delay}, "2->1": {"delay": delay}}
        data["netem"] = {"links": links, "seed": 1}
    if threshold:
        data["sensing"] = {"threshold": threshold, "heartbeat": 100}
    with tempfile.TemporaryDirectory() as tmp:
        r, _ = execute(run_options(engine="inprocess", quiet=True), parse(data, "study"), Path(tmp))
    c = r.checks or {}
    return {"period": period, "loss": loss, "delay": delay, "threshold": threshold, "bound": c.get("ultimate_bound"),
            "rms": c.get("rms_error"), "sensing": r.messages_per_agent()["1"], "actuation": r.messages_per_agent()["2"],
            "complete": r.complete, "error": r.error}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="--executor local: parallel runs")
    ap.add_argument("--executor", default="local", help="local (a process pool) or dask://HOST:PORT (docs/studies.md)")
    args = ap.parse_args()
    raws = {}
    for period in (1, 3):
        with open(ROOT / "scenarios" / f"arm_switch_{period}s.toml", "rb") as fh:
            raws[period] = tomllib.load(fh)
    points = [(p, loss, 0, 0.0) for p in (1, 3) for loss in LOSS]
    points += [(p, 0.0, d, 0.0) for p in (1, 3) for d in DELAY_MS if d]
    points += [(p, 0.0, 0, th) for p in (1, 3) for th in THRESHOLDS if th]
    jobs = [(*point, raws[point[0]]) for point in points]
    rows = ordered_map(executor_named(args.executor, args.jobs), one, jobs)

    def fmt(v: float | None) -> str:
        return "-" if v is None else f"{v:.4g}"

    print("arm_switch_1s / arm_switch_3s, 20 s, in-process; error after t = 10 s\n")
    print("| switching | sensing loss | delay ms | max abs e (rad) | RMS e (rad) | q messages | tau messages |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if r["threshold"]:
            continue
        tail = "" if r["complete"] else f" (stopped: {r['error']})"
        print(f"| {r['period']} s | {100 * r['loss']:g}% | {r['delay']} | {fmt(r['bound'])}{tail} | {fmt(r['rms'])} | {r['sensing']} | {r['actuation']} |")
    print("\n| switching | sensor threshold rad | q messages | tau messages | max abs e (rad) | RMS e (rad) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        if r["threshold"] or (r["loss"] == 0 and r["delay"] == 0):
            print(f"| {r['period']} s | {r['threshold']:g} | {r['sensing']} | {r['actuation']} | {fmt(r['bound'])} | {fmt(r['rms'])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
