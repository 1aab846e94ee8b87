"""The plant role: integrates every agent's true dynamics and serves sensing to agent hosts.

What a sample asks of it (runtime/protocol.py says when): x(t_k) to every host, with the states of the
leaders that feed its agents; telemetry to the orchestrator at recorded samples; one exact step of the
model's pure plant (plant/linear.py for chapters 4 and 5) with the inputs u_i(t_k) held. The same object runs in its own process over Zenoh or
in-process.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from etswarm.contracts.admission import Facts
from etswarm.contracts.messages import Sense, Telemetry
from etswarm.contracts.model import fed
from etswarm.contracts.scenario import Scenario, scenario_of
from etswarm.runtime.bus import Bus, Program
from etswarm.runtime.protocol import clock_named


class PlantRole:
    def __init__(self, bus: Bus, config: dict[str, Any]) -> None:
        self.bus = bus
        self.s: Scenario = scenario_of(config)
        self.clock = clock_named(config.get("clock"))
        self.hosts: dict[str, list[int]] = {h: list(ids) for h, ids in config["hosts"].items()}
        self.host_of = {i: h for h, ids in self.hosts.items() for i in ids}
        self.n_samples = self.s.n_samples
        self.dt = self.s.dt
        self.followers = self.s.followers
        self.plant = self.s.model.plant(self.s)
        self.input_size = int(getattr(self.plant, "input_size", 1))
        self.leader_feed = 0
        self.late_samples = 0
        self.missing_inputs = 0  # wall clock: samples integrated with a held u because the new one was late
        self.max_lag_s = 0.0
        self.due: set[int] = set()  # samples at which netem holds delayed deliveries
        self.rounds = 0  # samples routed by netem
        self.broadcasts = 0  # broadcasts the hosts said they sent, in the samples stepped so far
        self._by_graph: dict[str, list[tuple[str, list[int], list[int], int]]] = {}

    @property
    def facts(self) -> Facts:
        return Facts.of(self.s, self.hosts, self.input_size)

    def subscriptions(self) -> dict[str, str]:
        keys = self.bus.keys
        return {keys.actuate_all(): "actuate", keys.routed(): "routed"}

    def run(self) -> Program:
        return self.clock.plant(self)

    def sense(self, k: int) -> None:
        """x(t_k) to every host (its agents and the leaders they are fed); telemetry at recorded samples."""
        states = self.plant.states()
        for key, ids, leaders, count in self._feeds(k):
            self.leader_feed += count
            self.bus.put(key, Sense(k, {i: states[i] for i in ids}, {j: states[j] for j in leaders}), "sensing")
        if k % self.s.record_every == 0:  # after the sensing: the hosts need it first
            self.bus.put(self.bus.keys.telemetry(), Telemetry(k, states, self.broadcasts), "telemetry")

    def _feeds(self, k: int) -> list[tuple[str, list[int], list[int], int]]:
        """Per host, in the graph of sample k: its key, its agents, the leaders that feed them and how many
        leader states its agents are fed (computed once per graph)."""
        graph = self.s.topology.graph_at(k)
        feeds = self._by_graph.get(graph.name)
        if feeds is None:
            feeds = self._by_graph[graph.name] = [
                (self.bus.keys.sense(host), ids, sorted({j for i in ids for j in fed(self.s, graph, i)}),
                 sum(len(fed(self.s, graph, i)) for i in ids)) for host, ids in self.hosts.items()]
        return feeds

    def telemetry(self, k: int) -> None:
        self.bus.put(self.bus.keys.telemetry(), Telemetry(k, self.plant.states(), self.broadcasts), "telemetry")

    def step(self, inputs: dict[int, np.ndarray]) -> None:
        self.plant.step(inputs)

    def report(self) -> dict[str, Any]:
        return {"cpu_s": time.process_time(), "published": dict(self.bus.published), "leader_feed": self.leader_feed,
                "rounds": self.rounds, "decode_errors": dict(self.bus.decode_errors), "late_samples": self.late_samples,
                "missing_inputs": self.missing_inputs, "max_lag_s": self.max_lag_s, "checks": self.checks()}

    def checks(self) -> dict[str, Any] | None:
        """What the model's plant checked at every sample (None: it checks nothing)."""
        checks = getattr(self.plant, "checks", None)
        return checks() if checks is not None else None


def main(argv: list[str] | None = None) -> int:
    from etswarm.runtime.process import run_role

    return run_role("plant", argv, PlantRole)
