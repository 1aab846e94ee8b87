"""The event clock: the lock-step clock's samples, paid for per event instead of per sample.

The samples are docs/semantics.md's, exactly; what changes is who computes the quiet ones. Between two
deliveries an agent of a model that allows it (contracts/model.py `event_clock_problem`) depends on
nothing but itself, so its host runs it ahead on a replica of its own dynamics (agent/lookahead.py)
to the first sample at which it broadcasts, and the run only meets at those samples: a conservative
discrete-event loop with netem as its coordinator (docs/distributed.md, "The event clock").

Per round (two hops: host -> netem -> host):
- every host that took part in the round before (one of its agents broadcast or got a delivery)
  reports to netem (`Ahead`): the earliest sample at which one of its agents broadcasts if nothing
  reaches it, with those broadcasts; and to the plant (`Inputs`): for each agent that moved, its inputs
  up to its next event and its own state there as it predicts it;
- netem, with the reports of all those hosts, takes k* = the smallest such sample, or the next sample
  with delayed deliveries due, or the end; it hands the broadcasts of sample k* to the network, routes
  them as on the lock-step clock (other hosts' broadcasts of later samples wait, and are replaced if
  their agents get a delivery first), sends each host that broadcast or got deliveries one `Routed`
  on its own key with its deliveries, and tells the plant where the run is (`Advance`);
- a host whose agent gets a delivery at k* before its own next event rewinds that agent to k*
  (agent/lookahead.py), applies the deliveries (step 5), and every agent that moved computes its final
  u(k*) and runs ahead again: the host's next report;
- the plant, off the critical path, steps its true states up to k* with the inputs it was sent (every
  input before k* is final: nobody got anything in between), sends the telemetry of the recorded
  samples among them in one message, and checks each agent's prediction of its own state at its event,
  bit for bit.
"""
from __future__ import annotations

from collections import Counter
from typing import Any, Protocol

import numpy as np
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Advance, Advances, Ahead, Broadcast, Delivery, Inputs, Routed, Sense
from etswarm.runtime.bus import Bus, Program, Stopped
from etswarm.runtime.proximity import Nearness

BATCH_ROUNDS = 32  # the plant is off the critical path: what it needs goes to it every this many rounds


class EventPlantSide(Protocol):
    bus: Bus
    n_samples: int
    rounds: int
    received_actuation: Counter[str]  # input batches received per host

    def sense_all(self) -> None: ...
    def take_inputs(self, msg: Inputs) -> None: ...
    def advance(self, msg: Advance) -> None: ...


class EventHostSide(Protocol):
    bus: Bus
    n_samples: int
    ids: tuple[int, ...]

    def start_ahead(self, msg: Sense) -> None: ...
    def settle(self, k: int, deliveries: list[Delivery], tight: tuple[int, ...] = (), sensed: dict[int, np.ndarray] | None = None) -> set[int]: ...
    def answer(self, k: int, asks: tuple[int, ...]) -> None: ...
    def report_ahead(self, after: int, moved: set[int]) -> None: ...
    def flush_inputs(self) -> None: ...


class EventNetemSide(Protocol):
    bus: Bus
    n_samples: int
    network: Any
    hosts: dict[str, list[int]]
    nearness: Nearness | None  # SensesNearby: who may sense whom (runtime/proximity.py)

    def received(self, b: Broadcast) -> Broadcast: ...


