"""What the orchestrator gathers from a run's roles, the same for both engines: the plant's telemetry
(true states -> errors in the Recorder), a tap of the inter-agent broadcasts (for the live view, and
the record of a run that ended early), every role's report at its end, and from those the message
totals of results.json, inter-agent messages apart from plumbing, computed here and nowhere else.
"""
from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from etswarm.contracts import bounded
from etswarm.contracts.capabilities import TimedErrors
from etswarm.contracts.events import KIND_CODES, EventLog
from etswarm.contracts.messages import Broadcast, Broadcasts, Report, Telemetries, Telemetry
from etswarm.contracts.reports import AgentReport, NetemReport, PlantReport, RoleReport
from etswarm.contracts.scenario import Scenario
from etswarm.orchestrator.outputs.record import Recorder
from etswarm.runtime.admission import Dropped

PLUMBING = ("sensing", "leader_feed", "actuation", "barrier", "telemetry")


class Collector:
    def __init__(self, s: Scenario, recorder: Recorder, progress: Callable[[int], None] | None = None) -> None:
        self.s = s
        self.rec = recorder
        self.progress = progress
        self.metric = s.model.metric(s)
        self._errors_at = self.metric.errors_at if isinstance(self.metric, TimedErrors) else None  # an error that needs the time (the arm's)
        self.reports: dict[tuple[str, str], RoleReport] = {}
        self.sample = 0  # last sample whose true states arrived
        self.broadcasts_before = 0  # broadcasts sent before that sample, as the plant counted them
        self.final_seen = False
        self.events_source = "tap"
        self.dropped = Dropped()  # payloads the orchestrator's own tap dropped, per key
        self.violations: list[str] = []  # what processes reported that no run of theirs can (the run is then incomplete)

    def telemetry(self, msg: Telemetry | Telemetries) -> None:
        if isinstance(msg, Telemetries):  # the event clock's: several recorded samples at once
            for item in msg.items:
                self.telemetry(item)
            return
        k = msg.sample
        self.broadcasts_before = msg.broadcasts_before
        graph = self.s.topology.graph_at(k)
        at = self._errors_at
        self.rec.sample(k, at(k, msg.states, graph) if at is not None else self.metric.errors(msg.states, graph), msg.states)
        self.sample = self.rec.samples_done = k
        self.final_seen = self.final_seen or k == self.s.n_samples
        if self.progress is not None:
            self.progress(k)

    def tapped_before(self, sample: int) -> int:
        """Broadcasts of samples before `sample` that the tap has seen."""
        return self.rec.events.count_before(sample)

    def broadcast(self, b: Broadcast) -> None:
        self.rec.broadcast(b.sample, b.sender, b.kind, b.seq)

    def broadcasts(self, msg: Broadcasts) -> None:
        """A host's broadcasts of one sample, as the tap saw them."""
        for b in msg.items:
            self.broadcast(b)

    def report(self, msg: Report) -> tuple[str, str]:
        """A process's report, once: its body typed and bounded by the codec (contracts/reports.py); a
        second report of the same process is dropped and counted, a body the codec refused makes the
        run incomplete, naming the process and the field."""
        key = (msg.role, msg.name)
        if key in self.reports:
            self.dropped[f"report/{msg.role}/{msg.name}"] += 1
            return key
        self.reports[key] = msg.body
        if msg.wrong:
            self.violations.append(f"{msg.role} {msg.name}'s report: {msg.wrong[0]}")
        return key

    def _netem(self) -> NetemReport | None:
        rep = self.reports.get(("netem", "netem"))
        return rep if isinstance(rep, NetemReport) else None

    def _plant(self) -> PlantReport | None:
        rep = self.reports.get(("plant", "plant"))
        return rep if isinstance(rep, PlantReport) else None

    def settle_events(self) -> None:
        """Broadcast events from netem's report (it receives every one by protocol); the tap only stands
        in when netem never reported, and then may miss messages still in flight."""
        netem = self._netem()
        self.events_source = "tap"
        if netem is not None and netem.events is not None:
            try:
                self.rec.events = EventLog.unpacked(netem.events)
                self.events_source = "netem"
            except ValueError as exc:
                print(f"orchestrator: netem's record of events is unreadable ({exc}); the tap's stands in", file=sys.stderr)
        self.rec.events = self.rec.events.sorted()

    def totals(self, control_sent: int, clock: str) -> dict[str, Any]:
        """messages (inter-agent: per sender, per link, deliveries) and plumbing, from the reports."""
        columns = self.rec.events.columns()
        state_sample = columns["kind"] == KIND_CODES["sample"]  # not events: counted apart
        input_sample = columns["kind"] == KIND_CODES["input"]
        senders = columns["sender"][~(state_sample | input_sample)]
        followers = np.array(self.s.followers, dtype=np.int64)
        n = np.bincount(np.searchsorted(followers, senders), minlength=len(followers) + 1) if len(senders) else np.zeros(len(followers) + 1, int)
        strangers = int(len(senders) - np.isin(senders, followers).sum())
        if strangers:
            self.violations.append(f"netem's record of events holds {strangers} broadcasts of agents that are not followers of the run")
        per_sender = {str(i): int(np.count_nonzero(senders == i)) if strangers else int(n[r]) for r, i in enumerate(self.s.followers)}
        netem, plant = self._netem(), self._plant()
        links = _with_receiver_drops({key: bounded.dump(c) for key, c in netem.links.items()} if netem is not None else {},
                                     [rep.link_drops for rep in self.reports.values() if isinstance(rep, AgentReport)],
                                     self.violations)
        plumbing = dict.fromkeys(PLUMBING, 0)
        plumbing["barrier"] = control_sent
        for rep in self.reports.values():
            for category in ("sensing", "actuation", "barrier", "telemetry"):
                plumbing[category] += rep.published.get(category, 0)
        if plant is not None:
            plumbing["leader_feed"] = plant.leader_feed
            received = plant.received_actuation  # the receiving side's count, not the hosts' word (a host of the run may lie)
            plumbing["actuation"] = sum(received.values())
            if self.final_seen and clock in ("virtual", "event"):  # by protocol every input reaches the plant
                for (role, name), rep in sorted(self.reports.items()):
                    claimed = rep.published.get("actuation", 0)
                    if role == "agent" and claimed != received.get(name, 0):
                        self.violations.append(f"agent host {name} says it published {claimed} input messages; "
                                               f"the plant received {received.get(name, 0)}")
        out: dict[str, Any] = {
            "messages": {"per_sender": per_sender, "per_link": links,
                         "delivered": sum(int(c.get("delivered", 0)) for c in links.values()),
                         "broadcasts": sum(per_sender.values()), "state_samples": int(np.count_nonzero(state_sample)),
                         "input_samples": int(np.count_nonzero(input_sample))},
            "plumbing": plumbing,
            "events_source": self.events_source,
            # samples netem routed (broadcasts sent or deliveries due); agents' states at their events, checked
            "netem_rounds": plant.rounds if plant is not None and clock in ("virtual", "event") else None,
            "predictions_checked": plant.predictions_checked if plant is not None and clock == "event" else None,
        }
        out["checks"] = plant.checks if plant is not None else None
        out["puts"] = control_sent + sum(n for rep in self.reports.values() for n in rep.published.values())
        dropped = Counter(self.dropped)
        for rep in self.reports.values():
            dropped.update(rep.decode_errors)
        out["decode_errors"] = sum(dropped.values())
        out["decode_errors_by_key"] = dict(sorted(dropped.items()))
        if clock == "wall":
            out["wall"] = {"late_samples": plant.late_samples, "missing_inputs": plant.missing_inputs,
                           "max_lag_s": plant.max_lag_s} if plant is not None else dict.fromkeys(("late_samples", "missing_inputs", "max_lag_s"))
        return out


def _with_receiver_drops(links: dict[str, Any], drops: list[dict[str, dict[str, int]]], violations: list[str]) -> dict[str, Any]:
    """netem's per-link counts with the messages receivers refused for a reason of the link (the
    sender beyond the sensing range): those are drops of that link, not deliveries. A receiver that
    says it refused more than netem delivered on the link is a violation, and its claim is left out."""
    if not any(drops):
        return links
    out = {key: {**c, "dropped_by": dict(c.get("dropped_by", {}))} for key, c in links.items()}
    for host in drops:
        for key, causes in host.items():
            c = out.setdefault(key, {"sent": 0, "delivered": 0, "dropped": 0, "delayed": 0, "duplicated": 0, "dropped_by": {}})
            if sum(causes.values()) > c["delivered"]:
                violations.append(f"the receiver of link {key} says it refused {sum(causes.values())} messages; netem delivered {c['delivered']}")
                continue
            for cause, n in causes.items():
                c["dropped_by"][cause] = c["dropped_by"].get(cause, 0) + n
                c["dropped"] += n
                c["delivered"] -= n
    return out
