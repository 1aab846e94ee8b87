"""The topology model: graphs, which graph holds at a sample, and who gained or lost a neighbour.

A graph holds undirected follower-follower edges (the Laplacian L, or L_1 in chapter 5) and directed
leader -> follower edges (D, or L_L). H = L + D (chapter 4) and L_F = L_1 + D (chapter 5) are the same
matrix: the follower block of the full Laplacian. A model that takes directed graphs (contracts/capabilities.py
TakesDirectedGraphs) may also have follower arcs a -> b, b hearing a (a_ba = 1, the in-neighbour convention
of Yang et al. 2016 and Li et al. 2021): then neighbours(i) are whom i hears, receivers(j) whom j's
broadcasts reach, and follower_matrix is the directed Laplacian L with L_bb = |N_b|, L_ba = -1.
"""
from __future__ import annotations

import bisect
import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

AgentId = int


@dataclass(frozen=True)
class Graph:
    name: str
    edges: frozenset[tuple[AgentId, AgentId]]  # undirected follower pairs, stored (min, max)
    leader_edges: frozenset[tuple[AgentId, AgentId]]  # (leader, follower)
    arcs: frozenset[tuple[AgentId, AgentId]] = frozenset()  # directed follower pairs (a, b): b hears a
    _neighbours: dict[AgentId, frozenset[AgentId]] = field(init=False, repr=False, compare=False)
    _receivers: dict[AgentId, frozenset[AgentId]] = field(init=False, repr=False, compare=False)
    _leaders: dict[AgentId, frozenset[AgentId]] = field(init=False, repr=False, compare=False)
    _matrices: dict[tuple[AgentId, ...], np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        nbrs: dict[AgentId, set[AgentId]] = {}
        hear: dict[AgentId, set[AgentId]] = {}
        for i, j in self.edges:
            nbrs.setdefault(i, set()).add(j)
            nbrs.setdefault(j, set()).add(i)
            hear.setdefault(i, set()).add(j)
            hear.setdefault(j, set()).add(i)
        for a, b in self.arcs:
            nbrs.setdefault(b, set()).add(a)
            hear.setdefault(a, set()).add(b)
        leads: dict[AgentId, set[AgentId]] = {}
        for leader, follower in self.leader_edges:
            leads.setdefault(follower, set()).add(leader)
        object.__setattr__(self, "_neighbours", {k: frozenset(v) for k, v in nbrs.items()})
        object.__setattr__(self, "_receivers", {k: frozenset(v) for k, v in hear.items()})
        object.__setattr__(self, "_leaders", {k: frozenset(v) for k, v in leads.items()})
        object.__setattr__(self, "_matrices", {})

    @classmethod
    def from_pairs(cls, name: str, edges: Iterable[Sequence[int]], leader_edges: Iterable[Sequence[int]],
                   arcs: Iterable[Sequence[int]] = ()) -> Graph:
        return cls(name, frozenset((min(i, j), max(i, j)) for i, j in edges),
                   frozenset((int(a), int(b)) for a, b in leader_edges), frozenset((int(a), int(b)) for a, b in arcs))

    @property
    def directed(self) -> bool:
        return bool(self.arcs)

    def neighbours(self, agent: AgentId) -> frozenset[AgentId]:
        """Follower neighbours N_i (N_Fi in chapter 5): the followers agent i hears (its in-neighbours)."""
        return self._neighbours.get(agent, frozenset())

    def receivers(self, agent: AgentId) -> frozenset[AgentId]:
        """The followers that hear agent `agent` (its out-neighbours): where netem routes its broadcasts.
        The same as neighbours() on an undirected graph."""
        return self._receivers.get(agent, frozenset())

    def pairs(self) -> list[tuple[AgentId, AgentId]]:
        """Every follower link as (sender, receiver), both directions of each edge and each arc once, ascending."""
        return sorted({*self.edges, *((j, i) for i, j in self.edges), *self.arcs})

    def leaders_of(self, agent: AgentId) -> frozenset[AgentId]:
        """Leader neighbours (d_i = 1 for leader 0 in chapter 4, N_Li in chapter 5)."""
        return self._leaders.get(agent, frozenset())

    def follower_matrix(self, followers: Sequence[AgentId]) -> np.ndarray:
        """H = L + D (4.2), equal to L_F = L_1 + D (5.1.1), rows in the order of `followers`: made once
        per order and read-only (the design and the checks ask for it many times; at N = 1024 each
        request cost a matrix and the hash of its 8 MB to find its eigenvalues again)."""
        key = tuple(followers)
        made = self._matrices.get(key)
        if made is None:
            made = self._matrices[key] = self._follower_matrix(key)
            made.flags.writeable = False
        return made

    def _follower_matrix(self, followers: Sequence[AgentId]) -> np.ndarray:
        index = {a: k for k, a in enumerate(followers)}
        h = np.zeros((len(followers), len(followers)))
        for i, j in self.edges:
            a, b = index[i], index[j]
            h[a, b] -= 1.0
            h[b, a] -= 1.0
            h[a, a] += 1.0
            h[b, b] += 1.0
        for i, j in self.arcs:  # j hears i: row j gains |N_j| and -a_ji
            a, b = index[i], index[j]
            h[b, a] -= 1.0
            h[b, b] += 1.0
        for _leader, follower in self.leader_edges:
            a = index[follower]
            h[a, a] += 1.0
        return h

    def reachable(self, starts: Iterable[AgentId]) -> frozenset[AgentId]:
        """Every agent with a path of follower edges (and arcs, along them) from one of `starts` (themselves included)."""
        reached = set(starts)
        frontier = list(reached)
        while frontier:
            node = frontier.pop()
            for other in self.receivers(node):
                if other not in reached:
                    reached.add(other)
                    frontier.append(other)
        return frozenset(reached)

    def unreached_followers(self, followers: Sequence[AgentId]) -> list[AgentId]:
        """Followers with no path from any leader (Assumptions 4.2, 4.4, 5.2)."""
        reached = self.reachable(f for _, f in self.leader_edges)
        return [f for f in followers if f not in reached]


@dataclass(frozen=True)
class Switch:
    sample: int
    graph: str


@dataclass(frozen=True)
class NeighbourChange:
    gained: frozenset[AgentId]
    lost: frozenset[AgentId]


class Topology:
    """Which graph holds at sample k: a piecewise-constant switching signal sigma on the samples."""

    def __init__(self, graphs: dict[str, Graph], switches: Sequence[Switch]) -> None:
        if not switches or switches[0].sample != 0:
            raise ValueError("a topology needs a switch at sample 0")
        self.graphs = graphs
        self.switches = tuple(switches)
        self._by_sample = {s.sample: s.graph for s in self.switches}
        self._starts = [s.sample for s in self.switches]

    def graph_at(self, sample: int) -> Graph:
        pos = bisect.bisect_right(self._starts, sample) - 1
        return self.graphs[self.switches[pos].graph]

    def switches_at(self, sample: int) -> bool:
        """True when sigma switches at t_k (k > 0) to a different graph."""
        if sample == 0 or sample not in self._by_sample:
            return False
        return self.graph_at(sample - 1).name != self._by_sample[sample]

    def change(self, agent: AgentId, sample: int) -> NeighbourChange:
        """Who agent gained or lost as a follower neighbour at sample (empty when nothing switched)."""
        if not self.switches_at(sample):
            return NeighbourChange(frozenset(), frozenset())
        before = self.graph_at(sample - 1).neighbours(agent)
        after = self.graph_at(sample).neighbours(agent)
        return NeighbourChange(after - before, before - after)


def random_switches(graph_names: Sequence[str], n_samples: int, dwell_min: int, dwell_max: int,
                    seed: int, initial: str | None = None) -> list[Switch]:
    """Arbitrary switching with dwell time (Assumption 4.5): mu < t_{q+1} - t_q < T, in samples.

    Each dwell is drawn uniformly from the whole samples strictly between dwell_min and dwell_max,
    each next graph uniformly from the graphs other than the current one. One seed, one sequence.
    """
    rng = random.Random(seed)
    names = list(graph_names)
    current = initial if initial is not None else names[0]
    switches = [Switch(0, current)]
    sample = 0
    while True:
        sample += rng.randint(dwell_min + 1, dwell_max - 1)
        if sample >= n_samples:
            return switches
        current = rng.choice([g for g in names if g != current]) if len(names) > 1 else current
        switches.append(Switch(sample, current))
