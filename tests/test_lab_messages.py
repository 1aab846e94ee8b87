"""The lab's messages (contracts/lab.py) on the one codec: each round-trips bit for bit; a field of the
wrong type, out of its bound, missing or extra is a DecodeError naming it; no mutation of any of them,
signed with the lab's own secret, makes a daemon raise; the site router's notices arrive whole however
the pipe cuts them."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import pytest
from etswarm.contracts import codec
from etswarm.contracts.bounded import DecodeError, check_declared
from etswarm.contracts.lab import (
    LAB_KINDS,
    MOST_FRAME,
    Asked,
    AskEnd,
    AskInfo,
    AskSpawn,
    AskStatus,
    DaemonInfo,
    Declined,
    Ended,
    Frames,
    Placed,
    ProcessStatus,
    Signed,
    SiteNotice,
    Spawned,
    frame,
)
from etswarm.contracts.messages import Refusal
from etswarm.orchestrator.cluster.daemon import Daemon, Site
from etswarm.orchestrator.cluster.secret import Secret
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.test_daemons import secret_file

ASKED = Asked("m1", "r1", "ab12", time.time())
H0 = Placed("agent", "h0", (1, 2))
EXAMPLES: list[Any] = [
    AskInfo(ASKED), AskSpawn(ASKED, (H0,), (H0, Placed("plant", "plant", ())), "ab", 10.0), AskStatus(ASKED, "h0"), AskEnd(ASKED),
    DaemonInfo("ab12", "m1", "host.example", 2, 16, 14, "0a1b", ("r1",), 4242),
    Spawned("ab12", "host", {"h0": 17}), ProcessStatus("ab12", None, "still running", ("a", "b"), 17),
    ProcessStatus("ab12", -9, "killed by SIGKILL", (), None), Ended("ab12", {"h0": 0, "h1": None}, {"h0": ("x",)}, {"h0": 17}),
    Declined("ab12", "no"), Signed(b"\x00\x01", b"m" * 32), SiteNotice("up", "h0"), SiteNotice("listening"),
]


def test_every_lab_message_round_trips_and_every_kind_is_covered() -> None:
    assert {type(m) for m in EXAMPLES} == set(LAB_KINDS)
    for m in EXAMPLES:
        back = codec.decode(codec.encode(m))
        assert back == m and type(back) is type(m), m


def test_a_field_of_the_wrong_type_or_bound_is_named() -> None:
    def packed(m: Any, **change: Any) -> bytes:
        body = msgpack.unpackb(codec.encode(m), raw=False, strict_map_key=False)
        body.update(change)
        return bytes(msgpack.packb({k: v for k, v in body.items() if v is not ...}, use_bin_type=True))

    spawn = EXAMPLES[1]
    for m, change, why in (
        (spawn, {"lease_s": "10"}, "field 'lease_s': expected a finite number"),
        (spawn, {"lease_s": float("inf")}, "field 'lease_s': expected a finite number"),
        (spawn, {"hub_zid": "AB"}, "field 'hub_zid': expected the hub's Zenoh id in hex"),
        (spawn, {"processes": [{"role": "agent", "name": "h0"}]}, "field 'processes'[0]: field 'agents' is missing"),
        (spawn, {"processes": [{"role": "agent", "name": "h0", "agents": list(range(3)), "x": 1}]}, "unknown field 'x'"),
        (spawn, {"asked": {"daemon": "m1", "run": "r1", "nonce": "NOT HEX", "time": 1.0}}, "field 'asked'.nonce: expected lowercase hex"),
        (spawn, {"everyone": ...}, "field 'everyone' is missing"),
        (EXAMPLES[4], {"cores": 0}, "field 'cores': expected an integer >= 1"),
        (EXAMPLES[4], {"runs": ["r1"] * 10_001}, "field 'runs': expected a list of at most 10000 items"),
        (EXAMPLES[5], {"pids": {"h0": True}}, "field 'pids'['h0']: expected an integer"),
        (EXAMPLES[5], {"pids": {"h 0": 1}}, "field 'pids' key: expected a name"),
        (EXAMPLES[8], {"exit_codes": {"h0": 999}}, "field 'exit_codes'['h0']: expected an integer >= -256 and below 256"),
        (EXAMPLES[10], {"mac": "text"}, "field 'mac': expected at most 32 bytes"),
        (EXAMPLES[11], {"what": "rm -rf"}, "field 'what': expected one of listening"),
        (EXAMPLES[11], {"detail": "x" * 4001}, "field 'detail': expected a string of at most 4000 characters"),
    ):
        with pytest.raises(DecodeError, match=why.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[").replace("]", r"\]")):
            codec.decode(packed(m, **change))


def test_a_declaration_cannot_drift_from_its_dataclass() -> None:
    @dataclasses.dataclass(frozen=True)
    class Drifted:
        a: int
        b: int
        FIELDS = {"a": None}

    with pytest.raises(TypeError, match="FIELDS declares"):
        check_declared(Drifted)


JUNK = st.one_of(st.none(), st.booleans(), st.text(max_size=8), st.binary(max_size=8), st.floats(allow_nan=True, allow_infinity=True),
                 st.integers(-(2**63), 2**64 - 1), st.lists(st.integers(-5, 5), max_size=3),
                 st.dictionaries(st.text(max_size=3), st.integers(-3, 3) | st.none(), max_size=2))


def _mutate(draw: st.DrawFn, value: Any, depth: int = 0) -> Any:
    """The value with one part (this one, or one inside it) replaced by junk."""
    if isinstance(value, dict) and value and depth < 4 and draw(st.booleans()):
        key = draw(st.sampled_from(sorted(value, key=repr)))
        return {**value, key: _mutate(draw, value[key], depth + 1)}
    if isinstance(value, list) and value and depth < 4 and draw(st.booleans()):
        i = draw(st.integers(0, len(value) - 1))
        return [*value[:i], _mutate(draw, value[i], depth + 1), *value[i + 1:]]
    if isinstance(value, dict) and draw(st.booleans()):
        return {**value, draw(st.text(max_size=4)): draw(JUNK)}
    return draw(JUNK)


@st.composite
def mutated(draw: st.DrawFn, messages: list[Any]) -> bytes:
    body = msgpack.unpackb(codec.encode(draw(st.sampled_from(messages))), raw=False, strict_map_key=False)
    for _ in range(draw(st.integers(1, 3))):
        body = _mutate(draw, body)
    return bytes(msgpack.packb(body, use_bin_type=True))


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated(EXAMPLES))
def test_a_mutated_lab_message_decodes_checked_or_is_a_decode_error(payload: bytes) -> None:
    try:
        msg = codec.decode(payload)
    except DecodeError:
        return
    assert type(msg) in LAB_KINDS or isinstance(msg, Refusal), msg  # a mutation may keep it valid; then it round-trips
    assert codec.decode(codec.encode(msg)) == msg


def test_a_daemon_answers_every_mutated_request_signed_with_the_labs_own_secret(tmp_path: Path) -> None:
    """An insider with the secret: whatever it signs, the daemon answers (a refusal, or a reply) and starts
    nothing (no slot is free: a spawn that is right in every field is refused for room, not started)."""
    secret = Secret.load(secret_file(tmp_path / "lab.key"))
    d = Daemon("m1", ["tcp/127.0.0.1:1"], secret, slots=0, state=tmp_path / "state")
    fresh = dataclasses.replace(ASKED, time=time.time())
    requests = [dataclasses.replace(m, asked=fresh) for m in EXAMPLES if isinstance(m, (AskInfo, AskSpawn, AskStatus, AskEnd))]

    @settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(mutated(requests), st.sampled_from(["info", "spawn", "status", "end"]))
    def answered(body: bytes, kind: str) -> None:
        answer = codec.decode(d._answer(kind, secret.seal(body)))
        assert isinstance(answer, (Refusal, Signed)), answer
        if isinstance(answer, Signed):
            assert isinstance(secret.open_signed(codec.encode(answer)), (DaemonInfo, Declined, Ended, ProcessStatus, Spawned))

    try:
        answered()
    finally:
        for run in list(d.sites):
            d._end(run, "test over")
    assert d.sites == {}


def test_frames_arrive_whole_however_the_stream_is_cut() -> None:
    notices = [SiteNotice("listening"), SiteNotice("up", "h0"), SiteNotice("failed", "é" * 100), SiteNotice("orchestrator seen")]
    stream = b"".join(frame(codec.encode(n)) for n in notices)
    for cut in (1, 2, 3, 5, 7, 64, len(stream)):
        frames = Frames()
        got = [codec.decode(f) for i in range(0, len(stream), cut) for f in frames.feed(stream[i:i + cut])]
        assert got == notices and not frames.broken and not frames.buffer
    frames = Frames()
    assert list(frames.feed((MOST_FRAME + 1).to_bytes(4, "big") + b"x" * 10)) == [] and frames.broken


def test_a_site_takes_its_routers_notices_and_what_is_not_one_is_its_failure(tmp_path: Path) -> None:
    """A stand-in router on a real pipe writes notices, a frame that is no notice, and exits."""
    notices = [SiteNotice("listening"), SiteNotice("up", "h0"), SiteNotice("up", "h1"), SiteNotice("orchestrator seen"),
               SiteNotice("orchestrator gone")]
    data = b"".join(frame(codec.encode(n)) for n in notices) + frame(b"\xc1 junk")
    script = f"import sys, time\nfor b in {[data[i:i + 3] for i in range(0, len(data), 3)]!r}:\n sys.stdout.buffer.write(b); sys.stdout.buffer.flush()\n"
    router = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    site = Site("r1", tmp_path, router, [])
    try:
        site.read()  # until the stand-in exits
    finally:
        router.wait(timeout=120)
    assert site.listening.is_set() and site.orchestrator_seen.is_set() and site.orchestrator_gone
    assert site.up == {"h0", "h1"} and "not a notice" in site.failed


def test_no_lab_message_takes_a_kind_of_the_runs_messages() -> None:
    """The lab's "end" request and the orchestrator's "end" control are two kinds (they once shared one,
    and every wall-clock run lost its end control to the lab's decoder)."""
    from etswarm.contracts.messages import CONTROLS, Control

    for kind in CONTROLS:
        assert codec.decode(codec.encode(Control(kind, "why", "tok"))) == Control(kind, "why", "tok")
    assert codec.decode(codec.encode(AskEnd(ASKED))) == AskEnd(ASKED)
