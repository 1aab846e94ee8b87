"""The followers of chapters 4 and 5 as a bank: model-based estimates, a trigger and a controller for
every agent of a host, computed as arrays over its agents and their neighbours.

One sample (docs/semantics.md), for all the bank's agents at once:

    out = bank.sense(k, states, fed, wiring)   # steps 2-4: propagate (4-9), switch, trigger (4-20)
    bank.receive(deliveries)                    # step 5: x_hat_j = expm(A d dt) x_j(t_s) (4-10)
    u = bank.control()                          # step 6: u_i = K z_hat_i (4-7), (4-43), (5-4)

Every product of a matrix with a row is written out column by column (contracts/sampling.py,
`apply_rows`), and every sum is taken in a fixed order, so that each agent's values do not depend on
which other agents share its bank: a host of one agent, of four, or the in-process engine's host of
all of them compute the same bits. FollowerAgent is a bank of one, for the event clock and for tests.
The objects do no I/O and read no clock.
"""
from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

import numpy as np
from etswarm.agent.bank import BankAgent, Wiring
from etswarm.agent.publishing import consecutive, due_now
from etswarm.contracts.columns import KIND_INDEX, BroadcastColumns, DeliveryColumns
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.rows import Index, Rows, take_rows
from etswarm.contracts.sampling import apply_rows, expm_fixed, row_norms
from etswarm.contracts.topology import AgentId
from etswarm.models.consensus.bank_rules import BankRule, stack, stateless

COLUMNS_FROM = 16  # deliveries from which receiving them as arrays beats the loop (about 70 us of numpy calls)


class Propagator:
    """expm(A d dt) for the model-based estimates (4-9)/(4-46)/(5-8), cached per delay d in samples."""

    def __init__(self, A: np.ndarray, dt: float) -> None:
        self.A = np.asarray(A, dtype=float)
        self.dt = dt
        self._cache: dict[int, np.ndarray] = {1: expm_fixed(self.A * dt)}

    def __call__(self, samples: int) -> np.ndarray:
        phi = self._cache.get(samples)
        if phi is None:
            phi = self._cache[samples] = expm_fixed(self.A * (samples * self.dt))
        return phi


