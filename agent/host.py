"""The agent host role: K follower agents in one program, each keeping its own identity on the wire.

What a sample asks of it (runtime/protocol.py says when): steps 2-4 of every hosted agent on the
plant's sensing, each broadcast published on its sender's key (to netem), deliveries applied in
(receiver, sender, seq) order (step 5), and u_i(t_k) of every hosted agent sent to the plant with how
many broadcasts each sent. The same object runs in its own process over Zenoh or in-process.
"""
from __future__ import annotations

import time
from typing import Any

from etswarm.contracts.admission import Facts
from etswarm.contracts.messages import Actuate, Broadcast, Delivery, Sense
from etswarm.contracts.model import Agent, fed
from etswarm.contracts.scenario import scenario_of
from etswarm.runtime.bus import Bus, Crashed, Program
from etswarm.runtime.protocol import clock_named


class AgentHost:
    def __init__(self, bus: Bus, config: dict[str, Any]) -> None:
        self.bus = bus
        self.s = scenario_of(config)
        self.clock = clock_named(config.get("clock"))
        self.n_samples = self.s.n_samples
        self.hosts: dict[str, list[int]] = config["hosts"]
        self.dt = self.s.dt
        self.agents: dict[int, Agent] = dict(sorted(self.s.model.agents(self.s, list(config["agents"])).items()))
        self.applied = 0
        self.skipped = 0  # wall clock: sensings skipped because a newer one had arrived
        self._wiring: dict[str, dict[int, tuple[tuple[int, ...], frozenset[int]]]] = {}

    @property
    def facts(self) -> Facts:
        return Facts.of(self.s, self.hosts)

    def subscriptions(self) -> dict[str, str]:
        keys = self.bus.keys
        return {keys.sense(self.bus.name): "sense", keys.routed(): "routed", **{keys.inbox(i): "inbox" for i in self.agents}}

    def run(self) -> Program:
        return self.clock.host(self)

    def sense(self, k: int, msg: Sense, allow_gap: bool) -> list[Broadcast]:
        """Steps 2-4 of every hosted agent; publishes and returns their broadcasts of sample k."""
        graph = self.s.topology.graph_at(k)
        wiring = self._wiring.get(graph.name)
        if wiring is None:  # once per graph: who feeds and who neighbours each hosted agent
            wiring = self._wiring[graph.name] = {i: (tuple(sorted(fed(self.s, graph, i))), graph.neighbours(i)) for i in self.agents}
        key = self.bus.keys.broadcast
        sent: list[Broadcast] = []
        for i, agent in self.agents.items():
            leaders, neighbours = wiring[i]
            out = agent.sense(k, msg.states[i], {leader: msg.leaders[leader] for leader in leaders}, neighbours, allow_gap=allow_gap)
            for b in out:
                self.bus.put(key(b.sender), b, "inter_agent")
            sent += out
        return sent

    def actuate(self, k: int, sent: list[Broadcast], final: bool, only: set[int] | None = None) -> None:
        """u_i(t_k) of every hosted agent (or of `only` these), with how many broadcasts each sender
        among them sent at k."""
        counts: dict[int, int] = {}
        for b in sent:
            counts[b.sender] = counts.get(b.sender, 0) + 1
        inputs = {i: agent.control() for i, agent in self.agents.items() if only is None or i in only}
        self.bus.put(self.bus.keys.actuate(self.bus.name), Actuate(k, self.bus.name, inputs, counts, final), "actuation")

    def apply(self, deliveries: list[Delivery]) -> None:
        for d in sorted(deliveries, key=lambda d: (d.receiver, d.broadcast.sender, d.broadcast.seq)):
            self.applied += self.agents[d.receiver].receive(d)

    def cohosted(self, k: int, sent: list[Broadcast]) -> int:
        """Wall clock: deliveries due now from this host's own broadcasts of sample k to its own agents."""
        graph = self.s.topology.graph_at(k)
        return sum(1 for b in sent for j in graph.neighbours(b.sender) if j in self.agents)

    def crash_if_scripted(self, k: int) -> None:
        """netem.faults kind = "crash": the agent crashes (its process really exits)."""
        for agent_id, at in self.s.netem.crashes.items():
            if agent_id in self.agents and k >= at:
                raise Crashed(f"agent {agent_id} crashed at sample {k} (scripted fault netem.faults)")

    def report(self) -> dict[str, Any]:
        return {"cpu_s": time.process_time(), "agents": list(self.agents), "published": dict(self.bus.published),
                "applied": self.applied, "skipped_samples": self.skipped, "stale": {i: a.stale for i, a in self.agents.items()},
                "decode_errors": dict(self.bus.decode_errors), "link_drops": self.link_drops()}

    def link_drops(self) -> dict[str, dict[str, int]]:
        """Messages the hosted agents refused for a reason of their link ("j->i" -> cause -> count)."""
        out: dict[str, dict[str, int]] = {}
        for i, agent in self.agents.items():
            drops = getattr(agent, "link_drops", None)
            for sender, causes in (drops() if drops is not None else {}).items():
                out[f"{sender}->{i}"] = {cause: int(n) for cause, n in causes.items()}
        return out


def main(argv: list[str] | None = None) -> int:
    from etswarm.runtime.process import run_role

    return run_role("agent", argv, AgentHost)
