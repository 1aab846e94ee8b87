"""The papers' trigger rules on many seeded problems, each at a point inside its theorem's conditions and
at a point tuned on other seeds: medians and spreads of what a reviewer asks for.

    .venv/bin/python bench/trigger_seeds.py [--family average|leader|directed] [--jobs 2] [--seeds 10] [--train 3] [--out FILE]

Three families of problems (`--family`; each writes bench/trigger_seeds[_FAMILY].json):
- `average` (the default): average consensus of ten single integrators (model average_consensus, the setting of DFJ 2012,
Meng & Chen 2013 and Yang 2016 with A = 0), dt = 1 ms, 10 s; for seed s an Erdos-Renyi graph (p = 0.3,
redrawn until connected) and x0 uniform in [0, 1], both from random.Random(s). Seeds 1..train tune, the
others (train+1..seeds) are reported; no reported number comes from a seed its parameter was chosen on.

Per rule two points:
- **theorem**: inside the conditions of the rule's theorem on that seed's graph (etswarm checks and
  records them: results.json trigger.conditions); dfj, dfj_self_triggered and dfj_held a = 0.9 / d_max,
  sigma = 0.9 (DFJ Theorems 4 and 7); meng_chen h = the largest multiple of dt <= 1 / (2 lambda_n), sigma_i = 0.9 / lambda_n^2
  (Meng & Chen Theorem 8); time_decay c0 = 0, alpha = lambda_2 / 2, c1 = 0.1 (Yang 2016 Theorem 1 with
  A = 0: alpha below lambda_2). The dissertation's estimate rule has no theorem for leaderless
  integrators: no such point.
- **tuned**: the grid value with the fewest median messages on the training seeds among those whose
  IAE stays within 25% of continuous broadcast's on every training seed (may lie outside the theorem).
Per run: messages (inter-agent broadcasts, every kind), state samples (exchanged for dfj and meng_chen's
tests, counted apart), inputs (sent by dfj_self_triggered's agents when they change, counted apart),
IAE = integral of sum_i |x_i - x_avg| dt over the run (trapezoid on the recorded
samples), the time to 1% (results.json time_to_1pct_s: every error within 1% of the largest initial
one) and the final error. Tables: median [min, max] over the reported seeds; messages as a share of
continuous broadcast, IAE relative to continuous broadcast's on the same seed.

- `leader`: chapter 4's setting (model linear_consensus): ten followers and a leader with the agent
  A = [[1, 1], [0, 1]], B = [[0], [1]] of scenarios/consensus_fixed.toml, P designed from (4-5) with
  margin 10 (the default 0.1 gives these graphs time constants of 40-250 s); for seed s an Erdos-Renyi
  follower graph (p = 0.3, redrawn until connected), the leader feeding three followers, x0 uniform in
  [-10, 10]^2; dt = 1 ms, 15 s. Theorem points: the dissertation's estimate rule with the
  certified c_i of (4-20) (sigma_i = 0.9), and time_decay with c0 = 0, c1 = 0.1, alpha half the
  closed-loop rate (Yang 2016 Theorem 1 on the design's K). zoh, mixed, periodic_event_held, dynamic and
  periodic have no theorem here: tuned only. The error is the distance to the leader, IAE its integral.
- `directed`: Yang 2016 and Li 2021's setting (model directed_consensus): ten oscillators A = [0 1; -1 0],
  B = [1; 1]; for seed s a random digraph (each arc with p = 0.3, redrawn until strongly connected),
  x0 uniform in [-5, 5]^2; the gain of Li, Duan, Chen and Huang 2010 for digraphs: K = -B'P with
  PA + A'P - PBB'P + I = 0 and c = 1 / min Re lambda_i (nonzero eigenvalues of L), at which every
  A + c lambda_i BK is Hurwitz (etswarm checks it per seed); dt = 1 ms, 20 s. Theorem points: yang with
  c1 = 0.1, alpha half the rate -max Re eig(Pi) (Theorem 1); li_dynamic with xi = chi = theta = eta0 = 1,
  eps = 1, alpha* = 2 ||L||^2 (the printable part of the chain: alpha* > max xi ||L||^2); li_static with
  eps = 1, alpha* = 2 ||L||^2; hu_dynamic, hu_static and hu_algorithm1 with their Theorem 1's own gain K = mu B'P (mu at 30%
  of its bound 2 a(L) / (xi_M ||L||^2), a(L) of Lemma 3, as in Hu et al.'s example; the only rules here not on
  the family's gain), theta_i = ||PBB'P||, sigma_i = 0.9 and their example's beta_i = 0.004, pi_i = 0.002,
  eta_i(0) = 1; they sense their in-neighbours' states by a state sample at every sample (counted apart),
  and hu_algorithm1 (Hu et al.'s Algorithm 1, hu_dynamic's point) rebuilds them from broadcasts instead.
  The error is the distance to the w-weighted mean (w'L = 0).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import random
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from etswarm.contracts.scenario import parse  # noqa: E402
from etswarm.orchestrator.engines.execute import execute, run_options  # noqa: E402
from etswarm.orchestrator.studies.executor import executor_named, ordered_map  # noqa: E402

N, P_EDGE, DT, DURATION = 10, 0.3, 0.001, 10.0
IAE_SLACK = 1.25  # tuned points: IAE within 25% of continuous broadcast's on every training seed
RULES = ("dfj", "dfj_self_triggered", "dfj_held", "meng_chen", "time_decay", "estimate")
GRIDS: dict[str, tuple[str, list[float]]] = {  # the tuned key and its values (relative to the theorem's where noted)
    "dfj": ("sigma", [0.05, 0.1, 0.2, 0.4, 0.7, 0.95]),  # sigma_i < 1: the rule's own bound (etswarm refuses more)
    "dfj_self_triggered": ("sigma", [0.05, 0.1, 0.2, 0.4, 0.7, 0.95]),
    "dfj_held": ("sigma", [0.05, 0.1, 0.2, 0.4, 0.7, 0.95]),
    "meng_chen": ("sigma", [0.1, 0.3, 0.9, 3.0, 10.0, 30.0]),  # times 1 / lambda_n^2
    "time_decay": ("c1", [0.003, 0.01, 0.03, 0.1, 0.3, 1.0]),
    "estimate": ("c", [0.01, 0.03, 0.1, 0.3, 1.0, 3.0]),
}


def problem(seed: int) -> dict[str, Any]:
    """The scenario tables of one seed, without its [trigger]."""
    rng = random.Random(seed)
    while True:
        edges = [[i, j] for i in range(1, N + 1) for j in range(i + 1, N + 1) if rng.random() < P_EDGE]
        if connected(edges):
            break
    agents = [{"id": i, "role": "follower", "x0": [round(rng.uniform(0.0, 1.0), 3)]} for i in range(1, N + 1)]
    return {"name": f"seed{seed}", "model": "average_consensus", "dt": DT, "duration": DURATION, "seed": seed,
            "agents": agents, "graphs": {"G": {"edges": edges}}}


def connected(edges: list[list[int]]) -> bool:
    reach, todo = {1}, [1]
    while todo:
        i = todo.pop()
        for a, b in edges:
            for x, y in ((a, b), (b, a)):
                if x == i and y not in reach:
                    reach.add(y)
                    todo.append(y)
    return len(reach) == N


def spectrum(data: dict[str, Any]) -> tuple[int, float, float]:
    """(d_max, lambda_2, lambda_n) of the seed's graph."""
    L = np.zeros((N, N))
    for a, b in data["graphs"]["G"]["edges"]:
        L[a - 1, b - 1] = L[b - 1, a - 1] = -1.0
    np.fill_diagonal(L, -L.sum(axis=1))
    lam = np.linalg.eigvalsh(L)
    return int(L.diagonal().max()), float(lam[1]), float(lam[-1])


