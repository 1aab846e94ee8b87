"""Leaderless average consensus of single integrators x_i' = u_i, u_i = sum_j (x_hat_j - x_hat_i) over
the follower graph, with event-triggered broadcasts: the setting of Dimarogonas, Frazzoli and
Johansson 2012 and of most of the event-triggered consensus literature. Every agent is a follower (no
leader); on an undirected graph sum_i u_i = 0, so the average of the initial states is kept, and the
error of agent i is its distance to that average. Estimates are held between broadcasts (A = 0, so the
model-based estimate is the held one). The state may have any dimension.

Its table: [trigger], any rule of models/consensus/triggers.py and the single-integrator rules of this
package: the papers' `dfj` and `meng_chen`, which exchange state samples (models/average/exchange.py),
DFJ's self-triggered `dfj_self_triggered`, which exchanges inputs (models/average/self_triggered.py),
and the held variants `dfj_held` and `self_triggered_held` (models/average/held_rules.py). Rules with
theorems give their conditions (contracts/conditions.py): broken ones are warned about, recorded in
results.json (trigger.conditions), and refused with `strict = true`.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from etswarm.agent.bank import BankAgent
from etswarm.contracts.conditions import Condition, strict_problems
from etswarm.contracts.conditions import warnings as condition_warnings
from etswarm.contracts.errors import Problem
from etswarm.contracts.model import leaderless_problems
from etswarm.contracts.topology import AgentId, Graph
from etswarm.models.average.exchange import DfjRule, ExchangeBank, MengChenRule, exchanges_samples
from etswarm.models.average.held_rules import DfjHeldRule, SelfTriggeredHeldRule
from etswarm.models.average.self_triggered import DfjSelfTriggeredRule, SelfTriggeredBank, sends_inputs
from etswarm.models.consensus.bank import FollowerBank, Propagator, one_agent
from etswarm.models.consensus.conditions import laplacian_spectrum, yang_time_decay
from etswarm.models.consensus.literature_rules import TimeDecayRule
from etswarm.models.consensus.model import TriggerSpec, follower_bank, parse_trigger
from etswarm.models.consensus.triggers import RULES, RuleType, needs_degrees
from etswarm.plant.linear import LinearPlant

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario


# dfj_self_triggered builds a schedule's constant, not a TriggerRule: its bank (SelfTriggeredBank) reads it
AVERAGE_RULES = {**RULES, "dfj": DfjRule, "meng_chen": MengChenRule, "dfj_held": DfjHeldRule, "self_triggered_held": SelfTriggeredHeldRule,
                 **cast(dict[str, Callable[[], RuleType]], {"dfj_self_triggered": DfjSelfTriggeredRule})}


@dataclass(frozen=True)
class AverageDesign:
    """What the rules need of the graph (the first one): every follower's degree d_i, the Laplacian L
    (rows in follower order) and its lambda_2, lambda_n."""

    degrees: dict[AgentId, int]
    dt: float = 0.0  # the sample period, for rules that schedule in samples (self_triggered_held, meng_chen)
    laplacian: np.ndarray | None = None
    lambda_2: float = 0.0
    lambda_n: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {"degrees": {str(i): d for i, d in self.degrees.items()}, "d_max": max(self.degrees.values(), default=0),
                "lambda_2": self.lambda_2, "lambda_n": self.lambda_n}


def time_decay_conditions(spec: dict[str, Any], lambda_2: float) -> list[Condition]:
    """Yang et al. 2016 Theorem 1 specialised to single integrators (A = 0, B = 1, cK = -1): the
    closed-loop rate is lambda_2, so 0 < alpha < lambda_2 (Seyboth et al. 2013's rule is this special
    case); a constant term c0 > 0 gives only bounded disagreement, not consensus."""
    return yang_time_decay(spec, lambda_2, "Yang et al. 2016 Theorem 1 (A = 0: Seyboth et al. 2013)", "lambda_2")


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
        return parse_trigger(raw, followers, out, AVERAGE_RULES)

    def state_size(self, params: Any) -> int | None:
        return None

    def problems(self, s: Scenario) -> list[Problem]:
        out = leaderless_problems(s, "average consensus")
        for name, g in s.graphs.items():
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
        if (needs_degrees(trigger.kind) or exchanges_samples(trigger.kind)) and not out and len(s.graphs) > 1:
            out.append(Problem("trigger.rule", trigger.rule, "a fixed topology (one graph): the rule's thresholds are per graph"))
        if isinstance(trigger.kind, DfjHeldRule) and not out and len(s.graphs) == 1 and trigger.spec["a"] is not None:
            d_max = max(self.design(s).degrees.values())
            if not trigger.spec["a"] * d_max < 1:  # c_i = sqrt(sigma_i a (1 - a d_i) / d_i) is not real
                out.append(Problem("trigger.a", trigger.spec["a"], f"0 < a < 1 / d_max = {1 / d_max:.6g} (d_max = {d_max}): "
                                                                   "c_i = sqrt(sigma_i a (1 - a d_i) / d_i) is not real otherwise"))
        if isinstance(trigger.kind, MengChenRule) and (why := trigger.kind.period_problem(trigger.spec, s.dt)) is not None:
            out.append(why)
        if not out and trigger.strict:
            out += strict_problems(self.conditions(s), self._has_conditions(trigger.kind), f"rule {trigger.rule!r} has none")
        return out

    @staticmethod
    def _has_conditions(kind: RuleType) -> bool:
        return isinstance(kind, (DfjRule, MengChenRule, DfjHeldRule, TimeDecayRule))

    def conditions(self, s: Scenario) -> list[Condition]:
        """The conditions of the rule's theorem, from the scenario (empty for a rule without one)."""
        trigger: TriggerSpec = s.params
        kind, spec = trigger.kind, trigger.spec
        if isinstance(kind, (DfjRule, MengChenRule, DfjHeldRule)):
            return kind.conditions(spec, s, self.design(s))
        if isinstance(kind, TimeDecayRule):
            return time_decay_conditions(spec, self.design(s).lambda_2)
        return []

    def warnings(self, s: Scenario) -> list[str]:
        """One line per broken condition of the rule's theorem."""
        return condition_warnings(self.conditions(s))

    def exchanges(self, s: Scenario) -> str | None:
        kind = s.params.kind
        return "input" if sends_inputs(kind) else "sample" if exchanges_samples(kind) else None

    def event_clock(self, s: Scenario) -> str | None:
        trigger: TriggerSpec = s.params
        if exchanges_samples(trigger.kind) and not sends_inputs(trigger.kind):  # (inputs travel only when they change)
            return (f"rule {trigger.rule!r} exchanges state samples every check, so every check is a round of messages: "
                    "the event clock has nothing to skip (run it on the virtual clock)")
        return None

    def design(self, s: Scenario) -> AverageDesign:
        g = next(iter(s.graphs.values()))
        L = g.follower_matrix(s.followers)
        lambda_2, lambda_n = laplacian_spectrum(L)
        return AverageDesign({i: len(g.neighbours(i)) for i in s.followers}, s.dt, L, lambda_2, lambda_n)

    def agent_configs(self, s: Scenario, design: AverageDesign) -> dict[AgentId, dict[str, Any]]:
        trigger: TriggerSpec = s.params
        return {i: {"id": i, "trigger": trigger.kind.params(trigger.spec, i, design), "heartbeat": trigger.heartbeat}
                for i in s.followers}

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> FollowerBank | ExchangeBank | SelfTriggeredBank:
        """The agents of one host, computed together: K = I, estimates held (A = 0); an ExchangeBank
        for the rules that exchange state samples."""
        n, trigger = s.state_size, s.params
        if sends_inputs(trigger.kind):
            configs = sorted(configs, key=lambda c: int(c["id"]))
            return SelfTriggeredBank([int(c["id"]) for c in configs], [trigger.kind.build(c["trigger"]) for c in configs], s.dt,
                                     trigger.heartbeat)
        if exchanges_samples(trigger.kind):
            configs = sorted(configs, key=lambda c: int(c["id"]))
            return ExchangeBank([int(c["id"]) for c in configs], [trigger.kind.build(c["trigger"]) for c in configs], trigger.heartbeat)
        return follower_bank([{**c, "K": np.eye(n).tolist()} for c in configs], trigger.kind, Propagator(np.zeros((n, n)), s.dt))

    def agents(self, s: Scenario, configs: list[dict[str, Any]]) -> dict[AgentId, BankAgent]:
        return {int(c["id"]): one_agent(self.bank(s, [c])) for c in configs}

    def plant(self, s: Scenario) -> LinearPlant:
        n = s.state_size
        return LinearPlant(np.zeros((n, n)), np.eye(n), s.dt, s.initial_states(), s.followers)

    def local_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agent: AgentId) -> LinearPlant:
        """The event clock's replica of agent `agent` (runtime/event_clock.py): the plant's arithmetic, one agent."""
        return self.bank_plant(s, states, (agent,))

    def bank_plant(self, s: Scenario, states: dict[AgentId, np.ndarray], agents: tuple[AgentId, ...]) -> LinearPlant:
        """The event clock's replica of a host's agents: the plant's arithmetic."""
        n = s.state_size
        return LinearPlant(np.zeros((n, n)), np.eye(n), s.dt, states, list(agents))

    def metric(self, s: Scenario) -> AverageMetric:
        return AverageMetric(s)

    def describe(self, s: Scenario, design: AverageDesign) -> dict[str, Any]:
        trigger: TriggerSpec = s.params
        params = {i: trigger.kind.params(trigger.spec, i, design) for i in s.followers}
        # the threshold as c_i of ||e_i|| > c_i ||z_i||: the exchange rules state it squared (coef)
        c = {str(i): p["c"] if "c" in p else math.sqrt(p["coef"]) if p.get("coef", -1.0) >= 0 else None for i, p in params.items()}
        said: dict[str, Any] = {"rule": trigger.rule, "heartbeat": trigger.heartbeat}
        if self._has_conditions(trigger.kind):
            said["conditions"] = [cond.to_json() for cond in self.conditions(s)]
            said["strict"] = trigger.strict
        return {"objective": "average consensus", "trigger": said,
                "threshold": {"mode": None, "c": c if all(v is not None for v in c.values()) else None}, "design": design.to_json()}

    def error_name(self, s: Scenario) -> str:
        return "distance to the average"
