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
        for b in sorted(broadcasts, key=lambda b: (b.sender, b.seq)):
            if b.sample != sample:
                raise ValueError(f"network: broadcast of agent {b.sender} from sample {b.sample} routed at sample {sample}")
            self._fan_out(b)
        due = self._pending.pop(sample, [])
        for d in due:
            self.links[(d.broadcast.sender, d.receiver)].delivered += 1
        return sorted(due, key=lambda d: (d.receiver, d.broadcast.sender, d.broadcast.seq))

    def route_one(self, b: Broadcast) -> list[Delivery]:
        """Wall clock: route one broadcast as it arrives; returns what is due at its own sample."""
        self._fan_out(b)
        due = self._pending.pop(b.sample, [])
        for d in due:
            self.links[(d.broadcast.sender, d.receiver)].delivered += 1
        return due

    def _fan_out(self, b: Broadcast) -> None:
        for receiver in sorted(self.topology.graph_at(b.sample).neighbours(b.sender)):
            self.links[(b.sender, receiver)].sent += 1
            self._pending[b.sample].append(Delivery(receiver, b.sample, b))

    def in_flight(self) -> int:
        return sum(len(v) for v in self._pending.values())
