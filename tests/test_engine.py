"""The in-process engine end to end: convergence, results.json, determinism, baselines."""
from __future__ import annotations

import copy
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.outputs.record import write_atomic

from tests.helpers import SCENARIOS, raw, small, write

REQUIRED = {"scenario", "engine", "seed", "complete", "threshold", "design", "broadcasts", "switch_broadcasts",
            "mean_interval_s", "min_interval_s", "final_error", "initial_error"}


def run(path: Path, out: Path, *extra: str) -> dict[str, Any]:
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(out), "--quiet", *extra]) == 0
    return json.loads((out / "results.json").read_text())


@pytest.mark.parametrize("name", ["consensus_fixed", "consensus_switching", "containment"])
def test_shipped_scenarios_converge_tenfold(tmp_path: Path, name: str) -> None:
    res = run(SCENARIOS / f"{name}.toml", tmp_path)
    assert REQUIRED <= res.keys()
    assert res["complete"] is True and res["engine"] == "inprocess" and res["samples"] == 20000
    for i, e0 in res["initial_error"].items():
        assert res["final_error"][i] < e0 / 10, f"follower {i}: {e0} -> {res['final_error'][i]}"
    assert res["threshold"]["mode"] == "given"
    assert res["design"]["P_source"] == "given"
    trace = (tmp_path / "trace.csv").read_text().splitlines()
    assert trace[0].startswith("sample,t,error_1,error_2,error_3,error_4")
    events = (tmp_path / "events.csv").read_text().splitlines()
    assert len(events) - 1 == sum(res["broadcasts"].values()) + sum(res["switch_broadcasts"].values())


def test_mean_intervals_come_close_to_the_dissertation(tmp_path: Path) -> None:
    res = run(SCENARIOS / "consensus_fixed.toml", tmp_path)
    reported = {"1": 0.044, "2": 0.024, "3": 0.080, "4": 0.017}
    for i, v in reported.items():
        assert res["mean_interval_s"][i] == pytest.approx(v, rel=0.05)


def test_switching_run_counts_switch_broadcasts_and_reports_switches(tmp_path: Path) -> None:
    res = run(SCENARIOS / "consensus_switching.toml", tmp_path)
    assert len(res["switches"]) == 14 and res["switches"][0] == {"sample": 0, "t": 0.0, "graph": "G1"}
    assert all(v > 0 for v in res["switch_broadcasts"].values())
    assert res["design"]["delta_min"] == pytest.approx(0.1392, abs=1e-4)


def test_two_runs_give_identical_results(tmp_path: Path) -> None:
    path = write(tmp_path, small(2.0))
    a = run(path, tmp_path / "a")
    b = run(path, tmp_path / "b")
    for key in ("wall_time_s", "run_id"):  # the only keys that differ between two runs
        a.pop(key), b.pop(key)
    assert a == b
    assert (tmp_path / "a" / "trace.csv").read_bytes() == (tmp_path / "b" / "trace.csv").read_bytes()


def test_agent_declaration_order_does_not_matter(tmp_path: Path) -> None:
    data = small(2.0)
    reordered = copy.deepcopy(data)
    reordered["agents"] = list(reversed(reordered["agents"]))
    a = run(write(tmp_path, data, "a.toml"), tmp_path / "a")
    b = run(write(tmp_path, reordered, "b.toml"), tmp_path / "b")
    assert a["broadcasts"] == b["broadcasts"] and a["final_error"] == b["final_error"]


def test_continuous_and_periodic_baselines(tmp_path: Path) -> None:
    data = small(1.0)
    data["trigger"] = {"rule": "continuous"}
    res = run(write(tmp_path, data, "c.toml"), tmp_path / "c")
    assert set(res["broadcasts"].values()) == {1000}
    assert res["threshold"] == {"mode": None, "c": None}
    data["trigger"] = {"rule": "periodic", "period": 30}
    res = run(write(tmp_path, data, "p.toml"), tmp_path / "p")
    assert set(res["broadcasts"].values()) == {math.ceil(1000 / 30)}
    assert all(v == pytest.approx(0.030) for v in res["mean_interval_s"].values())


def test_certified_threshold_is_one_switch_away(tmp_path: Path) -> None:
    path = write(tmp_path, small(0.2))
    res = run(path, tmp_path / "cert", "--threshold", "certified")
    assert res["threshold"]["mode"] == "certified"
    assert res["threshold"]["c"]["1"] == pytest.approx(2.31e-5, rel=0.01)
    assert min(v for v in res["min_interval_s"].values() if v) >= res["design"]["tau_bound_s"]["1"]
    # the certified threshold is tiny: agents broadcast at nearly every sample
    assert min(res["broadcasts"].values()) > 100


