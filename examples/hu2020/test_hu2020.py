"""Hu et al. 2020, section V, against the numbers the note prints, an independent implementation of the
dynamic rule (10) and of its static form (pi_i = 0) on sensed relative states, and the distributed engine.

Table I (events in 60 s, dynamic 60/133/97/79/87/86, static 587/770/997/685/640/783) cannot be matched
count for count: the paper prints no x(0), eta(0) or dt. What is compared: the sum and the ratio of the
two rules' counts, and every count against an implementation written here from the paper's equations.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from etswarm.contracts.scenario import load
from etswarm.orchestrator.cli import main
from scipy.linalg import expm, null_space, solve_continuous_are

from examples.yang2016.test_example import in_neighbours
from tests.helpers import to_toml, write

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "example.toml"
TABLE_I = {"hu_dynamic": [60, 133, 97, 79, 87, 86], "hu_static": [587, 770, 997, 685, 640, 783]}


def scenario(rule: str = "hu_dynamic", duration: float | None = None) -> dict:
    data = tomllib.loads(SCENARIO.read_text())
    data["trigger"]["rule"] = rule
    if duration is not None:
        data["duration"] = duration
    return data


def independent(data: dict, at_the_check: bool = False) -> list[int]:
    """Events per agent, from the paper: q_i = sum_j a_ij (x_j - x_i) over the in-neighbours, u_i = K q_i(t_k^i),
    K = mu B'P with P of PA + A'P - alpha' PBB'P + I = 0 (alpha' = 2 mu a(L) - mu^2 xi_M ||L||^2), xi from
    w'L = 0; an event when ||e_i||^2 - delta_i ||q_i||^2 - pi_i eta_i >= 0 (and e_i != 0), e_i = q_i(t_k^i) -
    q_i, delta_i = xi_i sigma_i / theta_i, eta_i' = -beta_i eta_i + theta_i (delta_i ||q_i||^2 - ||e_i||^2) by
    explicit Euler after the decision. Sampled as etswarm senses (docs/triggers.md): the check of t_c is
    decided at t_{c+1} on the states of t_c, the first event at t = 0; the plant holds u over dt (scipy's expm).
    `at_the_check`: Algorithm 1's timing, each check decided at its own instant on the current states, from t_1 on."""
    A, B = np.array(data["dynamics"]["A"]), np.array(data["dynamics"]["B"])
    g, t, dt = data["gains"], data["trigger"], data["dt"]
    heard = in_neighbours(data)
    N, n, m = len(heard), A.shape[0], B.shape[1]
    L = np.zeros((N, N))
    for i, js in enumerate(heard):
        for j in js:
            L[i, j] -= 1.0
            L[i, i] += 1.0
    xi = null_space(L.T)[:, 0]
    xi = xi / xi.sum()
    alpha = 2 * g["mu"] * g["a_L"] - g["mu"] ** 2 * xi.max() * np.linalg.norm(L, 2) ** 2
    P = solve_continuous_are(A, B, np.eye(n), np.eye(m) / alpha)
    K = g["mu"] * B.T @ P
    dynamic = t["rule"] in ("hu_dynamic", "hu_algorithm1")
    delta = xi * t["sigma"] / t["theta"]
    pi, beta, theta = (t["pi"], t["beta"], t["theta"]) if dynamic else (0.0, 0.0, 0.0)
    eta = np.full(N, t["eta0"] if dynamic else 0.0)
    block = expm(np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]]) * dt)
    Ad, Bd = block[:n, :n], block[:n, n:]

    def q(x: np.ndarray) -> np.ndarray:
        return np.array([sum((x[j] - x[i] for j in heard[i]), np.zeros(n)) for i in range(N)])

    x = np.array([a["x0"] for a in data["agents"]], dtype=float)
    held, before = q(x), x
    events = [1] * N  # t_0^i = 0
    for k in range(round(data["duration"] / dt)):
        if k:
            qc = q(x if at_the_check else before)  # the check of t_k, or of t_{k-1}
            first = k == 1 and not at_the_check  # the check of t_0: the first event
            for i in range(N):
                e2, q2 = float((held[i] - qc[i]) @ (held[i] - qc[i])), float(qc[i] @ qc[i])
                fire = not first and e2 > 0 and e2 - delta[i] * q2 - pi * eta[i] >= 0
                eta[i] += dt * (-beta * eta[i] + theta * (delta[i] * q2 - (0.0 if fire or first else e2)))
                if fire:
                    held[i] = qc[i]
                    events[i] += 1
        u = held @ K.T
        before, x = x, x @ Ad.T + u @ Bd.T
    return events


