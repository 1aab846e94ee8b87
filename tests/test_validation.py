"""Every validation error names the key path, the value and what is expected; exit code 2."""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import SCENARIOS, raw, write


def problems(tmp_path: Path, data: dict[str, Any], capsys: pytest.CaptureFixture[str]) -> list[str]:
    path = write(tmp_path, data)
    assert main(["validate", str(path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines and all(line.startswith(f"{path}: ") for line in lines)
    return [line[len(f"{path}: "):] for line in lines]


def test_shipped_scenarios_are_valid(capsys: pytest.CaptureFixture[str]) -> None:
    files = sorted(str(p) for p in SCENARIOS.glob("*.toml"))
    assert len(files) >= 3
    assert main(["validate", *files]) == 0
    assert capsys.readouterr().out.count(": ok") == len(files)


def test_unknown_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["trigger"]["sigmaa"] = 0.5
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("trigger.sigmaa: 0.5 -- unknown key") and "sigma" in line


def test_missing_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    del data["dt"]
    del data["agents"][2]["x0"]
    lines = problems(tmp_path, data, capsys)
    assert "dt: '<missing>' -- required key is missing" in lines
    assert "agents[2].x0: '<missing>' -- required key is missing" in lines


def test_matrix_shapes_name_the_matrix_and_both_shapes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["dynamics"]["B"] = [[0.0, 1.0]]
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("dynamics.B:") and "B matrix" in line and "(2, m)" in line and "(1, 2)" in line and "(2, 2)" in line
    data = raw()
    data["gains"]["P"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("gains.P:") and "(2, 2)" in line and "(3, 3)" in line
    data = raw()
    data["dynamics"]["A"] = [[1.0, 1.0]]
    assert any(p.startswith("dynamics.A:") and "(1, 2)" in p for p in problems(tmp_path, data, capsys))


def test_x0_of_wrong_length(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["agents"][1]["x0"] = [1.0, 2.0, 3.0]
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("agents[1].x0: [1.0, 2.0, 3.0] -- x0 of length 2")


def test_not_stabilizable(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["dynamics"]["B"] = [[1.0], [0.0]]
    del data["gains"]["P"]
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("dynamics:") and "stabilizable" in line


def test_agent_id_used_twice(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["agents"][3]["id"] = 2
    lines = problems(tmp_path, data, capsys)
    assert "agents[3].id: 2 -- a unique agent id; 2 is already used by agents[2]" in lines


def test_edge_to_unknown_agent(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["graphs"]["G1"]["edges"].append([2, 9])
    data["graphs"]["G1"]["leader_edges"].append([0, 7])
    lines = problems(tmp_path, data, capsys)
    assert "graphs.G1.edges[2]: [2, 9] -- an edge between known agents; 9 is not an agent id" in lines
    assert any(p.startswith("graphs.G1.leader_edges[2]: [0, 7]") and "7 is not an agent id" in p for p in lines)


def test_edge_to_a_leader_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["graphs"]["G1"]["edges"].append([0, 2])
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("graphs.G1.edges[2]: [0, 2]") and "leader_edges" in line


def test_follower_without_a_path_from_a_leader(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw("consensus_switching")
    data["graphs"]["G2"]["edges"] = [[1, 4], [2, 4]]  # follower 3 cut off in G2
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("graphs.G2: [3] -- every follower with a path from a leader") and "4.4" in line


def test_dwell_time_violation(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw("consensus_switching")
    data["topology"]["schedule"][2]["t"] = data["topology"]["schedule"][1]["t"] + 0.3
    lines = problems(tmp_path, data, capsys)
    assert any(p.startswith("topology.schedule[2].t:") and "dwell_min = 0.5" in p and "Assumption 4.5" in p
               and "found 0.3 s" in p for p in lines)
    data = raw("consensus_switching")
    data["topology"]["schedule"] = [{"t": 0.0, "graph": "G1"}, {"t": 3.0, "graph": "G2"}]
    lines = problems(tmp_path, data, capsys)
    assert any(p.startswith("topology.schedule[1].t: 3.0") and "dwell_max = 2.5" in p for p in lines)


def test_schedule_with_unknown_graph_and_off_grid_time(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw("consensus_switching")
    data["topology"]["schedule"][1]["graph"] = "G9"
    data["topology"]["schedule"][2]["t"] = 1.6965
    lines = problems(tmp_path, data, capsys)
    assert any(p.startswith("topology.schedule[1].graph: 'G9' -- the name of a graph") for p in lines)
    assert any(p.startswith("topology.schedule[2].t: 1.6965 -- a whole number of samples") for p in lines)


def test_p_not_symmetric_positive_definite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["gains"]["P"] = [[-1.0, 0.0], [0.0, 2.0]]
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("gains.P: [[-1.0, 0.0], [0.0, 2.0]] -- a positive definite P")


def test_p_failing_its_riccati_inequality(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["gains"]["P"] = [[1.0, 0.0], [0.0, 1.0]]
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("gains.P:") and "delta = 0.267949" in line and "Riccati" in line


@pytest.mark.parametrize("value", [0.0, 1.0, 1.5, -0.1])
def test_sigma_outside_open_unit_interval(tmp_path: Path, capsys: pytest.CaptureFixture[str], value: float) -> None:
    data = raw()
    data["trigger"]["sigma"] = value
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith(f"trigger.sigma: {value} -- a number strictly between 0 and 1")
    data = raw()
    data["trigger"]["agents"]["2"]["sigma"] = value
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith(f"trigger.agents.2.sigma: {value}")


@pytest.mark.parametrize("key", ["dt", "duration"])
@pytest.mark.parametrize("value", [0, -0.001])
def test_dt_and_duration_must_be_positive(tmp_path: Path, capsys: pytest.CaptureFixture[str], key: str, value: float) -> None:
    data = raw()
    data[key] = value
    (line,) = problems(tmp_path, data, capsys)
    assert line == f"{key}: {value} -- a positive number of seconds"


@pytest.mark.parametrize("name", ["../../etc/x", "", ".hidden", "a/b", "x" * 65, "tab\there"])
def test_a_name_that_is_no_folder_name_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    """The name is the default output folder runs/<name>: it must not climb out of runs/ or hide."""
    data = raw()
    data["name"] = name
    (line,) = problems(tmp_path, data, capsys)
    assert line == (f"name: {name!r} -- 1-64 letters, digits, spaces, '.', '_' or '-', not starting with '.' "
                    "(it names the output folder runs/<name>)")


def test_several_problems_are_all_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = copy.deepcopy(raw())
    data["dt"] = -1
    data["trigger"]["sigma"] = 2
    data["agents"][0]["role"] = "boss"
    lines = problems(tmp_path, data, capsys)
    assert len(lines) == 3
    assert any(p.startswith("agents[0].role: 'boss' -- one of 'leader', 'follower'") for p in lines)


def test_bad_toml_and_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("dt = [1,\n")
    assert main(["validate", str(bad)]) == 2
    assert "valid TOML" in capsys.readouterr().err
    assert main(["validate", str(tmp_path / "nope.toml")]) == 2
    assert "a readable scenario file" in capsys.readouterr().err
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b'name = "x"\n\xd0\x00\xff')
    assert main(["validate", str(binary)]) == 2
    assert f"file: '{binary}' -- a TOML text file in UTF-8 (byte 11 is not UTF-8)" in capsys.readouterr().err


def test_run_refuses_an_invalid_scenario_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["trigger"]["sigma"] = 3
    path = write(tmp_path, data)
    out = tmp_path / "out"
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(out)]) == 2
    assert "trigger.sigma" in capsys.readouterr().err
    assert not out.exists()


def test_given_threshold_needs_c(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    del data["trigger"]["agents"]
    (line,) = problems(tmp_path, data, capsys)
    assert line.startswith("trigger.c: '<missing>' -- a positive c for threshold = 'given'")
