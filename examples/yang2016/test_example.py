"""Yang et al. 2016, section 5, against the printed eigenvalue, an independent implementation of rules (3)-(5)
and the distributed engine; and the theorem's conditions as etswarm checks them.

The paper prints max Re eig(Pi) = -0.4423 for its K, c and L, and alpha = 0.4 below it: reproduced. It
prints no event counts (Fig. 3 shows the events of 0-8 s), so the counts here are checked against a
plain numpy loop written from the paper's equations, on the sample semantics of docs/semantics.md.
"""
from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from etswarm.contracts.scenario import load
from etswarm.orchestrator.cli import main
from scipy.linalg import expm

from tests.helpers import distributed_is_inprocess, to_toml

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "example.toml"


def in_neighbours(data: dict) -> list[list[int]]:
    """Row i: the agents i hears (0-based), from the scenario's arcs."""
    n = len(data["agents"])
    heard: list[list[int]] = [[] for _ in range(n)]
    for a, b in data["graphs"]["G"]["arcs"]:
        heard[b - 1].append(a - 1)
    return [sorted(h) for h in heard]


def independent(data: dict, fires) -> list[int]:
    """u_i = c K sum_j a_ij (xbar_i - xbar_j), xbar_j = e^{A(t - t_k^j)} x_j(t_k^j), written from the paper with
    scipy's expm: at sample k every agent propagates its xbar and tests `fires(i, t, e_i, z_i)`; those that fire
    broadcast x_i(t_k), received the same sample (a perfect network); then the plant holds u over dt. Events per agent."""
    A, B = np.array(data["dynamics"]["A"]), np.array(data["dynamics"]["B"])
    K, c, dt = np.array(data["gains"]["K"]), data["gains"]["c"], data["dt"]
    n, m = A.shape[0], B.shape[1]
    block = expm(np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]]) * dt)
    Ad, Bd = block[:n, :n], block[:n, n:]
    x = np.array([a["x0"] for a in data["agents"]], dtype=float)
    xbar = x.copy()
    heard = in_neighbours(data)
    events = [0] * len(x)
    for k in range(round(data["duration"] / data["dt"])):
        if k:
            xbar = xbar @ Ad.T
            fired = [fires(i, k * dt, xbar[i] - x[i], sum((xbar[i] - xbar[j] for j in heard[i]), np.zeros(n))) for i in range(len(x))]
            for i in np.flatnonzero(fired):  # every agent decided on the same xbar: the broadcasts of t_k arrive after
                xbar[i] = x[i]
                events[i] += 1
        u = np.array([c * K @ sum((xbar[i] - xbar[j] for j in heard[i]), np.zeros(n)) for i in range(len(x))])
        x = x @ Ad.T + u @ Bd.T
    return events


def test_the_printed_eigenvalue_and_the_conditions_of_theorem_1() -> None:
    s = load(SCENARIO)
    design = s.model.design(s)
    assert -design.rate == pytest.approx(-0.4423, abs=5e-5)  # the paper's max Re eig(Pi)
    lines = {c.name: c for c in s.model.conditions(s)}
    assert lines["trigger.alpha"].held and lines["trigger.alpha"].value == 0.4
    assert lines["max Re eig(A + c lambda_i B K)"].held
    assert design.weights.tolist() == pytest.approx([1 / 7, 0.0, 0.0, 3 / 7, 2 / 7, 1 / 7], abs=1e-12)  # w'L = 0, sum w = 1
    assert np.abs(design.weights @ design.laplacian).max() < 1e-12


def test_the_counts_agree_with_an_independent_implementation_in_both_engines(tmp_path: Path) -> None:
    data = tomllib.loads(SCENARIO.read_text())
    c1, alpha = data["trigger"]["c1"], data["trigger"]["alpha"]
    ref = independent(data, lambda i, t, e, z: bool(np.linalg.norm(e) > 0 and np.linalg.norm(e) >= c1 * math.exp(-alpha * t)))
    assert main(["run", str(SCENARIO), "--engine", "inprocess", "--out", str(tmp_path / "inprocess"), "--quiet"]) == 0
    got = json.loads((tmp_path / "inprocess" / "results.json").read_text())
    assert [got["broadcasts"][str(i)] for i in range(1, 7)] == [1 + k for k in ref]  # and the initial broadcast, t_0^i = 0
    assert got["objective"] == "directed consensus" and got["complete"]
    assert max(got["final_error"].values()) < 0.05 < min(got["initial_error"][k] for k in ("1", "2", "6"))
    # the distributed engine, one process per agent, on the first 3 s (31 of the 78 broadcasts)
    distributed_is_inprocess(data, tmp_path, 3.0)


def test_alpha_above_the_rate_is_warned_about_and_strict_refuses_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tomllib.loads(SCENARIO.read_text())
    data["trigger"]["alpha"] = 0.5
    bad = tmp_path / "bad.toml"
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 0
    assert ("warning: outside the theorem's conditions: trigger.alpha = 0.5: Yang et al. 2016 Theorem 1 needs trigger.alpha < "
            "-max Re eig(Pi), Pi = I (x) A + c Delta (x) BK = 0.442309 (broken)") in capsys.readouterr().err
    data["trigger"]["strict"] = True
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 2
    assert "trigger.alpha: 0.5 -- < -max Re eig(Pi)" in capsys.readouterr().err


def test_a_gain_without_consensus_and_a_graph_without_a_spanning_tree(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tomllib.loads(SCENARIO.read_text())
    data["gains"]["K"] = [[2.0, 1.0]]  # the sign flipped: A + c lambda B K is unstable
    bad = tmp_path / "bad.toml"
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 0
    assert "max Re eig(A + c lambda_i B K) = " in capsys.readouterr().err
    data = tomllib.loads(SCENARIO.read_text())
    data["graphs"]["G"]["arcs"] = [[1, 2], [3, 4], [4, 5], [5, 6]]  # two parts: 1 -> 2, 3 -> 4 -> 5 -> 6
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 2
    assert "a directed spanning tree" in capsys.readouterr().err
