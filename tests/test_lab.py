"""The daemons' security and placement without machines: signed requests (forged, replayed, stale,
misdirected), the lab secret file, the [placement] table and the placement, and what `run --daemons`
refuses. One test opens real Zenoh sessions: a router without the lab's credentials gets no daemon."""
from __future__ import annotations

import secrets
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import pytest
from etswarm.contracts import codec
from etswarm.contracts.errors import Problem, ScenarioError
from etswarm.contracts.lab import DaemonInfo, Declined, Ended, Frames, Placed, SiteNotice
from etswarm.contracts.messages import Refusal
from etswarm.contracts.placement import LOCAL, PlacementTable, parse_table
from etswarm.orchestrator.cluster.daemon import Daemon
from etswarm.orchestrator.cluster.placement import place
from etswarm.orchestrator.cluster.secret import FRESH_S, LabError, Secret, open_reply, request
from etswarm.orchestrator.engines.execute import run_options

from tests.test_daemons import secret_file


@pytest.fixture
def secret(tmp_path: Path) -> Secret:
    return Secret.load(secret_file(tmp_path / "lab.key"))


@pytest.fixture
def daemons() -> Iterator[list[Daemon]]:
    """Daemons made by a test: any run one of them was wrongly made to start is ended."""
    made: list[Daemon] = []
    yield made
    for d in made:
        for run in list(d.sites):
            d._end(run, "test over")
    assert all(not d.sites for d in made)


def daemon(tmp_path: Path, secret: Secret, made: list[Daemon], name: str = "m1") -> Daemon:
    d = Daemon(name, ["tcp/127.0.0.1:1"], secret, slots=4, state=tmp_path / "state")
    made.append(d)
    return d


def refused(payload: bytes, secret: Secret | None = None) -> str:
    """The words of a refusal: unsigned (the request did not verify or decode), or signed (Declined)."""
    msg = codec.decode(payload)
    if isinstance(msg, Refusal):
        return msg.why
    assert secret is not None, msg
    answer = secret.open_signed(payload)
    assert isinstance(answer, Declined), answer
    return answer.why


def raw(secret: Secret, kind: str, daemon: str = "m1", run: str = "r1", sent: float | None = None, **fields: object) -> tuple[bytes, str]:
    """A signed request built by hand, field by field, as a forger with the secret could: (payload, nonce)."""
    nonce = secrets.token_hex(16)
    asked = {"daemon": daemon, "run": run, "nonce": nonce, "time": time.time() if sent is None else sent}
    return secret.seal(msgpack.packb({"v": codec.VERSION, "k": f"ask_{kind}", "asked": asked, **fields}, use_bin_type=True)), nonce


ONE = (Placed("agent", "h0", (1,)),)


def test_a_request_signed_with_another_secret_is_refused_and_a_signed_one_answered(tmp_path: Path, secret: Secret,
                                                                                    daemons: list[Daemon]) -> None:
    d = daemon(tmp_path, secret, daemons)
    other = Secret.load(secret_file(tmp_path / "other.key"))
    forged, _ = request(other, "spawn", "m1", "r1", processes=ONE, everyone=ONE, hub_zid="ab", lease_s=10.0)
    assert "does not verify with this lab's secret" in refused(d._answer("spawn", forged))
    assert d.sites == {}
    for junk in (b"", b"\xc1", msgpack.packb([1, 2]), msgpack.packb({"a": 1}), b"x" * (2 << 20),
                 codec.encode(Refusal("x")), secret.seal(b"\xc1"), secret.seal(codec.encode(Refusal("x"))),
                 secret.seal(secret.seal(b"x"))):
        assert "refused the request" in refused(d._answer("spawn", junk))
    good, nonce = request(secret, "info", "m1", "r1")
    info = open_reply(secret, d._answer("info", good), nonce)
    assert isinstance(info, DaemonInfo) and info.name == "m1" and info.slots == 4 and info.free == 4
    with pytest.raises(LabError, match="another request"):
        open_reply(secret, d._answer("info", request(secret, "info", "m1", "r1")[0]), nonce)
    with pytest.raises(LabError, match="where a reply belongs"):
        open_reply(secret, good, nonce)