class FollowerBank:
    """Followers `ids`: each keeps estimates x_hat_j of itself and of its neighbours, reset only by
    broadcasts. The estimates live in one array of slots: slot a is agent a's own (a in bank order),
    further slots are (agent, neighbour) pairs, made the first time the pair is neighbours; `have`
    says which slots hold an estimate (a neighbour's first broadcast may not have arrived yet).

    The arrays are replaced, never written into, once a sample has used them (`immutable_arrays`):
    a saved copy of the bank (agent/lookahead.py) may share them."""

    def __init__(self, ids: Sequence[AgentId], K: np.ndarray, rules: Sequence[Any], propagator: Propagator,
                 heartbeat: int | None = None) -> None:
        if list(ids) != sorted(set(ids)) or not ids:
            raise ValueError(f"FollowerBank: agent ids ascending and distinct, not {list(ids)}")
        if len(rules) != len(ids):
            raise ValueError(f"FollowerBank: one rule per agent ({len(ids)}), not {len(rules)}")
        self.ids = tuple(ids)
        self._name = self.ids[0] if len(self.ids) == 1 else f"bank {self.ids[0]}..{self.ids[-1]}"  # what a sample error names
        self.index = Index(self.ids)
        self.K = np.asarray(K, dtype=float)
        self.rule: BankRule = stack(rules)
        self.immutable_arrays = stateless(self.rule)
        self.phi = propagator
        self.heartbeat = heartbeat  # samples without a broadcast before a heartbeat re-broadcast (None: off)
        n = self.K.shape[1]
        count = len(self.ids)
        self.H = np.zeros((count, n))  # estimates, one row a slot
        self.have = np.zeros(count, dtype=bool)
        self.slot: dict[tuple[int, AgentId], int] = {}  # (agent index, neighbour id) -> slot
        self.newest = np.full(count, -1, dtype=np.int64)  # per slot: the newest seq applied there (-1: none)
        self.neighbours: list[frozenset[AgentId]] | None = None  # per agent; None until sample 0
        self.sample = -1
        self.seq = np.zeros(count, dtype=np.int64)  # per agent: the seq of its next broadcast
        self._id_array = np.array(self.ids, dtype=np.int64)
        self._agent_of = np.full(max(self.ids) + 1, -1, dtype=np.int64)  # agent id -> its index in the bank (-1: not here)
        self._agent_of[self._id_array] = np.arange(count)
        self._span = 1
        self._pair_keys = np.zeros(0, dtype=np.int64)
        self._pair_slots = np.zeros(0, dtype=np.intp)
        self.stale_counts = [0] * count
        self.last_broadcast = np.zeros(count, dtype=np.int64)
        self.states = np.zeros((count, n))  # x_i(t_k) as sensed
        self._none = np.zeros(count, dtype=bool)  # no agent switched (read only: shared by every sample without a switch)
        self._none.flags.writeable = False
        self._all = ~self._none
        self._all.flags.writeable = False
        self.fed = np.zeros((0, n))  # the states the agents are fed at t_k, in `_fed_ids` order
        self._z: np.ndarray | None = None  # z_hat of this sample while no estimate changed since sense computed it
        self._wiring_key: Any = None
        self._fed_ids: tuple[AgentId, ...] = ()
        self._fed_columns: list[tuple[np.ndarray, np.ndarray | None]] = []  # per column d: (row in `fed`, who has a d-th; None: all)
        self._neighbour_columns: list[tuple[np.ndarray, np.ndarray]] = []  # per column d: (slot, agent has a d-th)
        # z_hat's terms (_z_of): per column d and agent, the row of [H; fed; a zero row] it takes (the zero row
        # where the agent has no d-th term), whether any is absent, and the columns and `have` they are of
        self._terms: tuple[np.ndarray, np.ndarray | None] = (np.zeros((0, count), dtype=np.intp), None)
        self._terms_of: tuple[Any, ...] | None = None
        self._zero_row = np.zeros((1, n))
        self._zero_row.flags.writeable = False

    def shared_parts(self) -> tuple[Any, ...]:
        return (self.K, self.phi)

    # -- steps 2 to 4 --------------------------------------------------------------------------
    def sense(self, sample: int, states: Mapping[AgentId, np.ndarray], fed: Mapping[AgentId, np.ndarray], wiring: Wiring,
              *, allow_gap: bool = False) -> Sequence[Broadcast]:
        """Sense x_i(t_k) and the leaders each agent is fed; return the broadcasts they send at t_k (columns)."""
        gap = consecutive(self._name, sample, self.sample, allow_gap)  # type: ignore[arg-type]
        self.sample = sample
        self.states = take_rows(states, self.ids)
        if wiring.key != self._wiring_key:
            self._wire_fed(wiring)
        self.fed = take_rows(fed, self._fed_ids, self.K.shape[1]).reshape(len(self._fed_ids), self.K.shape[1])
        if self.neighbours is None:  # t = 0: every follower broadcasts its initial state
            self.neighbours = list(wiring.neighbours)
            self._wire_neighbours()
            self._wiring_key = wiring.key
            return self._broadcast(np.ones(len(self.ids), dtype=bool), np.full(len(self.ids), KIND_INDEX["initial"], dtype=np.int8))
        self.H = apply_rows(self.H, self.phi(gap))  # step 2
        switched, unswitched = self._none, self._all
        if wiring.key != self._wiring_key:  # step 3: the topology may have switched for some agents
            switched = self._switch(wiring)
            self._wiring_key = wiring.key
            if switched.any():  # x_hat_i = x_i(t_k) before the trigger, as the switch broadcast sets it
                H = self.H.copy()
                H[: len(self.ids)][switched] = self.states[switched]
                self.H = H
            unswitched = ~switched
        errors = self.H[: len(self.ids)] - self.states  # e_i = x_hat_i - x_i (4-11)
        z = self._z = self.z_hat()
        fired = self.rule.fires(sample, sample * self.phi.dt, row_norms(errors), row_norms(z), errors, z, self.states, unswitched)  # step 4
        beat = None
        if self.heartbeat:  # refreshes neighbours whose copy a lost message left stale
            beat = unswitched & ~fired & (sample - self.last_broadcast >= self.heartbeat)
        who = fired if switched is self._none else switched | fired
        if beat is not None:
            who = who | beat
        if not np.count_nonzero(who):  # (a third of ndarray.any's time on a few agents)
            return []
        kinds = np.where(switched, KIND_INDEX["switch"], KIND_INDEX["trigger"]).astype(np.int8)
        if beat is not None:
            kinds[beat] = KIND_INDEX["heartbeat"]
        return self._broadcast(who, kinds)

    def _broadcast(self, who: np.ndarray, kinds: np.ndarray) -> BroadcastColumns:
        """The broadcasts of the agents `who`, of kinds `kinds` (per agent, codes of KINDS)."""
        H = self.H.copy()
        H[: len(self.ids)][who] = self.states[who]
        self.H = H
        rows = np.flatnonzero(who)
        if self._z is not None:  # only the senders' z_hat moves: their own estimate is reset, nobody's copy of it is
            z = self._z.copy()
            z[rows] = self._z_of(rows)
            self._z = z
        self.last_broadcast = np.where(who, self.sample, self.last_broadcast)
        seqs = self.seq[rows]
        self.seq = self.seq + who
        return BroadcastColumns(self.sample, self._id_array[rows], seqs, kinds[rows],
                                self.states[rows])

    def _switch(self, wiring: Wiring) -> np.ndarray:
        """Step 3: estimates of lost neighbours dropped; an agent that gained one sends a switch broadcast."""
        assert self.neighbours is not None
        switched = np.zeros(len(self.ids), dtype=bool)
        changed, lost = False, []
        for a, now in enumerate(wiring.neighbours):
            before = self.neighbours[a]
            if now is before or now == before:
                continue
            changed = True
            lost += [self.slot[a, j] for j in before - now]
            self.neighbours[a] = now
            switched[a] = bool(now - before)
        if lost:
            self.newest = self.newest.copy()
            self.newest[lost] = -1
            self.have, H = self.have.copy(), self.H.copy()
            self.have[lost] = False
            H[lost] = 0.0
            self.H = H
        if changed:
            self._wire_neighbours()
        return switched

    def _wire_fed(self, wiring: Wiring) -> None:
        """The rows of `fed` each agent sums over, column by column, for a new wiring."""
        self._fed_ids = tuple(sorted({j for leaders in wiring.fed for j in leaders}))
        row = {j: r for r, j in enumerate(self._fed_ids)}
        self._fed_columns = [(rows, None if has.all() else has[:, None]) for rows, has in _columns([[row[j] for j in leaders] for leaders in wiring.fed])]

    def _wire_neighbours(self) -> None:
        """The slots each agent's z_hat sums over, column by column in ascending neighbour id, making
        a slot for every neighbour an agent has for the first time."""
        assert self.neighbours is not None
        rows: list[list[int]] = []
        for a, neighbours in enumerate(self.neighbours):
            slots = []
            for j in sorted(neighbours):
                slot = self.slot.get((a, j))
                if slot is None:
                    slot = self.slot[a, j] = len(self.H)
                    self.H = np.vstack([self.H, np.zeros((1, self.H.shape[1]))])
                    self.have = np.append(self.have, False)
                    self.newest = np.append(self.newest, -1)
                slots.append(slot)
            rows.append(slots)
        self._neighbour_columns = _columns(rows)
        # (agent, neighbour) -> slot as sorted keys a * span + j, for receiving columns (_receive_columns)
        self._span = 1 + max([*self.ids, *(j for nbrs in self.neighbours for j in nbrs)])
        keys = [(a * self._span + j, self.slot[a, j]) for a, nbrs in enumerate(self.neighbours) for j in nbrs]
        keys.sort()
        self._pair_keys = np.array([k for k, _ in keys], dtype=np.int64)
        self._pair_slots = np.array([slot for _, slot in keys], dtype=np.intp)

    # -- step 5 --------------------------------------------------------------------------------
    def receive(self, deliveries: Sequence[Delivery]) -> int:
        """Apply neighbours' broadcasts: x_hat_j = expm(A d dt) x_j(t_s) (4-10); stale ones are counted.

        In the order given: a delivery is applied when its receiver has the sender as a neighbour and its
        seq is newer than the last applied in that slot (of two copies of one broadcast the second is
        stale). The estimates are written once per slot, from the last delivery applied there."""
        if not deliveries:
            return 0
        if isinstance(deliveries, DeliveryColumns) and self.neighbours is not None and len(deliveries) >= COLUMNS_FROM:
            applied = self._receive_columns(deliveries)
            if applied is not None:
                return applied
        sample, index, slot_of, neighbours, newest = self.sample, self.index, self.slot, self.neighbours, self.newest
        top: dict[int, int] = {}  # slot -> the newest seq applied there, this call included
        last: dict[int, Delivery] = {}  # slot -> the last delivery applied there
        applied = 0
        for d in deliveries:
            if d.due != sample:
                due_now(d.receiver, d, sample)  # raises: a delivery of another sample
            b = d.broadcast
            a = index[d.receiver]
            slot = slot_of.get((a, b.sender), -1) if neighbours is not None and b.sender in neighbours[a] else -1
            if slot >= 0:
                seen = top.get(slot)
                if seen is None:
                    seen = int(newest[slot])
                if b.seq > seen:
                    top[slot] = b.seq
                    last[slot] = d
                    applied += 1
                    continue
            self.stale_counts[a] += 1
        if not last:
            return 0
        slots = np.fromiter(last, dtype=np.intp, count=len(last))
        H, have, newest = self.H.copy(), self.have.copy(), newest.copy()
        for slot, d in last.items():
            b = d.broadcast
            H[slot] = b.state if d.due == b.sample else apply_rows(b.state.reshape(1, -1), self.phi(d.due - b.sample))[0]
        have[slots] = True
        newest[slots] = np.fromiter(top.values(), dtype=np.int64, count=len(top))
        self.H, self.have, self.newest = H, have, newest
        self._z = None
        return applied

    def _receive_columns(self, d: DeliveryColumns) -> int | None:
        """`receive` on columns in (receiver, sender, seq) order, as arrays (None: not in that order, so
        the loop above applies them one by one). The deliveries into one slot are then consecutive with
        ascending seq, so a delivery is applied when its seq is above the slot's newest and the seq
        before it in the slot; the last applied in each slot is the one whose estimate stands."""
        sample = self.sample
        late = np.flatnonzero(d.due != sample)
        if len(late):
            due_now(int(d.receivers[late[0]]), d[int(late[0])], sample)  # raises
        receivers, senders, seqs = d.receivers, d.senders, d.seqs
        if not d.in_order():
            return None
        known = (receivers >= 0) & (receivers < len(self._agent_of))
        a = np.where(known, self._agent_of[np.where(known, receivers, 0)], -1)
        if (a < 0).any():
            raise KeyError(f"a delivery for agent {int(receivers[np.flatnonzero(a < 0)[0]])}, not an agent of this bank {list(self.ids)[:8]}")
        keys = a * self._span + senders
        pos = np.minimum(np.searchsorted(self._pair_keys, keys), max(len(self._pair_keys) - 1, 0))
        found = (senders >= 0) & (senders < self._span) & (self._pair_keys[pos] == keys) if len(self._pair_keys) else np.zeros(len(d), dtype=bool)
        slots = np.where(found, self._pair_slots[pos] if len(self._pair_slots) else 0, -1)
        before = np.where(found, self.newest[np.where(found, slots, 0)], 0)
        same = np.zeros(len(d), dtype=bool)
        same[1:] = found[1:] & (slots[1:] == slots[:-1])
        before[1:] = np.where(same[1:], np.maximum(before[1:], seqs[:-1]), before[1:])
        applied = found & (seqs > before)
        stale = np.bincount(a[~applied], minlength=len(self.ids))
        if stale.any():
            self.stale_counts = [n + int(m) for n, m in zip(self.stale_counts, stale.tolist(), strict=True)]
        rows = np.flatnonzero(applied)
        if not len(rows):
            return 0
        ends = np.empty(len(rows), dtype=bool)  # the last applied delivery of each slot
        ends[-1] = True
        np.not_equal(slots[rows][1:], slots[rows][:-1], out=ends[:-1])
        last = rows[ends]
        H, have, newest = self.H.copy(), self.have.copy(), self.newest.copy()
        delay = d.due[last] - d.sent[last]
        now = last[delay == 0]
        H[slots[now]] = d.states[now]
        for k in np.unique(delay[delay > 0]).tolist():  # propagated over their delay (4-10)
            late_rows = last[delay == k]
            H[slots[late_rows]] = apply_rows(d.states[late_rows], self.phi(k))
        have[slots[last]] = True
        newest[slots[last]] = seqs[last]
        self.H, self.have, self.newest = H, have, newest
        self._z = None
        return int(len(rows))

    # -- step 6 --------------------------------------------------------------------------------
    def z_hat(self) -> np.ndarray:
        """(4-8)/(4-44)/(5-5): sum_j (x_hat_j - x_hat_i) + sum_l (x_l - x_hat_i), ascending ids.

        A neighbour whose first broadcast has not arrived yet (only under network delay) is left out."""
        return self._z_of(None)

    def _z_of(self, agents: np.ndarray | None) -> np.ndarray:
        """z_hat of the agents at these rows of the bank (None: all), each row's arithmetic the same
        whichever rows are asked for.

        Every term x_j - x_hat_i is taken in one take from [H; fed] and one subtract, then the terms are
        added column by column into zeros: the same operations in the same order, hence the same bits,
        as z = z + (x_j - x_hat_i) for each j in turn. Where an agent has no d-th term its column holds
        +0.0 (the zero row, not subtracted), and z + 0.0 is z: z starts at +0.0 and a sum is -0.0 only
        when both of its terms are, so z is never -0.0."""
        rows, present = self._term_rows()
        n = self.H.shape[1]
        own = self.H[: len(self.ids)] if agents is None else self.H.take(agents, axis=0)
        z = np.zeros(own.shape)
        if not len(rows):
            return z
        if agents is not None:
            rows = rows[:, agents]
            present = None if present is None else present[:, agents]
        terms = np.concatenate((self.H, self.fed, self._zero_row)).take(rows.ravel(), axis=0).reshape(len(rows), len(own), n)
        if present is None:
            np.subtract(terms, own, out=terms)
        else:
            np.subtract(terms, own, out=terms, where=present)
        for term in terms:
            np.add(z, term, out=z)
        return z

    def _term_rows(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Per column d (neighbours' in ascending id, then the fed leaders') and agent, the row of
        [H; fed; zero row] its d-th term takes, and where it has one (None: every agent has every term).
        A neighbour whose first broadcast has not arrived yet (only under network delay) has none."""
        of = self._terms_of
        if of is not None and of[0] is self._neighbour_columns and of[1] is self._fed_columns and of[2] is self.have and of[3] == len(self.H):
            return self._terms
        zero = len(self.H) + len(self._fed_ids)
        columns = [np.where(has & self.have[slots], slots, zero) for slots, has in self._neighbour_columns]
        columns += [len(self.H) + rows if mask is None else np.where(mask[:, 0], len(self.H) + rows, zero) for rows, mask in self._fed_columns]
        rows = np.array(columns, dtype=np.intp).reshape(len(columns), len(self.ids))
        absent = rows == zero
        self._terms = (rows, ~absent[:, :, None] if absent.any() else None)
        self._terms_of = (self._neighbour_columns, self._fed_columns, self.have, len(self.H))
        return self._terms

    def control(self, only: Collection[AgentId] | None = None) -> Mapping[AgentId, np.ndarray]:
        """u_i = K z_hat_i (4-7), (4-43), (5-4) of every agent (or of `only` those of them here); the
        z_hat of steps 2-4 when step 5 changed no estimate."""
        if only is None:
            z = self._z if self._z is not None else self.z_hat()
            return Rows(self.ids, apply_rows(z, self.K), self.index)
        wanted = np.sort(np.fromiter(only, dtype=np.int64, count=len(only)))
        wanted = wanted[(wanted >= 0) & (wanted < len(self._agent_of))]
        rows = self._agent_of[wanted]
        here = rows >= 0
        rows = rows[here]
        z = self._z.take(rows, axis=0) if self._z is not None else self._z_of(rows)
        return Rows(tuple(wanted[here].tolist()), apply_rows(z, self.K))

    def stale(self) -> dict[AgentId, int]:
        return {i: self.stale_counts[a] for a, i in enumerate(self.ids)}

    def link_drops(self) -> dict[str, dict[str, int]]:
        return {}

    def estimates(self, agent: AgentId) -> dict[AgentId, np.ndarray]:
        """What agent `agent` holds: its own estimate and those of its neighbours heard from."""
        a = self.index[agent]
        held = {agent: self.H[a]} if self.sample >= 0 else {}
        held.update({j: self.H[slot] for (b, j), slot in self.slot.items() if b == a and self.have[slot]})
        return held


def _columns(rows: list[list[int]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Ragged rows of indices as columns: column d holds each row's d-th index (0 where it has none)
    and whether it has one."""
    width = max((len(r) for r in rows), default=0)
    return [(np.array([r[d] if d < len(r) else 0 for r in rows], dtype=np.intp), np.array([d < len(r) for r in rows], dtype=bool))
            for d in range(width)]


def one_agent(bank: Any) -> BankAgent:
    """A bank of one agent as an agent: a FollowerAgent (its estimates open to inspection) for a FollowerBank,
    else a BankAgent (a bank of the rules that exchange state samples)."""
    return FollowerAgent(bank) if isinstance(bank, FollowerBank) else BankAgent(bank)


class FollowerAgent(BankAgent):
    """Follower i on its own: a FollowerBank of one agent, with what it holds open to inspection."""

    bank: FollowerBank

    @classmethod
    def single(cls, agent_id: AgentId, K: np.ndarray, rule: Any, propagator: Propagator, heartbeat: int | None = None) -> FollowerAgent:
        return cls(FollowerBank([agent_id], K, [rule], propagator, heartbeat))

    @property
    def estimates(self) -> dict[AgentId, np.ndarray]:
        return self.bank.estimates(self.id)

    def z_hat(self) -> np.ndarray:
        z: np.ndarray = self.bank.z_hat()[0]
        return z