def theorem_point(rule: str, data: dict[str, Any]) -> dict[str, Any] | None:
    d_max, lam2, lamn = spectrum(data)
    if rule in ("dfj", "dfj_self_triggered", "dfj_held"):
        return {"sigma": 0.9, "a": 0.9 / d_max}
    if rule == "meng_chen":
        return {"sigma": 0.9 / lamn**2, "h": max(1, math.floor(1.0 / (2.0 * lamn) / DT + 1e-9)) * DT}
    if rule == "time_decay":
        return {"c0": 0.0, "c1": 0.1, "alpha": 0.5 * lam2}
    return None


def tuned_point(rule: str, data: dict[str, Any], value: float) -> dict[str, Any]:
    d_max, lam2, lamn = spectrum(data)
    if rule in ("dfj", "dfj_self_triggered", "dfj_held"):
        return {"sigma": value, "a": 0.9 / d_max}
    if rule == "meng_chen":
        return {"sigma": value / lamn**2, "h": max(1, math.floor(1.0 / (2.0 * lamn) / DT + 1e-9)) * DT}
    if rule == "time_decay":
        return {"c0": 0.0, "c1": value, "alpha": 0.5 * lam2}
    return {"c": value, "threshold": "given"}


# -- leader: chapter 4 over seeds ------------------------------------------------------------------------
LEADER_MARGIN = 10.0  # Q = (delta + 10) I: the default 0.1 leaves these graphs' closed loop at 0.004-0.03 /s (40-250 s)
LEADER_DURATION = 15.0  # s: at margin 10 the rates are 0.17-0.41 /s, 2.5-6 time constants
LEADER_RULES = ("estimate", "time_decay", "zoh", "mixed", "periodic_event_held", "dynamic", "periodic")
LEADER_GRIDS: dict[str, tuple[str, list[float]]] = {
    "estimate": ("c", [0.003, 0.01, 0.03, 0.1, 0.3, 1.0]),
    "time_decay": ("c1", [0.01, 0.03, 0.1, 0.3, 1.0, 3.0]),
    "zoh": ("c", [0.003, 0.01, 0.03, 0.1, 0.3, 1.0]),
    "mixed": ("c0", [0.001, 0.003, 0.01, 0.03, 0.1, 0.3]),  # c = 0.02
    "periodic_event_held": ("c", [0.003, 0.01, 0.03, 0.1, 0.3, 1.0]),  # every 10 samples
    "dynamic": ("sigma", [1e-4, 1e-3, 0.01, 0.03, 0.1, 0.3]),  # beta = 1, delta = theta = 1, eta0 = 0.01
    "periodic": ("period", [2, 5, 10, 20, 50, 100]),
}


