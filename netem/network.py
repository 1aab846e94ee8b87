"""Routing of broadcasts over the topology of the current sample, through the link model.

`route(k, broadcasts)` takes every broadcast sent at sample k and returns the deliveries due at k
(docs/semantics.md, step 5), including delayed ones sent earlier. A broadcast goes to the sender's follower
neighbours in the graph that holds at k; each copy then meets its link (netem/links.py): a scripted
fault, the up/down process, loss, duplication, delay. Deliveries come out in a fixed order (receiver,
sender, sequence) so that both engines agree.
"""
from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from etswarm.contracts.columns import BroadcastColumns, DeliveryColumns
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.netem_spec import NetemSpec
from etswarm.contracts.topology import AgentId, Topology
from etswarm.netem.links import Link, LinkCounters

LinkKey = tuple[AgentId, AgentId]


COLUMNS_FROM = 8  # broadcasts in a round from which arrays beat one object per delivery (about 60 us of numpy calls a round)


@dataclass
class _Fan:
    indptr: np.ndarray  # sender id -> its receivers indices[indptr[i]:indptr[i + 1]], ascending
    indices: np.ndarray
    perfect: np.ndarray  # sender id -> every link of it has nothing to emulate
    routed: np.ndarray  # sender id -> broadcasts routed as columns, not yet in the link counters


def _order(d: Delivery) -> tuple[AgentId, AgentId, int]:
    return (d.receiver, d.broadcast.sender, d.broadcast.seq)


