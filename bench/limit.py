"""The in-process engine against a plain numpy loop doing the same arithmetic, side by side in one run.

    .venv/bin/python bench/limit.py [--repeats 5] [--sizes 64,256,1024] [--out bench/limit.json]

The plain loop is what a researcher would write by hand for the linear model of chapter 4 on an
ideal network (every broadcast delivered at its sample, no delay): the true states, one estimate per
follower (on an ideal network every neighbour of j holds the same x_hat_j), the estimate trigger
(4-20) and u = K z_hat (4-7), all as arrays over the followers, with no message, no role and no
record. It writes each matrix product out column by column and sums z_hat over the neighbours in
ascending id order, as the engine does (contracts/sampling.py), and takes its matrix exponentials from
the engine's machine-independent series (`expm_fixed`: SciPy's expm differs in the last bits between CPUs,
and on an AVX-512 machine that moved three of consensus_fixed's 2716 decisions), so the two must give the
same broadcast counts per agent: the script checks that they do before it reports a time.

Cases: scenarios/consensus_fixed.toml (N = 4, 20 000 samples) and generated rings (`etswarm generate
--graph ring --c 0.02 --duration 1`, 1000 samples) of the sizes asked. Each repeat runs, alternating
which goes first: the plain loop in this process; `etswarm run --engine inprocess` in a subprocess,
whose results.json gives the engine's own time (`wall_time_s`: the roles on the in-process bus,
without start-up or writing files) beside the whole command's time. Each repeat also times a bare
interpreter importing what such a run imports (etswarm's CLI, the model, SciPy's linalg and optimize,
rerun): the part of the whole command that no run can go below, so that what is left (design, parsing,
writing trace, events and run.rrd) is shown apart. Prints medians, their ratios and the cost per
agent-sample; writes them as JSON.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def rows_times(X: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x M^T for every row x, column by column (no fused multiply-add, as the engine)."""
    out = X[:, 0:1] * M[:, 0]
    for j in range(1, M.shape[1]):
        out = out + X[:, j:j + 1] * M[:, j]
    return out


def norms(X: np.ndarray) -> np.ndarray:
    total = X[:, 0] * X[:, 0]
    for j in range(1, X.shape[1]):
        total = total + X[:, j] * X[:, j]
    return np.sqrt(total)


def plain_loop(case: dict) -> tuple[float, np.ndarray]:
    """The whole run; returns its time and the broadcasts of every follower."""
    Ad, Bd, phi, K, c, terms = case["Ad"], case["Bd"], case["phi"], case["K"], case["c"], case["terms"]
    X, XL = case["x0"].copy(), case["xl0"].copy()  # followers, leaders
    n_samples = case["n_samples"]

    def z_hat(Xh: np.ndarray, XL: np.ndarray) -> np.ndarray:
        """sum_j (x_hat_j - x_hat_i) + sum_l (x_l - x_hat_i): one column of `terms` at a time, neighbours in
        ascending id, then leaders; a row with fewer terms points at itself (x_hat_i - x_hat_i = 0)."""
        Y = np.concatenate([Xh, XL])
        z = Y[terms[0]] - Xh
        for col in terms[1:]:
            z = z + (Y[col] - Xh)
        return z

    start = time.perf_counter()
    counts = np.ones(len(X), dtype=np.int64)  # k = 0: every follower broadcasts its initial state
    Xh = X.copy()
    z = z_hat(Xh, XL)
    for k in range(n_samples):
        if k:
            Xh = rows_times(Xh, phi)  # (4-9)
            z = z_hat(Xh, XL)
            fire = norms(Xh - X) > c * norms(z)  # (4-20)
            if fire.any():
                counts += fire
                Xh = np.where(fire[:, None], X, Xh)
                z = z_hat(Xh, XL)
        X = rows_times(X, Ad) + rows_times(rows_times(z, K), Bd)  # u = K z_hat (4-7), held over the sample
        XL = rows_times(XL, Ad)
    return time.perf_counter() - start, counts