def leader_problem(seed: int) -> dict[str, Any]:
    rng = random.Random(seed)
    while True:
        edges = [[i, j] for i in range(1, N + 1) for j in range(i + 1, N + 1) if rng.random() < P_EDGE]
        if connected(edges):
            break
    fed = sorted(rng.sample(range(1, N + 1), 3))
    agents = [{"id": 0, "role": "leader", "x0": [1.0, 1.0]}]
    agents += [{"id": i, "role": "follower", "x0": [round(rng.uniform(-10, 10), 3), round(rng.uniform(-10, 10), 3)]} for i in range(1, N + 1)]
    return {"name": f"seed{seed}", "dt": DT, "duration": LEADER_DURATION, "seed": seed, "agents": agents,
            "graphs": {"G": {"edges": edges, "leader_edges": [[0, i] for i in fed]}},
            "dynamics": {"A": [[1.0, 1.0], [0.0, 1.0]], "B": [[0.0], [1.0]]}, "gains": {"margin": LEADER_MARGIN}}


def leader_rate(data: dict[str, Any]) -> float:
    """-max Re eig(A - lambda BK) over the eigenvalues of H, for the design's K (Yang 2016 Theorem 1's bound on alpha)."""
    from etswarm.models.consensus.conditions import closed_loop_rate

    s = parse({**data, "trigger": {"rule": "continuous"}}, "rate")
    A, B = np.array(data["dynamics"]["A"]), np.array(data["dynamics"]["B"])
    H = next(iter(s.graphs.values())).follower_matrix(s.followers)
    return closed_loop_rate(A, B @ s.model.design(s).K, np.linalg.eigvalsh(H))


