"""Studies on an executor (orchestrator/studies/executor.py, orchestrator/studies/study.py): a real Dask scheduler and two
worker processes on loopback, started and stopped here, against the local pool, byte for byte."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from etswarm.contracts.errors import ScenarioError
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.studies.executor import RunTask, VersionMismatch, etswarm_version, executor_named, run_task

from tests.helpers import ROOT, SCENARIOS

pytest.importorskip("distributed", reason="the cluster extra: pip install -e '.[cluster]'")

DASK = str(Path(sys.executable).parent / "dask")
DEADLINE_S = 180.0  # generous: a loaded machine starts Python processes slowly


class Cluster:
    """`dask scheduler` and `dask worker` processes on 127.0.0.1, without nannies (a killed worker stays dead)."""

    def __init__(self, tmp: Path, workers: int = 2) -> None:
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        file = tmp / "scheduler.json"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.logs: list[Any] = []
        self.scheduler = self._start([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(file)], "scheduler")
        deadline = time.monotonic() + DEADLINE_S
        while not file.is_file() or not file.read_text().strip():
            assert time.monotonic() < deadline, "the Dask scheduler did not start"
            assert self.scheduler.poll() is None, (tmp / "scheduler.log").read_text()
            time.sleep(0.1)
        self.address = json.loads(file.read_text())["address"]
        self.workers = [self._start([DASK, "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                     "--host", "127.0.0.1", "--name", f"w{k}"], f"worker{k}") for k in range(workers)]
        from distributed import Client

        with Client(self.address, timeout=DEADLINE_S) as client:
            client.wait_for_workers(workers, timeout=DEADLINE_S)

    def _start(self, cmd: list[str], name: str) -> subprocess.Popen[bytes]:
        log = open(self.tmp / f"{name}.log", "wb")  # noqa: SIM115 (kept open for the process's life)
        self.logs.append(log)
        env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=self.tmp, start_new_session=True)
        self.procs.append(proc)
        return proc

    @property
    def spec(self) -> str:
        return "dask://" + self.address.removeprefix("tcp://")

    def close(self) -> None:
        if self.scheduler.poll() is not None:  # workers without their scheduler wait to reconnect: nothing to drain
            for proc in self.workers:
                if proc.poll() is None:
                    proc.kill()
        for group in (self.workers, [self.scheduler]):  # the workers first: a worker whose scheduler went first
            for proc in group:                           # retries it for a minute before it obeys SIGTERM
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            for proc in group:
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:  # teardown only: nothing is asserted on how they end
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=30)
        for log in self.logs:
            log.close()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    c = Cluster(tmp_path_factory.mktemp("dask"))
    yield c
    c.close()


SWEEP = ["--set", "duration=0.5", "--set", "netem.loss=0,0.2,0.4", "--set", "netem.seed=1,2"]


def _sweep(out: Path, *extra: str, scenario: Path = SCENARIOS / "consensus_fixed.toml", sets: list[str] = SWEEP) -> int:
    return main(["sweep", str(scenario), *sets, "--out", str(out), *extra])


def test_a_sweep_on_a_dask_cluster_gives_the_local_pools_table_byte_for_byte(tmp_path: Path, cluster: Cluster,
                                                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert _sweep(tmp_path / "local", "--jobs", "2") == 0
    assert _sweep(tmp_path / "dask", "--executor", cluster.spec) == 0
    assert "on Dask scheduler tcp://127.0.0.1:" in capsys.readouterr().err
    for name in ("sweep.md", "sweep.json"):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes()
    points = sorted(p.name for p in (tmp_path / "local").iterdir() if p.is_dir())
    assert len(points) == 6
    for point in points:
        for name in ("trace.csv", "events.csv"):
            assert (tmp_path / "local" / point / name).read_bytes() == (tmp_path / "dask" / point / name).read_bytes()


def test_an_interrupted_sweep_started_again_runs_only_the_missing_points(tmp_path: Path, cluster: Cluster,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert _sweep(tmp_path / "ref", "--jobs", "1") == 0
    shutil.copytree(tmp_path / "ref", tmp_path / "study")
    points = sorted(p for p in (tmp_path / "study").iterdir() if p.is_dir())
    shutil.rmtree(points[0])  # never finished
    (points[1] / "point.json").unlink()  # its files written, not yet marked done
    (points[2] / "point.json").write_text('{"fingerprint": "of another setting", "files": []}')
    capsys.readouterr()
    assert _sweep(tmp_path / "study", "--executor", cluster.spec) == 0
    assert "3 of 6 points done before" in capsys.readouterr().err
    assert (tmp_path / "study" / "sweep.md").read_bytes() == (tmp_path / "ref" / "sweep.md").read_bytes()
    assert all((p / "point.json").is_file() for p in points)


def test_a_failing_point_is_reported_and_the_others_go_on_with_the_users_model_shipped(tmp_path: Path, cluster: Cluster,
                                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "mine"
    folder.mkdir()
    shutil.copy(ROOT / "examples" / "kuramoto" / "kuramoto.py", folder)
    (folder / "picky.py").write_text(
        "from kuramoto import Kuramoto\n\n\nclass Picky(Kuramoto):\n    def plant(self, s):\n"
        "        if s.params[1] > 3.0:\n            raise RuntimeError(f'coupling {s.params[1]} is more than this model takes')\n"
        "        return super().plant(s)\n")
    text = (ROOT / "examples" / "kuramoto" / "kuramoto.toml").read_text().replace('model = "kuramoto:Kuramoto"', 'model = "picky:Picky"')
    (folder / "picky.toml").write_text(text)
    sets = ["--set", "duration=0.3", "--set", "oscillators.coupling=1.0,5.0,2.0"]
    status = _sweep(tmp_path / "out", "--executor", cluster.spec, scenario=folder / "picky.toml", sets=sets)
    err = capsys.readouterr().err
    assert status == 1
    assert "coupling 5.0 is more than this model takes" in err
    rows = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert [r["complete"] for r in rows] == [True, False, True] and "RuntimeError" in rows[1]["error"]
    assert not (tmp_path / "out" / "duration=0.3-oscillators.coupling=5.0" / "point.json").exists()  # the next start runs it again


def test_a_worker_killed_during_a_sweep_has_its_point_run_elsewhere_once(tmp_path: Path) -> None:
    c = Cluster(tmp_path / "cluster2")
    try:
        sets = ["--set", "duration=2.0", "--set", "netem.seed=1,2,3,4,5,6"]
        cmd = [sys.executable, "-m", "etswarm.orchestrator.cli", "sweep", str(SCENARIOS / "consensus_fixed.toml"), *sets,
               "--out", str(tmp_path / "dask"), "--executor", c.spec]
        with open(tmp_path / "sweep.log", "wb") as log:
            sweep = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
            deadline = time.monotonic() + DEADLINE_S
            while not any((tmp_path / "dask").glob("*/point.json")):  # the first point is done: both workers are busy
                assert time.monotonic() < deadline and sweep.poll() is None, (tmp_path / "sweep.log").read_text()
                time.sleep(0.05)
            c.workers[0].kill()
            assert sweep.wait(timeout=DEADLINE_S * 2) == 0, (tmp_path / "sweep.log").read_text()
    finally:
        c.close()
    assert main(["sweep", str(SCENARIOS / "consensus_fixed.toml"), *sets, "--out", str(tmp_path / "local"), "--jobs", "2"]) == 0
    assert (tmp_path / "dask" / "sweep.md").read_bytes() == (tmp_path / "local" / "sweep.md").read_bytes()
    assert len(list((tmp_path / "dask").glob("*/point.json"))) == 6


def test_tune_on_the_cluster_finds_what_it_finds_locally(tmp_path: Path, cluster: Cluster, capsys: pytest.CaptureFixture[str]) -> None:
    import tomllib

    from tests.helpers import to_toml

    data = tomllib.loads((ROOT / "examples" / "dfj" / "dfj_4agents.toml").read_text())
    data["duration"] = 1.5
    data["trigger"] = {"rule": "estimate", "c": 0.01}
    (tmp_path / "four.toml").write_text(to_toml(data))
    outs = {}
    for name, extra in (("local", []), ("dask", ["--executor", cluster.spec])):
        assert main(["tune", str(tmp_path / "four.toml"), "--target-error", "0.08", "--max-runs", "6", "-o", str(tmp_path / f"{name}.toml"),
                     *extra]) == 0
        outs[name] = capsys.readouterr().out.split("tuned scenario in")[0]
    assert outs["local"] == outs["dask"]
    assert (tmp_path / "local.toml").read_text() == (tmp_path / "dask.toml").read_text()


def test_a_worker_of_another_version_is_refused_naming_both_versions() -> None:
    task = RunTask("p", {}, "x", version="0.0.0-elsewhere")
    with pytest.raises(VersionMismatch, match=rf"this worker has etswarm {etswarm_version()}, the client 0.0.0-elsewhere"):
        run_task(task)


def test_without_the_cluster_extra_the_error_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ScenarioError, match=r"pip install 'etswarm\[cluster\]'"):
        executor_named("dask://127.0.0.1:1", 1)
    with pytest.raises(ScenarioError, match="local, dask://HOST:PORT"):
        executor_named("slurm", 1)


@pytest.mark.parametrize("signum, group", [(signal.SIGINT, True), (signal.SIGTERM, False)], ids=["ctrl-c", "sigterm"])
def test_a_sweep_interrupted_keeps_what_finished_ends_its_processes_and_resumes(tmp_path: Path, signum: int, group: bool) -> None:
    """Ctrl-C (SIGINT to the terminal's process group) or SIGTERM to the sweep alone: exit 130 with the
    finished points kept, no process of it left, and the same command runs only the rest."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "etswarm.orchestrator.cli", "sweep", str(SCENARIOS / "consensus_fixed.toml"), "--set", "duration=2",
           "--set", "netem.seed=1,2,3,4,5,6", "--out", str(out), "--jobs", "2"]
    sweep = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + DEADLINE_S
    while not any(out.glob("*/point.json")):
        assert time.monotonic() < deadline and sweep.poll() is None, sweep.stderr.read().decode() if sweep.stderr else ""
        time.sleep(0.05)
    (os.killpg if group else os.kill)(sweep.pid, signum)
    assert sweep.wait(timeout=DEADLINE_S) == 130
    assert sweep.stderr is not None and "points done and kept in" in sweep.stderr.read().decode()
    deadline = time.monotonic() + DEADLINE_S  # (multiprocessing's resource tracker leaves just after the sweep)
    while left := subprocess.run(["pgrep", "-s", str(sweep.pid)], capture_output=True, text=True).stdout.split():
        assert time.monotonic() < deadline, f"processes of the sweep still running: {left}"
        time.sleep(0.1)
    kept = len(list(out.glob("*/point.json")))
    assert 1 <= kept < 6 and not (out / ".spool").exists()
    resumed = subprocess.run(cmd, capture_output=True, text=True, timeout=DEADLINE_S * 2)
    assert resumed.returncode == 0 and f"{kept} of 6 points done before" in resumed.stderr


