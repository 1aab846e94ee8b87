"""The one way a scenario is run: `execute(opts, s, out)`, which `etswarm run` and every study (sweep,
tune, regress, check_model, the continuous-time comparison, the bench scripts) call: the chosen engine
and clock, the record, results.json, the trace, events.csv and run.rrd written to `out`, and the exit
status. A signal ends it with the results so far (exit 130), a failed run with what it had (exit 1)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from etswarm.contracts.capabilities import SwitchesThreshold
from etswarm.contracts.errors import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, Problem, RunError, ScenarioError
from etswarm.contracts.keys import new_run_id
from etswarm.contracts.model import event_clock_problem
from etswarm.contracts.scenario import Scenario, load
from etswarm.orchestrator.engines.run_options import RunOptions
from etswarm.orchestrator.outputs.progress import ProgressBar
from etswarm.orchestrator.outputs.results import Results
from etswarm.orchestrator.signals import Interrupted, interruptible

# the engines, Zenoh, Rerun and SciPy are imported by the functions that use them: `etswarm --help`
# and `etswarm validate` start without them


def run_options(**overrides: Any) -> RunOptions:
    """The options of `etswarm run` with their defaults and `overrides`, checked."""
    try:
        return RunOptions(**overrides).check()
    except TypeError as exc:
        raise TypeError(f"run_options: {exc}") from None


def prepare(file: str, opts: RunOptions) -> Scenario:
    s = load(file, allow_long=opts.allow_long)
    if opts.threshold is not None:
        if not isinstance(s.model, SwitchesThreshold):
            raise ScenarioError([Problem("--threshold", opts.threshold, f"a model with a threshold to switch; {s.model.name} has none")])
        s = s.model.with_threshold(s, opts.threshold)
    return s


def _output_folder(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = "it is a file" if out.is_file() else f"{exc.strerror}: {exc.filename}"
        raise ScenarioError([Problem("--out", str(out), f"a folder for the run's files ({why})")]) from exc


def execute(opts: RunOptions, s: Scenario, out: Path, listener: Any = None) -> tuple[Results, int]:
    """Run a valid scenario as `opts` say; write results, trace, events and run.rrd to `out`."""
    import numpy as np

    with np.errstate(over="ignore", invalid="ignore"):  # a diverging run ends with Diverged, not with warnings
        return _execute(opts, s, out, listener)


def _execute(opts: RunOptions, s: Scenario, out: Path, listener: Any) -> tuple[Results, int]:
    clock = s.netem.clock_problems(opts.clock)
    if clock:
        raise ScenarioError(clock)
    if opts.clock == "event" and (why := event_clock_problem(s)) is not None:
        raise ScenarioError([Problem("--clock", "event", f"a scenario the event clock runs exactly: {why}")])
    d = s.model.design(s)
    with interruptible():  # SIGTERM, or SIGINT even where it was ignored: partial results, exit 130
        return _run(opts, s, d, out, listener)


def _run(opts: RunOptions, s: Scenario, d: Any, out: Path, listener: Any) -> tuple[Results, int]:
    from etswarm.orchestrator.cluster.secret import Secret
    from etswarm.orchestrator.engines import inprocess
    from etswarm.orchestrator.engines.collector import Collector
    from etswarm.orchestrator.engines.launcher import Launcher
    from etswarm.orchestrator.outputs.record import Diverged, Recorder, build_results, write_run
    from etswarm.orchestrator.outputs.rrd import write_recording

    rec = Recorder(s, listener=listener)
    bar = ProgressBar(s.n_samples, s.name, enabled=None if not (opts.quiet or opts.json) else False)
    started = time.monotonic()
    complete, error, status = True, None, EXIT_OK
    run_id = opts.run_id or new_run_id()
    counted: dict[str, Any] = {}
    engine: Launcher | Collector | None = None
    try:  # a signal at any point from here on ends the run with the results so far
        _output_folder(out)  # before anything runs: a run's results must have somewhere to go
        if opts.engine == "inprocess":
            engine = Collector(s, rec, bar)
            inprocess.run(s, d, engine, run_id=run_id, clock=opts.clock)
        else:
            secret = Secret.load(opts.secret) if opts.secret is not None and opts.daemons is not None else None
            engine = Launcher(s, d, rec, opts, out=out, run_id=run_id, progress=bar, secret=secret)
            counted.update(engine.run())
    except (KeyboardInterrupt, Interrupted) as exc:
        name = exc.args[0] if isinstance(exc, Interrupted) else "SIGINT"
        complete, error, status = False, f"interrupted ({name}) at sample {rec.samples_done}", EXIT_INTERRUPTED
    except RunError as exc:
        complete, error, status = False, str(exc), EXIT_FAILED
        if isinstance(exc, Diverged):  # both engines end at the same sample; processes may have run ahead of it
            rec.events = rec.events.before(rec.samples_done)
    finally:
        bar.close()
    if engine is None:
        engine = Collector(s, rec)
    counted.update(engine.accounting() if isinstance(engine, Launcher) else engine.totals(control_sent=0, clock=opts.clock))
    violations = (engine.collector if isinstance(engine, Launcher) else engine).violations
    if violations and complete:  # a process reported what no run of it can: its counts are not results
        more = f" (and {len(violations) - 1} more)" if len(violations) > 1 else ""
        complete, error, status = False, f"a process of the run reported what no run can: {violations[0]}{more}", EXIT_FAILED
    results = build_results(s, d, rec, engine=opts.engine, clock=opts.clock, run_id=run_id, complete=complete, error=error,
                            wall_time_s=round(time.monotonic() - started, 3), **counted)
    write_run(out, results, rec, opts.trace)
    write_recording(out / "run.rrd", s, rec, results, run_id)
    return results, status
