"""etswarm run FILE: validate, run on the chosen engine, write results, print the summary."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from etswarm.contracts.errors import EXIT_INTERRUPTED, Problem, ScenarioError
from etswarm.contracts.keys import new_run_id
from etswarm.contracts.scenario import MAX_SAMPLES, Scenario, warnings_of
from etswarm.orchestrator.engines.execute import execute, prepare
from etswarm.orchestrator.engines.remote import DATA_PATHS, hub_only_because
from etswarm.orchestrator.engines.run_options import CLOCKS, DEFAULTS, ENGINES, RunOptions
from etswarm.runtime.zenoh_setup import LEASE_S, NETWORK_LEASE_S

# the engines, Zenoh, Rerun and SciPy are imported by the functions that use them: `etswarm --help`
# and `etswarm validate` start without them


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("run", help="run a scenario and write DIR/results.json, trace.csv, events.csv",
                       description="Validate a scenario, run it, write results atomically and print a per-agent summary.")
    p.add_argument("file", metavar="FILE", help="scenario TOML file")
    p.add_argument("--engine", choices=ENGINES, default=DEFAULTS.engine,
                   help="distributed (default): one OS process per role over Zenoh; inprocess: one process, the reference loop")
    p.add_argument("--clock", choices=CLOCKS, default=DEFAULTS.clock,
                   help="virtual (lock-step, deterministic), event (the virtual clock's samples, bit for bit, with messages only "
                        "where something happens: docs/distributed.md) or wall (paced at 1/dt in real time, no barrier; in-process too)")
    p.add_argument("--agents-per-process", type=int, default=DEFAULTS.agents_per_process, metavar="K",
                   help="distributed engine: host K agents per OS process (each keeps its own keys)")
    p.add_argument("--listen", metavar="ENDPOINT", default=None,
                   help="distributed engine: the hub's Zenoh endpoint (default tcp/127.0.0.1:<free port>)")
    p.add_argument("--data-path", choices=DATA_PATHS, default=DEFAULTS.data_path,
                   help="distributed engine: direct (plant and netem listen on loopback, one link per message), hub "
                        "(everything through the hub), auto (default): direct unless processes join remotely or --zenoh-config is given")
    p.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="distributed engine: a Zenoh JSON config merged into every session (TLS, authentication)")
    p.add_argument("--remote", default=None, metavar="IDS",
                   help="distributed engine: comma-separated follower ids that join from elsewhere (etswarm agent --id I)")
    p.add_argument("--remote-plant", action="store_true", help="the plant joins from elsewhere (etswarm plant ...)")
    p.add_argument("--remote-netem", action="store_true", help="the network emulation joins from elsewhere (etswarm netem ...)")
    p.add_argument("--daemons", default=None, metavar="NAMES",
                   help="distributed engine: run the agents on these daemons (etswarm daemon), comma-separated, or 'all'; "
                        "with --listen (where they connect) and --secret; [placement] in the scenario says who goes where")
    p.add_argument("--secret", default=None, metavar="FILE", help="with --daemons: the lab's secret file, the daemons' --secret")
    p.add_argument("--join-timeout", type=float, default=DEFAULTS.join_timeout, metavar="SECONDS",
                   help="how long to wait for remote processes or daemons to join (default 120)")
    p.add_argument("--lease", type=float, default=None, metavar="SECONDS",
                   help="distributed engine: the Zenoh lease of every session, how long a silent link lives: a hung process is "
                        f"seen gone after it (default {LEASE_S:g}; {NETWORK_LEASE_S:g} with --daemons, where machines starting many "
                        "processes starve keep-alives)")
    p.add_argument("--run-id", default=None, metavar="ID",
                   help="distributed engine: the run id that namespaces every key (default: random)")
    p.add_argument("--watchdog", type=float, default=DEFAULTS.watchdog, metavar="SECONDS",
                   help="distributed engine: fail when no sample completes for this long")
    p.add_argument("--out", metavar="DIR", type=Path, default=None, help="output folder (default runs/<scenario name>)")
    p.add_argument("--threshold", default=None, metavar="MODE",
                   help="override the model's threshold mode (the linear model: 'given' c_i or 'certified' c_i from sigma_i (4-20))")
    p.add_argument("--view", action="store_true",
                   help="serve Rerun's web viewer on 127.0.0.1, fed live during the run, and keep it up until Ctrl-C")
    p.add_argument("--trace", choices=("auto", "csv", "npz"), default=DEFAULTS.trace,
                   help="the trace's file: trace.csv, trace.npz (columnar, numpy.load reads it), or auto: trace.npz above "
                        "250,000 values, samples x columns (default auto; etswarm export DIR writes the CSV of an npz)")
    p.add_argument("--json", action="store_true", help="print results.json to stdout instead of the summary")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--time", choices=("sampled", "continuous"), default="sampled",
                   help="continuous: the dissertation's continuous-time scheme with exact event instants (root finding), "
                        "beside the sampled run; writes DIR/continuous.json (chapters 4 and 5, estimate trigger, no [netem])")
    p.add_argument("--grid", type=float, default=1e-4, metavar="SECONDS",
                   help="--time continuous: the step of the grid that brackets every event before brentq refines it (default 1e-4)")
    p.add_argument("--allow-long", action="store_true",
                   help=f"run more than {MAX_SAMPLES:,} samples (refused otherwise, with the expected time)")
    p.set_defaults(func=run)


def remote_problems(opts: RunOptions, s: Scenario) -> None:
    unknown = sorted(opts.remote_ids - set(s.followers))
    if unknown:
        raise ScenarioError([Problem("--remote", opts.remote, f"follower ids of {s.name} ({', '.join(map(str, s.followers))}); "
                                                              f"{', '.join(map(str, unknown))} are not")])
    if opts.has_remote and opts.engine != "distributed":
        raise ScenarioError([Problem("--remote", opts.remote, "remote processes with --engine distributed")])
    why = hub_only_because(opts.has_remote, opts.zenoh_config)
    if opts.data_path == "direct" and why:
        raise ScenarioError([Problem("--data-path", "direct", f"'hub' or 'auto' with {why}")])


def run(args: argparse.Namespace) -> int:
    from etswarm.orchestrator.outputs.live_view import LiveView
    from etswarm.orchestrator.outputs.record import finite
    from etswarm.orchestrator.outputs.summary import summary

    opts = RunOptions.from_args(args).check()
    s = prepare(args.file, opts)
    if getattr(args, "time", "sampled") == "continuous":
        from etswarm.orchestrator.engines.continuous import main_from_run

        if not args.grid > 0:
            raise ScenarioError([Problem("--grid", args.grid, "a positive number of seconds")])
        return main_from_run(s, args.out or Path("runs") / s.name, args.grid, opts.quiet, opts.json)
    remote_problems(opts, s)
    if not opts.quiet:  # e.g. a rule run outside its theorem's conditions
        for line in warnings_of(s):
            print(f"etswarm: warning: {line}", file=sys.stderr)
    if opts.has_remote and opts.zenoh_config is None:
        print(f"etswarm: warning: remote processes join without authentication: anyone who reaches {opts.listen or 'the hub'} can "
              "read this run, join it and disturb it; give every process a --zenoh-config with TLS or user/password "
              "(docs/multi-machine.md)", file=sys.stderr)
    out: Path = args.out or Path("runs") / s.name
    live = LiveView(s, opts.run_id or new_run_id()) if opts.view else None
    if live is not None:
        opts = opts.replace(run_id=live.stream.get_recording_id())
    try:
        results, status = execute(opts, s, out, listener=live)
    except BaseException:  # refused (exit 2) or crashed: the viewer is ours to stop
        if live is not None:
            live.close()
        raise
    if opts.json:
        print(json.dumps(finite(results.to_json()), indent=2, allow_nan=False))
    elif not opts.quiet:
        print(summary(results))
        print(f"  results in {out}/results.json, recording in {out}/run.rrd")
    if results.error:
        print(f"etswarm: run failed: {results.error}", file=sys.stderr)
    if live is not None and status == EXIT_INTERRUPTED:  # told to stop: stop, viewer included
        live.close()
    elif live is not None:
        live.hold()
    return status
