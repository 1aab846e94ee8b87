"""A process's report reaches results.json only as the typed message of contracts/reports.py: every
field typed and bounded by the codec, a body wrong in any field refused whole and named, a second
report dropped, a report that no run can produce making the run incomplete by name."""
from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from etswarm.contracts import bounded, codec
from etswarm.contracts.messages import Report
from etswarm.contracts.reports import REPORTS, AgentReport, LinkReport, NetemReport, PlantReport
from etswarm.contracts.scenario import parse
from etswarm.orchestrator.engines.collector import Collector
from etswarm.orchestrator.outputs.record import Recorder
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.helpers import raw_report, report_body, small, wire_report


def nested(depth: int) -> Any:
    value: Any = 1.0
    for _ in range(depth):
        value = {"x": value}
    return value


LINK = {"sent": 1, "delivered": 1, "dropped": 0, "delayed": 0, "duplicated": 0, "dropped_by": {"x": -1}}


@pytest.mark.parametrize("role, fields, words", [
    ("agent", {"published": {"actuation": "x"}}, "report body.published['actuation']: expected an integer >= 0"),
    ("agent", {"published": {"actuation": math.inf}}, "report body.published['actuation']: expected an integer"),
    ("agent", {"published": {"lies": 3}}, "report body.published key: expected one of inter_agent, actuation, barrier, found 'lies'"),
    ("agent", {"published": {"sensing": 3}}, "expected one of inter_agent, actuation, barrier, found 'sensing'"),
    ("plant", {"published": {"actuation": 3}}, "expected one of sensing, barrier, telemetry, found 'actuation'"),
    ("plant", {"received_actuation": {"h0": -1}}, "report body.received_actuation['h0']: expected an integer >= 0"),
    ("agent", {"decode_errors": 5}, "report body.decode_errors: expected a map"),
    ("agent", {"cpu_s": nested(500)}, "report body.cpu_s: expected a finite number from 0 to 1e+09"),
    ("agent", {"cpu_s": msgpack.Timestamp(1, 0)}, "report body.cpu_s: expected a finite number from 0 to 1e+09, found Timestamp"),
    ("agent", {"applied": -211}, "report body.applied: expected an integer >= 0"),
    ("agent", {"agents": [1, "2"]}, "report body.agents[1]: expected an integer"),
    ("agent", {"stale": {"1": 3}}, "report body.stale key: expected an integer"),
    ("agent", {"mood": "fine"}, "report body: unknown field 'mood'"),
    ("plant", {"checks": nested(500)}, "expected plain data at most 8 deep"),
    ("plant", {"leader_feed": 2**60}, "report body.leader_feed: expected an integer >= 0 and below 9007199254740992"),
    ("netem", {"links": {"1->2": LINK}}, "report body.links['1->2'].dropped_by['x']: expected an integer >= 0"),
    ("netem", {"links": {"1->2": {**LINK, "dropped_by": {}, "sent": None}}}, "report body.links['1->2'].sent: expected an integer"),
    ("netem", {"events": [1, 2]}, "report body.events: expected a map"),
])
def test_every_wrong_field_is_named_and_the_body_refused_whole(role: str, fields: dict[str, Any], words: str) -> None:
    msg = wire_report(role, "p", **fields)
    assert msg.wrong and words in msg.wrong[0], msg.wrong
    assert msg.body == REPORTS[role]()  # nothing of a wrong body counts


@pytest.mark.parametrize("body, words", [({}, "report body: field 'cpu_s' is missing"), ([1], "report body: expected a map, found [1]"),
                                         (None, "report body: expected a map, found None")])
def test_a_body_that_is_no_report_at_all_is_named(body: Any, words: str) -> None:
    msg = codec.decode(raw_report("agent", "h0", body, "tok"))
    assert isinstance(msg, Report) and msg.token == "tok" and msg.wrong == (words,)


def test_a_report_of_no_role_is_no_report() -> None:
    with pytest.raises(codec.DecodeError, match="field 'role': expected one of plant, netem, agent"):
        codec.decode(raw_report("orchestrator", "o", report_body("agent")))


@pytest.mark.parametrize("report", [
    AgentReport(cpu_s=1.5, max_rss_mb=80.2, published={"inter_agent": 10, "actuation": 20}, decode_errors={"msg/2": 1},
                agents=(1, 2), applied=7, stale={1: 0, 2: 3}, link_drops={"2->1": {"range": 4}}),
    AgentReport(samples_run_ahead=12, samples_rewound=3),
    PlantReport(cpu_s=0.5, published={"sensing": 4}, leader_feed=2, rounds=9, received_actuation={"h0": 4},
                checks={"min_distance": [1.0, math.inf], "ok": True, "n": None}),
    NetemReport(published={"inter_agent": 3}, links={"1->2": LinkReport(3, 2, 1, 0, 0, {"loss": 1})}, events={"sample": b"\0" * 8}),
])
def test_a_real_report_travels_bit_for_bit(report: AgentReport | PlantReport | NetemReport) -> None:
    role = {AgentReport: "agent", PlantReport: "plant", NetemReport: "netem"}[type(report)]
    back = codec.decode(codec.encode(Report(role, "p", report, "tok")))
    assert back == Report(role, "p", report, "tok")
    assert set(bounded.dump(report)) == set(type(report).FIELDS)


