"""Errors from the true states: consensus error (4-4) or containment error (5-3), per follower."""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from etswarm.contracts.rows import take_rows
from etswarm.contracts.sampling import row_norms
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
        X = take_rows(states, self.followers)
        if len(self.leaders) == 1:
            targets = states[self.leaders[0]]
        else:
            targets = self._weights[graph.name] @ take_rows(states, self.leaders)
        return dict(zip(self.followers, row_norms(X - targets).tolist(), strict=True))
