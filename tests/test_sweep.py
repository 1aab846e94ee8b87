"""etswarm sweep: a grid, validated first, one reproducible table."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.studies.sweep import as_run, parse_set

from tests.helpers import small, write


def test_a_row_says_the_threshold_its_run_used() -> None:
    assert as_run({"mode": "given", "c": {"1": 0.015, "2": 0.02237}}) == "given c = 0.015, 0.02237"
    assert as_run({"mode": "certified", "c": {"1": 2.2e-05, "2": 2.2e-05}}) == "certified c = 2.2e-05"
    assert as_run({"mode": None}) == "-" and as_run(None) == "-" and as_run({}) == "-"
    many = as_run({"mode": "given", "c": {str(i): 0.01 * i for i in range(1, 10)}})
    assert many.endswith(", ... (9)") and many.startswith("given c = 0.01, 0.02")


def test_parse_set_reads_toml_scalars() -> None:
    assert parse_set("netem.loss=0,0.1,0.5") == ("netem.loss", [0, 0.1, 0.5])
    assert parse_set("trigger.rule=continuous") == ("trigger.rule", ["continuous"])


def test_sweep_table_and_reproducibility(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, small(1.0))
    args = ["sweep", str(path), "--set", "netem.loss=0,0.3", "--set", "trigger.heartbeat=0,20", "--jobs", "2"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    printed = capsys.readouterr().out
    assert "| netem.loss | trigger.heartbeat | final error (norm) |" in printed and printed.count("\n| 0 |") == 2 and printed.count("\n| 0.3 |") == 2
    rows = json.loads((tmp_path / "a" / "sweep.json").read_text())
    assert [r["setting"] for r in rows] == [{"netem.loss": a, "trigger.heartbeat": b} for a in (0, 0.3) for b in (0, 20)]
    assert rows[0]["dropped"] == 0 and rows[2]["dropped"] > 0 and rows[3]["heartbeats"] > 0
    thresholds = {json.dumps(json.loads((tmp_path / "a" / "-".join(f"{k}={v}" for k, v in r["setting"].items()) / "results.json")
                                        .read_text())["threshold"]) for r in rows}
    assert len(thresholds) == 1 and all(r["as_run"] == as_run(json.loads(next(iter(thresholds)))) != "-" for r in rows)
    assert "| threshold as run |" in printed and f"| {rows[0]['as_run']} |" in printed  # what each point ran with (issue 27.1)
    for row in rows:  # one definition of the times to 10% and 1%: the run's own (orchestrator/outputs/record.py error_series)
        name = "-".join(f"{k}={v}" for k, v in row["setting"].items())
        res = json.loads((tmp_path / "a" / name / "results.json").read_text())
        assert (row["time_to_10pct_s"], row["time_to_1pct_s"]) == (res["time_to_10pct_s"], res["time_to_1pct_s"])
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "sweep.json").read_text() == (tmp_path / "b" / "sweep.json").read_text()


def test_a_distributed_sweep_gives_the_in_process_table(tmp_path: Path) -> None:
    """A sweep on the distributed engine (it crashed on an option only `etswarm run` derived) agrees
    with the in-process sweep, row for row."""
    path = write(tmp_path, small(0.5))
    args = ["sweep", str(path), "--set", "netem.loss=0,0.3"]
    assert main([*args, "--out", str(tmp_path / "d"), "--engine", "distributed"]) == 0
    assert main([*args, "--out", str(tmp_path / "i")]) == 0
    assert (tmp_path / "d" / "sweep.json").read_text() == (tmp_path / "i" / "sweep.json").read_text()
    assert json.loads((tmp_path / "d" / "netem.loss=0.3" / "results.json").read_text())["engine"] == "distributed"


def test_sweep_validates_every_setting_before_running(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, small(1.0))
    assert main(["sweep", str(path), "--set", "netem.loss=0,1.5", "--out", str(tmp_path / "o")]) == 2
    assert "netem.loss: 1.5 -- a probability in [0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_swept_trigger_key_that_another_key_overrides_is_refused_with_the_key_that_wins(tmp_path: Path,
                                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """threshold = "certified" takes the certified c_i: sweeping trigger.c would run one scenario
    twice. The sweep is refused before anything runs, naming what wins and how to change it; a trigger
    key that does reach the agents is not named, and with threshold = "given" the same sweep runs."""
    from etswarm.orchestrator.studies.sweep import unused_keys

    data = small(0.05)
    data["trigger"]["threshold"] = "certified"
    del data["trigger"]["agents"]  # (their c would win too: below)
    data["trigger"]["c"] = 0.05
    path = write(tmp_path, data)
    args = ["sweep", str(path), "--set", "trigger.c=0.01,0.1", "--set", "trigger.heartbeat=0,20", "--jobs", "1"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert ('--set: \'trigger.c=0.01,0.1\' -- a value that reaches the agents; trigger.threshold = "certified" wins (every agent '
            "takes its certified c_i of (4-20)): add --set trigger.threshold=given") in err, err
    assert "trigger.heartbeat" not in err  # the heartbeat does reach them
    assert not (tmp_path / "o").exists()
    assert main([*args, "--set", "trigger.threshold=given", "--out", str(tmp_path / "g")]) == 0
    sets = [("trigger.c", [1, 2]), ("netem.loss", [0, 0.1])]
    settings = [{"trigger.c": c, "netem.loss": loss} for c in (1, 2) for loss in (0, 0.1)]
    assert unused_keys(sets, settings, ["a", "a", "a", "a"]) != [] and unused_keys(sets, settings, ["a", "a", "b", "b"]) == []
    per_agent = {"trigger": {"c": 0.1, "agents": {"2": {"c": 0.3}, "1": {"c": 0.2}}}}
    assert "trigger.agents.{1,2}.c win over [trigger] c" in unused_keys(sets, settings, ["a"] * 4, per_agent)[0][1]
