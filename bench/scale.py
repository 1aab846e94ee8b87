"""Scale across machines made of network namespaces: two daemons, the orchestrator (with plant and
netem) on a third "machine", Zenoh routers between them (tests/netns.py; needs root).

    .venv/bin/python bench/scale.py [--quick]

1. A generated ring of 1024 followers (c = 0.02), 64 agents per process (8 processes per daemon), on
   the lock-step (virtual) clock and on the event clock, and with 256 and 512 per process (2 and 1 per
   daemon) on the lock-step clock (--per-process): samples/s (wall time less start-up), packets
   and bytes per sample through each daemon machine's link (the kernel's counters of its veth: every
   Zenoh message between its site router and the hub, both ways), Zenoh puts per sample (every process),
   the largest resident memory of an agent host, of the plant and of netem.
2. Start-up against the number of processes: rings of 100, 200 and 400 followers, one per process, for
   10 samples: start-up (every process up, from the orchestrator's start) and memory per process.
Writes bench/scale.json and prints markdown tables; docs/scaling.md reads these numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.netns import Machines  # noqa: E402


class RunFailed(Exception):
    pass


# refuse a start-up size when the machine's available memory is below this per process (measured: 200
# processes on two daemons took 37 MB each off MemAvailable; their max RSS, shared pages included, 88 MB)
MB_PER_PROCESS = 50


def generate(tmp: Path, n: int, duration: float) -> Path:
    path = tmp / f"ring{n}.toml"
    subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "generate", "--followers", str(n), "--duration", str(duration),
                    "--c", "0.02", "--out", str(path), "--force"], check=True, capture_output=True, cwd=ROOT)
    return path


def available_mb() -> float:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) / 1024
    return float("inf")


class Lab:
    def __init__(self, tmp: Path, slots: int) -> None:
        self.tmp = tmp
        self.machines = Machines(["o", "a", "b"], tag=f"etb{os.getpid() % 100000}")
        self.hub = f"tcp/{self.machines.addr['o']}:17447"
        self.secret = tmp / "lab.key"
        self.secret.write_text(os.urandom(32).hex())
        self.secret.chmod(0o600)
        self.daemons = [self.machines.popen(m, "daemon", "--connect", self.hub, "--secret", str(self.secret), "--name", f"d{m}",
                                            "--slots", str(slots), "--state", str(tmp / f"state-{m}"), log=tmp / f"daemon-{m}.log")
                        for m in ("a", "b")]

    def run(self, scenario: Path, out: Path, *args: str) -> dict[str, Any]:
        before = {m: self.machines.link_counters(m) for m in ("a", "b")}
        proc = self.machines.popen("o", "run", str(scenario), "--daemons", "da,db", "--listen", self.hub, "--secret", str(self.secret),
                                   "--out", str(out), "--quiet", "--watchdog", "120", *(args or ("--join-timeout", "300")))
        idle, lowest = available_mb(), available_mb()
        while True:  # the lowest MemAvailable while the run lasts: what its processes take, shared pages counted once
            try:
                _, err = proc.communicate(timeout=0.5)
                break
            except subprocess.TimeoutExpired:
                lowest = min(lowest, available_mb())
        after = {m: self.machines.link_counters(m) for m in ("a", "b")}
        res = json.loads((out / "results.json").read_text())
        if proc.returncode != 0 or not res["complete"]:
            raise RunFailed(f"{scenario.name} {' '.join(args)}: {(res.get('error') or err[-600:])[:400]}")
        res["link"] = {m: {k: after[m][k] - before[m][k] for k in after[m]} for m in after}
        res["memory_taken_mb"] = round(idle - lowest)
        res["daemon_rss_mb"] = {name: rss_of(d.pid) for name, d in zip(("da", "db"), self.daemons, strict=True)}  # must not grow run by run
        return res

    def close(self) -> None:
        for d in self.daemons:
            d.terminate()
        for d in self.daemons:
            try:
                d.wait(timeout=60)
            except subprocess.TimeoutExpired:
                d.kill()
        self.machines.close()


def rss_of(pid: int) -> float:
    """A live process's resident memory in MB (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return round(int(line.split()[1]) / 1024, 1)
    return float("nan")


def rss(res: dict[str, Any], role: str) -> float:
    values = [p["max_rss_mb"] for p in res["processes"] if p["role"] == role and p.get("max_rss_mb")]
    return round(max(values), 1) if values else float("nan")


