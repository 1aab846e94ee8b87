"""An in-process bus that delivers late and out of turn, as processes over Zenoh may: every message
waits in the queue of its (publisher, key) channel, and a seeded scheduler picks at random, at each
step, a channel to deliver the head of or a role to hand one event to. Order within a channel is kept
(Zenoh orders per publisher); nothing else is. A protocol that is right on it does not depend on who
is quicker."""
from __future__ import annotations

import random
from collections import deque

from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Message
from etswarm.runtime.bus import Crashed, Stopped
from etswarm.runtime.local_bus import LocalBus, LocalEndpoint, _report


class _Endpoint(LocalEndpoint):
    def put(self, key: str, message: Message, category: str) -> None:
        self.published[category] += 1
        self.bus.hold(self.name, key, message)  # type: ignore[attr-defined]


class ShuffledBus(LocalBus):
    seed = 0  # set on the class by a test before the run

    def __init__(self, keys: Keys) -> None:
        super().__init__(keys)
        self.rng = random.Random(type(self).seed)
        self.channels: dict[tuple[str, str], deque[Message]] = {}

    def endpoint(self, role: str, name: str) -> LocalEndpoint:
        return _Endpoint(self, role, name)

    def hold(self, publisher: str, key: str, message: Message) -> None:
        self.channels.setdefault((publisher, key), deque()).append(message)

    def _run(self, roles):  # type: ignore[no-untyped-def]
        running = []
        for endpoint, role in roles:
            program = role.run()
            try:
                next(program)
            except StopIteration:
                _report(endpoint, role)
                continue
            running.append((endpoint, role, program))
        while running:
            held = [c for c, q in self.channels.items() if q]
            ready = [entry for entry in running if entry[0].inbox]
            if not held and not ready:
                raise Stopped("shuffled run stuck: " + ", ".join(f"{e.role}/{e.name}" for e, _, _ in running))
            if held and (not ready or self.rng.random() < 0.5):
                channel = self.rng.choice(held)
                self.deliver(channel[1], self.channels[channel].popleft())
                continue
            entry = self.rng.choice(ready)
            endpoint, role, program = entry
            try:
                program.send(endpoint.inbox.popleft())
            except StopIteration:
                running.remove(entry)
                _report(endpoint, role)
            except (Stopped, Crashed):
                raise
        for channel, queue in self.channels.items():
            while queue:
                self.deliver(channel[1], queue.popleft())
