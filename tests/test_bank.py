"""Agent banks (agent/bank.py, models/consensus/bank.py): a host's agents computed together give, bit for bit,
what each agent computes on its own, whatever agents share its bank."""
from __future__ import annotations

import copy

import numpy as np
import pytest
from etswarm.agent.bank import ObjectBank, Wiring
from etswarm.contracts.columns import delivery_columns
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.sampling import apply_rows, row_norms
from etswarm.contracts.topology import Graph
from etswarm.models.average.held_rules import SelfTriggeredHeld
from etswarm.models.consensus.bank import FollowerAgent, FollowerBank, Propagator
from etswarm.models.consensus.bank_rules import PerAgent, Relative, stack
from etswarm.models.consensus.literature_rules import DynamicTrigger, MixedTrigger, PeriodicEventTrigger, TimeDecayTrigger
from etswarm.models.consensus.triggers import ContinuousTrigger, EstimateTrigger, PeriodicTrigger

A = np.array([[1.0, 1.0], [0.0, 1.0]])
K = np.array([[10.58, 9.13]])
DT = 0.001
IDS = (1, 2, 3, 4, 5)
GRAPHS = [Graph.from_pairs("G1", [(1, 2), (2, 3), (3, 4), (4, 5)], [(0, 1), (0, 4)]),
          Graph.from_pairs("G2", [(1, 3), (2, 4), (3, 5), (1, 5)], [(0, 2)]),
          Graph.from_pairs("G3", [(1, 2), (1, 3), (1, 4), (1, 5)], [(0, 1), (0, 3), (0, 5)])]


def test_apply_rows_gives_each_row_the_bits_it_gets_alone() -> None:
    rng = np.random.default_rng(7)
    X, M = rng.standard_normal((257, 3)) * 1e3, rng.standard_normal((4, 3))
    together = apply_rows(X, M)
    assert together.shape == (257, 4)
    assert all(np.array_equal(together[r], apply_rows(X[r:r + 1], M)[0]) for r in range(len(X)))
    assert np.allclose(together, X @ M.T, rtol=1e-12)
    norms = row_norms(X)
    assert all(norms[r] == row_norms(X[r:r + 1])[0] for r in range(len(X)))
    assert np.allclose(norms, np.linalg.norm(X, axis=1), rtol=1e-14)


@pytest.mark.parametrize("rows", [1, 4, 31, 33, 300, 3072])
def test_apply_rows_has_the_bits_of_the_product_written_out_column_by_column_on_every_path(rows: int) -> None:
    """One row, a few rows, rows between, many rows (each its own way of making the same products and
    sums): every one the bits of x_0 m_0 + x_1 m_1 + ... in that order, with signed zeros and inf, for
    outputs from 1 to 12; a row of the wrong length is refused, not broadcast."""
    rng = np.random.default_rng(rows)
    for n, m in [(1, 1), (2, 2), (2, 1), (1, 2), (3, 5), (12, 12)]:
        X = rng.standard_normal((rows, m)) * 10.0 ** rng.uniform(-12, 12, (rows, 1))
        X[::5, 0] = -0.0
        X[1::13, -1] = np.inf
        M = rng.standard_normal((n, m)) * 10.0 ** rng.uniform(-6, 6, (n, m))
        M[0, 0] = -0.0
        with np.errstate(invalid="ignore"):
            expected = X[:, 0:1] * M[:, 0]
            for j in range(1, m):
                expected = expected + X[:, j:j + 1] * M[:, j]
            got = apply_rows(X, M)
        assert got.shape == (rows, n) and got.flags.c_contiguous and got.tobytes() == expected.tobytes(), (rows, n, m)
    with pytest.raises(ValueError, match="rows of length 3 expected, found an array of shape"):
        apply_rows(np.zeros((rows, 1)), np.zeros((2, 3)))


@pytest.mark.parametrize("shape", [(2, 2), (2, 1), (1, 2), (4, 4), (3, 5), (8, 8)])
def test_one_row_on_python_floats_has_the_bits_of_the_array_path(shape: tuple[int, int]) -> None:
    """A bank of one takes apply_rows' scalar path: the same bits as its row among others (the array
    path), over magnitudes from 1e-12 to 1e12 and signed zeros."""
    rng = np.random.default_rng(sum(shape))
    n, m = shape
    X = rng.standard_normal((400, m)) * 10.0 ** rng.uniform(-12, 12, (400, 1))
    X[::7, 0] = -0.0
    M = rng.standard_normal((n, m)) * 10.0 ** rng.uniform(-6, 6, (n, m))
    together = apply_rows(np.vstack([X, X[:1]]), M)  # more than one row: the array path
    for r in range(len(X)):
        alone = apply_rows(X[r:r + 1], M)
        assert alone.shape == (1, n) and alone.dtype == np.float64
        assert alone[0].tobytes() == together[r].tobytes()


