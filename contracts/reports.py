"""What each role's report at its end holds, as typed messages: every field with a type and a bound (pure).

A process's report travels as a Report (contracts/messages.py) whose body is one of the three classes
here, declared field by field for the codec (contracts/bounded.py), as the lab's messages are. A
process of the run holds the run's token, so a broken or compromised one can put any map there: the
codec decodes the body against its role's declaration, and a body with any field of the wrong type,
out of its bound, missing or unknown is refused whole. The Report then carries an empty body of its
role and, in `wrong`, what was wrong (naming the field, the value and what is expected); the
orchestrator ends the run as incomplete naming the process (orchestrator/engines/collector.py),
instead of crashing on a string where a count belongs or writing a count no run can produce.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from etswarm.contracts.bounded import Blob, DecodeError, Field, Int, Maybe, Of, Plain, Real, Seq, Table, Text, check_declared, load

COUNT_BOUND = 1 << 53  # counts above this are no count of a run (and no longer exact as floats in JSON)
SECONDS_BOUND = 1e9  # cpu_s, max_lag_s
DEPTH_BOUND = 8  # nesting of a model's own plant checks
ITEMS_BOUND = 100_000  # values in a model's own plant checks
MOST_AGENTS = 1 << 20  # of one process
MOST_LINKS = 1 << 22  # of one run
EVENTS_BOUND = 1 << 31  # bytes of one packed column of netem's event record

COUNT = Int(0, COUNT_BOUND)
SECONDS = Real(0.0, SECONDS_BOUND)
KEY = Text(256, what="a key")
AGENT = Int(0, 1 << 31)
PUBLISHES = {"plant": ("sensing", "barrier", "telemetry"), "netem": ("inter_agent", "barrier"),
             "agent": ("inter_agent", "actuation", "barrier")}  # what each role puts: a count of another is no count of its
CAUSES = Table(Text(64, what="a drop cause"), COUNT, 16)


def _published(role: str) -> Field:
    return Table(Text(choices=PUBLISHES[role]), COUNT, len(PUBLISHES[role]))


USAGE: dict[str, Field] = {"cpu_s": SECONDS, "max_rss_mb": Maybe(Real(0.0, 1e9)), "decode_errors": Table(KEY, COUNT, 100_000)}


@dataclass(frozen=True, slots=True)
class Usage:
    """What every role's report opens with: its process's CPU seconds and largest resident memory, the
    payloads it dropped per key, and what it published per category (each role's own, in its FIELDS)."""

    cpu_s: float = 0.0
    max_rss_mb: float | None = None
    decode_errors: dict[str, int] = field(default_factory=dict)
    published: dict[str, int] = field(default_factory=dict)


@check_declared
@dataclass(frozen=True, slots=True)
class PlantReport(Usage):
    """The plant's counts: what it published, the leaders' feed, the samples netem routed (rounds), the
    agents' states it checked (event clock), the wall clock's lateness, the inputs it received per host,
    and the model's own checks (ChecksPlant)."""

    leader_feed: int = 0
    rounds: int = 0
    predictions_checked: int = 0
    late_samples: int = 0
    missing_inputs: int = 0
    max_lag_s: float = 0.0
    received_actuation: dict[str, int] = field(default_factory=dict)
    checks: Any = None
    FIELDS: ClassVar[Mapping[str, Field]] = {**USAGE, "published": _published("plant"), "leader_feed": COUNT, "rounds": COUNT,
                                             "predictions_checked": COUNT, "late_samples": COUNT, "missing_inputs": COUNT,
                                             "max_lag_s": SECONDS, "received_actuation": Table(KEY, COUNT, MOST_AGENTS),
                                             "checks": Maybe(Plain(DEPTH_BOUND, ITEMS_BOUND))}


@check_declared
@dataclass(frozen=True, slots=True)
class LinkReport:
    """One directed link's counts, as netem kept them."""

    sent: int = 0
    delivered: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    dropped_by: dict[str, int] = field(default_factory=dict)
    FIELDS: ClassVar[Mapping[str, Field]] = {"sent": COUNT, "delivered": COUNT, "dropped": COUNT, "delayed": COUNT, "duplicated": COUNT,
                                             "dropped_by": CAUSES}


@check_declared
@dataclass(frozen=True, slots=True)
class NetemReport(Usage):
    """netem's counts: what it published, every link's counts ("i->j"), and its record of every broadcast
    it received, as packed columns (contracts/events.py)."""

    links: dict[str, LinkReport] = field(default_factory=dict)
    events: dict[str, bytes] | None = None
    FIELDS: ClassVar[Mapping[str, Field]] = {**USAGE, "published": _published("netem"), "links": Table(KEY, Of(LinkReport), MOST_LINKS),
                                             "events": Maybe(Table(Text(16), Blob(EVENTS_BOUND), 16))}


@check_declared
@dataclass(frozen=True, slots=True)
class AgentReport(Usage):
    """An agent host's counts: its agents, what it published, the inputs it applied, the samples it
    skipped (wall clock), ran ahead and rewound (event clock), its estimates' staleness per agent, and
    the messages it refused for a reason of the link (per link and cause)."""

    agents: tuple[int, ...] = ()
    applied: int = 0
    skipped_samples: int = 0
    samples_run_ahead: int | None = None
    samples_rewound: int | None = None
    stale: dict[int, int] = field(default_factory=dict)
    link_drops: dict[str, dict[str, int]] = field(default_factory=dict)
    FIELDS: ClassVar[Mapping[str, Field]] = {**USAGE, "published": _published("agent"), "agents": Seq(AGENT, MOST_AGENTS),
                                             "applied": COUNT, "skipped_samples": COUNT, "samples_run_ahead": Maybe(COUNT),
                                             "samples_rewound": Maybe(COUNT), "stale": Table(AGENT, COUNT, MOST_AGENTS),
                                             "link_drops": Table(KEY, CAUSES, MOST_LINKS)}


RoleReport = PlantReport | NetemReport | AgentReport
REPORTS: dict[str, type[PlantReport] | type[NetemReport] | type[AgentReport]] = {
    "plant": PlantReport, "netem": NetemReport, "agent": AgentReport}


def loaded(role: str, body: Any) -> tuple[RoleReport, tuple[str, ...]]:
    """(the typed body of a report of `role`, ()) or, when any field is wrong, (an empty body of the
    role, (what was wrong,)). `role` is one of REPORTS (the codec checks it first)."""
    try:
        return load(REPORTS[role], body, "report body"), ()
    except DecodeError as exc:
        return REPORTS[role](), (str(exc),)
    except RecursionError:
        return REPORTS[role](), ("report body: nested too deep",)