def leader_keys(rule: str, data: dict[str, Any], value: float | None) -> dict[str, Any] | None:
    """The [trigger] keys at the theorem's point (value None) or at a grid value."""
    if rule == "estimate":
        return {"threshold": "certified", "sigma": 0.9} if value is None else {"threshold": "given", "c": value}
    if rule == "time_decay":
        return {"c0": 0.0, "c1": 0.1 if value is None else value, "alpha": 0.5 * leader_rate(data)}
    if value is None:
        return None
    return {"zoh": {"c": value}, "mixed": {"c": 0.02, "c0": value}, "periodic_event_held": {"c": value, "period": 10},
            "dynamic": {"sigma": value, "beta": 1.0, "eta0": 0.01}, "periodic": {"period": int(value)}}[rule]


# -- directed: Yang 2016 and Li 2021 over seeds ------------------------------------------------------------
DIRECTED_RULES = ("yang", "li_dynamic", "li_static", "hu_dynamic", "hu_static", "hu_algorithm1")
DIRECTED_GRIDS: dict[str, tuple[str, list[float]]] = {
    "yang": ("c1", [0.003, 0.01, 0.03, 0.1, 0.3, 1.0]),
    "li_dynamic": ("eps", [0.03, 0.1, 0.3, 1.0, 3.0, 10.0]),  # times ||L||^2 / alpha*: sigma = eps / alpha*
    "li_static": ("eps", [0.03, 0.1, 0.3, 1.0, 3.0, 10.0]),
    "hu_dynamic": ("sigma", [0.1, 0.3, 0.9, 3.0, 10.0, 30.0]),  # sigma_i < 1 is Theorem 1's
    "hu_static": ("sigma", [0.1, 0.3, 0.9, 3.0, 10.0, 30.0]),
    "hu_algorithm1": ("sigma", [0.1, 0.3, 0.9, 3.0, 10.0, 30.0]),  # hu_dynamic on states rebuilt from broadcasts
}
HU_MU_SHARE = 0.3  # mu at this share of Theorem 1's bound 2 a(L) / (xi_M ||L||^2), as Hu et al.'s example
OSCILLATOR = {"A": [[0.0, 1.0], [-1.0, 0.0]], "B": [[1.0], [1.0]]}
DIRECTED_DURATION = 20.0  # s: continuous broadcast reaches 1% at 8-10 s on these digraphs


def strongly_connected(arcs: list[list[int]]) -> bool:
    def reach(pairs: list[tuple[int, int]]) -> set[int]:
        seen, todo = {1}, [1]
        while todo:
            i = todo.pop()
            for a, b in pairs:
                if a == i and b not in seen:
                    seen.add(b)
                    todo.append(b)
        return seen

    forward = [(a, b) for a, b in arcs]
    return len(reach(forward)) == N and len(reach([(b, a) for a, b in forward])) == N


def directed_problem(seed: int) -> dict[str, Any]:
    from scipy.linalg import solve_continuous_are

    rng = random.Random(seed)
    while True:
        arcs = [[i, j] for i in range(1, N + 1) for j in range(1, N + 1) if i != j and rng.random() < P_EDGE]
        if strongly_connected(arcs):
            break
    agents = [{"id": i, "role": "follower", "x0": [round(rng.uniform(-5, 5), 3), round(rng.uniform(-5, 5), 3)]} for i in range(1, N + 1)]
    L = np.zeros((N, N))
    for a, b in arcs:
        L[b - 1, a - 1] -= 1.0
        L[b - 1, b - 1] += 1.0
    eig = np.linalg.eigvals(L)
    low = float(min(v.real for v in eig if abs(v) > 1e-9))
    A, B = np.array(OSCILLATOR["A"]), np.array(OSCILLATOR["B"])
    P = solve_continuous_are(A, B, np.eye(2), np.eye(1))
    K = -(B.T @ P)
    return {"name": f"seed{seed}", "model": "directed_consensus", "dt": DT, "duration": DIRECTED_DURATION, "seed": seed, "agents": agents,
            "graphs": {"G": {"arcs": arcs}}, "dynamics": OSCILLATOR,
            "gains": {"K": [[round(float(v), 6) for v in K[0]]], "c": round(1.0 / low, 6)}}


def directed_numbers(data: dict[str, Any]) -> tuple[float, float]:
    """(the rate -max Re eig(Pi), ||L||^2) of the seed's digraph and gain, as the model computes them."""
    s = parse({**data, "trigger": {"rule": "continuous"}}, "numbers")
    design = s.model.design(s)
    return design.rate, design.norm_L ** 2


