"""The record of a run's broadcasts, compact: 13 bytes a broadcast instead of a tuple of Python objects.

One row per inter-agent broadcast: (sample, sender, kind, seq), the rows of events.csv (state samples,
kind "sample", and inputs, kind "input", among them: `events_only` leaves them out). Netem keeps one
(it receives every broadcast by protocol) and sends it in its report as packed columns; the
orchestrator keeps one from its tap (the live view, and the record of a run that ended early). Rows
iterate as tuples and sort as tuples would (kinds are coded in alphabetical order). Pure.
"""
from __future__ import annotations

from array import array
from collections.abc import Iterator
from typing import Any

import numpy as np
from etswarm.contracts.messages import EXCHANGE_KINDS, KINDS

KIND_CODES = {kind: code for code, kind in enumerate(sorted(KINDS))}  # tuple order of the kind names
KIND_NAMES = sorted(KINDS)
EXCHANGE_CODES = np.array([KIND_CODES[kind] for kind in EXCHANGE_KINDS], dtype=np.int8)
FROM_MESSAGE_CODES = np.array([KIND_CODES[kind] for kind in KINDS], dtype=np.int8)  # a message's kind code (its index in KINDS) -> ours
COLUMNS = (("sample", "i"), ("sender", "i"), ("kind", "b"), ("seq", "i"))

Row = tuple[int, int, str, int]


class EventLog:
    def __init__(self) -> None:
        self.sample, self.sender, self.kind, self.seq = (array(code) for _name, code in COLUMNS)

    def append(self, sample: int, sender: int, kind: str, seq: int) -> None:
        self.sample.append(sample)
        self.sender.append(sender)
        self.kind.append(KIND_CODES[kind])
        self.seq.append(seq)

    def extend(self, samples: np.ndarray, senders: np.ndarray, kinds: Any, seqs: np.ndarray) -> None:
        """Several rows at once: columns of equal length, kinds as names or as their codes (an int8 array of
        KIND_CODES values)."""
        self.sample.frombytes(np.asarray(samples, dtype=np.int32).tobytes())
        self.sender.frombytes(np.asarray(senders, dtype=np.int32).tobytes())
        codes = kinds if isinstance(kinds, np.ndarray) and kinds.dtype == np.int8 else np.array([KIND_CODES[k] for k in kinds], dtype=np.int8)
        self.kind.frombytes(codes.tobytes())
        self.seq.frombytes(np.asarray(seqs, dtype=np.int32).tobytes())

    def __len__(self) -> int:
        return len(self.sample)

    def __iter__(self) -> Iterator[Row]:
        for k, i, c, q in zip(self.sample, self.sender, self.kind, self.seq, strict=True):
            yield k, i, KIND_NAMES[c], q

    def __eq__(self, other: object) -> bool:
        return isinstance(other, EventLog) and list(self) == list(other)

    def columns(self) -> dict[str, np.ndarray]:
        return {name: np.frombuffer(getattr(self, name), dtype=code) if len(self) else np.zeros(0, dtype=code)
                for name, code in COLUMNS}

    def sorted(self) -> EventLog:
        """The rows in tuple order (sample, sender, kind, seq)."""
        c = self.columns()
        order = np.lexsort((c["seq"], c["kind"], c["sender"], c["sample"]))
        return self.taken(order)

    def events_only(self) -> EventLog:
        """The rows that are events: without the state samples (kind "sample") and inputs (kind "input")
        of the rules that exchange them (EXCHANGE_KINDS); the log itself when it has none."""
        kinds = self.columns()["kind"]
        samples = np.isin(kinds, EXCHANGE_CODES)
        return self.taken(np.flatnonzero(~samples)) if samples.any() else self

    def before(self, sample: int) -> EventLog:
        """The rows of samples before `sample`, in their order."""
        return self.taken(np.flatnonzero(self.columns()["sample"] < sample))

    def count_before(self, sample: int) -> int:
        return int(np.count_nonzero(self.columns()["sample"] < sample))

    def taken(self, rows: np.ndarray) -> EventLog:
        out = EventLog()
        columns = self.columns()
        for name, code in COLUMNS:
            setattr(out, name, array(code, np.ascontiguousarray(columns[name][rows]).tobytes()))
        return out

    # -- in a report: packed columns (msgpack bin), not a list of lists --------------------------------
    def packed(self) -> dict[str, bytes]:
        return {name: getattr(self, name).tobytes() for name, _code in COLUMNS}

    @classmethod
    def unpacked(cls, packed: Any) -> EventLog:
        """The log a report carried; ValueError when it is not packed columns of one length."""
        if not isinstance(packed, dict) or any(not isinstance(packed.get(name), bytes) for name, _ in COLUMNS):
            raise ValueError(f"expected packed columns {', '.join(n for n, _ in COLUMNS)}")
        out = cls()
        for name, code in COLUMNS:
            column = array(code)
            column.frombytes(packed[name])
            setattr(out, name, column)
        kinds = np.frombuffer(out.kind, dtype=np.int8) if len(out.kind) else np.zeros(0, dtype=np.int8)
        if len({len(getattr(out, name)) for name, _ in COLUMNS}) != 1 or ((kinds < 0) | (kinds >= len(KIND_NAMES))).any():
            raise ValueError("columns of different lengths, or an unknown kind")
        return out
