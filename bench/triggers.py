"""Trigger rules of the literature against the dissertation's, on every scenario they apply to: a grid
of each rule's parameter, the Pareto front of messages against error, and the messages each rule needs
at the error of continuous broadcast.

    .venv/bin/python bench/triggers.py [--jobs 2] [--points 7] [--plots docs/img] [--distributed]

Scenarios: consensus_fixed, consensus_switching, containment (linear agents, chapters 4-5, 20 s) and
the single-integrator examples dfj_4agents and random10 (examples/dfj, 10 s). Per run, from trace.csv
and results.json (in-process engine):
- messages: every inter-agent broadcast (trigger, switch, heartbeat); the state samples that dfj and
  meng_chen exchange for their tests are counted apart (the tables' last column), not in messages;
- final error: the mean over the last 10% of the run of the sum of the followers' errors (the error at
  one instant says little where it oscillates, as consensus_fixed's does);
- deviation: the RMS over the run of ||x(t) - x_cont(t)||, the distance of the followers' states from
  the run with the same gains and continuous broadcast, over the RMS of the latter's summed error: the
  trigger's own effect, apart from what the gains do;
- time to 10% (from results.json) and the minimum inter-event interval.
A rule "matches" continuous broadcast when its final error is within 10% of continuous broadcast's;
the tables give, per rule, the fewest messages among its matching grid points, relative to continuous
broadcast, and the same at a deviation of at most 5%. With --distributed (after a grid run) every
point of the first tables is run in both engines, distributed over Zenoh with 4 agents a process, and
the broadcasts per agent and events.csv compared. With --plots DIR a
log-log Pareto plot per scenario is written there (DIR/pareto_<scenario>.png).
"""
from __future__ import annotations

import argparse
import copy
import csv
import json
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
from etswarm.orchestrator.engines.execute import execute, run_options  # noqa: E402
from etswarm.orchestrator.studies.executor import executor_named, ordered_map  # noqa: E402

LINEAR = {"consensus_fixed": ROOT / "scenarios" / "consensus_fixed.toml", "consensus_switching": ROOT / "scenarios" / "consensus_switching.toml",
          "containment": ROOT / "scenarios" / "containment.toml"}
SINGLE = {"dfj_4agents": ROOT / "examples" / "dfj" / "dfj_4agents.toml", "random10": ROOT / "examples" / "dfj" / "random10.toml"}
# the directed papers' examples (model directed_consensus), for the Zeno check at the papers' own parameters
DIRECTED = {"yang2016": ROOT / "examples" / "yang2016" / "example.toml", "li2021": ROOT / "examples" / "li2021" / "example51.toml",
            "hu2020": ROOT / "examples" / "hu2020" / "example.toml"}
DIRECTED_ZENO = {"yang2016": ("yang",), "li2021": ("li_dynamic", "li_static"), "hu2020": ("hu_dynamic", "hu_static", "hu_algorithm1", "hu_algorithm1_static")}
# rule -> (the swept key, the fixed keys, the grid's range, log spaced); continuous is the reference
GRID: dict[str, tuple[str, dict[str, Any], tuple[float, float]]] = {
    "estimate": ("c", {}, (1e-3, 1.0)),
    "zoh": ("c", {}, (1e-3, 1.0)),
    "time_decay": ("c0", {"c1": 0.1, "alpha": 0.5}, (1e-4, 1.0)),
    "mixed": ("c0", {"c": 0.02}, (1e-4, 1.0)),
    "periodic_event_held": ("c", {"period": 10}, (1e-3, 1.0)),
    "dynamic": ("sigma", {"theta": 1.0, "beta": 1.0, "eta0": 0.01}, (1e-6, 0.5)),
    "periodic": ("period", {}, (2, 500)),
}
SINGLE_GRID: dict[str, tuple[str, dict[str, Any], tuple[float, float]]] = {
    "dfj": ("sigma", {}, (0.05, 0.95)),  # the paper's: z_i of the neighbours' state samples, exchanged every sample
    "meng_chen": ("sigma", {"h": 0.01}, (1e-3, 0.5)),  # state samples every h = 10 samples
    "dfj_self_triggered": ("sigma", {}, (0.05, 0.95)),  # the paper's Def. 6: the neighbours' inputs, at each event of theirs
    "dfj_held": ("sigma", {}, (0.05, 0.95)),
    "self_triggered_held": ("sigma", {}, (0.05, 0.95)),
    **{k: v for k, v in GRID.items() if k != "zoh"},  # A = 0: zoh is the estimate rule there
}