def _drive(banks: list[FollowerBank], seed: int, columns: bool = False) -> list[tuple[int, list[tuple[int, int, str, bytes]], dict[int, bytes]]]:
    """A hand-made run of 200 samples over `banks` (which together hold IDS): switching graphs, every
    broadcast delivered to the sender's neighbours with a random delay of 0-3 samples, duplicates and
    copies out of order; the states are a fixed random walk. Returns, per sample, the broadcasts and
    every agent's input, as bytes."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.standard_normal((200, 6, 2)) * 0.05, axis=0)
    pending: dict[int, list[Delivery]] = {}
    out = []
    for k in range(200):
        graph = GRAPHS[(k // 37) % len(GRAPHS)]
        states = {i: walk[k, i] for i in IDS}
        fed = {0: walk[k, 0]}
        sent: list[Broadcast] = []
        for bank in banks:
            wiring = Wiring(graph.name, tuple(tuple(sorted(graph.leaders_of(i))) for i in bank.ids), tuple(graph.neighbours(i) for i in bank.ids))
            sent += bank.sense(k, states, fed, wiring)
        for b in sent:
            for r in sorted(graph.neighbours(b.sender)):
                for _ in range(1 + int(rng.random() < 0.2)):  # a duplicate now and then
                    delay = int(rng.integers(0, 4))
                    pending.setdefault(k + delay, []).append(Delivery(r, k + delay, b))
        due = sorted(pending.pop(k, []), key=lambda d: (d.receiver, d.broadcast.sender, d.broadcast.seq))
        for bank in banks:
            mine = [d for d in due if d.receiver in bank.ids]
            bank.receive(delivery_columns(mine, 2) if columns else mine)
        inputs = {i: u.tobytes() for bank in banks for i, u in bank.control().items()}
        out.append((k, [(b.sender, b.seq, b.kind, b.state.tobytes()) for b in sorted(sent, key=lambda b: b.sender)], inputs))
    return out


def _rules(name: str) -> list[object]:
    make = {"estimate": lambda i: EstimateTrigger(0.02 * i), "mixed": lambda i: MixedTrigger(0.02, 0.001 * i),
            "dynamic": lambda i: DynamicTrigger(0.5, 1.0, 1.0, 1.0, 0.01 * i), "self_triggered_held": lambda i: SelfTriggeredHeld(0.05, DT)}[name]
    return [make(i) for i in IDS]


@pytest.mark.parametrize("rule", ["estimate", "mixed", "dynamic", "self_triggered_held"])
@pytest.mark.parametrize("split", [[5], [2, 3], [1, 1, 1, 1, 1]])
def test_a_bank_of_several_agents_is_its_agents_one_by_one(rule: str, split: list[int]) -> None:
    def banks(split: list[int]) -> list[FollowerBank]:
        rules, out, at = _rules(rule), [], 0
        phi = Propagator(A, DT)
        for size in split:
            out.append(FollowerBank(IDS[at:at + size], K, rules[at:at + size], phi, heartbeat=25))
            at += size
        return out

    reference = _drive(banks([1] * len(IDS)), seed=3)
    assert sum(len(s) for _, s, _ in reference) > 40  # triggers, switches and heartbeats happen
    assert {kind for _, s, _ in reference for _, _, kind, _ in s} >= {"initial", "switch"}
    assert _drive(banks(split), seed=3) == reference


def test_deliveries_as_columns_are_received_as_the_objects_are(monkeypatch: pytest.MonkeyPatch) -> None:
    """Delays, duplicates, copies out of order, switching graphs: the arrays path of FollowerBank.receive
    (forced for every batch) gives the loop's estimates, inputs and stale counts."""
    import etswarm.models.consensus.bank as bank_module

    def banks() -> list[FollowerBank]:
        return [FollowerBank(IDS[:2], K, _rules("estimate")[:2], Propagator(A, DT), heartbeat=25),
                FollowerBank(IDS[2:], K, _rules("estimate")[2:], Propagator(A, DT), heartbeat=25)]

    loop = banks()
    reference = _drive(loop, seed=5)
    monkeypatch.setattr(bank_module, "COLUMNS_FROM", 0)
    arrays = banks()
    assert _drive(arrays, seed=5, columns=True) == reference
    assert [b.stale() for b in arrays] == [b.stale() for b in loop] and sum(sum(b.stale().values()) for b in loop) > 10


def test_columns_out_of_order_or_for_another_sample_take_the_checked_path(monkeypatch: pytest.MonkeyPatch) -> None:
    import etswarm.models.consensus.bank as bank_module

    monkeypatch.setattr(bank_module, "COLUMNS_FROM", 0)
    bank = FollowerBank([1, 2], K, [EstimateTrigger(1e9)] * 2, Propagator(A, DT))
    g = GRAPHS[0]
    wiring = Wiring("G1", ((0,), ()), (g.neighbours(1), g.neighbours(2)))
    b1 = next(b for b in bank.sense(0, {1: np.ones(2), 2: np.zeros(2)}, {0: np.ones(2)}, wiring) if b.sender == 1)
    newer = Broadcast(1, 0, 5, "trigger", np.full(2, 3.0))
    # seq 5 then seq 0 into one slot: in this order the older one is stale (the loop's answer, not the sorted one's)
    assert bank.receive(delivery_columns([Delivery(2, 0, newer), Delivery(2, 0, b1)], 2)) == 1
    assert bank.stale() == {1: 0, 2: 1} and bank.estimates(2)[1].tolist() == [3.0, 3.0]
    with pytest.raises(ValueError, match="due at sample 3 applied at sample 0"):
        bank.receive(delivery_columns([Delivery(2, 3, b1)], 2))
    with pytest.raises(KeyError, match="agent 7"):
        bank.receive(delivery_columns([Delivery(7, 0, b1)], 2))


