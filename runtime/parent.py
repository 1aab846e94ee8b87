"""A role process tied to the process that started it from its first instant (Linux).

Each role's `__main__` calls `die_with_parent()` before it imports anything else (numpy, Zenoh and the
model take half a second): with `--exit-with-parent` the kernel sends SIGTERM when the parent dies
(prctl PR_SET_PDEATHSIG), and a parent that died before that call, between the fork and here, is found by
comparing the parent's pid with the ETSWARM_PARENT_PID its spawner set: the process then ends at once
instead of waiting a minute for a configuration that nobody will serve."""
from __future__ import annotations

import os
import sys

PARENT_GONE_EXIT = 3


def die_with_parent() -> None:
    if "--exit-with-parent" not in sys.argv:
        return
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:  # not Linux: the role's own watch of the run's liveliness still ends it
        return
    expected = os.environ.get("ETSWARM_PARENT_PID", "")
    if expected.isdigit() and os.getppid() != int(expected):
        os._exit(PARENT_GONE_EXIT)


def process_state(pid: int) -> str | None:
    """The state letter of process `pid` in /proc (R, S, T stopped, t traced, Z zombie, ...); None when
    there is no such process (or no /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None
