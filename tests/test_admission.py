"""Admission of a decoded message on its key (runtime/admission.py): each check on a hand-made case."""
from __future__ import annotations

import numpy as np
import pytest
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Actuate, Ahead, Broadcast, Broadcasts, Control, Delivery, Report, Round, Routed, Sense, Telemetry
from etswarm.contracts.reports import AgentReport, PlantReport
from etswarm.runtime.admission import Facts, problem

K = Keys("r1")
FACTS = Facts({"h0": frozenset({1, 2}), "h1": frozenset({3})}, frozenset({1, 2, 3}), frozenset({0, 1, 2, 3}), 100, 2, 1, "tok")
X = np.zeros(2)
U = np.zeros(1)
B = Broadcast(2, 10, 0, "trigger", X)
SAMPLES = Facts(FACTS.hosts, FACTS.followers, FACTS.agents, 100, 2, 1, "tok", exchanged="sample")  # a run of dfj or meng_chen
S = Broadcast(2, 10, 1, "sample", X)
INPUTS = Facts(FACTS.hosts, FACTS.followers, FACTS.agents, 100, 2, 1, "tok", exchanged="input")  # a run of dfj_self_triggered
UIN = Broadcast(2, 10, 1, "input", X)

ADMITTED = [
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (Broadcast(1, 10, 3, "trigger", X), B))),
    ("inbox", K.inbox(3), Delivery(3, 11, B)),
    ("sense", K.sense("h0"), Sense(10, {1: X, 2: X}, {0: X})),
    ("sense", K.sense("h1"), Sense(100, {}, {})),  # the end marker
    ("actuate", K.actuate("h0"), Actuate(10, "h0", {1: U}, {1: 1}, False)),
    ("round", K.round(), Round(100, {"h0": 0})),
    ("routed", K.routed(), Routed(10, {3: 1}, (12,))),
    ("telemetry", K.telemetry(), Telemetry(100, {i: X for i in range(4)}, 7)),
    ("report", K.report("agent", "h1"), Report("agent", "h1", AgentReport(), "tok")),
    ("control", K.control(), Control("stop", "", "tok")),
    # the event clock's, for agents that sense each other within a radius (runtime/proximity.py)
    ("routed", K.routed_to("h0"), Routed(10, {}, (), (), (1, 2), {2: X, 3: X})),
    ("routed", K.routed_to("h0"), Routed(10, {}, asks=(2,))),
    ("ahead", K.ahead("h0"), Ahead(10, "h0", 10, (), {1: X, 2: X})),
]

REFUSED = [  # (topic, key, message, words of the reason)
    ("bcast", K.broadcasts("h0"), Sense(10, {}, {}), "a Sense where a Broadcasts belongs"),
    ("bcast", K.broadcasts("h0"), B, "a Broadcast where a Broadcasts belongs"),
    ("bcast", K.broadcasts("h1"), Broadcasts(10, "h0", (B,)), "host 'h0' on the key of 'h1'"),
    ("bcast", K.broadcasts("h1"), Broadcasts(10, "h1", (B,)), "host h1's agents, each at most once a sample"),
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (B, B)), "each at most once a sample"),
    ("bcast", K.broadcasts("h9"), Broadcasts(10, "h9", ()), "not a host of the run"),
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (Broadcast(2, 11, 0, "trigger", X),)), "a broadcast of sample 11"),
    ("bcast", K.broadcasts("h0"), Broadcasts(100, "h0", ()), "sample 100 outside the run's samples 0..99"),
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (Broadcast(2, 10, 0, "trigger", np.zeros(3)),)), "of size 3, expected 2"),
    ("inbox", K.inbox(1), Delivery(3, 11, B), "receiver 3 on the key of '1'"),
    ("inbox", K.inbox(3), Delivery(3, 9, B), "before its broadcast's sample"),
    ("sense", K.sense("h9"), Sense(10, {1: X}, {}), "not a host of the run"),
    ("sense", K.sense("h0"), Sense(10, {3: X}, {}), "expected host h0's [1, 2]"),
    ("sense", K.sense("h0"), Sense(10, {1: X, 2: X}, {3: X}), "leader state of agent 3"),
    ("sense", K.sense("h1"), Sense(100, {3: X}, {}), "an end marker with states"),
    ("actuate", K.actuate("h1"), Actuate(10, "h0", {1: U}, {}, False), "host 'h0' on the key of 'h1'"),
    ("actuate", K.actuate("h0"), Actuate(10, "h0", {3: U}, {}, False), "input of agent 3"),
    ("actuate", K.actuate("h0"), Actuate(10, "h0", {1: X}, {}, False), "of size 2, expected 1"),
    ("actuate", K.actuate("h0"), Actuate(10, "h0", {1: U}, {3: 1}, False), "counts of agents [3]"),
    ("round", K.round(), Round(10, {"h7": 1}), "counts of hosts ['h7']"),
    ("round", K.round(), Round(101, {}), "sample 101 outside the run's samples 0..100"),
    ("routed", K.routed(), Routed(10, {0: 1}), "not followers"),
    ("routed", K.routed(), Routed(10, {}, (10,)), "not after its sample 10"),
    ("routed", K.routed_to("h0"), Routed(10, {}, (), (), (1, 3), {3: X}), "tight [1, 3]: host h0's agents, each once"),
    ("routed", K.routed_to("h0"), Routed(10, {}, (), (), (1, 1), {3: X}), "each once"),
    ("routed", K.routed_to("h1"), Routed(10, {}, asks=(2,)), "asks [2]: host h1's agents"),
    ("routed", K.routed_to("h0"), Routed(10, {}, (), (), (1,), {3: X}, (2,)), "a request for states (asks) with a round's contents"),
    ("routed", K.routed_to("h0"), Routed(10, {}, (), (), (1,), {0: X}), "sensed state of agent 0"),
    ("routed", K.routed_to("h0"), Routed(10, {}, (), (), (1,), {3: np.zeros(3)}), "of size 3, expected 2"),
    ("ahead", K.ahead("h0"), Ahead(10, "h0", 10, (), {3: X}), "state of agent 3"),
    ("ahead", K.ahead("h0"), Ahead(10, "h0", 10, (), {1: np.zeros(1)}), "of size 1, expected 2"),
    ("telemetry", K.telemetry(), Telemetry(5, {0: X}), "expected every agent"),
    ("report", K.report("agent", "h1"), Report("plant", "plant", PlantReport(), "tok"), "a report of plant/plant on the key of agent/h1"),
    ("report", K.report("agent", "h1"), Report("agent", "h1", AgentReport(), "guess"), "without the run's capability"),
    ("control", K.control(), Control("stop"), "without the run's capability"),
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (B, S)), "a message of kind 'sample' in a run whose agents exchange none"),
    ("inbox", K.inbox(3), Delivery(3, 11, S), "a message of kind 'sample' in a run whose agents exchange none"),
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (B, UIN)), "a message of kind 'input' in a run whose agents exchange none"),
]


