"""The plant process: integrates every agent's true dynamics and serves sensing to agent hosts.

Virtual clock: at sample k it publishes x(t_k) to every host, waits for the u_i(t_k) of all hosts,
then steps the pure LinearPlant. Wall clock: it paces the samples at 1/dt and holds the last u_i
received from each follower (zero-order hold), counting the samples that ran late.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from contracts import wire
from contracts.scenario import Scenario, parse
from contracts.transport import Shell, Stopped
from plant.linear import LinearPlant


class PlantProcess:
    def __init__(self, shell: Shell, config: dict[str, Any]) -> None:
        self.shell = shell
        self.s: Scenario = parse(config["scenario"], "<from orchestrator>", check=False)
        self.hosts: dict[str, list[int]] = {h: list(ids) for h, ids in config["hosts"].items()}
        self.clock: str = config.get("clock", "virtual")
        self.plant = LinearPlant(self.s.A, self.s.B, self.s.dt, self.s.initial_states(), self.s.followers)
        self.leader_feed = 0
        self.late_samples = 0
        self.missing_inputs = 0  # wall clock: samples integrated with a held u because the new one was late
        self.max_lag_s = 0.0

    def serve(self) -> int:
        return self.shell.serve({self.shell.keys.actuate_all(): "actuate"}, self._run, self._report)

    def _run(self) -> None:
        if self.clock == "wall":
            self._run_wall()
        else:
            self._run_virtual()
        self._telemetry(self.s.n_samples)

    # -- one sample's sensing ------------------------------------------------------------------------
    def _sense(self, k: int) -> None:
        states = self.plant.states()
        if k % self.s.record_every == 0:
            self._telemetry(k, states)
        graph = self.s.topology.graph_at(k)
        for host, ids in self.hosts.items():
            leaders = sorted({leader for i in ids for leader in graph.leaders_of(i)})
            self.leader_feed += sum(len(graph.leaders_of(i)) for i in ids)
            body = {"n": k, "x": {i: wire.vec(states[i]) for i in ids},
                    "L": {leader: wire.vec(states[leader]) for leader in leaders}}
            self.shell.put(self.shell.keys.sense(host), "sense", body, "sensing")

    def _telemetry(self, k: int, states: dict[int, np.ndarray] | None = None) -> None:
        states = states if states is not None else self.plant.states()
        self.shell.put(self.shell.keys.telemetry(), "telemetry", {"n": k, "x": {i: wire.vec(x) for i, x in states.items()}}, "telemetry")

    # -- virtual clock: lock-step ------------------------------------------------------------------
    def _run_virtual(self) -> None:
        for k in range(self.s.n_samples):
            self._sense(k)
            inputs: dict[int, np.ndarray] = {}
            waiting = set(self.hosts)
            while waiting:
                topic, msg = self.shell.next_event()
                if topic != "actuate":
                    raise Stopped(f"plant: unexpected {topic!r} at sample {k}")
                if msg["n"] != k:
                    raise Stopped(f"plant: actuation of sample {msg['n']} from host {msg['h']} while at sample {k}")
                inputs.update({int(i): np.array(u) for i, u in msg["u"].items()})
                waiting.discard(msg["h"])
            self.plant.step(inputs)

    # -- wall clock: paced, no barrier ----------------------------------------------------------
    def _run_wall(self) -> None:
        dt = self.s.dt
        held = {i: np.zeros(self.s.B.shape[1]) for i in self.s.followers}
        fresh: set[int] = set()
        start = time.monotonic()
        for k in range(self.s.n_samples):
            due = start + k * dt
            lag = time.monotonic() - due
            if lag > dt:
                self.late_samples += 1
            self.max_lag_s = max(self.max_lag_s, lag)
            self._sense(k)
            fresh.clear()
            # take actuations until the end of this sample's period
            end = start + (k + 1) * dt
            while True:
                remaining = end - time.monotonic()
                topic, msg = self.shell.next_event(timeout=max(remaining, 0.0))
                if topic == "timeout":
                    break
                if topic == "actuate" and msg["n"] == k:
                    for i, u in msg["u"].items():
                        held[int(i)] = np.array(u)
                        fresh.add(int(i))
                elif topic == "actuate" and msg["n"] < k:
                    for i, u in msg["u"].items():
                        held[int(i)] = np.array(u)
                if remaining <= 0:
                    break
            self.missing_inputs += len(set(self.s.followers) - fresh)
            self.plant.step(held)

    def _report(self) -> dict[str, Any]:
        return {"name": self.shell.name, "role": "plant", "cpu_s": time.process_time(), "published": dict(self.shell.published),
                "leader_feed": self.leader_feed, "decode_errors": self.shell.decode_errors, "late_samples": self.late_samples,
                "missing_inputs": self.missing_inputs, "max_lag_s": self.max_lag_s}


def main(argv: list[str] | None = None) -> int:
    from contracts.transport import run_role

    return run_role("plant", argv, lambda shell, config: PlantProcess(shell, config).serve())
