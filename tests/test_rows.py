"""Rows (per-agent vectors as one matrix) read as the dict of vectors they stand for; the network's
all-perfect-links path gives what the per-link path gives."""
from __future__ import annotations

import numpy as np
import pytest
from etswarm.contracts import bounded
from etswarm.contracts.messages import Actuate, Broadcast
from etswarm.contracts.netem_spec import LinkSpec, NetemSpec, Window
from etswarm.contracts.rows import Rows, merged, select, take_rows
from etswarm.contracts.topology import Graph, Switch, Topology
from etswarm.netem.network import Network


def test_rows_read_as_the_dict_they_stand_for() -> None:
    X = np.arange(8.0).reshape(4, 2)
    rows = Rows((0, 3, 5, 9), X)
    as_dict = {0: X[0], 3: X[1], 5: X[2], 9: X[3]}
    assert list(rows) == [0, 3, 5, 9] and len(rows) == 4 and 5 in rows and 4 not in rows
    assert all(np.array_equal(rows[i], as_dict[i]) for i in as_dict)
    assert {**rows}.keys() == as_dict.keys() and set(rows.keys()) - {0} == {3, 5, 9}
    with pytest.raises(KeyError):
        rows[4]
    assert take_rows(rows, (0, 3, 5, 9)) is X  # the whole matrix: no copy
    assert np.array_equal(take_rows(rows, [9, 0]), X[[3, 0]])
    assert np.array_equal(take_rows(as_dict, [9, 0]), X[[3, 0]])  # a dict gives the same matrix
    assert take_rows({}, [], 2).shape == (0, 2)
    few = select(rows, (3, 9))  # a few agents: their rows, in one indexing (the codec sends them as a map of lists)
    assert isinstance(few, Rows) and list(few) == [3, 9] and np.array_equal(few[9], X[3]) and few.matrix.tobytes() == X[[1, 3]].tobytes()
    assert select(as_dict, (3, 9)).keys() == {3, 9}  # a dict of a dict
    big = Rows(tuple(range(20)), np.arange(40.0).reshape(20, 2))
    sub = select(big, tuple(range(2, 14)))
    assert isinstance(sub, Rows) and list(sub) == list(range(2, 14)) and np.array_equal(sub.matrix, big.matrix[2:14])
    assert select(big, tuple(range(20))) is big
    with pytest.raises(ValueError, match="a matrix of 3 rows"):
        Rows((1, 2, 3), X)


def test_merged_replaces_rows_and_leaves_both_inputs_as_they_were() -> None:
    X = np.zeros((3, 1))
    base = Rows((1, 2, 3), X)
    out = merged(base, {2: np.array([5.0])})
    assert isinstance(out, Rows) and out[2].tolist() == [5.0] and out[1].tolist() == [0.0]
    assert X.tolist() == [[0.0], [0.0], [0.0]]  # the base's matrix is not written into
    assert merged(base, {}) is base
    mixed = merged({1: np.array([1.0])}, Rows((2,), np.array([[2.0]])))
    assert sorted(mixed) == [1, 2] and mixed[2].tolist() == [2.0]


def test_stacked_joins_the_hosts_inputs_as_one_matrix() -> None:
    from etswarm.contracts.rows import stacked

    a, b = Rows(tuple(range(10, 20)), np.arange(10.0)[:, None]), Rows(tuple(range(10)), np.arange(10.0, 20.0)[:, None])
    both = stacked([a, b])
    assert isinstance(both, Rows) and list(both) == [*range(10, 20), *range(10)] and both[0].tolist() == [10.0] and both[10].tolist() == [0.0]
    small_ones = stacked([Rows((3,), np.array([[1.0]])), Rows((1,), np.array([[3.0]]))])  # a few agents: a dict
    assert not isinstance(small_ones, Rows) and sorted(small_ones) == [1, 3]
    mixed = stacked([a, {1: np.array([3.0])}])  # not all Rows: a dict with the same vectors
    assert not isinstance(mixed, Rows) and sorted(mixed) == [1, *range(10, 20)]
    twice = stacked([a, a])  # one agent twice (admission never lets it through): the dict's last-wins, not a matrix
    assert not isinstance(twice, Rows) and sorted(twice) == list(range(10, 20))


