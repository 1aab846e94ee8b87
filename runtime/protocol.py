"""The sample protocol, once, for each clock: how plant, netem and agent hosts move through a sample
(the event clock, the lock-step samples paid for per event, is runtime/event_clock.py).

A clock is the protocol its roles follow; roles never ask which clock they run on, they hand
themselves to `clock.plant(...)`, `clock.host(...)` or `clock.netem(...)` and get their program.

LockStep (the virtual clock; deterministic, docs/semantics.md exactly). Per sample k:
- the plant publishes x(t_k) to every host (and telemetry at recorded samples);
- every host runs steps 2-4 of its agents, publishes their broadcasts (to netem) and at once u_i(t_k)
  as if nothing were delivered (the provisional input), with how many broadcasts each agent sent;
- when some were sent, or netem said delayed deliveries fall due at k, the plant calls a netem round
  (a marker with those counts); netem collects as many broadcasts (Zenoh orders messages per publisher
  only, so a broadcast may arrive before or after the marker), routes them, publishes each delivery
  on its receiver's key and then one marker, to hosts and plant, with the count per receiver and the
  samples at which delayed deliveries are still due; a sample at which every host broadcast (the one
  after the last routed) netem routes as soon as the last batch is in, without
  waiting for the plant's round, which follows and is checked against what was routed;
- a host whose agents got deliveries applies them (step 5) and publishes the final u_i(t_k) of those
  agents (the others' provisional input stands); the plant takes it and steps (step 6, then step 1). A sample with no broadcast and nothing due needs no round:
  two hops, plant -> host -> plant. After the last sample an end marker goes to every host and to netem.

Paced (the wall clock; no barrier). Sample k starts at start + k dt: the plant publishes x(t_k), takes
inputs until every follower's u(t_k) is in or the period ends, integrates with the newest input of each
(zero-order hold), and counts late samples and held inputs. Hosts run on the newest sensing and apply
deliveries whenever they have arrived; netem routes each broadcast as it arrives, holding delayed copies.
"""
from __future__ import annotations

import heapq
import time
from collections import Counter
from collections.abc import Generator, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from etswarm.contracts.columns import DeliveryColumns
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Actuate, Broadcast, Delivery, Round, Routed, Sense
from etswarm.contracts.rows import merged, stacked
from etswarm.runtime.bus import Bus, Event, Program, Stopped, Wait

STEP_MARGIN_S = 50e-6  # wall clock: the integration step and the next sensing take about this long
COHOSTED_WAIT = 0.3  # wall clock: at most this fraction of dt a host waits for co-hosted deliveries


# -- what each role gives its protocol ------------------------------------------------------------------
class PlantSide(Protocol):
    bus: Bus
    hosts: dict[str, list[int]]
    host_of: dict[int, str]
    n_samples: int
    dt: float
    followers: tuple[int, ...]
    input_size: int
    due: set[int]
    rounds: int
    broadcasts: int
    late_samples: int
    missing_inputs: int
    max_lag_s: float
    received_actuation: Counter[str]  # input messages received per host (results: plumbing from the receiving side)

    def sense(self, k: int) -> None: ...
    def telemetry(self, k: int) -> None: ...
    def step(self, inputs: Mapping[int, np.ndarray]) -> None: ...


class HostSide(Protocol):
    bus: Bus
    n_samples: int
    dt: float
    ids: tuple[int, ...]
    skipped: int

    def sense(self, k: int, msg: Sense, allow_gap: bool) -> Sequence[Broadcast]: ...
    def actuate(self, k: int, sent: Sequence[Broadcast], final: bool, only: set[int] | None = None) -> None: ...
    def apply(self, deliveries: Sequence[Delivery]) -> None: ...
    def crash_if_scripted(self, k: int) -> None: ...
    def cohosted(self, k: int, sent: Sequence[Broadcast]) -> int: ...


class NetemSide(Protocol):
    bus: Bus
    n_samples: int
    network: Any
    host_of: dict[int, str]
    host_names: list[str]  # the hosts in name order
    host_codes: np.ndarray  # agent id -> the index of its host in host_names (-1: none)
    held: dict[int, dict[str, Sequence[Broadcast]]]  # broadcasts received, not routed yet: sample -> host -> batch

    def received(self, b: Broadcast) -> Broadcast: ...
    def received_all(self, items: Sequence[Broadcast]) -> Sequence[Broadcast]: ...
    def publish(self, deliveries: list[Delivery]) -> None: ...


