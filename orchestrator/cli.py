"""etswarm: the command line. One error boundary maps errors to the exit codes of docs/cli.md."""
from __future__ import annotations

import argparse
import faulthandler
import os
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Sequence
from pathlib import Path

from etswarm.contracts.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, EtswarmError, ScenarioError
from etswarm.orchestrator.commands import check_model, daemon, design, export, generate, join, regress, report, run, sweep, tune, validate
from etswarm.orchestrator.signals import Interrupted, interruptible

COMMANDS = (run, validate, check_model, design, generate, sweep, tune, regress, report, export, join, daemon)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="etswarm",
        description="Event-triggered multi-agent control over Zenoh: run, validate and design scenarios.",
        epilog="exit codes: 0 ok, 1 failed run or regression, 2 bad input, 130 interrupted",
    )
    p.add_argument("--version", action="version", version=f"etswarm {_version()}")
    p.set_defaults(passes_on=False)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("etswarm")
    except PackageNotFoundError:
        return "(not installed)"


def main(argv: Sequence[str] | None = None) -> int:
    p = parser()
    args, extra = p.parse_known_args(argv)
    if extra and not args.passes_on:  # only a command whose options are a plug-in's takes what it does not know
        p.error(f"unrecognized arguments: {' '.join(extra)}")
    args.extra = extra
    if hasattr(signal, "SIGUSR1") and threading.current_thread() is threading.main_thread():
        try:  # kill -USR1 PID prints every thread's stack
            faulthandler.register(signal.SIGUSR1, file=sys.__stderr__ or sys.stderr)
        except (ValueError, OSError, AttributeError):  # no file descriptor behind stderr (embedded, captured)
            pass
    try:
        with interruptible():  # from the start of the command: SIGTERM, or SIGINT even where it was ignored
            return int(args.func(args))
    except ScenarioError as exc:
        for line in exc.lines():
            print(line, file=sys.stderr)
        return EXIT_BAD_INPUT
    except EtswarmError as exc:
        print(f"etswarm: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (KeyboardInterrupt, Interrupted):
        print("etswarm: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `etswarm design FILE | head`: the reader left, nothing is wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # a bug of ours: one line here, the traceback in a file (ETSWARM_DEBUG=1 shows it)
        if os.environ.get("ETSWARM_DEBUG"):
            raise
        log = Path(tempfile.gettempdir()) / f"etswarm-crash-{os.getpid()}.log"
        log.write_text(traceback.format_exc(), encoding="utf-8")
        print(f"etswarm: internal error: {type(exc).__name__}: {exc} (a bug in etswarm; the traceback is in {log}, "
              "please report it)", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    raise SystemExit(main())
