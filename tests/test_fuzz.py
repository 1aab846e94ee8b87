"""No payload from the wire can crash a process or change a count (issue: security, item 4).

A live distributed run without authentication (an empty --zenoh-config: the hub path, every key open
to any session) is fuzzed while it runs: hypothesis draws payloads, random bytes, random msgpack
values and mutations of valid messages that each break one rule of runtime/admission.py (a sample
outside the run, a sender that is not its key's owner, a foreign agent, a wrong size, a control or
report without the run's capability, junk in any field), and puts them on every key of the run and
on keys next to them. A second go with the real capability (read from a configuration, which an
unauthenticated run serves to anyone) is put too. The run must end complete with every count, state
and file of an undisturbed run (the in-process engine, bit for bit), every process alive to the end.
Messages that are right in kind, owner, shape and sample but made up cannot be told from the run's own
without authentication: those are test_security.py's (access control), not this file's.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh
from etswarm.contracts import codec
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import Actuate, Broadcast, Broadcasts, Config, Control, Delivery, Report, Round, Routed, Sense, Telemetry
from etswarm.contracts.reports import AgentReport, PlantReport
from etswarm.orchestrator.cli import main
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import small, write
from tests.zenoh_helpers import etswarm, free_endpoint, processes_of_run, stop, watch

N = 6000  # samples of the fuzzed run
X = np.array([1e3, -1e3])
HOSTS = ["h0", "h1", "h2", "h3"]


def valid_bases(keys: Keys, out_of_run: int) -> list[tuple[str, dict[str, Any]]]:
    """(key, unpacked message) pairs, each on its own key and each breaking one admission rule."""
    late = N + 1 + out_of_run  # a sample after the run's end marker
    b = Broadcast(2, late, 0, "trigger", X)
    messages: list[tuple[str, Any]] = [
        (keys.broadcasts("h1"), Broadcasts(late, "h1", (b,))),  # sample outside the run
        (keys.broadcasts("h1"), Broadcasts(10, "h1", (Broadcast(3, 10, 0, "trigger", X),))),  # sender not the host's
        (keys.broadcasts("h1"), Broadcasts(10, "h0", (Broadcast(1, 10, 0, "trigger", X),))),  # host not the key's owner
        (keys.broadcasts("h1"), Broadcasts(10, "h1", (Broadcast(2, 10, 0, "trigger", np.zeros(3)),))),  # wrong size
        (keys.inbox(3), Delivery(3, late, b)), (keys.inbox(3), Delivery(1, 12, Broadcast(2, 10, 0, "trigger", X))),
        (keys.sense("h0"), Sense(late, {1: X}, {0: X})), (keys.sense("h0"), Sense(10, {2: X}, {0: X})),
        (keys.actuate("h1"), Actuate(late, "h1", {2: X[:1]}, {}, True)), (keys.actuate("h1"), Actuate(10, "h0", {1: X[:1]}, {}, True)),
        (keys.round(), Round(late, {"h1": 3})), (keys.round(), Round(10, {"h9": 1})),
        (keys.routed(), Routed(late, {2: 4})), (keys.routed(), Routed(10, {0: 4})),
        (keys.telemetry(), Telemetry(late, {i: X for i in range(5)}, 1)), (keys.telemetry(), Telemetry(10, {1: X}, 1)),
        (keys.report("plant", "plant"), Report("plant", "plant", PlantReport(rounds=1), "not-the-token")),
        (keys.report("netem", "netem"), Report("agent", "h0", AgentReport())),
        *[(keys.control(), Control(kind, "fuzz", "not-the-token")) for kind in ("go", "end", "stop")],
    ]
    return [(key, msgpack.unpackb(codec.encode(m), strict_map_key=False)) for key, m in messages]


# junk for any field: never an integer inside the run's range, so that no mutation can mend a message
JUNK = st.one_of(st.none(), st.booleans(), st.text(max_size=8), st.binary(max_size=8),
                 st.floats(allow_nan=True, allow_infinity=True), st.integers(-(2**63), -1), st.integers(N + 1, 2**64 - 1),
                 st.lists(st.integers(N + 1, 2**64 - 1), max_size=3), st.dictionaries(st.text(max_size=3), st.none(), max_size=2))
MSGPACK = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=10)),
                       lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=4), max_leaves=12)


def fuzz_keys(keys: Keys) -> list[str]:
    return [*(keys.broadcasts(h) for h in HOSTS), f"{keys.root}/msg/2", *(keys.inbox(i) for i in range(6)), *(keys.sense(h) for h in HOSTS),
            *(keys.actuate(h) for h in HOSTS), keys.round(), keys.routed(), keys.telemetry(), keys.control(),
            *(keys.report(role, name) for role, name in [("plant", "plant"), ("netem", "netem"), *(("agent", h) for h in HOSTS)]),
            keys.config("agent", "h0"), f"{keys.root}/msg/x", f"{keys.root}/sense/h0/extra"]


def payloads(keys: Keys) -> st.SearchStrategy[tuple[str, bytes]]:
    targets = fuzz_keys(keys)
    anywhere = st.sampled_from(targets)
    random_bytes = st.tuples(anywhere, st.binary(max_size=300))
    random_msgpack = st.tuples(anywhere, MSGPACK.map(lambda v: msgpack.packb(v, use_bin_type=True)))

    @st.composite
    def mutated(draw: st.DrawFn) -> tuple[str, bytes]:
        key, body = draw(st.sampled_from(valid_bases(keys, draw(st.integers(0, 10**6)))))
        body = dict(body)
        for _ in range(draw(st.integers(0, 2))):
            body[draw(st.sampled_from(sorted(body)))] = draw(JUNK)
        if draw(st.booleans()):
            key = draw(anywhere)  # and on a key it does not belong to
        return key, msgpack.packb(body, use_bin_type=True)

    return st.one_of(random_bytes, random_msgpack, mutated())


def test_fuzzed_payloads_on_every_key_leave_a_live_run_exact(tmp_path: Path) -> None:
    path = write(tmp_path, small(N / 1000))
    open_config = tmp_path / "open.json"
    open_config.write_text("{}")  # no authentication: the fuzzer gets in
    endpoint, run_id = free_endpoint(), "fuzz-test"
    proc = etswarm("run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--listen", endpoint, "--run-id", run_id,
                   "--zenoh-config", str(open_config))
    keys = Keys(run_id)
    sent: list[str] = []
    try:
        with watch(endpoint, run_id) as w:
            w.wait_sample(200)
            replies = [r.ok for r in w.session.get(keys.config("plant", "plant"), timeout=5.0) if r.ok is not None]
            config = codec.decode(replies[0].payload.to_bytes())
            assert isinstance(config, Config)
            w.session.put(keys.control(), codec.encode(Control("go", "a second go", config.body.token)))

            @settings(max_examples=400, deadline=None, database=None, derandomize=True,
                      suppress_health_check=list(HealthCheck))
            @given(payloads(keys))
            def put(case: tuple[str, bytes]) -> None:
                w.session.put(case[0], case[1], congestion_control=zenoh.CongestionControl.BLOCK)
                sent.append(case[0])

            put()
        _, err = proc.communicate(timeout=300)
    finally:
        stop(proc)
    assert proc.returncode == 0, err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    (tmp_path / "ref").mkdir()
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "ref"), "--quiet"]) == 0
    ref = json.loads((tmp_path / "ref" / "results.json").read_text())
    assert res["complete"] and res["samples"] == ref["samples"] == N
    for key in ("broadcasts", "switch_broadcasts", "heartbeat_broadcasts", "final_error", "initial_error", "mean_interval_s"):
        assert res[key] == ref[key], key
    assert res["messages"]["per_link"] == ref["messages"]["per_link"]
    assert res["messages"]["per_sender"] == ref["messages"]["per_sender"]
    for name in ("trace.csv", "events.csv"):
        assert (tmp_path / "o" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
    assert all(p["exit_code"] == 0 for p in res["processes"]), res["processes"]
    # what was put on a key someone subscribes to was dropped there and counted, per key
    assert len(sent) >= 400 and res["decode_errors"] > len(sent) // 2
    by_key = res["decode_errors_by_key"]
    for key in ("msg/h1", "sense/h0", "actuate/h1", "round", "routed", "telemetry", "ctl", "report/plant/plant"):
        assert by_key.get(key, 0) > 0, (key, by_key)
    assert "orchestrator: dropped a payload on" in err  # once per key, then only counted
    assert processes_of_run(run_id) == []
