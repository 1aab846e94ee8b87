"""Hu, Liu and Feng 2020's dynamic event-triggered control (10) on the information pattern of its
Theorem 1: every agent senses q_i(t) = sum_j a_ij (x_j(t) - x_i(t)) over its in-neighbours, the
current relative states, and holds its control u_i = K q_i(t_k^i) (4), K = mu B'P, between its events.

- `hu_dynamic`: (10), the first t > t_k^i with ||e_i||^2 - delta_i ||q_i||^2 - pi_i eta_i >= 0,
  e_i = q_i(t_k^i) - q_i(t) (6), and the internal variable eta_i' = -beta_i eta_i + theta_i (delta_i
  ||q_i||^2 - ||e_i||^2), eta_i(0) > 0.
- `hu_static`: the same test with pi_i = 0, the static rule Hu et al. compare against in their Table I.

Theorem 1's conditions: xi'L = 0, sum xi_i = 1; P solves PA + A'P - alpha' PBB'P + I = 0 with
alpha' = 2 mu a(L) - mu^2 xi_M ||L||^2 and 0 < mu < 2 a(L) / (xi_M ||L||^2); beta_i > 0, pi_i > 0,
theta_i >= ||PBB'P||, delta_i = xi_i sigma_i / theta_i, 0 < sigma_i < 1. The gain is the theorem's: the
scenario gives mu in [gains] (and may give a(L), which Lemma 3 otherwise computes), and the model
solves the Riccati equation (models/directed/model.py).

How the current q_i reaches the agent here: every agent sends its state sample x_i(t_c) to its
out-neighbours at every sample (kind "sample", through netem, so that loss and delay apply; counted apart
from the events: agent/exchange.py), and an agent tests at step 4 of sample c + 1 on q_i(t_c) built from
the newest sample it holds of each in-neighbour (with delay or loss an older one), as the average model's
rules on sensed states do (docs/triggers.md, "Rules that sense their neighbours"). eta_i takes one explicit
Euler step of dt per check, after the decision (e_i = 0 after an event). The first event is t_0^i = 0:
u_i(0) = K q_i(0) from the initial broadcasts. Theorem 1's control needs no message at an event; each event
is announced to the out-neighbours (kind "trigger", carrying q_i(t_k^i), as Hu et al.'s Algorithm 1
broadcasts it) so that the run's events are counted where every rule's are, and the receivers keep it
unused. Algorithm 1, which rebuilds q_i from those broadcasts (23), is models/directed/algorithm1.py.
"""
from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.agent.bank import Wiring
from etswarm.agent.exchange import INITIAL, SAMPLE, TRIGGER, SampleExchange
from etswarm.agent.publishing import consecutive
from etswarm.contracts.conditions import Condition, below, between
from etswarm.contracts.errors import Problem
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.rows import take_rows
from etswarm.contracts.sampling import apply_rows, row_squares
from etswarm.contracts.topology import AgentId
from etswarm.models.directed.rules import POSITIVE, distinct_agents, per_agent, value_name

if TYPE_CHECKING:
    from etswarm.models.directed.model import DirectedDesign

Table = Mapping[str, Any]
THEOREM = "Hu et al. 2020 Theorem 1"


def lemma3_a(L: np.ndarray, xi: np.ndarray) -> float:
    """a(L) of Hu et al. 2020 Lemma 3: min over x with x'xi = 0 of x'(Xi L + L'Xi) x / (2 x'Xi x), Xi = diag(xi)
    (xi > 0: a strongly connected digraph)."""
    from scipy.linalg import eigh, null_space

    Q = null_space(xi[None, :])
    Xi = np.diag(xi)
    return float(eigh(Q.T @ (Xi @ L + L.T @ Xi) @ Q, 2.0 * Q.T @ Xi @ Q, eigvals_only=True).min())


def theorem1_riccati(A: np.ndarray, B: np.ndarray, alpha_prime: float) -> np.ndarray:
    """P of PA + A'P - alpha' PBB'P + I = 0 (Theorem 1), by SciPy's CARE solver with R = I / alpha'."""
    from scipy.linalg import solve_continuous_are

    n, m = A.shape[0], B.shape[1]
    P: np.ndarray = solve_continuous_are(A, B, np.eye(n), np.eye(m) / alpha_prime)
    return P


@dataclass(frozen=True)
class HuTest:
    """One agent's numbers: delta_i, pi_i, beta_i, theta_i for eta_i' (0: eta_i is not kept, the static
    rule), eta_i(0), and dt for the Euler step of eta_i."""

    delta: float
    pi: float
    beta: float
    theta: float
    eta0: float
    dt: float


