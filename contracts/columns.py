"""Broadcasts and deliveries of one sample as columns: what a bank sends and receives, without an
object per message.

At N = 256 a ring sends about 66 broadcasts and 132 deliveries a sample; as one Broadcast and one
Delivery object each, built, sorted, encoded and looked at one by one, they were most of a sample's
time. `BroadcastColumns` and `DeliveryColumns` hold the same messages as arrays (the senders, their
sequence numbers, kinds and states; for deliveries also the receivers and due samples). They read as
the sequence of Broadcast / Delivery objects they stand for (an item is made when it is asked for), so
whatever takes messages one by one (a per-agent model's agents, the event clock, admission) works on
them unchanged, while the bank, the network and the codec compute on the arrays. The numbers are the
same floats either way. Like every message content, columns are never modified once made.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import overload

import numpy as np
from etswarm.contracts.messages import KINDS, Broadcast, Delivery
from etswarm.contracts.topology import AgentId

KIND_INDEX = {kind: code for code, kind in enumerate(KINDS)}


class BroadcastColumns(Sequence[Broadcast]):
    """Broadcasts of one sample, in ascending sender order."""

    __slots__ = ("sample", "senders", "seqs", "kinds", "states")

    def __init__(self, sample: int, senders: np.ndarray, seqs: np.ndarray, kinds: np.ndarray, states: np.ndarray) -> None:
        count = len(senders)
        if not (len(seqs) == len(kinds) == count and states.ndim == 2 and states.shape[0] == count):
            raise ValueError(f"BroadcastColumns: {count} senders, {len(seqs)} seqs, {len(kinds)} kinds, states {states.shape}")
        self.sample = sample
        self.senders = senders  # int64
        self.seqs = seqs  # int64
        self.kinds = kinds  # int8, codes of KINDS
        self.states = states  # float64, a row per broadcast

    @classmethod
    def of(cls, sample: int, items: Sequence[Broadcast], width: int) -> BroadcastColumns:
        """The columns of broadcasts given as objects (all of sample `sample`)."""
        if isinstance(items, BroadcastColumns):
            return items
        return cls(sample, np.array([b.sender for b in items], dtype=np.int64), np.array([b.seq for b in items], dtype=np.int64),
                   np.array([KIND_INDEX[b.kind] for b in items], dtype=np.int8),
                   np.array([b.state for b in items], dtype=float).reshape(len(items), width))

    def __len__(self) -> int:
        return len(self.senders)

    @overload
    def __getitem__(self, index: int) -> Broadcast: ...

    @overload
    def __getitem__(self, index: slice) -> Sequence[Broadcast]: ...

    def __getitem__(self, index: int | slice) -> Broadcast | Sequence[Broadcast]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        return Broadcast(int(self.senders[index]), self.sample, int(self.seqs[index]), KINDS[self.kinds[index]], self.states[index])

    def __iter__(self) -> Iterator[Broadcast]:
        kinds = [KINDS[c] for c in self.kinds.tolist()]
        for r, (i, q) in enumerate(zip(self.senders.tolist(), self.seqs.tolist(), strict=True)):
            yield Broadcast(i, self.sample, q, kinds[r], self.states[r])

    def __repr__(self) -> str:
        return f"BroadcastColumns(sample {self.sample}, senders {self.senders.tolist()[:8]}{'...' if len(self) > 8 else ''})"


class DeliveryColumns(Sequence[Delivery]):
    """Deliveries, in (receiver, sender, seq) order: row r hands receivers[r] the broadcast of senders[r]
    with sequence number seqs[r], kind kinds[r] and state states[r], sent at sample sent[r] and due at due[r]."""

    __slots__ = ("receivers", "senders", "seqs", "kinds", "sent", "due", "states", "_ordered")

    def __init__(self, receivers: np.ndarray, senders: np.ndarray, seqs: np.ndarray, kinds: np.ndarray, sent: np.ndarray,
                 due: np.ndarray, states: np.ndarray) -> None:
        count = len(receivers)
        if not (len(senders) == len(seqs) == len(kinds) == len(sent) == len(due) == count and states.ndim == 2
                and states.shape[0] == count):
            raise ValueError(f"DeliveryColumns: {count} receivers but senders {len(senders)}, seqs {len(seqs)}, kinds {len(kinds)}, "
                             f"sent {len(sent)}, due {len(due)}, states {states.shape}")
        self.receivers, self.senders, self.seqs, self.kinds = receivers, senders, seqs, kinds
        self.sent, self.due, self.states = sent, due, states
        self._ordered: bool | None = None  # in_order(), once asked (the columns are never modified)

    def in_order(self) -> bool:
        """Are the rows in (receiver, sender, seq) order, seqs ascending or equal within a pair? Computed
        from the columns (never taken from a message), once."""
        if self._ordered is None:
            r, s, q = self.receivers, self.senders, self.seqs
            r0, r1, s0, s1 = r[:-1], r[1:], s[:-1], s[1:]
            self._ordered = bool(((r1 > r0) | ((r1 == r0) & ((s1 > s0) | ((s1 == s0) & (q[1:] >= q[:-1]))))).all())
        return self._ordered

    @classmethod
    def empty(cls, width: int) -> DeliveryColumns:
        i = np.zeros(0, dtype=np.int64)
        return cls(i, i, i, np.zeros(0, dtype=np.int8), i, i, np.zeros((0, width)))

    def take(self, rows: np.ndarray) -> DeliveryColumns:
        return DeliveryColumns(self.receivers[rows], self.senders[rows], self.seqs[rows], self.kinds[rows], self.sent[rows],
                               self.due[rows], self.states[rows])

    def __len__(self) -> int:
        return len(self.receivers)

    @overload
    def __getitem__(self, index: int) -> Delivery: ...

    @overload
    def __getitem__(self, index: slice) -> Sequence[Delivery]: ...

    def __getitem__(self, index: int | slice) -> Delivery | Sequence[Delivery]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        b = Broadcast(int(self.senders[index]), int(self.sent[index]), int(self.seqs[index]), KINDS[self.kinds[index]], self.states[index])
        return Delivery(int(self.receivers[index]), int(self.due[index]), b)

    def __iter__(self) -> Iterator[Delivery]:
        kinds = [KINDS[c] for c in self.kinds.tolist()]
        rows = zip(self.receivers.tolist(), self.senders.tolist(), self.seqs.tolist(), self.sent.tolist(), self.due.tolist(), strict=True)
        for r, (receiver, sender, seq, sent, due) in enumerate(rows):
            yield Delivery(receiver, due, Broadcast(sender, sent, seq, kinds[r], self.states[r]))

    def receiver_counts(self) -> dict[AgentId, int]:
        """How many deliveries each receiver gets, in ascending receiver order."""
        r = self.receivers
        if not len(r):
            return {}
        if (r[1:] >= r[:-1]).all():  # (in order, as netem routes them: run lengths, no sort)
            change = np.empty(len(r), dtype=bool)
            change[0] = True
            np.not_equal(r[1:], r[:-1], out=change[1:])
            starts = np.flatnonzero(change)
            lengths = np.empty_like(starts)
            lengths[:-1] = starts[1:] - starts[:-1]
            lengths[-1] = len(r) - starts[-1]
            return dict(zip(r[starts].tolist(), lengths.tolist(), strict=True))
        receivers, counts = np.unique(r, return_counts=True)
        return dict(zip(receivers.tolist(), counts.tolist(), strict=True))

    def __repr__(self) -> str:
        return f"DeliveryColumns({len(self)} deliveries to {sorted(set(self.receivers.tolist()))[:8]})"


def delivery_columns(deliveries: Sequence[Delivery], width: int) -> DeliveryColumns:
    """Deliveries given as objects, as columns in the order given."""
    if isinstance(deliveries, DeliveryColumns):
        return deliveries
    return DeliveryColumns(np.array([d.receiver for d in deliveries], dtype=np.int64),
                           np.array([d.broadcast.sender for d in deliveries], dtype=np.int64),
                           np.array([d.broadcast.seq for d in deliveries], dtype=np.int64),
                           np.array([KIND_INDEX[d.broadcast.kind] for d in deliveries], dtype=np.int8),
                           np.array([d.broadcast.sample for d in deliveries], dtype=np.int64),
                           np.array([d.due for d in deliveries], dtype=np.int64),
                           np.array([d.broadcast.state for d in deliveries], dtype=float).reshape(len(deliveries), width))
