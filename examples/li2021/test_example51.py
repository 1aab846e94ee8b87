"""Li et al. 2021, Example 5.1, against the numbers the note prints, an independent implementation of the
dynamic rule (4) and of the static rule (5), and the distributed engine.

The example breaks its own theorem: ||L||^2 = 11.81, so alpha* = 100 > gamma ||L||^2 needs gamma < 8.47,
while xi_i = 20 <= gamma; etswarm warns and runs it. The paper's Table 1 (per-agent event counts) is not
reproduced from here: it prints no dt, and its counts depend on how the rule is sampled.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from etswarm.contracts.scenario import load
from etswarm.orchestrator.cli import main

from examples.yang2016.test_example import independent
from tests.helpers import distributed_is_inprocess, to_toml

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "example51.toml"


def dynamic(data: dict, static: bool = False):
    """Rule (4) from the paper: an event when ||e_i||^2 > (eps / alpha*) ||z_i||^2 + eta_i / theta_i, eta_i stepped by
    explicit Euler after the decision (e_i = 0 after an event); static: rule (5), theta_i -> infinity."""
    t = data["trigger"]
    sigma, chi, xi, theta = t["eps"] / t["alpha_star"], t["chi"], t["xi"], t["theta"]
    eta = [] if static else [t["agents"][str(i)]["eta0"] for i in range(1, 7)]
    dt = data["dt"]

    def fires(i: int, _t: float, e: np.ndarray, z: np.ndarray) -> bool:
        e2, z2 = float(e @ e), float(z @ z)
        if static:
            return e2 > sigma * z2
        fire = e2 > sigma * z2 + eta[i] / theta
        eta[i] += dt * (-chi * eta[i] + xi * (sigma * z2 - (0.0 if fire else e2)))
        return fire

    return fires


def test_the_printed_numbers_and_the_broken_condition(capsys: pytest.CaptureFixture[str]) -> None:
    s = load(SCENARIO)
    design = s.model.design(s)
    assert design.norm_L ** 2 == pytest.approx(11.81, abs=5e-3) and design.strongly_connected
    lines = {c.name: c for c in s.model.conditions(s)}
    assert not lines["trigger.alpha_star"].held and "236.159" in lines["trigger.alpha_star"].bound
    assert lines["trigger.theta"].held and lines["graph strongly connected"].held
    assert lines["max Re eig(A + c lambda_i B K)"].held
    B, P = np.array([[1.0], [1.0]]), np.diag([0.4654, 0.2668])
    assert (-B.T @ P).tolist() == s.params.K.tolist()  # the printed K = -B'P of the printed P
    assert main(["validate", str(SCENARIO)]) == 0
    assert "trigger.alpha_star > max xi_i ||L||^2 = 20 x 11.8079 = 236.159 (broken)" in capsys.readouterr().err


@pytest.mark.parametrize("rule", ["li_dynamic", "li_static"])
def test_the_counts_agree_with_an_independent_implementation_in_both_engines(tmp_path: Path, rule: str) -> None:
    data = tomllib.loads(SCENARIO.read_text())
    data["trigger"]["rule"] = rule
    if rule == "li_static":
        del data["trigger"]["agents"]  # (eta_i(0) is the dynamic rule's)
    path = tmp_path / "li.toml"
    path.write_text(to_toml(data))
    # the engine's z_i is sum_j (xbar_j - xbar_i), the paper's its negative: the rules take its norm
    ref = independent(data, dynamic(data, static=rule == "li_static"))
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "inprocess"), "--quiet"]) == 0
    got = json.loads((tmp_path / "inprocess" / "results.json").read_text())
    assert [got["broadcasts"][str(i)] for i in range(1, 7)] == [1 + k for k in ref]  # and the first event at t = 0
    # the distributed engine, one process per agent, on the first 2 s (the dynamic rule: 54 of its 188 broadcasts)
    distributed_is_inprocess(data, tmp_path, 2.0)
    assert max(got["final_error"].values()) < 0.2 * max(got["initial_error"].values())
    assert [c["held"] for c in got["trigger"]["conditions"] if c["name"] == "trigger.alpha_star"] == ([False] if rule == "li_dynamic" else [])


def test_eta0_must_be_positive_for_every_agent(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tomllib.loads(SCENARIO.read_text())
    data["trigger"]["agents"]["3"]["eta0"] = 0.0
    del data["trigger"]["agents"]["5"]
    bad = tmp_path / "bad.toml"
    bad.write_text(to_toml(data))
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "trigger.agents.3.eta0: 0.0 -- a positive number" in err and "missing for agents [5]" in err
