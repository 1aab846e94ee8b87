"""A role's program as every driver holds it: the in-process scheduler (runtime/local_bus.py) holds one
per role of the run, a role process (runtime/zenoh_bus.py `serve`) its own, a test (runtime/testing.py
`RoleDriver`) the one it scripts. What differs between them is only where the next event comes from
and how long it may be waited for; starting a program, sending it an event, what it asks to wait, and
its end are here, once.

A program (runtime/bus.py) yields how long it will wait for its next event (None: for ever; a number of
seconds: then it is sent ("timeout", None)) and is sent events; it ends by returning.
"""
from __future__ import annotations

from collections.abc import Callable

from etswarm.runtime.bus import TIMEOUT, Event, Program, Role, Wait


class Driven:
    """One role's program: started at construction, then `send(event)` until `done`. `wait` is what it
    last yielded; `deadline` the clock time its wait runs out (None: no limit, or ended)."""

    __slots__ = ("role", "program", "wait", "deadline", "done", "_clock")

    def __init__(self, role: Role, clock: Callable[[], float] | None = None) -> None:
        self.role = role
        self._clock = clock
        self.program: Program = role.run()
        self.wait: Wait = None
        self.deadline: float | None = None
        self.done = False
        self._resume(None)

    def send(self, event: Event) -> Wait:
        """Hand the program its next event; what it now waits for (None once it has ended)."""
        if self.done:
            raise RuntimeError(f"a program that has ended was sent {event[0]!r}")
        return self._resume(event)

    def timeout(self) -> Wait:
        """Its wait has run out with nothing for it."""
        return self.send(TIMEOUT)

    def expired(self) -> bool:
        return self.deadline is not None and self._clock is not None and self.deadline <= self._clock()

    def _resume(self, event: Event | None) -> Wait:
        try:
            self.wait = next(self.program) if event is None else self.program.send(event)
        except StopIteration:
            self.done, self.wait, self.deadline = True, None, None
            return None
        self.deadline = None if self.wait is None or self._clock is None else self._clock() + self.wait
        return self.wait
