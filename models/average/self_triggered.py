"""DFJ 2012's self-triggered rule, Sec. V-B (14)-(15) and Definition 6, with the information it needs.

An agent does not watch its error: at the moments its information changes it solves for the time its
condition (10), e_i^2 <= beta_i z_i^2 with beta_i = sigma_i a (1 - a |N_i|) / |N_i|, will break, and
broadcasts its state x_i(t_k^i) then. Between events x_i' = u_i = -rho_i, with (9) rho_i = sum_{j in N_i}
(x_i(t_k^i) - x_j(t_k'^j)) on the neighbours' event values, so e_i = x_i(t_k^i) - x_i(t) grows at rate
rho_i and z_i = sum_j (x_i - x_j) at rate P_i = -|N_i| rho_i + sum_j rho_j: (15) |rho_i| xi <= sqrt(beta_i)
|P_i xi + Phi_i|, Phi_i = z_i(t_k^i). Definition 6: the next event is at most xi after t_k^i, xi the
smallest xi >= 0 of equality; with none, the agent waits for a neighbour's update; it solves again
whenever u_i changes.

What the agent needs beyond the event values is its neighbours' current inputs rho_j = -u_j (and from
them their states). They change at the neighbours' neighbours' events, which the agent does not hear:
the paper takes rho_j constant since j's last event (the slip docs/triggers.md lists). Here every agent
sends its input u_j to its neighbours whenever it has changed (Broadcast kind "input", through netem, so
that loss and delay apply; counted apart from the events, as `input_samples`), and an agent solves again
whenever one of them, or an event value, reaches it. From the event value x_j(t_k^j) and the inputs since
then it keeps each neighbour's state (x_j(t) = x_j(t_k^j) + (t - t_k^j) u_j while u_j holds), so Phi_i is
z_i of those states, not the printed |N_i| rho_i + sum_j rho_j (t_k^i - t_k'^j) (the other slip: the
algebra gives rho_i, not |N_i| rho_i, as its first term).

On samples (docs/semantics.md, docs/triggers.md): u_j(k) is computed at step 6 of sample k, so it is
sent at step 4 of sample k + 1 and arrives at step 5 of k + 1 (one sample late, as the state samples of
`dfj`). At step 6 of each sample at which something reached agent i or it fired, it solves, from t_k
on, ||e_i + rho_i s||^2 = beta_i ||z_i + P_i s||^2 for the smallest s >= 0 at which the condition
breaks (in vector form for states of any size; in one dimension it is (15) once e_i = 0), and schedules
its event at the sample k + max(1, floor(s / dt)): at most s after, as Def. 6 asks, and never at the
same sample. Its first solve is at sample 1, when every neighbour's first input has arrived (at sample
0 the agents only exchange their initial states, the event t_0^i = 0). The agent fires at the scheduled
sample, whatever its error is then.

Theorem 7 (the conditions of Theorem 4: 0 < a < 1/|N_i|, 0 < sigma_i < 1): average consensus, a zero
interval only where z_i(t_k^i) = 0. Pure: no I/O, no clock; arrays over the agents of a host, each
agent's arithmetic in a fixed order (sums over the neighbours in ascending id) so that every grouping of
agents into hosts computes the same bits.
"""
from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from etswarm.agent.bank import Wiring
from etswarm.agent.exchange import HEARTBEAT, INITIAL, TRIGGER, SampleExchange
from etswarm.agent.publishing import consecutive
from etswarm.contracts.columns import KIND_INDEX
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.rows import take_rows
from etswarm.contracts.sampling import row_dots, row_squares
from etswarm.contracts.topology import AgentId
from etswarm.models.average.exchange import DfjRule

INPUT = KIND_INDEX["input"]
NEVER = np.iinfo(np.int64).max  # no event scheduled: the agent waits for a neighbour's update


@dataclass(frozen=True)
class SelfTriggeredTest:
    """One agent's constant of (10)/(15): beta_i = sigma_i a (1 - a |N_i|) / |N_i|."""

    beta: float


class DfjSelfTriggeredRule(DfjRule):
    """DFJ 2012's self-triggered rule (14)-(15), Def. 6, with a and sigma_i (keys `a`, `sigma`): the
    conditions of Theorem 7 are Theorem 4's."""

    name = "dfj_self_triggered"
    theorem = "DFJ 2012 Theorem 7 (Theorem 4's conditions)"

    def build(self, params: dict[str, Any]) -> SelfTriggeredTest:  # type: ignore[override]
        return SelfTriggeredTest(float(params["coef"]))


