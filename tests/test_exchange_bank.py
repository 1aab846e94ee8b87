"""The banks of the rules that exchange state samples or inputs (agent/exchange.py: models/average/exchange.py,
models/average/self_triggered.py, models/directed/sensed.py), driven by hand."""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from etswarm.agent.bank import Wiring
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.models.average.exchange import ExchangeBank, ExchangeTest

EDGES = {(1, 2), (1, 3), (2, 3), (3, 4)}
IDS = (1, 2, 3, 4)
NEIGHBOURS = {i: frozenset(j for e in EDGES for j in e if i in e and j != i) for i in IDS}
DT = 0.01


def wiring(ids: tuple[int, ...]) -> Wiring:
    return Wiring("G", tuple(() for _ in ids), tuple(NEIGHBOURS[i] for i in ids))


def drive(banks: list[ExchangeBank], samples: int, seed: int) -> list[tuple[int, list[tuple[int, int, str, bytes]], dict[int, bytes]]]:
    """A plant x += dt u and a network that loses, delays (0-3 samples) and duplicates at random."""
    rng = np.random.default_rng(seed)
    x = {i: np.array([float(i) * 0.3 - 0.5, 0.1 * i]) for i in IDS}
    pending: dict[int, list[Delivery]] = {}
    out = []
    for k in range(samples):
        sent: list[Broadcast] = []
        for bank in banks:
            sent += list(bank.sense(k, x, {}, wiring(bank.ids)))
        for b in sent:
            for r in sorted(NEIGHBOURS[b.sender]):
                if rng.random() < 0.2:
                    continue
                for _copy in range(1 + (rng.random() < 0.1)):
                    delay = int(rng.integers(0, 4))
                    pending.setdefault(k + delay, []).append(Delivery(r, k + delay, b))
        due = sorted(pending.pop(k, []), key=lambda d: (d.receiver, d.broadcast.sender, d.broadcast.seq))
        for bank in banks:
            bank.receive([d for d in due if d.receiver in bank.ids])
        u = {i: v for bank in banks for i, v in bank.control().items()}
        out.append((k, [(b.sender, b.seq, b.kind, b.state.tobytes()) for b in sorted(sent, key=lambda b: (b.sender, b.seq))],
                    {i: u[i].tobytes() for i in IDS}))
        x = {i: x[i] + DT * u[i] for i in IDS}
    return out


def grouped(sizes: list[int], make: Callable[[tuple[int, ...]], Any]) -> list[Any]:
    """The agents IDS in banks of `sizes`, in order, each made by `make(ids)`."""
    out, at = [], 0
    for size in sizes:
        out.append(make(IDS[at:at + size]))
        at += size
    return out


@pytest.mark.parametrize("split", [[4], [2, 2], [1, 3]])
@pytest.mark.parametrize("period", [1, 3])
def test_a_bank_of_several_agents_is_its_agents_one_by_one(split: list[int], period: int) -> None:
    def banks(sizes: list[int]) -> list[ExchangeBank]:
        return grouped(sizes, lambda ids: ExchangeBank(ids, [ExchangeTest(0.05 * i, period) for i in ids], heartbeat=40))

    reference = drive(banks([1, 1, 1, 1]), 200, seed=4)
    kinds = {kind for _k, sent, _u in reference for _i, _q, kind, _x in sent}
    assert kinds == {"initial", "trigger", "sample", "heartbeat"}
    assert drive(banks(split), 200, seed=4) == reference