class Network:
    def __init__(self, topology: Topology, spec: NetemSpec | None = None, delays_in: str = "samples") -> None:
        self.topology = topology
        if delays_in not in ("samples", "seconds"):
            raise ValueError(f"delays_in {delays_in!r}: expected 'samples' (netem.delay) or 'seconds' (delay_ms, jitter_ms)")
        self.delays_in = delays_in  # samples: the lock-step clock's delays (delay); seconds: a paced clock's (delay_ms, jitter_ms)
        self.spec = spec or NetemSpec()
        self._links: dict[LinkKey, LinkCounters] = defaultdict(LinkCounters)
        self._fans: dict[str, _Fan] = {}  # per graph: every sender's receivers, whether its links are all perfect, its count
        self._state: dict[LinkKey, Link] = {}
        self._pending: dict[int, list[Delivery]] = defaultdict(list)
        self.sample = -1
        self._perfect: dict[LinkKey, bool] = {}  # links with nothing to emulate: no draw, no delay
        self._receivers: dict[tuple[str, AgentId], tuple[AgentId, ...]] = {}  # (graph, sender) -> its neighbours, ascending

    def link(self, sender: AgentId, receiver: AgentId) -> Link:
        key = (sender, receiver)
        state = self._state.get(key)
        if state is None:
            state = self._state[key] = Link(sender, receiver, self.spec.spec(sender, receiver), self.spec.seed)
        return state

    def route(self, sample: int, broadcasts: Iterable[Broadcast]) -> list[Delivery]:
        if sample <= self.sample:
            raise ValueError(f"network: sample {sample} routed after sample {self.sample}")
        self.sample = sample
        graph = self.topology.graph_at(sample)
        now: list[Delivery] = []  # due at this sample, from links with something to emulate
        quick: list[Delivery] = []  # from senders whose every link is perfect: counted by fan-out
        ordered = sorted(broadcasts, key=lambda b: (b.sender, b.seq))
        fan = self._fan_table(graph.name, max((b.sender for b in ordered), default=-1))
        for b in ordered:
            if b.sample != sample:
                raise ValueError(f"network: broadcast of agent {b.sender} from sample {b.sample} routed at sample {sample}")
            if fan.perfect[b.sender]:
                fan.routed[b.sender] += 1
                quick += [Delivery(r, sample, b) for r in self._receivers_of(graph.name, b.sender)]
                continue
            for d, _seconds in self._fan_out(b):
                (now if d.due == sample else self._pending[d.due]).append(d)
        now += self._pending.pop(sample, [])
        for d in now:
            self._links[(d.broadcast.sender, d.receiver)].delivered += 1
        if not now:
            return sorted(quick, key=_order) if len(quick) > 1 else quick
        return sorted(quick + now, key=_order)

    @property
    def links(self) -> dict[LinkKey, LinkCounters]:
        """What each directed link carried so far (sent, delivered, dropped by cause, delayed, duplicated)."""
        for name, fan in self._fans.items():  # broadcasts routed on all-perfect links, counted per sender
            for sender in np.flatnonzero(fan.routed).tolist():
                count = int(fan.routed[sender])
                for receiver in self._receivers[name, sender]:
                    counters = self._links[(sender, receiver)]
                    counters.sent += count
                    counters.delivered += count
            fan.routed[:] = 0
        return self._links

    def _receivers_of(self, graph: str, sender: AgentId) -> tuple[AgentId, ...]:
        receivers = self._receivers.get((graph, sender))
        if receivers is None:
            receivers = self._receivers[graph, sender] = tuple(sorted(self.topology.graphs[graph].receivers(sender)))
        return receivers

    def route_batches(self, sample: int, batches: Sequence[Sequence[Broadcast]]) -> Sequence[Delivery]:
        """`route` for the broadcasts of sample k as the hosts sent them, one batch per host. When every
        batch is columns (contracts/columns.py), nothing is delayed and every sender's links are perfect, the
        deliveries come out as columns, computed as arrays: the same deliveries, in the same order, with the
        same counts as `route` gives them as objects."""
        if (batches and not self._pending and not self.spec.windows and all(isinstance(b, BroadcastColumns) for b in batches)
                and sum(map(len, batches)) >= COLUMNS_FROM):
            columns = self._route_columns(sample, batches)  # type: ignore[arg-type]
            if columns is not None:
                return columns
        return self.route(sample, [b for batch in batches for b in batch])

    def _route_columns(self, sample: int, batches: Sequence[BroadcastColumns]) -> DeliveryColumns | None:
        if sample <= self.sample:
            raise ValueError(f"network: sample {sample} routed after sample {self.sample}")
        wrong = next((b for b in batches if b.sample != sample), None)
        if wrong is not None:
            raise ValueError(f"network: broadcasts of agents {wrong.senders.tolist()[:8]} from sample {wrong.sample} routed at sample {sample}")
        senders = np.concatenate([b.senders for b in batches]) if len(batches) > 1 else batches[0].senders
        graph = self.topology.graph_at(sample)
        fan = self._fan_table(graph.name, int(senders.max(initial=-1)))
        if not fan.perfect[senders].all():
            return None
        self.sample = sample
        seqs = np.concatenate([b.seqs for b in batches]) if len(batches) > 1 else batches[0].seqs
        kinds = np.concatenate([b.kinds for b in batches]) if len(batches) > 1 else batches[0].kinds
        states = np.concatenate([b.states for b in batches]) if len(batches) > 1 else batches[0].states
        np.add.at(fan.routed, senders, 1)
        degree = fan.indptr[senders + 1] - fan.indptr[senders]
        source = np.repeat(np.arange(len(senders)), degree)  # the broadcast of each delivery
        first = np.repeat(fan.indptr[senders] - (np.cumsum(degree) - degree), degree)
        receivers = fan.indices[first + np.arange(len(source))]
        order = np.lexsort((seqs[source], senders[source], receivers))  # (receiver, sender, seq)
        source = source[order]
        due = np.full(len(source), sample, dtype=np.int64)
        return DeliveryColumns(receivers[order], senders[source], seqs[source], kinds[source], due, due, states[source])

    def _fan_table(self, graph: str, largest: int) -> _Fan:
        """Per sender id of the graph: its receivers (ascending) as a CSR table, and whether its links are all perfect."""
        fan = self._fans.get(graph)
        if fan is None or largest >= len(fan.perfect):
            size = max(largest + 1, 1 + max((max(e) for e in self.topology.graphs[graph].pairs()), default=-1))
            receivers = [self._receivers_of(graph, i) for i in range(size)]
            indptr = np.zeros(size + 1, dtype=np.int64)
            indptr[1:] = np.cumsum([len(r) for r in receivers])
            indices = np.array([j for r in receivers for j in r], dtype=np.int64)
            perfect = np.array([all(self._is_perfect((i, r)) for r in rs) for i, rs in enumerate(receivers)], dtype=bool)
            routed = np.zeros(size, dtype=np.int64)
            if fan is not None:
                routed[: len(fan.routed)] = fan.routed
            fan = self._fans[graph] = _Fan(indptr, indices, perfect, routed)
        return fan

    def route_one(self, b: Broadcast) -> list[tuple[Delivery, float]]:
        """Wall clock: route one broadcast as it arrives; (delivery, seconds to hold it) per copy."""
        out = self._fan_out(b)
        links = self.links
        for d, _ in out:
            links[(d.broadcast.sender, d.receiver)].delivered += 1
        return out

    def _is_perfect(self, key: LinkKey) -> bool:
        perfect = self._perfect.get(key)
        if perfect is None:
            perfect = self._perfect[key] = self.spec.spec(*key).perfect and not self.spec.windows
        return perfect

    def _fan_out(self, b: Broadcast) -> list[tuple[Delivery, float]]:
        out: list[tuple[Delivery, float]] = []
        for receiver in self._receivers_of(self.topology.graph_at(b.sample).name, b.sender):
            key = (b.sender, receiver)
            counters = self._links[key]
            counters.sent += 1
            if self._is_perfect(key):  # what transmit() would say without a draw: one copy, now
                out.append((Delivery(receiver, b.sample, b), 0.0))
                continue
            link = self.link(b.sender, receiver)
            cause: str | None
            if any(w.cuts(b.sender, receiver, b.sample) for w in self.spec.windows):
                cause, copies = "fault", 0
            else:
                cause, copies = link.transmit(b.sample)
            if cause is not None:
                counters.dropped += 1
                counters.dropped_by[cause] += 1
                continue
            delay = link.delay_samples() if self.delays_in == "samples" else 0
            seconds = [link.delay_seconds() if self.delays_in == "seconds" else 0.0 for _ in range(copies)]
            if delay > 0 or max(seconds) > 0:
                counters.delayed += 1
            if copies > 1:
                counters.duplicated += copies - 1
            out += [(Delivery(receiver, b.sample + delay, b), wait) for wait in seconds]
        return out

    def due_samples(self) -> list[int]:
        """The samples at which delayed deliveries are still to come out."""
        return sorted(k for k, due in self._pending.items() if due)

    def in_flight(self) -> int:
        return sum(len(v) for v in self._pending.values())
