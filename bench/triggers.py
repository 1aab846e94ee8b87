"""Trigger rules compared at equal control performance: how many messages does each need?

    .venv/bin/python bench/triggers.py [--duration 20] [--iterations 10]

For consensus_fixed (chapter 4, in-process engine) the reference is the dissertation's estimate rule
with the scenario's given c. Equal performance is, with 2% slack, an integrated error no larger than
the reference's (IAE = the integral over the run of the sum of the followers' errors, from trace.csv:
the transient, which the gains dominate) and a mean error over the last quarter of the run no larger
than the reference's (the accuracy the trigger leaves; the error at one instant is no measure: with
these gains it oscillates, and continuous broadcast ends higher than the reference at t = 20 s). Every other rule has one tuned parameter (the others fixed,
below); a geometric bisection finds the loosest value whose run performs as well, and the table gives
its broadcasts. The tuned parameter, the fixed ones and the search range are in RULES below; the
bisection assumes a looser parameter never lowers the IAE (checked on the grid it visits: a violation
is printed).
"""
from __future__ import annotations

import argparse
import copy
import csv
import math
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from etswarm.contracts.scenario import parse  # noqa: E402
from etswarm.orchestrator.commands.run import execute, run_options  # noqa: E402

# rule -> (tuned key, fixed keys, search range of the tuned key)
RULES: dict[str, tuple[str, dict[str, Any], tuple[float, float]]] = {
    "zoh": ("c", {}, (1e-4, 1.0)),
    "time_decay": ("c0", {"c1": 1.0, "alpha": 0.5}, (1e-5, 1.0)),
    "mixed": ("c0", {"c": 0.02}, (1e-5, 1.0)),
    "periodic_event": ("c", {"h": 10}, (1e-4, 1.0)),
    "dynamic": ("theta", {"sigma": 0.5, "beta": 1.0, "eta0": 0.5}, (1e-3, 1e3)),
    "periodic": ("period", {}, (1, 2000)),
}


def run(raw: dict[str, Any], trigger: dict[str, Any], out: Path) -> tuple[Any, float, float]:
    """The run's Results, its IAE (trapezoid over trace.csv's recorded samples) and its mean summed
    error over the last quarter of the run."""
    data = copy.deepcopy(raw)
    data["trigger"] = trigger
    results, _ = execute(run_options(engine="inprocess", quiet=True), parse(data, "bench"), out)
    with open(out / "trace.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    total = np.array([sum(float(v) for k, v in r.items() if k.startswith("error_")) for r in rows])
    tail = t >= 0.75 * t[-1]
    return results, float(np.trapezoid(total, t)), float(total[tail].mean())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--iterations", type=int, default=10)
    args = p.parse_args()
    with open(ROOT / "scenarios" / "consensus_fixed.toml", "rb") as fh:
        raw = tomllib.load(fh)
    raw["duration"] = args.duration
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        ref, target, late = run(raw, raw["trigger"], out / "ref")
        print(f"consensus_fixed, {args.duration:g} s, in-process; reference: rule estimate (given c), "
              f"IAE {target:.4g}, late error {late:.4g}, with {ref.total_messages()} broadcasts\n")
        print("| rule | tuned | value | IAE | late error | broadcasts | vs the estimate rule |")
        print("|---|---|---|---|---|---|---|")
        print(f"| estimate | c | given (4.4.1) | {target:.4g} | {late:.4g} | {ref.total_messages()} | 1.00x |")
        for rule, (key, fixed, (low, high)) in RULES.items():
            best, seen, lo, hi = None, [], low, high
            for _ in range(args.iterations):
                mid = math.sqrt(lo * hi)
                value: float | int = max(1, round(mid)) if key == "period" else mid
                res, iae, tail = run(raw, {"rule": rule, key: value, **fixed}, out / rule)
                fast = iae <= 1.02 * target and tail <= 1.02 * late
                seen.append((value, fast))
                if fast:
                    best, lo = (value, res, iae, tail), mid
                else:
                    hi = mid
            bad = [v for v, f in seen if f and any(w < v and not g for w, g in seen)]
            if bad:
                print(f"  ({rule}: not monotone on the visited grid at {bad[:3]})", file=sys.stderr)
            if best is None:
                print(f"| {rule} | {key} | none in {low:g}..{high:g} | - | - | - | - |")
                continue
            value, res, iae, tail = best
            shown = f"{value}" if key == "period" else f"{value:.3g}"
            print(f"| {rule} | {key} | {shown} | {iae:.4g} | {tail:.4g} | {res.total_messages()} | "
                  f"{res.total_messages() / ref.total_messages():.2f}x |")
        cont, iae, tail = run(raw, {"rule": "continuous"}, out / "continuous")
        print(f"| continuous | - | - | {iae:.4g} | {tail:.4g} | {cont.total_messages()} | "
              f"{cont.total_messages() / ref.total_messages():.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
