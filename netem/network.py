"""Routing of broadcasts over the topology of the current sample, with per-link counters.

`route(k, broadcasts)` takes every broadcast sent at sample k and returns the deliveries due at k
(SPEC 2, step 5). A broadcast goes to the sender's follower neighbours in the graph that holds at k;
deliveries are returned in a fixed order (receiver, sender, sequence) so that both engines agree.
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

from contracts.messages import Broadcast, Delivery
from contracts.topology import AgentId, Topology

Link = tuple[AgentId, AgentId]


@dataclass
class LinkCounters:
    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0

    def to_json(self) -> dict[str, int]:
        return dict(vars(self))


class Network:
    def __init__(self, topology: Topology) -> None:
        self.topology = topology
        self.links: dict[Link, LinkCounters] = defaultdict(LinkCounters)
        self._pending: dict[int, list[Delivery]] = defaultdict(list)
        self.sample = -1

    def route(self, sample: int, broadcasts: Iterable[Broadcast]) -> list[Delivery]:
        if sample <= self.sample:
            raise ValueError(f"network: sample {sample} routed after sample {self.sample}")
        self.sample = sample
        graph = self.topology.graph_at(sample)
        for b in sorted(broadcasts, key=lambda b: (b.sender, b.seq)):
            if b.sample != sample:
                raise ValueError(f"network: broadcast of agent {b.sender} from sample {b.sample} routed at sample {sample}")
            for receiver in sorted(graph.neighbours(b.sender)):
                counters = self.links[(b.sender, receiver)]
                counters.sent += 1
                self._pending[sample].append(Delivery(receiver, sample, b))
        due = self._pending.pop(sample, [])
        for d in due:
            self.links[(d.broadcast.sender, d.receiver)].delivered += 1
        return sorted(due, key=lambda d: (d.receiver, d.broadcast.sender, d.broadcast.seq))

    def in_flight(self) -> int:
        return sum(len(v) for v in self._pending.values())
