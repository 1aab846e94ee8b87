"""etswarm run FILE: validate, run on the chosen engine, write results, print the summary."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.agent.triggers import THRESHOLDS
from etswarm.contracts.errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, Problem, RunError, ScenarioError
from etswarm.contracts.keys import check_name, new_run_id
from etswarm.contracts.scenario import Scenario, load
from etswarm.orchestrator import inprocess
from etswarm.orchestrator.joining import DATA_PATHS, hub_only_because
from etswarm.orchestrator.launcher import Launcher
from etswarm.orchestrator.live import LiveView
from etswarm.orchestrator.progress import ProgressBar
from etswarm.orchestrator.record import Diverged, Recorder, build_results, finite, write_run
from etswarm.orchestrator.recording import write_recording
from etswarm.orchestrator.signals import Interrupted, interruptible
from etswarm.orchestrator.summary import summary
from etswarm.runtime.zenoh_setup import endpoint_parts, zenoh_file_problem

ENGINES = ("distributed", "inprocess")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("run", help="run a scenario and write DIR/results.json, trace.csv, events.csv",
                       description="Validate a scenario, run it, write results atomically and print a per-agent summary.")
    p.add_argument("file", metavar="FILE", help="scenario TOML file")
    p.add_argument("--engine", choices=ENGINES, default="distributed",
                   help="distributed (default): one OS process per role over Zenoh; inprocess: one process, the reference loop")
    p.add_argument("--clock", choices=("virtual", "wall"), default="virtual",
                   help="distributed engine: virtual (lock-step, deterministic) or wall (paced at 1/dt, no barrier)")
    p.add_argument("--agents-per-process", type=int, default=1, metavar="K",
                   help="distributed engine: host K agents per OS process (each keeps its own keys)")
    p.add_argument("--listen", metavar="ENDPOINT", default=None,
                   help="distributed engine: the hub's Zenoh endpoint (default tcp/127.0.0.1:<free port>)")
    p.add_argument("--data-path", choices=DATA_PATHS, default="auto",
                   help="distributed engine: direct (plant and netem listen on loopback, one link per message), hub "
                        "(everything through the hub), auto (default): direct unless processes join remotely or --zenoh-config is given")
    p.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="distributed engine: a Zenoh JSON config merged into every session (TLS, authentication)")
    p.add_argument("--remote", default=None, metavar="IDS",
                   help="distributed engine: comma-separated follower ids that join from elsewhere (etswarm agent --id I)")
    p.add_argument("--remote-plant", action="store_true", help="the plant joins from elsewhere (etswarm plant ...)")
    p.add_argument("--remote-netem", action="store_true", help="the network emulation joins from elsewhere (etswarm netem ...)")
    p.add_argument("--join-timeout", type=float, default=120.0, metavar="SECONDS",
                   help="how long to wait for remote processes to join (default 120)")
    p.add_argument("--run-id", default=None, metavar="ID",
                   help="distributed engine: the run id that namespaces every key (default: random)")
    p.add_argument("--watchdog", type=float, default=10.0, metavar="SECONDS",
                   help="distributed engine: fail when no sample completes for this long")
    p.add_argument("--out", metavar="DIR", type=Path, default=None, help="output folder (default runs/<scenario name>)")
    p.add_argument("--threshold", choices=THRESHOLDS, default=None,
                   help="override trigger.threshold: 'given' c_i or 'certified' c_i from sigma_i (4-20)")
    p.add_argument("--view", action="store_true",
                   help="serve Rerun's web viewer on 127.0.0.1, fed live during the run, and keep it up until Ctrl-C")
    p.add_argument("--json", action="store_true", help="print results.json to stdout instead of the summary")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run_options(**overrides: Any) -> argparse.Namespace:
    """The options of `etswarm run` with their defaults, for commands that run scenarios themselves."""
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    args = parser.parse_args(["run", "-"])
    for key, value in overrides.items():
        if not hasattr(args, key):
            raise TypeError(f"run_options: no run option {key!r}")
        setattr(args, key, value)
    check_options(args)  # also derives what execute() reads (remote_ids)
    return args


def prepare(args: argparse.Namespace) -> Scenario:
    s = load(args.file)
    if args.threshold is not None:
        if not hasattr(s.model, "with_threshold"):
            raise ScenarioError([Problem("--threshold", args.threshold, f"a model with a threshold to switch; {s.model.name} has none")])
        s = s.model.with_threshold(s, args.threshold)
    return s


def check_options(args: argparse.Namespace) -> None:
    problems = []
    if args.agents_per_process < 1:
        problems.append(Problem("--agents-per-process", args.agents_per_process, "an integer >= 1"))
    if not args.watchdog > 0:
        problems.append(Problem("--watchdog", args.watchdog, "a positive number of seconds"))
    if not args.join_timeout > 0:
        problems.append(Problem("--join-timeout", args.join_timeout, "a positive number of seconds"))
    if args.engine == "inprocess" and args.clock != "virtual":
        problems.append(Problem("--clock", args.clock, "'virtual' with --engine inprocess (the wall clock needs processes)"))
    if args.listen is not None:
        proto, _, port = endpoint_parts(args.listen)
        if proto not in ("tcp", "tls", "quic", "udp") or not port.isdigit() or not 0 < int(port) < 65536:
            problems.append(Problem("--listen", args.listen, "a Zenoh endpoint with its port, such as tcp/127.0.0.1:7447 (not port 0: "
                                                             "the other processes must know it; without --listen a free one is chosen)"))
    if args.run_id is not None:
        try:
            check_name("--run-id", args.run_id)
        except ValueError as exc:
            problems.append(Problem("--run-id", args.run_id, str(exc).split(": ", 1)[1]))
    if args.zenoh_config is not None and (problem := zenoh_file_problem(args.zenoh_config)):
        problems.append(Problem("--zenoh-config", args.zenoh_config, problem))
    timing = os.environ.get("ETSWARM_TIMING")
    if timing and not Path(timing).is_dir():
        problems.append(Problem("ETSWARM_TIMING", timing, "an existing directory for the timing trace (docs/distributed.md), or unset"))
    args.remote_ids = frozenset()
    if args.remote:
        try:
            args.remote_ids = frozenset(int(v) for v in args.remote.split(","))
        except ValueError:
            problems.append(Problem("--remote", args.remote, "comma-separated follower ids such as 3,4"))
    if problems:
        raise ScenarioError(problems)


def remote_problems(args: argparse.Namespace, s: Scenario) -> None:
    ids: frozenset[int] = args.remote_ids
    unknown = sorted(ids - set(s.followers))
    if unknown:
        raise ScenarioError([Problem("--remote", args.remote, f"follower ids of {s.name} ({', '.join(map(str, s.followers))}); "
                                                              f"{', '.join(map(str, unknown))} are not")])
    if (ids or args.remote_plant or args.remote_netem) and args.engine != "distributed":
        raise ScenarioError([Problem("--remote", args.remote, "remote processes with --engine distributed")])
    why = hub_only_because(bool(ids or args.remote_plant or args.remote_netem), args.zenoh_config)
    if args.data_path == "direct" and why:
        raise ScenarioError([Problem("--data-path", "direct", f"'hub' or 'auto' with {why}")])


def run(args: argparse.Namespace) -> int:
    check_options(args)
    s = prepare(args)
    remote_problems(args, s)
    out: Path = args.out or Path("runs") / s.name
    live = LiveView(s, args.run_id or new_run_id()) if args.view else None
    if live is not None:
        args.run_id = live.stream.get_recording_id()
    try:
        results, status = execute(args, s, out, listener=live)
    except BaseException:  # refused (exit 2) or crashed: the viewer is ours to stop
        if live is not None:
            live.close()
        raise
    if args.json:
        print(json.dumps(finite(results), indent=2, allow_nan=False))
    elif not args.quiet:
        print(summary(results))
        print(f"  results in {out}/results.json, recording in {out}/run.rrd")
    if results["error"]:
        print(f"etswarm: run failed: {results['error']}", file=sys.stderr)
    if live is not None and status == EXIT_INTERRUPTED:  # told to stop: stop, viewer included
        live.close()
    elif live is not None:
        live.hold()
    return status


def execute(args: argparse.Namespace, s: Scenario, out: Path, listener: Any = None) -> tuple[dict[str, Any], int]:
    """Run a valid scenario on the engine of `args`; write results, trace, events and run.rrd to `out`."""
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging run ends with Diverged, not with warnings
        return _execute(args, s, out, listener)


def _execute(args: argparse.Namespace, s: Scenario, out: Path, listener: Any) -> tuple[dict[str, Any], int]:
    clock = s.netem.clock_problems(args.clock)
    if clock:
        raise ScenarioError(clock)
    try:  # before anything runs: a run's results must have somewhere to go
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = "it is a file" if out.is_file() else f"{exc.strerror}: {exc.filename}"
        raise ScenarioError([Problem("--out", str(out), f"a folder for the run's files ({why})")]) from exc
    d = s.model.design(s)
    rec = Recorder(s, listener=listener)
    bar = ProgressBar(s.n_samples, s.name, enabled=None if not (args.quiet or args.json) else False)
    started = time.monotonic()
    complete, error, status = True, None, EXIT_OK
    extra: dict[str, Any] = {"clock": args.clock}
    launcher = None
    run_id = args.run_id or new_run_id()
    extra["run_id"] = run_id
    try:
        if args.engine == "inprocess":
            with interruptible():  # SIGTERM, or SIGINT even where it was ignored: partial results, exit 130
                collector = inprocess.run(s, d, rec, progress=bar, run_id=run_id)
            extra.update(collector.totals(control_sent=0, clock=args.clock))
        else:
            launcher = Launcher(s, d, rec, out=out, agents_per_process=args.agents_per_process, listen=args.listen,
                                clock=args.clock, zenoh_file=args.zenoh_config, watchdog_s=args.watchdog, progress=bar,
                                run_id=run_id, remote_agents=args.remote_ids,
                                remote_roles=frozenset(r for r in ("plant", "netem") if getattr(args, f"remote_{r}")),
                                join_timeout_s=args.join_timeout, data_path=args.data_path)
            extra.update(launcher.run())
    except (KeyboardInterrupt, Interrupted) as exc:
        name = exc.args[0] if isinstance(exc, Interrupted) else "SIGINT"
        complete, error, status = False, f"interrupted ({name}) at sample {rec.samples_done}", EXIT_INTERRUPTED
    except RunError as exc:
        complete, error, status = False, str(exc), EXIT_FAILED
        if isinstance(exc, Diverged):  # both engines end at the same sample; processes may have run ahead of it
            rec.events = [e for e in rec.events if e[0] < rec.samples_done]
    finally:
        bar.close()
    if launcher is not None:
        extra.update(launcher.accounting())
    extra["wall_time_s"] = round(time.monotonic() - started, 3)
    results = build_results(s, d, rec, engine=args.engine, complete=complete, error=error, extra=extra)
    write_run(out, results, rec)
    write_recording(out / "run.rrd", s, rec, results, run_id)
    return results, status