def directed_gains(rule: str, data: dict[str, Any]) -> dict[str, Any] | None:
    """Hu et al.'s rules with their Theorem 1's gain, K = mu B'P, mu at HU_MU_SHARE of its bound (a(L) of Lemma 3);
    None: the family's gain."""
    if not rule.startswith("hu_"):
        return None
    s = parse({**data, "gains": {"mu": 1e-6}, "trigger": {"rule": "continuous"}}, "numbers")
    design = s.model.design(s)
    assert design.hu is not None and design.weights is not None
    bound = 2.0 * design.hu.a / (float(design.weights.max()) * design.norm_L ** 2)
    return {"mu": round(HU_MU_SHARE * bound, 6)}


def directed_keys(rule: str, data: dict[str, Any], value: float | None) -> dict[str, Any] | None:
    if rule.startswith("hu_"):  # Theorem 1: theta_i = ||PBB'P|| of the design, sigma_i = 0.9; Hu et al.'s beta_i, pi_i
        gains = directed_gains(rule, data)
        s = parse({**data, "gains": gains, "trigger": {"rule": "continuous"}}, "numbers")
        hu = s.model.design(s).hu
        assert hu is not None
        keys = {"sigma": 0.9 if value is None else value, "theta": hu.PBBP}
        if rule in ("hu_dynamic", "hu_algorithm1"):
            keys.update(beta=0.004, pi=0.002, eta0=1.0)
        return keys
    rate, norm2 = directed_numbers(data)
    if rule == "yang":
        return {"c1": 0.1 if value is None else value, "alpha": 0.5 * rate}
    alpha_star = 2.0 * norm2
    keys = {"eps": 1.0 if value is None else value, "alpha_star": alpha_star}
    if rule == "li_dynamic":
        keys.update(chi=1.0, xi=1.0, theta=1.0, eta0=1.0)
    return keys


def average_keys(rule: str, data: dict[str, Any], value: float | None) -> dict[str, Any] | None:
    return theorem_point(rule, data) if value is None else tuned_point(rule, data, value)


FAMILIES: dict[str, dict[str, Any]] = {
    "average": {"rules": RULES, "grids": GRIDS, "problem": problem, "keys": average_keys,
                "per_seed": ("meng_chen", "time_decay", "dfj", "dfj_self_triggered", "dfj_held")},
    "leader": {"rules": LEADER_RULES, "grids": LEADER_GRIDS, "problem": leader_problem, "keys": leader_keys, "per_seed": ("time_decay",)},
    "directed": {"rules": DIRECTED_RULES, "grids": DIRECTED_GRIDS, "problem": directed_problem, "keys": directed_keys,
                 "per_seed": DIRECTED_RULES, "gains": directed_gains},
}


def own_gains(fam: dict[str, Any], rule: str, data: dict[str, Any]) -> dict[str, Any] | None:
    """The [gains] a rule's theorem designs for itself in this family (None: the family's gain)."""
    gains = fam.get("gains")
    return None if gains is None else gains(rule, data)


