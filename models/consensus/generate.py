"""Large valid scenarios of the linear consensus model for scale tests and benchmarks: `etswarm generate`.

Followers 1..N on a ring, a grid or a connected random graph; one leader (id 0) feeding every m-th
follower so that every follower has a path from it (Assumption 4.2); the chapter-4 agent
(A = [[1, 1], [0, 1]], B = [[0], [1]]); P designed from the Riccati inequality at run time (no P is
written); the estimate trigger with a given c. All draws come from the seed.
"""
from __future__ import annotations

import argparse
import math
import random
from typing import Any

from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.contracts.scenario import Scenario, parse
from etswarm.models.consensus.sampled_loop import sampled_loop

GRAPHS = ("ring", "grid", "random")
TIME_CONSTANTS = 3  # a run of this many time constants of the sampled loop: its slowest mode falls by e^3 = 20x
# Without --duration, leader edges are added until that run fits in AUTO_LONGEST_S. The agent's A has the
# eigenvalue 1 twice, so every state grows like t e^t: at 20 s the states are near 1e9 and their float64
# resolution about 1e-7; at 40 s near 1e18, where the resolution (about 100) is the error and no run converges.
AUTO_LONGEST_S = 20.0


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


def generator_options(p: argparse.ArgumentParser) -> None:
    p.description = ("Write a scenario with N followers (ids 1..N) and one leader (id 0), connected, with gains designed at "
                     "run time. The file is validated before it is written.")
    p.add_argument("--followers", type=int, required=True, metavar="N", help="number of followers (>= 1)")
    p.add_argument("--graph", choices=GRAPHS, default="ring", help="follower graph (default ring)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial states and of the random graph")
    p.add_argument("--duration", type=float, default=None,
                   help=f"seconds (default: {TIME_CONSTANTS} time constants of the sampled loop, at least 2 s, with leader edges "
                        f"added, unless --leader-every is given, until that fits in {AUTO_LONGEST_S:g} s: a run that converges)")
    p.add_argument("--dt", type=float, default=0.001, help="sampling period in seconds (default 0.001)")
    p.add_argument("--c", type=float, default=None,
                   help="given trigger threshold (default: the certified c of (4-20), whose guarantee is convergence, "
                        "not its speed: the note printed gives the loop's time constant)")
    p.add_argument("--leader-every", type=int, default=None, metavar="M",
                   help="the leader feeds followers 1, 1+M, ... (default: N/8, or fewer followers between two leader "
                        "edges where the sampled loop needs it)")


def generate(args: argparse.Namespace, source: str) -> tuple[dict[str, Any], list[str]]:
    problems = []
    if args.followers < 1:
        problems.append(Problem("--followers", args.followers, "an integer >= 1"))
    if args.leader_every is not None and args.leader_every < 1:
        problems.append(Problem("--leader-every", args.leader_every, "an integer >= 1"))
    if args.seed < 0:
        problems.append(Problem("--seed", args.seed, "an integer >= 0"))
    if problems:
        raise ScenarioError(problems)
    raw, note = stable_scenario(args, source)  # never an invalid scenario: bad --dt, --duration or --c are reported here
    lines = [f"{args.followers} followers, {len(raw['graphs']['G']['edges'])} edges, {args.graph} graph, seed {args.seed}; {note}"]
    slow = time_constant_note(parse(raw, source))
    return raw, lines + ([slow] if slow else [])


def time_constant(s: Scenario) -> tuple[float, float] | None:
    """(spectral radius, time constant in s) of the sampled loop with every follower broadcasting at
    every sample, the fastest the trigger can make it: e(k) ~ radius^k falls by a factor e every
    time constant. None when the loop is not stable."""
    d = s.model.design(s)
    hs = {name: g.follower_matrix(s.followers) for name, g in s.graphs.items()}
    radius = sampled_loop(s.params.A, s.params.B, d.K, s.dt, hs).radius
    if not 0 < radius < 1:
        return None
    return radius, -s.dt / math.log(radius)


def time_constant_note(s: Scenario) -> str | None:
    """A warning when the sampled loop decays too slowly for the run's duration: its error then cannot fall much."""
    found = time_constant(s)
    if found is None:
        return None
    radius, tau = found
    if tau <= s.duration / TIME_CONSTANTS:
        return None
    return (f"warning: the sampled loop's spectral radius is {radius:.7g}, a time constant of {tau:.3g} s against a run of "
            f"{s.duration:g} s: its slowest mode falls by a factor {math.exp(s.duration / tau):.3g} in this run even with "
            f"a broadcast at every sample, so the errors will not converge within it (longer --duration, or --leader-every "
            f"smaller, feeds the leader's state to more followers)")


def stable_scenario(args: argparse.Namespace, source: str) -> tuple[dict[str, Any], str]:
    """The scenario with a leader edge every M followers, M the largest from N/8 down whose sampled loop
    is stable at dt (models/consensus/sampled_loop.py), and c the certified one unless --c is given."""
    from etswarm.models.consensus.design import design

    every = args.leader_every or max(1, args.followers // 8)
    auto = args.duration is None
    while True:
        raw = scenario(args.followers, args.graph, args.seed, duration=2.0 if auto else args.duration, dt=args.dt,
                       c=args.c if args.c is not None else 1.0, leader_every=every)
        try:
            s = parse(raw, source)
        except ScenarioError as exc:
            if args.leader_every is not None or every == 1 or not any(p.path == "dt" for p in exc.problems):
                raise
            every = max(1, every // 2)
            continue
        if not auto:
            break
        found = time_constant(s)
        if found is None or TIME_CONSTANTS * found[1] <= AUTO_LONGEST_S or args.leader_every is not None or every == 1:
            longest = max(2.0, min(AUTO_LONGEST_S, math.ceil(TIME_CONSTANTS * found[1]))) if found is not None else 2.0
            raw["duration"] = float(longest)
            s = parse(raw, source)
            break
        every = max(1, every // 2)  # a faster loop: the leader's state fed to more followers
    certified = min(design(s).c_certified.values())
    if args.c is None:
        c = float(f"{certified:.3g}") if certified > 0 else 0.0
        raw["trigger"]["c"] = min(c, certified)
        return raw, f"leader edge every {every}, c = {raw['trigger']['c']:.3g} (the certified c){_duration_note(raw, auto)}"
    ratio = args.c / certified if certified > 0 else float("inf")
    note = f"leader edge every {every}, c = {args.c:g}{_duration_note(raw, auto)}"
    if ratio > 1:
        note += (f": {ratio:.3g}x the certified c = {certified:.3g}, so convergence is not guaranteed "
                 "(leave --c out for the certified one)")
    return raw, note


def _duration_note(raw: dict[str, Any], auto: bool) -> str:
    return (f", {raw['duration']:g} s (the default: {TIME_CONSTANTS} time constants of the sampled loop, at least 2 s, at most "
            f"{AUTO_LONGEST_S:g} s)") if auto else ""
