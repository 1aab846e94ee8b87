"""Leaderless average consensus with the DFJ 2012 rule (models/average/model.py, rule "dfj")."""
from __future__ import annotations

import copy
import csv
import json
import math
import tomllib
from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import small, to_toml

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "dfj_4agents.toml"


def test_the_four_agents_reach_the_average_with_few_broadcasts_in_both_engines(tmp_path: Path) -> None:
    outs = {}
    for engine in ("inprocess", "distributed"):
        assert main(["run", str(SCENARIO), "--engine", engine, "--out", str(tmp_path / engine), "--quiet"]) == 0
        outs[engine] = json.loads((tmp_path / engine / "results.json").read_text())
    ref, dist = outs["inprocess"], outs["distributed"]
    assert ref["objective"] == "average consensus" and ref["complete"]
    assert max(ref["final_error"].values()) < 1e-3 and ref["initial_error"]["1"] == pytest.approx(0.15)
    assert sum(ref["broadcasts"].values()) < 0.01 * 4 * ref["samples"]
    # c_i = sqrt(sigma a (1 - a d_i) / d_i): the ends of the path have d = 1, the middle d = 2
    assert ref["threshold"]["c"]["1"] == pytest.approx(math.sqrt(0.9 * 0.4 * 0.6)) and ref["threshold"]["c"]["2"] == pytest.approx(math.sqrt(0.036))
    with open(tmp_path / "inprocess" / "trace.csv") as fh:
        last = list(csv.DictReader(fh))[-1]
    assert sum(float(last[f"x_{i}_0"]) for i in range(1, 5)) / 4 == pytest.approx(0.25, abs=1e-12)  # the average is kept
    assert dist["broadcasts"] == ref["broadcasts"] and dist["final_error"] == ref["final_error"]
    assert (tmp_path / "distributed" / "events.csv").read_bytes() == (tmp_path / "inprocess" / "events.csv").read_bytes()


def test_a_too_large_a_and_dfj_on_linear_agents_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with open(SCENARIO, "rb") as fh:
        data = tomllib.load(fh)
    data["trigger"]["a"] = 0.5
    bad = tmp_path / "bad.toml"
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 2
    assert "trigger.a: 0.5 -- 0 < a < 1 / d_max = 0.5 (d_max = 2)" in capsys.readouterr().err
    linear = copy.deepcopy(small(1.0))
    linear["trigger"] = {"rule": "dfj", "sigma": 0.9, "a": 0.4}
    (tmp_path / "linear.toml").write_text(to_toml(linear))
    assert main(["validate", str(tmp_path / "linear.toml")]) == 2
    assert "this one is for single integrators" in capsys.readouterr().err


def test_ten_agents_on_a_random_graph_self_triggered_reach_the_average_the_same_in_both_engines(tmp_path: Path) -> None:
    with open(HERE / "random10.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["trigger"]["rule"] = "self_triggered"
    data["duration"] = 5.0
    path = tmp_path / "r10.toml"
    path.write_text(to_toml(data))
    outs = {}
    for engine, extra in (("inprocess", []), ("distributed", ["--agents-per-process", "5"])):
        assert main(["run", str(path), "--engine", engine, "--out", str(tmp_path / engine), "--quiet", *extra]) == 0
        outs[engine] = json.loads((tmp_path / engine / "results.json").read_text())
    ref = outs["inprocess"]
    assert max(ref["final_error"].values()) < 0.1 * max(ref["initial_error"].values())
    assert sum(ref["broadcasts"].values()) < 0.01 * 10 * ref["samples"]
    assert outs["distributed"]["broadcasts"] == ref["broadcasts"]
    assert (tmp_path / "distributed" / "events.csv").read_bytes() == (tmp_path / "inprocess" / "events.csv").read_bytes()
