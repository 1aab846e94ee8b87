"""How long a distributed run takes to end after one of its processes dies, hangs or is told to stop.

    .venv/bin/python bench/faults.py [--repeats 3]

For each fault (SIGKILL, SIGTERM and SIGSTOP of an agent host; SIGKILL of the plant and of netem) it
starts `etswarm run` on consensus_fixed (30 s, so that the run is still going), waits until the run's
telemetry passes sample 300, strikes, and measures the time until the orchestrator has exited (every
process reaped). Prints the median and range per fault and the orchestrator's words for it. The
liveliness lease is 3 s (runtime/zenoh_setup.py, --lease): a hung process can only be seen when it runs out.
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.helpers import small, write  # noqa: E402
from tests.test_distributed import _children_by_role  # noqa: E402
from tests.zenoh_helpers import etswarm, free_endpoint, stop, watch  # noqa: E402

FAULTS = [("agent/h1", signal.SIGKILL), ("agent/h1", signal.SIGTERM), ("agent/h2", signal.SIGSTOP),
          ("plant/plant", signal.SIGKILL), ("netem/netem", signal.SIGKILL)]


def one(victim: str, sig: int, tmp: Path) -> tuple[float, str]:
    path = write(tmp, small(30.0))
    endpoint, run_id = free_endpoint(), f"bench-{os.getpid()}-{time.monotonic_ns() % 10**9}"
    proc = etswarm("run", str(path), "--out", str(tmp / "o"), "--quiet", "--listen", endpoint, "--run-id", run_id)
    try:
        with watch(endpoint, run_id, tmp / "o") as w:
            w.wait_sample(300)
            pid = _children_by_role(proc)[victim]
            struck = time.monotonic()
            os.kill(pid, sig)
            _, err = proc.communicate(timeout=60)
            took = time.monotonic() - struck
    finally:
        stop(proc)
    line = next((ln for ln in err.splitlines() if "run failed" in ln), err.strip().splitlines()[-1] if err.strip() else "")
    return took, line.split("run failed: ")[-1][:110]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    print("| fault | median | range | what the run says |")
    print("|---|---|---|---|")
    for victim, sig in FAULTS:
        times, words = [], ""
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                took, words = one(victim, sig, Path(tmp))
                times.append(took)
        print(f"| {signal.Signals(sig).name} {victim} | {statistics.median(times):.2f} s | {min(times):.2f}-{max(times):.2f} s | {words} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
