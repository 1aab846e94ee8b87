"""The orchestrator's memory over a distributed run: does it grow with the broadcasts beyond what the
results need?

    .venv/bin/python bench/memory.py [--followers 128] [--duration 8] [--per-process 16]

Generates a ring of N followers (etswarm generate), runs it with `etswarm run` (distributed, virtual
clock, direct path) and samples the orchestrator's resident set (/proc/<pid>/status VmRSS) every
0.2 s. Prints the RSS when every process is alive, at 3/4 of the run, at its end (while the files
are written), the peak, and the growth per sample while the run goes, next to what the results need.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ETSWARM = [sys.executable, "-m", "etswarm.orchestrator"]


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--followers", type=int, default=128)
    p.add_argument("--duration", type=float, default=8.0)
    p.add_argument("--per-process", type=int, default=16)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "ring.toml"
        subprocess.run([*ETSWARM, "generate", "--followers", str(args.followers), "--duration", str(args.duration), "--c", "0.05",
                        "--out", str(scenario)], check=True, capture_output=True, cwd=ROOT)
        out = Path(tmp) / "out"
        proc = subprocess.Popen([*ETSWARM, "run", str(scenario), "--out", str(out), "--quiet",
                                 "--agents-per-process", str(args.per_process)], cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        samples: list[tuple[float, float]] = []
        start = time.monotonic()
        while proc.poll() is None:
            mb = rss_mb(proc.pid)
            if mb is not None:
                samples.append((time.monotonic() - start, mb))
            time.sleep(0.2)
        err = proc.stderr.read() if proc.stderr else ""
        if proc.returncode != 0:
            print(err, file=sys.stderr)
            return 1
        res = json.loads((out / "results.json").read_text())
    broadcasts = res["messages"]["broadcasts"]
    startup = res.get("startup_s") or 0.0
    running = [mb for t, mb in samples if t >= startup]
    at_go, at_end, peak = running[0], running[-1], max(mb for _, mb in samples)
    three_quarters = running[3 * (len(running) - 1) // 4]
    per_sample = (three_quarters - at_go) * 1024 * 1024 / (0.75 * res["samples"])
    print("| followers | samples | broadcasts | RSS at go | at 3/4 of the run | at the end (writing the files) | peak | growth per sample while running |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {args.followers} | {res['samples']} | {broadcasts} | {at_go:.0f} MB | {three_quarters:.0f} MB | {at_end:.0f} MB | "
          f"{peak:.0f} MB | {per_sample:.0f} B |")
    quarters = [running[q * (len(running) - 1) // 4] for q in range(5)]
    print(f"RSS at 0, 1/4, 1/2, 3/4 and the end of the run: {', '.join(f'{mb:.0f}' for mb in quarters)} MB; "
          f"run wall time {res['wall_time_s']:.1f} s")
    print("(what the results need while running: one trace row a recorded sample, 8 B x (followers + agents x state size), "
          "and 13 B a broadcast for events.csv)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
