"""The plant role: integrates every agent's true dynamics and serves sensing to agent hosts.

What a sample asks of it (runtime/protocol.py says when): x(t_k) to every host, with the states of the
leaders that feed its agents; telemetry to the orchestrator at recorded samples; one exact step of the
model's pure plant (plant/linear.py for chapters 4 and 5) with the inputs u_i(t_k) held. The same object runs in its own process over Zenoh or
in-process.
"""
from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Mapping
from typing import Any

import numpy as np
from etswarm.contracts.capabilities import ChecksPlant, SizedInputs
from etswarm.contracts.messages import Advance, Inputs, Sense, Telemetries, Telemetry
from etswarm.contracts.model import fed_each, fed_ever
from etswarm.contracts.reports import PlantReport
from etswarm.contracts.role_config import RoleConfig
from etswarm.contracts.rows import select
from etswarm.contracts.scenario import Scenario
from etswarm.plant.tapes import InputTape
from etswarm.runtime.admission import Facts
from etswarm.runtime.bus import Bus, Program, Stopped
from etswarm.runtime.protocol import clock_named


class PlantRole:
    def __init__(self, bus: Bus, config: RoleConfig) -> None:
        self.bus = bus
        self.s: Scenario = config.parsed()
        self.clock = clock_named(config.clock)
        self.hosts: dict[str, list[int]] = {h: list(ids) for h, ids in config.hosts.items()}
        self.host_of = {i: h for h, ids in self.hosts.items() for i in ids}
        self.n_samples = self.s.n_samples
        self.dt = self.s.dt
        self.followers = self.s.followers
        self.plant = self.s.model.plant(self.s)
        self.input_size = int(self.plant.input_size) if isinstance(self.plant, SizedInputs) else 1
        self.leader_feed = 0
        self.late_samples = 0
        self.missing_inputs = 0  # wall clock: samples integrated with a held u because the new one was late
        self.max_lag_s = 0.0
        self.due: set[int] = set()  # samples at which netem holds delayed deliveries
        self.rounds = 0  # samples routed by netem
        self.received_actuation: Counter[str] = Counter()  # input messages received, per host: the receiving side's count
        self.broadcasts = 0  # broadcasts the hosts said they sent, in the samples stepped so far
        self._by_graph: dict[str, list[tuple[str, tuple[int, ...], tuple[int, ...], int]]] = {}
        # the event clock's (runtime/event_clock.py): inputs reported ahead, predictions to check, rounds
        self.sample = 0  # the sample of the plant's states
        self.tapes = {i: InputTape(i) for i in self.followers}
        self.predicted: dict[int, dict[int, np.ndarray]] = {}  # sample -> agent -> its own state as predicted
        self._predicted_at: dict[int, int] = {}
        self._round_counts: deque[tuple[int, int]] = deque()  # (sample, broadcasts) not yet counted in telemetry
        self.predictions_checked = 0

    @property
    def facts(self) -> Facts:
        return Facts.of(self.s, self.hosts, self.input_size)

    def subscriptions(self) -> dict[str, str]:
        return self.clock.plant_subscriptions(self.bus.keys)

    def run(self) -> Program:
        return self.clock.plant(self)

    def sense(self, k: int) -> None:
        """x(t_k) to every host (its agents and the leaders they are fed); telemetry at recorded samples."""
        states = self.plant.states()
        for key, ids, leaders, count in self._feeds(k):
            self.leader_feed += count
            self.bus.put(key, Sense(k, select(states, ids), select(states, leaders)), "sensing")
        if k % self.s.record_every == 0:  # after the sensing: the hosts need it first
            self.bus.put(self.bus.keys.telemetry(), Telemetry(k, states, self.broadcasts), "telemetry")

    def _feeds(self, k: int) -> list[tuple[str, tuple[int, ...], tuple[int, ...], int]]:
        """Per host, in the graph of sample k: its key, its agents, the leaders that feed them and how many
        leader states its agents are fed (computed once per graph)."""
        graph = self.s.topology.graph_at(k)
        feeds = self._by_graph.get(graph.name)
        if feeds is None:
            feeds = self._by_graph[graph.name] = []
            for host, ids in self.hosts.items():
                each = fed_each(self.s, graph, ids)
                feeds.append((self.bus.keys.sense(host), tuple(ids), tuple(sorted(frozenset().union(*each))), sum(map(len, each))))
        return feeds

    def telemetry(self, k: int) -> None:
        self.bus.put(self.bus.keys.telemetry(), Telemetry(k, self.plant.states(), self.broadcasts), "telemetry")

    def step(self, inputs: Mapping[int, np.ndarray]) -> None:
        self.plant.step(inputs)

    # -- the event clock (runtime/event_clock.py) ------------------------------------------------------
    def sense_all(self) -> None:
        """x(0) to every host, with every leader that feeds its agents in any graph (their replicas start there)."""
        states = self.plant.states()
        for host, ids in self.hosts.items():
            leaders = sorted(set().union(*(fed_ever(self.s, i) for i in ids)))
            self.leader_feed += len(leaders)
            self.bus.put(self.bus.keys.sense(host), Sense(0, {i: states[i] for i in ids}, {j: states[j] for j in leaders}), "sensing")

    def take_inputs(self, msg: Inputs) -> None:
        """A host's report: its agents' inputs from where they moved, and their predicted states."""
        for i, (since, rows) in msg.inputs.items():
            self.tapes[i].write(since, rows)
            old = self._predicted_at.pop(i, None)
            if old is not None and old > since:  # the agent came back before that event: void
                self.predicted.get(old, {}).pop(i, None)
        for i, (k, x) in msg.predicted.items():
            self.predicted.setdefault(k, {})[i] = x
            self._predicted_at[i] = k

    def advance(self, msg: Advance) -> None:
        """Step the true states up to the round's sample (every input before it is final), with the telemetry
        of the recorded samples on the way in one message; check the predictions of that sample."""
        k = min(msg.sample, self.n_samples)
        every, items = self.s.record_every, []
        while self.sample < k:
            s = self.sample
            while self._round_counts and self._round_counts[0][0] < s:
                self.broadcasts += self._round_counts.popleft()[1]
            if s % every == 0:
                items.append(Telemetry(s, self.plant.states(), self.broadcasts))
            self.plant.step({i: tape.read(s) for i, tape in self.tapes.items()})
            self.sample += 1
        checks = self.predicted.pop(k, {})
        states = self.plant.states() if checks else {}
        for i, x in checks.items():
            if self._predicted_at.get(i) == k:  # (a report that arrived before this round may point further already)
                del self._predicted_at[i]
            true = states[i]
            if not np.array_equal(true, x):
                raise Stopped(f"plant: agent {i} predicted its state at sample {k} as {x.tolist()}, the plant has {true.tolist()} "
                              f"(largest difference {float(np.max(np.abs(true - x))):.3g}): the event clock is not exact here")
            self.predictions_checked += 1
        if msg.sample >= self.n_samples:
            self.broadcasts += sum(c for _, c in self._round_counts)
            self._round_counts.clear()
            items.append(Telemetry(self.n_samples, self.plant.states(), self.broadcasts))
        else:
            self._round_counts.append((k, sum(msg.counts.values())))
        if items:
            self.bus.put(self.bus.keys.telemetry(), Telemetries(tuple(items)), "telemetry")

    def report(self) -> PlantReport:
        return PlantReport(cpu_s=time.process_time(), published=dict(self.bus.published), leader_feed=self.leader_feed,
                           rounds=self.rounds, predictions_checked=self.predictions_checked, decode_errors=dict(self.bus.decode_errors),
                           late_samples=self.late_samples, missing_inputs=self.missing_inputs, max_lag_s=self.max_lag_s,
                           checks=self.checks(), received_actuation=dict(self.received_actuation))

    def checks(self) -> dict[str, Any] | None:
        """What the model's plant checked at every sample (None: it checks nothing)."""
        return self.plant.checks() if isinstance(self.plant, ChecksPlant) else None


def main(argv: list[str] | None = None) -> int:
    from etswarm.runtime.process import run_role

    return run_role("plant", argv, PlantRole)
