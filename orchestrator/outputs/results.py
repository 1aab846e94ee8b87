"""The results of a run as one typed object, written to results.json (every key: docs/results.md).

Both engines fill the same Results; keys that only one kind of run has (the processes of a distributed
run, the lateness of a wall-clock run) are None elsewhere and left out of the file. Agent ids are JSON
strings.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

SCHEMA = 1
PerAgent = dict[str, Any]  # agent id (a string, as in JSON) -> value
OPTIONAL = ("processes", "hub", "startup_s", "data_path", "lease_s", "authenticated", "wall", "checks", "source_path", "puts",
            "daemons", "total_error")  # left out of the file when None


@dataclass
class Results:
    scenario: str
    source: str
    engine: str  # "inprocess" or "distributed"
    clock: str  # "virtual" or "wall"
    seed: int
    complete: bool
    error: str | None
    dt: float
    duration: float
    samples: int  # samples done
    samples_planned: int
    model: str
    objective: str  # what the model drives to zero: "consensus" (4-4), "containment" (5-3), or the model's word
    trigger: dict[str, Any] | None
    threshold: dict[str, Any]  # mode ("given", "certified", None) and the c of every follower
    design: dict[str, Any] | None  # the model's design (etswarm design --json), None when it has none
    netem: dict[str, Any]
    broadcasts: PerAgent  # initial + trigger broadcasts
    switch_broadcasts: PerAgent
    heartbeat_broadcasts: PerAgent
    mean_interval_s: PerAgent
    min_interval_s: PerAgent
    initial_error: PerAgent | None
    final_error: PerAgent | None
    final_error_time_s: float | None
    time_to_10pct_s: float | None  # from when on the run's error stays within 10% of its initial value (record.error_series)
    continuous_broadcasts: int  # what one follower broadcasting at every sample would have sent over the samples run
    switches: list[dict[str, Any]]
    run_id: str
    messages: dict[str, Any] = field(default_factory=dict)  # inter-agent: per_sender, per_link, delivered, broadcasts
    plumbing: dict[str, int] = field(default_factory=dict)  # sensing, leader_feed, actuation, barrier, telemetry
    events_source: str = "tap"
    netem_rounds: int | None = None
    predictions_checked: int | None = None  # event clock: agents' own states at their events the plant checked bit for bit
    decode_errors: int = 0
    decode_errors_by_key: dict[str, int] = field(default_factory=dict)  # key below the run root -> payloads dropped there
    wall_time_s: float = 0.0
    processes: list[dict[str, Any]] | None = None
    hub: str | None = None
    startup_s: float | None = None
    data_path: str | None = None
    lease_s: float | None = None  # the Zenoh lease of every session of the run (--lease)
    authenticated: str | None = None  # distributed: "run secret" (local runs), "lab secret" (on daemons), "--zenoh-config", or "none"
    wall: dict[str, Any] | None = None
    source_path: str | None = None  # the scenario file's absolute path when the run started (report reads it)
    checks: dict[str, Any] | None = None  # what the model's plant checked at every sample; "violations" flag the run
    puts: int | None = None  # every message every role published, inter-agent and plumbing, the orchestrator's controls too
    daemons: dict[str, Any] | None = None  # --daemons: name -> host, cores, slots, the processes and agents it ran
    # state samples each follower sent its neighbours for their triggers (rules that sense current states: dfj,
    # meng_chen); inter-agent messages, but not events: apart from broadcasts and from messages_per_agent
    state_samples: PerAgent = field(default_factory=dict)
    # inputs each follower sent its neighbours for their schedules (dfj_self_triggered: whenever its input
    # changed); inter-agent messages, but not events, counted apart as state_samples are
    input_samples: PerAgent = field(default_factory=dict)
    time_to_1pct_s: float | None = None  # as time_to_10pct_s, within 1%
    total_error: dict[str, Any] | None = None  # a model that totals its error (TotalsItsError): name, initial, final

    @property
    def violations(self) -> list[str]:
        """What the model's per-sample checks found broken (a lost connection, a collision)."""
        return list((self.checks or {}).get("violations") or [])
    files: dict[str, str] = field(default_factory=lambda: {"trace": "trace.csv", "events": "events.csv", "recording": "run.rrd"})
    schema: int = SCHEMA

    def messages_per_agent(self) -> dict[str, int]:
        """Every inter-agent broadcast of each follower: trigger (with the initial one), switch, heartbeat."""
        return {i: int(self.broadcasts[i]) + int(self.switch_broadcasts.get(i, 0)) + int(self.heartbeat_broadcasts.get(i, 0))
                for i in self.broadcasts}

    def total_messages(self) -> int:
        return sum(self.messages_per_agent().values())

    def total_state_samples(self) -> int:
        return sum(int(n) for n in self.state_samples.values())

    def total_input_samples(self) -> int:
        return sum(int(n) for n in self.input_samples.values())

    def to_json(self) -> dict[str, Any]:
        out = {"schema": self.schema}
        out.update({f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "schema"})
        for key in OPTIONAL:
            if out[key] is None:
                del out[key]
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Results:
        """A results.json read back; ValueError naming the keys an older or edited file lacks."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        missing = sorted(name for name, f in fields.items() if name not in data
                         and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
        if missing:
            raise ValueError(f"results.json without {', '.join(missing)} (written by another version of etswarm?)")
        return cls(**{k: v for k, v in data.items() if k in fields})
