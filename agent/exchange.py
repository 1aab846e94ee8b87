"""The kit of banks whose agents exchange state samples with their neighbours: besides the event
broadcasts their rules fire, every agent sends its state sample (Broadcast kind "sample", through
netem, so that loss and delay apply; counted apart from the events) at each check. A model's rules
that test against the neighbours' current states, as their papers state them, subclass SampleExchange
and write only the decision (`sense`) and the control (`control`): models/average/exchange.py (DFJ
2012, Meng & Chen 2013) and models/directed/sensed.py (Hu et al. 2020).

What it keeps per (agent, neighbour) slot, made at sample 0: the neighbour's newest event value and its
newest state sample, each with the newest seq applied. Sums over the neighbours run column by column
in ascending neighbour id, so that every grouping of agents into hosts computes the same bits. Pure:
no I/O, no clock.
"""
from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np
from etswarm.agent.bank import Wiring
from etswarm.agent.publishing import due_now
from etswarm.contracts.columns import KIND_INDEX, BroadcastColumns
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.rows import Index, Rows
from etswarm.contracts.topology import AgentId

SAMPLE, INITIAL, TRIGGER, HEARTBEAT = KIND_INDEX["sample"], KIND_INDEX["initial"], KIND_INDEX["trigger"], KIND_INDEX["heartbeat"]


class SampleExchange:
    """The agents `ids` of one host: the slots of their neighbours' event values and state samples, the
    sums over them, the broadcasts of a sample and their receipt."""

    immutable_arrays = False  # (the event clock, which saves copies of banks, refuses the rules that exchange samples)

    def __init__(self, ids: Sequence[AgentId], heartbeat: int | None = None) -> None:
        if list(ids) != sorted(set(ids)) or not ids:
            raise ValueError(f"{type(self).__name__}: agent ids ascending and distinct, not {list(ids)}")
        self.ids = tuple(ids)
        self.index = Index(self.ids)
        self.heartbeat = heartbeat
        self.sample = -1
        self.neighbours: tuple[frozenset[AgentId], ...] | None = None
        self._id_array = np.array(self.ids, dtype=np.int64)
        self.seq = np.zeros(len(self.ids), dtype=np.int64)
        self.last_event = np.zeros(len(self.ids), dtype=np.int64)
        self.stale_counts = np.zeros(len(self.ids), dtype=np.int64)
        self.samples_applied = 0  # state samples applied (the others are in stale)

    def _wire(self, wiring: Wiring, n: int) -> None:
        self.neighbours = wiring.neighbours
        self.slot: dict[tuple[int, AgentId], int] = {}
        rows: list[list[int]] = []
        for a, nbrs in enumerate(self.neighbours):
            rows.append([self.slot.setdefault((a, j), len(self.slot)) for j in sorted(nbrs)])
        slots = len(self.slot)
        self.events = np.zeros((slots, n))  # the neighbours' event values
        self.samples = np.zeros((slots, n))  # the neighbours' newest state samples
        self.have_event = np.zeros(slots, dtype=bool)
        self.have_sample = np.zeros(slots, dtype=bool)
        self.newest_event = np.full(slots, -1, dtype=np.int64)
        self.newest_sample = np.full(slots, -1, dtype=np.int64)
        width = max((len(r) for r in rows), default=0)
        self._columns = [(np.array([r[d] if d < len(r) else 0 for r in rows], dtype=np.intp),
                          np.array([d < len(r) for r in rows], dtype=bool)) for d in range(width)]

    def _sum(self, values: np.ndarray, have: np.ndarray, own: np.ndarray) -> np.ndarray:
        """sum_j (own_i - values_j) over each agent's neighbours heard from, in ascending neighbour id."""
        total = np.zeros_like(own)
        for slots, has in self._columns:
            mask = (has & have[slots])[:, None]
            total = np.where(mask, total + (own - values[slots]), total)
        return total

    def _sent(self, parts: list[tuple[np.ndarray, int, np.ndarray]]) -> BroadcastColumns:
        """The broadcasts of this sample in (sender, seq) order, from `parts` (who, kind code, values per
        agent): per agent in the order of `parts` (its event or heartbeat first, then its sample)."""
        rows, kinds, values = [], [], []
        for who, kind, value in parts:
            r = np.flatnonzero(who)
            rows.append(r)
            kinds.append(np.full(len(r), kind, dtype=np.int8))
            values.append(value[r])
        row = np.concatenate(rows)
        order = np.argsort(row, kind="stable")
        row, kind_codes, states = row[order], np.concatenate(kinds)[order], np.concatenate(values)[order]
        firsts = np.r_[True, row[1:] != row[:-1]]
        offset = np.arange(len(row)) - np.maximum.accumulate(np.where(firsts, np.arange(len(row)), 0))  # 0, 1 within an agent
        seqs = self.seq[row] + offset
        self.seq = self.seq + np.bincount(row, minlength=len(self.ids))
        return BroadcastColumns(self.sample, self._id_array[row], seqs, kind_codes, states)

    # -- step 5 ----------------------------------------------------------------------------------
    def _addressed(self, deliveries: Sequence[Delivery]) -> list[tuple[int, int, Broadcast]]:
        """Each delivery of this sample as (receiver's row, its slot of the sender or -1, the broadcast)."""
        out = []
        for d in deliveries:
            due_now(d.receiver, d, self.sample)
            a = self.index[d.receiver]
            out.append((a, self.slot.get((a, d.broadcast.sender), -1), d.broadcast))
        return out

    def receive(self, deliveries: Sequence[Delivery]) -> int:
        """Event values into the event slots, state samples into the sample slots (the initial broadcast
        into both), each only when newer than the newest applied there; the others are stale."""
        if not deliveries:
            return 0
        assert self.neighbours is not None
        events, samples = self.events.copy(), self.samples.copy()
        applied = 0
        for a, slot, b in self._addressed(deliveries):
            used = False
            if slot >= 0 and b.kind in ("sample", "initial") and b.seq > self.newest_sample[slot]:
                samples[slot], self.newest_sample[slot], self.have_sample[slot] = b.state, b.seq, True
                self.samples_applied += b.kind == "sample"
                used = True
            if slot >= 0 and b.kind != "sample" and b.seq > self.newest_event[slot]:
                events[slot], self.newest_event[slot], self.have_event[slot] = b.state, b.seq, True
                used = True
            applied += used
            if not used:
                self.stale_counts[a] += 1
        self.events, self.samples = events, samples
        return applied

    # -- step 6 ----------------------------------------------------------------------------------
    def _rows(self, u: np.ndarray, only: Collection[AgentId] | None) -> Rows:
        """The inputs `u` (a row per agent) of every agent, or of those of `only` this bank holds."""
        if only is None:
            return Rows(self.ids, u, self.index)
        chosen = tuple(i for i in sorted(only) if i in self.index)
        return Rows(chosen, u[[self.index[i] for i in chosen]])

    def stale(self) -> dict[AgentId, int]:
        return {i: int(n) for i, n in zip(self.ids, self.stale_counts.tolist(), strict=True)}

    def link_drops(self) -> dict[str, dict[str, int]]:
        return {}