class EventDriven:
    """The virtual clock's samples, with messages only at the samples where something happens."""

    name = "event"
    runs_ahead = True  # each agent is run ahead of the plant on its own replica (agent/lookahead.py)
    allows_gaps = False
    delays_in = "samples"

    # -- what each role listens to -------------------------------------------------------------------
    @staticmethod
    def plant_subscriptions(keys: Keys) -> dict[str, str]:
        return {keys.actuate_all(): "actuate", keys.advance(): "advance"}

    @staticmethod
    def host_subscriptions(keys: Keys, name: str, ids: tuple[int, ...]) -> dict[str, str]:
        """Its sensing, and its own round markers, which bring its deliveries."""
        return {keys.sense(name): "sense", keys.routed_to(name): "routed"}

    @staticmethod
    def netem_subscriptions(keys: Keys) -> dict[str, str]:
        """Netem coordinates the rounds: it hears every broadcast and every host's next event."""
        return {keys.broadcast_all(): "bcast", keys.ahead_all(): "ahead"}

    # -- plant ---------------------------------------------------------------------------------------
    def plant(self, p: EventPlantSide) -> Program:
        p.sense_all()
        reported: dict[int, set[str]] = {}  # after -> hosts whose inputs arrived
        pending: dict[int, Advance] = {}
        after = 0  # the reports the next Advance was computed from
        while True:
            topic, msg = yield None
            if topic == "actuate":
                p.received_actuation[msg.host] += 1
                for item in msg.items:
                    p.take_inputs(item)
                    reported.setdefault(item.after, set()).add(item.host)
            elif topic == "advance":
                for item in msg.items:
                    pending[item.sample] = item
            else:
                raise Stopped(f"plant: unexpected {topic!r} on the event clock")
            while pending:
                k = min(pending)
                if not set(pending[k].reports) <= reported.get(after, set()):
                    break  # their inputs are still on their way
                reported.pop(after, None)
                p.advance(pending.pop(k))
                if k >= p.n_samples:
                    return
                p.rounds += 1
                after = k + 1

    # -- agent host ----------------------------------------------------------------------------------
    def host(self, h: EventHostSide) -> Program:
        name = h.bus.name
        routed: dict[int, Routed] = {}
        while True:
            topic, msg = yield None
            if topic == "sense":
                break
            self._host_take(h, topic, msg, routed)
        if msg.sample != 0:
            raise Stopped(f"host {name}: first sensing of sample {msg.sample}, expected 0")
        h.start_ahead(msg)
        h.report_ahead(0, set(h.ids))
        while True:
            while not routed:
                self._host_take(h, *(yield None), routed)
            k = min(routed)
            marker = routed.pop(k)
            if k >= h.n_samples:
                h.flush_inputs()
                return
            if marker.asks:  # (SensesNearby) netem needs these agents' true states at k before the round's marker
                h.answer(k, marker.asks)
                continue
            h.report_ahead(k + 1, h.settle(k, list(marker.deliveries), marker.tight, dict(marker.sensed)))

    @staticmethod
    def _host_take(h: EventHostSide, topic: str, msg: Any, routed: dict[int, Routed]) -> None:
        if topic == "routed":
            routed[msg.sample] = msg
        else:
            raise Stopped(f"host {h.bus.name}: unexpected {topic!r} on the event clock")

    # -- network emulation ---------------------------------------------------------------------------
    def netem(self, t: EventNetemSide) -> Program:
        keys = t.bus.keys
        host_of = {i: h for h, ids in t.hosts.items() for i in ids}
        nexts: dict[str, Ahead] = {}
        advances: list[Advance] = []  # to the plant, every BATCH_ROUNDS rounds
        waiting = set(t.hosts)
        after = 0
        while True:
            reports = tuple(sorted(waiting))
            while waiting:
                topic, msg = yield None
                if topic != "ahead":
                    raise Stopped(f"netem: unexpected {topic!r} on the event clock")
                if msg.after != after or msg.host not in waiting:
                    raise Stopped(f"netem: report of host {msg.host} after round {msg.after}, expected {after} from {sorted(waiting)}")
                nexts[msg.host] = msg
                waiting.discard(msg.host)
            due = t.network.due_samples()
            k = min([a.next for a in nexts.values()] + due[:1] + [t.n_samples])
            if k >= t.n_samples:
                for host in t.hosts:
                    t.bus.put(keys.routed_to(host), Routed(k, {}), "barrier")
                t.bus.put(keys.advance(), Advances((*advances, Advance(k, {}, reports))), "barrier")
                return
            firing = {h: a.broadcasts for h, a in nexts.items() if a.next == k}
            sent = [t.received(b) for h in sorted(firing) for b in firing[h]]
            deliveries = t.network.route(k, sent)
            per_host: dict[str, list[Delivery]] = {h: [] for h in firing}
            for d in deliveries:
                per_host.setdefault(host_of[d.receiver], []).append(d)
            tight: dict[str, list[int]] = {}
            sensed: dict[str, dict[int, np.ndarray]] = {}
            if t.nearness is not None:
                t.nearness.broadcast(sent)
                yield from self._near(t, t.nearness, k, nexts, host_of, tight, sensed)
                for host in tight:
                    per_host.setdefault(host, [])
            due_after = tuple(t.network.due_samples())
            for host in sorted(per_host):  # its deliveries with the marker: one message per host and round
                mine = per_host[host]
                t.bus.put(keys.routed_to(host), Routed(k, dict(Counter(d.receiver for d in mine)), due_after, tuple(mine),
                                                       tuple(tight.get(host, ())), sensed.get(host, {})),
                          "inter_agent" if mine or host in firing else "barrier")  # (tight alone: the exchange of true states)
            advances.append(Advance(k, {h: len(b) for h, b in firing.items()}, reports))
            if len(advances) >= BATCH_ROUNDS:
                t.bus.put(keys.advance(), Advances(tuple(advances)), "barrier")
                advances.clear()
            waiting = set(per_host)
            after = k + 1

    @staticmethod
    def _near(t: EventNetemSide, near: Nearness, k: int, nexts: dict[str, Ahead], host_of: dict[int, str],
              tight: dict[str, list[int]], sensed: dict[str, dict[int, np.ndarray]]) -> Program:
        """SensesNearby: every agent that may be within the radius of another at k, by host (`tight`), and
        the true states at k of those others (`sensed`); states not reported yet are asked for first."""
        partners = near.partners()
        if not partners:
            return
        known = {i: x for a in nexts.values() if a.next == k for i, x in a.states.items()}
        asks: dict[str, list[int]] = {}
        for i in sorted(set(partners) - set(known)):
            asks.setdefault(host_of[i], []).append(i)
        for host, ids in sorted(asks.items()):
            t.bus.put(t.bus.keys.routed_to(host), Routed(k, {}, asks=tuple(ids)), "barrier")
        while asks:
            topic, msg = yield None
            if topic != "ahead" or msg.host not in asks or msg.after != k or msg.next != k or set(msg.states) != set(asks[msg.host]):
                raise Stopped(f"netem: expected the states at sample {k} of agents {asks}, got {topic!r} {type(msg).__name__}")
            known.update(msg.states)
            del asks[msg.host]
        for i, others in sorted(partners.items()):
            host = host_of[i]
            tight.setdefault(host, []).append(i)
            sensed.setdefault(host, {}).update({j: known[j] for j in others})
