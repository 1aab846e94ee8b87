"""The network-emulation role: every inter-agent message passes through it.

It routes each broadcast with the pure Network (netem/network.py) over the topology of its sample and
publishes one delivery per link on its receiver's key; runtime/protocol.py says when (on the virtual
clock, only at the samples the plant calls a round for; on the wall clock, as each broadcast arrives).
It notes every broadcast it receives: the run's record of events comes from here, in both engines.
"""
from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from etswarm.contracts.capabilities import SensesNearby
from etswarm.contracts.columns import BroadcastColumns
from etswarm.contracts.events import FROM_MESSAGE_CODES, EventLog
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.reports import NetemReport
from etswarm.contracts.role_config import RoleConfig
from etswarm.netem.network import COLUMNS_FROM, Network
from etswarm.runtime.admission import Facts
from etswarm.runtime.bus import Bus, Program
from etswarm.runtime.protocol import clock_named
from etswarm.runtime.proximity import Nearness


class NetemRole:
    def __init__(self, bus: Bus, config: RoleConfig) -> None:
        self.bus = bus
        self.s = config.parsed()
        self.clock = clock_named(config.clock)
        self.n_samples = self.s.n_samples
        self.hosts: dict[str, list[int]] = {h: list(ids) for h, ids in config.hosts.items()}
        self.host_of = {i: h for h, ids in self.hosts.items() for i in ids}
        self.host_names = sorted(self.hosts)
        self.host_codes = np.full(max(self.host_of, default=0) + 1, -1, dtype=np.int64)
        for code, host in enumerate(self.host_names):
            self.host_codes[list(self.hosts[host])] = code
        self.network = Network(self.s.topology, self.s.netem, self.clock.delays_in)
        self.seen = EventLog()  # every broadcast routed (the wall clock: received): sample, sender, kind, seq
        self.held: dict[int, dict[str, Sequence[Broadcast]]] = {}  # the virtual clock's: received, not routed yet
        model = self.s.model  # the event clock's, for agents that sense each other within a radius
        self.nearness = (Nearness(model.proximity(self.s), self.s.followers, model.state_size(self.s.params))
                         if self.clock.runs_ahead and isinstance(model, SensesNearby) else None)

    @property
    def facts(self) -> Facts:
        return Facts.of(self.s, self.hosts)

    def subscriptions(self) -> dict[str, str]:
        return self.clock.netem_subscriptions(self.bus.keys)

    def run(self) -> Program:
        return self.clock.netem(self)

    def received(self, b: Broadcast) -> Broadcast:
        """A broadcast off the bus, noted for the record of events."""
        self.seen.append(b.sample, b.sender, b.kind, b.seq)
        return b

    def received_all(self, items: Sequence[Broadcast]) -> Sequence[Broadcast]:
        """A host's broadcasts of one sample off the bus, noted for the record of events (columns stay columns)."""
        if isinstance(items, BroadcastColumns) and len(items) >= COLUMNS_FROM:
            self.seen.extend(np.full(len(items), items.sample), items.senders, FROM_MESSAGE_CODES[items.kinds], items.seqs)
            return items
        for b in items:
            self.received(b)
        return items

    def publish(self, deliveries: list[Delivery]) -> None:
        key = self.bus.keys.inbox
        for d in deliveries:
            self.bus.put(key(d.receiver), d, "inter_agent")

    def report(self) -> NetemReport:
        return NetemReport(cpu_s=time.process_time(), published=dict(self.bus.published),
                           links={f"{a}->{b}": c.report() for (a, b), c in sorted(self.network.links.items())},
                           decode_errors=dict(self.bus.decode_errors), events=self.seen.sorted().packed())


def main(argv: list[str] | None = None) -> int:
    from etswarm.runtime.process import run_role

    return run_role("netem", argv, NetemRole)
