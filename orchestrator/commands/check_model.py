"""etswarm check-model FILE: the conformance check of a model on a short run of the scenario (orchestrator/studies/conformance.py)."""
from __future__ import annotations

import argparse

from etswarm.contracts.errors import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("check-model", help="check that a scenario's model works in etswarm (determinism, engines, capabilities)",
                       description="Run the conformance checks of the scenario's model on its first --duration seconds: plain-data "
                                   "configs, the plant's shapes, one seed one result, the distributed engine against the in-process "
                                   "one with one agent per process and with all in one, and every capability it declares.")
    p.add_argument("file", help="scenario TOML file")
    p.add_argument("--duration", type=float, default=0.5, help="seconds of the scenario to run (default 0.5)")
    p.add_argument("--inprocess-only", action="store_true", help="skip the checks that start processes")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from etswarm.orchestrator.studies.conformance import check_model

    for name in check_model(args.file, duration=args.duration, distributed=not args.inprocess_only):
        print(f"ok  {name}")
    return EXIT_OK
