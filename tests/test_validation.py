"""Every validation error names the key path, the value and what is expected; exit code 2."""
from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any

import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import ROOT, SCENARIOS, raw, small, write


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


def test_an_agent_is_its_id_and_x0_and_only_a_model_with_leaders_asks_its_role(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The arm's and the formation's files give no role (every agent of a leaderless model is one of its
    agents); a role there is still accepted, and the consensus model, which has leaders, requires it."""
    arm = tomllib.loads((SCENARIOS / "arm_switch_1s.toml").read_text())
    assert all("role" not in a for a in arm["agents"]) and "leader_edges" not in arm["graphs"]["loop"]
    assert main(["validate", str(SCENARIOS / "arm_switch_1s.toml"), str(SCENARIOS / "formation_stopgo.toml")]) == 0
    out = capsys.readouterr().out
    assert "arm_switch_1s.toml: ok (2 agents, 1 graph, 20,000 samples of 0.001 s)" in out and "formation_stopgo.toml: ok (6 agents, " in out
    arm["agents"][0]["role"] = "follower"
    assert main(["validate", str(write(tmp_path, arm))]) == 0
    capsys.readouterr()
    data = raw()
    del data["agents"][2]["role"]
    assert "agents[2].role: '<missing>' -- required key is missing" in problems(tmp_path, data, capsys)


@pytest.mark.parametrize("file, model", [("examples/dfj/dfj_4agents.toml", "average consensus"),
                                         ("examples/yang2016/example.toml", "leaderless consensus"),
                                         ("scenarios/formation_stopgo.toml", "formation_stopgo")])
def test_a_leaderless_model_refuses_a_leader_even_one_no_edge_reaches(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                                     file: str, model: str) -> None:
    """A leader no edge touches would be an exogenous state in the plant that no agent reads: refused by
    name; one in an edge is told to leave its role out, not to add the leader edges the model refuses."""
    data = tomllib.loads((ROOT / file).read_text())
    last = max(a["id"] for a in data["agents"])
    data["agents"].append({"id": last + 1, "role": "leader", "x0": data["agents"][0]["x0"]})
    lines = problems(tmp_path, data, capsys)
    assert f'agents: [{last + 1}] -- no agent with role = "leader": {model} has none (leave role out)' in lines, lines
    data["agents"][0]["role"] = "leader"
    first = data["agents"][0]["id"]
    assert any(f"is a leader (model {data.get('model')!r} needs no leader: leave its role out)" in line and f" {first} " in line
               for line in problems(tmp_path, data, capsys))


def test_a_period_longer_than_the_run_is_said_not_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A recording period or a link's up/down period longer than the run is kept (a scenario cut short
    keeps its periods without harm) and said, by validate and by run; within the run, nothing is said."""
    data = raw()
    data["duration"] = 1.0
    data["record"] = {"every": 10**6}
    data["netem"] = {"updown": {"p_up": 0.5, "period": 1e12}}
    path = write(tmp_path, data)
    assert main(["validate", str(path)]) == 0
    err = capsys.readouterr().err
    assert (f"{path}: warning: record.every = 1,000,000 samples is longer than the run (1,000): only t = 0 and the last sample "
            "are recorded") in err
    assert f"{path}: warning: netem.updown.period = 1e+12 s is longer than the run (1 s): each link's state is drawn once" in err
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "etswarm: warning: record.every = 1,000,000 samples" in err and "etswarm: warning: netem.updown.period" in err
    assert (tmp_path / "o" / "trace.csv").read_text().count("\n") == 3  # the header, t = 0 and t = 1 s
    data["record"], data["netem"] = {"every": 1000}, {"updown": {"p_up": 0.5, "period": 1.0}}
    assert main(["validate", str(write(tmp_path, data))]) == 0
    assert "warning" not in capsys.readouterr().err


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
    assert capsys.readouterr().err.strip() == f"{tmp_path / 'nope.toml'}: not found"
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


# -- what a new user meets (issue: first contact) ------------------------------------------------------
def test_a_missing_file_an_empty_file_and_deep_toml_get_one_clear_line_each(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(tmp_path / "nope.toml")]) == 2
    assert capsys.readouterr().err.strip() == f"{tmp_path / 'nope.toml'}: not found"
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    assert main(["validate", str(empty)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    keys = [line.split(": ")[1] for line in lines]
    assert len(keys) == len(set(keys)), lines  # each problem once
    assert {"agents", "dt", "duration", "graphs", "name"} <= set(keys)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 3000 + "]" * 3000 + "\n")
    assert main(["validate", str(deep)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nested less deeply" in err and "Traceback" not in err


def test_a_mistyped_key_gets_did_you_mean_and_a_duplicate_id_does_not_cascade(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = raw()
    data["durtion"] = data.pop("duration")
    found = problems(tmp_path, data, capsys)
    assert any(line.startswith("durtion: 20.0 -- unknown key; did you mean 'duration'?") for line in found), found
    data = raw()
    data["agents"][2]["id"] = 1
    assert problems(tmp_path, data, capsys) == ["agents[2].id: 1 -- a unique agent id; 1 is already used by agents[1]"]


def test_more_samples_than_the_bound_need_allow_long(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for key, value in (("duration", 1e9), ("dt", 1e-300)):
        data = raw()
        data[key] = value
        [line] = problems(tmp_path, data, capsys)
        assert line.startswith("duration: ") and "at most 2,000,000 samples, or --allow-long" in line and " h in-process" in line
    data = raw()
    data["duration"] = 1e9
    assert main(["validate", str(write(tmp_path, data)), "--allow-long"]) == 0
    assert "1,000,000,000,000 samples" in capsys.readouterr().out


def test_a_scenario_whose_sampled_loop_is_unstable_is_refused_with_its_spectral_radius(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 1024-follower ring fed by the leader every 128th follower: lambda_min(H) is tiny, so the
    Riccati gain is large and at dt = 1 ms the loop diverges even with a broadcast at every sample
    (it did, at sample 134, before validation knew)."""
    from etswarm.models.consensus.generate import scenario

    [line] = problems(tmp_path, scenario(1024, "ring", 0, leader_every=128), capsys)
    assert line.startswith("dt: 0.001 -- a sampling period at which the sampled closed loop is stable") and "spectral radius" in line
    assert "a dt of" in line and "s or less would do" in line


@pytest.mark.parametrize("n, graph", [(1024, "ring"), (512, "ring"), (32, "random")])
def test_generate_makes_a_stable_loop_and_a_certified_c_whatever_n(tmp_path: Path, n: int, graph: str,
                                                                 capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from etswarm.contracts.scenario import load
    from etswarm.models.consensus.design import design, follower_matrices
    from etswarm.models.consensus.sampled_loop import sampled_loop

    monkeypatch.chdir(tmp_path)
    assert main(["generate", "--followers", str(n), "--graph", graph]) == 0
    written = tmp_path / f"generated_{graph}_{n}.toml"  # in the current folder, not in scenarios/
    assert written.exists() and "the certified c" in capsys.readouterr().out
    s = load(written)
    d = design(s)
    assert sampled_loop(s.params.A, s.params.B, d.K, s.dt, follower_matrices(s)).stable
    assert all(c <= d.c_certified[i] for i, c in s.params.trigger.estimate.c.items())
    assert '"' not in written.read_text().split("\n[[agents]]")[0].split("\n", 2)[2].split(" = ")[0]  # bare keys


def test_generate_is_the_models_and_says_which_models_can(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """`etswarm generate` asks the model (GeneratesScenarios): its options in --help, a model without
    the capability refused with the fix, an unknown option refused, nothing written then."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as help_:
        main(["generate", "--help"])
    assert help_.value.code == 0 and "--followers N" in capsys.readouterr().out
    assert main(["generate", "--model", "formation_stopgo", "--followers", "3"]) == 2
    assert "--model: 'formation_stopgo' -- a model that generates scenarios" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["generate", "--followers", "3", "--rings", "2"])
    assert "unrecognized arguments: --rings 2" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["validate", "x.toml", "--rings", "2"])  # a command that takes no plug-in options refuses what it does not know
    assert list(tmp_path.iterdir()) == []
    assert main(["generate", "--followers", "3", "-o", "three.toml", "--seed", "4"]) == 0
    assert (tmp_path / "three.toml").read_text().startswith("# generated by: etswarm generate --followers 3 --seed 4\n")


def test_a_generated_random_graph_converges_and_a_large_given_c_is_flagged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The 32-follower random graph with c = 0.05 (23 000x the certified c) grew 12 -> 116 over 20 s;
    generate's own c (certified: a broadcast at nearly every sample) does not grow, and the summary
    says which is which."""
    import json

    ok, loose = tmp_path / "ok.toml", tmp_path / "loose.toml"
    assert main(["generate", "--followers", "32", "--graph", "random", "--duration", "4", "-o", str(ok)]) == 0
    assert main(["generate", "--followers", "32", "--graph", "random", "--duration", "4", "--c", "0.05", "-o", str(loose)]) == 0
    assert "convergence is not guaranteed" in capsys.readouterr().out
    assert main(["run", str(ok), "--engine", "inprocess", "--out", str(tmp_path / "ok")]) == 0
    text = capsys.readouterr().out
    res = json.loads((tmp_path / "ok" / "results.json").read_text())
    assert max(res["final_error"].values()) < 2 * max(res["initial_error"].values())
    assert "warning: the error grew" not in text and "x the certified c" not in text
    assert main(["run", str(loose), "--engine", "inprocess", "--out", str(tmp_path / "loose")]) == 0
    text = capsys.readouterr().out
    assert "x the certified c of (4-20): convergence is not guaranteed" in text


def test_the_in_process_engine_refuses_options_it_would_ignore(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = SCENARIOS / "consensus_fixed.toml"
    assert main(["run", str(path), "--engine", "inprocess", "--agents-per-process", "2", "--out", str(tmp_path)]) == 2
    assert "--agents-per-process: 2 -- no value with --engine inprocess" in capsys.readouterr().err


def test_the_summary_speaks_the_users_words(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from etswarm.orchestrator.outputs.results import Results
    from etswarm.orchestrator.outputs.summary import summary

    assert main(["run", str(SCENARIOS / "consensus_fixed.toml"), "--engine", "inprocess", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    header = text.splitlines()[1]
    assert "switch" not in header  # a fixed topology has no switch broadcasts to show
    assert "plumbing" not in text and "netem routed" not in text
    assert "samples/s" in text and "wall time" in text and "within 10% of the largest initial one from t = " in text
    res = json.loads((tmp_path / "results.json").read_text())
    grown = dict(res, final_error={i: 1000 * v for i, v in res["final_error"].items()})
    assert "warning: the error grew" in summary(Results.from_json(grown))
    interrupted = dict(res, complete=False, error="interrupted (SIGINT) at sample 0", samples=0,
                       messages={"per_link": {}, "delivered": 0, "per_sender": {}, "broadcasts": 0})
    assert "deliveries" not in summary(Results.from_json(interrupted))


def test_generate_says_when_its_ring_cannot_converge_within_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 64-ring fed by the leader at every 8th follower has a time constant near 200 s: a 2 s run cannot
    converge, and generate says so with the numbers; an 8-ring over 20 s (time constant 4 s) gets no warning."""
    assert main(["generate", "--followers", "64", "--duration", "2", "-o", str(tmp_path / "slow.toml")]) == 0
    out = capsys.readouterr().out
    assert "warning: the sampled loop's spectral radius is 0.99999" in out and "a run of 2 s" in out and "will not converge" in out
    assert main(["generate", "--followers", "8", "--duration", "20", "-o", str(tmp_path / "fine.toml")]) == 0
    assert "warning" not in capsys.readouterr().out


def test_a_generated_scenario_converges_within_its_default_duration(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 27.2: without --duration, the run lasts 3 time constants of its sampled loop (leader edges
    added until that fits in 20 s), and the run does converge in it."""
    from etswarm.contracts.scenario import load
    from etswarm.models.consensus.generate import AUTO_LONGEST_S, TIME_CONSTANTS, time_constant

    path = tmp_path / "g.toml"
    assert main(["generate", "--followers", "64", "-o", str(path)]) == 0  # leader edges every 8th -> every follower
    out = capsys.readouterr().out
    assert "warning" not in out and "(the default: 3 time constants of the sampled loop" in out
    s = load(path)
    found = time_constant(s)
    assert found is not None and 2.0 <= s.duration <= AUTO_LONGEST_S and TIME_CONSTANTS * found[1] <= s.duration
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    res = json.loads((tmp_path / "run" / "results.json").read_text())
    assert res["complete"] and res["time_to_10pct_s"] is not None and res["time_to_10pct_s"] < s.duration
    assert max(res["final_error"].values()) < 0.1 * max(res["initial_error"].values())


def test_misspelt_values_get_a_suggestion_and_every_problem_shows_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = copy.deepcopy(raw("consensus_fixed"))
    data["trigger"]["rule"] = "estimat"
    data["dt"] = -1
    data["duraton"] = data.pop("duration")
    lines = problems(tmp_path, data, capsys)
    assert any(line.startswith("trigger.rule: 'estimat' -- did you mean 'estimate'? one of") for line in lines)
    assert any(line.startswith("duraton: ") and "did you mean 'duration'?" in line for line in lines)
    assert any(line.startswith("dt: -1") for line in lines)
    data = copy.deepcopy(raw("consensus_fixed"))
    data["trigger"]["threshold"] = "certifed"
    assert any("did you mean 'certified'?" in line for line in problems(tmp_path, data, capsys))


@pytest.mark.parametrize("change, words", [
    (lambda d: d.update(netem={"delay": 10**9}), "netem.delay: 1000000000 -- fewer samples than the run has (2,000)"),
    (lambda d: d.update(netem={"delay_ms": 1e9}), "netem.delay_ms: 1000000000.0 -- milliseconds >= 0 and shorter than the run"),
    (lambda d: d.update(netem={"updown": {"p_up": 0.5, "period": 1e300}}), "netem.updown.period: 1e+300 -- a positive number of seconds"),
    (lambda d: d.update(netem={"faults": [{"kind": "crash", "agent": 1, "t": 100.0}]}), "netem.faults[0].t: 100.0 -- a time in seconds inside the run"),
])
def test_netem_numbers_beyond_the_run_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], change: Any, words: str) -> None:
    data = copy.deepcopy(raw("consensus_fixed"))
    data["duration"] = 2.0
    change(data)
    assert any(line.startswith(words) for line in problems(tmp_path, data, capsys)), words


def test_an_arm_switching_period_below_one_sample_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = copy.deepcopy(raw("arm_switch_1s"))
    data["switching"]["period"] = 1e-9
    assert any(line.startswith("switching.period: 1e-09 -- a whole, positive number of samples") for line in problems(tmp_path, data, capsys))
    data = copy.deepcopy(raw("arm_switch_1s"))
    data["duration"] = 5.0  # the shipped 10 s transient: a warning, the run is still valid (check-model shortens runs)
    path = write(tmp_path, data)
    assert main(["validate", str(path)]) == 0
    assert "arm.transient = 10 s is not shorter than the run (5 s)" in capsys.readouterr().err
    data["switching"]["period"] = 1e12  # no switch in the run: valid, and said
    assert main(["validate", str(write(tmp_path, data))]) == 0
    assert "switching.period = 1e+12 s is not shorter than the run (5 s): no switch happens" in capsys.readouterr().err


def test_every_agent_has_a_state_of_one_length_when_the_model_does_not_fix_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tests.helpers import ROOT

    data = tomllib.loads((ROOT / "examples" / "dfj" / "dfj_4agents.toml").read_text())
    data["agents"][1]["x0"] = [0.2, 0.5]
    assert problems(tmp_path, data, capsys) == ["agents[1].x0: [0.2, 0.5] -- a state of 1 numbers, as agent 1's (every agent's state has one length)"]


def test_average_consensus_needs_a_connected_graph(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tests.helpers import ROOT

    data = tomllib.loads((ROOT / "examples" / "dfj" / "dfj_4agents.toml").read_text())
    data["graphs"]["P"]["edges"] = [[1, 2], [3, 4]]
    [line] = problems(tmp_path, data, capsys)
    assert line.startswith("graphs: ['P'] -- a connected graph: agents [3, 4] are not linked to agent 1")


def test_arm_substeps_are_bounded(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = copy.deepcopy(raw("arm_switch_1s"))
    data["arm"]["substeps"] = 10**9
    assert any(line.startswith("arm.substeps: 1000000000 -- at most 10,000 RK4 steps a sample") for line in problems(tmp_path, data, capsys))


def test_every_error_of_etswarm_crosses_a_process_boundary_whole() -> None:
    """A study's failing point comes back from a pool process or a Dask worker pickled: its error must
    read the same there (a ScenarioError came back as the characters of its message, joined by '; ')."""
    import pickle

    from etswarm.contracts.codec import DecodeError
    from etswarm.contracts.errors import Problem, RunError, ScenarioError
    from etswarm.contracts.plugins import PluginError
    from etswarm.orchestrator.cluster.secret import LabError
    from etswarm.orchestrator.outputs.record import Diverged
    from etswarm.orchestrator.studies.conformance import ModelCheckFailed
    from etswarm.orchestrator.studies.executor import ClusterLost, RunInterrupted, VersionMismatch
    from etswarm.runtime.bus import Crashed, RoleFailed, Stopped

    errors: list[BaseException] = [
        ScenarioError([Problem("trigger.sigma", 3.0, "a number strictly between 0 and 1"), Problem("dt", -1, "a positive number")], "seed1"),
        ScenarioError([], "FILE: not found"), RunError("plant died"), Diverged("at sample 3"), PluginError("model", "x:Y", "importable"),
        RoleFailed("agent/h0", ValueError("boom")), Stopped("told to stop"), Crashed("agent 3 crashed"), ModelCheckFailed("shapes"),
        VersionMismatch("1 vs 2"), ClusterLost("gone"), RunInterrupted("ctrl-c"), LabError("bad signature"), DecodeError("bad"),
    ]
    for exc in errors:
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and str(back) == str(exc), (type(exc).__name__, str(back))
        if isinstance(exc, ScenarioError):
            assert back.problems == exc.problems and back.lines() == exc.lines()  # type: ignore[attr-defined]


def test_the_summary_says_plainly_when_a_run_did_not_converge(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A run too short for its loop: the summary does not only leave out the "within 10%" line, it says
    that the error is still above 10% at the end and how many followers' errors grew."""
    path = write(tmp_path, small(0.5))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "not converged: at the end of the run (t = 0.5 s) some follower's error is above 10% of the largest initial one" in out
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    grew = sum(res["final_error"][i] > res["initial_error"][i] for i in res["initial_error"])
    assert grew and f"{grew} of 4 followers' errors grew over the run" in out
