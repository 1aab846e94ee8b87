"""Benchmark of the distributed engine on the virtual clock, with the Zenoh round trip as the floor.

    .venv/bin/python bench/distributed_engine.py [--quick]

1. The floors: the median round trip of a 64-byte message between two processes over each data path
   the runtime has, with its Zenoh set-up (2000 round trips each): direct (a peer that connects to a
   listening peer, as an agent host to the plant) and hub (two clients through a listening hub).
2. The compute floor: one sample of the N = 4 ring in the in-process engine (the same agent, plant
   and network objects, no messages), back to back and when every sample follows 300 us of idling,
   as a process of the distributed engine does while the others work: what a sample costs before
   any message is sent, and what waking up costs on this machine.
3. Runs of `etswarm run` (distributed, virtual clock) for N = 4, 16, 64 and 256 followers, several
   agents per process for large N, on the direct path (the default), and N = 4 on the hub path too;
   samples per second exclude start-up (time to all liveliness tokens), the wall time includes everything.
Prints one markdown table: samples/s, the cost of one sample in round trips of its own data path, wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import queue
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from etswarm.contracts.scenario import load  # noqa: E402
from etswarm.orchestrator.engines import inprocess  # noqa: E402
from etswarm.orchestrator.engines.collector import Collector  # noqa: E402
from etswarm.orchestrator.outputs.record import Recorder  # noqa: E402
from etswarm.orchestrator.ports import free_endpoint  # noqa: E402
from etswarm.runtime.zenoh_setup import BLOCK, zenoh_config  # noqa: E402

IDLE_S = 300e-6


def echo(endpoint: str, path: str) -> None:
    """Child: answer every ping on bench/ping with the same bytes on bench/pong."""
    conf = zenoh_config("client", connect=[endpoint]) if path == "hub" else zenoh_config("peer", listen=[endpoint])
    with zenoh.open(conf) as session:
        pub = session.declare_publisher("bench/pong", congestion_control=BLOCK)
        done: queue.SimpleQueue[None] = queue.SimpleQueue()
        sub = session.declare_subscriber("bench/ping", lambda s: pub.put(s.payload.to_bytes()) if s.payload.to_bytes() != b"end" else done.put(None))
        token = session.liveliness().declare_token("bench/alive/echo")
        done.get(timeout=600)
        token.undeclare()
        sub.undeclare()


def round_trip(path: str, count: int = 2000) -> float:
    """Median seconds of a round trip: direct, peer -> peer -> peer; hub, client -> hub -> client and back."""
    endpoint = free_endpoint()
    child = subprocess.Popen([sys.executable, __file__, "--echo", endpoint, "--path", path])
    try:
        if path == "hub":
            with zenoh.open(zenoh_config("peer", listen=[endpoint])) as hub:
                ready: queue.SimpleQueue[None] = queue.SimpleQueue()
                alive = hub.liveliness().declare_subscriber("bench/alive/**", lambda s: ready.put(None), history=True)
                ready.get(timeout=60)
                times = ping(zenoh_config("client", connect=[endpoint]), count)
                alive.undeclare()
        else:
            times = ping(zenoh_config("peer", connect=[endpoint]), count)
    finally:
        child.wait(timeout=30)
    return statistics.median(times)


def ping(conf: zenoh.Config, count: int) -> list[float]:
    with zenoh.open(conf) as client:
        got: queue.SimpleQueue[None] = queue.SimpleQueue()
        sub = client.declare_subscriber("bench/pong", lambda s: got.put(None))
        pub = client.declare_publisher("bench/ping", congestion_control=BLOCK)
        while True:  # until the echo's subscription is known
            pub.put(b"x" * 64)
            try:
                got.get(timeout=0.2)
                break
            except queue.Empty:
                continue
        while True:  # drain the pongs of the probes that were answered late
            try:
                got.get(timeout=0.3)
            except queue.Empty:
                break
        times = []
        for _ in range(count):
            t = time.perf_counter()
            pub.put(b"x" * 64)
            got.get(timeout=10)
            times.append(time.perf_counter() - t)
        pub.put(b"end")
        sub.undeclare()
    return times


def compute_floor(scenario: Path, idle_s: float) -> float:
    """Median seconds of one sample's computation in the in-process engine; `idle_s` of sleep before each."""
    s = load(scenario)
    marks: list[float] = []

    def progress(_k: int) -> None:
        marks.append(time.perf_counter())  # this sample's work is done
        if idle_s:
            time.sleep(idle_s)
        marks.append(time.perf_counter())  # the next one starts

    inprocess.run(s, s.model.design(s), Collector(s, Recorder(s), progress))  # progress: at every recorded sample
    return statistics.median(marks[i + 1] - marks[i] for i in range(1, len(marks) - 1, 2)) / s.record_every


