"""A run's site router on a daemon's machine, in a process of its own:
`python -P -m etswarm.orchestrator.cluster.site_router --config FILE --listen EP --connect EP --run RUN --lease S`.

The daemon (orchestrator/cluster/daemon.py) starts one per run placed on it. It is a Zenoh router listening on
loopback for the run's processes on this machine, connected to the run's hub. It tells the daemon
what the daemon needs to know of the run on standard output, as SiteNotice messages of the one codec
(contracts/lab.py), one frame each:

    listening                    the session is open (the daemon may let go of the port it held)
    orchestrator seen            the hub's declarations have arrived: the run's processes may start
    orchestrator gone            the run's orchestrator went away
    up, NAME                     the "up" token of process NAME (the daemon starts the next in turn)
    failed, WHY                  the session could not open (the process then exits with 1)

It ends when its standard input closes (the daemon ends the run, or the daemon died) or on SIGTERM.
A process of its own because Zenoh keeps memory of a closed router session that has routed a run
(about 1 MB per process of the run, measured): a daemon serving run after run would grow without end.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

import zenoh
from etswarm.contracts import codec
from etswarm.contracts.keys import Keys, process_of
from etswarm.contracts.lab import SiteNotice, frame
from etswarm.runtime.process import exit_with_parent, lease_seconds
from etswarm.runtime.zenoh_setup import open_session, zenoh_config

SITE_MODE = "router"


class Notices:
    """Standard output, one whole frame at a time (Zenoh's threads and the main thread both write)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()

    def say(self, what: str, detail: str = "") -> None:
        data = frame(codec.encode(SiteNotice(what, detail[:4000])))
        with self.lock:
            try:
                sys.stdout.buffer.write(data)
                sys.stdout.buffer.flush()
            except (BrokenPipeError, ValueError):  # the daemon is gone: stdin closes too, and the main thread ends
                pass


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m etswarm.orchestrator.cluster.site_router", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, metavar="FILE", help="the run's Zenoh settings for this router (users, access control, TLS)")
    p.add_argument("--listen", required=True, metavar="ENDPOINT", help="loopback, for the run's processes on this machine")
    p.add_argument("--connect", required=True, action="append", metavar="ENDPOINT", help="the run's hub")
    p.add_argument("--run", required=True, metavar="RUN_ID")
    p.add_argument("--lease", type=lease_seconds, required=True, metavar="SECONDS")
    args = p.parse_args(argv)
    exit_with_parent()
    out = Notices()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    keys = Keys(args.run)
    try:
        session = open_session(zenoh_config(SITE_MODE, listen=[args.listen], connect=args.connect, file=args.config, lease_s=args.lease))
    except zenoh.ZError as exc:
        out.say("failed", " ".join(str(exc).split()))
        return 1
    out.say("listening")

    def on_orchestrator(sample: zenoh.Sample) -> None:
        out.say("orchestrator seen" if sample.kind == zenoh.SampleKind.PUT else "orchestrator gone")

    def on_up(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            out.say("up", process_of(sample.key_expr)[1])

    def watch_stdin() -> None:
        while os.read(0, 4096):  # the daemon writes nothing: this returns b"" when the pipe closes
            pass
        stop.set()

    with session:
        keep = [session.liveliness().declare_subscriber(keys.alive("orchestrator", "main"), on_orchestrator, history=True),
                session.liveliness().declare_subscriber(keys.up_all(), on_up, history=True)]
        threading.Thread(target=watch_stdin, daemon=True).start()
        stop.wait()
        for entity in reversed(keep):
            entity.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