def test_a_lost_scheduler_ends_the_sweep_with_what_finished_kept(tmp_path: Path) -> None:
    c = Cluster(tmp_path / "cluster3")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "etswarm.orchestrator.cli", "sweep", str(SCENARIOS / "consensus_fixed.toml"), "--set", "duration=2",
           "--set", "netem.seed=1,2,3,4,5,6", "--out", str(out), "--executor", c.spec]
    try:
        sweep = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + DEADLINE_S
        while not any(out.glob("*/point.json")):
            assert time.monotonic() < deadline and sweep.poll() is None
            time.sleep(0.05)
        c.scheduler.kill()
        assert sweep.wait(timeout=DEADLINE_S) == 1
        assert sweep.stderr is not None
        err = sweep.stderr.read().decode()
    finally:
        c.close()
    assert f"sweep: lost the Dask scheduler {c.address}" in err and "points done and kept in" in err
    kept = len(list(out.glob("*/point.json")))
    assert 1 <= kept < 6
    resumed = subprocess.run([*cmd[:-2], "--jobs", "2"], capture_output=True, text=True, timeout=DEADLINE_S * 2)
    assert resumed.returncode == 0 and f"{kept} of 6 points done before" in resumed.stderr


def test_a_local_pool_started_after_a_zenoh_session_runs_distributed_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The pool's processes are spawned, not forked: forked from a process with a Zenoh session open, a
    child hangs in zenoh.open (seen in the suite, where earlier tests open sessions in this process)."""
    import zenoh
    from etswarm.runtime.zenoh_setup import zenoh_config

    from tests.helpers import small, write

    paths = []
    for k in range(2):
        data = small(0.3)
        data["name"] = f"pool{k}"
        paths.append(str(write(tmp_path, data, f"pool{k}.toml")))
    with zenoh.open(zenoh_config("peer", listen=["tcp/127.0.0.1:0"])):
        assert main(["regress", str(tmp_path / "base.json"), *paths, "--update", "--jobs", "2"]) == 0
    assert "on local pool of 2 processes" in capsys.readouterr().err


def _signal_self_when(ready: Any, signum: int) -> Any:
    """A thread that sends `signum` to this process once ready() holds (checked every 20 ms, up to DEADLINE_S)."""
    import threading

    def watch() -> None:
        deadline = time.monotonic() + DEADLINE_S
        while not ready() and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(os.getpid(), signum)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_a_signal_while_the_pool_is_waited_on_is_held_then_raised_and_the_pool_closes(tmp_path: Path) -> None:
    """A signal raised inside concurrent.futures.wait() can leave a future's lock held and the pool's shutdown
    blocked for ever (a sweep's SIGTERM hung CI that way): while the study waits, the handler only notes the
    signal; Interrupted comes out of the iteration at its next poll, and close() returns, every run in
    flight stopped (RunInterrupted), none run to its end: the queued one does not start."""
    from etswarm.orchestrator.signals import Held, Interrupted, interruptible
    from etswarm.orchestrator.studies.executor import LocalExecutor, RunInterrupted

    from tests.helpers import small

    spool = tmp_path / "spool"
    tasks = [RunTask(f"p{k}", small(200.0), "long.toml", spool=str(spool)) for k in range(5)]  # minutes each, uninterrupted
    executor = LocalExecutor(2)
    warm = [RunTask(f"w{k}", small(0.05), "short.toml", spool=str(tmp_path / "warm")) for k in range(4)]
    assert all(failure is None for _, _, failure in executor.map_unordered(run_task, warm, [t.key for t in warm]))
    seen: list[object] = []  # (the pool's processes have imported a run's modules: the signal finds the runs running)

    def waiting() -> bool:  # both runs started and the study inside its wait
        handler = signal.getsignal(signal.SIGTERM)
        seen.append(handler)
        return spool.is_dir() and len(list(spool.iterdir())) >= 2 and getattr(handler, "__self__", None).__class__ is Held

    watcher = _signal_self_when(waiting, signal.SIGTERM)
    futures: list[Any] = []
    with pytest.raises(Interrupted) as raised, interruptible():
        for key, _value, failure in executor.map_unordered(run_task, tasks, [t.key for t in tasks]):
            pytest.fail(f"a run gave a result before the signal: {key} {failure!r}")
    futures = list(executor._pending)
    executor.close()
    watcher.join(DEADLINE_S)
    assert raised.value.signum == signal.SIGTERM
    outcomes = [f.exception() if not f.cancelled() else "cancelled" for f in futures]
    stopped = [o for o in outcomes if isinstance(o, RunInterrupted)]
    assert len(futures) == 5 and len(stopped) >= 2, outcomes  # the two in flight, and the one queued behind them if it was
    assert all(isinstance(o, RunInterrupted) or o == "cancelled" for o in outcomes), outcomes
    assert any("before this run started" in str(o) for o in stopped) or len(stopped) == 2, outcomes


def test_deferred_holds_a_signal_until_it_is_delivered() -> None:
    from etswarm.orchestrator.signals import Interrupted, deferred, interruptible

    with interruptible():
        with deferred() as held:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)  # a handler runs at the next bytecode: here it notes the signal and nothing is raised
            assert held.signum == signal.SIGTERM and held.count == 1
        with pytest.raises(Interrupted, match="SIGTERM"):
            held.deliver()
        held.deliver()  # delivered once: nothing is left to raise
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with deferred() as held:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
        held.deliver()  # outside, SIGINT is ignored: the delivered signal is too
    finally:
        signal.signal(signal.SIGINT, old)
