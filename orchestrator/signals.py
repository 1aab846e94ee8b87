"""SIGINT and SIGTERM as an exception in the orchestrator's main thread.

Python turns SIGINT into KeyboardInterrupt only when SIGINT was not ignored at start-up (a job started
in the background of a script inherits it ignored), and SIGTERM ends a process at once. Either way a
run would end without its partial results, or leave the live viewer running; inside `interruptible()`
both signals raise Interrupted instead, which every caller handles like Ctrl-C.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

from etswarm.contracts.errors import EXIT_INTERRUPTED

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """SIGINT or SIGTERM during a command. Like KeyboardInterrupt, and unlike every other error of ours
    (contracts/errors.py), it is no Exception: no `except Exception` in a model's or a user's code may
    swallow it. The CLI's boundary maps it to exit code 130."""

    exit_code = EXIT_INTERRUPTED

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise(signum: int, _frame: FrameType | None) -> None:
    raise Interrupted(signum)


@contextmanager
def interruptible() -> Iterator[None]:
    """SIGINT and SIGTERM raise Interrupted here (main thread only; elsewhere signals stay as they are)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.signal(sig, _raise) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


class Held:
    """The signals that came during a `deferred()` block: the first one's number, and how many came."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.count = 0

    def note(self, signum: int, _frame: FrameType | None) -> None:
        self.signum = self.signum or signum
        self.count += 1

    def deliver(self) -> None:
        """The held signal, delivered again now that the block is over: whatever the handler outside the block
        does with it happens here (interruptible()'s Interrupted, Python's KeyboardInterrupt, or nothing where
        the signal is ignored)."""
        if self.signum is not None:
            signum, self.signum, self.count = self.signum, None, 0
            signal.raise_signal(signum)


@contextmanager
def deferred() -> Iterator[Held]:
    """SIGINT and SIGTERM noted in the Held this yields, not raised: for a block in the middle of a library's
    locks, where an exception raised at any bytecode can leave one held for ever. concurrent.futures.wait()
    acquires every future's lock in a Python loop: an Interrupted between two of them left the pool's
    manager thread blocked on the next, and the study's shutdown with it (8 of 300 tries in a loop of
    wait() and a timer signal). The block ends its waits when `held.signum` is set (wait with a timeout);
    the caller delivers it at a safe point after the block (`held.deliver()`). Main thread only; elsewhere
    the signals stay as they are."""
    held = Held()
    if threading.current_thread() is not threading.main_thread():
        yield held
        return
    old = {sig: signal.signal(sig, held.note) for sig in SIGNALS}
    try:
        yield held
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
