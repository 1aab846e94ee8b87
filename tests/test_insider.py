"""A compromised agent host, drawn by hypothesis (issue 30.1): agent host h0's own credentials and the
run's token (h0 reads it from its own configuration), and messages on h0's own keys only, the keys
its access control lets it put on: its broadcasts (msg/h0) of samples netem has already routed, of
samples past the run, of other agents, twice in one batch, with states of the wrong size or not
finite; its event-clock batches (ahead/h0) on a lock-step run; its inputs (actuate/h0) of samples
past the run or of agents not its own. Every one of them must be dropped where it arrives: the run
ends complete with the counts, trace and events of the undisturbed run (the in-process engine, bit
for bit), every process alive to the end. (An insider's report body: tests/test_security.py; a
message of a sample still to come is h0 lying about its own agent, which no receiver can tell from
the truth: docs/security.md.)"""
from __future__ import annotations

import csv
import json
import queue
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from etswarm.contracts import codec
from etswarm.contracts.keys import Keys
from etswarm.contracts.messages import KINDS, Actuate, Ahead, Broadcast, Broadcasts, Config
from etswarm.contracts.scenario import load
from etswarm.orchestrator.cli import main
from etswarm.runtime.zenoh_setup import zenoh_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import small, write
from tests.zenoh_helpers import etswarm, free_endpoint, stop, watch

DURATION = 6.0
N = 6_000  # samples: long enough that every drawn message is put while the run goes (checked)
MARGIN = 50  # samples behind the newest telemetry: routed for sure
ROGUE = 9  # an agent id of no host


def _newest(w: Any) -> int:
    """The newest sample the plant's telemetry has shown, without waiting."""
    while True:
        try:
            topic, msg = w.events.get_nowait()
        except queue.Empty:
            return int(w.sample)
        if topic == "telemetry":
            w.sample = max(w.sample, msg.sample)


states = st.one_of(st.just(np.array([1e3, -1e3])), st.just(np.zeros(3)), st.just(np.array([np.inf, 0.0])),
                   st.just(np.array([np.nan, 1.0])), st.just(np.zeros(1)))
senders = st.sampled_from([1, 1, 2, ROGUE])
# where a message's sample lies: a fraction of the samples routed so far, or past the run's end
when = st.one_of(st.floats(0.0, 1.0).map(lambda f: ("past", f)), st.integers(N + 1, 2**31 - 1).map(lambda k: ("beyond", k)))


@st.composite
def forgeries(draw: Any) -> tuple[str, Any]:
    which = draw(st.sampled_from(["broadcasts", "broadcasts", "ahead", "actuate"]))
    state = draw(states)  # one shape per batch: the codec sends a batch's states as one matrix (other bytes: test_fuzz.py)
    items = draw(st.lists(st.tuples(senders, st.integers(0, 2**31 - 1), st.sampled_from(KINDS)), min_size=1, max_size=3))
    return which, (draw(when), [(*item, state) for item in items], draw(st.booleans()))


def _message(keys: Keys, which: str, drawn: Any, now: int) -> tuple[str, Any]:
    (where, value), items, final = drawn
    k = int(value * max(0, now - MARGIN)) if where == "past" else int(value)
    if which == "actuate":  # inputs of samples past the run, or of agents not h0's (admission refuses both)
        k = k if where == "beyond" else min(k, now - MARGIN)
        inputs = {sender: np.zeros(1) for sender, *_ in items}
        if where == "past":
            inputs[ROGUE] = np.zeros(1)  # a foreign agent in any input of a sample already stepped
        return keys.actuate("h0"), Actuate(k, "h0", inputs, {sender: 1 for sender, *_ in items}, final)
    batch = tuple(Broadcast(sender, k, seq, kind, state) for sender, seq, kind, state in items)
    if which == "ahead":
        return keys.ahead("h0"), Ahead(max(0, k - 1), "h0", min(k, N), batch)
    return keys.broadcasts("h0"), Broadcasts(k, "h0", batch)


def test_an_insider_on_its_own_keys_changes_no_count_and_crashes_nothing(tmp_path: Path) -> None:
    path = write(tmp_path, small(DURATION))
    endpoint, run_id = free_endpoint(), f"insider-{tmp_path.name[-16:].replace('_', '-')}"
    proc = etswarm("run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--listen", endpoint, "--run-id", run_id)
    keys = Keys(run_id)
    put: list[str] = []
    try:
        with watch(endpoint, run_id, tmp_path / "o") as w:
            w.wait_sample(500)
            conf = json.loads((tmp_path / "o" / ".auth" / "agent-h0.json").read_text())
            conf.pop("id")
            creds = tmp_path / "h0.json"
            creds.write_text(json.dumps(conf))
            with zenoh.open(zenoh_config("client", connect=[endpoint], file=creds)) as session:
                configs = [codec.decode(r.ok.payload.to_bytes()) for r in session.get(keys.config("agent", "h0"), timeout=10.0)
                           if r.ok is not None]
                assert any(isinstance(c, Config) and c.body.token for c in configs)  # h0's own: it holds the token

                @settings(max_examples=300, deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck))
                @given(forgeries())
                def forge(case: tuple[str, Any]) -> None:
                    now = _newest(w)
                    if now >= N - MARGIN:
                        return
                    key, message = _message(keys, case[0], case[1], now)
                    session.put(key, codec.encode(message), congestion_control=zenoh.CongestionControl.BLOCK)
                    put.append(key)

                forge()
                still_running = _newest(w) < N
        _, err = proc.communicate(timeout=300)
    finally:
        stop(proc)
    assert proc.returncode == 0, err
    assert still_running and len(put) >= 200, (len(put), "the run ended before the drill did: lengthen it")
    assert "internal error" not in err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    (tmp_path / "ref").mkdir()
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "ref"), "--quiet"]) == 0
    ref = json.loads((tmp_path / "ref" / "results.json").read_text())
    assert res["complete"] and res["samples"] == ref["samples"] == N
    for key in ("broadcasts", "switch_broadcasts", "final_error", "initial_error"):
        assert res[key] == ref[key], key
    assert res["messages"]["per_link"] == ref["messages"]["per_link"]
    assert res["messages"]["per_sender"] == ref["messages"]["per_sender"]
    # inputs counted where received, the protocol's own only: each host's provisional input at every sample, and a
    # final one at every sample where its agent (one a host) got a delivery (same-sample deliveries on this network)
    graph = next(iter(load(path).graphs.values()))
    senders: dict[int, set[int]] = {}
    for row in csv.DictReader((tmp_path / "o" / "events.csv").open()):
        senders.setdefault(int(row["sample"]), set()).add(int(row["agent"]))
    finals = sum(len(set().union(*(graph.neighbours(i) for i in who))) for who in senders.values())
    assert res["plumbing"]["actuation"] == 4 * N + finals
    for name in ("trace.csv", "events.csv"):
        assert (tmp_path / "o" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
    assert all(p["exit_code"] == 0 for p in res["processes"]), res["processes"]
    assert res["decode_errors"] > 0  # dropped where they arrived, and counted (a stale batch of a sample without a round is only held)