def one(job: tuple[str, int, str, str, float | None, dict[str, Any]]) -> dict[str, Any]:
    family, seed, rule, column, value, keys = job
    data = FAMILIES[family]["problem"](seed)
    data["trigger"] = {"rule": rule, **keys}
    owner = column.removeprefix("reference:") if column.startswith("reference:") else rule  # continuous on a rule's own gain
    gains = own_gains(FAMILIES[family], owner, data)
    if gains is not None:  # a rule whose theorem designs its own gain
        data["gains"] = gains
    with tempfile.TemporaryDirectory() as tmp:
        r, _ = execute(run_options(engine="inprocess", quiet=True, trace="csv"), parse(data, f"seed{seed}"), Path(tmp))
        with open(Path(tmp) / "trace.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    followers = list(r.broadcasts)
    t = np.array([float(x["t"]) for x in rows])
    total = np.array([sum(float(x[f"error_{i}"]) for i in followers) for x in rows])
    iae = float(np.sum(0.5 * (total[1:] + total[:-1]) * np.diff(t)))
    conditions = (r.trigger or {}).get("conditions") or []
    return {"seed": seed, "rule": rule, "column": column, "value": value, "keys": keys, "messages": r.total_messages(),
            "state_samples": r.total_state_samples(), "input_samples": r.total_input_samples(),
            "continuous": r.continuous_broadcasts * len(followers), "iae": iae,
            "t1": r.time_to_1pct_s, "final_error": float(total[-1]), "complete": r.complete,
            "conditions_hold": all(bool(c.get("held")) for c in conditions) if conditions else None}


def spread(values: list[float], fmt: str) -> str:
    if not values:
        return "-"
    return f"{format(statistics.median(values), fmt)} [{format(min(values), fmt)}, {format(max(values), fmt)}]"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", choices=sorted(FAMILIES), default="average")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--executor", default="local", help="local (a process pool) or dask://HOST:PORT (docs/studies.md)")
    ap.add_argument("--seeds", type=int, default=10, help="seeds 1..SEEDS")
    ap.add_argument("--train", type=int, default=3, help="seeds 1..TRAIN tune; the others are reported")
    ap.add_argument("--out", type=Path, default=None, help="default bench/trigger_seeds.json (average), bench/trigger_seeds_FAMILY.json")
    ap.add_argument("--tables", action="store_true", help="print the tables of the stored runs (--out) again, without running")
    args = ap.parse_args()
    fam = FAMILIES[args.family]
    rules, grids = fam["rules"], fam["grids"]
    if args.out is None:
        args.out = ROOT / "bench" / ("trigger_seeds.json" if args.family == "average" else f"trigger_seeds_{args.family}.json")
    if args.tables:
        stored = json.loads(args.out.read_text())
        tables(stored["runs"], fam, stored["train"], stored["test"])
        return 0
    seeds = list(range(1, args.seeds + 1))
    train, test = seeds[: args.train], seeds[args.train:]
    jobs: list[tuple[str, int, str, str, float | None, dict[str, Any]]] = []
    for seed in seeds:
        data = fam["problem"](seed)
        jobs.append((args.family, seed, "continuous", "reference", None, {}))
        for rule in rules:
            if own_gains(fam, rule, data) is not None:  # continuous broadcast on the rule's own gain
                jobs.append((args.family, seed, "continuous", f"reference:{rule}", None, {}))
            point = fam["keys"](rule, data, None)
            if point is not None and seed in test:
                jobs.append((args.family, seed, rule, "theorem", None, point))
            key, values = grids[rule]
            for v in values:  # the grid on every seed: the training seeds choose, the others give the tuned column
                jobs.append((args.family, seed, rule, "grid", v, fam["keys"](rule, data, v)))
    executor = executor_named(args.executor, args.jobs)
    print(f"trigger_seeds ({args.family}): {len(jobs)} runs on {executor.name}", file=sys.stderr, flush=True)
    done = ordered_map(executor, one, jobs)
    chosen, table = tables(done, fam, train, test)
    args.out.write_text(json.dumps({"family": args.family, "seeds": seeds, "train": train, "test": test, "chosen": chosen, "table": table,
                                    "runs": [{k: v for k, v in d.items()} for d in done]}, indent=1))
    print(f"\nwritten {args.out}", file=sys.stderr)
    return 0