def next_breaks(e: np.ndarray, rate_e: np.ndarray, z: np.ndarray, rate_z: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Per row, the smallest s >= 0 at which ||e + rate_e s||^2 > beta ||z + rate_z s||^2 begins (0 when it
    holds already, inf when it never does): the quadratic a2 s^2 + a1 s + a0 of (15)."""
    a0 = row_squares(e) - beta * row_squares(z)
    a1 = 2.0 * (row_dots(e, rate_e) - beta * row_dots(z, rate_z))
    a2 = row_squares(rate_e) - beta * row_squares(rate_z)
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = a1 * a1 - 4.0 * a2 * a0
        root = np.sqrt(np.maximum(disc, 0.0))
        # a0 <= 0: with a2 > 0 one root is >= 0, the larger; with a2 < 0 the condition breaks between two
        # positive roots when a1 > 0 and disc >= 0 (the smaller is (-a1 + root) / (2 a2)); a2 = 0: linear
        quadratic = np.where((a2 > 0) | ((a1 > 0) & (disc >= 0)), (-a1 + root) / (2.0 * a2), np.inf)
        linear = np.where(a1 > 0, -a0 / a1, np.inf)
    s = np.where(a2 == 0, linear, quadratic)
    broken_now = (a0 > 0) | ((a0 == 0) & ((a1 > 0) | ((a1 == 0) & (a2 > 0))))
    return np.where(broken_now, 0.0, np.maximum(s, 0.0))


class SelfTriggeredBank(SampleExchange):
    """The agents `ids` of one host under dfj_self_triggered: own event values, inputs and schedules; per
    (agent, neighbour) slot the neighbour's event value, its newest input and the state kept from them."""

    def __init__(self, ids: Sequence[AgentId], tests: Sequence[SelfTriggeredTest], dt: float, heartbeat: int | None = None) -> None:
        super().__init__(ids, heartbeat)
        if len(tests) != len(self.ids):
            raise ValueError(f"SelfTriggeredBank: one test per agent ({len(self.ids)}), not {len(tests)}")
        if not (dt > 0 and np.isfinite(dt)):
            raise ValueError(f"SelfTriggeredBank: dt must be a positive number, not {dt!r}")
        self.beta = np.array([t.beta for t in tests], dtype=float)
        self.dt = float(dt)
        self.next_event = np.full(len(self.ids), NEVER, dtype=np.int64)
        self.changed = np.zeros(len(self.ids), dtype=bool)  # something reached the agent (or it fired) since the last control

    def _wire(self, wiring: Wiring, n: int) -> None:
        super()._wire(wiring, n)
        slots = len(self.slot)
        self.inputs = np.zeros((slots, n))  # the neighbours' newest inputs u_j
        self.newest_input = np.full(slots, -1, dtype=np.int64)
        self.track = np.zeros((slots, n))  # the neighbour's state at sample `advanced`, from its event value and inputs
        self.track_prev = np.zeros((slots, n))  # ... and at the sample before
        self.track_at = np.zeros(slots, dtype=np.int64)  # the sample of the event value it started from
        self.advanced = 0
        self.u = np.zeros((len(self.ids), n))
        self.sent_u = np.zeros((len(self.ids), n))
        self.input_sent = np.zeros(len(self.ids), dtype=bool)

    # -- steps 2 to 4 ----------------------------------------------------------------------------
    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> Sequence[Broadcast]:
        consecutive(self.ids[0] if len(self.ids) == 1 else f"bank {self.ids[0]}..{self.ids[-1]}", sample, self.sample, allow_gap)  # type: ignore[arg-type]
        x = take_rows(states, self.ids)
        self.sample = sample
        self.own_sample = x.copy()  # x_i(t_k): the agent senses its own state
        if self.neighbours is None:  # t = 0: the initial broadcast is the first event t_0^i = 0
            self._wire(wiring, x.shape[1])
            self.own_event = x.copy()
            return self._sent([(np.ones(len(self.ids), dtype=bool), INITIAL, x)])
        if wiring.neighbours != self.neighbours:
            raise ValueError(f"SelfTriggeredBank: the graph switched at sample {sample}; DFJ's rule is for a fixed graph")
        parts: list[tuple[np.ndarray, int, np.ndarray]] = []
        fired = sample >= self.next_event
        if fired.any():
            event = self.own_event.copy()
            event[fired] = x[fired]
            self.own_event = event
            self.last_event = np.where(fired, sample, self.last_event)
            self.next_event = np.where(fired, NEVER, self.next_event)
            self.changed |= fired
            parts.append((fired, TRIGGER, x))
        if self.heartbeat:
            beat = ~fired & (sample - self.last_event >= self.heartbeat)
            if beat.any():
                self.last_event = np.where(beat, sample, self.last_event)
                parts.append((beat, HEARTBEAT, self.own_event))
        moved = ~self.input_sent | (self.u != self.sent_u).any(axis=1)  # u_i of the sample before, when it changed
        if moved.any():
            self.sent_u = np.where(moved[:, None], self.u, self.sent_u)
            self.input_sent = np.ones(len(self.ids), dtype=bool)
            parts.append((moved, INPUT, self.u))
        return self._sent(parts) if parts else []

    # -- step 5 ----------------------------------------------------------------------------------
    def _advance(self) -> None:
        """The kept states carried to this sample, x_j(t_k) = x_j(t_k-1) + dt u_j (the plant's step, so that
        on an ideal network they are the neighbours' states to the bit), with the newest inputs; an input
        that arrives at this sample then redoes its slot's step."""
        gap = self.sample - self.advanced
        if gap > 0:
            self.track_prev = self.track
            self.track = self.track + (self.dt if gap == 1 else gap * self.dt) * self.inputs
            self.advanced = self.sample

    def receive(self, deliveries: Sequence[Delivery]) -> int:
        """Event values (initial, trigger) into the event slots, restarting the kept state there;
        heartbeats into the event slots only; inputs into the input slots, redoing the kept state's
        steps since the sample the new input was computed at (one before it was sent). Each only when
        newer than the newest applied there; the others are stale."""
        if not deliveries:
            return 0
        assert self.neighbours is not None
        self._advance()
        k, applied = self.sample, 0
        for a, slot, b in self._addressed(deliveries):
            used = False
            if slot >= 0 and b.kind == "input" and b.seq > self.newest_input[slot]:
                start = b.sample - 1  # u_j(start) holds from t_start on
                if self.track_at[slot] == k:
                    pass  # the event value of this sample is the state itself
                elif start == k - 1:
                    self.track[slot] = self.track_prev[slot] + self.dt * b.state
                else:  # a delayed input: the steps since it started (or since the event value) redone at once
                    since = k - max(start, int(self.track_at[slot]))
                    self.track[slot] = self.track[slot] + (since * self.dt) * (b.state - self.inputs[slot])
                self.inputs[slot], self.newest_input[slot] = b.state, b.seq
                self.samples_applied += 1
                used = True
            elif slot >= 0 and b.kind != "input" and b.seq > self.newest_event[slot]:
                self.events[slot], self.newest_event[slot], self.have_event[slot] = b.state, b.seq, True
                if b.kind in ("initial", "trigger"):  # x_j(t_s), carried to this sample with its newest input
                    self.track[slot] = b.state if b.sample == k else b.state + ((k - b.sample) * self.dt) * self.inputs[slot]
                    self.track_at[slot] = k
                used = True
            applied += used
            if used:
                self.changed[a] = True
            else:
                self.stale_counts[a] += 1
        return applied

    # -- step 6 ----------------------------------------------------------------------------------
    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """(9): u_i = -sum_j (x_i(t_k^i) - x_j(t_k'^j)) over the neighbours whose event value it holds; then
        Def. 6's schedule for the agents whose information changed since the last call. The host calls it
        after step 4 (a provisional input) and again after the deliveries of the sample for the agents that
        had some, so each agent's last schedule of a sample is made on all it heard then."""
        u = -self._sum(self.events, self.have_event, self.own_event)
        self.u = u
        self._advance()
        if self.sample >= 1 and self.changed.any():
            self._schedule(self.changed)
        self.changed = np.zeros(len(self.ids), dtype=bool)
        return self._rows(u, only)

    def _schedule(self, who: np.ndarray) -> None:
        """From t_k on, e_i grows at rho_i = -u_i and z_i at P_i = sum_j (u_i - u_j) (15): the event at
        most s after t_k, s the first time (10) breaks (next_breaks)."""
        x = self.own_sample
        z = self._sum(self.track, self.have_event, x)  # z_i = sum_j (x_i - x_j), x_j(t_k) kept from x_j(t_k^j) and the inputs since
        rate_z = self._sum(self.inputs, self.have_event, self.u)  # sum_j (u_i - u_j)
        s = next_breaks(self.own_event - x, -self.u, z, rate_z, self.beta)
        with np.errstate(invalid="ignore", over="ignore"):
            steps = np.floor(s / self.dt)
        ok = np.isfinite(steps) & (steps < 2.0**62)
        due = self.sample + np.maximum(1.0, np.where(ok, steps, 1.0)).astype(np.int64)
        self.next_event = np.where(who, np.where(ok, due, NEVER), self.next_event)


def sends_inputs(kind: Any) -> bool:
    return isinstance(kind, DfjSelfTriggeredRule)
