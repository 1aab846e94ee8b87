"""etswarm regress: the shipped baselines hold, and a changed trigger constant is caught."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import ROOT, SCENARIOS, small, write
from tests.helpers import diverging as diverging_scenario


def test_shipped_baselines_hold_on_the_distributed_engine(capsys: pytest.CaptureFixture[str]) -> None:
    """The switching scenario at full length (its graph switches 20 times), every agent in one host
    process. The other shipped scenarios are the in-process baselines bit for bit on the distributed
    engine in tests/test_distributed.py (consensus_fixed at full length there too)."""
    files = [str(SCENARIOS / "consensus_switching.toml")]
    assert main(["regress", str(ROOT / "tests" / "baselines.json"), *files, "--agents-per-process", "4"]) == 0
    out = capsys.readouterr().out
    assert out.count(": ok") == 1 and "total messages 2789 (baseline 2789, +0)" in out


def test_shipped_baselines_hold_on_the_event_clock(capsys: pytest.CaptureFixture[str]) -> None:
    """The event clock's counts are the virtual clock's, exactly: the same baselines, the same tolerance,
    one process per agent (the other scenarios on the event clock: tests/test_event_clock.py)."""
    files = [str(SCENARIOS / "consensus_fixed.toml")]  # (containment on the event clock: tests/test_event_clock.py)
    assert main(["regress", str(ROOT / "tests" / "baselines.json"), *files, "--clock", "event"]) == 0
    out = capsys.readouterr().out
    assert out.count(": ok") == 1 and "total messages 2714 (baseline 2714, +0)" in out


def test_a_changed_trigger_constant_fails_and_update_accepts_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = small(1.5)
    path = write(tmp_path, data)
    baseline = tmp_path / "baseline.json"
    args = ["--engine", "inprocess"]
    assert main(["regress", str(baseline), str(path), "--update", *args]) == 0
    assert main(["regress", str(baseline), str(path), *args]) == 0
    capsys.readouterr()
    changed = copy.deepcopy(data)
    changed["trigger"]["agents"]["2"]["c"] = data["trigger"]["agents"]["2"]["c"] / 2  # a tighter threshold: more messages
    write(tmp_path, changed)
    assert main(["regress", str(baseline), str(path), *args]) == 1
    captured = capsys.readouterr()
    assert "consensus_fixed: REGRESSION" in captured.out
    assert "  agent 2: messages " in captured.out and "> baseline" in captured.out and "allowed up to" in captured.out
    assert "etswarm: regression against" in captured.err
    before = json.loads(baseline.read_text())
    assert main(["regress", str(baseline), str(path), *args, "--tolerance-pct", "1000", "--error-tolerance", "100"]) == 0  # escape hatches
    assert main(["regress", str(baseline), str(path), "--update", *args]) == 0
    assert json.loads(baseline.read_text()) != before
    assert main(["regress", str(baseline), str(path), *args]) == 0


def test_fewer_messages_pass_and_say_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = small(1.0)
    path = write(tmp_path, data)
    baseline = tmp_path / "b.json"
    assert main(["regress", str(baseline), str(path), "--update", "--engine", "inprocess"]) == 0
    looser = copy.deepcopy(data)
    for agent in looser["trigger"]["agents"].values():
        agent["c"] *= 3
    write(tmp_path, looser)
    capsys.readouterr()
    assert main(["regress", str(baseline), str(path), "--engine", "inprocess", "--error-tolerance", "100"]) == 0
    assert "fewer messages than the baseline" in capsys.readouterr().out


def test_bad_baselines_are_input_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, small(0.5))
    assert main(["regress", str(tmp_path / "none.json"), str(path)]) == 2
    assert "create one with --update" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["regress", str(tmp_path / "bad.json"), str(path)]) == 2
    (tmp_path / "empty.json").write_text(json.dumps({"schema": 1, "scenarios": {}}))
    assert main(["regress", str(tmp_path / "empty.json"), str(path)]) == 2
    assert "an entry for consensus_fixed (add it with --update)" in capsys.readouterr().err


def test_two_files_of_one_name_are_refused_and_a_failed_run_is_no_baseline(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    one, other = write(tmp_path, small(0.5), "one.toml"), write(tmp_path, small(0.5, seed=2), "other.toml")
    baseline = tmp_path / "b.json"
    assert main(["regress", str(baseline), str(one), str(other), "--update", "--engine", "inprocess"]) == 2
    assert f"FILE: '{other}' -- a scenario whose name is not also that of {one} ('consensus_fixed'" in capsys.readouterr().err
    assert not baseline.exists()
    assert main(["regress", str(baseline), str(one), "--update", "--engine", "inprocess"]) == 0
    kept = json.loads(baseline.read_text())
    diverging = write(tmp_path, diverging_scenario(), "one.toml")  # no broadcast corrects e^(100 t): the run diverges
    capsys.readouterr()
    assert main(["regress", str(baseline), str(diverging), "--update", "--engine", "inprocess"]) == 1
    assert "consensus_fixed: NOT updated, the run did not complete: the run diverged" in capsys.readouterr().out
    assert json.loads(baseline.read_text())["scenarios"] == kept["scenarios"]


def test_each_clock_keeps_its_own_tolerance() -> None:
    """A baseline recorded on the virtual clock (tolerance 0) is checked on the wall clock with the wall
    clock's defaults, 5% and 0.25, not with the virtual clock's zero (they were applied before)."""
    from etswarm.orchestrator.studies.regress import Tolerance, tolerances

    flat = {"messages": 0, "messages_pct": 0.0, "error_rel": 1e-9}  # as earlier versions wrote it: the virtual clock's
    assert tolerances(flat, "virtual") == Tolerance(0, 0.0, 1e-9)
    assert tolerances(flat, "wall") == Tolerance(0, 5.0, 0.25)
    both = {"virtual": flat, "wall": {"messages": 3, "messages_pct": 10.0, "error_rel": 0.5}}
    assert tolerances(both, "wall") == Tolerance(3, 10.0, 0.5)
    assert tolerances(both, "wall", messages_pct=1.0) == Tolerance(3, 1.0, 0.5)  # the command line wins
    assert tolerances({}, "virtual") == Tolerance(0, 0.0, 1e-9)


def test_shipped_arm_baselines_hold_in_process(capsys: pytest.CaptureFixture[str]) -> None:
    """The chapter-2 loops' messages (q and tau) and final errors, exactly; the formation's baseline
    (250 000 samples, a minute in-process) is left to `etswarm regress` outside the suite."""
    files = [str(SCENARIOS / f"arm_switch_{p}s.toml") for p in (1, 3)]
    assert main(["regress", str(ROOT / "tests" / "baselines.json"), *files, "--engine", "inprocess", "--jobs", "2"]) == 0
    assert capsys.readouterr().out.count(": ok") == 2
