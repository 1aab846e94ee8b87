"""The reference semantics of one sample (docs/semantics.md) on the pure core, without any engine."""
from __future__ import annotations

import numpy as np
import pytest
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.topology import Graph, Switch, Topology
from etswarm.models.consensus.bank import FollowerAgent, Propagator
from etswarm.models.consensus.triggers import ContinuousTrigger, EstimateTrigger, PeriodicTrigger
from etswarm.netem.network import Network
from scipy.linalg import expm

A = np.array([[1.0, 1.0], [0.0, 1.0]])
K = np.array([[10.58, 9.13]])
DT = 0.001
ZERO = np.zeros((2, 2))


def agent(i: int, c: float = 0.05, a: np.ndarray = A) -> FollowerAgent:
    return FollowerAgent.single(i, K, EstimateTrigger(c), Propagator(a, DT))


def deliver(agents: dict[int, FollowerAgent], out: list[Broadcast], sample: int, graph: Graph) -> None:
    for b in out:
        for r in sorted(graph.neighbours(b.sender)):
            agents[r].receive(Delivery(r, sample, b))


def test_initial_broadcast_at_t0_and_estimates_reset() -> None:
    a = agent(1)
    out = a.sense(0, np.array([10.0, 2.0]), {0: np.array([1.0, 1.0])}, frozenset({2}))
    assert [(b.kind, b.sample, b.seq) for b in out] == [("initial", 0, 0)]
    assert np.array_equal(a.estimates[1], [10.0, 2.0])


def test_strict_inequality_on_the_threshold() -> None:
    rule = EstimateTrigger(0.5)
    assert not rule.fires(3, 0.003, 1.0, 2.0)  # ||e|| == c ||z||: no event
    assert rule.fires(3, 0.003, np.nextafter(1.0, 2.0), 2.0)
    assert not rule.fires(3, 0.003, 0.0, 0.0)  # e = 0 never fires, even with z = 0
    # the same at the agent: A = 0, so estimates stay put and e and z are exact
    a = agent(1, c=0.5, a=ZERO)
    a.sense(0, np.array([0.0, 0.0]), {0: np.array([2.0, 0.0])}, frozenset())
    a.control()
    assert a.sense(1, np.array([-1.0, 0.0]), {0: np.array([2.0, 0.0])}, frozenset()) == []  # ||e|| = 1 = 0.5 * 2
    out = a.sense(2, np.array([-1.0 - 2 ** -40, 0.0]), {0: np.array([2.0, 0.0])}, frozenset())
    assert [b.kind for b in out] == ["trigger"]


def test_estimates_propagate_by_expm_between_broadcasts() -> None:
    a, b = agent(1, c=1e9), agent(2, c=1e9)  # thresholds never reached: no broadcast after t = 0
    g = Graph.from_pairs("G", [(1, 2)], [(0, 1)])
    x2 = np.array([3.0, 7.0])
    out = a.sense(0, np.array([10.0, 2.0]), {0: np.ones(2)}, g.neighbours(1)) + b.sense(0, x2, {}, g.neighbours(2))
    deliver({1: a, 2: b}, out, 0, g)
    for k in range(1, 101):
        assert a.sense(k, np.array([10.0, 2.0]), {0: np.ones(2)}, g.neighbours(1)) == []
    assert np.allclose(a.estimates[2], expm(A * 100 * DT) @ x2, rtol=1e-12)


def test_simultaneous_triggers_do_not_see_each_other() -> None:
    """Both neighbours fire at the same sample; neither saw the other's broadcast first.

    Agent 2's decision uses x_hat_1 before agent 1's broadcast of the same sample is applied:
    evaluated after it, agent 2 would not fire. Both call orders give the same result."""
    g = Graph.from_pairs("G", [(1, 2)], [(0, 1)])
    leader = {0: np.array([0.0, 0.0])}

    def scenario(order: tuple[int, int]) -> tuple[list[str], np.ndarray]:
        agents = {1: agent(1, c=0.5, a=ZERO), 2: agent(2, c=0.5, a=ZERO)}
        x = {1: np.array([0.0, 0.0]), 2: np.array([1.0, 0.0])}
        out = [m for i in (1, 2) for m in agents[i].sense(0, x[i], leader if i == 1 else {}, g.neighbours(i))]
        deliver(agents, out, 0, g)
        # sample 1: agent 1 moved far (its own trigger fires), agent 2 moved a little
        x = {1: np.array([-10.0, 0.0]), 2: np.array([0.4, 0.0])}
        fired = []
        sent = []
        for i in order:
            msgs = agents[i].sense(1, x[i], leader if i == 1 else {}, g.neighbours(i))
            fired += [f"{i}:{m.kind}" for m in msgs]
            sent += msgs
        deliver(agents, sent, 1, g)
        return sorted(fired), agents[2].estimates[1]

    fired, est = scenario((1, 2))
    assert fired == ["1:trigger", "2:trigger"]
    assert scenario((2, 1))[0] == fired
    assert np.array_equal(est, [-10.0, 0.0])  # applied in step 5
    # had agent 1's broadcast been applied before agent 2 evaluated, ||z_2|| = 11 and 0.6 < 0.5 * 11
    assert not EstimateTrigger(0.5).fires(1, 0.001, 0.6, 11.0)


