"""What an agent needs to run: the orchestrator hands this to each agent, in-process or over Zenoh."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.agent.follower import FollowerAgent, Propagator
from etswarm.agent.triggers import make_rule
from etswarm.contracts.topology import AgentId

if TYPE_CHECKING:
    from etswarm.contracts.design import Design
    from etswarm.contracts.scenario import Scenario


@dataclass(frozen=True)
class AgentConfig:
    id: AgentId
    A: list[list[float]]
    K: list[list[float]]
    dt: float
    rule: str
    c: float | None
    period: int | None
    heartbeat: int | None = None

    def to_wire(self) -> dict[str, Any]:
        return dict(vars(self))

    @classmethod
    def from_wire(cls, data: dict[str, Any]) -> AgentConfig:
        return cls(**data)

    def build(self, propagator: Propagator | None = None) -> FollowerAgent:
        phi = propagator or Propagator(np.array(self.A), self.dt)
        return FollowerAgent(self.id, np.array(self.K), make_rule(self.rule, self.c, self.period), phi, self.heartbeat)


def agent_configs(s: Scenario, d: Design) -> dict[AgentId, AgentConfig]:
    from etswarm.contracts.design import thresholds

    c = thresholds(s, d) if s.trigger.rule == "estimate" else {}
    return {i: AgentConfig(i, s.A.tolist(), d.K.tolist(), s.dt, s.trigger.rule, c.get(i), s.trigger.period, s.trigger.heartbeat)
            for i in s.followers}
