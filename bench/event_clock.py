"""Benchmark of the event clock against the lock-step clock, side by side in one run (distributed
engine, direct data path, this machine).

    .venv/bin/python bench/event_clock.py [--quick] [--repeat 3]

1. consensus_fixed, 20 s, one process per agent: run time (wall time less start-up, which is reported
   apart), median of --repeat runs of each clock, interleaved; trace.csv and events.csv compared.
2. Generated rings with a given c = 0.02 (the certified c broadcasts at every sample, where no clock
   can skip anything), 16 agents per process: N = 16 and 64 for 2 s and N = 256 for 1 s on both clocks,
   N = 1024 (64 per process) for 0.5 s on the event clock. A ring needs broadcasts at about a quarter
   of its follower-samples to converge, so nearly every sample is a round: the case against the event clock.
3. consensus_fixed with its thresholds scaled by 0.25 .. 4 on the event clock: cost against the
   broadcast rate.
4. Chapter 2's arm (arm_switch_1s, 20 s, one process per agent), its sensor at every sample and
   event-triggered (threshold 0.005 rad), both clocks interleaved.
5. Chapter 3's formation (formation_stopgo, 100 s; 10 s with --quick), 3 agents per process: as shipped
   (publish at every sample) on the lock-step clock, and with publish = "moved" (threshold 0.05,
   heartbeat 250) on the event clock, whose files are compared with an in-process lock-step run of it.
`--cases arm` (or fixed, rings, rate, formation) runs only those and keeps the other cases of bench/event_clock.json.
For every run: Zenoh messages of the run (every put of every process: inter-agent and plumbing) per
inter-agent broadcast. Writes bench/event_clock.json, docs/img/event_clock.png and prints markdown tables.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from etswarm.contracts.toml_writer import dumps  # noqa: E402

FIXED = ROOT / "scenarios" / "consensus_fixed.toml"
ARM = ROOT / "scenarios" / "arm_switch_1s.toml"
FORMATION = ROOT / "scenarios" / "formation_stopgo.toml"
CASES = ("fixed", "rings", "rate", "arm", "formation")
MOVED = {"publish": "moved", "threshold": 0.05, "heartbeat": 250}  # docs/formation.md's event-triggered publication


def run(path: Path, out: Path, clock: str, per_process: int) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--clock", clock, "--agents-per-process", str(per_process),
           "--out", str(out), "--quiet", "--allow-long"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    results = json.loads((out / "results.json").read_text())
    if proc.returncode != 0 or not results["complete"]:
        raise SystemExit(f"{path.name} on the {clock} clock failed: {results.get('error') or proc.stderr[-400:]}")
    wall, startup = results["wall_time_s"], results.get("startup_s") or 0.0
    broadcasts = results["messages"]["broadcasts"]
    puts = results["puts"]  # every put of every process, inter-agent and plumbing
    return {"clock": clock, "run_s": round(wall - startup, 3), "startup_s": startup, "wall_s": wall, "broadcasts": broadcasts,
            "samples": results["samples"], "rounds": results.get("netem_rounds"), "messages_per_broadcast": round(puts / broadcasts, 2),
            "cpu_s": round(sum(p["cpu_s"] or 0 for p in results["processes"]), 2),
            "follower_samples": results["samples"] * len(results["broadcasts"])}


def same_files(a: Path, b: Path) -> bool:
    return all((a / f).read_bytes() == (b / f).read_bytes() for f in ("trace.csv", "trace.npz", "events.csv") if a.joinpath(f).exists())


def median_of(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out = dict(rows[0])
    for key in ("run_s", "startup_s", "wall_s", "cpu_s"):
        out[key] = round(statistics.median(r[key] for r in rows), 3)
    out["runs"] = [r["run_s"] for r in rows]
    return out


def ring(tmp: Path, n: int, duration: float, c: float = 0.02) -> Path:
    path = tmp / f"ring{n}_{duration:g}.toml"
    subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "generate", "--followers", str(n), "--graph", "ring", "--duration",
                    str(duration), "--c", str(c), "--out", str(path), "--force"], check=True, capture_output=True, cwd=ROOT)
    return path


def scaled(tmp: Path, factor: float) -> Path:
    with open(FIXED, "rb") as fh:
        data = tomllib.load(fh)
    for body in data["trigger"]["agents"].values():
        body["c"] = body["c"] * factor
    path = tmp / f"fixed_x{factor:g}.toml"
    path.write_text(dumps(data))
    return path


def sensor(tmp: Path, threshold: float) -> Path:
    with open(ARM, "rb") as fh:
        data = tomllib.load(fh)
    data["sensing"] = {"threshold": threshold}
    path = tmp / f"arm_{threshold:g}.toml"
    path.write_text(dumps(data))
    return path


def formation(tmp: Path, seconds: float, sensing: dict[str, Any] | None) -> Path:
    with open(FORMATION, "rb") as fh:
        data = tomllib.load(fh)
    data["duration"] = seconds
    if sensing:
        data["sensing"] = sensing
    path = tmp / f"formation_{seconds:g}{'_moved' if sensing else ''}.toml"
    path.write_text(dumps(data))
    return path


def interleaved(path: Path, tmp: Path, tag: str, repeat: int, per_process: int) -> tuple[dict[str, Any], dict[str, Any], bool]:
    """Both clocks, alternated `repeat` times: their medians and whether every pair gave the same files."""
    rows: dict[str, list[dict[str, Any]]] = {"virtual": [], "event": []}
    for k in range(repeat):
        for clock in ("virtual", "event"):
            rows[clock].append(run(path, tmp / f"{tag}-{clock}-{k}", clock, per_process))
    identical = all(same_files(tmp / f"{tag}-virtual-{k}", tmp / f"{tag}-event-{k}") for k in range(repeat))
    return median_of(rows["virtual"]), median_of(rows["event"]), identical


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one run each, rings to N = 64, no 20 s ring, no N = 1024")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cases", default=",".join(CASES), help=f"which of {', '.join(CASES)} to run (comma-separated; default all)")
    args = parser.parse_args()
    chosen = [c for c in args.cases.split(",") if c]
    if not chosen or set(chosen) - set(CASES):
        parser.error(f"--cases {args.cases!r}: expected a comma-separated subset of {', '.join(CASES)}")
    repeat = 1 if args.quick else args.repeat
    out: dict[str, Any] = {"machine": f"{platform.system()} {platform.machine()}, Python {platform.python_version()}", "cases": []}
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        if "fixed" in chosen:  # 1. consensus_fixed, both clocks, interleaved
            lock, event, identical = interleaved(FIXED, tmp, "fixed", repeat, 1)
            out["cases"].append({"case": "consensus_fixed 20 s, 1 agent per process", "group": "fixed", "lock": lock, "event": event,
                                 "identical": identical, "speedup": round(lock["run_s"] / event["run_s"], 2)})
        for n, seconds in () if "rings" not in chosen else ((16, 2.0), (64, 2.0)) if args.quick else ((16, 2.0), (64, 2.0), (256, 1.0)):
            path = ring(tmp, n, seconds)
            lock = run(path, tmp / f"ring{n}-virtual", "virtual", 16)
            event = run(path, tmp / f"ring{n}-event", "event", 16)
            out["cases"].append({"case": f"ring N = {n}, {seconds:g} s, 16 per process", "group": "rings", "n": n, "lock": lock, "event": event,
                                 "identical": same_files(tmp / f"ring{n}-virtual", tmp / f"ring{n}-event"),
                                 "speedup": round(lock["run_s"] / event["run_s"], 2)})
        if "rings" in chosen and not args.quick:
            event = run(ring(tmp, 1024, 0.5), tmp / "ring1024-event", "event", 64)
            out["cases"].append({"case": "ring N = 1024, 0.5 s, 64 per process (event clock only)", "group": "rings", "n": 1024,
                                 "event": event})
        for factor in (0.25, 0.5, 1.0, 2.0, 4.0) if "rate" in chosen else ():  # 3. broadcast rate
            event = run(scaled(tmp, factor), tmp / f"rate-{factor}", "event", 1)
            out["cases"].append({"case": f"consensus_fixed 20 s, c x {factor:g}", "group": "rate", "factor": factor, "event": event})
        for threshold in (0.0, 0.005) if "arm" in chosen else ():  # 4. the arm
            lock, event, identical = interleaved(sensor(tmp, threshold), tmp, f"arm{threshold:g}", repeat, 1)
            what = "sensor at every sample" if threshold == 0 else f"event-triggered sensor, threshold {threshold:g} rad"
            out["cases"].append({"case": f"arm_switch_1s 20 s, {what}, 1 agent per process", "group": "arm", "threshold": threshold,
                                 "lock": lock, "event": event, "identical": identical, "speedup": round(lock["run_s"] / event["run_s"], 2)})
        if "formation" in chosen:  # 5. the formation: the shipped scenario on the lock-step clock, its moved variant on the event clock
            seconds = 10.0 if args.quick else 100.0
            lock = run(formation(tmp, seconds, None), tmp / "formation-virtual", "virtual", 3)
            moved = formation(tmp, seconds, MOVED)
            event = run(moved, tmp / "formation-event", "event", 3)
            reference = subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "run", str(moved), "--engine", "inprocess", "--out",
                                        str(tmp / "formation-moved-inprocess"), "--quiet", "--allow-long"], capture_output=True, cwd=ROOT)
            out["cases"].append({"case": f"formation_stopgo {seconds:g} s, 3 per process: as shipped (lock-step), publish = moved (event)",
                                 "group": "formation", "lock": lock, "event": event,
                                 "identical": reference.returncode == 0 and same_files(tmp / "formation-moved-inprocess", tmp / "formation-event")})
    path = ROOT / "bench" / "event_clock.json"
    if set(chosen) != set(CASES) and path.exists():  # keep the cases not run this time
        kept = [c for c in json.loads(path.read_text())["cases"] if c.get("group", _group(c)) not in chosen]
        out["cases"] = sorted(kept + out["cases"], key=lambda c: CASES.index(c.get("group", _group(c))))
        out["machine"] += f" (this run: {', '.join(chosen)})"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print_tables(out)
    plot(out, ROOT / "docs" / "img" / "event_clock.png")
    return 0


def _group(case: dict[str, Any]) -> str:
    """The group of a case written before cases had one."""
    name = case["case"]
    return ("rings" if name.startswith("ring") else "rate" if "factor" in case else "arm" if name.startswith("arm")
            else "formation" if name.startswith("formation") else "fixed")


def print_tables(out: dict[str, Any]) -> None:
    print(f"machine: {out['machine']}")
    print("| case | clock | run time s (median) | start-up s | samples | broadcasts | rounds | Zenoh messages per broadcast | CPU s | speed-up |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for c in out["cases"]:
        for side in ("lock", "event"):
            r = c.get(side)
            if r is None:
                continue
            speed = f"{c['speedup']:g}x" if side == "event" and "speedup" in c else ""
            same = " (trace, events identical)" if side == "event" and c.get("identical") else ""
            print(f"| {c['case']}{same} | {r['clock']} | {r['run_s']:g} | {r['startup_s']:g} | {r['samples']} | {r['broadcasts']} | "
                  f"{r['rounds']} | {r['messages_per_broadcast']:g} | {r['cpu_s']:g} | {speed} |")


def plot(out: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    rings = [c for c in out["cases"] if c["case"].startswith("ring")]
    for side, label in (("lock", "lock-step clock"), ("event", "event clock")):
        pts = sorted((c["n"], c[side]["run_s"] / c[side]["samples"] * 1e3) for c in rings if side in c)
        a.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=label)
    a.set_xlabel("followers N (ring, c = 0.02, 16 per process; 64 at N = 1024)")
    a.set_ylabel("run time per sample, ms")
    a.grid(True, which="both", alpha=0.3)
    a.legend()
    rate = sorted((c["event"]["broadcasts"] / c["event"]["follower_samples"] * 100, c["event"]["run_s"])
                  for c in out["cases"] if "factor" in c)
    b.plot([p[0] for p in rate], [p[1] for p in rate], "o-", label="event clock")
    lock = next(c["lock"] for c in out["cases"] if c["case"].startswith("consensus_fixed 20 s, 1"))
    b.axhline(lock["run_s"], color="C0", ls="--", label="lock-step clock (c x 1)")
    b.set_xlabel("broadcasts, % of follower-samples (consensus_fixed, c x 0.25 .. 4)")
    b.set_ylabel("run time of 20 s, s")
    b.grid(True, alpha=0.3)
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
