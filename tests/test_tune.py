"""etswarm tune: per-agent thresholds that minimise messages at a target error (orchestrator/studies/tune.py)."""
from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.studies.tune import Tuner

from tests.helpers import to_toml

ROOT = Path(__file__).resolve().parents[1]


def test_the_tuner_finds_per_agent_thresholds_better_than_the_best_single_one() -> None:
    """A known landscape: agent i sends w_i / c_i messages and adds v_i c_i to the error. The best
    single c spends the error budget evenly; per agent, the optimum (Lagrange) is c_i ~ sqrt(w_i / v_i)."""
    w, v = {1: 1000.0, 2: 10.0, 3: 100.0}, {1: 1.0, 2: 1.0, 3: 4.0}

    def evaluate(c: dict[int, float]) -> tuple[int, float, float | None]:
        return int(sum(w[i] / c[i] for i in c)), sum(v[i] * c[i] for i in c), 1.0

    t = Tuner(evaluate, [1, 2, 3], target_error=6.0)
    c_single, single = t.single(0.1)
    assert single[1] <= 6.0 and c_single == pytest.approx(1.0, rel=0.01)  # 6 c = 6
    c_best, best = t.per_agent(c_single, max_runs=400)
    assert best[1] <= 6.0 and best[0] < 0.85 * single[0]
    lam = sum(math.sqrt(w[i] * v[i]) for i in w) / 6.0  # the optimum: c_i = sqrt(w_i / v_i) / lam
    optimum = sum(w[i] / (math.sqrt(w[i] / v[i]) / lam) for i in w)
    assert best[0] <= 1.05 * optimum
    with pytest.raises(ValueError, match="misses the target"):
        Tuner(evaluate, [1, 2, 3], target_error=1e-9).single(0.1)


def test_tune_writes_a_scenario_that_reproduces_its_numbers(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with open(ROOT / "examples" / "dfj" / "dfj_4agents.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["duration"] = 1.5
    data["trigger"] = {"rule": "estimate", "c": 0.01}
    path = tmp_path / "four.toml"
    path.write_text("# my notes on this scenario\n" + to_toml(data).replace("[graphs.P]", "# the path graph\n[graphs.P]"))
    out = tmp_path / "tuned.toml"
    assert main(["tune", str(path), "--target-error", "0.08", "--max-runs", "12", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    messages = int(printed.split("per-agent c_i: ")[1].split(" messages")[0])
    assert main(["run", str(out), "--engine", "inprocess", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    r = json.loads((tmp_path / "r" / "results.json").read_text())
    assert sum(r["broadcasts"].values()) + sum(r["switch_broadcasts"].values()) + sum(r["heartbeat_broadcasts"].values()) == messages
    assert "saving" in printed and out.read_text().startswith("# dfj_4agents with per-agent c_i")
    assert "# my notes on this scenario\n" in out.read_text() and "# the path graph\n[graphs.P]" in out.read_text()  # the user's comments stay


def test_tune_refuses_a_rule_without_per_agent_c(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", str(ROOT / "examples" / "dfj" / "dfj_4agents.toml"), "--target-error", "0.01"]) == 2
    assert 'trigger.rule: \'dfj\' -- "estimate": tune sets its per-agent c_i' in capsys.readouterr().err


def test_tune_says_how_the_tuned_thresholds_stand_against_the_certified_ones() -> None:
    from etswarm.orchestrator.commands.tune import against_conditions

    design = {"design": {"c_certified": {"1": 0.1, "2": 0.2}}}
    assert "all 2 within" in against_conditions({1: 0.05, 2: 0.2}, design)
    assert against_conditions({1: 0.3, 2: 0.2}, design).endswith("1 of 2 within; beyond it (convergence seen, not certified): 1: 0.3 > 0.1")
    assert "certifies no threshold" in against_conditions({1: 0.3}, {"design": {"degrees": {}}})


def test_a_table_is_replaced_and_every_other_line_kept() -> None:
    import tomllib

    from etswarm.contracts.toml_writer import with_table_replaced

    text = 'name = "x"  # the name\n\n[trigger]  # old\nrule = "estimate"\nc = 0.1\n\n[trigger.agents.1]\nc = 0.2\n\n# gains\n[gains]\nmargin = 0.5\n'
    data = tomllib.loads(text)
    data["trigger"] = {"rule": "estimate", "agents": {"1": {"c": 0.3}, "2": {"c": 0.4}}}
    out = with_table_replaced(text, "trigger", data, "tuned")
    assert out is not None and tomllib.loads(out) == data
    assert out.startswith("# tuned\n") and 'name = "x"  # the name' in out and "# gains\n[gains]" in out and "# old" not in out
    for other in ('trigger = { rule = "estimate" }\n', 'trigger.rule = "estimate"\n'):  # inline, dotted: tune writes the file whole
        assert with_table_replaced(other, "trigger", {"trigger": {"rule": "zoh"}}) is None
