"""Where a study's runs execute: a local process pool (the default) or an existing Dask cluster.

`etswarm sweep`, `etswarm tune`, `etswarm regress` and the bench scripts hand their runs to an Executor:

    --executor local            a process pool on this machine, --jobs N processes
    --executor dask://HOST:PORT  the Dask scheduler there (`dask scheduler`, dask-jobqueue, ...); its workers
                                 need only etswarm installed (`pip install 'etswarm[cluster]'`)
    --executor dask+tls://HOST:PORT  the same over TLS, with Dask's own security settings (docs/studies.md)

A run travels as a RunTask: the scenario's tables, the user's model modules from the scenario's folder
(so that a worker on another machine imports the same code) and the client's etswarm version (a worker
with another version refuses it, naming both). It comes back as a RunDone: results.json and the run's
files, which the client writes. Dask re-runs a task whose worker died elsewhere (its own retries);
the client writes a point once, when its result arrives, so no point is counted twice.
"""
from __future__ import annotations

import hashlib
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TypeVar

from etswarm.contracts.errors import EXIT_INTERRUPTED, EtswarmError, Problem, ScenarioError
from etswarm.orchestrator.signals import Interrupted, deferred

MODULE_BYTES = 4 * 1024 * 1024  # the scenario folder's Python files that travel with a task, at most
POLL_S = 0.2  # how soon a study's wait for its runs sees a signal
CLOSE_S = 60.0  # how long an interrupted study waits for its runs in flight to stop before it kills their processes
OUTPUTS = ("results.json", "trace.csv", "trace.npz", "events.csv", "run.rrd")
T = TypeVar("T")  # what a study maps over (a task)
R = TypeVar("R")  # what each item gives


def etswarm_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("etswarm")
    except PackageNotFoundError:
        return "unknown"


class VersionMismatch(EtswarmError):
    """A worker whose etswarm is not the client's."""


class ClusterLost(EtswarmError):
    """The cluster went away during a study: what finished is kept, the rest runs on the next start."""


class RunInterrupted(EtswarmError):
    """A run stopped by a signal on its worker: its partial results are no point of the study."""

    exit_code = EXIT_INTERRUPTED


@dataclass(frozen=True)
class RunTask:
    """One run of a study, with all it needs on a worker that has only etswarm installed."""

    key: str  # the point's name (its folder)
    raw: dict[str, Any]  # the scenario's tables, as parse() takes them
    source: str
    modules: dict[str, str] = field(default_factory=dict)  # relative path -> text: the scenario folder's Python files
    version: str = ""  # the client's etswarm version
    engine: str = "inprocess"
    options: dict[str, Any] = field(default_factory=dict)  # further run options (clock, agents_per_process)
    recording: bool = True  # return run.rrd too (a sweep keeps every run's files)
    spool: str | None = None  # a folder of the client's that this worker shares (the local pool): the files stay there


@dataclass(frozen=True)
class RunDone:
    key: str
    results: dict[str, Any]  # results.json
    files: dict[str, bytes]  # the run's files by name (results.json among them), when they travel back
    folder: str | None = None  # where they are instead (a task with a spool)


def folder_modules(base_dir: str | None) -> dict[str, str]:
    """The Python files of a scenario's folder (top level and packages one level down): the user's model
    and plug-ins that `model = "mod:Attr"` imports from there. Refused above MODULE_BYTES in total."""
    if not base_dir or not Path(base_dir).is_dir():
        return {}
    root = Path(base_dir)
    paths = [*root.glob("*.py"), *(p for p in root.glob("*/*.py") if (p.parent / "__init__.py").is_file())]
    out, size = {}, 0
    for path in sorted(paths):
        text = path.read_text(encoding="utf-8")
        size += len(text)
        if size > MODULE_BYTES:
            raise ScenarioError([Problem("FILE", str(root), f"a scenario folder whose Python files travel with each task (at most "
                                                            f"{MODULE_BYTES // 1024 // 1024} MB; these pass it: install your model "
                                                            "as a package on the workers instead)")])
        out[path.relative_to(root).as_posix()] = text
    return out


