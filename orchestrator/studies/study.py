"""A study: many runs, each written as it completes, resumable, with progress for the whole of it.

Every point has a folder under the study's output folder. When its run comes back, its files are
written (results.json, the trace, events.csv, run.rrd) and then `point.json`, which marks it done and
holds the fingerprint of what was run (the scenario's tables, the engine and the options). Started
again with the same command, a study skips the points whose point.json has the same fingerprint and
runs only the others: an interrupted study (Ctrl-C, a killed worker, a lost scheduler) loses nothing
that finished. A point whose run raised is reported with its error and left to be run next time; the
others go on.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from etswarm.orchestrator.outputs.progress import LINE_EVERY_S
from etswarm.orchestrator.outputs.record import write_atomic
from etswarm.orchestrator.signals import Interrupted, interruptible
from etswarm.orchestrator.studies.executor import ClusterLost, Executor, RunDone, RunInterrupted, RunTask, run_task

POINT = "point.json"
SPOOL = ".spool"  # where the local pool's runs write their files before they are moved into their point's folder


def fingerprint(task: RunTask) -> str:
    text = json.dumps({"raw": task.raw, "engine": task.engine, "options": task.options, "modules": task.modules},
                      sort_keys=True, default=repr)
    return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


@dataclass
class StudyOutcome:
    done: dict[str, dict[str, Any]] = field(default_factory=dict)  # key -> results.json of every finished point
    failed: dict[str, str] = field(default_factory=dict)  # key -> the error of its run
    resumed: int = 0  # points found done from a previous start
    interrupted: bool = False
    lost: str | None = None  # why the study stopped before its end (the cluster went away)

    @property
    def complete(self) -> bool:
        return not self.failed and not self.interrupted and self.lost is None


class StudyProgress:
    """done / running / failed / left, rate and ETA: a line kept up to date on a terminal, else one line
    every LINE_EVERY_S seconds."""

    def __init__(self, label: str, total: int, resumed: int, stream: TextIO | None = None) -> None:
        self.label, self.total, self.resumed = label, total, resumed
        self.stream = stream or sys.stderr
        self.terminal = self.stream.isatty()
        self.start = time.monotonic()
        self._line_at = self.start
        self.done = self.failed = 0

    def show(self, running: int, final: bool = False) -> None:
        now = time.monotonic()
        if not final and not self.terminal and now - self._line_at < LINE_EVERY_S:
            return
        self._line_at = now
        finished = self.done + self.failed
        left = self.total - self.resumed - finished
        rate = finished / max(now - self.start, 1e-9)
        eta = f"ETA {left / rate:.0f} s" if rate > 0 and left else "ETA -"
        line = (f"{self.label}: {self.resumed + self.done}/{self.total} done, {running} running, {self.failed} failed, {left} left; "
                f"{rate * 60:.1f} runs/min, {eta}")
        if self.terminal:
            self.stream.write("\r" + line + " " * 4 + ("\n" if final else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def run_study(tasks: Sequence[RunTask], out: Path, executor: Executor, label: str, *, stream: TextIO | None = None,
              on_done: Callable[[str, dict[str, Any]], None] | None = None) -> StudyOutcome:
    """Run every task not done already (out/<key>/point.json with its fingerprint), writing each as it
    finishes; `on_done(key, results)` after each (the sweep rewrites its table there)."""
    result = StudyOutcome()
    todo = []
    for task in tasks:
        prints = fingerprint(task)
        stored = _stored(out / task.key, prints)
        if stored is not None:
            result.done[task.key] = stored
            result.resumed += 1
        else:
            todo.append((task, prints))
    progress = StudyProgress(label, len(tasks), result.resumed, stream)
    err = stream or sys.stderr
    if result.resumed:
        print(f"{label}: {result.resumed} of {len(tasks)} points done before (in {out}); running the other {len(todo)}", file=err, flush=True)
    print(f"{label}: {len(todo)} run{'s' if len(todo) != 1 else ''} on {executor.name}", file=err, flush=True)
    if executor.dashboard:
        print(f"{label}: Dask dashboard {executor.dashboard}", file=err, flush=True)
    prints_of = {task.key: prints for task, prints in todo}
    try:
        with interruptible():
            _collect(executor, todo, prints_of, out, label, result, progress, err, on_done)
    except (KeyboardInterrupt, Interrupted):
        result.interrupted = True
        print(f"\n{label}: interrupted: {len(result.done)} of {len(tasks)} points done and kept in {out}; the same command "
              "runs the rest", file=err, flush=True)
    except ClusterLost as exc:
        result.lost = str(exc)
        print(f"\n{label}: {exc}: {len(result.done)} of {len(tasks)} points done and kept in {out}; the same command runs the "
              "rest", file=err, flush=True)
    finally:
        try:
            executor.close()
        finally:
            shutil.rmtree(out / SPOOL, ignore_errors=True)  # runs cut short leave their folders there
    if not result.interrupted and result.lost is None:
        progress.show(0, final=True)
    return result


def _collect(executor: Executor, todo: list[tuple[RunTask, str]], prints_of: dict[str, str], out: Path, label: str,
             result: StudyOutcome, progress: StudyProgress, err: TextIO, on_done: Callable[[str, dict[str, Any]], None] | None) -> None:
    """Each run as it comes back: written, or its failure noted (an interrupted run is neither: it runs next time)."""
    spool = str(out / SPOOL) if executor.shares_files else None
    tasks = [replace(t, spool=spool) for t, _ in todo]
    for key, value, exc in executor.map_unordered(run_task, tasks, [t.key for t in tasks]):
        if isinstance(exc, RunInterrupted):
            raise Interrupted(signal.SIGINT)
        if exc is not None:
            result.failed[key] = f"{type(exc).__name__}: {exc}"
            progress.failed += 1
            print(f"{chr(10) if progress.terminal else ''}{label}: point {key} failed: {result.failed[key]}", file=err, flush=True)
        else:
            assert isinstance(value, RunDone)
            _write(out / key, value, prints_of[key])
            result.done[key] = value.results
            progress.done += 1
            if on_done is not None:
                on_done(key, value.results)
        progress.show(executor.running())


def run_one(task: RunTask, executor: Executor, folder: Path) -> RunDone:
    """One task on the executor, its files written to `folder` (raises what the run raised)."""
    if executor.shares_files:
        task = replace(task, spool=str(folder / SPOOL))
    for _key, value, exc in executor.map_unordered(run_task, [task], [task.key]):
        if exc is not None:
            raise exc
        assert isinstance(value, RunDone)
        write_files(folder, value)
        return value
    raise RuntimeError(f"the executor returned nothing for {task.key}")


def write_files(folder: Path, done: RunDone) -> list[str]:
    """The run's files into `folder` (moved from the spool, or written from what came back); their names."""
    folder.mkdir(parents=True, exist_ok=True)
    if done.folder is not None:
        names = sorted(p.name for p in Path(done.folder).iterdir() if p.is_file())
        for name in names:
            os.replace(Path(done.folder) / name, folder / name)
        shutil.rmtree(done.folder, ignore_errors=True)
        return names
    for name, data in done.files.items():
        tmp = folder / f".{name}.part"
        tmp.write_bytes(data)
        tmp.replace(folder / name)
    return sorted(done.files)


def _write(folder: Path, done: RunDone, prints: str) -> None:
    """The run's files, then point.json: a point is done only once all its files are there."""
    folder.mkdir(parents=True, exist_ok=True)
    for stale in (POINT, "trace.csv", "trace.npz"):  # a previous start's, of another setting
        (folder / stale).unlink(missing_ok=True)
    names = write_files(folder, done)
    write_atomic(folder / POINT, json.dumps({"fingerprint": prints, "files": names}, indent=1) + "\n")


def _stored(folder: Path, prints: str) -> dict[str, Any] | None:
    """results.json of a point done before with this fingerprint (None: run it)."""
    try:
        point = json.loads((folder / POINT).read_text(encoding="utf-8"))
        if point.get("fingerprint") != prints or not all((folder / name).is_file() for name in point.get("files", [])):
            return None
        results: dict[str, Any] = json.loads((folder / "results.json").read_text(encoding="utf-8"))
        return results
    except (OSError, ValueError, AttributeError):
        return None
