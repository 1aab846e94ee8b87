"""etswarm run --view: a viewer on loopback during the run, gone after Ctrl-C."""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from tests.helpers import small, write


def viewers() -> list[str]:
    out = subprocess.run(["pgrep", "-fa", "rerun_cli/rerun --serve-web"], capture_output=True, text=True)
    return out.stdout.strip().splitlines()


def stacks_then_kill(proc: subprocess.Popen[str]) -> str:
    """etswarm dumps every thread's stack on SIGUSR1 (faulthandler): read its stderr until a stack has
    come (at most 10 s), then kill it and return what it wrote."""
    lines: list[str] = []
    dumped = threading.Event()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if "most recent call first" in line:
                dumped.set()
        dumped.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    proc.send_signal(signal.SIGUSR1)
    dumped.wait(timeout=10)
    proc.kill()
    reader.join(timeout=10)
    return "".join(lines)


def ignore_sigint() -> None:
    """As in a job started in the background of a script: SIGINT ignored from the start."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("sig, ignored", [(signal.SIGINT, False), (signal.SIGINT, True), (signal.SIGTERM, False)])
def test_view_serves_on_loopback_and_leaves_nothing_behind(tmp_path: Path, sig: int, ignored: bool) -> None:
    before = viewers()
    path = write(tmp_path, small(2.0))
    proc = subprocess.Popen([sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--view", "--engine", "inprocess",
                             "--out", str(tmp_path / "o"), "--quiet"], stderr=subprocess.PIPE, text=True,
                            preexec_fn=ignore_sigint if ignored else None)
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()
        url = re.search(r"http://127\.0\.0\.1:(\d+)/", first)
        assert url, first
        with urllib.request.urlopen(f"http://127.0.0.1:{url.group(1)}/", timeout=30) as page:
            assert page.status == 200
        held = proc.stderr.readline()  # printed once the run is over
        assert "the live view stays" in held
        assert (tmp_path / "o" / "results.json").exists() and (tmp_path / "o" / "run.rrd").exists()
        proc.send_signal(sig)
        try:
            code = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:  # say where it hangs
            raise AssertionError(f"etswarm run --view did not end within 30 s of {signal.Signals(sig).name}:\n{stacks_then_kill(proc)}") from None
        assert code == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 10
    while viewers() != before and time.monotonic() < deadline:
        time.sleep(0.1)  # the viewer is another program: nothing to wait on
    assert viewers() == before


def test_a_run_refused_after_the_viewer_started_stops_it(tmp_path: Path) -> None:
    """--out is checked once the viewer is up: a refusal there must not leave the viewer behind."""
    before = viewers()
    path = write(tmp_path, small(1.0))
    (tmp_path / "taken").write_text("a file")
    out = subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--view", "--engine", "inprocess",
                          "--out", str(tmp_path / "taken"), "--quiet"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "--out:" in out.stderr
    assert viewers() == before