@dataclass(frozen=True)
class HuNumbers:
    """The HuTest numbers of a bank's agents as arrays (one dt), and the test (10) with eta_i's step."""

    delta: np.ndarray
    pi: np.ndarray
    beta: np.ndarray
    theta: np.ndarray
    eta0: np.ndarray
    dt: float

    @classmethod
    def of(cls, tests: Sequence[HuTest], agents: int, bank: str) -> HuNumbers:
        if len(tests) != agents or len({t.dt for t in tests}) != 1:
            raise ValueError(f"{bank}: one test per agent ({agents}), all with one dt")
        def column(values: list[float]) -> np.ndarray:
            return np.array(values, dtype=float)

        return cls(column([t.delta for t in tests]), column([t.pi for t in tests]), column([t.beta for t in tests]),
                   column([t.theta for t in tests]), column([t.eta0 for t in tests]), tests[0].dt)

    def decide(self, e2: np.ndarray, q2: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(10) on ||e_i||^2, ||q_i||^2 and eta_i: who fires (e_i = 0 does not), and eta_i after one explicit
        Euler step of eta_i' = -beta_i eta_i + theta_i (delta_i ||q_i||^2 - ||e_i||^2) (e_i = 0 after an event)."""
        fired = (e2 > 0.0) & (e2 - self.delta * q2 - self.pi * eta >= 0.0)
        after = np.where(fired, 0.0, e2)
        return fired, eta + self.dt * (-self.beta * eta + self.theta * (self.delta * q2 - after))


class HuStaticRule:
    """`hu_static`: ||e_i||^2 - delta_i ||q_i||^2 >= 0 (pi_i = 0), with delta_i = xi_i sigma_i / theta_i."""

    name = "hu_static"
    keys = frozenset({"sigma", "theta"})
    agent_keys = frozenset({"sigma", "theta"})
    dynamic = False
    senses = True  # q_i from state samples (False: rebuilt from broadcasts, models/directed/algorithm1.py)

    def parse(self, table: Table, agents: dict[AgentId, Table], followers: tuple[AgentId, ...], out: list[Problem]) -> dict[str, Any]:
        return {key: per_agent(table, key, agents, followers, self.name, out, POSITIVE) for key in sorted(self.keys)}

    def params(self, spec: dict[str, Any], agent: AgentId, design: DirectedDesign) -> dict[str, Any]:
        assert design.weights is not None  # the model refuses a graph without a spanning tree
        xi = float(design.weights[design.followers.index(agent)])
        theta = spec["theta"][agent]
        return {"delta": xi * spec["sigma"][agent] / theta, "pi": spec["pi"][agent] if self.dynamic else 0.0,
                "beta": spec["beta"][agent] if self.dynamic else 0.0, "theta": theta if self.dynamic else 0.0,
                "eta0": spec["eta0"][agent] if self.dynamic else 0.0, "dt": design.dt}

    def build(self, params: dict[str, Any]) -> HuTest:
        return HuTest(*(float(params[k]) for k in ("delta", "pi", "beta", "theta", "eta0", "dt")))

    def conditions(self, spec: dict[str, Any], design: DirectedDesign) -> list[Condition]:
        """Theorem 1's, from the graph and the design (models/directed/model.py computes a(L), P): a strongly
        connected digraph, the theorem's gain, 0 < mu < 2 a(L) / (xi_M ||L||^2), a given a(L) not above Lemma 3's,
        theta_i >= ||PBB'P||, 0 < sigma_i < 1; for the dynamic rule also ours, dt (beta_i + theta_i pi_i) < 1."""
        out = [Condition("graph strongly connected", float(design.strongly_connected), "= 1 (every agent hears every other through arcs)",
                       design.strongly_connected, THEOREM)]
        hu = design.hu
        if hu is None:
            out.append(Condition("gains.mu", 0.0, "given: Theorem 1's gain K = mu B'P (a K of one's own is outside the theorem)", False, THEOREM))
        else:
            assert design.weights is not None
            xi_max = float(design.weights.max())
            out.append(below("gains.mu", hu.mu, 2.0 * hu.a / (xi_max * design.norm_L ** 2), f"{THEOREM} (with a(L) = {hu.a:.6g})",
                             label="2 a(L) / (xi_M ||L||^2)"))
            if hu.lemma3 is not None and hu.a != hu.lemma3:
                out.append(below("gains.a_L", hu.a, hu.lemma3, "Hu et al. 2020 Lemma 3 (Theorem 1's a(L))", strict=False,
                                 label="a(L) of Lemma 3"))
            for i in distinct_agents(spec, ("theta",)):
                out.append(Condition(value_name(spec, "theta", i), spec["theta"][i], f">= ||PBB'P|| = {hu.PBBP:.6g}",
                                     bool(spec["theta"][i] >= hu.PBBP), THEOREM))
        out += [between(value_name(spec, "sigma", i), spec["sigma"][i], 0.0, 1.0, THEOREM) for i in distinct_agents(spec, ("sigma",))]
        if self.dynamic:
            for i in distinct_agents(spec, ("beta", "theta", "pi")):
                step = design.dt * (spec["beta"][i] + spec["theta"][i] * spec["pi"][i])
                out.append(below(f"dt (beta_i + theta_i pi_i) of agent {i}", step, 1.0, "etswarm's explicit Euler step of eta_i (keeps eta_i > 0)"))
        return out


class HuRule(HuStaticRule):
    """`hu_dynamic`: (10) with eta_i' = -beta_i eta_i + theta_i (delta_i ||q_i||^2 - ||e_i||^2), eta_i(0) = eta0."""

    name = "hu_dynamic"
    keys = frozenset({"sigma", "theta", "beta", "pi", "eta0"})
    agent_keys = keys
    dynamic = True


def senses_neighbours(kind: Any) -> bool:
    return isinstance(kind, HuStaticRule) and kind.senses


class SensedBank(SampleExchange):
    """The agents of one host under Hu et al.'s rules: own state samples, the held q_i(t_k^i), eta_i, the
    test (10) at each check and the control u_i = K q_i(t_k^i) (4). K is the bank's gain, mu B'P."""

    def __init__(self, ids: Sequence[AgentId], tests: Sequence[HuTest], K: np.ndarray) -> None:
        super().__init__(ids)
        self.numbers = HuNumbers.of(tests, len(self.ids), "SensedBank")
        self.K = np.asarray(K, dtype=float)
        self.eta = self.numbers.eta0
        self.held: np.ndarray | None = None  # q_i(t_k^i), from the first check on
        self.own_sample = np.zeros((0, 0))

    def _q(self) -> np.ndarray:
        """q_i(t_c) = sum_j a_ij (x_j(t_c) - x_i(t_c)), on the newest samples held (a_ij = 1)."""
        return -self._sum(self.samples, self.have_sample, self.own_sample)

    # -- steps 2 to 4 ----------------------------------------------------------------------------
    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> Sequence[Broadcast]:
        consecutive(self.ids[0] if len(self.ids) == 1 else f"bank {self.ids[0]}..{self.ids[-1]}", sample, self.sample, allow_gap)  # type: ignore[arg-type]
        x = take_rows(states, self.ids)
        self.sample = sample
        everyone = np.ones(len(self.ids), dtype=bool)
        if self.neighbours is None:  # t = 0: the initial broadcast is the first state sample (and announces the first event)
            self._wire(wiring, x.shape[1])
            self.own_sample = x.copy()
            return self._sent([(everyone, INITIAL, x)])
        if wiring.neighbours != self.neighbours:
            raise ValueError(f"SensedBank: the graph switched at sample {sample}; Hu et al.'s rules are for a fixed graph")
        q = self._q()  # the check of sample - 1: its samples arrived at its step 5
        parts: list[tuple[np.ndarray, int, np.ndarray]] = []
        if self.held is None:  # the check of t = 0 is the first event t_0^i = 0 (announced by the initial broadcast): e_i = 0
            self.held = q.copy()
        e2 = row_squares(self.held - q)  # (6): e_i = q_i(t_k^i) - q_i(t_c)
        fired, self.eta = self.numbers.decide(e2, row_squares(q), self.eta)
        if fired.any():
            held = self.held.copy()
            held[fired] = q[fired]
            self.held = held
            self.last_event = np.where(fired, sample, self.last_event)
            parts.append((fired, TRIGGER, q))
        self.own_sample = x.copy()
        parts.append((everyone, SAMPLE, x))
        return self._sent(parts)

    # -- step 6 ----------------------------------------------------------------------------------
    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """(4): u_i = K q_i(t_k^i); at sample 0, before the first check is decided, K q_i(0) of the initial broadcasts."""
        u = apply_rows(self.held if self.held is not None else self._q(), self.K)
        return self._rows(u, only)


SENSED_RULES: dict[str, type[HuStaticRule]] = {"hu_dynamic": HuRule, "hu_static": HuStaticRule}