def test_switch_broadcasts_on_gaining_a_neighbour_and_dropping_a_lost_one() -> None:
    g1 = Graph.from_pairs("G1", [(1, 2), (1, 3)], [(0, 1)])
    g2 = Graph.from_pairs("G2", [(1, 3), (2, 3)], [(0, 1)])
    topo = Topology({"G1": g1, "G2": g2}, [Switch(0, "G1"), Switch(5, "G2")])
    agents = {i: agent(i, c=1e9) for i in (1, 2, 3)}
    states = {1: np.array([1.0, 0.0]), 2: np.array([2.0, 0.0]), 3: np.array([3.0, 0.0])}
    net = Network(topo)
    kinds: list[tuple[int, int, str]] = []
    for k in range(8):
        g = topo.graph_at(k)
        out = []
        for i, a in agents.items():
            out += a.sense(k, states[i], {0: np.zeros(2)} if i in (1,) else {}, g.neighbours(i))
        kinds += [(b.sample, b.sender, b.kind) for b in out]
        for d in net.route(k, out):
            agents[d.receiver].receive(d)
        for a in agents.values():
            a.control()
    assert topo.change(2, 5).gained == {3} and topo.change(2, 5).lost == {1}
    assert topo.change(1, 5).lost == {2} and not topo.change(1, 5).gained
    # at the switch, 2 and 3 gained each other and broadcast; 1 only lost a neighbour
    assert [(k, i, kind) for k, i, kind in kinds if k > 0] == [(5, 2, "switch"), (5, 3, "switch")]
    assert 2 not in agents[1].estimates and 1 not in agents[2].estimates
    assert 3 in agents[2].estimates and 2 in agents[3].estimates
    assert net.links[(2, 3)].delivered == 1 and net.links[(2, 1)].delivered == 1  # initial to 1, switch to 3


def test_switch_broadcast_resets_own_error_so_the_trigger_does_not_also_fire() -> None:
    g1 = Graph.from_pairs("G1", [], [(0, 1), (0, 2)])
    g2 = Graph.from_pairs("G2", [(1, 2)], [(0, 1), (0, 2)])
    a = agent(1, c=1e-12)  # would fire at every sample
    a.sense(0, np.array([1.0, 0.0]), {0: np.zeros(2)}, g1.neighbours(1))
    a.control()
    out = a.sense(1, np.array([5.0, 0.0]), {0: np.zeros(2)}, g2.neighbours(1))
    assert [b.kind for b in out] == ["switch"]


def test_delayed_delivery_is_propagated_and_stale_ones_are_ignored() -> None:
    a = agent(1, c=1e9)
    x2 = np.array([3.0, 7.0])
    a.sense(0, np.array([1.0, 0.0]), {0: np.zeros(2)}, frozenset({2}))
    older = Broadcast(2, 0, 0, "initial", x2)
    newer = Broadcast(2, 1, 1, "trigger", x2 * 2)
    for k in range(1, 4):
        a.sense(k, np.array([1.0, 0.0]), {0: np.zeros(2)}, frozenset({2}))
    assert a.receive(Delivery(1, 3, newer))
    assert np.allclose(a.estimates[2], expm(A * 2 * DT) @ (x2 * 2), rtol=1e-14)
    assert not a.receive(Delivery(1, 3, older))  # older than what was applied
    assert not a.receive(Delivery(1, 3, Broadcast(9, 2, 0, "trigger", x2)))  # not a neighbour
    assert a.stale == 2


def test_a_neighbour_not_yet_heard_from_is_left_out_of_z_hat() -> None:
    a = agent(1)
    a.sense(0, np.array([1.0, 0.0]), {0: np.zeros(2)}, frozenset({2}))
    assert np.array_equal(a.z_hat(), np.zeros(2) - np.array([1.0, 0.0]))


@pytest.mark.parametrize("period", [1, 7])
def test_baselines(period: int) -> None:
    assert all(ContinuousTrigger().fires(k, k * 1e-3, 0.0, 1.0) for k in range(5))
    assert [k for k in range(20) if PeriodicTrigger(period).fires(k, k * 1e-3, 0, 0)] == list(range(0, 20, period))


def test_samples_must_be_consecutive() -> None:
    a = agent(1)
    a.sense(0, np.zeros(2), {}, frozenset())
    with pytest.raises(ValueError, match="consecutive"):
        a.sense(2, np.zeros(2), {}, frozenset())