class LockStep:
    """The virtual clock: lock-step samples, bit for bit the same on every bus."""

    name = "virtual"
    runs_ahead = False  # agents are computed sample by sample, all together (the event clock runs each ahead on its own)
    allows_gaps = False
    delays_in = "samples"  # netem delays a delivery by whole samples

    # -- what each role listens to -------------------------------------------------------------------
    @staticmethod
    def plant_subscriptions(keys: Keys) -> dict[str, str]:
        return {keys.actuate_all(): "actuate", keys.routed(): "routed"}

    @staticmethod
    def host_subscriptions(keys: Keys, name: str, ids: tuple[int, ...]) -> dict[str, str]:
        """Its sensing, and its own routing markers, which bring its agents' deliveries of the sample."""
        return {keys.sense(name): "sense", keys.routed_to(name): "routed"}

    @staticmethod
    def netem_subscriptions(keys: Keys) -> dict[str, str]:
        return {keys.broadcast_all(): "bcast", keys.round(): "round"}

    # -- plant ---------------------------------------------------------------------------------------
    def plant(self, p: PlantSide) -> Program:
        keys = p.bus.keys
        hosts = len(p.hosts)
        for k in range(p.n_samples):
            p.sense(k)
            provisional: dict[str, Actuate] = {}
            final: dict[str, Actuate] = {}
            marker: Routed | None = None  # netem routes a sample every host broadcast in without waiting for the round
            while len(provisional) < hosts:
                msg = self._plant_take(k, (yield None), provisional, final, p.received_actuation)
                if msg is not None:
                    if marker is not None:
                        raise Stopped(f"plant: two markers of sample {k} from netem")
                    marker = msg
            corrected: set[str] = set()
            sent = sum(sum(m.counts.values()) for m in provisional.values())
            p.broadcasts += sent
            if marker is not None and not sent:
                raise Stopped(f"plant: netem's marker of sample {k}, at which no host broadcast")
            if sent or k in p.due:
                p.rounds += 1
                p.bus.put(keys.round(), Round(k, {h: sum(m.counts.values()) for h, m in provisional.items()}), "barrier")
                while marker is None:
                    marker = self._plant_take(k, (yield None), provisional, final, p.received_actuation)
                p.due.update(marker.due)
                if hosts == 1:  # (every follower is on it)
                    corrected = set(p.hosts) if any(marker.counts.values()) else set()
                else:
                    corrected = {p.host_of[i] for i, c in marker.counts.items() if c > 0 and i in p.host_of}
                while not corrected <= final.keys():
                    self._plant_take(k, (yield None), provisional, final, p.received_actuation)
            p.due.discard(k)
            if hosts == 1:  # (the in-process engine's: its inputs as one matrix, corrected rows replaced)
                only = next(iter(provisional.values()))
                inputs = merged(only.inputs, final[only.host].inputs) if corrected else only.inputs
            else:  # every host's, corrected where its agents got deliveries, as one matrix when they are
                inputs = stacked([merged(m.inputs, final[h].inputs) if h in corrected else m.inputs for h, m in sorted(provisional.items())])
            p.step(inputs)
        end = Sense(p.n_samples, {}, {})
        for host in p.hosts:
            p.bus.put(keys.sense(host), end, "barrier")
        p.bus.put(keys.round(), Round(p.n_samples, {}), "barrier")
        p.telemetry(p.n_samples)

    @staticmethod
    def _plant_take(k: int, event: Event, provisional: dict[str, Actuate], final: dict[str, Actuate],
                    received: Counter[str]) -> Routed | None:
        """One message of sample k: an input goes into `provisional` or `final`; netem's marker is returned."""
        topic, msg = event
        if topic not in ("actuate", "routed"):
            raise Stopped(f"plant: unexpected {topic!r} at sample {k}")
        if msg.sample != k:
            who = f" from host {msg.host}" if topic == "actuate" else ""
            raise Stopped(f"plant: {topic} message of sample {msg.sample}{who} while at sample {k}")
        if topic == "routed":
            return msg  # type: ignore[no-any-return]
        received[msg.host] += 1
        (final if msg.final else provisional)[msg.host] = msg
        return None

    # -- agent host ----------------------------------------------------------------------------------
    def host(self, h: HostSide) -> Program:
        name = h.bus.name
        early: dict[int, list[Sequence[Delivery]]] = {}  # batches of deliveries by due sample
        ahead: Sense | None = None  # sensing of k+1, arrived before sample k's marker
        k = 0
        while k < h.n_samples:
            if ahead is not None:
                sense, ahead = ahead, None
            else:
                while True:
                    topic, msg = yield None
                    if topic == "sense":
                        sense = msg
                        break
                    self._host_other(h, topic, msg, k, early)
            if sense.sample != k:
                raise Stopped(f"host {name}: sensing of sample {sense.sample} while at sample {k}")
            h.crash_if_scripted(k)
            sent = h.sense(k, sense, False)
            h.actuate(k, sent, False)
            # sample k is over for these agents at the plant's next sensing, or at netem's marker of k
            # and the deliveries it announces
            expected: int | None = None
            while expected is None or sum(map(len, early.get(k, ()))) < expected:
                topic, msg = yield None
                if topic == "sense" and msg.sample == k + 1 and ahead is None:
                    ahead = msg  # no delivery for these agents at k: the plant would have waited for a final input
                    count: int | None = 0
                else:
                    count = self._host_other(h, topic, msg, k, early)
                if count is not None and (count > 0 or ahead is not None):
                    expected = count
            batches = [b for b in early.pop(k, []) if len(b)]
            if batches and ahead is not None:
                raise Stopped(f"host {name}: the plant went on to sample {k + 1} before the deliveries of sample {k} were applied")
            if batches:  # the final input of the agents whose estimates changed; the others' provisional one stands
                due = batches[0] if len(batches) == 1 else [d for b in batches for d in b]
                h.apply(due)
                receivers = set(due.receivers.tolist()) if isinstance(due, DeliveryColumns) else {d.receiver for d in due}
                h.actuate(k, sent, True, receivers)
            k += 1

    @staticmethod
    def _host_other(h: HostSide, topic: str, msg: Any, k: int, early: dict[int, list[Sequence[Delivery]]]) -> int | None:
        """This host's routing marker of sample k, with its agents' deliveries of k: they are kept, and
        their count returned (None for anything else)."""
        if topic == "routed":
            if msg.sample != k:
                raise Stopped(f"host {h.bus.name}: routing marker of sample {msg.sample} while at sample {k}")
            early.setdefault(k, []).append(msg.deliveries)
            return len(msg.deliveries)
        raise Stopped(f"host {h.bus.name}: unexpected {topic!r} at sample {k}")

    # -- network emulation ---------------------------------------------------------------------------
    def netem(self, t: NetemSide) -> Program:
        """Route each sample the plant calls a round, once its broadcasts are in; a sample at which every
        host broadcast, the one after the last routed, is routed as soon as the last host's batch is in: those
        are all its broadcasts (a host sends one batch a sample), so the plant's round, which follows,
        is not waited for (one hop less where every host broadcasts at every sample)."""
        keys = t.bus.keys
        broadcasts = t.held  # sample -> host -> its batch (one each), until routed
        rounds: dict[int, int] = {}  # sample -> broadcasts the plant's round marker announces
        early: dict[int, int] = {}  # sample routed before its round -> the broadcasts routed then
        hosts = len(t.host_names)
        while True:
            ready = None
            while not rounds and (ready := self._complete(t, broadcasts, hosts)) is None:
                yield from self._netem_take(t, broadcasts, rounds, early)
            if rounds:  # (the plant calls rounds in order: a sample complete before the earliest called would be called too)
                k = min(rounds)
                if k >= t.n_samples:  # the plant's end marker
                    return
                while sum(map(len, broadcasts.get(k, {}).values())) < rounds[k]:
                    yield from self._netem_take(t, broadcasts, rounds, early)
                del rounds[k]
            else:
                assert ready is not None  # (the wait above ends on a round or on a complete sample)
                k = ready
            # noted for the record of events as they are routed: a batch that is never routed is in no count
            batches = [t.received_all(items) for _host, items in sorted(broadcasts.pop(k, {}).items())]
            if ready is not None:
                early[k] = sum(map(len, batches))
            deliveries = t.network.route_batches(k, batches)
            due = tuple(t.network.due_samples())
            counts = None  # the plant's: those of the one host that had them all, else counted over the round
            for host, mine in _per_host(t, deliveries):  # each host its deliveries with its marker: one message per host and round
                mine_counts = _receiver_counts(mine)
                t.bus.put(keys.routed_to(host), Routed(k, mine_counts, due, mine), "inter_agent")
                if mine is deliveries:
                    counts = mine_counts
            t.bus.put(keys.routed(), Routed(k, counts if counts is not None else _receiver_counts(deliveries), due), "barrier")

    @staticmethod
    def _complete(t: NetemSide, broadcasts: dict[int, dict[str, Sequence[Broadcast]]], hosts: int) -> int | None:
        """The sample after the last one routed if every host's batch of it is in (no delayed delivery can
        fall due before it), else None: the plant's rounds say what comes next. Only the next sample: a
        batch of a later one (a host's own credentials can put one) waits for its round, as before."""
        k = t.network.sample + 1
        mine = broadcasts.get(k)
        return k if mine is not None and len(mine) == hosts else None

    @staticmethod
    def _netem_take(t: NetemSide, broadcasts: dict[int, dict[str, Sequence[Broadcast]]], rounds: dict[int, int],
                    early: dict[int, int]) -> Program:
        topic, msg = yield None
        if topic == "bcast":  # a host's broadcasts of one sample: one batch per host and sample, of a sample not routed yet
            if msg.sample <= t.network.sample or msg.host in broadcasts.get(msg.sample, {}):
                t.bus.decode_errors.note(t.bus.keys.broadcasts(msg.host), t.bus.keys.root)  # only a forged one can be: dropped, counted
            else:
                broadcasts.setdefault(msg.sample, {})[msg.host] = msg.items
        elif topic == "round":
            if early.get(msg.sample) == sum(msg.counts.values()):  # the round of a sample routed as soon as every host's batch was in
                del early[msg.sample]
            elif msg.sample <= t.network.sample or msg.sample in rounds:  # the plant calls each round once, in order: a copy
                t.bus.decode_errors.note(t.bus.keys.round(), t.bus.keys.root)  # put by someone else, dropped and counted
            else:
                rounds[msg.sample] = sum(msg.counts.values())
        else:
            raise Stopped(f"netem: unexpected {topic!r}")


