"""The network-emulation process: every inter-agent message passes through it.

Virtual clock: only the samples that need routing cost a round. For each, the plant's round marker
says how many broadcasts each host sent at k (the hosts told the plant with their inputs); collect as
many (Zenoh orders messages per publisher only, so a broadcast may arrive before or after the marker),
route them with the pure Network, publish each delivery on its receiver's key, then one marker, to the
hosts and the plant, with the delivery count per receiver and the samples at which delayed deliveries
are still due (the plant calls a round at those too). A sample with no broadcast and nothing due is
not routed at all: Network.route of such a sample changes nothing. Wall clock: route each broadcast as
it arrives.
"""
from __future__ import annotations

import heapq
import time
from collections import Counter, defaultdict
from typing import Any

from etswarm.contracts import wire
from etswarm.contracts.messages import Broadcast, Delivery
from etswarm.contracts.scenario import parse
from etswarm.contracts.transport import Shell, Stopped
from etswarm.netem.network import Network


class NetemProcess:
    def __init__(self, shell: Shell, config: dict[str, Any]) -> None:
        self.shell = shell
        self.s = parse(config["scenario"], "<from orchestrator>", check=False)
        self.hosts: dict[str, list[int]] = {h: list(ids) for h, ids in config["hosts"].items()}
        self.clock: str = config.get("clock", "virtual")
        self.network = Network(self.s.topology, self.s.netem, self.clock)
        self.broadcasts: dict[int, list[Broadcast]] = defaultdict(list)
        self.rounds: dict[int, int] = {}  # sample -> broadcasts the plant's round marker announces
        self.seen: list[tuple[int, int, str, int]] = []  # every broadcast received: sample, sender, kind, seq

    def serve(self) -> int:
        keys = self.shell.keys
        return self.shell.serve({keys.broadcast_all(): "bcast", keys.round(): "round"},
                                self._run_wall if self.clock == "wall" else self._run_virtual, self._report)

    def _take(self) -> None:
        topic, msg = self.shell.next_event()
        if topic == "bcast":
            b = self._received(msg)
            self.broadcasts[b.sample].append(b)
        elif topic == "round":
            self.rounds[int(msg["n"])] = sum(int(v) for v in msg["c"].values())
        else:
            raise Stopped(f"netem: unexpected {topic!r}")

    def _run_virtual(self) -> None:
        keys = self.shell.keys
        while True:
            while not self.rounds:
                self._take()
            k = min(self.rounds)
            if k >= self.s.n_samples:  # the plant's end marker
                return
            while len(self.broadcasts.get(k, [])) < self.rounds[k]:
                self._take()
            del self.rounds[k]
            deliveries = self.network.route(k, self.broadcasts.pop(k, []))
            self._publish(deliveries)
            counts = Counter(d.receiver for d in deliveries)
            body = {"n": k, "c": dict(counts), "due": self.network.due_samples()}
            self.shell.put(keys.routed(), "routed", body, "barrier")

    def _run_wall(self) -> None:
        """Route every broadcast as soon as it arrives (holding delayed copies for their delay_ms),
        until the orchestrator says the run is over."""
        held: list[tuple[float, int, Delivery]] = []  # (due wall time, tie-breaker, delivery)
        count = 0
        while True:
            timeout = None if not held else max(0.0, held[0][0] - time.monotonic())
            topic, msg = self.shell.next_event(timeout=timeout)
            now = time.monotonic()
            while held and held[0][0] <= now:
                self._publish([heapq.heappop(held)[2]])
            if topic == "end":
                self._publish([d for _, _, d in sorted(held)])
                return
            if topic == "bcast":
                for d, seconds in self.network.route_one(self._received(msg)):
                    if seconds <= 0:
                        self._publish([d])
                    else:
                        count += 1
                        heapq.heappush(held, (now + seconds, count, d))

    def _received(self, msg: dict[str, Any]) -> Broadcast:
        """A broadcast off the wire, noted for the record of events."""
        b = wire.broadcast_from(msg)
        self.seen.append((b.sample, b.sender, b.kind, b.seq))
        return b

    def _publish(self, deliveries: list[Delivery]) -> None:
        for d in deliveries:
            self.shell.put(self.shell.keys.inbox(d.receiver), "dlv", wire.delivery_body(d), "inter_agent")

    def _report(self) -> dict[str, Any]:
        return {"name": self.shell.name, "role": "netem", "cpu_s": time.process_time(), "published": dict(self.shell.published),
                "links": {f"{a}->{b}": c.to_json() for (a, b), c in sorted(self.network.links.items())},
                "decode_errors": self.shell.decode_errors, "events": sorted(self.seen)}


def main(argv: list[str] | None = None) -> int:
    from etswarm.contracts.transport import run_role

    return run_role("netem", argv, lambda shell, config: NetemProcess(shell, config).serve())