def _materialised(modules: dict[str, str]) -> str | None:
    """The shipped modules as a folder on this worker (made once per content), and that folder; a module
    of the same name imported before from elsewhere is forgotten, so that this study's code is used."""
    if not modules:
        return None
    digest = hashlib.blake2b(repr(sorted(modules.items())).encode(), digest_size=12).hexdigest()
    folder = Path(tempfile.gettempdir()) / f"etswarm-study-{os.getuid()}-{digest}"
    if not folder.is_dir():
        tmp = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=folder.parent))
        for rel, text in modules.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_text(text, encoding="utf-8")
        try:
            tmp.rename(folder)
        except OSError:  # another task on this machine made it first
            shutil.rmtree(tmp, ignore_errors=True)
    for rel in modules:
        name = rel[:-3].replace("/", ".").removesuffix(".__init__")
        loaded = sys.modules.get(name)
        if loaded is not None and not str(getattr(loaded, "__file__", "") or "").startswith(str(folder)):
            del sys.modules[name]
    return str(folder)


def run_task(task: RunTask) -> RunDone:
    """Run one task here (on a worker, or in the local pool): the same execute() as `etswarm run`."""
    global _RUN_ACTIVE
    if _POOL_STOPPING:  # a local pool's process told to stop between two runs: the next one does not start
        raise RunInterrupted("the study was interrupted before this run started")
    _RUN_ACTIVE = True
    try:
        return _run_task(task)
    except Interrupted as exc:  # in a pool process, SIGINT before the run's own handler was in place (its design)
        if not _IN_POOL:
            raise
        raise RunInterrupted(f"the run was interrupted on its worker ({exc} before it started)") from None
    finally:
        _RUN_ACTIVE = False


def _run_task(task: RunTask) -> RunDone:
    mine = etswarm_version()
    if task.version and task.version != mine:
        raise VersionMismatch(f"this worker has etswarm {mine}, the client {task.version}: install the same version on both")
    from etswarm.contracts.scenario import parse
    from etswarm.orchestrator.engines.execute import execute, run_options

    base_dir = _materialised(task.modules)
    s = parse(task.raw, task.source, base_dir=base_dir)
    if task.spool is not None:  # the client reads this folder: the files stay where the run wrote them
        Path(task.spool).mkdir(parents=True, exist_ok=True)
        folder = tempfile.mkdtemp(prefix=f"{task.key}.", dir=task.spool)
        results, status = execute(run_options(engine=task.engine, quiet=True, **task.options), s, Path(folder))
        if status == EXIT_INTERRUPTED:
            shutil.rmtree(folder, ignore_errors=True)
            _stop_pool_process()
            raise RunInterrupted(f"the run was interrupted on its worker ({results.error})")
        if not task.recording:
            (Path(folder) / "run.rrd").unlink(missing_ok=True)
        return RunDone(task.key, results.to_json(), {}, folder)
    with tempfile.TemporaryDirectory(prefix="etswarm-run-") as tmp:
        results, status = execute(run_options(engine=task.engine, quiet=True, **task.options), s, Path(tmp))
        if status == EXIT_INTERRUPTED:
            _stop_pool_process()
            raise RunInterrupted(f"the run was interrupted on its worker ({results.error})")
        files = {name: (Path(tmp) / name).read_bytes() for name in OUTPUTS
                 if (Path(tmp) / name).is_file() and (task.recording or name != "run.rrd")}
    return RunDone(task.key, results.to_json(), files)


class Executor(Protocol):
    name: str
    dashboard: str | None  # where the cluster's dashboard is served, when it is
    shares_files: bool  # its workers see this machine's files (the local pool): runs leave their files in a spool

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T], keys: Iterable[str]) -> Iterator[tuple[str, R | None, BaseException | None]]:
        """fn(item) for every item, as they finish: (its key, its value or None, the exception it raised or None)."""
        ...

    def running(self) -> int:
        """Items started and not finished."""
        ...

    def close(self) -> None: ...