def test_the_collector_keeps_one_report_per_process_and_names_a_wrong_one() -> None:
    s = parse(small(0.1), "s.toml")
    collector = Collector(s, Recorder(s))
    collector.report(wire_report("agent", "h0", published={"actuation": "x"}, applied=3))
    collector.report(wire_report("agent", "h0", applied=5))  # a second one: dropped, counted
    assert collector.reports[("agent", "h0")] == AgentReport()
    assert collector.dropped["report/agent/h0"] == 1
    assert collector.violations == ["agent h0's report: report body.published['actuation']: expected an integer >= 0 and below "
                                    "9007199254740992, found 'x'"]
    totals = collector.totals(control_sent=0, clock="virtual")  # no crash on what was left out
    assert totals["plumbing"]["sensing"] == 0 and totals["decode_errors_by_key"] == {"report/agent/h0": 1}


def test_receivers_that_refuse_more_than_netem_delivered_are_a_violation() -> None:
    s = parse(small(0.1), "s.toml")
    collector = Collector(s, Recorder(s))
    link = {"sent": 3, "delivered": 3, "dropped": 0, "delayed": 0, "duplicated": 0, "dropped_by": {}}
    collector.report(wire_report("netem", "netem", links={"2->1": link}))
    collector.report(wire_report("agent", "h0", link_drops={"2->1": {"range": 214}}))
    links = collector.totals(control_sent=0, clock="virtual")["messages"]["per_link"]
    assert links["2->1"]["delivered"] == 3 and "refused 214 messages; netem delivered 3" in collector.violations[0]


def test_input_messages_are_counted_where_they_arrive_and_a_host_that_claims_others_is_named() -> None:
    """Plumbing's actuation is the plant's count of what it received per host; on a run that reached
    its end under a lock-step clock, a host whose own count differs is a violation by name."""
    s = parse(small(0.1), "s.toml")
    collector = Collector(s, Recorder(s))
    collector.final_seen = True
    collector.report(wire_report("plant", "plant", published={"sensing": 200}, received_actuation={"h0": 150, "h1": 150}))
    collector.report(wire_report("agent", "h0", published={"actuation": 150}))
    collector.report(wire_report("agent", "h1", published={"actuation": 999_999}))
    totals = collector.totals(control_sent=0, clock="virtual")
    assert totals["plumbing"]["actuation"] == 300 and totals["plumbing"]["sensing"] == 200
    assert collector.violations == ["agent host h1 says it published 999999 input messages; the plant received 150"]
    wall = Collector(s, Recorder(s))  # the wall clock loses inputs by design (late ones): the plant's count, no check
    wall.final_seen = True
    wall.report(wire_report("plant", "plant", received_actuation={"h0": 90}))
    wall.report(wire_report("agent", "h0", published={"actuation": 100}))
    assert wall.totals(control_sent=0, clock="wall")["plumbing"]["actuation"] == 90 and wall.violations == []


VALUES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=6),
                                st.binary(max_size=6)),
                      lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4) | st.integers(-3, 3), inner, max_size=3),
                      max_leaves=10)
REAL = {"agent": AgentReport(published={"actuation": 4}, agents=(1,), stale={1: 2}, link_drops={"2->1": {"range": 1}}),
        "plant": PlantReport(published={"sensing": 4}, received_actuation={"h0": 4}, checks={"ok": True}),
        "netem": NetemReport(links={"2->1": LinkReport(4, 4)}, events={"sample": b""})}


@settings(max_examples=300, deadline=None, database=None, derandomize=True)
@given(st.sampled_from(sorted(REAL)), st.data())
def test_no_body_off_the_wire_crashes_the_codec_or_the_collector(role: str, data: st.DataObject) -> None:
    """An insider's body: a real one with fields replaced by any msgpack value, some dropped, some added.
    The codec gives a Report either with a body of its declared types or with an empty one and the
    reason; the collector's totals never raise and count nothing of a refused body."""
    body = bounded.dump(REAL[role])
    for key in data.draw(st.lists(st.sampled_from(sorted(body)), max_size=3)):
        body[key] = data.draw(VALUES)
    if data.draw(st.booleans()):
        body.pop(data.draw(st.sampled_from(sorted(body))))
    if data.draw(st.booleans()):
        body[data.draw(st.text(max_size=5))] = data.draw(VALUES)
    try:
        payload = msgpack.packb({"v": codec.VERSION, "k": "report", "role": role, "name": "p", "body": body, "t": "tok"}, use_bin_type=True)
    except (OverflowError, ValueError):  # not msgpack at all (e.g. an integer beyond 64 bits)
        return
    msg = codec.decode(payload)
    assert isinstance(msg, Report) and isinstance(msg.body, REPORTS[role])
    if msg.wrong:
        assert msg.body == REPORTS[role]()
    else:
        for name, declared in type(msg.body).FIELDS.items():  # what was kept is what the declaration allows
            assert declared.load(bounded.dump(msg.body)[name], name) == getattr(msg.body, name)
    s = parse(small(0.1), "s.toml")
    collector = Collector(s, Recorder(s))
    collector.final_seen = True
    collector.report(msg)
    totals = collector.totals(control_sent=0, clock="virtual")
    assert all(isinstance(n, int) and 0 <= n for n in totals["plumbing"].values())
    assert bool(msg.wrong) == any("report" in v for v in collector.violations)