def _route_all(spec: NetemSpec, samples: int = 40) -> tuple[list[list[tuple[int, int, int, int]]], dict[str, dict[str, object]]]:
    g1 = Graph.from_pairs("A", [(1, 2), (2, 3), (3, 4), (4, 1)], [(0, 1)])
    g2 = Graph.from_pairs("B", [(1, 3), (2, 4)], [(0, 2)])
    net = Network(Topology({"A": g1, "B": g2}, [Switch(0, "A"), Switch(10, "B"), Switch(25, "A")]), spec)
    rng = np.random.default_rng(3)
    seq = dict.fromkeys((1, 2, 3, 4), 0)
    out = []
    for k in range(samples):
        sent = []
        for i in (4, 2, 1, 3):  # not in order: the network sorts them
            if k == 0 or rng.random() < 0.4:
                sent.append(Broadcast(i, k, seq[i], "trigger", np.array([float(i), float(k)])))
                seq[i] += 1
        out.append([(d.receiver, d.broadcast.sender, d.broadcast.seq, d.due) for d in net.route(k, sent)])
    return out, {f"{a}->{b}": bounded.dump(c.report()) for (a, b), c in sorted(net.links.items())}


def test_all_perfect_links_route_and_count_as_the_per_link_path() -> None:
    """A window that cuts nothing makes every link take the per-link path: same deliveries, same counters."""
    fast = _route_all(NetemSpec(seed=1))
    slow = _route_all(NetemSpec(windows=(Window(1000, 1001, "partition", group=frozenset({1})),), seed=1))
    assert fast == slow
    assert sum(c["sent"] for c in fast[1].values()) == sum(len(r) for r in fast[0]) > 0  # type: ignore[misc]


def test_a_lossy_link_among_perfect_ones_keeps_its_own_path() -> None:
    """Sender 1's links take the per-link path (1->2 is lossy), the others the fast one; the counters add up."""
    deliveries, links = _route_all(NetemSpec(links={(1, 2): LinkSpec(loss=0.5)}, seed=2))
    lossy = links["1->2"]
    assert lossy["dropped"] > 0 and lossy["sent"] == lossy["delivered"] + lossy["dropped"]  # type: ignore[operator]
    for name, c in links.items():
        if name != "1->2":
            assert c["sent"] == c["delivered"] and c["dropped"] == 0
    assert all(r == sorted(r) for r in deliveries)  # (receiver, sender, seq) order


def test_vectors_by_agent_travel_as_columns_bit_for_bit() -> None:
    import msgpack
    from etswarm.contracts import codec
    from etswarm.contracts.messages import Actuate, Sense, Telemetry

    X = np.tile(np.array([[1.0, -0.0], [np.inf, np.nan], [5e-324, 1.7976931348623157e308]]), (4, 1))  # 12 agents: columns
    ids = tuple(range(1, 13))
    for message in (Sense(3, Rows(ids, X), {0: np.array([0.5, 0.25])}), Sense(3, Rows(ids, X), Rows((0,), np.array([[0.5, -0.0]]))),
                    Telemetry(9, {i: X[r] for r, i in enumerate(ids)}, 4),
                    Actuate(2, "h0", Rows(ids, X[:, :1]), {1: 1}, True)):
        payload = codec.encode(message)
        vectors = next(v for v in msgpack.unpackb(payload, strict_map_key=False).values() if isinstance(v, dict) and "v" in v)
        assert isinstance(vectors["v"], bytes)  # one binary, not a list per agent
        back = codec.decode(payload)
        for field in ("states", "inputs", "leaders"):
            if hasattr(message, field):
                sent, got = getattr(message, field), getattr(back, field)
                assert isinstance(got, Rows) == (len(sent) > 8) and list(got) == list(sent)  # a few: the map form
                assert all(np.array_equal(got[i], sent[i], equal_nan=True) and np.signbit(got[i]).tolist() == np.signbit(sent[i]).tolist()
                           for i in sent)
    ragged = codec.decode(codec.encode(Telemetry(1, {1: np.zeros(2), 2: np.zeros(3)}, 0)))  # vectors of two lengths: the map form
    assert [len(v) for v in ragged.states.values()] == [2, 3]  # type: ignore[attr-defined]


def ids_of(*ids: int) -> bytes:
    return np.array(ids, dtype="<i4").tobytes()