def tables(done: list[dict[str, Any]], fam: dict[str, Any], train: list[int], test: list[int]) -> tuple[dict[str, float | None], list[dict[str, Any]]]:
    """The tuned value of each rule (on the training seeds) and the table of the reported seeds, printed:
    messages as counts first (median [min, max]), their share of continuous broadcast beside them."""
    rules, grids = fam["rules"], fam["grids"]
    ref = {d["seed"]: d for d in done if d["rule"] == "continuous" and d["column"] == "reference"}
    own = {(d["seed"], d["column"].removeprefix("reference:")): d for d in done if d["column"].startswith("reference:")}
    for d in done:  # IAE against continuous broadcast on the same gain: the family's, or the rule's own
        base = own.get((d["seed"], d["rule"]), ref[d["seed"]]) if d["rule"] != "continuous" else d
        d["share"] = d["messages"] / d["continuous"]
        d["iae_ratio"] = d["iae"] / base["iae"] if base["iae"] > 0 else math.nan
    chosen: dict[str, float | None] = {}
    for rule in rules:
        best: tuple[float, float] | None = None
        for v in grids[rule][1]:
            pts = [d for d in done if d["rule"] == rule and d["column"] == "grid" and d["value"] == v and d["seed"] in train]
            if pts and all(d["complete"] and d["iae_ratio"] <= IAE_SLACK for d in pts):
                med = statistics.median(d["messages"] for d in pts)
                if best is None or med < best[0]:
                    best = (med, v)
        chosen[rule] = None if best is None else best[1]
    cont = [ref[s] for s in test]
    print(f"\n{len(test)} reported seeds ({test[0]}..{test[-1]}), tuned on {len(train)} (1..{train[-1]}); median [min, max]\n")
    print(f"continuous broadcast: {spread([d['messages'] for d in cont], '.0f')} messages, IAE {spread([d['iae'] for d in cont], '.3g')}, "
          f"time to 1% {spread([d['t1'] for d in cont if d['t1'] is not None], '.3g')} s\n")
    for rule in sorted({r for _s, r in own}):
        mine = [own[s, rule] for s in test if (s, rule) in own]
        unreached = sum(d["t1"] is None for d in mine)
        print(f"continuous broadcast on {rule}'s own gain: IAE {spread([d['iae'] for d in mine], '.3g')} "
              f"({spread([d['iae'] / ref[d['seed']]['iae'] for d in mine], '.3g')} times the family gain's), time to 1% "
              f"{spread([d['t1'] for d in mine if d['t1'] is not None], '.3g')} s" + (f" ({unreached} of {len(mine)} never)" if unreached else "")
              + "; the rule's IAE below is against this run\n")
    print("| rule | point | parameter | messages | share of continuous | state samples (share) | inputs (share) | IAE / continuous "
          "| time to 1% s | final error | conditions hold |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    table = []
    for rule in rules:
        key = grids[rule][0]
        for column in ("theorem", "tuned"):
            if column == "theorem":
                pts = [d for d in done if d["rule"] == rule and d["column"] == "theorem"]
                label = ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}" for k, v in (pts[0]["keys"].items() if pts else []))
                label = "per seed: " + label if rule in fam["per_seed"] else label
            else:
                v = chosen[rule]
                pts = [d for d in done if d["rule"] == rule and d["column"] == "grid" and d["value"] == v and d["seed"] in test] if v is not None else []
                label = "none on the grid keeps IAE within 25%" if v is None else f"{key} = {v:g}" + (" / lambda_n^2" if rule == "meng_chen" else "")
            if not pts and column == "theorem":
                continue
            unreached = sum(d["t1"] is None for d in pts)
            t1 = spread([d["t1"] for d in pts if d["t1"] is not None], ".3g") + (f" ({unreached} of {len(pts)} never)" if unreached else "")
            holds = {d["conditions_hold"] for d in pts}
            held = "yes" if holds == {True} else "no" if holds == {False} else "n/a" if holds == {None} else "mixed"
            row = {"rule": rule, "point": column, "parameter": label, "seeds": [d["seed"] for d in pts],
                   "messages": [d["messages"] for d in pts],
                   "messages_share": [d["share"] for d in pts], "state_samples_share": [d["state_samples"] / d["continuous"] for d in pts],
                   "input_samples_share": [d.get("input_samples", 0) / d["continuous"] for d in pts],
                   "iae_ratio": [d["iae_ratio"] for d in pts], "t1": [d["t1"] for d in pts], "final_error": [d["final_error"] for d in pts]}
            table.append(row)
            print(f"| {rule} | {column} | {label} | {spread(row['messages'], '.0f')} | {spread([100 * x for x in row['messages_share']], '.2f')} % | "
                  f"{spread([100 * x for x in row['state_samples_share']], '.1f')} % | {spread([100 * x for x in row['input_samples_share']], '.2f')} % | "
                  f"{spread(row['iae_ratio'], '.3f')} | {t1} | "
                  f"{spread(row['final_error'], '.2g')} | {held} |")
    return chosen, table


if __name__ == "__main__":
    raise SystemExit(main())
