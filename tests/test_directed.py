"""Directed graphs (contracts/topology.py arcs): who hears whom, where netem routes, what the scenario
refuses, and the directed model's runs with loss (models/directed)."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from etswarm.contracts.errors import ScenarioError
from etswarm.contracts.scenario import parse
from etswarm.contracts.topology import Graph
from etswarm.orchestrator.cli import main

from tests.helpers import ROOT, raw, to_toml

YANG = ROOT / "examples" / "yang2016" / "example.toml"


def yang() -> dict:
    return tomllib.loads(YANG.read_text())


def test_an_arc_is_heard_one_way_and_the_laplacian_is_the_in_degree_one() -> None:
    g = Graph.from_pairs("G", [(3, 4)], [], [(1, 2), (2, 3)])
    assert g.neighbours(2) == {1} and g.receivers(2) == {3} and g.neighbours(1) == frozenset() and g.receivers(1) == {2}
    assert g.neighbours(4) == {3} and g.receivers(4) == {3} and g.directed
    assert g.pairs() == [(1, 2), (2, 3), (3, 4), (4, 3)]
    L = g.follower_matrix([1, 2, 3, 4])
    assert L.tolist() == [[0, 0, 0, 0], [-1, 1, 0, 0], [0, -1, 2, -1], [0, 0, -1, 1]]
    assert np.allclose(L.sum(axis=1), 0) and g.reachable([1]) == {1, 2, 3, 4} and g.reachable([3]) == {3, 4}


def test_netem_routes_along_arcs_only_and_a_lossy_run_is_the_same_in_both_engines(tmp_path: Path) -> None:
    data = yang()
    data["duration"] = 3.0
    data["netem"] = {"loss": 0.2, "seed": 7, "links": {"1->2": {"delay": 10}}}
    path = tmp_path / "lossy.toml"
    path.write_text(to_toml(data))
    outs = {}
    for engine in ("inprocess", "distributed"):
        extra = ["--engine", "inprocess"] if engine == "inprocess" else []
        assert main(["run", str(path), "--out", str(tmp_path / engine), "--quiet", *extra]) == 0
        outs[engine] = json.loads((tmp_path / engine / "results.json").read_text())
    links = outs["inprocess"]["messages"]["per_link"]
    arcs = {f"{a}->{b}" for a, b in data["graphs"]["G"]["arcs"]}
    assert set(links) == arcs  # 2 hears 1, 1 does not hear 2: no link 2->1
    assert sum(c["dropped"] for c in links.values()) > 0 and links["1->2"]["delayed"] > 0
    assert outs["distributed"]["messages"]["per_link"] == links and outs["distributed"]["broadcasts"] == outs["inprocess"]["broadcasts"]
    assert (tmp_path / "distributed" / "events.csv").read_bytes() == (tmp_path / "inprocess" / "events.csv").read_bytes()


@pytest.mark.parametrize("change, path, expected", [
    (lambda d: d["graphs"]["G"]["arcs"].append([2, 2]), "graphs.G.arcs[9]", "an arc between two different agents"),
    (lambda d: d["graphs"]["G"]["arcs"].append([1, 9]), "graphs.G.arcs[9]", "an arc [from, to] between followers; 9 is not an agent id"),
    (lambda d: d["graphs"]["G"]["arcs"].append([1, 2]), "graphs.G.arcs[9]", "each link once; 1 -> 2 is an arc already"),
    (lambda d: d["graphs"]["G"].update(edges=[[1, 2]]), "graphs.G.arcs[3]", "each link once; 1 -> 2 is in edges already"),
    (lambda d: d["graphs"]["G"].update(arcs="1->2"), "graphs.G.arcs", "a list of [i, j] pairs of agent ids"),
    (lambda d: d.update(netem={"links": {"2->1": {"loss": 0.5}}}), "netem.links.2->1", "1 never hears 2"),
    (lambda d: d["gains"].update(K=[[1.0, 2.0, 3.0]]), "gains.K", "expected (1, 2) (inputs x states) but found (1, 3)"),
    (lambda d: d["gains"].update(c=-1.0), "gains.c", "a positive coupling gain c"),
    (lambda d: d["trigger"].pop("c1"), "trigger.c1", "a positive number, for rule = 'yang'"),
    (lambda d: d.update(graphs={**d["graphs"], "H": d["graphs"]["G"]},
                        topology={"mode": "explicit", "schedule": [{"t": 0.0, "graph": "G"}, {"t": 1.0, "graph": "H"}]}), "graphs", "one graph"),
])
def test_bad_directed_scenarios_name_the_field(change, path: str, expected: str) -> None:
    data = yang()
    change(data)
    with pytest.raises(ScenarioError) as raised:
        parse(data, "yang.toml")
    lines = "\n".join(raised.value.lines())
    assert f"{path}:" in lines and expected in lines, lines


def test_other_models_refuse_arcs_naming_the_model() -> None:
    data = raw()
    data["graphs"]["G1"]["arcs"] = [[1, 2]]
    with pytest.raises(ScenarioError, match=r"graphs.G1.arcs: \[\[1, 2\]\] -- undirected edges: model 'linear_consensus' takes no directed graph"):
        parse(data, "consensus.toml")


def test_yang_and_li_triggers_by_hand() -> None:
    from etswarm.models.directed.rules import LiTrigger, YangTrigger

    yang = YangTrigger(0.6, 0.4)  # (5): ||e|| - 0.6 exp(-0.4 t) >= 0; at t = 1 the threshold is 0.402192
    assert yang.fires(1000, 1.0, 0.4022, 1.0) and not yang.fires(1000, 1.0, 0.4021, 1.0)
    assert not yang.fires(10**7, 1e4, 0.0, 1.0)  # exp underflows to 0: an agent at rest still does not fire
    li = LiTrigger(sigma=0.01, chi=0.1, xi=20.0, theta=30.0, eta=2.0, dt=0.001)
    assert li.fires(1, 0.001, 0.3, 1.0)  # 0.09 > 0.01 + 2 / 30 = 0.07667
    assert li.eta == pytest.approx(2.0 + 0.001 * (-0.2 + 20.0 * (0.01 - 0.0)))  # e = 0 after the event
    assert not li.fires(2, 0.002, 0.2, 1.0)  # 0.04 <= 0.07667
    assert li.eta == pytest.approx(2.0 + 0.001 * (-0.2 + 20.0 * (0.01 - 0.04)))
    static = LiTrigger(sigma=0.01, chi=0.0, xi=0.0, theta=float("inf"), eta=0.0, dt=0.001)
    assert static.fires(1, 0.001, 0.11, 1.0) and not static.fires(2, 0.002, 0.099, 1.0)  # (5): 0.0121 > 0.01, 0.0098 is not


def test_the_event_clock_runs_the_stateful_dynamic_rule_exactly(tmp_path: Path) -> None:
    """li_dynamic keeps eta_i per agent: the event clock's look-ahead copies must not share it."""
    data = tomllib.loads((ROOT / "examples" / "li2021" / "example51.toml").read_text())
    data["duration"] = 2.0
    path = tmp_path / "li.toml"
    path.write_text(to_toml(data))
    for clock in ("virtual", "event"):
        assert main(["run", str(path), "--clock", clock, "--out", str(tmp_path / clock), "--quiet"]) == 0
    for name in ("events.csv", "trace.csv"):
        assert (tmp_path / "event" / name).read_bytes() == (tmp_path / "virtual" / name).read_bytes()
    assert json.loads((tmp_path / "event" / "results.json").read_text())["broadcasts"]["6"] > 3


