"""Wall clock against virtual clock: per-agent broadcasts of the shipped scenarios at dt = 1 ms.

    .venv/bin/python bench/wall_clock.py [--agents-per-process K] [--runs R]

For each shipped scenario: the virtual-clock broadcasts (in-process engine, equal to the distributed
engine bit for bit), R distributed runs on the wall clock (paced at 1/dt, no barrier), and how much
the virtual-clock counts themselves move when one initial state is perturbed by 1e-6 or 1e-5 relative
(the scenario's own sensitivity: no wall-clock run can agree more closely than that). Prints one
markdown table per scenario. The default K = 8 hosts every follower in one process.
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

from etswarm.contracts.toml_writer import dumps  # noqa: E402

SCENARIOS = ("consensus_fixed", "consensus_switching", "containment")


def counts(path: Path, out: Path, *extra: str) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--out", str(out), "--quiet", *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"run failed: {' '.join(cmd)}\n{proc.stderr}")
    res = json.loads((out / "results.json").read_text())
    res["total"] = {i: res["broadcasts"][i] + res["switch_broadcasts"].get(i, 0) for i in res["broadcasts"]}
    return res


def perturbed(path: Path, factor: float, out: Path) -> Path:
    """The scenario with the first follower's x0 scaled by `factor`."""
    data = tomllib.loads(path.read_text())
    agent = next(a for a in data["agents"] if a.get("role", "follower") == "follower")
    agent["x0"] = [v * factor for v in agent["x0"]]
    out.write_text(dumps(data))
    return out


def pct(value: int, ref: int) -> str:
    return f"{(value / ref - 1) * 100:+.1f}%"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents-per-process", type=int, default=8, metavar="K")
    p.add_argument("--runs", type=int, default=2, metavar="R")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        for name in SCENARIOS:
            path = ROOT / "scenarios" / f"{name}.toml"
            ref = counts(path, tmpdir / f"{name}-virtual", "--engine", "inprocess")
            ids = list(ref["total"])
            rows = [("virtual clock", [str(ref["total"][i]) for i in ids])]
            for r in range(args.runs):
                wall = counts(path, tmpdir / f"{name}-wall{r}", "--clock", "wall", "--agents-per-process", str(args.agents_per_process))
                rows.append((f"wall clock, run {r + 1}", [f"{wall['total'][i]} ({pct(wall['total'][i], ref['total'][i])})" for i in ids]))
                w = wall["wall"]
                rows.append(("  late samples / inputs held", [f"{w['late_samples']} / {w['missing_inputs']}"] + [""] * (len(ids) - 1)))
            for label, factor in (("1 + 1e-6", 1 + 1e-6), ("1 + 1e-5", 1 + 1e-5), ("1 - 1e-5", 1 - 1e-5)):
                pert = counts(perturbed(path, factor, tmpdir / f"{name}-p.toml"), tmpdir / f"{name}-p", "--engine", "inprocess")
                rows.append((f"virtual, first follower's x0 x ({label})", [f"{pert['total'][i]} ({pct(pert['total'][i], ref['total'][i])})" for i in ids]))
            print(f"\n{name} (20 s, dt = 1 ms, {args.agents_per_process} agents per process on the wall clock)\n")
            print("| run | " + " | ".join(f"agent {i}" for i in ids) + " |")
            print("|---|" + "---|" * len(ids))
            for label, cells in rows:
                print(f"| {label} | " + " | ".join(cells) + " |")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
