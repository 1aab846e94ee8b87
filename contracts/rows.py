"""Per-agent vectors held as one matrix: the states a plant senses, the inputs a bank computes.

A role that computes its agents as arrays hands them on as `Rows`: a read-only mapping from agent id to
its vector, backed by one matrix (row r is agent ids[r]). Whoever reads it as a mapping sees what a dict
of vectors would show (the codec, admission, a per-agent model); whoever computes on arrays takes the
rows it needs in one indexing (`take_rows`) instead of stacking one vector per agent, which at N = 256
was most of a sample's time. The values are the same floats either way, so nothing downstream can tell
the difference in its bits. Like every message content, a Rows is never modified after it is made: its
matrix is the producer's and is not copied.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np
from etswarm.contracts.topology import AgentId


class Index(dict[AgentId, int]):
    """Agent id -> row, remembering the rows of the selections asked of it (a plant's sensing asks
    for the same agents at every sample)."""

    def __init__(self, ids: tuple[AgentId, ...]) -> None:
        super().__init__((i, r) for r, i in enumerate(ids))
        self.selections: dict[tuple[AgentId, ...], tuple[np.ndarray, Index, np.ndarray | slice]] = {}
        self._lookup: np.ndarray | None = None  # agent id -> row (-1: not here), made when first asked for

    def rows_of(self, ids: Sequence[AgentId]) -> np.ndarray | None:
        """The rows of `ids` as one array, computed as arrays (a new selection every time, not kept);
        None when one of them is not here."""
        if self._lookup is None:
            self._lookup = lookup_of(np.fromiter(self.keys(), dtype=np.int64, count=len(self)))
        return rows_in(self._lookup, ids)

    def select(self, ids: tuple[AgentId, ...]) -> tuple[np.ndarray, Index]:
        """(the rows of `ids`, the Index of a matrix made of those rows)"""
        rows, index, _ = self.selection(ids)
        return rows, index

    def selection(self, ids: tuple[AgentId, ...]) -> tuple[np.ndarray, Index, np.ndarray | slice]:
        """`select`'s rows and Index, and the rows as a slice when they are consecutive (a view of the
        matrix in a tenth of the time a copy of a few rows takes), else the rows again."""
        found = self.selections.get(ids)
        if found is None:
            if len(self.selections) >= 64:
                self.selections.clear()
            rows = np.fromiter((self[i] for i in ids), dtype=np.intp, count=len(ids))
            window: np.ndarray | slice = rows
            if len(rows) and bool(np.all(np.diff(rows) == 1)):
                window = slice(int(rows[0]), int(rows[-1]) + 1)
            found = self.selections[ids] = (rows, Index(ids), window)
        return found


def lookup_of(ids: np.ndarray) -> np.ndarray:
    """Agent id -> its row among `ids` (-1: not among them), as one array indexed by id (ids >= 0)."""
    lookup = np.full(int(ids.max()) + 1 if len(ids) else 0, -1, dtype=np.intp)
    lookup[ids] = np.arange(len(ids))
    return lookup


def rows_in(lookup: np.ndarray, ids: Sequence[AgentId]) -> np.ndarray | None:
    """The rows of `ids` in a `lookup_of` table; None when one of them has none."""
    wanted = np.fromiter(ids, dtype=np.int64, count=len(ids))
    if len(wanted) and (wanted.min() < 0 or wanted.max() >= len(lookup)):
        return None
    rows = lookup[wanted]
    return None if (rows < 0).any() else rows


class Rows(Mapping[AgentId, np.ndarray]):
    __slots__ = ("ids", "matrix", "_row")

    def __init__(self, ids: tuple[AgentId, ...], matrix: np.ndarray, row: Index | None = None) -> None:
        if matrix.ndim != 2 or matrix.shape[0] != len(ids):
            raise ValueError(f"Rows: a matrix of {len(ids)} rows expected for agents {list(ids)[:8]}, found shape {matrix.shape}")
        self.ids = ids
        self.matrix = matrix
        self._row = row  # made when first asked for (a Rows that is only taken whole never needs it)

    @property
    def index(self) -> Index:
        if self._row is None:
            self._row = Index(self.ids)
        return self._row

    def __getitem__(self, agent: AgentId) -> np.ndarray:
        return self.matrix[self.index[agent]]

    def rows_of(self, ids: Sequence[AgentId]) -> np.ndarray | None:
        """The rows of `ids` as one array (None when one of them is not here), from the ids as an array:
        a Rows decoded off the wire needs no Index for it (building one costs a dict of every id)."""
        if self._row is not None:
            return self._row.rows_of(ids)
        return rows_in(lookup_of(np.fromiter(self.ids, dtype=np.int64, count=len(self.ids))), ids)

    def __iter__(self) -> Iterator[AgentId]:
        return iter(self.ids)

    def __len__(self) -> int:
        return len(self.ids)

    def __contains__(self, agent: object) -> bool:
        return agent in self.index

    def __repr__(self) -> str:
        return f"Rows({list(self.ids)[:8]}{'...' if len(self.ids) > 8 else ''}, shape={self.matrix.shape})"

    def indices(self, ids: Sequence[AgentId]) -> np.ndarray:
        return self.index.select(tuple(ids))[0]

    def subset(self, ids: tuple[AgentId, ...]) -> Rows:
        """The rows of these agents (one indexing; the same object when they are all of them)."""
        if ids == self.ids:
            return self
        _, index, window = self.index.selection(ids)
        return Rows(ids, self.matrix[window], index)  # (a view when the rows are consecutive: a Rows is never written into)


SMALL = 8  # agents up to which the codec sends vectors as a map of lists (cheaper to encode and decode than one matrix)


def select(vectors: Mapping[AgentId, np.ndarray], ids: Sequence[AgentId]) -> Mapping[AgentId, np.ndarray]:
    """The vectors of `ids` (Rows of Rows, a dict of a dict): one indexing, whose rows a bank then takes
    whole (the codec sends a few of them as a map of lists either way)."""
    if isinstance(vectors, Rows):
        return vectors.subset(tuple(ids))
    return {i: vectors[i] for i in ids}


class Scalars(Mapping[AgentId, float]):
    """One number per agent (a metric's errors), backed by one float array: value r is agent ids[r]'s.
    Read as a mapping it is what a dict of floats would show; a recorder takes `values` whole instead
    of building a dict of every agent at every sample. Never modified after it is made."""

    __slots__ = ("ids", "values_array", "_row")

    def __init__(self, ids: tuple[AgentId, ...], values: np.ndarray) -> None:
        if values.ndim != 1 or values.shape[0] != len(ids):
            raise ValueError(f"Scalars: {len(ids)} values expected for agents {list(ids)[:8]}, found shape {values.shape}")
        self.ids = ids
        self.values_array = values
        self._row: dict[AgentId, int] | None = None

    def __getitem__(self, agent: AgentId) -> float:
        if self._row is None:
            self._row = {i: r for r, i in enumerate(self.ids)}
        return float(self.values_array[self._row[agent]])

    def __iter__(self) -> Iterator[AgentId]:
        return iter(self.ids)

    def __len__(self) -> int:
        return len(self.ids)

    def __repr__(self) -> str:
        return f"Scalars({dict(zip(self.ids[:8], self.values_array[:8].tolist(), strict=True))}{'...' if len(self.ids) > 8 else ''})"


def take_rows(vectors: Mapping[AgentId, np.ndarray], ids: Sequence[AgentId], width: int | None = None) -> np.ndarray:
    """The vectors of `ids`, in that order, as one float matrix (a new array unless `vectors` holds
    exactly these rows). `width` shapes an empty selection."""
    if isinstance(vectors, Rows):
        if tuple(ids) == vectors.ids:
            return vectors.matrix
        return vectors.matrix[vectors.indices(ids)]
    out = np.array([vectors[i] for i in ids], dtype=float)
    return out.reshape(len(ids), width) if width is not None and not len(ids) else out


def stacked(parts: Sequence[Mapping[AgentId, np.ndarray]]) -> Mapping[AgentId, np.ndarray]:
    """The vectors of several mappings of distinct agents as one (Rows when they all are Rows of one width)."""
    rows = [p for p in parts if isinstance(p, Rows)]
    if len(rows) == len(parts) and len({r.matrix.shape[1] for r in rows}) == 1 and sum(map(len, rows)) > SMALL:
        ids = tuple(i for r in rows for i in r.ids)
        if len(set(ids)) == len(ids):
            return Rows(ids, np.concatenate([r.matrix for r in rows]))
    out: dict[AgentId, np.ndarray] = {}
    for p in parts:
        out.update(p)
    return out


def merged(base: Mapping[AgentId, np.ndarray], update: Mapping[AgentId, np.ndarray]) -> Mapping[AgentId, np.ndarray]:
    """`base` with the vectors of `update` in place of its own (a new mapping; neither is modified)."""
    if not update:
        return base
    if isinstance(base, Rows):
        ids = update.ids if isinstance(update, Rows) else tuple(update)
        rows = base.rows_of(ids)
        if rows is not None:
            matrix = base.matrix.copy()
            matrix[rows] = take_rows(update, ids)
            return Rows(base.ids, matrix, base._row)
    out = dict(base)
    out.update(update)
    return out
