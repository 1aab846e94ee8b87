"""The lab's messages, as typed data: what an orchestrator asks a daemon, what the daemon replies, and
what a run's site router tells its daemon (pure; their encoding is contracts/codec.py's, the one wire
format, with each field's type and bound declared in FIELDS: contracts/bounded.py).

A request or reply crosses the network inside `Signed` (HMAC-SHA256 of the lab's secret over the
encoded message: orchestrator/cluster/secret.py); a daemon that cannot verify a request answers with
an unsigned `Refusal` (contracts/messages.py). The site router's notices cross only the pipe between
it and its daemon, one encoded message per frame (`frame`, `Frames`).
"""
from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import ClassVar

from etswarm.contracts.bounded import HEX, NAME, Blob, Field, Int, Maybe, Of, Real, Seq, Table, Text, check_declared

ROLES = ("agent", "plant", "netem")
MOST_PROCESSES = 100_000  # of one run
MOST_AGENTS = 1 << 20  # of one process
LOG = Seq(Text(2000), 50)  # the last lines of a process's log
EXIT = Maybe(Int(-256, 256))  # an exit code (negative: the signal that ended it), None while it runs
PID = Int(1, 1 << 31)
NONCE = HEX
MOST_SIGNED = 1 << 20  # bytes of a signed body


@check_declared
@dataclass(frozen=True, slots=True)
class Placed:
    """One process of a run: its role, its name, the agents it holds."""

    role: str
    name: str
    agents: tuple[int, ...]
    FIELDS: ClassVar[Mapping[str, Field]] = {"role": Text(choices=ROLES), "name": NAME, "agents": Seq(Int(), MOST_AGENTS)}


@check_declared
@dataclass(frozen=True, slots=True)
class Asked:
    """What every request carries: the daemon it is for, the run, a fresh nonce (the reply carries it
    back) and the time it was sent (a request from long ago is a replay)."""

    daemon: str
    run: str
    nonce: str
    time: float
    FIELDS: ClassVar[Mapping[str, Field]] = {"daemon": NAME, "run": NAME, "nonce": NONCE, "time": Real(0.0, 1e11)}


@check_declared
@dataclass(frozen=True, slots=True)
class AskInfo:
    """Orchestrator -> daemon: who are you, how much room do you have."""

    asked: Asked
    KIND: ClassVar[str] = "info"
    FIELDS: ClassVar[Mapping[str, Field]] = {"asked": Of(Asked)}


@check_declared
@dataclass(frozen=True, slots=True)
class AskSpawn:
    """Orchestrator -> daemon: start `processes` (a part of `everyone`, the run's processes), behind a
    site router connected to the hub of Zenoh id `hub_zid`, with the run's lease."""

    asked: Asked
    processes: tuple[Placed, ...]
    everyone: tuple[Placed, ...]
    hub_zid: str
    lease_s: float
    KIND: ClassVar[str] = "spawn"
    FIELDS: ClassVar[Mapping[str, Field]] = {"asked": Of(Asked), "processes": Seq(Of(Placed), MOST_PROCESSES),
                                             "everyone": Seq(Of(Placed), MOST_PROCESSES), "hub_zid": Text(32, pattern=r"[0-9a-f]{1,32}",
                                                                                                       what="the hub's Zenoh id in hex"),
                                             "lease_s": Real(0.0, 1e6)}


@check_declared
@dataclass(frozen=True, slots=True)
class AskStatus:
    """Orchestrator -> daemon: what became of process `process` of the run."""

    asked: Asked
    process: str
    KIND: ClassVar[str] = "status"
    FIELDS: ClassVar[Mapping[str, Field]] = {"asked": Of(Asked), "process": NAME}


@check_declared
@dataclass(frozen=True, slots=True)
class AskEnd:
    """Orchestrator -> daemon: end the run here (reap its processes, close its site router)."""

    asked: Asked
    KIND: ClassVar[str] = "end"
    FIELDS: ClassVar[Mapping[str, Field]] = {"asked": Of(Asked)}


LabRequest = AskInfo | AskSpawn | AskStatus | AskEnd
REQUEST_TYPES = (AskInfo, AskSpawn, AskStatus, AskEnd)  # for isinstance
REQUESTS: dict[str, type[LabRequest]] = {cls.KIND: cls for cls in REQUEST_TYPES}


@check_declared
@dataclass(frozen=True, slots=True)
class DaemonInfo:
    """Daemon -> orchestrator, to info."""

    nonce: str
    name: str
    host: str
    cores: int
    slots: int
    free: int
    zid: str
    runs: tuple[str, ...]
    pid: int
    FIELDS: ClassVar[Mapping[str, Field]] = {"nonce": NONCE, "name": NAME, "host": Text(255), "cores": Int(1, 1 << 20),
                                             "slots": Int(0, 1 << 20), "free": Int(-(1 << 20), 1 << 20), "zid": Text(64),
                                             "runs": Seq(NAME, 10_000), "pid": PID}


