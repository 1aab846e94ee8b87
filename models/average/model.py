"""Leaderless average consensus of single integrators x_i' = u_i, u_i = sum_j (x_hat_j - x_hat_i) over
the follower graph, with event-triggered broadcasts: the setting of Dimarogonas, Frazzoli and
Johansson 2012 and of most of the event-triggered consensus literature. Every agent is a follower (no
leader); on an undirected graph sum_i u_i = 0, so the average of the initial states is kept, and the
error of agent i is its distance to that average. Estimates are held between broadcasts (A = 0, so the
model-based estimate is the held one). Its table: [trigger] (any rule of models/consensus/triggers.py; "dfj" takes
its degrees from this model's design). The state may have any dimension.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.contracts.errors import Problem
from etswarm.contracts.topology import AgentId, Graph
from etswarm.models.consensus.bank import FollowerAgent, FollowerBank, Propagator
from etswarm.models.consensus.model import TriggerSpec, follower_bank, parse_trigger
from etswarm.models.consensus.triggers import needs_degrees
from etswarm.plant.linear import LinearPlant

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


@dataclass(frozen=True)
class AverageDesign:
    """What the rules need of the graph: every follower's degree d_i (on the first graph)."""

    degrees: dict[AgentId, int]
    dt: float = 0.0  # the sample period, for rules that schedule in samples (self_triggered)

    def to_json(self) -> dict[str, Any]:
        return {"degrees": {str(i): d for i, d in self.degrees.items()}, "d_max": max(self.degrees.values(), default=0)}


class AverageMetric:
    """||x_i - average of the initial states||, per agent."""

    def __init__(self, s: Scenario) -> None:
        x0 = s.initial_states()
        self.followers = s.followers
        self.average = np.mean([x0[i] for i in s.followers], axis=0)

    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> dict[AgentId, float]:
        return {i: math.sqrt(float((states[i] - self.average) @ (states[i] - self.average))) for i in self.followers}


class AverageConsensus:
    name = "average_consensus"
    tables = ("trigger",)
    needs_leader = False

    def parse(self, raw: dict[str, Any], followers: tuple[AgentId, ...], out: list[Problem]) -> TriggerSpec | None:
        return parse_trigger(raw, followers, out)

    def state_size(self, params: Any) -> int | None:
        return None

    def problems(self, s: Scenario) -> list[Problem]:
        out = []
        for name, g in s.graphs.items():
            if g.leader_edges:
                out.append(Problem(f"graphs.{name}.leader_edges", sorted(g.leader_edges), "none: average consensus has no leader"))
            alone = [i for i in s.followers if not g.neighbours(i)]
            if alone:
                out.append(Problem(f"graphs.{name}.edges", sorted(alone), "an edge for every agent (these have no neighbour)"))
        union = Graph(" + ".join(s.graphs), frozenset(e for g in s.graphs.values() for e in g.edges), frozenset())
        reached = union.reachable([s.followers[0]]) if s.followers else frozenset()
        if not out and len(reached) < len(s.followers):
            apart = sorted(set(s.followers) - reached)
            out.append(Problem("graphs", sorted(s.graphs), f"{'a connected graph' if len(s.graphs) == 1 else 'graphs whose union is connected'}: "
                               f"agents {apart[:8]}{'...' if len(apart) > 8 else ''} are not linked to agent {s.followers[0]}, so no agent "
                               "can reach the average of all"))
        trigger: TriggerSpec = s.params
        if needs_degrees(trigger.kind) and not out:
            if len(s.graphs) > 1:
                out.append(Problem("trigger.rule", trigger.rule, "a fixed topology (one graph): the rule's a and degrees are per graph"))
            else:
                d_max = max(self.design(s).degrees.values())
                a = trigger.spec["a"]
                if a is not None and not a * d_max < 1:
                    out.append(Problem("trigger.a", a, f"0 < a < 1 / d_max = {1 / d_max:.6g} (d_max = {d_max})"))
        return out

    def design(self, s: Scenario) -> AverageDesign:
        g = next(iter(s.graphs.values()))
        return AverageDesign({i: len(g.neighbours(i)) for i in s.followers}, s.dt)

    def agent_configs(self, s: Scenario, design: AverageDesign) -> dict[AgentId, dict[str, Any]]:
        trigger: TriggerSpec = s.params
        return {i: {"id": i, "trigger": trigger.kind.params(trigger.spec, i, design), "heartbeat": trigger.heartbeat}
                for i in s.followers}

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> FollowerBank:
        """The agents of one host, computed together: K = I, estimates held (A = 0)."""
        n, trigger = s.state_size, s.params
        return follower_bank([{**c, "K": np.eye(n).tolist()} for c in configs], trigger.kind, Propagator(np.zeros((n, n)), s.dt))

    def agents(self, s: Scenario, configs: list[dict[str, Any]]) -> dict[AgentId, FollowerAgent]:
        return {int(c["id"]): FollowerAgent(self.bank(s, [c])) for c in configs}

    def plant(self, s: Scenario) -> LinearPlant:
        n = s.state_size
        return LinearPlant(np.zeros((n, n)), np.eye(n), s.dt, s.initial_states(), s.followers)

    def local_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agent: AgentId) -> LinearPlant:
        """The event clock's replica of agent `agent` (runtime/event_clock.py): the plant's arithmetic, one agent."""
        n = s.state_size
        return LinearPlant(np.zeros((n, n)), np.eye(n), s.dt, states, [agent])

    def metric(self, s: Scenario) -> AverageMetric:
        return AverageMetric(s)

    def describe(self, s: Scenario, design: AverageDesign) -> dict[str, Any]:
        trigger: TriggerSpec = s.params
        c = {str(i): trigger.kind.params(trigger.spec, i, design).get("c") for i in s.followers}
        return {"objective": "average consensus", "trigger": {"rule": trigger.rule, "heartbeat": trigger.heartbeat},
                "threshold": {"mode": None, "c": c if all(v is not None for v in c.values()) else None}, "design": design.to_json()}

    def error_name(self, s: Scenario) -> str:
        return "distance to the average"
