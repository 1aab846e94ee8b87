"""DIR/run.rrd: read back with rerun's own reader and checked against results.json."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow as pa
import pytest
from etswarm.orchestrator.cli import main
from rerun.chunk import RrdReader

from tests.helpers import small, write


def scalars(path: Path, entity: str) -> list[Any]:
    chunks = RrdReader(str(path)).stream().filter(content=entity, is_static=False).to_chunks()
    values: list[Any] = []
    for chunk in chunks:
        batch: pa.RecordBatch = chunk.to_record_batch()
        values += batch.column("Scalars:scalars").to_pylist()
    return values


def entities(path: Path) -> set[str]:
    return {str(c.entity_path) for c in RrdReader(str(path)).stream().to_chunks()}


@pytest.mark.parametrize("engine", ["distributed", "inprocess"])
def test_recording_matches_results(tmp_path: Path, engine: str) -> None:
    data = small(2.0)
    data["netem"] = {"updown": {"p_up": 0.5, "period": 0.5}}
    path = write(tmp_path, data)
    assert main(["run", str(path), "--engine", engine, "--out", str(tmp_path / "o"), "--quiet"]) == 0
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    rrd = tmp_path / "o" / "run.rrd"
    assert res["files"]["recording"] == "run.rrd" and rrd.stat().st_size > 0
    names = entities(rrd)
    for i in ("1", "2", "3", "4"):
        assert {f"/error/{i}", f"/state/{i}", f"/trajectory/{i}", f"/events/{i}"} <= names
    assert {"/messages/cumulative", "/topology", "/links/1-2", "/links/1-4", "/summary", "/state/0"} <= names
    for i, final in res["final_error"].items():
        errors = scalars(rrd, f"/error/{i}")
        assert len(errors) == 2001 and errors[-1] == [final] and errors[0] == [res["initial_error"][i]]
    total = sum(res["broadcasts"].values()) + sum(res["switch_broadcasts"].values())
    assert scalars(rrd, "/messages/cumulative")[-1] == [float(total)]
    assert len(scalars(rrd, "/events/2")) == res["broadcasts"]["2"] + res["switch_broadcasts"]["2"]
    # the states relative to the leader, what converges (issue 27): x_i - x_0 of the trace, sample by sample
    trace = [line.split(",") for line in (tmp_path / "o" / "trace.csv").read_text().splitlines()]
    head, rows = trace[0], trace[1:]
    col = {name: k for k, name in enumerate(head)}
    relative = scalars(rrd, "/relative/3")
    assert len(relative) == len(rows) and all(len(r) == 2 for r in relative)
    for r, row in zip(relative[::250], rows[::250], strict=True):
        assert r == [float(row[col[f"x_3_{c}"]]) - float(row[col[f"x_0_{c}"]]) for c in (0, 1)]
    assert "/relative/0" not in names  # the leader is the reference, not a series
    # every agent's series in the report's colour (tab10 by its place among the agents: the leader 0 first)
    from etswarm.orchestrator.outputs.rrd import TAB10

    for k, i in enumerate(("1", "2", "3", "4"), start=1):
        for entity in (f"/error/{i}", f"/events/{i}"):
            static = RrdReader(str(rrd)).stream().filter(content=entity, is_static=True).to_chunks()
            colours = [c for chunk in static for name in chunk.to_record_batch().schema.names if name.endswith(":colors")
                       for c in chunk.to_record_batch().column(name).to_pylist()]
            r, g, b = TAB10[k]
            assert colours == [[(r << 24) | (g << 16) | (b << 8) | 0xFF]], (entity, colours)


def test_virtual_clock_recordings_are_deterministic(tmp_path: Path) -> None:
    path = write(tmp_path, small(1.0))
    for name in ("a", "b"):
        assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / name), "--quiet", "--run-id", "same"]) == 0
    rerun = Path(sys.executable).parent / "rerun"
    out = subprocess.run([str(rerun), "rrd", "compare", str(tmp_path / "a" / "run.rrd"), str(tmp_path / "b" / "run.rrd")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_a_large_run_is_recorded_as_one_entity_of_many_series(tmp_path: Path) -> None:
    """Above 32 followers, errors, states, events and intervals are one entity each (a chunk per entity,
    not one per agent): the same numbers, each series named."""
    path = tmp_path / "ring.toml"
    assert main(["generate", "--followers", "40", "--duration", "0.2", "--c", "0.02", "-o", str(path)]) == 0
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--quiet", "--trace", "csv"]) == 0
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    rrd = tmp_path / "o" / "run.rrd"
    names = entities(rrd)
    assert {"/error", "/state", "/relative", "/events", "/intervals", "/trajectory", "/messages/cumulative"} <= names
    assert len(scalars(rrd, "/relative")[-1]) == 40 * 2
    assert not any(n.startswith("/error/") or n.startswith("/events/") for n in names)
    errors = scalars(rrd, "/error")
    assert len(errors) == 201 and len(errors[-1]) == 40
    assert errors[-1] == [res["final_error"][str(i)] for i in range(1, 41)]
    total = sum(res["broadcasts"].values()) + sum(res["switch_broadcasts"].values())
    assert len(scalars(rrd, "/events")) == total and scalars(rrd, "/messages/cumulative")[-1] == [float(total)]
    assert len(scalars(rrd, "/intervals")) == total - 40  # every broadcast after each sender's first


@pytest.mark.parametrize("name", sorted(p.stem for p in (Path(__file__).parent.parent / "scenarios").glob("*.toml")))
def test_every_shipped_scenarios_recording_reads_back(tmp_path: Path, name: str) -> None:
    """Each shipped scenario, cut to 1 s (its switches inside it), recorded and read back with rerun's
    own reader: an error and an event series per follower, the cumulative count ending at the run's
    broadcasts. (The full-length formation's run.rrd, 4.2 MB, is README's "Recordings".)"""
    from tests.helpers import raw

    data = raw(name)
    data["duration"] = min(1.0, float(data["duration"]))
    if "topology" in data and "schedule" in data["topology"]:
        data["topology"]["schedule"] = [e for e in data["topology"]["schedule"] if e["t"] < data["duration"]]
    path = write(tmp_path, data)
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    rrd = tmp_path / "o" / "run.rrd"
    names = entities(rrd)
    for i in res["broadcasts"]:
        assert f"/error/{i}" in names and f"/events/{i}" in names
    total = sum(res["broadcasts"].values()) + sum(res["switch_broadcasts"].values())  # (heartbeats are among the broadcasts)
    assert total > 0 and scalars(rrd, "/messages/cumulative")[-1] == [float(total)]
