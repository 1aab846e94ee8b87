"""A process's report reaches results.json only through contracts/reports.py: every field typed and
bounded, a second report dropped, a report that no run can produce makes the run incomplete by name."""
from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from etswarm.contracts.messages import Report
from etswarm.contracts.reports import checked
from etswarm.contracts.scenario import parse
from etswarm.orchestrator.engines.collector import Collector
from etswarm.orchestrator.outputs.record import Recorder

from tests.helpers import small


def nested(depth: int) -> Any:
    value: Any = 1.0
    for _ in range(depth):
        value = {"x": value}
    return value


@pytest.mark.parametrize("role, body, words", [
    ("agent", {"published": {"actuation": "x"}}, "field published.actuation: expected a count"),
    ("agent", {"published": {"actuation": math.inf}}, "field published.actuation: expected a count"),
    ("agent", {"published": {"lies": 3}}, "expected the categories an agent publishes (inter_agent, actuation, barrier)"),
    ("agent", {"published": {"sensing": 3}}, "the categories an agent publishes (inter_agent, actuation, barrier) as keys, found 'sensing'"),
    ("plant", {"published": {"actuation": 3}}, "the categories a plant publishes (sensing, barrier, telemetry) as keys, found 'actuation'"),
    ("plant", {"received": {"actuation": {"h0": -1}}}, "field received.actuation.h0: expected a count"),
    ("plant", {"received": {"sensing": {}}}, "field received: expected"),
    ("agent", {"decode_errors": 5}, "field decode_errors: expected a map of keys to counts"),
    ("agent", {"cpu_s": nested(500)}, "field cpu_s: expected a finite number of seconds"),
    ("agent", {"cpu_s": msgpack.Timestamp(1, 0)}, "field cpu_s: expected a finite number of seconds"),
    ("agent", {"applied": -211}, "field applied: expected a count"),
    ("agent", {"stale": {"1": 3}}, "expected agent ids as keys"),
    ("agent", {"mood": "fine"}, "field 'mood': not a field of a agent report"),
    ("plant", {"checks": nested(500)}, "plain data at most 8 deep"),
    ("plant", {"leader_feed": 10**20}, "field leader_feed: expected a count 0..2^53"),
    ("netem", {"links": {"1->2": {"sent": 1, "delivered": 1, "dropped": 0, "delayed": 0, "duplicated": 0, "dropped_by": {"x": -1}}}},
     "field links.1->2.dropped_by.x: expected a count"),
    ("netem", {"events": [1, 2]}, "field events: expected packed event columns"),
    ("orchestrator", {}, "a report of role 'orchestrator'"),
])
def test_every_wrong_field_is_named_and_left_out(role: str, body: dict[str, Any], words: str) -> None:
    kept, wrong = checked(role, body)
    assert wrong and words in wrong[0], wrong
    assert set(kept) <= set(body) and all(key not in kept for key in body if any(key in w for w in wrong))


def test_a_real_reports_fields_all_pass() -> None:
    body = {"cpu_s": 1.5, "max_rss_mb": 80.2, "published": {"inter_agent": 10, "actuation": 20}, "decode_errors": {"msg/2": 1},
            "agents": [1, 2], "applied": 7, "skipped_samples": 0, "samples_run_ahead": None, "samples_rewound": None,
            "stale": {1: 0, 2: 3}, "link_drops": {"2->1": {"range": 4}}}
    assert checked("agent", body) == (body, [])


def test_the_collector_keeps_one_report_per_process_and_names_a_wrong_one() -> None:
    s = parse(small(0.1), "s.toml")
    collector = Collector(s, Recorder(s))
    collector.report(Report("agent", "h0", {"published": {"actuation": "x"}, "applied": 3}))
    collector.report(Report("agent", "h0", {"applied": 5}))  # a second one: dropped, counted
    assert collector.reports[("agent", "h0")] == {"applied": 3}
    assert collector.dropped["report/agent/h0"] == 1
    assert collector.violations == ["agent h0's report: field published.actuation: expected a count 0..2^53, found 'x'"]
    totals = collector.totals(control_sent=0, clock="virtual")  # no crash on what was left out
    assert totals["plumbing"]["sensing"] == 0 and totals["decode_errors_by_key"] == {"report/agent/h0": 1}


def test_receivers_that_refuse_more_than_netem_delivered_are_a_violation() -> None:
    s = parse(small(0.1), "s.toml")
    collector = Collector(s, Recorder(s))
    link = {"sent": 3, "delivered": 3, "dropped": 0, "delayed": 0, "duplicated": 0, "dropped_by": {}}
    collector.report(Report("netem", "netem", {"links": {"2->1": link}}))
    collector.report(Report("agent", "h0", {"link_drops": {"2->1": {"range": 214}}}))
    links = collector.totals(control_sent=0, clock="virtual")["messages"]["per_link"]
    assert links["2->1"]["delivered"] == 3 and "refused 214 messages; netem delivered 3" in collector.violations[0]


def test_input_messages_are_counted_where_they_arrive_and_a_host_that_claims_others_is_named() -> None:
    """Plumbing's actuation is the plant's count of what it received per host; on a run that reached
    its end under a lock-step clock, a host whose own count differs is a violation by name."""
    s = parse(small(0.1), "s.toml")
    collector = Collector(s, Recorder(s))
    collector.final_seen = True
    collector.report(Report("plant", "plant", {"published": {"sensing": 200}, "received": {"actuation": {"h0": 150, "h1": 150}}}))
    collector.report(Report("agent", "h0", {"published": {"actuation": 150}}))
    collector.report(Report("agent", "h1", {"published": {"actuation": 999_999}}))
    totals = collector.totals(control_sent=0, clock="virtual")
    assert totals["plumbing"]["actuation"] == 300 and totals["plumbing"]["sensing"] == 200
    assert collector.violations == ["agent host h1 says it published 999999 input messages; the plant received 150"]
    wall = Collector(s, Recorder(s))  # the wall clock loses inputs by design (late ones): the plant's count, no check
    wall.final_seen = True
    wall.report(Report("plant", "plant", {"received": {"actuation": {"h0": 90}}}))
    wall.report(Report("agent", "h0", {"published": {"actuation": 100}}))
    assert wall.totals(control_sent=0, clock="wall")["plumbing"]["actuation"] == 90 and wall.violations == []