def run_60s(tmp_path: Path, rule: str) -> tuple[dict, dict]:
    """The example under `rule`, in process: its tables and its results.json."""
    data = scenario(rule)
    path = tmp_path / f"{rule}.toml"
    path.write_text(to_toml(data))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / rule), "--quiet"]) == 0
    return data, json.loads((tmp_path / rule / "results.json").read_text())


def test_the_printed_numbers_follow_and_the_printed_a_of_l_breaks_lemma_3(capsys: pytest.CaptureFixture[str]) -> None:
    s = load(SCENARIO)
    design = s.model.design(s)
    hu = design.hu
    assert hu is not None and round(hu.lemma3, 3) == 0.713  # Lemma 3's a(L), not the printed 0.7939
    assert hu.PBBP == pytest.approx(87.362, abs=5e-4)  # theta_i = 87.3971 >= ||PBB'P|| at mu = 0.0869 (87.3971 at 0.086856)
    config = s.model.agent_configs(s, design)
    assert [round(config[i]["trigger"]["delta"] * 1e3, 1) for i in s.followers] == [2.8, 1.2, 1.2, 2.4, 2.0, 1.6]  # as printed
    lines = {c.name: c for c in s.model.conditions(s)}
    assert lines["trigger.theta"].held and lines["gains.mu"].held and lines["trigger.sigma"].held
    assert lines["graph strongly connected"].held and lines["max Re eig(A + c lambda_i B K)"].held
    assert not lines["gains.a_L"].held and "0.713178" in lines["gains.a_L"].bound
    assert main(["validate", str(SCENARIO)]) == 0
    assert "gains.a_L = 0.7939" in capsys.readouterr().err


def test_sixty_seconds_of_both_rules_against_the_independent_implementation_and_table_1(tmp_path: Path) -> None:
    """The paper's claim, reproduced on our x(0): the dynamic rule fires several times less than the static
    one (Table I: 542 against 4462 events, 8.2x); here 576 against 4003 (6.9x). Every count is the independent one."""
    got = {}
    for rule in ("hu_dynamic", "hu_static"):
        data, results = run_60s(tmp_path, rule)
        got[rule] = [results["broadcasts"][str(i)] for i in range(1, 7)]
        assert got[rule] == independent(data)
        assert sum(results["state_samples"].values()) == 6 * 5999  # sensing, counted apart from the events
        assert max(results["final_error"].values()) < 0.01 * max(results["initial_error"].values())
    assert all(d < st for d, st in zip(got["hu_dynamic"], got["hu_static"], strict=True))
    ratio, paper = sum(got["hu_static"]) / sum(got["hu_dynamic"]), sum(TABLE_I["hu_static"]) / sum(TABLE_I["hu_dynamic"])
    assert 5 < ratio < paper * 1.25  # 6.9 against the paper's 8.2
    assert 0.8 < sum(got["hu_dynamic"]) / sum(TABLE_I["hu_dynamic"]) < 1.25 and 0.8 < sum(got["hu_static"]) / sum(TABLE_I["hu_static"]) < 1.25


