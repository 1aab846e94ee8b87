"""Where the time of one sample goes: the phases of a quiet sample of a distributed run, measured.

    .venv/bin/python bench/sample_phases.py [--followers 4] [--duration 4] [--runs 3]

Runs `etswarm run` on a generated ring (virtual clock, direct data path, every agent in one host) with
ETSWARM_TIMING set, so that the plant and the host record when each sensing and actuation message was
put and when it arrived and was taken (perf_counter, CLOCK_MONOTONIC: one clock for every process of
this machine). A quiet sample (no broadcast, no netem round) is the chain

    plant puts sense(k) -> host takes it -> host puts actuate(k) -> plant takes it -> plant puts sense(k+1)

and this prints the median of each link of it over the quiet samples of each run, next to the floors
of bench/distributed_engine.py measured in the same run: the Zenoh round trip and the in-process compute of
one sample (the same objects, back to back and after 300 us idle).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from distributed_engine import IDLE_S, ROOT, compute_floor, round_trip  # noqa: E402

PHASES = [
    ("plant: encode + put sensing", "sense_put"),
    ("sensing on the wire: put returned -> decoded in the host's callback", "sense_wire"),
    ("host: callback -> taken by the main loop", "sense_queue"),
    ("host: steps 2-4 and u_i of its agents", "host_work"),
    ("host: encode + put actuation", "act_put"),
    ("actuation on the wire: put returned -> decoded in the plant's callback", "act_wire"),
    ("plant: callback -> taken by the main loop", "act_queue"),
    ("plant: integration and next sensing", "plant_work"),
]


def phases(timing: Path, host: str) -> tuple[list[dict[str, float]], int, int]:
    """The links of every quiet sample; how many samples had a netem round; how many samples."""
    plant = json.loads((timing / "plant-plant.json").read_text())
    agent = json.loads((timing / f"agent-{host}.json").read_text())
    sense_put = {n: (a, b) for kind, n, a, b in plant["put"] if kind == "sense"}
    rounds = {n for kind, n, _a, _b in plant["put"] if kind == "round"}
    act_take: dict[int, list[tuple[float, float]]] = {}
    for topic, n, _final, arrived, taken in plant["take"]:
        if topic == "actuate":
            act_take.setdefault(n, []).append((arrived, taken))
    sense_take = {n: (arrived, taken) for topic, n, _f, arrived, taken in agent["take"] if topic == "sense"}
    act_put: dict[int, tuple[float, float]] = {}
    for kind, n, a, b in agent["put"]:
        if kind == "actuate":
            act_put.setdefault(n, (a, b))  # the provisional input
    rows = []
    samples = len(act_take)
    for n in range(1, samples - 1):
        if n in rounds or len(act_take.get(n, [])) != 1 or n + 1 not in sense_put or n not in sense_take:
            continue
        (s0, s1), (h_arr, h_take), (a0, a1), (p_arr, p_take) = sense_put[n], sense_take[n], act_put[n], act_take[n][0]
        rows.append({"sense_put": s1 - s0, "sense_wire": h_arr - s1, "sense_queue": h_take - h_arr, "host_work": a0 - h_take,
                     "act_put": a1 - a0, "act_wire": p_arr - a1, "act_queue": p_take - p_arr,
                     "plant_work": sense_put[n + 1][0] - p_take, "total": sense_put[n + 1][0] - s0})
    return rows, len(rounds & set(range(samples))), samples


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--followers", type=int, default=4)
    p.add_argument("--duration", type=float, default=4.0)
    p.add_argument("--runs", type=int, default=3)
    args = p.parse_args(argv)
    rtt = round_trip("direct")
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        scenario = tmpdir / "ring.toml"
        subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "generate", "--followers", str(args.followers), "--graph", "ring",
                        "--duration", str(args.duration), "--out", str(scenario)], check=True, capture_output=True, cwd=ROOT)
        compute = {idle: compute_floor(scenario, idle) for idle in (0.0, IDLE_S)}
        for r in range(args.runs):
            timing = tmpdir / f"timing-{r}"
            timing.mkdir()
            out = tmpdir / f"out-{r}"
            cmd = [sys.executable, "-m", "etswarm.orchestrator", "run", str(scenario), "--out", str(out), "--quiet",
                   "--agents-per-process", str(args.followers), "--data-path", "direct"]
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "ETSWARM_TIMING": str(timing)})
            if proc.returncode != 0:
                raise SystemExit(f"benchmark run failed: {' '.join(cmd)}\n{proc.stderr}")
            res = json.loads((out / "results.json").read_text())
            rows, rounds, samples = phases(timing, "h0")
            runs.append((rows, rounds, samples, (res["wall_time_s"] - res["startup_s"]) / res["samples"]))
    us = 1e6
    print(f"ring of {args.followers} followers, {args.duration:g} s, all agents in one host, direct path, {args.runs} runs")
    print(f"floors: Zenoh round trip (direct) {rtt * us:.0f} us; compute of one sample in the in-process engine "
          f"{compute[0.0] * us:.0f} us back to back, {compute[IDLE_S] * us:.0f} us after {IDLE_S * us:.0f} us idle\n")
    print("| link of a quiet sample (median, us) | " + " | ".join(f"run {r + 1}" for r in range(len(runs))) + " |")
    print("|---|" + "---|" * len(runs))
    for label, key in [*PHASES, ("**quiet sample, total**", "total")]:
        print(f"| {label} | " + " | ".join(f"{statistics.median(row[key] for row in rows) * us:.0f}" for rows, *_ in runs) + " |")
    print("| quiet sample, in direct round trips | " + " | ".join(f"{statistics.median(row['total'] for row in rows) / rtt:.1f}" for rows, *_ in runs) + " |")
    print("| every sample, mean (loop time / samples) | " + " | ".join(f"{mean * us:.0f}" for *_, mean in runs) + " |")
    counts = [f"{len(rows)} / {rounds} / {samples}" for rows, rounds, samples, _ in runs]
    print("| quiet samples / samples with a netem round / all | " + " | ".join(counts) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
