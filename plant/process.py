"""The plant process: integrates every agent's true dynamics and serves sensing to agent hosts.

Virtual clock, per sample k: publish x(t_k) to every host and take each host's provisional input,
which says how many broadcasts its agents sent at k. When some were sent, or netem said delayed
deliveries fall due at k, call a netem round (a marker with those counts), take netem's marker of k
(which receivers got deliveries) and the final input of each host whose agents got one; then step
the pure LinearPlant. Most samples need no round: they cost two hops, plant -> host -> plant. After
the last sample an end marker goes to every host and to netem. Wall clock: sample k starts at
start + k dt; it takes inputs until every follower's u(t_k) is in or the period ends, integrates with
the newest input of each (zero-order hold) and counts the samples that started late and the inputs
that were held.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from etswarm.contracts import wire
from etswarm.contracts.scenario import Scenario, parse
from etswarm.contracts.transport import Shell, Stopped
from etswarm.plant.linear import LinearPlant

STEP_MARGIN_S = 50e-6  # wall clock: the integration step and the next sensing take about this long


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
        self.due: set[int] = set()  # samples at which netem holds delayed deliveries
        self.rounds = 0  # samples routed by netem

    def serve(self) -> int:
        keys = self.shell.keys
        subscriptions = {keys.actuate_all(): "actuate"}
        if self.clock == "virtual":
            subscriptions[keys.routed()] = "routed"
        self.host_of = {i: h for h, ids in self.hosts.items() for i in ids}
        return self.shell.serve(subscriptions, self._run, self._report)

    def _run(self) -> None:
        if self.clock == "wall":
            self._run_wall()
        else:
            self._run_virtual()
            end = {"n": self.s.n_samples, "x": {}, "L": {}}
            for host in self.hosts:
                self.shell.put(self.shell.keys.sense(host), "sense", end, "barrier")
            self.shell.put(self.shell.keys.round(), "round", {"n": self.s.n_samples, "c": {}}, "barrier")
        self._telemetry(self.s.n_samples)

    # -- one sample's sensing ------------------------------------------------------------------------
    def _sense(self, k: int) -> None:
        states = self.plant.states()
        graph = self.s.topology.graph_at(k)
        for host, ids in self.hosts.items():
            leaders = sorted({leader for i in ids for leader in graph.leaders_of(i)})
            self.leader_feed += sum(len(graph.leaders_of(i)) for i in ids)
            body = {"n": k, "x": {i: wire.vec(states[i]) for i in ids},
                    "L": {leader: wire.vec(states[leader]) for leader in leaders}}
            self.shell.put(self.shell.keys.sense(host), "sense", body, "sensing")
        if k % self.s.record_every == 0:  # after the sensing: the hosts need it first
            self._telemetry(k, states)

    def _telemetry(self, k: int, states: dict[int, np.ndarray] | None = None) -> None:
        states = states if states is not None else self.plant.states()
        self.shell.put(self.shell.keys.telemetry(), "telemetry", {"n": k, "x": {i: wire.vec(x) for i, x in states.items()}}, "telemetry")

    # -- virtual clock: lock-step ------------------------------------------------------------------
    def _run_virtual(self) -> None:
        for k in range(self.s.n_samples):
            self._sense(k)
            got: dict[tuple[str, bool], dict[str, Any]] = {}  # (host, final) -> its actuation message
            while len(got) < len(self.hosts):  # provisional inputs (a final one needs the round below)
                if self._take(k, got) is not None:
                    raise Stopped(f"plant: netem's marker of sample {k} before its round")
            counts = {h: sum(int(c) for c in got[(h, False)]["c"].values()) for h in self.hosts}
            corrected: set[str] = set()
            if any(counts.values()) or k in self.due:
                self.rounds += 1
                self.shell.put(self.shell.keys.round(), "round", {"n": k, "c": counts}, "barrier")
                marker = None
                while marker is None:
                    marker = self._take(k, got)
                self.due.update(int(n) for n in marker["due"])
                corrected = {self.host_of[int(i)] for i, c in marker["c"].items() if int(c) > 0}
                while any((h, True) not in got for h in corrected):
                    self._take(k, got)
            self.due.discard(k)
            inputs = {int(i): np.array(u) for h in self.hosts for i, u in got[(h, h in corrected)]["u"].items()}
            self.plant.step(inputs)

    def _take(self, k: int, got: dict[tuple[str, bool], dict[str, Any]]) -> dict[str, Any] | None:
        """One message of sample k: an actuation goes into `got`; netem's marker is returned."""
        topic, msg = self.shell.next_event()
        if topic not in ("actuate", "routed"):
            raise Stopped(f"plant: unexpected {topic!r} at sample {k}")
        if msg["n"] != k:
            who = f" from host {msg['h']}" if topic == "actuate" else ""
            raise Stopped(f"plant: {topic} message of sample {msg['n']}{who} while at sample {k}")
        if topic == "routed":
            return msg
        got[(msg["h"], bool(msg["final"]))] = msg
        return None

    # -- wall clock: paced, no barrier ----------------------------------------------------------
    def _run_wall(self) -> None:
        """Sample k starts at start + k dt: publish x(t_k), take inputs until every follower's u(t_k) is
        in or the period is over, integrate with the newest input of each (zero-order hold)."""
        dt = self.s.dt
        held = {i: np.zeros(self.s.B.shape[1]) for i in self.s.followers}
        followers = set(self.s.followers)
        fresh: set[int] = set()
        start = time.monotonic()
        for k in range(self.s.n_samples):
            due = start + k * dt
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            lag = time.monotonic() - due
            if lag > dt:
                self.late_samples += 1
            self.max_lag_s = max(self.max_lag_s, lag)
            self._sense(k)
            fresh.clear()
            end = due + dt - STEP_MARGIN_S  # leave the step itself inside the period
            while fresh != followers:
                remaining = end - time.monotonic()
                if remaining <= 0:
                    break
                topic, msg = self.shell.next_event(timeout=remaining)
                if topic == "actuate" and msg["n"] <= k:
                    for i, u in msg["u"].items():
                        held[int(i)] = np.array(u)
                        if msg["n"] == k:
                            fresh.add(int(i))
            self.missing_inputs += len(followers - fresh)
            self.plant.step(held)

    def _report(self) -> dict[str, Any]:
        return {"name": self.shell.name, "role": "plant", "cpu_s": time.process_time(), "published": dict(self.shell.published),
                "leader_feed": self.leader_feed, "rounds": self.rounds, "decode_errors": self.shell.decode_errors, "late_samples": self.late_samples,
                "missing_inputs": self.missing_inputs, "max_lag_s": self.max_lag_s}


def main(argv: list[str] | None = None) -> int:
    from etswarm.contracts.transport import run_role

    return run_role("plant", argv, lambda shell, config: PlantProcess(shell, config).serve())