def test_the_distributed_engine_gives_the_same_files_and_the_event_clock_says_why_not(tmp_path: Path,
                                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    """With loss on every arc and a delay on one, so that the state samples the rule senses are lost and late too."""
    path = tmp_path / "hu.toml"
    data = scenario("hu_dynamic", 8.0)
    data["netem"] = {"loss": 0.1, "seed": 3, "links": {"4->2": {"delay": 5}}}
    path.write_text(to_toml(data))
    for engine in ("inprocess", "distributed"):
        assert main(["run", str(path), "--engine", engine, "--out", str(tmp_path / engine), "--quiet"]) == 0
    for name in ("events.csv", "trace.csv"):
        assert (tmp_path / "distributed" / name).read_bytes() == (tmp_path / "inprocess" / name).read_bytes()
    res = json.loads((tmp_path / "inprocess" / "results.json").read_text())
    links = res["messages"]["per_link"]
    assert sum(c["dropped"] for c in links.values()) > 0 and links["4->2"]["delayed"] > 0
    assert sum(res["state_samples"].values()) == 6 * 799 and res["complete"]
    capsys.readouterr()
    assert main(["run", str(path), "--clock", "event", "--out", str(tmp_path / "event"), "--quiet"]) == 2
    assert "senses the neighbours' states through samples" in capsys.readouterr().err


@pytest.mark.parametrize("change, expected", [
    (lambda d: d["gains"].update(K=[[0.0] * 6] * 3), "gains: ['K', 'a_L', 'mu'] -- either K"),
    (lambda d: d["gains"].update(mu=0.5), "gains.mu: 0.5 -- 0 < mu < 2 a(L) / (xi_M ||L||^2) = 0.28952"),
    (lambda d: d["gains"].update(c=2.0), "gains.c: 2.0 -- only with gains.K"),
    (lambda d: d["trigger"].update(heartbeat=10), "trigger.heartbeat: 10 -- 0 for rule 'hu_dynamic'"),
    (lambda d: d["trigger"].pop("eta0"), "trigger.eta0: '<missing>' -- a positive number"),
    (lambda d: d["trigger"].update(pi=-1.0), "trigger.pi: -1.0 -- a positive number"),
    (lambda d: d["trigger"].update(strict=True), "gains.a_L: 0.7939 -- <= a(L) of Lemma 3 = 0.713178: Hu et al. 2020 Lemma 3"),
    (lambda d: d["trigger"].update(strict=True, sigma=1.5) or d["gains"].pop("a_L"), "trigger.sigma: 1.5 -- strictly between 0 and 1"),
])
def test_bad_hu_scenarios_name_the_field(tmp_path: Path, capsys: pytest.CaptureFixture[str], change, expected: str) -> None:
    data = scenario()
    change(data)
    assert main(["validate", str(write(tmp_path, data, "bad.toml"))]) == 2
    assert expected in capsys.readouterr().err


def test_a_gain_of_ones_own_is_run_with_a_warning_that_it_is_outside_theorem_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = load(SCENARIO)
    K = s.model.design(s).K_bank
    data = scenario("hu_static", 2.0)
    data["gains"] = {"K": (-K).tolist()}  # the model's u_i = c K sum_j a_ij (x_i - x_j): the same control
    path = tmp_path / "own.toml"
    path.write_text(to_toml(data))
    assert main(["validate", str(path)]) == 0
    assert "gains.mu = 0: Hu et al. 2020 Theorem 1 needs gains.mu given" in capsys.readouterr().err
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "own"), "--quiet"]) == 0
    said = json.loads((tmp_path / "own" / "results.json").read_text())["trigger"]["conditions"]
    assert [c["held"] for c in said if c["name"] == "gains.mu"] == [False]
    designed = scenario("hu_static", 2.0)
    path.write_text(to_toml(designed))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "designed"), "--quiet"]) == 0
    assert (tmp_path / "own" / "events.csv").read_bytes() == (tmp_path / "designed" / "events.csv").read_bytes()


def test_algorithm_1_rebuilds_q_from_broadcasts_and_fires_where_the_current_states_say(tmp_path: Path) -> None:
    """hu_algorithm1 (models/directed/algorithm1.py): no state samples; its copies of the in-neighbours'
    states, rebuilt from x_j(0) and the broadcasts q_j(t_k^j), are the true ones, so each check is decided
    at its own instant on the current q_i: every count equals the independent implementation's with that
    timing; the sensed rule, deciding one sample later, sends 576 and 4003."""
    got = {}
    for rule in ("hu_algorithm1", "hu_algorithm1_static"):
        data, results = run_60s(tmp_path, rule)
        got[rule] = [results["broadcasts"][str(i)] for i in range(1, 7)]
        assert got[rule] == independent(data, at_the_check=True)
        assert results["state_samples"] == {} and results["input_samples"] == {}  # broadcasts only
        assert max(results["final_error"].values()) < 0.01 * max(results["initial_error"].values())
    assert sum(got["hu_algorithm1"]) == 561 and sum(got["hu_algorithm1_static"]) < 4003
    assert all(d < st for d, st in zip(got["hu_algorithm1"], got["hu_algorithm1_static"], strict=True))


def test_algorithm_1_runs_the_same_distributed_and_on_the_event_clock_with_loss_and_delay(tmp_path: Path) -> None:
    """With loss on every arc and a delay on one: lost broadcasts leave the copies wrong, late ones are
    applied with their missed steps redone; every engine and clock computes the same bits."""
    path = tmp_path / "hu.toml"
    data = scenario("hu_algorithm1", 8.0)
    data["netem"] = {"loss": 0.1, "seed": 3, "links": {"4->2": {"delay": 5}}}
    path.write_text(to_toml(data))
    runs = {"inprocess": ["--engine", "inprocess"], "distributed": ["--agents-per-process", "2"], "event": ["--clock", "event"]}
    for name, extra in runs.items():
        assert main(["run", str(path), "--out", str(tmp_path / name), "--quiet", *extra]) == 0
    for name in ("events.csv", "trace.csv"):
        reference = (tmp_path / "inprocess" / name).read_bytes()
        assert all((tmp_path / run / name).read_bytes() == reference for run in ("distributed", "event"))
    res = json.loads((tmp_path / "inprocess" / "results.json").read_text())
    links = res["messages"]["per_link"]
    assert sum(c["dropped"] for c in links.values()) > 0 and links["4->2"]["delayed"] > 0 and res["complete"]
