"""Distributed runs of two installations of etswarm side by side, alternated, on the same scenario files.

    .venv/bin/python bench/before_after.py --before /path/to/old/venv/bin/python [--repeats 3] [--out FILE]

The other installation is an older revision checked out with `git worktree add` and installed in a
virtual environment of its own (`pip install -e WORKTREE`): each interpreter runs its own tree. The
cases are generated rings (`etswarm generate --graph ring`, certified c, one leader) run on the
virtual clock with many agents per process, and consensus_fixed with one agent per process. Each
repeat runs both installations, alternating which goes first; samples/s exclude start-up (results.json
`wall_time_s - startup_s`). Prints medians and the ratio after / before; both runs of a case must
give the same broadcast counts as each other within an installation (the script checks the after
runs against each other; the before runs may differ from them where the arithmetic changed).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(python: str, scenario: Path, per_process: int, out: Path) -> dict[str, float]:
    cmd = [python, "-m", "etswarm.orchestrator", "run", str(scenario), "--out", str(out), "--quiet", "--agents-per-process", str(per_process)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-2000:]}")
    r = json.loads((out / "results.json").read_text())
    return {"rate": r["samples"] / (r["wall_time_s"] - r["startup_s"]), "wall": r["wall_time_s"], "startup": r["startup_s"],
            "puts": float(r.get("puts", float("nan"))),  # every message every role published
            "broadcasts": sum(r["broadcasts"].values())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--before", required=True, help="the interpreter of the other installation")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=None, help="write the medians as JSON here")
    p.add_argument("--cases", default="consensus_fixed,ring64,ring256", help="which cases, comma-separated (default all)")
    args = p.parse_args()
    after = sys.executable
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("consensus_fixed", ROOT / "scenarios" / "consensus_fixed.toml", 1)]
        for n, per, duration in ((64, 16, 1.0), (256, 64, 1.0)):
            path = Path(tmp) / f"ring{n}.toml"
            subprocess.run([after, "-m", "etswarm.orchestrator", "generate", "--followers", str(n), "--graph", "ring", "--seed", "1",
                            "--duration", str(duration), "--out", str(path), "--force"], check=True, capture_output=True)
            cases.append((f"ring{n}, {duration:g} s", path, per))
        wanted = set(args.cases.split(","))
        cases = [c for c in cases if c[0].split(",")[0] in wanted]
        print("| case | agents per process | before samples/s | after samples/s | after / before | before puts | after puts | "
              "before wall s | after wall s |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name, path, per in cases:
            got: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
            for k in range(args.repeats):
                for which in (("before", "after") if k % 2 == 0 else ("after", "before")):
                    python = args.before if which == "before" else after
                    got[which].append(run(python, path, per, Path(tmp) / f"{which}-{k}"))
            if len({r["broadcasts"] for r in got["after"]}) != 1:
                raise SystemExit(f"{name}: the after runs broadcast differently from each other: {[r['broadcasts'] for r in got['after']]}")
            med = {w: {key: statistics.median(r[key] for r in got[w]) for key in ("rate", "wall", "puts")} for w in got}
            rows.append({"case": name, "agents_per_process": per, **{f"{w}_{key}": v for w in med for key, v in med[w].items()}})
            print(f"| {name} | {per} | {med['before']['rate']:.0f} | {med['after']['rate']:.0f} | {med['after']['rate'] / med['before']['rate']:.2f} "
                  f"| {med['before']['puts']:.0f} | {med['after']['puts']:.0f} | {med['before']['wall']:.1f} | {med['after']['wall']:.1f} |",
                  flush=True)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
