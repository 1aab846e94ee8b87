"""Leaderless average consensus with DFJ 2012's rules (models/average): the paper's event trigger
"dfj" (8)-(11) on exchanged state samples, against an independent implementation, and the held
variants "dfj_held" and "self_triggered_held"."""
from __future__ import annotations

import copy
import csv
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import distributed_is_inprocess, small, to_toml

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "dfj_4agents.toml"


def test_the_four_agents_reach_the_average_with_few_broadcasts_in_both_engines(tmp_path: Path) -> None:
    assert main(["run", str(SCENARIO), "--engine", "inprocess", "--out", str(tmp_path / "inprocess"), "--quiet"]) == 0
    ref = json.loads((tmp_path / "inprocess" / "results.json").read_text())
    assert ref["objective"] == "average consensus" and ref["complete"]
    assert max(ref["final_error"].values()) < 1e-3 and ref["initial_error"]["1"] == pytest.approx(0.15)
    assert sum(ref["broadcasts"].values()) < 0.01 * 4 * ref["samples"]
    # c_i = sqrt(sigma a (1 - a d_i) / d_i): the ends of the path have d = 1, the middle d = 2
    assert ref["threshold"]["c"]["1"] == pytest.approx(math.sqrt(0.9 * 0.4 * 0.6)) and ref["threshold"]["c"]["2"] == pytest.approx(math.sqrt(0.036))
    with open(tmp_path / "inprocess" / "trace.csv") as fh:
        last = list(csv.DictReader(fh))[-1]
    assert sum(float(last[f"x_{i}_0"]) for i in range(1, 5)) / 4 == pytest.approx(0.25, abs=1e-12)  # the average is kept
    # distributed, one process per agent: a state sample of every agent every sample, so a netem round each
    dist = distributed_is_inprocess(tomllib.loads(SCENARIO.read_text()), tmp_path, 1.0)
    assert dist["state_samples"] == {str(i): 999 for i in range(1, 5)}