def test_replayed_stale_misdirected_and_malformed_requests_are_refused(tmp_path: Path, secret: Secret, daemons: list[Daemon]) -> None:
    d = daemon(tmp_path, secret, daemons)
    good, _ = request(secret, "info", "m1", "r1")
    d._answer("info", good)
    assert "a replay" in refused(d._answer("info", good))
    assert "not for 'm1'" in refused(d._answer("info", request(secret, "info", "m2", "r1")[0]))
    assert "sent to the 'end' queryable" in refused(d._answer("end", request(secret, "info", "m1", "r1")[0]))
    assert "more than" in refused(d._answer("info", raw(secret, "info", sent=time.time() - 2 * FRESH_S)[0]))
    assert "field 'asked'.run: expected a name" in refused(d._answer("info", raw(secret, "info", run="../x")[0]))
    one = [{"role": "agent", "name": "h0", "agents": [1]}]
    for fields, why in (({"processes": "h0", "everyone": []}, "field 'processes': expected a list"),
                        ({"processes": [{"role": "shell", "name": "h0", "agents": []}]}, "field 'processes'[0].role: expected one of agent"),
                        ({"processes": [{"role": "agent", "name": "h 0", "agents": [1]}]}, "field 'processes'[0].name: expected a name"),
                        ({"processes": [{"role": "agent", "name": "h0", "agents": [True]}]}, "field 'processes'[0].agents[0]: expected an integer"),
                        ({"processes": [{"role": "agent", "name": "h0", "agents": [1], "cmd": "sh"}]}, "unknown field 'cmd'"),
                        ({"hub_zid": "not hex"}, "field 'hub_zid': expected the hub's Zenoh id in hex"),
                        ({"hub_zid": None}, "field 'hub_zid': expected the hub's Zenoh id"),
                        ({"lease_s": None}, "field 'lease_s': expected a finite number"),
                        ({"lease_s": "10"}, "field 'lease_s': expected a finite number"),
                        ({"lease_s": float("nan")}, "field 'lease_s': expected a finite number"),
                        ({"lease_s": True}, "field 'lease_s': expected a finite number"),
                        ({"lease_s": 1e9}, "field 'lease_s': expected a finite number from 0 to 1e+06"),
                        ({"extra": 1}, "unknown field 'extra'")):
        payload, _ = raw(secret, "spawn", **{"processes": one, "everyone": one, "hub_zid": "ab", "lease_s": 10.0, **fields})
        assert why in refused(d._answer("spawn", payload)), (fields, refused(d._answer("spawn", payload)))
    for lease in (0.0, 1e5):  # decoded, but not the run's lease: every session of its site uses it
        payload, nonce = request(secret, "spawn", "m1", "r1", processes=ONE, everyone=ONE, hub_zid="ab", lease_s=lease)
        why = refused(d._answer("spawn", payload), secret)
        assert "lease_s" in why and "expected the run's Zenoh lease, a lease of 0.1 to 3600 seconds" in why, why
    for processes, everyone, why in ((ONE * 2, ONE, "agent h0 twice"), ((), ONE, "a non-empty part of everyone"),
                                     ((Placed("agent", "h1", (2,)),), ONE, "a non-empty part of everyone")):
        payload, nonce = request(secret, "spawn", "m1", "r1", processes=processes, everyone=everyone, hub_zid="ab", lease_s=10.0)
        assert why in refused(d._answer("spawn", payload), secret)
    five = tuple(Placed("agent", f"h{k}", ()) for k in range(5))
    payload, nonce = request(secret, "spawn", "m1", "r1", processes=five, everyone=five, hub_zid="ab", lease_s=10.0)
    assert "4 of 4 slots free" in refused(d._answer("spawn", payload), secret)
    assert d.sites == {}
    payload, nonce = request(secret, "status", "m1", "r1", process="h0")
    assert "no process 'h0' of run r1" in refused(d._answer("status", payload), secret)
    payload, nonce = request(secret, "end", "m1", "r1")
    ended = open_reply(secret, d._answer("end", payload), nonce)
    assert isinstance(ended, Ended) and ended.exit_codes == {} and ended.nonce == nonce


def test_the_secret_file_must_be_private_and_long(tmp_path: Path) -> None:
    short = secret_file(tmp_path / "short", "abc")
    with pytest.raises(ScenarioError, match="at least 32 characters"):
        Secret.load(short)
    loose = secret_file(tmp_path / "loose")
    loose.chmod(0o644)
    with pytest.raises(ScenarioError, match="only its owner may read"):
        Secret.load(loose)
    with pytest.raises(ScenarioError, match="--secret"):
        Secret.load(tmp_path / "missing")
    a, b = Secret.load(secret_file(tmp_path / "a")), Secret.load(secret_file(tmp_path / "b"))
    assert a.password("r1", "agent-h0") != a.password("r2", "agent-h0") != b.password("r1", "agent-h0")
    assert a.password("r1", "agent-h0") == Secret.load(a.path).password("r1", "agent-h0")