def test_in_a_run_of_state_samples_an_agent_sends_one_event_and_one_sample_a_sample_at_most() -> None:
    assert problem("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (B, S)), SAMPLES) is None
    assert problem("inbox", K.inbox(3), Delivery(3, 11, S), SAMPLES) is None
    for twice in ((B, S, S), (B, B, S), (B, B)):
        why = problem("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", twice), SAMPLES)
        assert why is not None and "each at most once a sample (and one of kind 'sample')" in why


def test_in_a_run_of_inputs_an_agent_sends_one_event_and_one_input_a_sample_and_no_state_sample() -> None:
    assert problem("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (B, UIN)), INPUTS) is None
    assert problem("inbox", K.inbox(3), Delivery(3, 11, UIN), INPUTS) is None
    why = problem("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (B, UIN, UIN)), INPUTS)
    assert why is not None and "each at most once a sample (and one of kind 'input')" in why
    for facts, other, words in ((INPUTS, S, "kind 'sample' in a run whose agents exchange 'input'"),
                                (SAMPLES, UIN, "kind 'input' in a run whose agents exchange 'sample'")):
        for msg in (Broadcasts(10, "h0", (B, other)), _as_columns(Broadcasts(10, "h0", (B, other)))):
            why = problem("bcast", K.broadcasts("h0"), msg, facts)
            assert why is not None and words in why, why
        why = problem("inbox", K.inbox(3), Delivery(3, 11, other), facts)
        assert why is not None and words in why, why


@pytest.mark.parametrize("topic, key, msg", ADMITTED)
def test_messages_of_the_run_are_admitted(topic: str, key: str, msg: object) -> None:
    assert problem(topic, key, msg, FACTS) is None


@pytest.mark.parametrize("topic, key, msg, words", REFUSED)
def test_a_message_that_disagrees_with_its_key_or_the_run_is_refused_with_the_reason(topic: str, key: str, msg: object, words: str) -> None:
    why = problem(topic, key, msg, FACTS)
    assert why is not None and words in why, why


def test_before_its_configuration_a_process_honours_any_stop() -> None:
    assert problem("control", K.control(), Control("stop"), Facts.bare()) is None


def test_a_lab_message_on_a_runs_key_is_refused_whatever_the_topic() -> None:
    """One codec carries the lab's messages too (contracts/lab.py): none is admitted on a run's key."""
    from etswarm.contracts import codec
    from etswarm.contracts.lab import SiteNotice
    from etswarm.runtime.admission import admit

    for topic in ("control", "report", "bcast", "config", "anything"):
        msg, why = admit(topic, K.control(), codec.encode(SiteNotice("up", "h0")), FACTS)
        assert msg is None and why is not None and "a message of the lab's daemons, not of a run" in why


# -- columns (contracts/columns.py) are judged at once, for the same reasons as the objects they stand for
def _as_columns(msg: object) -> object | None:
    """The message with its broadcasts, deliveries or vectors as columns and matrices (None: no such form)."""
    from etswarm.contracts.columns import BroadcastColumns, delivery_columns
    from etswarm.contracts.rows import Rows

    def rows(vectors: dict[int, np.ndarray]) -> object:
        widths = {len(v) for v in vectors.values()}
        return Rows(tuple(vectors), np.array(list(vectors.values()))) if vectors and len(widths) == 1 else vectors

    if isinstance(msg, Broadcasts) and msg.items and all(b.sample == msg.sample for b in msg.items) and len({len(b.state) for b in msg.items}) == 1:
        return Broadcasts(msg.sample, msg.host, BroadcastColumns.of(msg.sample, msg.items, len(msg.items[0].state)))
    if isinstance(msg, Routed) and msg.deliveries and len({len(d.broadcast.state) for d in msg.deliveries}) == 1:
        return Routed(msg.sample, msg.counts, msg.due, delivery_columns(msg.deliveries, len(msg.deliveries[0].broadcast.state)))
    if isinstance(msg, Sense) and msg.states:
        return Sense(msg.sample, rows(msg.states), rows(msg.leaders) if msg.leaders else {})  # type: ignore[arg-type]
    if isinstance(msg, Actuate) and msg.inputs:
        return Actuate(msg.sample, msg.host, rows(msg.inputs), msg.counts, msg.final)  # type: ignore[arg-type]
    return None


def d(receiver: int, due: int, b: Broadcast = B) -> Delivery:
    return Delivery(receiver, due, b)


COLUMNS = [  # event-clock markers with deliveries, and broadcasts, right and wrong in every way the checks know
    ("routed", K.routed_to("h0"), Routed(10, {1: 1, 2: 1}, (), (d(1, 10), d(2, 10))), None),
    ("routed", K.routed_to("h0"), Routed(10, {3: 1}, (), (d(1, 10), d(3, 10))), "a delivery for agent 3"),
    ("routed", K.routed_to("h0"), Routed(10, {1: 1}, (), (d(1, 10), d(2, 11))), "due at 11"),
    ("routed", K.routed_to("h0"), Routed(10, {1: 1}, (), (d(1, 10, Broadcast(2, 12, 0, "trigger", X)),)), "before its broadcast's sample"),
    ("routed", K.routed_to("h0"), Routed(100, {1: 1}, (), (d(1, 100, Broadcast(2, 100, 0, "trigger", X)),)), "outside the run's samples"),
    ("routed", K.routed_to("h0"), Routed(10, {1: 1}, (), (d(1, 10, Broadcast(7, 10, 0, "trigger", X)),)), "sender 7 is not a follower"),
    ("routed", K.routed_to("h0"), Routed(10, {1: 1}, (), (d(1, 10, Broadcast(2, 10, 0, "trigger", np.zeros(3))),)), "of size 3"),
    ("routed", K.routed_to("h0"), Routed(10, {1: 1}, (), (d(1, 10, S),)), "a message of kind 'sample' in a run whose agents exchange none"),
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (Broadcast(2, 10, 0, "trigger", X), Broadcast(1, 10, 0, "trigger", X))), None),
    ("bcast", K.broadcasts("h0"), Broadcasts(10, "h0", (Broadcast(1, 10, 0, "trigger", X), Broadcast(3, 10, 0, "trigger", X))),
     "host h0's agents"),
    ("sense", K.sense("h0"), Sense(10, {1: X, 2: X}, {0: X, 3: X}), "leader state of agent 3"),
    ("sense", K.sense("h0"), Sense(10, {1: X, 2: X}, {0: np.zeros(3)}), "of size 3, expected 2"),
    ("actuate", K.actuate("h0"), Actuate(10, "h0", {1: X, 2: X}, {}, False), "of size 2, expected 1"),
]


@pytest.mark.parametrize("topic, key, msg", [(t, k, m) for t, k, m, *_ in ADMITTED + REFUSED + COLUMNS if _as_columns(m) is not None])
def test_columns_are_refused_for_the_reason_their_objects_are(topic: str, key: str, msg: object) -> None:
    columns = _as_columns(msg)
    for facts in (FACTS, SAMPLES, INPUTS):
        assert problem(topic, key, columns, facts) == problem(topic, key, msg, facts)


@pytest.mark.parametrize("topic, key, msg, words", COLUMNS)
def test_event_clock_markers_and_broadcasts_are_judged_row_by_row(topic: str, key: str, msg: object, words: str | None) -> None:
    why = problem(topic, key, msg, FACTS)
    assert (why is None) if words is None else (why is not None and words in why), why
