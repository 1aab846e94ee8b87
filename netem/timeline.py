"""The state of every link over a run, from the scenario alone (pure): the up/down process and the
scripted faults are pure functions of the seed, the pair and the sample (netem/links.py), so figures
and recordings redraw them without a record of the run.
"""
from __future__ import annotations

from etswarm.contracts.scenario import Scenario
from etswarm.netem.links import Link


def link_states(s: Scenario) -> dict[str, list[tuple[int, str]]]:
    """For every pair that is neighbours in some graph: (sample, state) at each change."""
    pairs = sorted({(min(e), max(e)) for g in s.graphs.values() for e in g.pairs()})
    spec = s.netem
    points = {0} | {w.sample for w in s.topology.switches} | {w.start for w in spec.windows} | {w.stop for w in spec.windows}
    for (i, j) in pairs:
        ud = spec.spec(i, j).updown
        if ud is not None:
            points |= set(range(0, s.n_samples, ud.period_samples))
    out: dict[str, list[tuple[int, str]]] = {}
    for i, j in pairs:
        link = Link(i, j, spec.spec(i, j), spec.seed)
        changes: list[tuple[int, str]] = []
        for k in sorted(p for p in points if p < s.n_samples):
            if j not in s.topology.graph_at(k).neighbours(i) and i not in s.topology.graph_at(k).neighbours(j):
                state = "absent"
            elif any(w.cuts(i, j, k) for w in spec.windows) or not link.up(k):
                state = "down"
            else:
                state = "up"
            if not changes or changes[-1][1] != state:
                changes.append((k, state))
        out[f"{i}-{j}"] = changes
    return out