def test_samples_feed_the_test_events_feed_the_control_and_the_decision_comes_one_sample_after_the_check() -> None:
    bank = ExchangeBank((1,), [ExchangeTest(0.25, 2)])
    w = Wiring("G", ((),), (frozenset({2}),))
    x = {1: np.array([1.0])}
    assert [(b.kind, b.seq) for b in bank.sense(0, x, {}, w)] == [("initial", 0)]
    assert bank.receive([Delivery(1, 0, Broadcast(2, 0, 0, "initial", np.array([0.0])))]) == 1
    assert bank.control()[1].tolist() == [-1.0]  # (3): u_1 = -(xh_1 - xh_2)
    assert bank.sense(1, {1: np.array([0.9])}, {}, w) == []  # the decision on the check of 0: e = 0, no event
    assert [(b.kind, b.seq, b.state.tolist()) for b in bank.sense(2, {1: np.array([0.5])}, {}, w)] == [("sample", 1, [0.5])]
    # agent 2's state sample of the check at 2 arrives; a copy of it and an older one are stale
    s2 = Broadcast(2, 2, 1, "sample", np.array([0.4]))
    assert bank.receive([Delivery(1, 2, s2), Delivery(1, 2, s2), Delivery(1, 2, Broadcast(2, 0, 0, "initial", np.array([0.0])))]) == 1
    assert bank.stale() == {1: 2} and bank.control()[1].tolist() == [-1.0]  # a sample does not move the control
    # sample 3 decides on the check of 2: e = 1 - 0.5, z = 0.5 - 0.4: 0.25 > 0.25 * 0.01: the event carries x_1(t_2)
    sent = bank.sense(3, {1: np.array([0.45])}, {}, w)
    assert [(b.kind, b.sample, b.seq, b.state.tolist()) for b in sent] == [("trigger", 3, 2, [0.5])]
    assert bank.control()[1].tolist() == [-0.5]
    assert bank.receive([Delivery(1, 3, Broadcast(3, 3, 0, "trigger", np.array([9.0])))]) == 0  # not a neighbour
    assert bank.stale() == {1: 3}


def test_a_switching_graph_is_refused_by_the_bank() -> None:
    bank = ExchangeBank((1,), [ExchangeTest(0.25, 1)])
    bank.sense(0, {1: np.zeros(1)}, {}, Wiring("G", ((),), (frozenset({2}),)))
    with pytest.raises(ValueError, match="the graph switched at sample 1"):
        bank.sense(1, {1: np.zeros(1)}, {}, Wiring("H", ((),), (frozenset({2, 3}),)))


def test_hu_2020s_sensed_bank_by_hand() -> None:
    """models/directed/sensed.py: agent 1 hears agent 2 (n = m = 1, K = 2): q_1 = x_2 - x_1 from the newest
    sample, u_1 = K q_1(t_k), the first event at t = 0 from the initial broadcasts, the test (10) one sample
    after its check, eta_1 stepped after the decision, and an event announced with q_1(t_k)."""
    from etswarm.models.directed.sensed import HuTest, SensedBank

    bank = SensedBank((1,), [HuTest(delta=0.5, pi=1.0, beta=2.0, theta=4.0, eta0=0.1, dt=0.1)], np.array([[2.0]]))
    w = Wiring("G", ((),), (frozenset({2}),))
    assert [(b.kind, b.seq) for b in bank.sense(0, {1: np.array([1.0])}, {}, w)] == [("initial", 0)]
    assert bank.receive([Delivery(1, 0, Broadcast(2, 0, 0, "initial", np.array([3.0])))]) == 1
    assert bank.control()[1].tolist() == [4.0]  # K q_1(0) = 2 (3 - 1)
    # sample 1 decides the check of 0: the first event, no announcement; eta = 0.1 + 0.1 (-0.2 + 4 (0.5 * 4 - 0))
    assert [(b.kind, b.state.tolist()) for b in bank.sense(1, {1: np.array([1.5])}, {}, w)] == [("sample", [1.5])]
    assert bank.eta.tolist() == pytest.approx([0.1 + 0.1 * (-0.2 + 4.0 * 2.0)])
    assert bank.receive([Delivery(1, 1, Broadcast(2, 1, 1, "sample", np.array([2.5])))]) == 1
    assert bank.control()[1].tolist() == [4.0]  # held: q_1(t_0) = 2
    # sample 2, the check of 1: q = 1, e = 2 - 1, ||e||^2 - delta ||q||^2 - pi eta = 1 - 0.5 - 0.88 < 0: no event
    eta = bank.eta[0]
    assert [b.kind for b in bank.sense(2, {1: np.array([1.8])}, {}, w)] == ["sample"]
    assert bank.eta.tolist() == pytest.approx([eta + 0.1 * (-2.0 * eta + 4.0 * (0.5 * 1.0 - 1.0))])
    assert bank.receive([Delivery(1, 2, Broadcast(2, 2, 2, "sample", np.array([1.8])))]) == 1
    # sample 3, the check of 2: q = 0, e = 2: 4 - 0 - eta >= 0 fires; u_1 = K q_1(t_2) = 0; eta's step takes e = 0
    eta = bank.eta[0]
    sent = bank.sense(3, {1: np.array([1.8])}, {}, w)
    assert [(b.kind, b.seq, b.state.tolist()) for b in sent] == [("trigger", 3, [0.0]), ("sample", 4, [1.8])]
    assert bank.control()[1].tolist() == [0.0]
    assert bank.eta.tolist() == pytest.approx([eta + 0.1 * (-2.0 * eta + 0.0)])
    # at rest (e = 0, q = 0) it does not fire, however small eta becomes
    assert [b.kind for b in bank.sense(4, {1: np.array([1.8])}, {}, w)] == ["sample"]


