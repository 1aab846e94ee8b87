"""An agent host process: K follower agents, each keeping its own identity on the wire.

Virtual clock, per sample k: take the plant's sensing, run steps 2-4 of every hosted agent, publish
each broadcast on its sender's key (to netem), and at once u_i(t_k) as if nothing were delivered (the
provisional input), with how many broadcasts each agent sent. Then either the plant's sensing of k+1
arrives (no delivery for these agents at k: the plant would have waited for a final input), or netem's
marker of k does: when it announces deliveries for these agents, take them, apply them in (receiver,
sender, seq) order (step 5) and publish the final u_i(t_k). Wall clock: no markers; deliveries are
applied whenever they have arrived, propagated by the samples they are late, and u_i goes out once.
"""
from __future__ import annotations

import os
import sys
import time
from collections import defaultdict
from typing import Any

import numpy as np
from etswarm.agent.config import AgentConfig
from etswarm.agent.follower import FollowerAgent, Propagator
from etswarm.contracts import wire
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.scenario import parse
from etswarm.contracts.transport import Shell, Stopped

COHOSTED_WAIT = 0.3  # wall clock: at most this fraction of dt spent waiting for co-hosted deliveries


class AgentHost:
    def __init__(self, shell: Shell, config: dict[str, Any]) -> None:
        self.shell = shell
        self.s = parse(config["scenario"], "<from orchestrator>", check=False)
        self.clock: str = config.get("clock", "virtual")
        phi = Propagator(self.s.A, self.s.dt)
        self.agents: dict[int, FollowerAgent] = {}
        for data in config["agents"]:
            cfg = AgentConfig.from_wire(data)
            self.agents[cfg.id] = cfg.build(phi)
        self.agents = dict(sorted(self.agents.items()))
        self.early: dict[int, list[Delivery]] = defaultdict(list)  # deliveries by due sample
        self.ahead: dict[str, Any] | None = None  # sensing of k+1, arrived before sample k's marker
        self.applied = 0
        self.skipped = 0  # wall clock: sensings skipped because a newer one had arrived

    def serve(self) -> int:
        keys = self.shell.keys
        subscriptions = {keys.sense(self.shell.name): "sense", keys.routed(): "routed"}
        subscriptions.update({keys.inbox(i): "inbox" for i in self.agents})
        return self.shell.serve(subscriptions, self._run, self._report)

    def _run(self) -> None:
        k = 0
        while k < self.s.n_samples:
            sense = self._next_sense(k) if self.clock == "virtual" else self._newest_sense(k)
            k = int(sense["n"])
            self._crash_if_scripted(k)
            sent = self._sense(k, sense)
            if self.clock == "virtual":
                self._actuate(k, sent, final=False)
                if self._receive_virtual(k):
                    self._actuate(k, sent, final=True)
            else:
                self._receive_wall(k, self._cohosted(k, sent), time.monotonic() + COHOSTED_WAIT * self.s.dt)
                self._actuate(k, sent, final=True)
            k += 1

    def _actuate(self, k: int, sent: list[Broadcast], final: bool) -> None:
        """u_i(t_k) of every hosted agent, with how many broadcasts each sender among them sent at k."""
        u = {i: wire.vec(agent.control()) for i, agent in self.agents.items()}
        counts: dict[int, int] = {}
        for b in sent:
            counts[b.sender] = counts.get(b.sender, 0) + 1
        body = {"n": k, "h": self.shell.name, "u": u, "c": counts, "final": final}
        self.shell.put(self.shell.keys.actuate(self.shell.name), "actuate", body, "actuation")

    def _crash_if_scripted(self, k: int) -> None:
        """netem.faults kind = "crash": the process really exits, as a crashed agent would."""
        for agent_id, at in self.s.netem.crashes.items():
            if agent_id in self.agents and k >= at:
                print(f"agent/{self.shell.name}: agent {agent_id} crashes at sample {k} (scripted fault)", file=sys.stderr, flush=True)
                os._exit(3)

    def _next_sense(self, k: int) -> dict[str, Any]:
        if self.ahead is not None:
            msg, self.ahead = self.ahead, None
            if msg["n"] == k:
                return msg
            raise Stopped(f"host {self.shell.name}: sensing of sample {msg['n']} while at sample {k}")
        while True:
            topic, msg = self.shell.next_event()
            if topic == "sense":
                if msg["n"] == k:
                    return msg
                raise Stopped(f"host {self.shell.name}: sensing of sample {msg['n']} while at sample {k}")
            self._other(topic, msg, k)

    def _newest_sense(self, k: int) -> dict[str, Any]:
        """Wall clock: the newest sensing at or after sample k; older ones are skipped and counted."""
        newest: dict[str, Any] | None = None
        while True:
            topic, msg = self.shell.next_event(timeout=None if newest is None else 0.0)
            if topic == "timeout":
                break
            if topic == "sense" and int(msg["n"]) >= k:
                if newest is not None:
                    self.skipped += 1
                newest = msg
            elif topic == "inbox":
                d = wire.delivery_from(msg)
                self.early[d.due].append(d)
        assert newest is not None
        return newest

    def _sense(self, k: int, msg: dict[str, Any]) -> list[Broadcast]:
        """Steps 2-4 of every hosted agent; publishes and returns their broadcasts of sample k."""
        keys = self.shell.keys
        graph = self.s.topology.graph_at(k)
        leaders = {int(leader): np.array(x) for leader, x in msg["L"].items()}
        sent: list[Broadcast] = []
        for i, agent in self.agents.items():
            fed = {leader: leaders[leader] for leader in graph.leaders_of(i)}
            out = agent.sense(k, np.array(msg["x"][i]), fed, graph.neighbours(i), allow_gap=self.clock == "wall")
            for b in out:
                self.shell.put(keys.broadcast(b.sender), "bcast", wire.broadcast_body(b), "inter_agent")
            sent += out
        return sent

    def _other(self, topic: str, msg: dict[str, Any], k: int) -> int | None:
        """Buffer a delivery; return the count of a routed marker for sample k (None otherwise)."""
        if topic == "routed" and msg["n"] < k:  # a marker that announced nothing for these agents, overtaken
            return None
        if topic == "inbox":
            d = wire.delivery_from(msg)
            self.early[d.due].append(d)
            return None
        if topic == "routed":
            if msg["n"] != k:
                raise Stopped(f"host {self.shell.name}: routing marker of sample {msg['n']} while at sample {k}")
            return sum(int(msg["c"].get(i, 0)) for i in self.agents)
        if topic == "sense" and msg["n"] == k + 1 and self.ahead is None:
            self.ahead = msg  # sample k is over for this host: no delivery at k
            return 0
        raise Stopped(f"host {self.shell.name}: unexpected {topic!r} at sample {k}")

    def _receive_virtual(self, k: int) -> int:
        """Wait until sample k is over for these agents: the plant's next sensing, or netem's marker of k
        and the deliveries it announces (applied here). How many deliveries there were."""
        expected: int | None = None
        while expected is None or len(self.early[k]) < expected:
            topic, msg = self.shell.next_event()
            count = self._other(topic, msg, k)
            if count is not None and (count > 0 or self.ahead is not None):
                expected = count
        due = self.early.pop(k, [])
        if due and self.ahead is not None:
            raise Stopped(f"host {self.shell.name}: the plant went on to sample {k + 1} before the deliveries of sample {k} were applied")
        self._apply(due)
        return len(due)

    def _cohosted(self, k: int, sent: list[Broadcast]) -> int:
        """Wall clock: deliveries due now from this host's own broadcasts of sample k to its own agents."""
        graph = self.s.topology.graph_at(k)
        return sum(1 for b in sent for j in graph.neighbours(b.sender) if j in self.agents)

    def _receive_wall(self, k: int, cohosted: int, until: float) -> None:
        """Apply whatever has arrived; a late delivery is applied now, propagated by its lateness.

        The copies of this host's own broadcasts of sample k to its own agents are known to be on their
        way through netem: wait for them until `until` (netem may drop or delay them), so that agents
        hosted together see each other's broadcasts in the same sample, as on the virtual clock."""
        while True:
            waiting = sum(1 for d in self.early.get(k, []) if d.broadcast.sample == k and d.broadcast.sender in self.agents) < cohosted
            remaining = until - time.monotonic() if waiting else 0.0
            topic, msg = self.shell.next_event(timeout=max(remaining, 0.0))
            if topic == "timeout":
                break
            if topic == "inbox":
                d = wire.delivery_from(msg)
                self.early[d.due].append(d)
            else:  # the plant is ahead: keep its sensing for the next sample
                self.shell.held.appendleft((topic, msg))
                break
        due = [d for sample in sorted(s for s in self.early if s <= k) for d in self.early.pop(sample)]
        self._apply([Delivery(d.receiver, k, d.broadcast) for d in due])

    def _apply(self, deliveries: list[Delivery]) -> None:
        for d in sorted(deliveries, key=lambda d: (d.receiver, d.broadcast.sender, d.broadcast.seq)):
            self.applied += self.agents[d.receiver].receive(d)

    def _report(self) -> dict[str, Any]:
        return {"name": self.shell.name, "role": "agent", "cpu_s": time.process_time(), "agents": list(self.agents), "published": dict(self.shell.published),
                "applied": self.applied, "skipped_samples": self.skipped, "stale": {i: a.stale for i, a in self.agents.items()},
                "decode_errors": self.shell.decode_errors}


def main(argv: list[str] | None = None) -> int:
    from etswarm.contracts.transport import run_role

    return run_role("agent", argv, lambda shell, config: AgentHost(shell, config).serve())