def test_outside_theorem_4_a_run_is_warned_about_and_strict_refuses_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with open(SCENARIO, "rb") as fh:
        data = tomllib.load(fh)
    data["trigger"]["a"] = 0.5
    data["duration"] = 0.5
    bad = tmp_path / "bad.toml"
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 0
    err = capsys.readouterr().err
    assert "warning: outside the theorem's conditions: trigger.a = 0.5: DFJ 2012 Theorem 4 needs trigger.a < 1 / max |N_i| (max |N_i| = 2) = 0.5" in err
    assert main(["run", str(bad), "--engine", "inprocess", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    held = json.loads((tmp_path / "run" / "results.json").read_text())["trigger"]["conditions"]
    assert [(c["name"], c["held"]) for c in held] == [("trigger.a", False), ("trigger.sigma", True)]
    data["trigger"]["strict"] = True
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 2
    assert "trigger.a: 0.5 -- < 1 / max |N_i| (max |N_i| = 2) = 0.5: DFJ 2012 Theorem 4 (strict = true refuses" in capsys.readouterr().err
    data["trigger"].update(rule="dfj_held", strict=False)  # its threshold sqrt(sigma a (1 - a d_i) / d_i) is not even real
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 2
    assert "trigger.a: 0.5 -- 0 < a < 1 / d_max = 0.5 (d_max = 2)" in capsys.readouterr().err
    linear = copy.deepcopy(small(1.0))
    linear["trigger"] = {"rule": "dfj", "sigma": 0.9, "a": 0.4}
    (tmp_path / "linear.toml").write_text(to_toml(linear))
    assert main(["validate", str(tmp_path / "linear.toml")]) == 2
    assert "a rule of model = \"average_consensus\" (single integrators)" in capsys.readouterr().err


def independent_dfj(L: np.ndarray, x0: np.ndarray, sigma: np.ndarray, a: float, dt: float, n: int) -> list[list[int]]:
    """DFJ 2012 (8)-(11) written from the paper, on samples with etswarm's timing: at every sample c
    every agent tests e_i^2 > sigma_i a (1 - a |N_i|) / |N_i| z_i^2 on the states of c (z_i of the
    current states), and a firing agent's event value x_i(t_c) takes effect at c + 1. The sums are
    taken in ascending neighbour order, as the bank's: after about 19 s the errors are near 1e-8 and
    the events depend on the last bits (with L @ x instead, agent 2 sends 209 events, not 202)."""
    d = np.diag(L)
    coef = sigma * a * (1 - a * d) / d
    x, xh = x0.copy(), x0.copy()
    events: list[list[int]] = [[0] for _ in x0]
    pending = None
    neighbours = [np.flatnonzero((L[i] != 0) & (np.arange(len(x0)) != i)) for i in range(len(x0))]
    for k in range(1, n):
        u = np.array([-sum((xh[i] - xh[j] for j in nbrs), 0.0) for i, nbrs in enumerate(neighbours)])  # (9), ascending j
        x = x + dt * u
        if pending is not None:
            fired, value = pending
            xh = np.where(fired, value, xh)
            for i in np.flatnonzero(fired):
                events[i].append(k)
        e = xh - x
        z = np.array([sum((x[i] - x[j] for j in nbrs), 0.0) for i, nbrs in enumerate(neighbours)])
        pending = (e * e > coef * z * z, x.copy())
    return events


SECTION_VI = (np.array([[1, -1, 0, 0], [-1, 3, -1, -1], [0, -1, 2, -1], [0, -1, -1, 2]], dtype=float),  # L, x0, sigma_i
              np.array([-0.5244, -0.8536, -0.2854, -0.4282]), np.array([0.55, 0.55, 0.75, 0.75]))


def event_samples(run: Path) -> list[list[int]]:
    """Each agent's event samples in a run's events.csv (ascending agents), without the exchanged messages."""
    ours: dict[int, list[int]] = {}
    with open(run / "events.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if row["kind"] not in ("sample", "input"):
                ours.setdefault(int(row["agent"]), []).append(int(row["sample"]))
    return [ours[i] for i in sorted(ours)]


def test_the_papers_section_vi_example_gives_the_events_of_an_independent_implementation(tmp_path: Path) -> None:
    path = HERE / "dfj_section6.toml"
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    r = json.loads((tmp_path / "run" / "results.json").read_text())
    assert all(c["held"] for c in r["trigger"]["conditions"]) and r["complete"]
    assert max(r["final_error"].values()) < 1e-9  # Theorem 3: asymptotic average consensus
    L, x0, sigma = SECTION_VI
    reference = independent_dfj(L, x0, sigma, 0.2, 0.001, 30_000)
    assert event_samples(tmp_path / "run") == reference
    assert [r["broadcasts"][str(i)] for i in range(1, 5)] == [len(e) for e in reference]
    assert r["state_samples"] == {str(i): 29_999 for i in range(1, 5)}  # DFJ senses continuously: a sample every sample
    # the path of dfj_4agents: the paper's rule against its held variant
    counts = {}
    for rule in ("dfj", "dfj_held"):
        data = tomllib.loads(SCENARIO.read_text())
        data["trigger"]["rule"] = rule
        (tmp_path / f"{rule}.toml").write_text(to_toml(data))
        assert main(["run", str(tmp_path / f"{rule}.toml"), "--engine", "inprocess", "--out", str(tmp_path / rule), "--quiet"]) == 0
        counts[rule] = sum(json.loads((tmp_path / rule / "results.json").read_text())["broadcasts"].values())
    assert counts == {"dfj": 158, "dfj_held": 116}


def test_ten_agents_on_a_random_graph_self_triggered_held_reach_the_average_the_same_in_both_engines(tmp_path: Path) -> None:
    with open(HERE / "random10.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["trigger"]["rule"] = "self_triggered_held"
    data["duration"] = 5.0
    path = tmp_path / "r10.toml"
    path.write_text(to_toml(data))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "inprocess"), "--quiet"]) == 0
    ref = json.loads((tmp_path / "inprocess" / "results.json").read_text())
    assert max(ref["final_error"].values()) < 0.1 * max(ref["initial_error"].values())
    assert sum(ref["broadcasts"].values()) < 0.01 * 10 * ref["samples"]
    distributed_is_inprocess(data, tmp_path, 2.0, "--agents-per-process", "5")


def _breaks_at(e: float, r: float, z: float, p: float, beta: float) -> float:
    """The first s >= 0 after which |e + r s| > sqrt(beta) |z + p s| (15), from the two lines of equality
    e + r s = +-sqrt(beta) (z + p s) (inf when the condition never breaks; 0 when it is broken at 0)."""
    b = math.sqrt(beta)
    if abs(e) > b * abs(z):
        return 0.0

    def broken(s: float) -> bool:
        return abs(e + r * s) > b * abs(z + p * s)

    roots = sorted(s for sign in (1.0, -1.0) if (den := r - sign * b * p) != 0 and (s := (sign * b * z - e) / den) >= 0)
    for n, s in enumerate(roots):
        after = (s + roots[n + 1]) / 2 if n + 1 < len(roots) else s + 1.0 + s
        if broken(after):
            return s
    return 0.0 if broken(1e-300) and e == 0 and z == 0 else math.inf


def independent_self_triggered(L: np.ndarray, x0: np.ndarray, sigma: np.ndarray, a: float, dt: float, n: int) -> tuple[list[list[int]], list[int]]:
    """DFJ 2012's self-triggered rule (14)-(15), Def. 6, written from the paper, on samples with etswarm's
    timing (docs/triggers.md): an agent's input u_j(k) reaches its neighbours at sample k + 1; at each
    sample an agent fired, or heard a neighbour's event or a changed input, it solves (15) from t_k on with
    e_i = x_i(t_k^i) - x_i(t_k), z_i of the CURRENT states and the neighbours' newest inputs, and fires at
    k + max(1, floor(s / dt)). Returns every agent's event samples and the inputs each sent."""
    d = np.diag(L)
    beta = sigma * a * (1 - a * d) / d
    m = len(x0)
    neighbours = [[j for j in range(m) if j != i and L[i, j] != 0] for i in range(m)]
    x, xh = [float(v) for v in x0], [float(v) for v in x0]
    events: list[list[int]] = [[0] for _ in range(m)]
    inputs = [0] * m

    def control() -> list[float]:
        return [-sum((xh[i] - xh[j] for j in neighbours[i]), 0.0) for i in range(m)]

    u, before = control(), None
    nxt = [math.inf] * m
    for k in range(1, n):
        x = [x[i] + dt * u[i] for i in range(m)]
        fired = [k >= nxt[i] for i in range(m)]
        for i in range(m):
            if fired[i]:
                xh[i], nxt[i] = x[i], math.inf
                events[i].append(k)
        heard = u  # u(k - 1): the inputs that arrive at k
        changed = [before is None or heard[j] != before[j] for j in range(m)]
        for j in range(m):
            inputs[j] += changed[j]
        before, u = heard, control()
        for i in range(m):
            if fired[i] or any(fired[j] or changed[j] for j in neighbours[i]):
                z = sum((x[i] - x[j] for j in neighbours[i]), 0.0)
                p = sum((u[i] - heard[j] for j in neighbours[i]), 0.0)
                s = _breaks_at(xh[i] - x[i], -u[i], z, p, float(beta[i]))
                nxt[i] = k + max(1, math.floor(s / dt)) if math.isfinite(s) else math.inf
    return events, inputs


def test_the_self_triggered_rule_of_definition_6_gives_the_events_of_an_independent_implementation(tmp_path: Path) -> None:
    path = HERE / "dfj_section6_self_triggered.toml"
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    r = json.loads((tmp_path / "run" / "results.json").read_text())
    assert all(c["held"] for c in r["trigger"]["conditions"]) and r["complete"]
    assert [c["theorem"] for c in r["trigger"]["conditions"]][0] == "DFJ 2012 Theorem 7 (Theorem 4's conditions)"
    assert max(r["final_error"].values()) < 1e-12  # Theorem 7: asymptotic average consensus
    L, x0, sigma = SECTION_VI
    reference, inputs = independent_self_triggered(L, x0, sigma, 0.2, 0.001, 30_000)
    assert event_samples(tmp_path / "run") == reference
    assert r["input_samples"] == {str(i): inputs[i - 1] for i in range(1, 5)} and r["state_samples"] == {}
    assert [r["broadcasts"][str(i)] for i in range(1, 5)] == [116, 282, 145, 144]
    # the paper's remark: the event-triggered rule (which senses continuously) needs fewer updates
    event_triggered = independent_dfj(L, x0, sigma, 0.2, 0.001, 30_000)
    assert sum(map(len, event_triggered)) == 605 < sum(r["broadcasts"].values()) == 687


def test_the_self_triggered_rule_runs_the_same_distributed_on_both_clocks_and_its_inputs_pass_netem(tmp_path: Path) -> None:
    data = tomllib.loads((HERE / "dfj_section6_self_triggered.toml").read_text())
    data["duration"] = 1.0
    path = tmp_path / "st.toml"
    path.write_text(to_toml(data))
    outs = {}
    for engine, extra in (("inprocess", ["--engine", "inprocess"]), ("distributed", ["--agents-per-process", "2"]), ("event", ["--clock", "event"])):
        assert main(["run", str(path), "--out", str(tmp_path / engine), "--quiet", *extra]) == 0
        outs[engine] = json.loads((tmp_path / engine / "results.json").read_text())
    for name in ("events.csv", "trace.csv"):
        reference = (tmp_path / "inprocess" / name).read_bytes()
        assert (tmp_path / "distributed" / name).read_bytes() == reference and (tmp_path / "event" / name).read_bytes() == reference
    dist = outs["distributed"]
    assert dist["input_samples"] == outs["inprocess"]["input_samples"] and sum(dist["input_samples"].values()) > 0
    assert dist["messages"]["input_samples"] == sum(dist["input_samples"].values())
    assert dist["messages"]["broadcasts"] == sum(dist["broadcasts"].values())  # the inputs are not broadcasts
    sent = sum(link["sent"] for link in dist["messages"]["per_link"].values())
    degree = {1: 1, 2: 3, 3: 2, 4: 2}
    assert sent == sum(degree[int(i)] * (n + dist["input_samples"][i]) for i, n in dist["broadcasts"].items())
    data["duration"] = 3.0
    data["netem"] = {"loss": 0.3, "seed": 5}
    path.write_text(to_toml(data))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "lossy"), "--quiet"]) == 0
    lossy = json.loads((tmp_path / "lossy" / "results.json").read_text())
    dropped = sum(link["dropped"] for link in lossy["messages"]["per_link"].values())
    assert lossy["complete"] and dropped > 0