@pytest.mark.parametrize("columns, why", [
    ({"i": ids_of(1, 1), "w": 1, "v": b"\0" * 16}, "an agent id twice"),
    ({"i": ids_of(1, -2), "w": 1, "v": b"\0" * 16}, "integers >= 0 and below 2147483648 as little-endian int32 bytes, found 8 bytes"),
    ({"i": ids_of(1)[:3], "w": 1, "v": b"\0" * 8}, "int32 bytes, found 3 bytes"),
    ({"i": [1], "w": 1, "v": b"\0" * 8}, r"int32 bytes, found \[1\]"),
    ({"i": ids_of(1), "w": 2, "v": b"\0" * 8}, "16 bytes of float64"),
    ({"i": ids_of(1), "w": 0, "v": b""}, "a vector length"),
    ({"i": ids_of(1), "w": 1 << 40, "v": b""}, "a vector length"),
    ({"i": ids_of(1), "w": True, "v": b"\0" * 8}, "a vector length"),
    ({"i": ids_of(1), "w": 1, "v": [0.0]}, "bytes of float64"),
    ({"i": "1", "w": 1, "v": b"\0" * 8}, "field 'x'.i: expected integers"),
])
def test_malformed_columns_are_refused_by_field(columns: dict[str, object], why: str) -> None:
    import msgpack
    from etswarm.contracts import codec

    payload = msgpack.packb({"v": codec.VERSION, "k": "sense", "n": 1, "x": columns, "L": {}}, use_bin_type=True)
    with pytest.raises(codec.DecodeError, match=why):
        codec.decode(payload)


@pytest.mark.parametrize("counts, why", [
    ({"i": ids_of(1, 1), "n": ids_of(1, 1)}, "an agent id twice"),
    ({"i": ids_of(1, 2), "n": ids_of(1)}, r"field 'c'.n: expected 2 integers"),
    ({"i": ids_of(1, 2), "n": ids_of(1, -1)}, r"field 'c'.n: expected 2 integers >= 0"),
    ({"i": [1, 2], "n": [1, 1]}, r"field 'c'.i: expected integers"),
])
def test_malformed_count_columns_are_refused_by_field(counts: dict[str, object], why: str) -> None:
    """Counts per agent travel as two integer columns when there are many (a 512-agent host's actuation)."""
    import msgpack
    from etswarm.contracts import codec

    ok = codec.decode(codec.encode(Actuate(2, "h0", {1: np.zeros(1)}, {i: i % 3 for i in range(1, 20)}, True)))
    assert ok.counts == {i: i % 3 for i in range(1, 20)}  # type: ignore[attr-defined]
    payload = msgpack.packb({"v": codec.VERSION, "k": "actuate", "n": 1, "h": "h0", "u": {1: [0.0]}, "c": counts, "final": True},
                            use_bin_type=True)
    with pytest.raises(codec.DecodeError, match=why):
        codec.decode(payload)


def test_broadcasts_as_columns_are_routed_as_the_objects_are() -> None:
    """A 40-agent random graph, two graphs switching: route_batches on columns gives route's deliveries,
    in its order, and the same link counters."""
    from etswarm.contracts.columns import BroadcastColumns, DeliveryColumns

    rng = np.random.default_rng(9)
    ids = list(range(1, 41))
    graphs = {name: Graph.from_pairs(name, {tuple(sorted(rng.choice(ids, 2, replace=False).tolist())) for _ in range(90)}, [(0, 1)])
              for name in ("A", "B")}
    topology = Topology(graphs, [Switch(0, "A"), Switch(7, "B")])
    by_objects, by_columns = Network(topology, NetemSpec(seed=3)), Network(topology, NetemSpec(seed=3))
    seq = dict.fromkeys(ids, 0)
    columns_seen = 0
    for k in range(15):
        senders = sorted(rng.choice(ids, int(rng.integers(0, 30)), replace=False).tolist())
        sent = [Broadcast(i, k, seq[i], "trigger", rng.standard_normal(2)) for i in senders]
        for i in senders:
            seq[i] += 1
        halves = [sent[: len(sent) // 2], sent[len(sent) // 2:]]  # two hosts' batches
        batches = [BroadcastColumns.of(k, h, 2) for h in halves if h]
        a, b = by_objects.route(k, sent), by_columns.route_batches(k, batches)
        columns_seen += isinstance(b, DeliveryColumns)
        assert [(d.receiver, d.broadcast.sender, d.broadcast.seq, d.due, d.broadcast.state.tobytes()) for d in a] == \
               [(d.receiver, d.broadcast.sender, d.broadcast.seq, d.due, d.broadcast.state.tobytes()) for d in b]
    assert columns_seen >= 10  # most rounds took the arrays path
    as_json = {key: bounded.dump(c.report()) for key, c in by_objects.links.items()}
    assert as_json == {key: bounded.dump(c.report()) for key, c in by_columns.links.items()} and sum(c["sent"] for c in as_json.values()) > 500
