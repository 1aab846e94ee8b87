"""Leaderless consensus of linear agents x_i' = A x_i + B u_i on a directed graph, with the papers' gain:
u_i = c K sum_j a_ij (xbar_i - xbar_j) (Yang et al. 2016 (3), Li et al. 2021 (2)), xbar_j the propagated
last broadcast of j (models/directed/rules.py). Every agent is a follower; the graph is given by arcs
(`arcs = [[a, b], ...]`: b hears a, a_ba = 1) and may add undirected edges.

Its tables: [dynamics] A, B; [gains] K (the papers' K, m x n) and c (default 1), or mu and optionally a_L
(Hu et al. 2020 Theorem 1: K = mu B'P); [trigger] a rule of
models/directed/rules.py (yang, li_dynamic, li_static), of models/directed/sensed.py (hu_dynamic, hu_static, on
sensed states, with Theorem 1's gain from [gains] mu), of models/directed/algorithm1.py (hu_algorithm1,
hu_algorithm1_static: the same on states rebuilt from broadcasts) or continuous / periodic. Its parts: the exact ZOH
plant (plant/linear.py), the agents of a host as one FollowerBank (models/consensus/bank.py) with the
bank's K = -c K (u_i = K_bank z_hat_i, z_hat_i = sum_j a_ij (xbar_j - xbar_i)), or for Hu et al.'s rules one
SensedBank or Algorithm1Bank (u_i = K_bank q_i(t_k^i), K_bank = mu B'P), and the disagreement
metric: ||x_i - sum_j w_j x_j||, w the left eigenvector of L (w'L = 0, sum w = 1), whose weighted mean
the control does not move (w' L = 0), so it is the consensus value the agents approach.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from etswarm.contracts import fields as f
from etswarm.contracts.conditions import Condition, strict_problems
from etswarm.contracts.conditions import warnings as condition_warnings
from etswarm.contracts.errors import Problem
from etswarm.contracts.model import leaderless_problems
from etswarm.contracts.rows import Scalars, take_rows
from etswarm.contracts.sampling import row_norms, zoh
from etswarm.contracts.topology import AgentId, Graph
from etswarm.models.consensus.bank import FollowerBank, Propagator
from etswarm.models.consensus.conditions import closed_loop_rate
from etswarm.models.consensus.design import machine_independent, significant
from etswarm.models.consensus.model import LinearParts, TriggerSpec, follower_bank, parse_dynamics, parse_trigger
from etswarm.models.consensus.triggers import ContinuousRule, PeriodicRule, RuleType
from etswarm.models.directed.algorithm1 import ALGORITHM1_RULES, Algorithm1Bank, rebuilds_states
from etswarm.models.directed.rules import DIRECTED_RULES, LiStaticRule, YangRule
from etswarm.models.directed.sensed import SENSED_RULES, HuStaticRule, SensedBank, lemma3_a, senses_neighbours, theorem1_riccati

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

# (Hu et al.'s rules build a SensedBank's HuTest, not a TriggerRule of the follower bank: only bank() builds them, for a SensedBank)
RULES: dict[str, Callable[[], RuleType]] = {"continuous": ContinuousRule, "periodic": PeriodicRule, **DIRECTED_RULES,
                                            **cast(dict[str, Callable[[], RuleType]], {**SENSED_RULES, **ALGORITHM1_RULES})}
ZERO = 1e-9  # |lambda| below this is the zero eigenvalue of L


@dataclass(frozen=True)
class DirectedParams:
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray | None  # the papers' K: u_i = c K sum_j a_ij (xbar_i - xbar_j); None: Theorem 1's of Hu et al. 2020, from mu
    c: float
    trigger: TriggerSpec
    mu: float | None = None  # Hu et al. 2020 Theorem 1: u_i = K sum_j a_ij (x_j - x_i), K = mu B'P
    a_L: float | None = None  # the a(L) its design uses (None: Lemma 3's)


@dataclass(frozen=True)
class HuGain:
    """Hu et al. 2020 Theorem 1's design: mu, the a(L) it used and Lemma 3's (None: no positive xi), alpha' =
    2 mu a(L) - mu^2 xi_M ||L||^2, and ||PBB'P|| of the Riccati P (0 when alpha' <= 0: no design)."""

    mu: float
    a: float
    lemma3: float | None
    alpha_prime: float
    PBBP: float

    def to_json(self) -> dict[str, Any]:
        return {"mu": self.mu, "a_L": self.a, "a_L_lemma3": self.lemma3, "alpha_prime": self.alpha_prime, "norm_PBBP": self.PBBP}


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
    followers: tuple[AgentId, ...] = ()
    hu: HuGain | None = None  # [gains] mu: Hu et al. 2020 Theorem 1's gain

    def to_json(self) -> dict[str, Any]:
        eig = sorted(self.eigenvalues.tolist(), key=lambda v: (round(v.real, 12), round(v.imag, 12)))
        said = {"K_bank": self.K_bank.tolist(), "laplacian_eigenvalues": [[float(v.real), float(v.imag)] for v in eig],
                "weights": None if self.weights is None else self.weights.tolist(), "norm_L": self.norm_L,
                "strongly_connected": self.strongly_connected, "rate": self.rate}
        return said if self.hu is None else {**said, "hu2020": self.hu.to_json()}

    def conditions(self) -> list[Condition]:
        """Every paper's consensus condition: A + c lambda B K Hurwitz for every nonzero eigenvalue of L
        (Yang et al. 2016 Theorem 1's 'iff'); the rate is minus the largest real part among them."""
        return [Condition("max Re eig(A + c lambda_i B K)", -self.rate, "< 0 (over the nonzero eigenvalues lambda_i of L)",
                          bool(self.rate > 0), "Yang et al. 2016 Theorem 1 (consensus iff every A + c lambda_i BK is Hurwitz)")]


class DisagreementMetric:
    """||x_i - sum_j w_j x_j||, per agent: the distance to the w-weighted mean, which u leaves where the plant takes it."""

    def __init__(self, s: Scenario, weights: np.ndarray) -> None:
        self.agents = tuple(s.followers)
        self.weights = weights

    def errors(self, states: Mapping[AgentId, np.ndarray], graph: Graph) -> Scalars:
        X = take_rows(states, self.agents)
        return Scalars(self.agents, row_norms(X - self.weights @ X))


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
        f.check_keys(gains, "gains", {"K", "c", "mu", "a_L"}, set(), out)
        if ("K" in gains) == ("mu" in gains):
            out.append(Problem("gains", sorted(gains), "either K (u_i = c K sum_j a_ij (xbar_i - xbar_j)) or mu (Hu et al. 2020 "
                                                       "Theorem 1's K = mu B'P, the model solves its Riccati equation), not both, not neither"))
        for key, needs in (("c", "K"), ("a_L", "mu")):
            if key in gains and needs not in gains:
                out.append(Problem(f"gains.{key}", gains[key], f"only with gains.{needs}"))
        K = f.matrix(gains["K"], "gains.K", out, name="K") if "K" in gains else None
        if K is not None and A is not None and B is not None and K.shape != (B.shape[1], A.shape[0]):
            out.append(Problem("gains.K", K.tolist(), f"Incompatible dimensions of K matrix; expected ({B.shape[1]}, {A.shape[0]}) "
                                                      f"(inputs x states) but found {K.shape}"))
        c = f.number(gains, "c", "gains", out, default=1.0, check=lambda v: v > 0, expected="a positive coupling gain c")
        mu = f.number(gains, "mu", "gains", out, default=None, check=lambda v: v > 0, expected="a positive mu (K = mu B'P)")
        a_L = f.number(gains, "a_L", "gains", out, default=None, check=lambda v: v > 0, expected="a positive a(L)")
        trigger = parse_trigger(raw, followers, out, RULES)
        if len(out) > before or A is None or B is None or c is None or trigger is None:
            return None
        return DirectedParams(A, B, K, float(c), trigger, mu, a_L)

    def state_size(self, params: DirectedParams | None) -> int | None:
        return int(params.A.shape[0]) if params is not None else None

    def problems(self, s: Scenario) -> list[Problem]:
        out = leaderless_problems(s, "leaderless consensus")
        if len(s.graphs) != 1:
            out.append(Problem("graphs", sorted(s.graphs), "one graph: the consensus value (the w-weighted mean) and the "
                                                           "rules' conditions are the fixed graph's"))
            return out
        name, g = next(iter(s.graphs.items()))
        design = self.design(s) if not out else None
        if design is not None and design.weights is None:
            out.append(Problem(f"graphs.{name}", sorted(g.pairs()), "a directed spanning tree (some agent every other hears through "
                                                                     "a chain of arcs): without one no consensus exists"))
        p: DirectedParams = s.params
        hu = design.hu if design is not None and not out else None
        if hu is not None and hu.alpha_prime <= 0 and design is not None and design.weights is not None:
            bound = 2.0 * hu.a / (float(design.weights.max()) * design.norm_L ** 2)
            out.append(Problem("gains.mu", hu.mu, f"0 < mu < 2 a(L) / (xi_M ||L||^2) = {bound:.6g} (a(L) = {hu.a:.6g}): otherwise alpha' = "
                                                  f"{hu.alpha_prime:.6g} <= 0 and Theorem 1's Riccati equation has no solution"))
        if not out and p.mu is not None and hu is None:
            out.append(Problem("gains.mu", p.mu, "a strongly connected digraph (xi > 0), on which Hu et al. 2020 Lemma 3 gives a(L); "
                                                 "or gains.a_L"))
        if not out and senses_neighbours(p.trigger.kind) and p.trigger.heartbeat:
            out.append(Problem("trigger.heartbeat", p.trigger.heartbeat, f"0 for rule {p.trigger.rule!r}: its control uses no neighbour's event, "
                                                                         "only the state samples every agent sends at every sample"))
        if not out and rebuilds_states(p.trigger.kind) and p.trigger.heartbeat:
            out.append(Problem("trigger.heartbeat", p.trigger.heartbeat, f"0 for rule {p.trigger.rule!r}: a repeated q_j(t_k^j) would be "
                                                                         "taken for a new event (Algorithm 1 has no heartbeat)"))
        if not out and p.trigger.strict:
            out += strict_problems(self.conditions(s), True, "")
        return out

    def conditions(self, s: Scenario, design: DirectedDesign | None = None) -> list[Condition]:
        """The consensus condition of the gain, then the rule's theorem's (none for continuous / periodic);
        `design`: the scenario's, when the caller has it."""
        p: DirectedParams = s.params
        design = design or self.design(s)
        rule = p.trigger.kind
        own = rule.conditions(p.trigger.spec, design) if isinstance(rule, (YangRule, LiStaticRule, HuStaticRule)) else []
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
        strongly = all(len(g.reachable([i]) & set(s.followers)) == len(s.followers) for i in s.followers)
        norm_L = float(np.linalg.norm(L, 2))
        hu = None
        if p.K is not None:
            K_bank = -p.c * p.K
        else:  # Hu et al. 2020 Theorem 1: K = mu B'P, P of PA + A'P - alpha' PBB'P + I = 0
            assert p.mu is not None
            K_bank = np.zeros((p.B.shape[1], p.A.shape[0]))
            lemma3 = significant(lemma3_a(L, weights)) if weights is not None and strongly and bool((weights > 0).all()) else None
            a = p.a_L if p.a_L is not None else lemma3
            if a is not None and weights is not None:
                alpha_prime = 2.0 * p.mu * a - p.mu**2 * float(weights.max()) * norm_L**2
                PBBP = 0.0
                if alpha_prime > 0:
                    P = theorem1_riccati(p.A, p.B, alpha_prime)
                    K_bank = machine_independent(p.mu * p.B.T @ P)  # u_i = K_bank sum_j a_ij (x_j - x_i), as the banks' z
                    PBBP = significant(float(np.linalg.norm(P @ p.B @ p.B.T @ P, 2)))
                hu = HuGain(p.mu, a, lemma3, alpha_prime, PBBP)
        rate = closed_loop_rate(p.A, p.B @ K_bank, nonzero) if len(nonzero) else 0.0
        return DirectedDesign(K_bank, L, eig, weights, norm_L, strongly, rate, s.dt, tuple(s.followers), hu)

    # -- the parts of a run --------------------------------------------------------------------------
    def bank_gain(self, design: DirectedDesign) -> np.ndarray:
        return design.K_bank

    def bank(self, s: Scenario, configs: list[dict[str, Any]]) -> FollowerBank | SensedBank | Algorithm1Bank:  # type: ignore[override]
        """The agents of one host: a FollowerBank of propagated broadcasts, or for Hu et al.'s rules a
        SensedBank on exchanged state samples."""
        p: DirectedParams = s.params
        kind = p.trigger.kind
        if rebuilds_states(kind):
            configs = sorted(configs, key=lambda c: int(c["id"]))
            Ad, Bd = zoh(p.A, p.B, s.dt)  # the plant's (plant/linear.py)
            return Algorithm1Bank([int(c["id"]) for c in configs], [kind.build(c["trigger"]) for c in configs],
                                  np.array(configs[0]["K"], dtype=float), Ad, Bd, s.initial_states())
        if isinstance(kind, HuStaticRule):
            configs = sorted(configs, key=lambda c: int(c["id"]))
            return SensedBank([int(c["id"]) for c in configs], [kind.build(c["trigger"]) for c in configs], np.array(configs[0]["K"], dtype=float))
        return follower_bank(configs, p.trigger.kind, Propagator(p.A, s.dt))

    def exchanges(self, s: Scenario) -> str | None:
        return "sample" if senses_neighbours(s.params.trigger.kind) else None

    def event_clock(self, s: Scenario) -> str | None:
        p: DirectedParams = s.params
        if senses_neighbours(p.trigger.kind):
            return (f"rule {p.trigger.rule!r} senses the neighbours' states through samples sent at every sample, so every sample "
                    "is a round of messages: the event clock has nothing to skip (run it on the virtual clock)")
        return None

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
