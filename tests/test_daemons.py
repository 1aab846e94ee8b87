"""Runs on daemons across machines made of network namespaces (tests/netns.py): the orchestrator in
one, a daemon in each of the two others, joined by a bridge. The counts and events must be the local
run's, a killed daemon must end the run cleanly on every machine, and nobody without the lab's
secret gets anything from a daemon."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.ports import free_port

from tests.helpers import small, tls_files, write
from tests.netns import ROOT, Machines
from tests.zenoh_helpers import processes_of_run

DEADLINE_S = 240.0


def secret_file(path: Path, text: str | None = None) -> Path:
    path.write_text(text or os.urandom(32).hex())
    path.chmod(0o600)
    return path


class Lab:
    def __init__(self, tmp: Path) -> None:
        why = Machines.unavailable()
        if why:
            pytest.skip(why)
        self.tmp = tmp
        self.machines = Machines(["o", "a", "b"])
        self.port = free_port()
        self.hub = f"tcp/{self.machines.addr['o']}:{self.port}"
        self.secret = secret_file(tmp / "lab.key")
        self.daemons: dict[str, subprocess.Popen[str]] = {}
        for name, machine in (("m1", "a"), ("m2", "b")):
            self.start(name, machine)

    def start(self, name: str, machine: str, *extra: str) -> None:
        self.daemons[name] = self.machines.popen(machine, "daemon", "--connect", self.hub, "--secret", str(self.secret), "--name", name,
                                                 "--slots", "64", "--state", str(self.tmp / f"state-{name}"), *extra,
                                                 log=self.tmp / f"daemon-{name}.log")

    def log(self, name: str) -> str:
        return (self.tmp / f"daemon-{name}.log").read_text()

    def run(self, scenario: Path, out: Path, *args: str, secret: Path | None = None, timeout: float = DEADLINE_S) -> tuple[int, str]:
        proc = self.machines.popen("o", "run", str(scenario), "--daemons", "all", "--listen", self.hub, "--secret",
                                   str(secret or self.secret), "--out", str(out), "--quiet", *args)
        try:
            _, err = proc.communicate(timeout=timeout)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        return proc.returncode, err

    def close(self) -> None:
        for proc in self.daemons.values():
            if proc.poll() is None:
                proc.terminate()
        for proc in self.daemons.values():
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.machines.close()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    lab = Lab(tmp_path_factory.mktemp("lab"))
    try:
        yield lab
    finally:
        lab.close()


def local_run(scenario: Path, out: Path) -> dict:
    assert main(["run", str(scenario), "--engine", "inprocess", "--out", str(out), "--quiet"]) == 0
    return json.loads((out / "results.json").read_text())


def same_as_local(lab: Lab, scenario: Path, tmp: Path, *args: str) -> dict:
    ref = local_run(scenario, tmp / "ref")
    code, err = lab.run(scenario, tmp / "o", *args)
    assert code == 0, err + lab.log("m1") + lab.log("m2")
    res = json.loads((tmp / "o" / "results.json").read_text())
    assert res["complete"] and res["data_path"] == "routers" and res["authenticated"] == "lab secret"
    assert res["lease_s"] == 10.0  # on daemons: machines starting many processes starve keep-alives for seconds
    assert res["broadcasts"] == ref["broadcasts"] and res["messages"] == ref["messages"]
    for name in ("events.csv", "trace.csv"):
        assert (tmp / "o" / name).read_bytes() == (tmp / "ref" / name).read_bytes(), name
    return res


def test_consensus_switching_on_two_daemons_is_the_local_run(lab: Lab, tmp_path: Path) -> None:
    raw = tomllib.loads((ROOT / "scenarios" / "consensus_switching.toml").read_text())
    raw["duration"] = 2.0  # two switches of its sequence, through its three graphs (G1, G3 from 0.984 s, G2 from 1.696 s)
    scenario = write(tmp_path, raw)
    res = same_as_local(lab, scenario, tmp_path)
    assert set(res["daemons"]) == {"m1", "m2"}
    where = {p["name"]: p["machine"] for p in res["processes"]}
    assert where == {"plant": "local", "netem": "local", "h0": "m1", "h1": "m2", "h2": "m1", "h3": "m2"}  # round robin
    codes = {p["name"]: p["exit_code"] for p in res["processes"]}
    assert all(code is not None for code in codes.values()), codes  # every process ended (0, or SIGTERM from a reap under load)
    assert processes_of_run(res["run_id"]) == []
    assert res["daemons"]["m1"]["agents"] == [1, 3] and res["daemons"]["m2"]["agents"] == [2, 4]


def test_a_generated_64_follower_ring_with_placement_is_the_local_run(lab: Lab, tmp_path: Path) -> None:
    scenario = tmp_path / "ring.toml"
    assert main(["generate", "--followers", "64", "--duration", "0.5", "--c", "0.02", "--out", str(scenario)]) == 0
    text = scenario.read_text() + '\n[placement]\nplant = "m1"\nnetem = "m2"\n[placement.agents]\nm1 = "1-40"\nm2 = [\"41-60\", 61, 62, 63, 64]\n'
    scenario.write_text(text)
    res = same_as_local(lab, scenario, tmp_path, "--agents-per-process", "8")
    where = {p["name"]: p["machine"] for p in res["processes"]}
    assert where["plant"] == "m1" and where["netem"] == "m2"
    assert res["daemons"]["m1"]["agents"] == list(range(1, 41)) and res["daemons"]["m2"]["agents"] == list(range(41, 65))
    assert res["daemons"]["m1"]["processes"] == ["plant", "h0", "h1", "h2", "h3", "h4"]
    assert res["daemons"]["m2"]["processes"] == ["netem", "h5", "h6", "h7"]


def test_an_orchestrator_without_the_lab_secret_gets_no_daemon(lab: Lab, tmp_path: Path) -> None:
    other = secret_file(tmp_path / "other.key")
    code, err = lab.run(write(tmp_path, small(1.0)), tmp_path / "o", "--join-timeout", "4", "--run-id", "nosecret", secret=other)
    assert code == 1
    assert "no daemon connected" in err and "another secret is refused" in err
    assert "run nosecret" not in lab.log("m1") + lab.log("m2")
    assert all(p.poll() is None for p in lab.daemons.values())  # refused, and still serving


def test_tls_between_the_routers(lab: Lab, tmp_path: Path) -> None:
    """The hub listens on tls/ with a certificate for its address; the daemons' routers (lab and site)
    connect with the lab's certificate authority: the same counts, over TLS. Two fresh daemons, on
    the same machines, connect to the TLS endpoint."""
    if shutil.which("openssl") is None:
        pytest.skip("needs openssl to make a test certificate authority")
    addr = lab.machines.addr["o"]

    hub_tls = tls_files(tmp_path, addr, f"IP:{addr}")
    daemon_tls = tmp_path / "daemon-tls.json"
    daemon_tls.write_text(json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(tmp_path / "ca.pem")}}}}))
    endpoint = f"tls/{addr}:{free_port()}"
    procs = [lab.machines.popen(machine, "daemon", "--connect", endpoint, "--secret", str(lab.secret), "--name", name,
                                "--zenoh-config", str(daemon_tls), "--state", str(tmp_path / f"state-{name}"), log=tmp_path / f"{name}.log")
             for name, machine in (("t1", "a"), ("t2", "b"))]
    hung = []
    try:
        scenario = write(tmp_path, small(1.0))
        ref = local_run(scenario, tmp_path / "ref")
        run = lab.machines.popen("o", "run", str(scenario), "--daemons", "t1,t2", "--listen", endpoint, "--secret", str(lab.secret),
                                 "--zenoh-config", str(hub_tls), "--out", str(tmp_path / "o"), "--quiet")
        _, err = run.communicate(timeout=DEADLINE_S)
        assert run.returncode == 0, err + (tmp_path / "t1.log").read_text()
    finally:  # a daemon still closing its Zenoh session 30 s after SIGTERM is killed, and the test fails below
        for proc in procs:
            proc.terminate()
        for proc, name in zip(procs, ("t1", "t2"), strict=True):
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                hung.append(name)
                proc.kill()
                proc.wait()
    assert hung == [], f"daemons {hung} did not end within 30 s of SIGTERM after a TLS run"
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["hub"].startswith("tls/") and set(res["daemons"]) == {"t1", "t2"}
    assert res["broadcasts"] == ref["broadcasts"] and (tmp_path / "o" / "events.csv").read_bytes() == (tmp_path / "ref" / "events.csv").read_bytes()


def test_a_killed_daemon_ends_the_run_on_every_machine(lab: Lab, tmp_path: Path) -> None:
    """Last in the module: it kills m2. The run is long; m2 is killed once its processes run."""
    run_id = "killed-daemon"
    scenario = write(tmp_path, small(60.0))
    proc = lab.machines.popen("o", "run", str(scenario), "--daemons", "all", "--listen", lab.hub, "--secret", str(lab.secret),
                              "--out", str(tmp_path / "o"), "--quiet", "--run-id", run_id)
    try:
        deadline = time.monotonic() + 120
        while "run killed-daemon: started" not in lab.log("m2") or len(processes_of_run(run_id)) < 4:
            assert time.monotonic() < deadline and proc.poll() is None, lab.log("m2")
            time.sleep(0.05)
        lab.daemons["m2"].kill()  # SIGKILL: no chance to clean up; its children get SIGTERM from the kernel
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert not res["complete"]
    assert "daemon m2 went away" in res["error"] or "ended with its daemon m2" in res["error"], res["error"]
    deadline = time.monotonic() + 30
    while processes_of_run(run_id):  # m2's children end on SIGTERM, m1 reaps its own
        assert time.monotonic() < deadline, processes_of_run(run_id)
        time.sleep(0.1)
    assert "run killed-daemon ended" in lab.log("m1")
    assert lab.daemons["m1"].poll() is None
