"""The agent host role: K follower agents in one program, each keeping its own identity on the wire,
computed together as the model's bank (agent/bank.py).

What a sample asks of it (runtime/protocol.py says when): steps 2-4 of every hosted agent on the
plant's sensing, each broadcast published on its sender's key (to netem), deliveries applied in
(receiver, sender, seq) order (step 5), and u_i(t_k) of every hosted agent sent to the plant with how
many broadcasts each sent. The same object runs in its own process over Zenoh or in-process.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from etswarm.agent.bank import AgentBank, ObjectBank, Wiring
from etswarm.agent.lookahead import AgentAhead, BankAhead
from etswarm.contracts.capabilities import Banks, RunsAhead, RunsBanksAhead, SensesNearby
from etswarm.contracts.columns import BroadcastColumns, DeliveryColumns
from etswarm.contracts.messages import Actuate, Ahead, Broadcast, Broadcasts, Delivery, Inputs, InputsBatch, Sense
from etswarm.contracts.model import Agent, fed_each, fed_ever
from etswarm.contracts.reports import AgentReport
from etswarm.contracts.role_config import RoleConfig
from etswarm.runtime.admission import Facts
from etswarm.runtime.bus import Bus, Crashed, Program
from etswarm.runtime.event_clock import BATCH_ROUNDS
from etswarm.runtime.protocol import clock_named


class AgentHost:
    def __init__(self, bus: Bus, config: RoleConfig) -> None:
        self.bus = bus
        self.s = config.parsed()
        self.clock = clock_named(config.clock)
        self.n_samples = self.s.n_samples
        self.hosts: dict[str, list[int]] = {h: list(ids) for h, ids in config.hosts.items()}
        self.dt = self.s.dt
        model, configs = self.s.model, list(config.agents)
        self.ids: tuple[int, ...] = tuple(sorted(int(c["id"]) for c in configs))
        self.agents: dict[int, Agent] = {}  # one object per agent (a model without banks, or one whose banks are not run ahead)
        if not isinstance(model, Banks) or (self.clock.runs_ahead and not isinstance(model, RunsBanksAhead)):
            self.agents = dict(sorted(model.agents(self.s, configs).items()))
            self.bank: AgentBank = ObjectBank(self.agents)
        else:
            self.bank = model.bank(self.s, configs)
        if tuple(self.bank.ids) != self.ids:
            raise ValueError(f"model {model.name!r}: its agents are {list(self.bank.ids)}, the host was given {list(self.ids)}")
        self.applied = 0
        self.skipped = 0  # wall clock: sensings skipped because a newer one had arrived
        self._wiring: dict[str, Wiring] = {}
        self.runners: list[BankAhead] = []  # the event clock's: the host's bank run ahead on its replica (or each agent on its own)
        self.runner_of: dict[int, BankAhead] = {}
        self.nearby = isinstance(model, SensesNearby)  # the event clock's: its agents sense others within a radius
        self._inputs: list[Inputs] = []  # the event clock's: reports to the plant not sent yet

    @property
    def facts(self) -> Facts:
        return Facts.of(self.s, self.hosts)

    def subscriptions(self) -> dict[str, str]:
        return self.clock.host_subscriptions(self.bus.keys, self.bus.name, self.ids)

    def run(self) -> Program:
        return self.clock.host(self)

    def wiring(self, k: int) -> Wiring:
        """Who feeds and who neighbours each hosted agent at sample k (computed once per graph)."""
        graph = self.s.topology.graph_at(k)
        wiring = self._wiring.get(graph.name)
        if wiring is None:
            wiring = self._wiring[graph.name] = Wiring(graph.name, tuple(tuple(sorted(f)) for f in fed_each(self.s, graph, self.ids)),
                                                       tuple(graph.neighbours(i) for i in self.ids))
        return wiring

    def sense(self, k: int, msg: Sense, allow_gap: bool) -> Sequence[Broadcast]:
        """Steps 2-4 of every hosted agent; publishes and returns their broadcasts of sample k."""
        sent = self.bank.sense(k, msg.states, msg.leaders, self.wiring(k), allow_gap=allow_gap)
        if len(sent):  # all of them in one message
            items = sent if isinstance(sent, BroadcastColumns) else tuple(sent)
            self.bus.put(self.bus.keys.broadcasts(self.bus.name), Broadcasts(k, self.bus.name, items), "inter_agent")
        return sent

    def actuate(self, k: int, sent: Sequence[Broadcast], final: bool, only: set[int] | None = None) -> None:
        """u_i(t_k) of every hosted agent (or of `only` these), with how many broadcasts each sender
        among them sent at k."""
        counts: dict[int, int] = {}
        if isinstance(sent, BroadcastColumns):
            s = sent.senders
            if (s[1:] > s[:-1]).all():  # one broadcast each (a bank sends them in ascending sender order)
                counts = dict.fromkeys(s.tolist(), 1)
            else:
                senders, times = np.unique(s, return_counts=True)
                counts = dict(zip(senders.tolist(), times.tolist(), strict=True))
        else:
            for i in (b.sender for b in sent):
                counts[i] = counts.get(i, 0) + 1
        self.bus.put(self.bus.keys.actuate(self.bus.name), Actuate(k, self.bus.name, self.bank.control(only), counts, final), "actuation")

    def apply(self, deliveries: Sequence[Delivery], bank: AgentBank | None = None) -> None:
        """Step 5 for the deliveries of this sample, in (receiver, sender, seq) order (to `bank`: the
        event clock's, run ahead)."""
        if isinstance(deliveries, DeliveryColumns):
            ordered = deliveries if deliveries.in_order() else deliveries.take(np.lexsort((deliveries.seqs, deliveries.senders, deliveries.receivers)))
        else:
            ordered = sorted(deliveries, key=lambda d: (d.receiver, d.broadcast.sender, d.broadcast.seq))  # type: ignore[assignment]
        self.applied += (self.bank if bank is None else bank).receive(ordered)

    # -- the event clock (runtime/event_clock.py) ------------------------------------------------------
    def start_ahead(self, msg: Sense) -> None:
        """Sample 0 on the plant's true states. A model that runs banks ahead (contracts/capabilities.py
        `RunsBanksAhead`): the host's agents as one bank on one replica of them and of every agent they
        are fed in any graph; any other: each agent on its own replica (the model's local_plant)."""
        states = {**msg.leaders, **msg.states}
        model = self.s.model
        fed = {i: sorted(fed_ever(self.s, i)) for i in self.ids}
        if isinstance(model, RunsBanksAhead) and isinstance(model, Banks):
            kept = set(self.ids) if self.nearby else set(self.ids).union(*fed.values())
            replica = model.bank_plant(self.s, {j: states[j] for j in sorted(kept)}, self.ids)
            self.runners = [BankAhead(self.bank, replica, self.wiring, nearby=self.nearby)]
        else:
            if not isinstance(model, RunsAhead):
                raise TypeError(f"model {model.name!r}: the event clock needs local_plant() (contracts/capabilities.py)")
            self.runners = []
            for i, agent in self.agents.items():
                kept = {i} if self.nearby else {i, *fed[i]}
                replica = model.local_plant(self.s, {j: states[j] for j in sorted(kept)}, i)
                self.runners.append(AgentAhead(agent, replica, i, self._wiring_of(i), nearby=self.nearby))
        self.runner_of = {i: r for r in self.runners for i in r.ids}
        for r in self.runners:
            if self.nearby:  # (SensesNearby: the others' true states at 0, as the plant sent them)
                r.sense_with(0, {j: states[j] for i in r.ids for j in fed[i]})
            r.start()

    def _wiring_of(self, i: int) -> Callable[[int], tuple[tuple[int, ...], frozenset[int]]]:
        a = self.ids.index(i)

        def wiring(k: int) -> tuple[tuple[int, ...], frozenset[int]]:
            w = self.wiring(k)
            return w.fed[a], w.neighbours[a]
        return wiring

    def settle(self, k: int, deliveries: list[Delivery], tight: tuple[int, ...] = (), sensed: dict[int, np.ndarray] | None = None) -> set[int]:
        """The end of round k: the banks of the receivers that ran past k come back to it, the deliveries
        are applied (step 5), and every bank that broadcast or received computes u(k) and runs ahead
        again. `tight` (SensesNearby): agents that may be within the radius of another at k; their banks
        sense k again with the true states `sensed` where they had NaN for one of them, and run ahead by
        one sample only. Returns the agents of the banks that moved."""
        mine: dict[BankAhead, list[Delivery]] = {}
        for d in deliveries:
            mine.setdefault(self.runner_of[d.receiver], []).append(d)
        close = {self.runner_of[i] for i in tight}
        moved: set[int] = set()
        for r in self.runners:
            if r not in mine and r not in close and r.at != k:
                continue
            if r in close and sensed:
                r.sense_with(k, sensed)
            if r.at > k or (r in close and r.at == k and not r.unknown_at.isdisjoint(sensed or ())):
                r.rewind(k)
            self.apply(mine.get(r, []), r.bank)
            r.commit()
            r.run_ahead(self.n_samples, tight=r in close)
            moved.update(r.ids)
        return moved

    def answer(self, k: int, asks: tuple[int, ...]) -> None:
        """Netem needs the true states at sample k of agents `asks` (SensesNearby: another agent broadcast
        close to them): their banks come back to k (they ran past it) and the states there go to netem."""
        for r in {self.runner_of[i] for i in asks}:
            if r.at > k:
                r.rewind(k)
        name = self.bus.name
        self.bus.put(self.bus.keys.ahead(name), Ahead(k, name, k, (), {i: self.runner_of[i].state(i) for i in asks}), "barrier")

    def report_ahead(self, after: int, moved: set[int]) -> None:
        """Where the agents stand: to netem their earliest next event with its broadcasts, to the plant
        the inputs of those that moved up to their next event and their states there."""
        runners, n, keys, name = self.runners, self.n_samples, self.bus.keys, self.bus.name
        nxt = min(r.at for r in runners)
        there = [r for r in runners if r.at == nxt]
        broadcasts = tuple(b for r in there for b in r.out)
        states = {i: r.state(i) for r in there for i in r.ids} if self.nearby and nxt < n else {}
        self.bus.put(keys.ahead(name), Ahead(after, name, nxt, broadcasts, states), "barrier")
        of = self.runner_of
        inputs = {i: (of[i].committed, of[i].inputs_of(i)) for i in sorted(moved) if of[i].committed >= 0}
        predicted = {i: (of[i].at, of[i].state(i)) for i in sorted(moved) if 0 < of[i].at < n and of[i].predicts}
        self._inputs.append(Inputs(after, name, inputs, predicted))
        if len(self._inputs) >= BATCH_ROUNDS:
            self.flush_inputs()

    def flush_inputs(self) -> None:
        """The reports to the plant gathered so far, in one message (the plant is off the critical path)."""
        if self._inputs:
            self.bus.put(self.bus.keys.actuate(self.bus.name), InputsBatch(self.bus.name, tuple(self._inputs)), "actuation")
            self._inputs.clear()

    def cohosted(self, k: int, sent: Sequence[Broadcast]) -> int:
        """Wall clock: deliveries due now from this host's own broadcasts of sample k to its own agents."""
        graph = self.s.topology.graph_at(k)
        ids = set(self.ids)
        return sum(1 for b in sent for j in graph.receivers(b.sender) if j in ids)

    def crash_if_scripted(self, k: int) -> None:
        """netem.faults kind = "crash": the agent crashes (its process really exits)."""
        for agent_id, at in self.s.netem.crashes.items():
            if agent_id in self.ids and k >= at:
                raise Crashed(f"agent {agent_id} crashed at sample {k} (scripted fault netem.faults)")

    def report(self) -> AgentReport:
        return AgentReport(cpu_s=time.process_time(), agents=tuple(self.ids), published=dict(self.bus.published),
                           applied=self.applied, skipped_samples=self.skipped,
                           samples_run_ahead=sum(r.samples_run for r in self.runners) if self.runners else None,
                           samples_rewound=sum(r.rewound for r in self.runners) if self.runners else None,
                           stale={i: n for b in self._banks() for i, n in b.stale().items()}, decode_errors=dict(self.bus.decode_errors),
                           link_drops={link: causes for b in self._banks() for link, causes in b.link_drops().items()})

    def _banks(self) -> list[AgentBank]:
        """The host's banks (on the event clock, the ones run ahead: a rewind replaces a bank)."""
        return [r.bank for r in self.runners] or [self.bank]


def main(argv: list[str] | None = None) -> int:
    from etswarm.runtime.process import run_role

    return run_role("agent", argv, AgentHost)