@check_declared
@dataclass(frozen=True, slots=True)
class Spawned:
    """Daemon -> orchestrator, to spawn: its machine, and the pids of the processes it started so far
    (the others start in their turn)."""

    nonce: str
    host: str
    pids: Mapping[str, int]
    FIELDS: ClassVar[Mapping[str, Field]] = {"nonce": NONCE, "host": Text(255), "pids": Table(NAME, PID, MOST_PROCESSES)}


@check_declared
@dataclass(frozen=True, slots=True)
class ProcessStatus:
    """Daemon -> orchestrator, to status: the process's exit code (None: running or waiting its turn),
    how it ended in words, its log's last lines, its pid once started."""

    nonce: str
    exit_code: int | None
    how: str
    log: tuple[str, ...]
    pid: int | None
    FIELDS: ClassVar[Mapping[str, Field]] = {"nonce": NONCE, "exit_code": EXIT, "how": Text(2000), "log": LOG, "pid": Maybe(PID)}


@check_declared
@dataclass(frozen=True, slots=True)
class Ended:
    """Daemon -> orchestrator, to end: the exit code of each of the run's processes here, the log tails
    of those that failed, and the pids of those that were started."""

    nonce: str
    exit_codes: Mapping[str, int | None]
    logs: Mapping[str, tuple[str, ...]]
    pids: Mapping[str, int]
    FIELDS: ClassVar[Mapping[str, Field]] = {"nonce": NONCE, "exit_codes": Table(NAME, EXIT, MOST_PROCESSES),
                                             "logs": Table(NAME, LOG, MOST_PROCESSES), "pids": Table(NAME, PID, MOST_PROCESSES)}


@check_declared
@dataclass(frozen=True, slots=True)
class Declined:
    """Daemon -> orchestrator: a verified request it will not carry out, and why (signed: the daemon
    could verify the orchestrator; one it could not verify gets an unsigned Refusal)."""

    nonce: str
    why: str
    FIELDS: ClassVar[Mapping[str, Field]] = {"nonce": NONCE, "why": Text(4000)}


LabReply = DaemonInfo | Spawned | ProcessStatus | Ended | Declined
REPLY_TYPES = (DaemonInfo, Spawned, ProcessStatus, Ended, Declined)  # for isinstance


@check_declared
@dataclass(frozen=True, slots=True)
class Signed:
    """A lab request or reply, encoded (`body`), and the HMAC-SHA256 of the lab's secret over it."""

    body: bytes
    mac: bytes
    FIELDS: ClassVar[Mapping[str, Field]] = {"body": Blob(MOST_SIGNED), "mac": Blob(32)}


SITE_NOTICES = ("listening", "orchestrator seen", "orchestrator gone", "up", "failed")


@check_declared
@dataclass(frozen=True, slots=True)
class SiteNotice:
    """Site router -> its daemon, over the pipe between them (orchestrator/cluster/site_router.py):
    `what` happened, with the process name of an "up" and the reason of a "failed"."""

    what: str
    detail: str = ""
    FIELDS: ClassVar[Mapping[str, Field]] = {"what": Text(choices=SITE_NOTICES), "detail": Text(4000)}


LabMessage = LabRequest | LabReply | Signed | SiteNotice
LAB_KINDS: dict[type, str] = {**{cls: f"ask_{kind}" for kind, cls in REQUESTS.items()}, DaemonInfo: "info_reply", Spawned: "spawned",
                              ProcessStatus: "process_status", Ended: "ended", Declined: "declined", Signed: "signed",
                              SiteNotice: "site"}

# -- frames: encoded messages one after another on a pipe ---------------------------------------------
_LENGTH = struct.Struct(">I")
MOST_FRAME = 1 << 16


def frame(data: bytes) -> bytes:
    """One encoded message as a frame: its length (4 bytes, big-endian), then its bytes."""
    return _LENGTH.pack(len(data)) + data


class Frames:
    """The frames of a byte stream as it arrives (`feed`), whole ones only; a frame that claims more than
    MOST_FRAME bytes ends the stream (`broken`)."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.broken = False

    def feed(self, data: bytes) -> Iterator[bytes]:
        self.buffer += data
        while not self.broken and len(self.buffer) >= _LENGTH.size:
            (size,) = _LENGTH.unpack_from(self.buffer)
            if size > MOST_FRAME:
                self.broken = True
                return
            if len(self.buffer) < _LENGTH.size + size:
                return
            yield bytes(self.buffer[_LENGTH.size:_LENGTH.size + size])
            del self.buffer[:_LENGTH.size + size]
