"""Hu, Liu and Feng 2020's Algorithm 1: their dynamic event-triggered rule (10) on broadcasts only.

The rule of Theorem 1 (`hu_dynamic`, models/directed/sensed.py) tests q_i(t) = sum_j a_ij (x_j(t) - x_i(t))
of the CURRENT relative states. Algorithm 1 needs no sensing of them: each agent knows its in-neighbours'
initial states x_j(0), the common dynamics (A, B) and gain K, and every event of agent j broadcasts
q_j(t_k^j); since u_j = K q_j(t_k^j) (4) is held until j's next event, agent i rebuilds x_j(t) from x_j(0)
and those broadcasts (their (23)) and with it the current q_i(t). So here:

- `hu_algorithm1`: (10) with eta_i, as `hu_dynamic`; `hu_algorithm1_static`: pi_i = 0, as `hu_static`.
  Their keys, conditions (Theorem 1's) and gain (K = mu B'P) are those rules'.
- At sample 0 each agent computes q_i(0) from its in-neighbours' initial states and broadcasts it (the
  first event t_0^i = 0, kind "initial"); from then on every agent steps its copy of each in-neighbour's
  state with the plant's own arithmetic, x_j <- Ad x_j + Bd K q_j (Ad, Bd: the exact discretisation over
  dt), so that on an ideal network the copies are the true states to the bit. At step 4 of every sample
  k >= 1 it tests (10) on q_i(t_k) of its copies and its own sensed state (the check instant itself, not
  one sample after, as `hu_dynamic` on exchanged samples must), steps eta_i by explicit Euler after the
  decision, and a firing agent broadcasts q_i(t_k) (kind "trigger") and holds u_i = K q_i(t_k).
- A broadcast that arrives late (netem delay) is applied with the steps it missed redone on the
  difference of inputs; one that is lost leaves the copy wrong until the sender's next event corrects
  the input (not the state: Algorithm 1 has no state messages, so a loss is not repaired).

Only broadcasts travel: results.json counts no state samples for these rules. Pure: no I/O, no clock;
arrays over the agents of a host; sums over in-neighbours in ascending id, so that every grouping of
agents into hosts computes the same bits.
"""
from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any, TypeGuard

import numpy as np
from etswarm.agent.bank import Wiring
from etswarm.agent.exchange import INITIAL, TRIGGER, SampleExchange
from etswarm.agent.publishing import consecutive
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.rows import take_rows
from etswarm.contracts.sampling import apply_rows, row_squares
from etswarm.contracts.topology import AgentId
from etswarm.models.directed.sensed import HuNumbers, HuRule, HuStaticRule, HuTest


class HuAlgorithm1StaticRule(HuStaticRule):
    """`hu_algorithm1_static`: Algorithm 1's information pattern with the static test (pi_i = 0)."""

    name = "hu_algorithm1_static"
    senses = False


class HuAlgorithm1Rule(HuRule):
    """`hu_algorithm1`: Algorithm 1, the dynamic rule (10) on q_i rebuilt from broadcasts (23)."""

    name = "hu_algorithm1"
    senses = False


def rebuilds_states(kind: Any) -> TypeGuard[HuStaticRule]:
    return isinstance(kind, (HuAlgorithm1StaticRule, HuAlgorithm1Rule))


