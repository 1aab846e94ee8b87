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