def ring_row(res: dict[str, Any], clock: str) -> dict[str, Any]:
    run_s = res["wall_time_s"] - res["startup_s"]
    samples = res["samples"]
    packets = sum(v["tx_packets"] + v["rx_packets"] for v in res["link"].values())
    bytes_ = sum(v["tx_bytes"] + v["rx_bytes"] for v in res["link"].values())
    return {"clock": clock, "followers": len(res["broadcasts"]), "samples": samples, "run_s": round(run_s, 2), "startup_s": res["startup_s"],
            "samples_per_s": round(samples / run_s, 1), "broadcasts": res["messages"]["broadcasts"],
            "puts_per_sample": round(res["puts"] / samples, 1),
            "link_packets_per_sample": round(packets / samples, 1), "link_kb_per_sample": round(bytes_ / samples / 1024, 2),
            "link_per_daemon": res["link"], "rss_mb": {r: rss(res, r) for r in ("agent", "plant", "netem")},
            "processes": len(res["processes"]), "daemon_rss_mb": res["daemon_rss_mb"],
            "cpu_s": {r: round(sum(p["cpu_s"] or 0 for p in res["processes"] if p["role"] == r), 2) for r in ("agent", "plant", "netem")}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="N = 256 and 50, 100 processes: a check that the script works")
    p.add_argument("--sizes", default=None, metavar="N,N", help="start-up sizes (followers, one per process; default 100,200,400; "
                                                                '"" for the ring only, keeping the start-up rows of bench/scale.json)')
    p.add_argument("--per-process", default="64,256,512", metavar="K,K",
                   help="agents per host process for the ring on the lock-step clock (the event clock runs the first); default 64,256,512")
    args = p.parse_args()
    per_process = [int(v) for v in args.per_process.split(",") if v.strip()]
    why = Machines.unavailable()
    if why:
        raise SystemExit(f"bench/scale.py {why}")
    ring_n, duration = (256, 0.1) if args.quick else (1024, 0.25)
    sizes = [50, 100] if args.quick else [100, 200, 400]
    if args.sizes is not None:
        sizes = [int(v) for v in args.sizes.split(",") if v.strip()]
    out: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()}, "ring": [], "startup": []}
    with tempfile.TemporaryDirectory(prefix="etswarm-scale-") as tmp_name:
        tmp = Path(tmp_name)
        lab = Lab(tmp, slots=max(sizes, default=0) // 2 + 8)
        try:
            ring = generate(tmp, ring_n, duration)
            runs = [(clock, k) for k in per_process for clock in ("virtual", "event") if clock == "virtual" or k == per_process[0]]
            for clock, k in runs:
                res = lab.run(ring, tmp / f"ring-{clock}-{k}", "--clock", clock, "--agents-per-process", str(k))
                out["ring"].append({**ring_row(res, clock), "agents_per_process": k})
                print(f"ring {ring_n} {clock}, {k} per process: {out['ring'][-1]['samples_per_s']} samples/s", flush=True)
            first = tmp / f"ring-virtual-{per_process[0]}"
            out["ring_identical"] = all(first.joinpath(f).read_bytes() == (tmp / f"ring-{clock}-{k}" / f).read_bytes()
                                        for clock, k in runs for f in ("trace.csv", "trace.npz", "events.csv") if first.joinpath(f).exists())
            for n in sizes:
                if available_mb() < n * MB_PER_PROCESS:
                    out["startup"].append({"processes": n, "skipped": f"{available_mb():.0f} MB available, {n * MB_PER_PROCESS} MB wanted"})
                    continue
                scenario = generate(tmp, n, 0.01)
                started = time.monotonic()
                try:
                    res = lab.run(scenario, tmp / f"start-{n}", "--join-timeout", str(max(120, n)))
                except RunFailed as exc:
                    out["startup"].append({"processes": n + 2, "agents": n, "failed": str(exc), "wall_s": round(time.monotonic() - started, 1)})
                    print(f"start-up {n}: failed: {exc}", flush=True)
                    continue
                agents = [p["max_rss_mb"] for p in res["processes"] if p["role"] == "agent" and p.get("max_rss_mb")]
                out["startup"].append({"processes": len(res["processes"]), "agents": n, "startup_s": res["startup_s"],
                                       "wall_s": round(time.monotonic() - started, 1),
                                       "agent_rss_mb_median": round(statistics.median(agents), 1) if agents else None,
                                       "memory_taken_mb": res["memory_taken_mb"],
                                       "memory_per_process_mb": round(res["memory_taken_mb"] / len(res["processes"]), 1),
                                       "daemon_rss_mb": res["daemon_rss_mb"]})
                print(f"start-up {n}: {res['startup_s']} s", flush=True)
        finally:
            lab.close()
    path = ROOT / "bench" / ("scale.quick.json" if args.quick else "scale.json")
    if not sizes and path.exists():  # --sizes "": the ring only; the start-up rows of the last run that measured them stay
        earlier = json.loads(path.read_text())
        out["startup"] = earlier.get("startup", [])
        out["startup_run"] = earlier.get("startup_run", "an earlier run of this script")
    path.write_text(json.dumps(out, indent=2) + "\n")
    print("\n| clock | followers | agents per process | processes | samples/s | run s | start-up s | puts/sample | link packets/sample | link KiB/sample | "
          "max RSS agent/plant/netem MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in out["ring"]:
        m = r["rss_mb"]
        print(f"| {r['clock']} | {r['followers']} | {r.get('agents_per_process', 64)} | {r['processes']} | {r['samples_per_s']} | {r['run_s']} | "
              f"{r['startup_s']} | {r['puts_per_sample']} | {r['link_packets_per_sample']} | {r['link_kb_per_sample']} | "
              f"{m['agent']}/{m['plant']}/{m['netem']} |")
    print("\nCPU of the run's processes, start-up included (the routers' not), s: " +
          "; ".join(f"{r['clock']} {r.get('agents_per_process', 64)} per process: " + ", ".join(f"{k} {v:g}" for k, v in r["cpu_s"].items())
                    for r in out["ring"] if "cpu_s" in r))
    print(f"\ntrace.csv and events.csv identical on both clocks: {out['ring_identical']}")
    print("\nthe daemons' resident memory after each run, MB: " +
          ", ".join(f"{r['daemon_rss_mb']['da']}/{r['daemon_rss_mb']['db']}" for r in [*out["ring"], *out["startup"]] if "daemon_rss_mb" in r))
    print("\n| processes | start-up s | wall s | median agent max RSS MB | memory taken MB (per process) |")
    print("|---|---|---|---|---|")
    for r in out["startup"]:
        if "skipped" in r or "failed" in r:
            print(f"| {r['processes']} | {'skipped' if 'skipped' in r else 'failed'}: {r.get('skipped') or r['failed']} | {r.get('wall_s', '')} | | |")
        else:
            print(f"| {r['processes']} | {r['startup_s']} | {r['wall_s']} | {r['agent_rss_mb_median']} | "
                  f"{r['memory_taken_mb']} ({r['memory_per_process_mb']}) |")


if __name__ == "__main__":
    main()
