"""Errors from the true states: consensus error (4-4) or containment error (5-3), per follower, and
what each follower's error is measured from (its reference: the leader, or its point in the leaders' hull)."""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
from etswarm.contracts.rows import Scalars, take_rows
from etswarm.contracts.sampling import row_norms
from etswarm.contracts.scenario import Scenario
from etswarm.contracts.topology import AgentId, Graph


def leader_matrix(graph: Graph, followers: Sequence[AgentId], leaders: Sequence[AgentId]) -> np.ndarray:
    """L_L of (5-3): minus the leader -> follower adjacency, F x L."""
    fi = {a: k for k, a in enumerate(followers)}
    li = {a: k for k, a in enumerate(leaders)}
    ll = np.zeros((len(followers), len(leaders)))
    for leader, follower in graph.leader_edges:
        ll[fi[follower], li[leader]] -= 1.0
    return ll


def containment_weights(graph: Graph, followers: Sequence[AgentId], leaders: Sequence[AgentId]) -> np.ndarray:
    """-L_F^-1 L_L of (5-3), F x L: each follower's fixed convex combination of the leaders."""
    return -np.linalg.solve(graph.follower_matrix(followers), leader_matrix(graph, followers, leaders))


def references(s: Scenario, states_of: Callable[[AgentId], np.ndarray]) -> dict[AgentId, np.ndarray]:
    """Each follower's reference over the recorded samples (samples x n): the leader's states (4-4), or
    with several leaders its row of -L_F^-1 L_L x_L (5-3) on the first graph (HasReferences)."""
    leaders = list(s.leaders)
    if len(leaders) == 1:
        x0 = states_of(leaders[0])
        return {i: x0 for i in s.followers}
    mix = containment_weights(next(iter(s.graphs.values())), s.followers, leaders)
    xl = np.stack([states_of(a) for a in leaders], axis=1)  # samples x leaders x n
    return {i: np.einsum("l,sln->sn", mix[k], xl) for k, i in enumerate(s.followers)}


class ErrorMetric:
    """||x_i - x_0|| with one leader (4-4); with several, the distance of x_i to its row of
    -(L_F^-1 L_L (x) I_n) x_L, the fixed convex combination of the leaders of (5-3)."""

    def __init__(self, scenario: Scenario) -> None:
        self.followers = scenario.followers
        self._ids = tuple(scenario.followers)
        self.leaders = scenario.leaders
        self._weights: dict[str, np.ndarray] = {}
        for name, g in scenario.graphs.items():
            self._weights[name] = containment_weights(g, self.followers, self.leaders)

    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> Scalars:
        X = take_rows(states, self._ids)
        if len(self.leaders) == 1:
            targets = states[self.leaders[0]]
        else:
            targets = self._weights[graph.name] @ take_rows(states, self.leaders)
        return Scalars(self._ids, row_norms(X - targets))
