"""Trigger rules of the literature (models/consensus/literature_rules.py): each on a hand-computed case, its
validation, and a run with it in both engines."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from etswarm.models.consensus.literature_rules import DynamicTrigger, MixedTrigger, PeriodicEventTrigger, TimeDecayTrigger
from etswarm.orchestrator.cli import main

from tests.helpers import small, write


def test_time_decay_fires_above_c0_plus_a_decaying_term() -> None:
    rule = TimeDecayTrigger(c0=0.01, c1=0.5, alpha=2.0)
    threshold = 0.01 + 0.5 * math.exp(-2.0 * 1.0)  # 0.07767 at t = 1 s
    assert not rule.fires(1000, 1.0, threshold, 123.0) and rule.fires(1000, 1.0, threshold + 1e-9, 0.0)
    assert not rule.fires(10, 0.01, 0.4, 0.0)  # early the threshold is near c0 + c1 = 0.51


def test_mixed_adds_an_offset_to_the_relative_threshold() -> None:
    rule = MixedTrigger(c=0.1, c0=0.02)
    assert not rule.fires(5, 0.005, 0.1 * 2.0 + 0.02, 2.0) and rule.fires(5, 0.005, 0.2201, 2.0)
    assert not rule.fires(5, 0.005, 0.019, 0.0)  # at consensus (z = 0) only the offset counts: no Zeno


def test_periodic_event_held_looks_only_every_period_samples() -> None:
    rule = PeriodicEventTrigger(c=0.1, period=5)
    assert rule.fires(10, 0.01, 1.0, 1.0) and not rule.fires(11, 0.011, 1.0, 1.0) and not rule.fires(15, 0.015, 0.05, 1.0)


def test_dynamic_rule_integrates_its_internal_variable_by_the_sample() -> None:
    rule = DynamicTrigger(sigma=0.5, beta=1.0, delta=1.0, theta=2.0, eta=0.1)
    # sample 1 (dt = 1 ms): theta (e^2 - sigma z^2) = 2 (0.04 - 0.5) < eta = 0.1: no fire;
    # eta <- 0.1 + 1e-3 (-0.1 + 1 (0.5 * 1 - 0.04)) = 0.10036
    assert not rule.fires(1, 0.001, 0.2, 1.0)
    assert rule.eta == pytest.approx(0.10036, rel=1e-12)
    # sample 2: e grew, 2 (1.0 - 0.5) = 1.0 >= 0.10036: fire; eta steps with e = 0 after the broadcast
    assert rule.fires(2, 0.002, 1.0, 1.0)
    assert rule.eta == pytest.approx(0.10036 + 1e-3 * (-0.10036 + 0.5), rel=1e-12)


@pytest.mark.parametrize("table, words", [
    ({"rule": "time_decay", "c0": 0.01, "alpha": 1.0}, "trigger.c1: '<missing>' -- a number >= 0, for rule = 'time_decay'"),
    ({"rule": "time_decay", "c0": 0.0, "c1": 0.0, "alpha": 1.0}, "c0 + c1 > 0"),
    ({"rule": "mixed", "c": 0.1, "c0": 0.0}, "trigger.c0: 0.0 -- a positive number"),
    ({"rule": "periodic_event_held", "c": 0.1}, "trigger.period: '<missing>' -- the check period in samples"),
    ({"rule": "periodic_event", "c": 0.1, "h": 5}, "trigger.rule: 'periodic_event' -- renamed 'periodic_event_held'"),
    ({"rule": "self_triggered", "sigma": 0.5, "a": 0.1}, "DFJ 2012's own self-triggered rule (Def. 6) is not implemented"),
    ({"rule": "meng_chen", "sigma": 0.01, "h": 0.01}, "a rule of model = \"average_consensus\" (single integrators)"),
    ({"rule": "dynamic", "sigma": 1.5, "beta": 1.0, "eta0": 0.1}, "trigger.sigma: 1.5 -- a number strictly between 0 and 1"),
])
def test_each_rule_checks_its_keys(tmp_path: Path, capsys: pytest.CaptureFixture[str], table: dict[str, Any], words: str) -> None:
    data = small(1.0)
    data["trigger"] = table
    assert main(["validate", str(write(tmp_path, data))]) == 2
    assert words in capsys.readouterr().err


RUNS = {"time_decay": {"c0": 0.02, "c1": 1.0, "alpha": 0.5}, "mixed": {"c": 0.02, "c0": 0.01},
        "periodic_event_held": {"c": 0.02, "period": 5}, "dynamic": {"sigma": 0.5, "beta": 1.0, "eta0": 0.5, "theta": 1.0}}


@pytest.mark.parametrize("rule", sorted(RUNS))
def test_a_run_with_each_rule_is_the_same_in_both_engines(tmp_path: Path, rule: str) -> None:
    data = small(1.0)
    data["trigger"] = {"rule": rule, **RUNS[rule]}
    path = write(tmp_path, data)
    outs = {}
    for engine in ("inprocess", "distributed"):
        assert main(["run", str(path), "--engine", engine, "--out", str(tmp_path / engine), "--quiet", "--agents-per-process", "4"]
                    if engine == "distributed" else ["run", str(path), "--engine", engine, "--out", str(tmp_path / engine), "--quiet"]) == 0
        outs[engine] = json.loads((tmp_path / engine / "results.json").read_text())
    ref, dist = outs["inprocess"], outs["distributed"]
    assert ref["trigger"]["rule"] == rule and ref["complete"]
    assert 4 < sum(ref["broadcasts"].values()) < 4 * 1000  # it triggers, and less than continuous broadcast
    assert dist["broadcasts"] == ref["broadcasts"] and dist["final_error"] == ref["final_error"]
    assert (tmp_path / "distributed" / "events.csv").read_bytes() == (tmp_path / "inprocess" / "events.csv").read_bytes()


def test_zoh_holds_estimates_and_needs_more_messages_than_the_model_based_estimate(tmp_path: Path) -> None:
    """The ablation: the same rule and c, estimates held instead of propagated by expm(A dt). With
    A = [[1, 1], [0, 1]] a held copy drifts from the truth at once, so the rule fires more often (125
    against 93 broadcasts in this 1 s run, c = 0.05); both engines agree on the zoh run."""
    counts = {}
    for rule in ("estimate", "zoh"):
        data = small(1.0)
        data["trigger"] = {"rule": rule, "c": 0.05}
        path = write(tmp_path, data, f"{rule}.toml")
        assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / rule), "--quiet"]) == 0
        counts[rule] = json.loads((tmp_path / rule / "results.json").read_text())["broadcasts"]
    assert sum(counts["zoh"].values()) > 1.2 * sum(counts["estimate"].values())
    path = tmp_path / "zoh.toml"
    assert main(["run", str(path), "--out", str(tmp_path / "zoh-dist"), "--quiet", "--agents-per-process", "4"]) == 0
    assert json.loads((tmp_path / "zoh-dist" / "results.json").read_text())["broadcasts"] == counts["zoh"]
    assert (tmp_path / "zoh-dist" / "trace.csv").read_bytes() == (tmp_path / "zoh" / "trace.csv").read_bytes()


def test_self_triggered_held_computes_its_next_broadcast_and_is_silent_until_then() -> None:
    """c = 0.5, dt = 1/8: with e = 0 and z = (1, 0) held, ||e(s)|| = s > 0.5 first at s = 5/8 (sample 5);
    with e = (0.25, 0), ||0.25 - s|| > 0.5 first at s = 7/8 (sample 7); z = 0 and e = 0: never."""
    from etswarm.models.average.held_rules import SelfTriggeredHeld

    rule = SelfTriggeredHeld(0.5, 0.125)
    z = np.array([1.0, 0.0])
    assert rule.wait(np.zeros(2), z) == 5 and rule.wait(np.array([0.25, 0.0]), z) == 7
    assert rule.wait(np.zeros(2), np.zeros(2)) == math.inf and rule.wait(np.array([0.6, 0.0]), z) == 0
    fired = [k for k in range(12) if rule.fires_vec(k, np.zeros(2) if k == 0 else -(k - 0) * 0.125 * z, z, np.ones(2))]
    assert fired[0] == 5 and rule.recomputed >= 1  # silent for samples 1-4, whatever the error does meanwhile


def test_self_triggered_held_gives_the_dfj_held_broadcasts_on_the_4_agent_example(tmp_path: Path) -> None:
    import tomllib

    from tests.helpers import to_toml

    with open(Path(__file__).resolve().parents[1] / "examples" / "dfj" / "dfj_4agents.toml", "rb") as fh:
        data = tomllib.load(fh)
    for rule in ("dfj_held", "self_triggered_held"):
        data["trigger"]["rule"] = rule
        (tmp_path / f"{rule}.toml").write_text(to_toml(data))
        assert main(["run", str(tmp_path / f"{rule}.toml"), "--engine", "inprocess", "--out", str(tmp_path / rule), "--quiet"]) == 0
    assert (tmp_path / "dfj_held" / "events.csv").read_bytes() == (tmp_path / "self_triggered_held" / "events.csv").read_bytes()


def test_time_decay_is_checked_against_yangs_theorem_1_and_strict_refuses_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Yang et al. 2016 Theorem 1: 0 < alpha < -max Re eig(I (x) A - H (x) BK), here computed on the
    stacked matrix (the model computes it per eigenvalue of H); c0 = 0 for asymptotic consensus."""
    from etswarm.contracts.scenario import parse

    data = small(0.5)
    data["trigger"] = {"rule": "time_decay", "c0": 0.01, "c1": 0.1, "alpha": 0.5}
    s = parse(data, "td")
    H = next(iter(s.graphs.values())).follower_matrix(s.followers)
    A, B, K = np.array(data["dynamics"]["A"]), np.array(data["dynamics"]["B"]), s.model.design(s).K
    rate = float(-max(np.linalg.eigvals(np.kron(np.eye(len(H)), A) - np.kron(H, B @ K)).real))
    [alpha, c0] = s.model.conditions(s)
    assert float(alpha.bound.rsplit("= ", 1)[1]) == pytest.approx(rate, rel=1e-5) and alpha.held == (0.5 < rate)
    assert not c0.held and c0.value == 0.01
    path = write(tmp_path, data)
    assert main(["validate", str(path)]) == 0
    err = capsys.readouterr().err
    assert "warning: outside the theorem's conditions: trigger.c0 = 0.01: Yang et al. 2016 Theorem 1 needs trigger.c0 = 0" in err
    data["trigger"].update(strict=True, c0=0.0, alpha=0.5 * rate)
    assert main(["validate", str(write(tmp_path, data))]) == 0  # inside: strict accepts it
    data["trigger"]["alpha"] = 2 * rate
    assert main(["validate", str(write(tmp_path, data))]) == 2
    assert f"trigger.alpha: {2 * rate!r} -- < the closed-loop rate" in capsys.readouterr().err
    data["trigger"] = {"rule": "estimate", "c": 0.05, "strict": True}
    assert main(["validate", str(write(tmp_path, data))]) == 2
    assert "trigger.strict: True -- a rule whose theorem's conditions etswarm checks" in capsys.readouterr().err


def test_yangs_example_rate_is_reproduced() -> None:
    """Yang et al. 2016's example: A = [0 1; -1 0], B = [1; 1], K = [-2 -1], c = 1.1 on their directed
    six-agent L; the paper prints max Re eig(Pi) = -0.4423, so alpha = 0.4 satisfies Theorem 1."""
    from etswarm.models.consensus.conditions import closed_loop_rate

    L = np.array([[3, 0, 0, -1, -1, -1], [-1, 1, 0, 0, 0, 0], [-1, -1, 2, 0, 0, 0], [-1, 0, 0, 1, 0, 0], [0, 0, 0, -1, 1, 0],
                  [0, 0, 0, 0, -1, 1]], dtype=float)
    lam = np.linalg.eigvals(L)
    nonzero = lam[np.abs(lam) > 1e-9]
    assert len(nonzero) == 5  # a spanning tree: one zero eigenvalue
    A, B, K, c = np.array([[0.0, 1.0], [-1.0, 0.0]]), np.array([[1.0], [1.0]]), np.array([[-2.0, -1.0]]), 1.1
    rate = closed_loop_rate(A, -c * B @ K, nonzero)
    assert rate == pytest.approx(0.4423, abs=5e-5) and 0.4 < rate
