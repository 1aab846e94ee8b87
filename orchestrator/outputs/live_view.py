"""--view: Rerun's web viewer on loopback, fed live while the run goes, left up until Ctrl-C."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr
from etswarm.contracts.errors import RunError
from etswarm.contracts.scenario import Scenario
from etswarm.contracts.topology import AgentId
from etswarm.orchestrator.outputs.rrd import TIMELINE, blueprint
from etswarm.orchestrator.ports import free_port
from etswarm.orchestrator.signals import Interrupted, interruptible


def _wait_for_port(port: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.1)  # nothing to wait on: the viewer server is another program
    return False


class LiveView:
    """A `rerun --serve-web --bind 127.0.0.1` server and a recording stream connected to it."""

    def __init__(self, s: Scenario, run_id: str) -> None:
        binary = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
        if binary is None:
            raise RunError("--view needs the rerun viewer, which ships with rerun-sdk: pip install 'rerun-sdk>=0.41,<0.42'")
        self.s = s
        self.rows = {i: row for row, i in enumerate(s.followers, start=1)}
        self.web, self.grpc = free_port(), free_port()
        self.proc = subprocess.Popen([binary, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(self.web),
                                      "--port", str(self.grpc)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
        if not _wait_for_port(self.grpc, 30.0):
            os.killpg(self.proc.pid, signal.SIGKILL)
            raise RunError(f"--view: the rerun viewer server ({binary}) did not listen on 127.0.0.1:{self.grpc} within 30 s")
        self.stream = rr.RecordingStream("etswarm", recording_id=run_id)
        self.stream.set_log_time_enabled(False)
        self.stream.connect_grpc(f"rerun+http://127.0.0.1:{self.grpc}/proxy", default_blueprint=blueprint(s))
        print(f"etswarm: live view at {self.url}", file=sys.stderr)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.web}/?url=rerun%2Bhttp://127.0.0.1:{self.grpc}/proxy"

    def sample(self, k: int, errors: Mapping[AgentId, float], states: Mapping[AgentId, np.ndarray]) -> None:
        self.stream.set_time(TIMELINE, duration=k * self.s.dt)
        for i, e in errors.items():
            self.stream.log(f"/error/{i}", rr.Scalars(e))
        for i, x in states.items():
            self.stream.log(f"/state/{i}", rr.Scalars(np.asarray(x)))

    def broadcast(self, k: int, sender: AgentId, kind: str, seq: int) -> None:
        self.stream.set_time(TIMELINE, duration=k * self.s.dt)
        self.stream.log(f"/events/{sender}", rr.Scalars(float(self.rows.get(sender, 0))))

    def hold(self) -> None:
        """Keep the viewer up after the run until Ctrl-C, then stop its server. The Ctrl-C may come as soon
        as the line below is printed (a test does exactly that), so the try starts before it."""
        try:
            with interruptible():  # SIGTERM too, and SIGINT where it was ignored: the viewer must not outlive us
                self.stream.flush()
                print(f"etswarm: the run is over; the live view stays at {self.url} (Ctrl-C to stop)", file=sys.stderr)
                while self.proc.poll() is None:
                    time.sleep(0.5)
        except (KeyboardInterrupt, Interrupted):
            pass
        finally:
            self.close()

    def close(self) -> None:
        """Stop the server: its whole process group (the `rerun` on PATH is a wrapper around the binary)."""
        self.stream.disconnect()
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=5)
                break
            except subprocess.TimeoutExpired:
                continue
