"""Large valid scenarios for scale tests and benchmarks: `etswarm generate`.

Followers 1..N on a ring, a grid or a connected random graph; one leader (id 0) feeding every m-th
follower so that every follower has a path from it (Assumption 4.2); the chapter-4 agent
(A = [[1, 1], [0, 1]], B = [[0], [1]]); P designed from the Riccati inequality at run time (no P is
written); the estimate trigger with a given c. All draws come from the seed.
"""
from __future__ import annotations

import math
import random
from typing import Any

GRAPHS = ("ring", "grid", "random")


def edges_for(kind: str, n: int, rng: random.Random) -> list[list[int]]:
    ids = list(range(1, n + 1))
    if kind == "ring":
        if n == 1:
            return []
        if n == 2:
            return [[1, 2]]
        return [[ids[k], ids[(k + 1) % n]] for k in range(n)]
    if kind == "grid":
        rows = int(math.isqrt(n))
        while n % rows:
            rows -= 1
        cols = n // rows
        out = []
        for r in range(rows):
            for c in range(cols):
                node = 1 + r * cols + c
                if c + 1 < cols:
                    out.append([node, node + 1])
                if r + 1 < rows:
                    out.append([node, node + cols])
        return out
    if kind == "random":
        # a random spanning tree (connected), then extra edges up to an average degree of about 4
        order = ids[:]
        rng.shuffle(order)
        chosen = {(min(order[k], j), max(order[k], j)) for k in range(1, n) for j in [order[rng.randrange(k)]]}
        target = min(2 * n, n * (n - 1) // 2)
        while len(chosen) < target:
            a, b = rng.sample(ids, 2)
            chosen.add((min(a, b), max(a, b)))
        return [list(e) for e in sorted(chosen)]
    raise ValueError(f"graph {kind!r}: expected one of {', '.join(GRAPHS)}")


def _every(m: int) -> str:
    """"every follower", "every 2nd follower", "every 11th follower", ..."""
    if m == 1:
        return "every follower"
    suffix = "th" if 10 <= m % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(m % 10, "th")
    return f"every {m}{suffix} follower"


def scenario(n: int, kind: str, seed: int, *, duration: float = 2.0, dt: float = 0.001, c: float = 0.05,
             leader_every: int | None = None) -> dict[str, Any]:
    rng = random.Random(seed)
    every = leader_every or max(1, n // 8)
    agents: list[dict[str, Any]] = [{"id": 0, "role": "leader", "x0": [1.0, 1.0]}]
    for i in range(1, n + 1):
        agents.append({"id": i, "role": "follower", "x0": [round(rng.uniform(-10, 10), 3), round(rng.uniform(-10, 10), 3)]})
    return {
        "name": f"generated_{kind}_{n}",
        "description": f"{n} followers on a {kind} graph, leader 0 feeding {_every(every)}, seed {seed}",
        "dt": dt,
        "duration": duration,
        "seed": seed,
        "dynamics": {"A": [[1.0, 1.0], [0.0, 1.0]], "B": [[0.0], [1.0]]},
        "agents": agents,
        "graphs": {"G": {"edges": edges_for(kind, n, rng), "leader_edges": [[0, i] for i in range(1, n + 1, every)]}},
        "trigger": {"rule": "estimate", "threshold": "given", "c": c, "sigma": 0.9},
    }