def prepare(path: Path) -> dict:
    """The numbers of a scenario as the engine sees them: its A, B, dt, x0, graph, the designed K, c_i."""
    from etswarm.contracts.sampling import expm_fixed, zoh
    from etswarm.contracts.scenario import load

    s = load(path)
    if len(s.topology.graphs) != 1 or s.params.trigger.rule != "estimate":
        raise SystemExit(f"{path}: the plain loop takes one fixed graph and the estimate rule")
    d = s.model.design(s)
    A, B = s.params.A, s.params.B
    Ad, Bd = zoh(A, B, s.dt)
    graph = next(iter(s.topology.graphs.values()))
    followers, leaders = list(s.followers), list(s.leaders)
    fi, li = {j: r for r, j in enumerate(followers)}, {j: r for r, j in enumerate(leaders)}
    F = len(followers)
    nbr = [[fi[j] for j in sorted(graph.neighbours(i))] for i in followers]
    lead = [[F + li[j] for j in sorted(graph.leaders_of(i))] for i in followers]
    wide_n, wide_l = max(map(len, nbr)), max(map(len, lead))
    terms = np.array([n + [r] * (wide_n - len(n)) + lf + [r] * (wide_l - len(lf)) for r, (n, lf) in enumerate(zip(nbr, lead, strict=True))],
                     dtype=np.intp).T.copy()
    spec = s.params.trigger.spec
    c = np.array([d.c_certified[i] if spec.threshold == "certified" else spec.c[i] for i in followers])
    x0 = s.initial_states()
    return {"Ad": Ad, "Bd": Bd, "phi": expm_fixed(A * s.dt), "K": np.asarray(d.K, dtype=float), "c": c, "terms": terms, "n_samples": s.n_samples,
            "followers": followers, "x0": np.array([x0[i] for i in followers], dtype=float),
            "xl0": np.array([x0[j] for j in leaders], dtype=float).reshape(len(leaders), -1)}


def engine(path: Path, out: Path) -> tuple[float, float, dict[str, int]]:
    cmd = [sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--engine", "inprocess", "--out", str(out), "--quiet"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    whole = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
    r = json.loads((out / "results.json").read_text())
    return float(r["wall_time_s"]), whole, {k: int(v) for k, v in r["broadcasts"].items()}


IMPORTS = ("import etswarm.orchestrator.cli, etswarm.orchestrator.commands.run, etswarm.models.consensus, scipy.linalg, "
           "scipy.optimize, rerun")


def imports() -> float:
    """Seconds a fresh interpreter takes to start and import what an in-process run imports."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", IMPORTS], check=True)
    return time.perf_counter() - start


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--sizes", default="64,256,1024", help="follower counts of the generated rings")
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "limit.json")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("consensus_fixed", ROOT / "scenarios" / "consensus_fixed.toml")]
        for n in [int(x) for x in args.sizes.split(",") if x]:
            path = Path(tmp) / f"ring{n}.toml"
            subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "generate", "--followers", str(n), "--graph", "ring", "--seed", "1",
                            "--duration", "1", "--c", "0.02", "--out", str(path), "--force"], check=True, capture_output=True)
            cases.append((f"ring{n}", path))
        print("| case | N | samples | plain loop s | engine s | engine / loop | whole run s | whole / engine | start-up and imports s | "
              "(whole - start-up) / engine | engine us per agent-sample |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for name, path in cases:
            case = prepare(path)
            times: dict[str, list[float]] = {"loop": [], "engine": [], "whole": [], "imports": []}
            for k in range(args.repeats):
                for which in (("loop", "engine") if k % 2 == 0 else ("engine", "loop")):
                    if which == "loop":
                        t, counts = plain_loop(case)
                        times["loop"].append(t)
                    else:
                        t, whole, engine_counts = engine(path, Path(tmp) / name)
                        times["engine"].append(t)
                        times["whole"].append(whole)
                times["imports"].append(imports())
                loop_counts = {str(i): int(c) for i, c in zip(case["followers"], counts, strict=True)}
                if loop_counts != engine_counts:
                    diff = {i: (loop_counts[i], engine_counts.get(i)) for i in loop_counts if loop_counts[i] != engine_counts.get(i)}
                    raise SystemExit(f"{name}: the plain loop and the engine broadcast differently (loop, engine): {diff}")
            med = {key: statistics.median(v) for key, v in times.items()}
            agents = len(case["followers"])
            row = {"case": name, "followers": agents, "samples": case["n_samples"], "broadcasts": sum(engine_counts.values()),
                   "plain_loop_s": med["loop"], "engine_s": med["engine"], "whole_run_s": med["whole"],
                   "engine_over_loop": med["engine"] / med["loop"], "whole_over_engine": med["whole"] / med["engine"],
                   "imports_s": med["imports"], "whole_less_imports_over_engine": (med["whole"] - med["imports"]) / med["engine"],
                   "engine_us_per_agent_sample": 1e6 * med["engine"] / (agents * case["n_samples"]),
                   "loop_us_per_agent_sample": 1e6 * med["loop"] / (agents * case["n_samples"]), "repeats": args.repeats, "times": times}
            rows.append(row)
            print(f"| {name} | {agents} | {case['n_samples']} | {med['loop']:.3f} | {med['engine']:.3f} | {row['engine_over_loop']:.1f} | "
                  f"{med['whole']:.2f} | {row['whole_over_engine']:.2f} | {med['imports']:.2f} | {row['whole_less_imports_over_engine']:.2f} | "
                  f"{row['engine_us_per_agent_sample']:.2f} |", flush=True)
    args.out.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