def test_a_sensed_bank_of_several_agents_is_its_agents_one_by_one() -> None:
    from etswarm.models.directed.sensed import HuTest, SensedBank

    def banks(sizes: list[int]) -> list[SensedBank]:
        out, at = [], 0
        for size in sizes:
            ids = IDS[at:at + size]
            out.append(SensedBank(ids, [HuTest(0.02 * i, 0.5, 0.3, 2.0, 0.05, DT) for i in ids], np.array([[0.8, 0.0], [0.0, 0.6]])))
            at += size
        return out

    reference = drive(banks([1, 1, 1, 1]), 200, seed=5)
    assert {kind for _k, sent, _u in reference for _i, _q, kind, _x in sent} == {"initial", "trigger", "sample"}
    for split in ([4], [2, 2], [1, 3]):
        assert drive(banks(split), 200, seed=5) == reference


@pytest.mark.parametrize("split", [[4], [2, 2], [1, 3]])
def test_a_self_triggered_bank_of_several_agents_is_its_agents_one_by_one_on_a_lossy_late_network(split: list[int]) -> None:
    """models/average/self_triggered.py on states of size 2, with loss, delays and copies: every kind sent,
    the same broadcasts and inputs whatever the grouping of agents into banks."""
    from etswarm.models.average.self_triggered import SelfTriggeredBank, SelfTriggeredTest

    def banks(sizes: list[int]) -> list[ExchangeBank]:
        return grouped(sizes, lambda ids: SelfTriggeredBank(ids, [SelfTriggeredTest(0.02 * i) for i in ids], DT, heartbeat=15))

    reference = drive(banks([1, 1, 1, 1]), 300, seed=7)
    kinds = {kind for _k, sent, _u in reference for _i, _q, kind, _x in sent}
    assert kinds == {"initial", "trigger", "input", "heartbeat"}
    assert drive(banks(split), 300, seed=7) == reference