def table(raw: dict, followers: tuple[int, ...] = tuple(range(1, 11))) -> tuple[PlacementTable | None, list[Problem]]:
    out: list[Problem] = []
    return parse_table(raw, followers, out), out


def test_the_placement_table_is_checked_field_by_field() -> None:
    t, out = table({"plant": "m1", "agents": {"m1": "1-4", "m2": [5, "6-7"]}})
    assert out == [] and t == PlacementTable({"m1": (1, 2, 3, 4), "m2": (5, 6, 7)}, "m1", LOCAL)
    for raw, path in (({"agents": {"m1": "4-1"}}, "placement.agents.m1"), ({"agents": {"m1": [99]}}, "placement.agents.m1[0]"),
                      ({"agents": {"m1": 1.5}}, "placement.agents.m1"), ({"plant": 3}, "placement.plant"),
                      ({"where": 1}, "placement.where"), ({"agents": {"m1": [1], "m2": [1]}}, "placement.agents.m2"),
                      ({"agents": {"local": [1]}}, "placement.agents.local"), ({"agents": [1]}, "placement.agents")):
        _, out = table(raw)
        assert [p.path for p in out] == [path], (raw, out)


def test_placement_deals_hosts_round_robin_and_honours_the_table_and_the_slots() -> None:
    followers = tuple(range(1, 11))
    got, why = place(followers, PlacementTable(), ["m1", "m2"], {"m1": 9, "m2": 9}, 2)
    assert why is None and got is not None
    assert got.hosts == {f"h{k}": [2 * k + 1, 2 * k + 2] for k in range(5)}
    assert [got.machine["agent", f"h{k}"] for k in range(5)] == ["m1", "m2", "m1", "m2", "m1"]
    got, _ = place(followers, PlacementTable({"m2": (1, 2, 3)}, netem="m1"), ["m1", "m2"], {"m1": 9, "m2": 9}, 2)
    assert got is not None and got.hosts["h0"] == [1, 2] and got.hosts["h1"] == [3] and got.machine["netem", "netem"] == "m1"
    assert got.machine["agent", "h0"] == got.machine["agent", "h1"] == "m2"
    got, _ = place(followers, PlacementTable(), ["m1", "m2"], {"m1": 1, "m2": 9}, 2)  # m1 full after one host
    assert got is not None and [got.machine["agent", h] for h in got.hosts] == ["m1", "m2", "m2", "m2", "m2"]
    assert place(followers, PlacementTable(), ["m1"], {"m1": 4}, 2) == (None, place(followers, PlacementTable(), ["m1"], {"m1": 4}, 2)[1])
    assert "do not fit the free slots" in (place(followers, PlacementTable(), ["m1"], {"m1": 4}, 2)[1] or "")
    assert "does not use" in (place(followers, PlacementTable(plant="m9"), ["m1"], {"m1": 99}, 2)[1] or "")


def test_run_daemons_refuses_what_no_run_on_daemons_can_use() -> None:
    with pytest.raises(ScenarioError) as info:
        run_options(daemons="m1,m1", engine="inprocess", remote="3")
    paths = {p.path for p in info.value.problems}
    assert {"--daemons", "--secret", "--listen", "--engine"} <= paths
    assert run_options(daemons="all", secret="s", listen="tcp/127.0.0.1:7447").daemon_names == []
    assert run_options(daemons="a, b", secret="s", listen="tcp/127.0.0.1:7447").daemon_names == ["a", "b"]


def test_a_router_without_the_lab_credentials_gets_no_daemon(tmp_path: Path) -> None:
    """A listener that does not authenticate as the lab: the daemon's router never connects to it, so
    it sees no daemon token and its request reaches nobody."""
    import zenoh
    from etswarm.orchestrator.ports import free_endpoint
    from etswarm.runtime.zenoh_setup import zenoh_config

    from tests.zenoh_helpers import etswarm

    ep = free_endpoint()
    proc = etswarm("daemon", "--connect", ep, "--secret", str(secret_file(tmp_path / "lab.key")), "--name", "m1",
                   "--state", str(tmp_path / "state"))
    try:
        with zenoh.open(zenoh_config("router", listen=[ep])) as session:
            seen: list[str] = []
            session.liveliness().declare_subscriber("etswarm-lab/daemons/*", lambda s: seen.append(str(s.key_expr)), history=True)
            deadline = time.monotonic() + 9.0  # the daemon retries every 0.5 s at most: many tries, three asks
            while time.monotonic() < deadline:
                replies = list(session.get("etswarm-lab/daemons/m1/spawn", payload=b"x", timeout=3.0))
                assert [r for r in replies if r.ok is not None] == [] and seen == []
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0 and "started" not in err and "up: router" in err