class Algorithm1Bank(SampleExchange):
    """The agents of one host under Algorithm 1: per (agent, in-neighbour) slot the copy of the neighbour's
    state and its newest q_j(t_k^j); per agent the held q_i(t_k^i), eta_i, the test (10), u_i = K q_i(t_k^i)."""

    def __init__(self, ids: Sequence[AgentId], tests: Sequence[HuTest], K: np.ndarray, Ad: np.ndarray, Bd: np.ndarray,
                 initial: Mapping[AgentId, np.ndarray]) -> None:
        super().__init__(ids)
        self.numbers = HuNumbers.of(tests, len(self.ids), "Algorithm1Bank")
        self.K, self.Ad, self.Bd = (np.asarray(M, dtype=float) for M in (K, Ad, Bd))
        self.eta = self.numbers.eta0
        self.initial = {i: np.asarray(v, dtype=float) for i, v in initial.items()}
        self.held = np.zeros((0, 0))
        self.own_sample = np.zeros((0, 0))

    def _wire(self, wiring: Wiring, n: int) -> None:
        super()._wire(wiring, n)
        self.copies = np.zeros((len(self.slot), n))  # x_j(t_k), rebuilt (23)
        for (_a, j), slot in self.slot.items():
            if j not in self.initial:
                raise ValueError(f"Algorithm1Bank: no initial state of agent {j}, an in-neighbour (Algorithm 1 starts from x_j(0))")
            self.copies[slot] = self.initial[j]
        self.inputs = np.zeros((len(self.slot), self.K.shape[0]))  # u_j = K q_j(t_k^j), 0 until j's first broadcast

    def _step(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The plant's step (plant/linear.py): Ad x + Bd u, each row's arithmetic in its order."""
        out: np.ndarray = apply_rows(X, self.Ad) + apply_rows(U, self.Bd)
        return out

    def _q(self, x: np.ndarray) -> np.ndarray:
        """q_i(t_k) = sum_j a_ij (x_j - x_i) over the in-neighbours' copies (a_ij = 1)."""
        return -self._sum(self.copies, self.have_event, x)

    # -- steps 2 to 4 ----------------------------------------------------------------------------
    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> Sequence[Broadcast]:
        gap = consecutive(self.ids[0] if len(self.ids) == 1 else f"bank {self.ids[0]}..{self.ids[-1]}", sample, self.sample, allow_gap)  # type: ignore[arg-type]
        x = take_rows(states, self.ids)
        self.sample = sample
        self.own_sample = x
        if self.neighbours is None:  # t = 0: q_i(0) from the known x_j(0), the first event t_0^i = 0
            self._wire(wiring, x.shape[1])
            self.have_event = np.ones(len(self.slot), dtype=bool)  # every in-neighbour's x_j(0) is known
            self.held = self._q(x)
            return self._sent([(np.ones(len(self.ids), dtype=bool), INITIAL, self.held)])
        if wiring.neighbours != self.neighbours:
            raise ValueError(f"Algorithm1Bank: the graph switched at sample {sample}; Hu et al.'s rules are for a fixed graph")
        for _ in range(gap):
            self.copies = self._step(self.copies, self.inputs)
        q = self._q(x)
        fired, self.eta = self.numbers.decide(row_squares(self.held - q), row_squares(q), self.eta)  # (6), (10), eta_i's step
        if not fired.any():
            return []
        held = self.held.copy()
        held[fired] = q[fired]
        self.held = held
        self.last_event = np.where(fired, sample, self.last_event)
        return self._sent([(fired, TRIGGER, q)])

    # -- step 5 ----------------------------------------------------------------------------------
    def receive(self, deliveries: Sequence[Delivery]) -> int:
        """q_j(t_s) of an in-neighbour's event at sample s: u_j = K q_j(t_s) from s on; a late one has the
        steps since s redone on the difference of inputs. Each only when newer than the newest applied."""
        if not deliveries:
            return 0
        assert self.neighbours is not None
        applied = 0
        for a, slot, b in self._addressed(deliveries):
            if slot < 0 or b.seq <= self.newest_event[slot]:
                self.stale_counts[a] += 1
                continue
            u = apply_rows(b.state[None, :], self.K)[0]
            change = (u - self.inputs[slot])[None, :]
            late = np.zeros_like(self.copies[slot][None, :])
            for _ in range(self.sample - b.sample):  # the steps the copy took with the old input
                late = self._step(late, change)
            if self.sample > b.sample:
                self.copies = self.copies.copy()
                self.copies[slot] += late[0]
            self.inputs = self.inputs.copy()
            self.inputs[slot] = u
            self.events[slot], self.newest_event[slot] = b.state, b.seq
            applied += 1
        return applied

    # -- step 6 ----------------------------------------------------------------------------------
    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """(4): u_i = K q_i(t_k^i)."""
        u = apply_rows(self.held, self.K)
        return self._rows(u, only)


ALGORITHM1_RULES: dict[str, type[HuStaticRule]] = {"hu_algorithm1": HuAlgorithm1Rule, "hu_algorithm1_static": HuAlgorithm1StaticRule}
