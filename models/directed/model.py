"""Leaderless consensus of linear agents x_i' = A x_i + B u_i on a directed graph, with the papers' gain:
u_i = c K sum_j a_ij (xbar_i - xbar_j) (Yang et al. 2016 (3), Li et al. 2021 (2)), xbar_j the propagated
last broadcast of j (models/directed/rules.py). Every agent is a follower; the graph is given by arcs
(`arcs = [[a, b], ...]`: b hears a, a_ba = 1) and may add undirected edges.

Its tables: [dynamics] A, B; [gains] K (the papers' K, m x n) and c (default 1); [trigger] a rule of
models/directed/rules.py (yang, li_dynamic, li_static) or continuous / periodic. Its parts: the exact ZOH
plant (plant/linear.py), the agents of a host as one FollowerBank (models/consensus/bank.py) with the
bank's K = -c K (u_i = K_bank z_hat_i, z_hat_i = sum_j a_ij (xbar_j - xbar_i)), and the disagreement
metric: ||x_i - sum_j w_j x_j||, w the left eigenvector of L (w'L = 0, sum w = 1), whose weighted mean
the control does not move (w' L = 0), so it is the consensus value the agents approach.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.contracts import fields as f
from etswarm.contracts.errors import Problem
from etswarm.contracts.rows import take_rows
from etswarm.contracts.sampling import row_norms
from etswarm.contracts.topology import AgentId, Graph
from etswarm.models.consensus.bank import FollowerBank, Propagator
from etswarm.models.consensus.conditions import Condition, closed_loop_rate, strict_problems
from etswarm.models.consensus.conditions import warnings as condition_warnings
from etswarm.models.consensus.design import machine_independent
from etswarm.models.consensus.model import LinearParts, TriggerSpec, follower_bank, parse_dynamics, parse_trigger
from etswarm.models.consensus.triggers import ContinuousRule, PeriodicRule, RuleType
from etswarm.models.directed.rules import DIRECTED_RULES, LiStaticRule, YangRule

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

RULES: dict[str, Callable[[], RuleType]] = {"continuous": ContinuousRule, "periodic": PeriodicRule, **DIRECTED_RULES}
ZERO = 1e-9  # |lambda| below this is the zero eigenvalue of L


@dataclass(frozen=True)
class DirectedParams:
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray  # the papers' K: u_i = c K sum_j a_ij (xbar_i - xbar_j)
    c: float
    trigger: TriggerSpec


@dataclass(frozen=True)
class DirectedDesign:
    """What the rules and the metric need of the graph: the directed Laplacian L (rows in agent order), its
    eigenvalues, the left eigenvector w of its zero eigenvalue (sum 1), ||L|| (the spectral norm), whether
    every agent hears every other, and the rate -max Re eig(A + c lambda B K) over the nonzero lambda."""

    K_bank: np.ndarray
    laplacian: np.ndarray
    eigenvalues: np.ndarray
    weights: np.ndarray | None  # None: no directed spanning tree (the zero eigenvalue is not simple)
    norm_L: float
    strongly_connected: bool
    rate: float
    dt: float

    def to_json(self) -> dict[str, Any]:
        eig = sorted(self.eigenvalues.tolist(), key=lambda v: (round(v.real, 12), round(v.imag, 12)))
        return {"K_bank": self.K_bank.tolist(), "laplacian_eigenvalues": [[float(v.real), float(v.imag)] for v in eig],
                "weights": None if self.weights is None else self.weights.tolist(), "norm_L": self.norm_L,
                "strongly_connected": self.strongly_connected, "rate": self.rate}

    def conditions(self) -> list[Condition]:
        """Every paper's consensus condition: A + c lambda B K Hurwitz for every nonzero eigenvalue of L
        (Yang et al. 2016 Theorem 1's 'iff'); the rate is minus the largest real part among them."""
        return [Condition("max Re eig(A + c lambda_i B K)", -self.rate, "< 0 (over the nonzero eigenvalues lambda_i of L)",
                          bool(self.rate > 0), "Yang et al. 2016 Theorem 1 (consensus iff every A + c lambda_i BK is Hurwitz)")]


class DisagreementMetric:
    """||x_i - sum_j w_j x_j||, per agent: the distance to the w-weighted mean, which u leaves where the plant takes it."""

    def __init__(self, s: Scenario, weights: np.ndarray) -> None:
        self.agents = s.followers
        self.weights = weights

    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> dict[AgentId, float]:
        X = take_rows(states, self.agents)
        return dict(zip(self.agents, row_norms(X - self.weights @ X).tolist(), strict=True))


class DirectedConsensus(LinearParts):
    name = "directed_consensus"
    tables = ("dynamics", "gains", "trigger")
    needs_leader = False
    directed_graphs = True

    # -- the scenario's tables -----------------------------------------------------------------------
    def parse(self, raw: dict[str, Any], followers: tuple[AgentId, ...], out: list[Problem]) -> DirectedParams | None:
        before = len(out)
        A, B = parse_dynamics(raw, out)
        gains = f.table(raw, "gains", "", out, required=True) or {}
        f.check_keys(gains, "gains", {"K", "c"}, {"K"}, out)
        K = f.matrix(gains["K"], "gains.K", out, name="K") if "K" in gains else None
        if K is not None and A is not None and B is not None and K.shape != (B.shape[1], A.shape[0]):
            out.append(Problem("gains.K", K.tolist(), f"Incompatible dimensions of K matrix; expected ({B.shape[1]}, {A.shape[0]}) "
                                                      f"(inputs x states) but found {K.shape}"))
        c = f.number(gains, "c", "gains", out, default=1.0, check=lambda v: v > 0, expected="a positive coupling gain c")
        trigger = parse_trigger(raw, followers, out, RULES)
        if len(out) > before or A is None or B is None or K is None or c is None or trigger is None:
            return None
        return DirectedParams(A, B, K, float(c), trigger)

    def state_size(self, params: DirectedParams | None) -> int | None:
        return int(params.A.shape[0]) if params is not None else None

    def problems(self, s: Scenario) -> list[Problem]:
        out = []
        if len(s.graphs) != 1:
            out.append(Problem("graphs", sorted(s.graphs), "one graph: the consensus value (the w-weighted mean) and the "
                                                           "rules' conditions are the fixed graph's"))
            return out
        name, g = next(iter(s.graphs.items()))
        if g.leader_edges:
            out.append(Problem(f"graphs.{name}.leader_edges", sorted(g.leader_edges), "none: leaderless consensus has no leader"))
        if not out and self.design(s).weights is None:
            out.append(Problem(f"graphs.{name}", sorted(g.pairs()), "a directed spanning tree (some agent every other hears through "
                                                                     "a chain of arcs): without one no consensus exists"))
        p: DirectedParams = s.params
        if not out and p.trigger.strict:
            out += strict_problems(self.conditions(s), True, "")
        return out

    def conditions(self, s: Scenario, design: DirectedDesign | None = None) -> list[Condition]:
        """The consensus condition of the gain, then the rule's theorem's (none for continuous / periodic);
        `design`: the scenario's, when the caller has it."""
        p: DirectedParams = s.params
        design = design or self.design(s)
        rule = p.trigger.kind
        own = rule.conditions(p.trigger.spec, design) if isinstance(rule, (YangRule, LiStaticRule)) else []
        return [*design.conditions(), *own]

    def warnings(self, s: Scenario) -> list[str]:
        return condition_warnings(self.conditions(s))

    def design(self, s: Scenario) -> DirectedDesign:
        p: DirectedParams = s.params
        g = next(iter(s.graphs.values()))
        L = g.follower_matrix(s.followers)
        eig, left = np.linalg.eig(L.T)  # left eigenvectors of L
        zero = np.flatnonzero(np.abs(eig) < ZERO)
        weights = None
        if len(zero) == 1:  # rounded (models/consensus/design.py): LAPACK's last bits differ between machines
            w = np.real(left[:, zero[0]])
            w = np.where(np.abs(w) < ZERO * np.abs(w).max(), 0.0, w / w.sum())
            weights = machine_independent(w / w.sum())
        nonzero = eig[np.abs(eig) >= ZERO]
        K_bank = -p.c * p.K
        rate = closed_loop_rate(p.A, p.B @ K_bank, nonzero) if len(nonzero) else 0.0
        strongly = all(len(g.reachable([i]) & set(s.followers)) == len(s.followers) for i in s.followers)
        return DirectedDesign(K_bank, L, eig, weights, float(np.linalg.norm(L, 2)), strongly, rate, s.dt)

    # -- the parts of a run --------------------------------------------------------------------------
    def bank_gain(self, design: DirectedDesign) -> np.ndarray:
        return design.K_bank

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> FollowerBank:
        p: DirectedParams = s.params
        return follower_bank(configs, p.trigger.kind, Propagator(p.A, s.dt))

    def metric(self, s: Scenario) -> DisagreementMetric:
        weights = self.design(s).weights
        assert weights is not None  # problems() refused a graph without a spanning tree
        return DisagreementMetric(s, weights)

    def describe(self, s: Scenario, design: DirectedDesign) -> dict[str, Any]:
        p: DirectedParams = s.params
        trigger = {"rule": p.trigger.rule, "heartbeat": p.trigger.heartbeat, "conditions": [c.to_json() for c in self.conditions(s, design)],
                   "strict": p.trigger.strict}
        return {"objective": "directed consensus", "trigger": trigger, "threshold": {"mode": None, "c": None},
                "design": design.to_json()}

    def error_name(self, s: Scenario) -> str:
        return "disagreement"
