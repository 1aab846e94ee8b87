"""A test double for one role, as dora's MockNode is for a node: a scripted bus that records what the
role publishes, and a driver that feeds its program one event at a time. No process, no Zenoh.

    bus = ScriptedBus("plant", "plant")
    plant = RoleDriver(PlantRole(bus, config))
    assert plant.sent(Sense) ...           # what it published before waiting
    plant.send("actuate", Actuate(...))    # the next event; returns what it published in answer
"""
from __future__ import annotations

from collections import Counter, deque
from typing import Any

from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Message
from etswarm.runtime.admission import Dropped
from etswarm.runtime.bus import Event, Role, Wait
from etswarm.runtime.driver import Driven


class ScriptedBus:
    """The Bus interface, recording every put as (key, message, category)."""

    def __init__(self, role: str, name: str, run: str = "test") -> None:
        self.role = role
        self.name = name
        self.keys = Keys(run)
        self.published: Counter[str] = Counter()
        self.decode_errors = Dropped()
        self.puts: list[tuple[str, Message, str]] = []
        self.pushed: deque[Event] = deque()

    def put(self, key: str, message: Message, category: str) -> None:
        self.published[category] += 1
        self.puts.append((key, message, category))

    def push_back(self, event: Event) -> None:
        self.pushed.appendleft(event)


class RoleDriver:
    """Runs a role's program on a ScriptedBus: starts it, then sends it the events a test scripts."""

    def __init__(self, role: Role, bus: ScriptedBus) -> None:
        self.role = role
        self.bus = bus
        self._seen = 0
        self.driven = Driven(role)
        self.wait: Wait = self._pushed_back()

    @property
    def done(self) -> bool:
        return self.driven.done

    def _pushed_back(self) -> Wait:
        while self.bus.pushed and not self.driven.done:  # an event the program took ahead of its turn comes back first
            self.driven.send(self.bus.pushed.popleft())
        return self.driven.wait

    def _resume(self, event: Event) -> Wait:
        self.driven.send(event)
        return self._pushed_back()

    def send(self, topic: str, message: Any = None) -> list[tuple[str, Message, str]]:
        """Hand the program its next event; what it published in answer."""
        if self.done:
            raise AssertionError(f"{self.bus.role}/{self.bus.name} has ended; it was sent {topic!r}")
        self.wait = self._resume((topic, message))
        return self.new()

    def new(self) -> list[tuple[str, Message, str]]:
        """What the role published since the last call."""
        out = self.bus.puts[self._seen:]
        self._seen = len(self.bus.puts)
        return out

    def sent(self, kind: type) -> list[Any]:
        """Every message of one type the role has published so far."""
        return [m for _, m, _ in self.bus.puts if isinstance(m, kind)]
