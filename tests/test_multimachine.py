"""A run across two Linux network namespaces joined by a veth pair: orchestrator, plant, netem and
two agents in one, two agents in the other. Only addresses of namespaces this test creates are used
(127.101.0.1 and 127.101.0.2, with route_localnet); they are deleted afterwards."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import small, tls_files, write
from tests.zenoh_helpers import processes_of_run


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=30)


@pytest.fixture
def namespaces() -> Iterator[tuple[str, str]]:
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2's ip command to create network namespaces")
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces (ip netns add)")
    a, b = f"etsw{os.getpid()}a", f"etsw{os.getpid()}b"
    try:
        sh("ip", "netns", "add", a)
        sh("ip", "netns", "add", b)
    except subprocess.CalledProcessError as exc:
        subprocess.run(["ip", "netns", "del", a], capture_output=True)
        pytest.skip(f"cannot create network namespaces on this machine: {exc.stderr.strip()}")
    try:
        sh("ip", "link", "add", f"v{a}", "netns", a, "type", "veth", "peer", "name", f"v{b}", "netns", b)
        for ns, dev, addr in ((a, f"v{a}", "127.101.0.1/24"), (b, f"v{b}", "127.101.0.2/24")):
            sh("ip", "netns", "exec", ns, "sysctl", "-q", "-w", "net.ipv4.conf.all.route_localnet=1", f"net.ipv4.conf.{dev}.route_localnet=1")
            sh("ip", "-n", ns, "addr", "add", addr, "dev", dev)
            sh("ip", "-n", ns, "link", "set", dev, "up")
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        yield a, b
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_run_across_two_namespaces_gives_the_local_broadcasts(tmp_path: Path, namespaces: tuple[str, str]) -> None:
    a, b = namespaces
    path = write(tmp_path, small(2.0))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "ref"), "--quiet"]) == 0
    ref = json.loads((tmp_path / "ref" / "results.json").read_text())
    run_id, hub = "netns-test", "tcp/127.101.0.1:7447"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    orch = subprocess.Popen(["ip", "netns", "exec", a, sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--listen", hub,
                             "--remote", "3,4", "--run-id", run_id, "--out", str(tmp_path / "o"), "--quiet", "--join-timeout", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    agents = [subprocess.Popen(["ip", "netns", "exec", b, sys.executable, "-m", "etswarm.orchestrator", "agent", "--connect", hub,
                                "--run", run_id, "--id", str(i)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
              for i in (3, 4)]
    try:
        _, err = orch.communicate(timeout=180)
        outs = [p.communicate(timeout=30) for p in agents]
    finally:
        for p in (orch, *agents):
            if p.poll() is None:
                p.kill()
                p.communicate()
    assert orch.returncode == 0, err
    assert all(p.returncode == 0 for p in agents), outs
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] and res["hub"] == hub
    assert res["broadcasts"] == ref["broadcasts"] and res["final_error"] == ref["final_error"]
    remote = sorted(p["name"] for p in res["processes"] if p["remote"])
    assert remote == ["a3", "a4"]
    assert processes_of_run(run_id) == []


def test_user_password_authentication(tmp_path: Path) -> None:
    import zenoh
    from etswarm.runtime.zenoh_setup import zenoh_config

    from tests.zenoh_helpers import etswarm, free_endpoint

    (tmp_path / "creds.txt").write_text("etswarm:s3cret\n")
    good = tmp_path / "auth.json"
    good.write_text(json.dumps({"transport": {"auth": {"usrpwd": {"user": "etswarm", "password": "s3cret",
                                                                   "dictionary_file": str(tmp_path / "creds.txt")}}}}))
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"transport": {"auth": {"usrpwd": {"user": "etswarm", "password": "nope"}}}}))
    path = write(tmp_path, small(1.0))
    endpoint = free_endpoint()
    proc = etswarm("run", str(path), "--zenoh-config", str(good), "--listen", endpoint, "--remote", "4", "--run-id", "auth",
                   "--out", str(tmp_path / "o"), "--quiet")
    try:
        for _ in range(400):  # until the hub listens (nothing to wait on: a client just fails while it does not)
            try:
                zenoh.open(zenoh_config("client", connect=[endpoint], file=good)).close()
                break
            except zenoh.ZError:
                assert proc.poll() is None
                time.sleep(0.05)
        else:
            raise AssertionError("the hub never accepted the right credentials")
        for config in (wrong, None):
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh_config("client", connect=[endpoint], file=config))
        refused = subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "agent", "--connect", endpoint, "--run", "auth", "--id", "4",
                                  "--zenoh-config", str(wrong), "--connect-timeout", "1"], capture_output=True, text=True, timeout=60)
        assert refused.returncode == 1 and f"{endpoint}: something listens there but refused the Zenoh session" in refused.stderr
        agent = subprocess.run([sys.executable, "-m", "etswarm.orchestrator", "agent", "--connect", endpoint, "--run", "auth", "--id", "4",
                                "--zenoh-config", str(good)], capture_output=True, text=True, timeout=120)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert agent.returncode == 0, agent.stderr
    assert proc.returncode == 0, err
    assert json.loads((tmp_path / "o" / "results.json").read_text())["complete"]


def test_tls_transport(tmp_path: Path) -> None:
    if shutil.which("openssl") is None:
        pytest.skip("needs openssl to make a test certificate authority")
    d = tmp_path
    conf = tls_files(d, "localhost", "DNS:localhost,IP:127.0.0.1")
    from etswarm.orchestrator.ports import free_endpoint

    port = free_endpoint().rsplit(":", 1)[1]
    path = write(tmp_path, small(1.0))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(d / "ref"), "--quiet"]) == 0
    assert main(["run", str(path), "--zenoh-config", str(conf), "--listen", f"tls/localhost:{port}", "--out", str(d / "o"), "--quiet"]) == 0
    res = json.loads((d / "o" / "results.json").read_text())
    ref = json.loads((d / "ref" / "results.json").read_text())
    assert res["hub"].startswith("tls/") and res["broadcasts"] == ref["broadcasts"]


def test_a_remote_process_that_never_joins_is_named_as_the_cause(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Plant and netem wait for every host: when agent 4 never joins they are up but not ready, and the
    error must say that agent 4 is the one missing (and how to start it), within --join-timeout."""
    path = write(tmp_path, small(1.0))
    start = time.monotonic()
    assert main(["run", str(path), "--remote", "4", "--join-timeout", "20", "--run-id", "nojoin", "--out", str(tmp_path / "o"),
                 "--quiet"]) == 1  # long enough for the local plant and netem on a loaded machine (they start in 0.2 s of CPU): only agent 4 is missing
    assert time.monotonic() - start < 120
    error = json.loads((tmp_path / "o" / "results.json").read_text())["error"]
    assert error.startswith("start-up: not ready within 20 s: agent process a4 (agent 4), remote: has not joined "
                            "(etswarm agent --connect tcp/127.0.0.1:")
    assert "--run nojoin --id 4 --lease 3); plant process plant" in error and ": up, waiting for the processes it talks to" in error
    assert "did not come up" not in error
    assert processes_of_run("nojoin") == []


@pytest.mark.parametrize("text, words", [
    ("{bad", "a readable JSON file (Expecting property name"),
    ("[1, 2]", "a JSON object of Zenoh settings, not a list"),
    ('{"transport": {"no_such_key": 1}}', "a configuration Zenoh accepts (unknown field `no_such_key`"),
    ('{"scouting": 5}', "a configuration Zenoh accepts ("),
])
def test_a_zenoh_config_zenoh_would_refuse_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                                                             words: str) -> None:
    """Refused with its reason before anything starts, by the run and by a joining process (they crashed)."""
    conf = tmp_path / "z.json"
    conf.write_text(text)
    path = write(tmp_path, small(0.5))
    assert main(["run", str(path), "--zenoh-config", str(conf), "--out", str(tmp_path / "o")]) == 2
    assert f"--zenoh-config: '{conf}' -- {words}" in capsys.readouterr().err
    assert main(["agent", "--connect", "tcp/127.0.0.1:7447", "--run", "x1", "--id", "1", "--zenoh-config", str(conf)]) == 2
    assert f"--zenoh-config: '{conf}' -- {words}" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