def test_a_site_starts_its_processes_a_few_at_a_time_and_the_next_as_one_is_up(tmp_path: Path) -> None:
    """Site.start_more: at most `at_once` started and neither up nor exited; a process that shows its
    "up" token or exits makes room for the next. Real processes: `python -m etswarm.agent --help`
    (exits at once) and a router stand-in that waits for its stdin to close."""
    import subprocess
    import sys

    from etswarm.orchestrator.cluster.daemon import Site, pids
    from etswarm.orchestrator.processes import Process, reap

    router = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE, stdout=subprocess.PIPE)  # until its stdin closes
    site = Site("r1", tmp_path, router, [Process("agent", f"h{k}", [k + 1]) for k in range(5)])
    site.commands = {f"h{k}": ["--connect", "tcp/127.0.0.1:1", "--run", "r1", "--name", f"h{k}", "--help"] for k in range(5)}
    site.commands["h0"] = site.commands["h1"] = ["--connect", "tcp/127.0.0.1:1", "--run", "r1", "--name", "h", "--connect-timeout", "120"]
    try:
        assert [p.name for p in site.start_more(2)] == ["h0", "h1"]  # both keep trying to connect: starting
        assert site.start_more(2) == [] and [p.name for p in site.waiting] == ["h2", "h3", "h4"]
        site.up.add("h0")  # h0's "up" token seen: room for one more
        assert [p.name for p in site.start_more(2)] == ["h2"]
        deadline = time.monotonic() + 60
        while site.processes[2].popen is not None and site.processes[2].popen.poll() is None:  # --help exits
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert [p.name for p in site.start_more(2)] == ["h3"]  # an exited process starts no longer
        assert set(pids(site)) == {"h0", "h1", "h2", "h3"} and site.why_over() is None
    finally:
        reap(site.processes)
        router.kill()
        router.wait()
    assert site.processes[2].exit_code == 0 and site.processes[4].popen is None


def test_a_site_router_says_listening_or_why_not_and_ends_when_its_stdin_closes(tmp_path: Path) -> None:
    """orchestrator/cluster/site_router.py's lines to the daemon: "listening" once its session is open (the hub
    it connects to may come later: routers retry), "failed" with why and exit 1 when it cannot listen (its
notices are framed messages of the codec on its stdout)."""
    import json
    import socket
    import subprocess
    import sys

    from etswarm.orchestrator.ports import free_port

    config = tmp_path / "router.json"
    config.write_text(json.dumps({}))

    def router(port: int) -> subprocess.Popen[bytes]:
        return subprocess.Popen([sys.executable, "-P", "-m", "etswarm.orchestrator.cluster.site_router", "--config", str(config),
                                 "--listen", f"tcp/127.0.0.1:{port}", "--connect", f"tcp/127.0.0.1:{free_port()}", "--run", "r1",
                                 "--lease", "10"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def notices(data: bytes) -> list[SiteNotice]:
        out = [codec.decode(f) for f in Frames().feed(data)]
        assert all(isinstance(n, SiteNotice) for n in out), out
        return out  # type: ignore[return-value]

    ok = router(free_port())
    try:
        assert ok.stdout is not None
        first = b""
        while not notices(first):  # its first frame, however the pipe delivers it
            more = ok.stdout.read1(64)
            assert more, "the site router exited without a notice"
            first += more
        assert notices(first) == [SiteNotice("listening")]
        assert ok.stdin is not None
        ok.stdin.close()  # the daemon ends the run
        assert ok.wait(timeout=60) == 0
    finally:
        if ok.poll() is None:
            ok.kill()
            ok.wait()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        bad = router(port)
        out, _ = bad.communicate(timeout=60)
    said = notices(out)
    assert bad.returncode == 1 and len(said) == 1 and said[0].what == "failed" and str(port) in said[0].detail, said