def test_hu_2020s_printed_numbers_follow_from_its_graph_and_mu_at_30_percent_of_its_bound() -> None:
    """Hu et al. 2020's example (its rule (10) is hu_dynamic, examples/hu2020): six
    satellites' relative dynamics on Fig. 1's digraph. From the graph: xi (w'L = 0) as printed; with the
    printed a(L) = 0.7939, mu = 0.3 x 2 a(L) / (xi_M ||L||^2) = 0.086856 (printed 0.0869) gives the printed
    theta_i = ||PBB'P|| = 87.3971 and, with sigma_i = 0.979, the printed delta_i = xi_i sigma_i / theta_i;
    Lemma 3's a(L) of this graph is 0.713, not 0.7939."""
    from scipy.linalg import eigh, null_space, solve_continuous_are

    arcs = [[1, 2], [2, 1], [1, 6], [6, 2], [2, 5], [6, 5], [5, 6], [5, 4], [4, 2], [4, 3], [3, 2]]
    w0 = 0.001
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [np.diag([0.0, 3 * w0**2, -(w0**2)]), np.array([[0, 2 * w0, 0], [-2 * w0, 0, 0], [0, 0, 0]])]])
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    data = {"name": "hu2020", "model": "directed_consensus", "dt": 0.01, "duration": 1.0,
            "agents": [{"id": i, "role": "follower", "x0": [float(i)] * 6} for i in range(1, 7)], "graphs": {"G": {"arcs": arcs}},
            "dynamics": {"A": A.tolist(), "B": B.tolist()}, "gains": {"K": (-B.T).tolist()}, "trigger": {"rule": "continuous"}}
    s = parse(data, "hu2020.toml")
    design = s.model.design(s)
    xi = design.weights
    assert np.round(xi, 4).tolist() == [0.25, 0.1071, 0.1071, 0.2143, 0.1786, 0.1429]
    a_L, xi_M, norm2 = 0.7939, float(xi.max()), design.norm_L ** 2
    mu = 0.3 * 2 * a_L / (xi_M * norm2)
    assert round(mu, 4) == 0.0869
    alpha = 2 * mu * a_L - mu**2 * xi_M * norm2  # alpha' of Theorem 1
    P = solve_continuous_are(A, B, np.eye(6), np.eye(3) / alpha)  # P A + A'P - alpha' P B B'P + I = 0
    theta = float(np.linalg.norm(P @ B @ B.T @ P, 2))
    assert theta == pytest.approx(87.3971, abs=5e-4)
    assert np.round(xi * 0.979 / theta * 1e3, 1).tolist() == [2.8, 1.2, 1.2, 2.4, 2.0, 1.6]
    Q = null_space(xi[None, :])  # Lemma 3: a(L) = min over x'xi = 0 of x'(Xi L + L'Xi) x / (2 x'Xi x)
    Xi = np.diag(xi)
    lemma3 = float(eigh(Q.T @ (Xi @ design.laplacian + design.laplacian.T @ Xi) @ Q, 2 * Q.T @ Xi @ Q, eigvals_only=True).min())
    assert round(lemma3, 3) == 0.713
