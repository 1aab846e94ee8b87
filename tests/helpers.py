"""Small scenario builders shared by the tests."""
from __future__ import annotations

import copy
import json
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import msgpack
from etswarm.contracts import bounded, codec
from etswarm.contracts.messages import Report
from etswarm.contracts.reports import REPORTS
from etswarm.contracts.toml_writer import dumps

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def raw(name: str = "consensus_fixed") -> dict[str, Any]:
    """The raw TOML dict of a shipped scenario, to modify in a test."""
    with open(SCENARIOS / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


def small(duration: float = 2.0, **changes: Any) -> dict[str, Any]:
    """consensus_fixed shortened to `duration` seconds, with top-level changes applied."""
    data = copy.deepcopy(raw())
    data["duration"] = duration
    data.update(changes)
    return data


def to_toml(data: dict[str, Any]) -> str:
    return dumps(data)


def write(tmp_path: Path, data: dict[str, Any], name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(to_toml(data), encoding="utf-8")
    return path


def distributed_is_inprocess(data: dict[str, Any], out: Path, duration: float, *extra: str) -> dict[str, Any]:
    """The scenario `data` cut to its first `duration` seconds, run in process and distributed (one process
    per agent unless `extra` says otherwise): the same broadcasts and the same events.csv and trace.csv, byte
    for byte. For an example whose long run checks its model against an independent implementation in
    process: the distributed engine's part is that it runs the model's rules as the in-process engine does,
    which the first seconds, with their events, show as well as the whole run (whose lock-step samples cost
    a round of messages each). Returns the distributed run's results.json."""
    from etswarm.orchestrator.cli import main

    short = copy.deepcopy(data)
    short["duration"] = duration
    path = write(out, short, "distributed_is_inprocess.toml")
    results = {}
    for engine in ("inprocess", "distributed"):
        assert main(["run", str(path), "--engine", engine, "--out", str(out / f"short-{engine}"), "--quiet",
                     *(extra if engine == "distributed" else ())]) == 0
        results[engine] = json.loads((out / f"short-{engine}" / "results.json").read_text())
    assert results["distributed"]["engine"] == "distributed" and results["distributed"]["complete"]
    assert results["distributed"]["broadcasts"] == results["inprocess"]["broadcasts"]
    assert sum(results["inprocess"]["broadcasts"].values()) > len(results["inprocess"]["broadcasts"]), "no event after t = 0"
    for name in ("events.csv", "trace.csv"):
        assert (out / "short-distributed" / name).read_bytes() == (out / "short-inprocess" / name).read_bytes(), name
    return results["distributed"]


def diverging(duration: float = 8.0) -> dict[str, Any]:
    """A scenario that validates (its sampled loop is stable under continuous broadcast) and still
    diverges: A = 100 I grows like e^(100 t) and B = I, and c = 1e9 means no follower broadcasts after
    t = 0, so every estimate is an open-loop prediction and u_i = K z_hat_i grows with it; the states
    leave the floating-point range after about 7 s."""
    data = small(duration)
    data["dynamics"]["A"] = [[100.0, 0.0], [0.0, 100.0]]
    data["dynamics"]["B"] = [[1.0, 0.0], [0.0, 1.0]]
    data.pop("gains", None)
    data["trigger"]["c"] = 1e9
    return data


def tls_files(folder: Path, cn: str, alt_names: str) -> Path:
    """A test certificate authority and a hub certificate for `cn` (subjectAltName `alt_names`, e.g.
    "IP:127.0.0.1"), made with openssl in `folder` (the caller skips where openssl is missing); returns
    the hub's Zenoh TLS settings file (the CA beside its key and certificate)."""
    def ssl(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60, cwd=folder)

    ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2", "-subj", "/CN=etswarm-test-ca")
    ssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "hub.key", "-out", "hub.csr", "-subj", f"/CN={cn}")
    (folder / "ext.cnf").write_text(f"subjectAltName={alt_names}\n")
    ssl("x509", "-req", "-in", "hub.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out", "hub.pem", "-days", "2",
        "-extfile", "ext.cnf")
    conf = folder / "hub-tls.json"
    conf.write_text(json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(folder / "ca.pem"),
                                                               "listen_private_key": str(folder / "hub.key"),
                                                               "listen_certificate": str(folder / "hub.pem")}}}}))
    return conf


def report_body(role: str, **fields: Any) -> dict[str, Any]:
    """A complete report body of `role` as it goes on the wire, `fields` in place of the defaults."""
    return {**bounded.dump(REPORTS[role]()), **fields}


def raw_report(role: str, name: str, body: Any, token: str = "") -> bytes:
    """A report on the wire with any body at all: what an insider with the run's token can put."""
    return msgpack.packb({"v": codec.VERSION, "k": "report", "role": role, "name": name, "body": body, "t": token},
                         use_bin_type=True)  # type: ignore[no-any-return]


def wire_report(role: str, name: str, token: str = "", **fields: Any) -> Report:
    """The Report the codec gives for a complete body with `fields` changed (a wrong one refused, and said why)."""
    msg = codec.decode(raw_report(role, name, report_body(role, **fields), token))
    assert isinstance(msg, Report)
    return msg