def load(path: Path) -> dict[str, Any]:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def one(job: tuple[str, str, dict[str, Any], str | None, float | None, dict[str, Any]]) -> dict[str, Any]:
    """One grid point; the job carries the scenario's tables (a Dask worker elsewhere has no copy of them)."""
    name, rule, trigger, key, value, scenario = job
    data = copy.deepcopy(scenario)
    if key is not None or rule != "estimate":  # else the scenario's own trigger (the dissertation's given c)
        data["trigger"] = trigger_table(scenario, rule, trigger)
    with tempfile.TemporaryDirectory() as tmp:
        r, _ = execute(run_options(engine="inprocess", quiet=True), parse(data, name), Path(tmp))
        with open(Path(tmp) / "trace.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    followers = list(r.broadcasts)
    t = np.array([float(x["t"]) for x in rows])
    errors = np.array([sum(float(x[f"error_{i}"]) for i in followers) for x in rows])
    states = np.array([[float(v) for k, v in x.items() if k.startswith("x_") and k.split("_")[1] in followers] for x in rows])
    tail = t >= 0.9 * t[-1]
    low = [v for v in r.min_interval_s.values() if v is not None]
    return {"scenario": name, "rule": rule, "key": key, "value": value, "messages": r.total_messages(),
            "state_samples": r.total_state_samples(), "input_samples": r.total_input_samples(),
            "continuous": r.continuous_broadcasts * len(followers), "final_error": float(errors[tail].mean()),
            "t10": r.time_to_10pct_s, "min_interval_s": min(low) if low else None, "states": states.tolist(),
            "errors": errors.tolist(), "broadcasts": r.broadcasts, "complete": r.complete}


def grid(lo: float, hi: float, points: int, integer: bool) -> list[float]:
    values = np.geomspace(lo, hi, points)
    return sorted({int(round(v)) for v in values}) if integer else [float(f"{v:.3g}") for v in values]


def pareto(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The points no other point beats in both messages and final error."""
    front, best = [], math.inf
    for r in sorted(rows, key=lambda r: (r["messages"], r["final_error"])):
        if r["final_error"] < best:
            front.append(r)
            best = r["final_error"]
    return front


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="--executor local: parallel runs")
    ap.add_argument("--executor", default="local", help="local (a process pool) or dask://HOST:PORT (docs/studies.md)")
    ap.add_argument("--points", type=int, default=7)
    ap.add_argument("--plots", type=Path, default=None)
    ap.add_argument("--distributed", action="store_true",
                    help="instead of the grid: run each table point of bench/triggers.json in both engines and compare")
    ap.add_argument("--replot", action="store_true", help="redraw the plots from bench/triggers.json without running")
    ap.add_argument("--zeno", action="store_true",
                    help="instead of the grid: each rule's smallest inter-event interval as dt is halved three times (bench/triggers_zeno.json)")
    ap.add_argument("--scenarios", default=None, help=f"default {','.join([*LINEAR, *SINGLE])} (--zeno: {','.join([*SINGLE, *DIRECTED])})")
    args = ap.parse_args()
    names = args.scenarios.split(",") if args.scenarios else [*LINEAR, *SINGLE, *(DIRECTED if args.zeno else ())]
    if args.distributed:
        return check_distributed(names)
    if args.zeno:
        return zeno([n for n in names if n in SINGLE or n in DIRECTED], executor_named(args.executor, args.jobs))
    if args.replot:
        return replot(names, args.plots or ROOT / "docs" / "img")
    jobs: list[tuple[str, str, dict[str, Any], str | None, float | None, dict[str, Any]]] = []
    for name in names:
        rules = GRID if name in LINEAR else SINGLE_GRID
        scenario = load(LINEAR.get(name) or SINGLE[name])
        jobs.append((name, "continuous", {}, None, None, scenario))
        if name in LINEAR:
            jobs.append((name, "estimate", {}, None, None, scenario))  # the dissertation's given c
        for rule, (key, fixed, (lo, hi)) in rules.items():
            for v in grid(lo, hi, args.points, key == "period"):
                jobs.append((name, rule, {key: v, **fixed}, key, v, scenario))
    executor = executor_named(args.executor, args.jobs)
    print(f"triggers: {len(jobs)} runs on {executor.name}", file=sys.stderr, flush=True)
    done = ordered_map(executor, one, jobs)
    out: dict[str, Any] = {}
    for name in names:
        rows = [d for d in done if d["scenario"] == name]
        cont = next(d for d in rows if d["rule"] == "continuous")
        ref_x, ref_rms = np.array(cont["states"]), math.sqrt(float(np.mean(np.square(cont["errors"]))))
        for d in rows:
            x = np.array(d["states"])
            d["deviation"] = math.sqrt(float(np.mean(np.sum((x - ref_x) ** 2, axis=1)))) / ref_rms if ref_rms > 0 else 0.0
        print(f"\n### {name}\n")
        print(f"continuous broadcast: {cont['messages']} messages, final error {cont['final_error']:.4g}\n")
        print("| rule | at final error within 10% of continuous: messages (share) | parameter | time to 10% s | min interval ms "
              "| at deviation <= 5%: messages (share) | parameter | state / input samples (first column's point) |")
        print("|---|---|---|---|---|---|---|---|")
        for rule in (GRID if name in LINEAR else SINGLE_GRID):
            mine = [d for d in rows if d["rule"] == rule and d["complete"]]
            if rule == "estimate" and name in LINEAR:
                given = next(d for d in mine if d["key"] is None)
                mine = [d for d in mine if d["key"] is not None]
            match = [d for d in mine if d["final_error"] <= 1.1 * cont["final_error"]]
            close = [d for d in mine if d["deviation"] <= 0.05]
            a = min(match, key=lambda d: d["messages"]) if match else None
            b = min(close, key=lambda d: d["messages"]) if close else None

            def cell(d: dict[str, Any] | None, total: int = cont["continuous"]) -> tuple[str, str]:
                if d is None:
                    return "none on the grid", "-"
                return f"{d['messages']} ({100 * d['messages'] / total:.2f}%)", f"{d['key']} = {d['value']:g}"

            ca, pa = cell(a)
            cb, pb = cell(b)
            t10 = "-" if a is None or a["t10"] is None else f"{a['t10']:.3g}"
            mi = "-" if a is None or a["min_interval_s"] is None else f"{1000 * a['min_interval_s']:.3g}"
            samples = "-" if a is None or not (a.get("state_samples") or a.get("input_samples")) else \
                f"{a.get('state_samples', 0)} / {a.get('input_samples', 0)}"
            print(f"| {rule} | {ca} | {pa} | {t10} | {mi} | {cb} | {pb} | {samples} |")
        if name in LINEAR:
            print(f"\n(the dissertation's given c: {given['messages']} messages, final error {given['final_error']:.4g}, "
                  f"deviation {given['deviation']:.3f})")
        out[name] = {"continuous": {k: cont[k] for k in ("messages", "final_error")},
                     "points": [{k: d[k] for k in ("rule", "key", "value", "messages", "state_samples", "input_samples", "final_error", "deviation", "t10",
                                                   "min_interval_s")}
                                for d in rows],
                     "pareto": {rule: [(d["messages"], d["final_error"]) for d in pareto([d for d in rows if d["rule"] == rule])]
                                for rule in {d["rule"] for d in rows}}}
        if args.plots:
            plot(name, rows, cont, args.plots)
    store = ROOT / "bench" / "triggers.json"  # a run of some scenarios keeps the others' stored tables
    kept = json.loads(store.read_text()) if store.exists() else {}
    store.write_text(json.dumps({**kept, **out}, indent=1) + "\n")
    return 0


def plot(name: str, rows: list[dict[str, Any]], cont: dict[str, Any], folder: Path) -> None:
    """Log-log messages against final error, one Pareto front per rule; errors beyond 100x continuous
    broadcast's (runs that diverged) are drawn at the top edge as triangles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    top = 100.0 * cont["final_error"]
    fig, ax = plt.subplots(figsize=(8.0, 4.8))
    for k, rule in enumerate(sorted({d["rule"] for d in rows} - {"continuous"})):
        mine = [d for d in rows if d["rule"] == rule and d["messages"] > 0 and d["final_error"] is not None]
        inside = [d for d in mine if d["final_error"] <= top]
        front = pareto(inside)
        colour = f"C{k % 10}"
        ax.loglog([d["messages"] for d in inside], [d["final_error"] for d in inside], ".", color=colour, alpha=0.35)
        ax.loglog([d["messages"] for d in front], [d["final_error"] for d in front], "-o", color=colour, markersize=3,
                  linewidth=1.0, label=rule)
        out = [d for d in mine if d["final_error"] > top]
        if out:
            ax.loglog([d["messages"] for d in out], [top] * len(out), "^", color=colour, markersize=5, alpha=0.6)
    ax.loglog([cont["messages"]], [cont["final_error"]], "k*", markersize=10, label="continuous broadcast")
    ax.axhline(1.1 * cont["final_error"], color="0.5", linestyle=":", linewidth=0.8, label="1.1 x continuous's error")
    ax.set_ylim(top=top * 1.5)
    ax.set(xlabel="inter-agent messages", ylabel="final error (mean of the last 10%)",
           title=f"{name}: messages against error (triangles: error beyond 100x, diverged)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(folder / f"pareto_{name}.png", dpi=100)
    plt.close(fig)


def replot(names: list[str], folder: Path) -> int:
    stored = json.loads((ROOT / "bench" / "triggers.json").read_text())
    for name in names:
        rows = stored[name]["points"]
        cont = next(p for p in rows if p["rule"] == "continuous")
        plot(name, rows, cont, folder)
    return 0


def trigger_table(scenario: dict[str, Any], rule: str, keys: dict[str, Any]) -> dict[str, Any]:
    """[trigger] of one point: the rule and its keys; the DFJ rules keep the scenario's a."""
    table = {"rule": rule, **keys}
    if rule in ("dfj", "dfj_self_triggered", "dfj_held", "self_triggered_held"):
        table["a"] = scenario["trigger"]["a"]
    return table


# one point per rule inside its theorem's conditions where it has one (dfj: Theorem 4; meng_chen: Theorem 8 on
# these graphs, lambda_n <= 6.3; time_decay: c0 = 0, alpha below lambda_2), else a point of the grid above
ZENO_POINTS: dict[str, dict[str, Any]] = {
    "dfj": {"sigma": 0.9}, "dfj_self_triggered": {"sigma": 0.9}, "meng_chen": {"sigma": 0.02, "h": 0.01}, "dfj_held": {"sigma": 0.9},
    "time_decay": {"c0": 0.0, "c1": 0.1, "alpha": 0.1}, "estimate": {"c": 0.25}, "mixed": {"c": 0.02, "c0": 0.004},
    "dynamic": {"sigma": 0.0362, "theta": 1.0, "beta": 1.0, "eta0": 0.01},
}
ZENO_DURATION_S = 5.0


def zeno_one(job: tuple[str, str, float, dict[str, Any]]) -> dict[str, Any]:
    name, rule, dt, scenario = job
    data = copy.deepcopy(scenario)
    data.update(dt=dt, duration=ZENO_DURATION_S)
    data["trigger"] = directed_trigger(scenario, rule) if name in DIRECTED else trigger_table(scenario, rule, ZENO_POINTS[rule])
    with tempfile.TemporaryDirectory() as tmp:
        r, _ = execute(run_options(engine="inprocess", quiet=True), parse(data, name), Path(tmp))
    low = [v for v in r.min_interval_s.values() if v is not None]
    return {"scenario": name, "rule": rule, "dt": dt, "events": sum(r.broadcasts.values()), "state_samples": r.total_state_samples(),
            "input_samples": r.total_input_samples(), "min_interval_s": min(low) if low else None, "min_interval_per_agent_s": r.min_interval_s,
            "final_error_max": max(r.final_error.values()) if r.final_error else None, "complete": r.complete}


def directed_trigger(scenario: dict[str, Any], rule: str) -> dict[str, Any]:
    """The example's own [trigger] (the paper's parameters); li_static: its eps and alpha* of the dynamic rule's."""
    table = copy.deepcopy(scenario["trigger"])
    if rule == "li_static":
        return {"rule": rule, "eps": table["eps"], "alpha_star": table["alpha_star"]}
    return {**table, "rule": rule}


def zeno(names: list[str], executor: Any) -> int:
    """The smallest inter-event interval of each rule at dt, dt/2, dt/4, dt/8 (5 s runs): an interval that
    halves with dt is Zeno behaviour the sampling hides; one that stays is a true minimum."""
    jobs = []
    for name in names:
        scenario = load(DIRECTED.get(name) or SINGLE[name])
        base = float(scenario["dt"])
        for rule in DIRECTED_ZENO.get(name, tuple(ZENO_POINTS)):
            for k in range(4):
                jobs.append((name, rule, base / 2**k, scenario))
    rows = ordered_map(executor, zeno_one, jobs)
    print("| scenario | rule | parameters | dt ms | min interval ms at dt, dt/2, dt/4, dt/8 | events at each dt | state samples at dt "
          "| inputs at each dt |")
    print("|---|---|---|---|---|---|---|---|")
    for name in names:
        for rule in DIRECTED_ZENO.get(name, tuple(ZENO_POINTS)):
            mine = [r for r in rows if r["scenario"] == name and r["rule"] == rule]
            lows = ", ".join("-" if r["min_interval_s"] is None else f"{1000 * r['min_interval_s']:.4g}" for r in mine)
            events = ", ".join(str(r["events"]) for r in mine)
            params = ("the paper's" if name in DIRECTED else
                      ", ".join(f"{k} = {v:g}" for k, v in ZENO_POINTS[rule].items()))
            inputs = ", ".join(str(r.get("input_samples", 0)) for r in mine)
            print(f"| {name} | {rule} | {params} | {1000 * mine[0]['dt']:g} | {lows} | {events} | {mine[0]['state_samples']} | {inputs} |")
    stored = ROOT / "bench" / "triggers_zeno.json"  # the rows of scenarios not run this time are kept
    kept = [r for r in json.loads(stored.read_text()) if r["scenario"] not in names] if stored.exists() else []
    stored.write_text(json.dumps(kept + rows, indent=1) + "\n")
    return 0


def check_distributed(names: list[str]) -> int:
    """Every point of the tables (bench/triggers.json), once in each engine: the same broadcasts per agent?"""
    from etswarm.orchestrator.engines.execute import execute, run_options

    stored = json.loads((ROOT / "bench" / "triggers.json").read_text())
    bad = 0
    for name in names:
        cont = stored[name]["continuous"]
        points = [p for p in stored[name]["points"] if p["key"] is not None]
        chosen = {}
        for p in points:
            if p["final_error"] <= 1.1 * cont["final_error"] and (p["rule"] not in chosen or p["messages"] < chosen[p["rule"]]["messages"]):
                chosen[p["rule"]] = p
        for rule, p in sorted(chosen.items()):
            data = copy.deepcopy(load(LINEAR.get(name) or SINGLE[name]))
            fixed = (GRID if name in LINEAR else SINGLE_GRID)[p["rule"]][1]
            data["trigger"] = trigger_table(data, p["rule"], {p["key"]: p["value"], **fixed})
            counts = {}
            for engine in ("inprocess", "distributed"):
                with tempfile.TemporaryDirectory() as tmp:
                    opts = run_options(engine=engine, quiet=True, **({"agents_per_process": 4} if engine == "distributed" else {}))
                    r, _ = execute(opts, parse(data, name), Path(tmp))
                    counts[engine] = (r.broadcasts, (Path(tmp) / "events.csv").read_bytes())
            same = counts["inprocess"] == counts["distributed"]
            bad += not same
            print(f"| {name} | {rule} {p['key']} = {p['value']:g} | {sum(counts['distributed'][0].values())} | "
                  f"{'same broadcasts and events.csv' if same else 'DIFFERENT'} |", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
