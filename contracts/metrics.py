"""Errors from the true states: consensus error (4-4) or containment error (5-3), per follower."""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from etswarm.contracts.scenario import Scenario
from etswarm.contracts.topology import AgentId, Graph


class ErrorMetric:
    """||x_i - x_0|| with one leader (4-4); with several, the distance of x_i to its row of
    -(L_F^-1 L_L (x) I_n) x_L, the fixed convex combination of the leaders of (5-3)."""

    def __init__(self, scenario: Scenario) -> None:
        self.followers = scenario.followers
        self.leaders = scenario.leaders
        self._weights: dict[str, np.ndarray] = {}
        for name, g in scenario.graphs.items():
            self._weights[name] = g.containment_weights(self.followers, self.leaders)

    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> dict[AgentId, float]:
        if len(self.leaders) == 1:
            x0 = states[self.leaders[0]]
            return {i: _norm(states[i] - x0) for i in self.followers}
        w = self._weights[graph.name]
        xl = np.stack([states[leader] for leader in self.leaders])
        targets = w @ xl
        return {i: _norm(states[i] - targets[k]) for k, i in enumerate(self.followers)}


def _norm(v: np.ndarray) -> float:
    return math.sqrt(float(v @ v))