def run(scenario: Path, per_process: int, out: Path, path: str) -> dict[str, float]:
    cmd = [sys.executable, "-m", "etswarm.orchestrator", "run", str(scenario), "--out", str(out), "--quiet",
           "--agents-per-process", str(per_process), "--watchdog", "60", "--data-path", path]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark run failed: {' '.join(cmd)}\n{proc.stderr}")
    res = json.loads((out / "results.json").read_text())
    loop = res["wall_time_s"] - res["startup_s"]
    return {"samples": res["samples"], "wall": res["wall_time_s"], "startup": res["startup_s"], "rate": res["samples"] / loop,
            "broadcasts": sum(res["broadcasts"].values()) + sum(res["switch_broadcasts"].values())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--echo", metavar="ENDPOINT", help=argparse.SUPPRESS)
    p.add_argument("--path", default="direct", help=argparse.SUPPRESS)
    p.add_argument("--quick", action="store_true", help="shorter runs (2 s scenarios only)")
    args = p.parse_args(argv)
    if args.echo:
        echo(args.echo, args.path)
        return 0
    rtt = {path: round_trip(path) for path in ("direct", "hub")}
    fixed = ROOT / "scenarios" / "consensus_fixed.toml"
    cases = [("consensus_fixed (20 s)", fixed, 4, 1, "direct"), ("consensus_fixed (20 s)", fixed, 4, 4, "direct"),
             ("consensus_fixed (20 s)", fixed, 4, 4, "hub")]
    if args.quick:
        cases = []
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        for n, per, duration in ((4, 1, 2.0), (4, 4, 2.0), (16, 4, 2.0), (64, 16, 2.0), (256, 64, 1.0)):
            path = tmpdir / f"ring{n}.toml"
            subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "generate", "--followers", str(n), "--graph", "ring",
                            "--duration", str(duration), "--out", str(path), "--force"], check=True, capture_output=True, cwd=ROOT)
            cases.append((f"ring, {duration:g} s", path, n, per, "direct"))
        ring4 = tmpdir / "ring4.toml"
        compute = {idle: compute_floor(ring4, idle) for idle in (0.0, IDLE_S)}
        rows = []
        for label, path, n, per, data_path in cases:
            r = run(path, per, tmpdir / f"out-{n}-{per}-{data_path}", data_path)
            rows.append((label, n, per, data_path, r))
            print(f"  ran {label}: N={n}, K={per}, {data_path}: {r['rate']:.0f} samples/s", file=sys.stderr, flush=True)
    print(f"machine: {platform.platform()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"eclipse-zenoh {zenoh.__version__ if hasattr(zenoh, '__version__') else '?'}")
    print(f"floors: Zenoh round trip of 64 B, median of 2000: direct (peer -> listening peer) {rtt['direct'] * 1e6:.0f} us, "
          f"hub (client -> hub -> client) {rtt['hub'] * 1e6:.0f} us")
    print(f"compute: one sample of the N = 4 ring in the in-process engine (same objects, no messages), median: "
          f"{compute[0.0] * 1e6:.0f} us back to back, {compute[IDLE_S] * 1e6:.0f} us after {IDLE_S * 1e6:.0f} us idle "
          f"({compute[0.0] / rtt['direct']:.1f} and {compute[IDLE_S] / rtt['direct']:.1f} direct round trips)\n")
    print("| scenario | N | agents per process | data path | samples | samples/s | one sample, in round trips of its path | start-up s | wall time s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, n, per, data_path, r in rows:
        print(f"| {label} | {n} | {per} | {data_path} | {r['samples']} | {r['rate']:.0f} | {1 / r['rate'] / rtt[data_path]:.1f} "
              f"| {r['startup']:.1f} | {r['wall']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