def _per_host(t: NetemSide, deliveries: Sequence[Delivery]) -> list[tuple[str, Sequence[Delivery]]]:
    """The deliveries of a round split by the receivers' hosts, in host name order, each in the round's order."""
    if len(t.host_names) == 1:  # (the in-process engine's one host: every delivery is its)
        return [(t.host_names[0], deliveries if isinstance(deliveries, DeliveryColumns) else tuple(deliveries))] if len(deliveries) else []
    if isinstance(deliveries, DeliveryColumns):
        codes = t.host_codes[deliveries.receivers]
        present = sorted(set(codes.tolist()))
        if len(present) == 1:
            return [(t.host_names[present[0]], deliveries)]
        return [(t.host_names[c], deliveries.take(np.flatnonzero(codes == c))) for c in present]
    per_host: dict[str, list[Delivery]] = {}
    for d in deliveries:
        per_host.setdefault(t.host_of[d.receiver], []).append(d)
    return [(host, tuple(per_host[host])) for host in sorted(per_host)]


def _receiver_counts(deliveries: Sequence[Delivery]) -> dict[int, int]:
    if isinstance(deliveries, DeliveryColumns):
        return deliveries.receiver_counts()
    return dict(Counter(d.receiver for d in deliveries))


class Paced:
    """The wall clock: sample k starts at start + k dt; nobody waits for anybody beyond a period."""

    name = "wall"
    runs_ahead = False
    allows_gaps = True
    delays_in = "seconds"  # netem holds a delivery for delay_ms +- jitter_ms

    # -- what each role listens to: deliveries come one by one, as netem routes each broadcast -----------
    @staticmethod
    def plant_subscriptions(keys: Keys) -> dict[str, str]:
        return {keys.actuate_all(): "actuate", keys.routed(): "routed"}

    @staticmethod
    def host_subscriptions(keys: Keys, name: str, ids: tuple[int, ...]) -> dict[str, str]:
        return {keys.sense(name): "sense", **{keys.inbox(i): "inbox" for i in ids}}

    @staticmethod
    def netem_subscriptions(keys: Keys) -> dict[str, str]:
        return {keys.broadcast_all(): "bcast", keys.round(): "round"}

    def plant(self, p: PlantSide) -> Program:
        dt = p.dt
        held = {i: np.zeros(p.input_size) for i in p.followers}
        followers = set(p.followers)
        fresh: set[int] = set()
        start = time.monotonic()
        for k in range(p.n_samples):
            due = start + k * dt
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            lag = time.monotonic() - due
            if lag > dt:
                p.late_samples += 1
            p.max_lag_s = max(p.max_lag_s, lag)
            p.sense(k)
            fresh.clear()
            end = due + dt - STEP_MARGIN_S  # leave the step itself inside the period
            while fresh != followers:
                remaining = end - time.monotonic()
                if remaining <= 0:
                    break
                topic, msg = yield remaining
                if topic == "actuate":
                    p.received_actuation[msg.host] += 1
                if topic == "actuate" and msg.sample <= k:
                    for i, u in msg.inputs.items():
                        held[i] = u
                        if msg.sample == k:
                            fresh.add(i)
            p.missing_inputs += len(followers - fresh)
            p.step(held)
        p.telemetry(p.n_samples)

    def host(self, h: HostSide) -> Program:
        early: dict[int, list[Delivery]] = {}
        k = 0
        while k < h.n_samples:
            sense = yield from self._newest_sense(h, k, early)
            k = sense.sample
            h.crash_if_scripted(k)
            sent = h.sense(k, sense, True)
            yield from self._receive(h, k, h.cohosted(k, sent), time.monotonic() + COHOSTED_WAIT * h.dt, early)
            h.actuate(k, sent, True)
            k += 1

    @staticmethod
    def _newest_sense(h: HostSide, k: int, early: dict[int, list[Delivery]]) -> Generator[Wait, Event, Sense]:
        """The newest sensing at or after sample k; older ones are skipped and counted."""
        newest: Sense | None = None
        while True:
            topic, msg = yield (None if newest is None else 0.0)
            if topic == "timeout":
                break
            if topic == "sense" and msg.sample >= k:
                if newest is not None:
                    h.skipped += 1
                newest = msg
            elif topic == "inbox":
                early.setdefault(msg.due, []).append(msg)
        assert newest is not None
        return newest

    @staticmethod
    def _receive(h: HostSide, k: int, cohosted: int, until: float, early: dict[int, list[Delivery]]) -> Program:
        """Apply whatever has arrived; a late delivery is applied now, propagated by its lateness.

        The copies of this host's own broadcasts of sample k to its own agents are known to be on their
        way through netem: wait for them until `until` (netem may drop or delay them), so that agents
        hosted together see each other's broadcasts in the same sample, as on the virtual clock."""
        while True:
            waiting = sum(1 for d in early.get(k, []) if d.broadcast.sample == k and d.broadcast.sender in h.ids) < cohosted
            remaining = until - time.monotonic() if waiting else 0.0
            event: Event = yield max(remaining, 0.0)
            topic, msg = event
            if topic == "timeout":
                break
            if topic == "inbox":
                early.setdefault(msg.due, []).append(msg)
            else:  # the plant is ahead: keep its sensing for the next sample
                h.bus.push_back(event)
                break
        due = [d for sample in sorted(s for s in early if s <= k) for d in early.pop(sample)]
        h.apply([Delivery(d.receiver, k, d.broadcast) for d in due])

    def netem(self, t: NetemSide) -> Program:
        """Route every broadcast as soon as it arrives (holding delayed copies for their delay_ms),
        until the orchestrator says the run is over."""
        held: list[tuple[float, int, Delivery]] = []  # (due wall time, tie-breaker, delivery)
        count = 0
        while True:
            timeout = None if not held else max(0.0, held[0][0] - time.monotonic())
            topic, msg = yield timeout
            now = time.monotonic()
            while held and held[0][0] <= now:
                t.publish([heapq.heappop(held)[2]])
            if topic == "end":
                t.publish([d for _, _, d in sorted(held)])
                return
            if topic == "bcast":
                for b in msg.items:
                    for d, seconds in t.network.route_one(t.received(b)):
                        if seconds <= 0:
                            t.publish([d])
                        else:
                            count += 1
                            heapq.heappush(held, (now + seconds, count, d))


from etswarm.runtime.event_clock import EventDriven  # noqa: E402  (it needs nothing of this module)

Clock = LockStep | Paced | EventDriven
CLOCKS: dict[str, type[LockStep] | type[Paced] | type[EventDriven]] = {"virtual": LockStep, "wall": Paced, "event": EventDriven}


def clock_named(name: str | None) -> Clock:
    """The clock of a role's configuration (none named: the virtual clock)."""
    try:
        return CLOCKS[name or "virtual"]()
    except KeyError:
        raise ValueError(f"clock {name!r}: expected one of {', '.join(CLOCKS)}") from None