class LocalExecutor:
    """A process pool on this machine; with one job, the runs execute in this process, one after the other."""

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, jobs)
        self.name = f"local pool of {self.jobs} process{'es' if self.jobs > 1 else ''}"
        self.dashboard: str | None = None
        self.shares_files = True
        self._pool: ProcessPoolExecutor | None = None
        self._pending: set[Future[Any]] = set()  # (of the map running now, whatever its values)
        self._inline = 0

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T], keys: Iterable[str]) -> Iterator[tuple[str, R | None, BaseException | None]]:
        if self.jobs == 1:  # one at a time: here, in this process (no pool to start, nothing pickled)
            for key, item in zip(keys, items, strict=True):
                self._inline = 1
                try:
                    value = fn(item)
                except Exception as raised:
                    self._inline = 0
                    yield key, None, raised
                    continue
                self._inline = 0
                yield key, value, None
            return
        if self._pool is None:
            # spawned, not forked: a process that has opened a Zenoh session (its runtime's threads) cannot fork
            # a child that opens another (it hangs in zenoh.open); a pool started after one would inherit that
            self._pool = ProcessPoolExecutor(max_workers=self.jobs, initializer=_stop_on_interrupt, mp_context=multiprocessing.get_context("spawn"))
        key_of: dict[Future[R], str] = {}
        with deferred() as held:
            for key, item in zip(keys, items, strict=True):
                fut = self._pool.submit(fn, item)
                key_of[fut] = key
            self._pending = set(key_of)
        held.deliver()
        while self._pending:
            with deferred() as held:  # the pool's locks are taken in Python loops: no signal may raise in them
                done: set[Future[R]] = set()
                while not done and held.signum is None:
                    done, self._pending = wait(self._pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                finished = []
                for fut in sorted(done, key=lambda f: key_of[f]):
                    failure = fut.exception()
                    finished.append((key_of[fut], None if failure is not None else fut.result(), failure))
            yield from finished  # what finished is the caller's before a signal that came with it ends the study
            held.deliver()

    def running(self) -> int:
        return self._inline if self.jobs == 1 else min(self.jobs, len(self._pending))

    def close(self) -> None:
        """The pool ends with the study: runs not started are cancelled, runs in flight (an interrupted
        study) are stopped with their processes: SIGINT ends a run at its next sample (RunInterrupted) and
        keeps a process between two runs from starting the next; a run not stopped within CLOSE_S, or a
        second signal to the study, kills the pool's processes."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        with deferred() as held:  # a signal now hurries the end (below); it does not raise inside the pool's locks
            in_flight = [fut for fut in self._pending if not fut.cancel()]
            processes = list(pool._processes)  # the pool's own processes (ProcessPoolExecutor keeps them by pid)
            if in_flight:
                _signal_all(processes, signal.SIGINT)
                deadline = time.monotonic() + CLOSE_S
                while held.signum is None and time.monotonic() < deadline and not all(f.done() for f in in_flight):
                    wait(in_flight, timeout=POLL_S)
                if not all(f.done() for f in in_flight):  # the pool sees its processes die and fails what they held
                    _signal_all(processes, signal.SIGKILL)
            pool.shutdown(wait=True, cancel_futures=True)
            self._pending = set()
        if not in_flight:  # a signal during a study's ordinary end still ends the command
            held.deliver()


_IN_POOL = False  # this process is one of a local pool's
_POOL_STOPPING = False  # the study's close told this pool process to stop: it starts no further run
_RUN_ACTIVE = False  # run_task is running here


def _stop_on_interrupt() -> None:
    """A pool process: Ctrl-C is the study's to handle. SIGINT (the study's close sends it) during a run ends
    the run (it installs its own handler: RunInterrupted, no point); between runs it stops the next run from
    starting. Either way the process starts no run after it: the pool has queued one more than it runs,
    and an ignored signal would let a process start that one and finish it."""
    global _IN_POOL
    _IN_POOL = True

    def stop(signum: int, _frame: Any) -> None:
        _stop_pool_process()
        if _RUN_ACTIVE:  # in run_task, before the run's own handler: our code, not the pool's locks
            raise Interrupted(signum)

    signal.signal(signal.SIGINT, stop)


def _stop_pool_process() -> None:
    global _POOL_STOPPING
    _POOL_STOPPING = _POOL_STOPPING or _IN_POOL


def _signal_all(pids: Iterable[int], signum: int) -> None:
    for pid in pids:
        try:
            os.kill(pid, signum)
        except ProcessLookupError:
            pass


class DaskExecutor:
    """An existing Dask scheduler (`distributed.Client`). A task whose worker dies is rescheduled on another
    by Dask itself (up to its `distributed.scheduler.allowed-failures`); a task that raises is not retried:
    a run is deterministic, so it would raise again."""

    def __init__(self, address: str, *, timeout_s: float = 60.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ScenarioError([Problem("--executor", address, "the cluster extra: pip install 'etswarm[cluster]' (Dask's "
                                                               "'distributed' package is not installed)")]) from None
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ScenarioError([Problem("--executor", address, f"a Dask scheduler that answers ({type(exc).__name__}: {exc})")]) from None
        self.address = address
        self.shares_files = False
        self._futures: list[Any] = []
        workers = self.client.run(etswarm_version)
        mine = etswarm_version()
        other = {w: v for w, v in workers.items() if v != mine}
        if other:
            self.client.close()
            raise ScenarioError([Problem("--executor", address, f"workers with this client's etswarm {mine}; "
                                                               + ", ".join(f"{w} has {v}" for w, v in sorted(other.items())))])
        self.workers = len(workers)
        self.threads = sum(int(w.get("nthreads", 1)) for w in self.client.scheduler_info().get("workers", {}).values()) or self.workers
        self.name = f"Dask scheduler {address} ({self.workers} worker{'s' if self.workers != 1 else ''})"
        self.dashboard: str | None = self._dashboard()

    def map_unordered(self, fn: Callable[[T], R], items: Iterable[T], keys: Iterable[str]) -> Iterator[tuple[str, R | None, BaseException | None]]:
        from distributed import as_completed

        key_of = {}
        futures = []
        for key, item in zip(keys, items, strict=True):
            fut = self.client.submit(fn, item, pure=False, key=f"etswarm-{key}-{os.urandom(4).hex()}")
            key_of[fut.key] = key
            futures.append(fut)
        self._futures = futures
        finished = as_completed(futures, loop=self.client.loop)
        while True:
            with deferred() as held:  # the client's locks and its event loop's: no signal may raise in them
                batch: list[Any] = []
                while not batch and held.signum is None and not finished.is_empty():
                    batch = finished.next_batch(block=False)
                    if not batch:
                        time.sleep(POLL_S)
                outcomes = [(fut, *self._outcome(fut)) for fut in batch]
            for fut, value, failure in outcomes:
                yield key_of[fut.key], value, failure
                fut.release()
            held.deliver()
            if not batch and finished.is_empty():
                break
        self._futures = []

    def _outcome(self, fut: Any) -> tuple[Any, BaseException | None]:
        """A finished future's value or failure; ClusterLost when the scheduler went."""
        try:
            failure = fut.exception()
            value = None if failure is not None else fut.result()
        except CancelledError as exc:  # the scheduler is gone: every future of the study is cancelled
            raise ClusterLost(f"lost the Dask scheduler {self.address} ({str(exc).splitlines()[0]})") from None
        except (OSError, TimeoutError) as exc:  # it went while the result was on its way (CommClosedError is an OSError)
            raise ClusterLost(f"lost the Dask scheduler {self.address} ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
        if isinstance(failure, CancelledError):
            raise ClusterLost(f"lost the Dask scheduler {self.address} ({str(failure).splitlines()[0]})")
        return value, failure

    def _dashboard(self) -> str | None:
        """The scheduler's dashboard, when it serves one: the port it reports, on the scheduler's host, asked once."""
        import urllib.request
        from urllib.parse import urlsplit

        port = self.client.scheduler_info().get("services", {}).get("dashboard")
        host = urlsplit(self.address).hostname
        if not isinstance(port, int) or not isinstance(host, str) or not host:
            return None
        link = f"http://{host}:{port}/status"
        try:
            with urllib.request.urlopen(link, timeout=5) as answer:  # noqa: S310 (the scheduler's own address)
                return link if answer.status == 200 else None
        except OSError:
            return None

    def running(self) -> int:
        """Tasks of the study not finished, up to the threads of the cluster (known at connect: no round
        trip to a scheduler that may be gone)."""
        left = sum(1 for f in self._futures if not f.done())
        return min(left, self.threads)

    def close(self) -> None:
        with deferred() as held:
            for fut in self._futures:
                fut.cancel()
            self.client.close()
        held.deliver()


def ordered_map(executor: Executor, fn: Callable[[T], R], items: list[T]) -> list[R]:
    """fn over items on the executor, the values in the items' order (the bench scripts' pools); the first
    failure raises once the executor is closed."""
    values: dict[int, R] = {}
    try:
        for key, value, failure in executor.map_unordered(fn, items, [f"{k:06d}" for k in range(len(items))]):
            if failure is not None:
                raise failure
            values[int(key)] = value  # type: ignore[assignment]  # (None only with a failure, raised above)
    finally:
        executor.close()
    return [values[k] for k in range(len(items))]


def executor_named(spec: str, jobs: int) -> Executor:
    """The executor `--executor` names: "local", "dask://HOST:PORT" or "dask+tls://HOST:PORT"."""
    if spec == "local":
        return LocalExecutor(jobs)
    for prefix, scheme in (("dask://", "tcp://"), ("dask+tls://", "tls://")):
        if spec.startswith(prefix) and spec[len(prefix):]:
            return DaskExecutor(scheme + spec[len(prefix):])
    raise ScenarioError([Problem("--executor", spec, "local, dask://HOST:PORT (a Dask scheduler) or dask+tls://HOST:PORT")])
