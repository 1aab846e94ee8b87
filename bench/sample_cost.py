"""What one sample of a distributed run costs, against the number of agents and against the broadcast rate,
with the Zenoh round trip of the same session as the floor (issue: distributed runs at the speed of their
messages, the cost plot).

    .venv/bin/python bench/sample_cost.py [--duration 2] [--out bench/sample_cost.json] [--plot docs/img/sample_cost.png]

Cases, each `etswarm run` on the virtual clock, direct data path, four agent hosts, generated rings
(`etswarm generate`, the chapter-4 agent):
- against N: rings of N = 4, 16, 64, 256 followers at the generated c (the certified one);
- against the broadcast rate: the 16-ring with a given c from 1 (few broadcasts) to 0.0003 (nearly every
  agent at every sample).
Per case: milliseconds per sample of the distributed run (wall time less start-up, over the samples), the
same scenario in-process (its whole wall time over the samples: an upper bound on the compute), the
broadcasts per sample, and the direct round trip of 64 B measured in the same session. Writes the JSON and
a two-panel plot.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from distributed_engine import round_trip, run  # noqa: E402

from tests.helpers import to_toml  # noqa: E402

SIZES = (4, 16, 64, 256)
RATE_CS = (1.0, 0.1, 0.02, 0.005, 0.0003)  # given c on the 16-ring: from few broadcasts to nearly all


def ring(tmp: Path, n: int, duration: float, c: float | None) -> Path:
    path = tmp / f"ring{n}-{c}.toml"
    subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "generate", "--followers", str(n), "--graph", "ring",
                    "--duration", str(duration), "--out", str(path), "--force"], check=True, capture_output=True, cwd=ROOT)
    if c is not None:
        data = tomllib.loads(path.read_text())
        data["trigger"] = {"rule": "estimate", "threshold": "given", "c": c}
        path.write_text(to_toml(data))
    return path


def inprocess_ms(path: Path, out: Path) -> float:
    cmd = [sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--out", str(out), "--quiet", "--engine", "inprocess"]
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    res = json.loads((out / "results.json").read_text())
    return 1000.0 * res["wall_time_s"] / res["samples"]


def case(tmp: Path, n: int, c: float | None, duration: float) -> dict[str, Any]:
    path = ring(tmp, n, duration, c)
    r = run(path, max(1, n // 4), tmp / f"d{n}-{c}", "direct")
    return {"n": n, "c": c, "samples": r["samples"], "ms_per_sample": 1000.0 / r["rate"], "startup_s": r["startup"],
            "broadcasts_per_sample": r["broadcasts"] / r["samples"], "inprocess_ms_per_sample": inprocess_ms(path, tmp / f"i{n}-{c}")}


def plot(data: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    floor = data["round_trip_us"] / 1000.0
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for ax, rows, x, label in ((a, data["by_n"], "n", "followers N (four agent hosts)"),
                               (b, data["by_rate"], "broadcasts_per_sample", "broadcasts per sample (16-ring, c from 1 to 0.0003)")):
        xs = [r[x] for r in rows]
        ax.plot(xs, [r["ms_per_sample"] for r in rows], "o-", color="tab:blue", label="distributed, per sample")
        ax.plot(xs, [r["inprocess_ms_per_sample"] for r in rows], "s--", color="tab:orange", label="in-process, whole run per sample")
        ax.axhline(floor, color="grey", ls=":", label=f"Zenoh round trip {data['round_trip_us']:.0f} us")
        ax.axhline(2 * floor, color="grey", ls="--", lw=0.8, label="two round trips")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("ms per sample")
        ax.grid(True, which="both", alpha=0.3)
    a.set_title("cost of a sample against N")
    b.set_title("against the broadcast rate")
    a.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "sample_cost.json")
    ap.add_argument("--plot", type=Path, default=ROOT / "docs" / "img" / "sample_cost.png")
    ap.add_argument("--replot", action="store_true", help="draw the plot again from --out, without running")
    args = ap.parse_args()
    if args.replot:
        plot(json.loads(args.out.read_text()), args.plot)
        return 0
    rtt = round_trip("direct")
    with tempfile.TemporaryDirectory() as tmp:
        by_n = [case(Path(tmp), n, None, args.duration) for n in SIZES]
        by_rate = [case(Path(tmp), 16, c, args.duration) for c in RATE_CS]
    data = {"round_trip_us": rtt * 1e6, "duration_s": args.duration, "by_n": by_n, "by_rate": by_rate}
    args.out.write_text(json.dumps(data, indent=1) + "\n")
    plot(data, args.plot)
    print(f"direct round trip {rtt * 1e6:.0f} us\n")
    print("| case | N | c | broadcasts per sample | distributed ms per sample | in round trips | in-process ms per sample | start-up s |")
    print("|---|---|---|---|---|---|---|---|")
    for rows, name in ((by_n, "against N"), (by_rate, "against the rate")):
        for r in rows:
            print(f"| {name} | {r['n']} | {'certified' if r['c'] is None else r['c']} | {r['broadcasts_per_sample']:.3g} | "
                  f"{r['ms_per_sample']:.2f} | {r['ms_per_sample'] / (rtt * 1000):.1f} | {r['inprocess_ms_per_sample']:.3f} | {r['startup_s']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
