"""Gain design against the dissertation's printed numbers and closed forms (docs/scenarios.md)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from etswarm.contracts.errors import ScenarioError
from etswarm.contracts.scenario import load, parse
from etswarm.models.consensus import design as dz

from tests.helpers import SCENARIOS, raw

A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.0], [1.0]])


@pytest.mark.parametrize("name, graph, expected", [
    ("consensus_fixed", "G1", 0.2679), ("consensus_switching", "G1", 0.2679),
    ("consensus_switching", "G2", 0.1392), ("consensus_switching", "G3", 0.1729), ("containment", "G", 0.4915)])
def test_lambda_min_of_the_printed_graphs(name: str, graph: str, expected: float) -> None:
    s = load(SCENARIOS / f"{name}.toml")
    assert dz.lambda_mins(s)[graph] == pytest.approx(expected, abs=5e-5)


def test_fixed_graph_is_h1_of_442_and_lambda_is_2_minus_sqrt3() -> None:
    s = load(SCENARIOS / "consensus_fixed.toml")
    h = s.graphs["G1"].follower_matrix(s.followers)
    assert h.tolist() == [[3, -1, 0, -1], [-1, 1, 0, 0], [0, 0, 1, 0], [-1, 0, 0, 1]]
    assert dz.lambda_mins(s)["G1"] == pytest.approx(2 - math.sqrt(3), rel=1e-12)


@pytest.mark.parametrize("P, delta", [
    ([[24.82, 10.58], [10.58, 9.13]], 0.2679),  # 4.4.1
    ([[38.7868, 17.5485], [17.5485, 15.708]], 0.1392),  # 4.4.2, corrected (docs/scenarios.md)
    ([[15.897, 5.969], [5.969, 5.266]], 0.4915),  # 5.5
])
def test_printed_p_satisfy_their_riccati_inequality(P: list[list[float]], delta: float) -> None:
    P_ = np.array(P)
    assert dz.p_problems(P_, A, B, delta) == []
    assert np.linalg.eigvalsh(dz.riccati_residual(P_, A, B, delta)).max() < 0


def test_residual_eigenvalues_of_441_match_spec() -> None:
    eig = np.linalg.eigvalsh(dz.riccati_residual(np.array([[24.82, 10.58], [10.58, 9.13]]), A, B, 2 - math.sqrt(3)))
    assert eig == pytest.approx([-13.85, -1.21], abs=0.01)


def test_printed_p_of_442_is_rejected_as_not_symmetric() -> None:
    data = raw("consensus_switching")
    data["gains"]["P"] = [[38.7868, 17.5485], [10.58, 9.13]]
    with pytest.raises(ScenarioError) as err:
        parse(data, "s.toml")
    (problem,) = err.value.problems
    assert problem.path == "gains.P" and "symmetric" in problem.expected
    assert "17.5485" in problem.expected and "10.58" in problem.expected


@pytest.mark.parametrize("delta", [0.1392, 0.2679, 0.4915, 1.0])
def test_designed_p_satisfies_the_inequality_with_the_margin(delta: float) -> None:
    P = dz.design_p(A, B, delta, margin=0.1)
    assert np.allclose(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0
    # the ARE solution leaves exactly -margin I as residual
    assert np.allclose(dz.riccati_residual(P, A, B, delta), -0.1 * np.eye(2), atol=1e-8)


def test_design_without_p_designs_one() -> None:
    data = raw("consensus_fixed")
    del data["gains"]["P"]
    s = parse(data)
    d = dz.design(s)
    assert d.P_source == "designed"
    assert max(d.riccati_eigenvalues) == pytest.approx(-0.1, abs=1e-8)
    assert np.allclose(d.K, B.T @ d.P)


def test_certified_threshold_of_1a_is_of_order_1e5_with_a_positive_bound() -> None:
    s = load(SCENARIOS / "consensus_fixed.toml")
    d = dz.design(s)
    for i in s.followers:
        assert 1e-5 < d.c_certified[i] < 1e-4
        assert d.c_certified[i] == pytest.approx(2.3e-5, rel=0.05)  # docs/scenarios.md
        assert 0 < d.tau_bound_s[i] == pytest.approx(5.5e-8, rel=0.05)
    assert d.k["k2"] > 0 and d.k["k3"] > 0 and d.beta > d.k["k3"] / d.k["k1"]  # (4-21)


def test_beta_maximises_the_threshold_at_fixed_delta1() -> None:
    s = load(SCENARIOS / "consensus_fixed.toml")
    d = dz.design(s)
    a, b, g = d.k["k1"], d.k["k3"], d.k["k2"]
    best = dz._c2_over_sigma(a, b, g, d.beta)
    for factor in (0.5, 0.9, 1.1, 2.0):
        assert dz._c2_over_sigma(a, b, g, d.beta * factor) < best


def test_certified_threshold_of_containment_uses_chapter_5_constants() -> None:
    s = load(SCENARIOS / "containment.toml")
    d = dz.design(s)
    assert d.theory == "chapter5" and set(d.k) == {"k1", "k2"}
    assert d.beta > d.k["k2"] / d.delta1  # (5-23)
    c2 = (d.delta1 - d.k["k2"] / d.beta) / (d.k["k1"] + d.k["k2"] * d.beta)
    assert d.c_certified[1] == pytest.approx(math.sqrt(0.9 * c2))


def test_k_constants_closed_form_for_fixed_graph() -> None:
    s = load(SCENARIOS / "consensus_fixed.toml")
    d = dz.design(s)
    H = s.graphs["G1"].follower_matrix(s.followers)
    M = 2 * d.P @ B @ B.T @ d.P
    lam = np.linalg.eigvalsh(H)
    assert d.k["k1"] == pytest.approx(d.delta1 / lam.max() ** 2)
    # H (x) M has singular values lambda_i(H) * sigma_j(M)
    assert d.k["k2"] == pytest.approx(lam.max() * np.linalg.eigvalsh(M).max() - d.delta1)


def test_stabilizable_pbh() -> None:
    assert dz.stabilizable(A, B)
    assert not dz.stabilizable(A, np.array([[1.0], [0.0]]))
    assert dz.stabilizable(np.array([[-1.0, 0.0], [0.0, 1.0]]), np.array([[0.0], [1.0]]))


def _kron_constants(theory: str, hs: list[np.ndarray], M: np.ndarray, n: int, d1: float) -> dict[str, float]:
    """The constants as printed, by SVD of the full Kronecker matrices (the reference)."""
    N = hs[0].shape[0]
    if theory == "chapter4":
        return {"k1": min(d1 * dz.smin(np.linalg.matrix_power(np.linalg.inv(h), 2)) for h in hs),
                "k2": max(dz.smax(np.kron(h, M)) - d1 for h in hs),
                "k3": max(dz.smax(np.kron(np.eye(N), M) - np.kron(np.linalg.inv(h), 2 * d1 * np.eye(n))) for h in hs)}
    (lf,) = hs
    return {"k1": dz.smax(np.kron(lf @ lf @ lf, M) - np.kron(lf @ lf, d1 * np.eye(n))),
            "k2": 0.5 * dz.smax(np.kron(lf, 2 * d1 * np.eye(n)) - np.kron(lf @ lf, M))}


@pytest.mark.parametrize("name", ["consensus_fixed", "consensus_switching", "containment"])
def test_closed_form_constants_equal_the_kronecker_svds(name: str) -> None:
    s = load(SCENARIOS / f"{name}.toml")
    d = dz.design(s)
    hs = list(dz.follower_matrices(s).values())
    M = 2 * d.P @ B @ B.T @ d.P
    for d1 in (0.3 * d.delta_min, d.delta1):
        fast = dz._constants(d.theory, hs, M, 2, d1)
        slow = _kron_constants(d.theory, hs, M, 2, d1)
        assert fast == pytest.approx(slow, rel=1e-9)
    BK = B @ d.K
    eye = np.eye(4)
    ref_c1 = max(dz.smax(np.kron(eye, A) + np.kron(h, BK)) + dz.smax(np.kron(h, BK)) + dz.smax(A) for h in hs)
    ref_c0 = dz.smax(A) if d.theory == "chapter4" else dz.smax(np.kron(eye, BK))
    assert d.c_bar == pytest.approx(max(ref_c0, ref_c1), rel=1e-9)
