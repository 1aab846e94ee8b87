"""The in-process engine of this tree against the one of an earlier revision, side by side in one run.

    .venv/bin/python bench/inprocess.py [--baseline REV] [--repeats 5] [SCENARIO ...]

The earlier revision is checked out with `git worktree` into a temporary folder and run from there
(`python -m orchestrator` for the layout before the etswarm namespace, `python -m etswarm.orchestrator`
after it); runs alternate between the two trees so that the machine's drift hits both alike. Each
time is results.json's `wall_time_s`: the engine's own run, without interpreter start-up or writing
files. Prints the median of each and their ratio; also checks that both wrote identical trace.csv and
events.csv. The default baseline is the last revision before the runtime redesign (issue 10).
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
BEFORE_REDESIGN = "2f31b03"


def run(tree: Path, scenario: Path, out: Path) -> float:
    module = "etswarm.orchestrator" if (tree / "runtime").is_dir() else "orchestrator"
    cmd = [sys.executable, "-m", module, "run", str(scenario.resolve()), "--engine", "inprocess", "--out", str(out), "--quiet"]
    proc = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} (in {tree}) failed: {proc.stderr.strip()}")
    return float(json.loads((out / "results.json").read_text())["wall_time_s"])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="*", type=Path, default=[ROOT / "scenarios" / "consensus_fixed.toml"])
    p.add_argument("--baseline", default=BEFORE_REDESIGN, help=f"the revision to compare with (default {BEFORE_REDESIGN})")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.baseline], check=True, capture_output=True)
        try:
            print(f"| scenario | this tree, median s | {args.baseline}, median s | ratio (this / {args.baseline}) | identical files |")
            print("|---|---|---|---|---|")
            for scenario in args.scenarios:
                times: dict[str, list[float]] = {"new": [], "old": []}
                for k in range(args.repeats):
                    for name, tree in (("new", ROOT), ("old", old)) if k % 2 == 0 else (("old", old), ("new", ROOT)):
                        times[name].append(run(tree, scenario, Path(tmp) / name))
                old = Path(tmp) / "old"
                same = all((Path(tmp) / "new" / f).read_bytes() == (old / f).read_bytes()
                           for f in ("trace.csv", "trace.npz", "events.csv") if old.joinpath(f).exists())
                new, before = statistics.median(times["new"]), statistics.median(times["old"])
                print(f"| {scenario.stem} | {new:.2f} | {before:.2f} | {new / before:.2f} | {'yes' if same else 'NO'} |", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
