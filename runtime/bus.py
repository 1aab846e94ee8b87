"""What every role runs on: a Bus to publish typed messages, and the events it is fed.

A role (plant, netem, agent host) is an object with its subscriptions, a program and a report. Its
program is a generator, the way simpy writes a process: it yields how long it is willing to wait for
its next event (None: for ever, 0: only look) and is sent that event, a (topic, message) pair, or
("timeout", None). Publishing is a plain call on the bus. The same program runs over Zenoh, one role
per OS process (runtime/zenoh_bus.py), or with every role of a run in one process over the in-process
bus (runtime/local_bus.py), whose scheduler is deterministic and uses no thread and no encoding.

Topics are the names a role gives its subscriptions; control messages come as their kind ("go",
"end"); a stop, a signal or the loss of the orchestrator ends the program with Stopped.
"""
from __future__ import annotations

import traceback
from collections import Counter
from collections.abc import Generator
from pathlib import Path
from typing import Any, Protocol

from etswarm.contracts.errors import EtswarmError
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Message
from etswarm.contracts.reports import RoleReport
from etswarm.runtime.admission import Dropped, Facts

Event = tuple[str, Any]  # (topic, typed message)
Wait = float | None  # what a program yields: seconds it may wait for its next event (None: no limit)
Program = Generator[Wait, Event, None]
TIMEOUT: Event = ("timeout", None)


class Stopped(EtswarmError):
    """The role was told to stop (or lost its orchestrator, or met a protocol error); `reason` says which."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class RoleFailed(Stopped):
    """A role's own code (a model's agent or plant, a user's trigger rule) raised: one line that says
    which role, what and where, instead of a traceback."""

    def __init__(self, role: str, exc: BaseException | str) -> None:
        super().__init__(f"{role} failed: {exc if isinstance(exc, str) else describe_failure(exc)}")
        self.role, self.what = role, exc if isinstance(exc, str) else describe_failure(exc)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.role, self.what))  # whole across a process pool or a Dask worker


def describe_failure(exc: BaseException) -> str:
    """"ZeroDivisionError: division by zero (kuramoto.py:29, in control)": the exception and its innermost frame."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" ({Path(frames[-1].filename).name}:{frames[-1].lineno}, in {frames[-1].name})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


class Crashed(EtswarmError):
    """A scripted fault (netem.faults kind = "crash"): the role ends as a crashed process would.
    Over Zenoh the process exits at once with CRASH_EXIT; in-process the run ends with this message."""

    CRASH_EXIT = 3


class Bus(Protocol):
    """One role's handle on the run's messaging."""

    role: str
    name: str
    keys: Keys
    published: Counter[str]  # messages this role sent, per category (inter_agent, sensing, actuation, barrier, telemetry)
    decode_errors: Dropped  # payloads dropped off the wire, per key below the run root

    def put(self, key: str, message: Message, category: str) -> None:
        """Publish `message` on `key`; never blocks for a reply."""
        ...

    def push_back(self, event: Event) -> None:
        """An event taken ahead of its turn: the program is sent it again next."""
        ...


class Role(Protocol):
    """A role of a run, as the runtime drives it."""

    def subscriptions(self) -> dict[str, str]:
        """Key expression -> topic of every subscription, declared before the run starts."""
        ...

    def run(self) -> Program:
        ...

    def report(self) -> RoleReport:
        """What it counted, sent once at its end (docs/results.md)."""
        ...

    @property
    def facts(self) -> Facts:
        """What a message off the wire must agree with (runtime/admission.py)."""
        ...