def test_stale_deliveries_are_counted_per_agent() -> None:
    bank = FollowerBank([1, 2], K, [EstimateTrigger(1e9)] * 2, Propagator(A, DT))
    g = GRAPHS[0]
    wiring = Wiring("G1", ((0,), ()), (g.neighbours(1), g.neighbours(2)))
    out = bank.sense(0, {1: np.ones(2), 2: np.zeros(2)}, {0: np.ones(2)}, wiring)
    b1 = next(b for b in out if b.sender == 1)
    stranger = Broadcast(5, 0, 0, "initial", np.ones(2))
    assert bank.receive([Delivery(2, 0, b1), Delivery(2, 0, b1), Delivery(1, 0, stranger)]) == 1  # a copy, a non-neighbour
    assert bank.stale() == {1: 1, 2: 1}
    with pytest.raises(ValueError, match="samples must be consecutive"):
        bank.sense(2, {1: np.ones(2), 2: np.zeros(2)}, {0: np.ones(2)}, wiring)


def test_built_in_rules_are_stacked_into_arrays_with_the_scalar_rules_decisions() -> None:
    rng = np.random.default_rng(11)
    cases = [[EstimateTrigger(c) for c in (0.1, 0.2, 0.5)], [MixedTrigger(0.1, c0) for c0 in (0.0, 0.01, 0.1)],
             [PeriodicEventTrigger(0.2, 3)] * 3, [TimeDecayTrigger(0.01, 0.5, 0.7)] * 3, [PeriodicTrigger(4)] * 3, [ContinuousTrigger()] * 3]
    for rules in cases:
        stacked = stack(rules)
        assert not isinstance(stacked, PerAgent), type(rules[0]).__name__
        for k in range(1, 40):
            en, zn = rng.random(3), rng.random(3)
            candidates = rng.random(3) < 0.8
            expect = [bool(c and r.fires(k, k * DT, float(e), float(z))) for r, e, z, c in zip(rules, en, zn, candidates, strict=True)]
            got = stacked.fires(k, k * DT, en, zn, np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)), candidates)
            assert got.tolist() == expect, type(rules[0]).__name__
    assert isinstance(stack([EstimateTrigger(0.1), MixedTrigger(0.1, 0.0)]), PerAgent)  # mixed kinds: asked one by one
    assert isinstance(stack([PeriodicTrigger(2), PeriodicTrigger(3)]), PerAgent)
    assert isinstance(stack([EstimateTrigger(0.1)] * 2), Relative)


def test_a_copy_of_a_bank_with_stateful_rules_does_not_share_their_state() -> None:
    bank = FollowerBank([1, 2], K, [DynamicTrigger(0.5, 1.0, 1.0, 1.0, 0.1)] * 2, Propagator(A, DT))
    assert not bank.immutable_arrays  # agent/lookahead.py deep-copies it
    rule = bank.rule
    assert isinstance(rule, PerAgent)
    saved = copy.copy(rule)
    rule.rules[0].eta = 5.0  # type: ignore[attr-defined]
    assert saved.rules[0].eta == 0.1  # type: ignore[attr-defined]
    assert FollowerBank([1], K, [EstimateTrigger(0.1)], Propagator(A, DT)).immutable_arrays


def test_object_bank_drives_per_agent_objects_in_id_order() -> None:
    agents = {i: FollowerAgent.single(i, K, EstimateTrigger(0.05), Propagator(A, DT)) for i in (3, 1, 2)}
    bank = ObjectBank(agents)
    assert bank.ids == (1, 2, 3)
    g = Graph.from_pairs("G", [(1, 2), (2, 3)], [(0, 1)])
    wiring = Wiring("G", ((0,), (), ()), tuple(g.neighbours(i) for i in bank.ids))
    out = bank.sense(0, {i: np.full(2, float(i)) for i in bank.ids}, {0: np.zeros(2)}, wiring)
    assert [b.sender for b in out] == [1, 2, 3]
    assert bank.receive([Delivery(r, 0, b) for b in out for r in sorted(g.neighbours(b.sender))]) == 4
    assert sorted(bank.control(only={2})) == [2] and bank.stale() == {1: 0, 2: 0, 3: 0} and bank.link_drops() == {}


def test_banks_refuse_ids_out_of_order_and_a_rule_count_that_does_not_fit() -> None:
    with pytest.raises(ValueError, match="ascending and distinct"):
        FollowerBank([2, 1], K, [EstimateTrigger(0.1)] * 2, Propagator(A, DT))
    with pytest.raises(ValueError, match="one rule per agent"):
        FollowerBank([1, 2], K, [EstimateTrigger(0.1)], Propagator(A, DT))