def test_the_self_triggered_bank_keeps_its_neighbours_states_from_their_inputs_and_schedules_by_15() -> None:
    """Agent 1 hears agent 2 (beta = 0.25): its input from the event values, agent 2's state carried by
    agent 2's inputs (one sample late), and the event at the first sample (10) breaks by (15)."""
    from etswarm.models.average.self_triggered import NEVER, SelfTriggeredBank, SelfTriggeredTest

    dt = 0.1
    bank = SelfTriggeredBank((1,), [SelfTriggeredTest(0.25)], dt)
    w = Wiring("G", ((),), (frozenset({2}),))
    assert [(b.kind, b.seq) for b in bank.sense(0, {1: np.array([1.0])}, {}, w)] == [("initial", 0)]
    assert bank.receive([Delivery(1, 0, Broadcast(2, 0, 0, "initial", np.array([0.0])))]) == 1
    assert bank.control()[1].tolist() == [-1.0] and bank.next_event.tolist() == [NEVER]  # no schedule before the inputs
    # sample 1: x_1 = 0.9; agent 1 sends u_1(0) = -1; agent 2's u_2(0) = +1 arrives: x_2(0.1) = 0.1 kept
    sent = bank.sense(1, {1: np.array([0.9])}, {}, w)
    assert [(b.kind, b.seq, b.state.tolist()) for b in sent] == [("input", 1, [-1.0])]
    assert bank.receive([Delivery(1, 1, Broadcast(2, 1, 1, "input", np.array([1.0])))]) == 1
    bank.control()
    assert bank.track.tolist() == [[0.1]]
    # from t_1: e = 0.1 + s, z = 0.8 - 2 s; (0.1 + s)^2 = 0.25 (0.8 - 2 s)^2 at s = 0.15: at most 1.5 samples on, sample 2
    assert bank.next_event.tolist() == [2]
    sent = bank.sense(2, {1: np.array([0.8])}, {}, w)  # due: the event, whatever e is now; the input has not changed
    assert [(b.kind, b.seq, b.state.tolist()) for b in sent] == [("trigger", 2, [0.8])]
    # from t_2: e = 0.8 s, z = (0.8 - 0.2) - 1.8 s (x_2 = 0.1 + 0.1 * 1 kept): equality at s = 0.3 / 1.7, sample 3
    assert bank.control()[1].tolist() == pytest.approx([-0.8]) and bank.next_event.tolist() == [3]
    sent = bank.sense(3, {1: np.array([0.72])}, {}, w)  # the event, then the input u_1(2) that changed at 2
    assert [(b.kind, b.seq, b.state.tolist()) for b in sent] == [("trigger", 3, [0.72]), ("input", 4, pytest.approx([-0.8]))]


def test_algorithm_1s_copies_are_the_true_states_and_a_late_broadcast_is_caught_up() -> None:
    """models/directed/algorithm1.py: two agents hearing each other (x' = 0.5 x + u, K = 1); agent 1's
    broadcasts reach agent 2 three samples late. Whenever none of them is on its way, agent 2's copy of
    x_1 is x_1 (to rounding), and on a prompt network agent 1's copy of x_2 is x_2 to the bit."""
    from etswarm.contracts.sampling import zoh
    from etswarm.models.directed.algorithm1 import Algorithm1Bank
    from etswarm.models.directed.sensed import HuTest

    A, B, K, dt = np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]), 0.1
    Ad, Bd = zoh(A, B, dt)
    x = {1: np.array([1.0]), 2: np.array([-2.0])}
    test = HuTest(delta=0.05, pi=0.0, beta=0.0, theta=0.0, eta0=0.0, dt=dt)
    banks = {i: Algorithm1Bank((i,), [test], K, Ad, Bd, x) for i in (1, 2)}
    wirings = {1: Wiring("G", ((),), (frozenset({2}),)), 2: Wiring("G", ((),), (frozenset({1}),))}
    late: dict[int, list[Delivery]] = {}
    fired_late = 0
    for k in range(60):
        sent = {i: list(banks[i].sense(k, x, {}, wirings[i])) for i in (1, 2)}
        for b in sent[1]:
            late.setdefault(k + 3, []).append(Delivery(2, k + 3, b))
            fired_late += b.kind == "trigger"
        banks[2].receive(late.pop(k, []))
        banks[1].receive([Delivery(1, k, b) for b in sent[2]])
        u = {i: banks[i].control()[i] for i in (1, 2)}
        assert banks[1].copies[0].tobytes() == x[2].tobytes()  # prompt: the plant's own bits
        if not late:
            assert banks[2].copies[0] == pytest.approx(x[1], abs=1e-12)
        x = {i: Ad @ x[i] + Bd @ u[i] for i in (1, 2)}
    assert fired_late >= 3  # the late path was taken