def test_json_flag_prints_the_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, small(0.1))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((tmp_path / "o" / "results.json").read_text())


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path: Path) -> None:
    target = tmp_path / "results.json"
    write_atomic(target, '{"old": true}\n')

    with pytest.raises(TypeError):
        write_atomic(target, object())  # type: ignore[arg-type]
    assert target.read_text() == '{"old": true}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_interrupted_run_writes_partial_results(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from etswarm.orchestrator.outputs import progress

    def interrupt(self: progress.ProgressBar, done: int) -> None:
        if done == 300:
            raise KeyboardInterrupt

    monkeypatch.setattr(progress.ProgressBar, "__call__", interrupt)
    path = write(tmp_path, small(1.0))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--quiet"]) == 130
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False and res["samples"] == 300 and "interrupted" in res["error"]


def test_every_subcommand_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    from etswarm.orchestrator.cli import parser

    names = list(parser()._subparsers._group_actions[0].choices)  # type: ignore[union-attr]
    assert {"run", "validate", "design"} <= set(names)
    for name in names:
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0
        assert "usage: etswarm " + name in capsys.readouterr().out


def test_design_json_reports_delta_min(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", str(SCENARIOS / "consensus_switching.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert round(out["delta_min"], 4) == 0.1392
    assert {"P", "K", "k1", "k2", "k3", "beta", "c_certified", "tau_bound_s", "lambda_min"} <= out.keys()
    assert raw("consensus_switching")["gains"]["P"] == out["P"]


def test_design_is_text_for_every_model_and_json_on_request(capsys: pytest.CaptureFixture[str]) -> None:
    """The linear model's own table (TabulatesDesign); a model without one gets its design as lines of text."""
    assert main(["design", str(SCENARIOS / "consensus_fixed.toml")]) == 0
    assert "certified c" in capsys.readouterr().out
    assert main(["design", str(SCENARIOS / "arm_switch_1s.toml")]) == 0
    text = capsys.readouterr().out
    assert text.startswith("design of arm_switch_1s (model arm_switched; --json for JSON)") and "{" not in text
    m1 = next(line.split()[1] for line in text.splitlines() if line.split()[:1] == ["m1"])
    assert main(["design", str(SCENARIOS / "arm_switch_1s.toml"), "--json"]) == 0
    assert float(m1) == pytest.approx(json.loads(capsys.readouterr().out)["m1"], rel=1e-5)


def test_an_output_folder_that_cannot_be_made_is_refused_before_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, small(0.5))
    taken = tmp_path / "taken"
    taken.write_text("not a folder")
    for out, why in ((taken, "it is a file"), (taken / "sub", f"Not a directory: {taken / 'sub'}")):
        assert main(["run", str(path), "--engine", "inprocess", "--out", str(out), "--quiet"]) == 2
        assert f"--out: '{out}' -- a folder for the run's files ({why})" in capsys.readouterr().err
    assert taken.read_text() == "not a folder"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_ends_an_in_process_run_with_its_partial_results(tmp_path: Path, sig: int) -> None:
    """SIGTERM, and SIGINT even when the run was started with it ignored (a background job of a script),
    end the run like Ctrl-C: exit 130 and the results so far; before, SIGTERM lost them all."""
    path = write(tmp_path, small(300.0))
    proc = subprocess.Popen([sys.executable, "-m", "etswarm.orchestrator", "run", str(path), "--engine", "inprocess", "--out",
                             str(tmp_path / "o"), "--quiet"], stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 120
    while not (tmp_path / "o").is_dir():  # the run makes its folder once its signal handlers are in place
        assert proc.poll() is None and time.monotonic() < deadline, "the run never started"
        time.sleep(0.01)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False and res["error"].startswith(f"interrupted ({signal.Signals(sig).name}) at sample ")
    assert 0 <= res["samples"] < 300000 and (tmp_path / "o" / "trace.csv").is_file()  # however early the signal came


def test_progress_off_a_terminal_is_a_line_every_few_seconds(monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    from etswarm.orchestrator.outputs import progress

    clock = [100.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    log = io.StringIO()  # not a terminal
    bar = progress.ProgressBar(1000, "ring", stream=log)
    for done in range(0, 1000, 100):
        clock[0] += 4.0
        bar(done)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 3 and lines[0].startswith("ring: ") and "samples/s, ETA" in lines[0]
    quiet = io.StringIO()
    silent = progress.ProgressBar(1000, "ring", stream=quiet, enabled=False)
    clock[0] += 60
    silent(500)
    assert quiet.getvalue() == ""
