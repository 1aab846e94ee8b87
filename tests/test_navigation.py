"""Chapter 3's navigation function and Stop-Go controller (models/formation/navigation.py) on hand-made cases."""
from __future__ import annotations

import math

import numpy as np
import pytest
from etswarm.contracts.errors import ScenarioError
from etswarm.contracts.scenario import load, parse
from etswarm.models.formation.navigation import (
    DESIRED_3_5,
    PAIRS_3_5,
    B,
    NavigationGains,
    b,
    navigation,
    offsets,
)

from tests.helpers import SCENARIOS, raw

G = NavigationGains()


def test_b_and_B_have_the_values_of_3_8_at_their_ends() -> None:
    assert b(0.0, G) == b(19.999, G) == 1.0 and b(25.0, G) == pytest.approx(0.0) and b(30.0, G) == 0.0
    assert b(20.0, G) == pytest.approx(1.0)  # continuous where the band starts
    assert B(0.0, G) == 0.0 and B(5.0, G) == pytest.approx(1.0) and B(6.0, G) == 1.0
    assert 0 < b(22.5, G) < 1 and 0 < B(2.5, G) < 1


def test_the_goal_is_the_minimum_and_a_constraint_the_maximum() -> None:
    c = offsets(DESIRED_3_5, PAIRS_3_5)
    q = {i: np.array(p) for i, p in DESIRED_3_5.items()}
    at_goal = navigation(q[2], {5: (q[5], c[2, 5]), 3: (q[3], c[2, 3])}, [q[j] for j in q if j != 2], G)
    assert at_goal.value == pytest.approx(0.0) and np.allclose(at_goal.gradient, 0.0)
    touching = navigation(q[3] + np.array([0.0, 1e-9]), {2: (q[2], c[3, 2])}, [q[3]], G)  # in contact with an obstacle at q_3
    assert touching.beta == pytest.approx(0.0, abs=1e-8) and touching.value == pytest.approx(1.0)


@pytest.mark.parametrize("seed", range(8))
def test_the_gradient_of_3_10_matches_finite_differences(seed: int) -> None:
    """Random positions with every factor active somewhere: neighbours in the b band (20 < d < 25) and
    obstacles inside delta_1."""
    rng = np.random.default_rng(seed)
    q_i = rng.uniform(-3, 3, 2)
    formation = {j: (q_i + v, rng.uniform(-12, 12, 2)) for j, v in
                 enumerate([np.array([21.0 + rng.uniform(0, 3), 0.0]), rng.uniform(-10, 10, 2)])}
    others = [q_i + rng.uniform(-4, 4, 2), q_i + np.array([rng.uniform(6, 9), 0.0]), *[p for p, _ in formation.values()]]
    nav = navigation(q_i, formation, others, G)
    h = 1e-6
    fd = np.array([(navigation(q_i + h * e, formation, others, G).value[0] - navigation(q_i - h * e, formation, others, G).value[0]) / (2 * h)
                   for e in np.eye(2)])
    assert np.allclose(nav.gradient[0], fd, rtol=1e-5, atol=1e-9), (nav.gradient, fd)
    assert np.allclose(nav.gradient[0], product_rule(q_i, formation, others), rtol=1e-12, atol=1e-15)


def product_rule(q_i: np.ndarray, formation: dict, others: list) -> np.ndarray:
    """(3-10) as the text writes it, one factor at a time: grad beta_i = sum_h grad f_h prod_{m != h} f_m
    (an independent loop; navigation_rows takes prefix and suffix products instead)."""
    def unit(v: np.ndarray) -> tuple[float, np.ndarray]:
        d = math.hypot(*v)
        return d, (v / d if d > 0 else np.zeros(2))

    gamma = sum(float((q_i - q - c) @ (q_i - q - c)) for q, c in formation.values())
    grad_gamma = sum((2.0 * (q_i - q - c) for q, c in formation.values()), np.zeros(2))
    factors = []
    for q, _ in formation.values():
        d, u = unit(q_i - q)
        band = G.R_s - G.delta_2 <= d < G.R_s
        factors.append((b(d, G), (-2.0 * (d + G.delta_2 - G.R_s) / G.delta_2**2 if band else 0.0) * u))
    for q in others:
        d, u = unit(q_i - q)
        factors.append((B(d, G), (2.0 * (G.delta_1 - d) / G.delta_1**2 if d <= G.delta_1 else 0.0) * u))
    beta = math.prod(f for f, _ in factors)
    grad_beta = sum((g * math.prod(f for m, (f, _) in enumerate(factors) if m != h) for h, (_, g) in enumerate(factors)), np.zeros(2))
    base = gamma**G.k + beta
    return (G.k * beta * grad_gamma - gamma * grad_beta) / (G.k * base ** (1.0 / G.k + 1.0))


def test_stop_go_moves_only_an_agent_that_senses_every_formation_neighbour() -> None:
    """(3-9): u_i = -Gamma grad phi_i in V_f, towards its place; 0 in V_u (the bank's hold: test_formation.py)."""
    c = offsets(DESIRED_3_5, PAIRS_3_5)
    q1, q4 = np.array([-14.0, 14.0]), np.array([-5.0, 10.0])
    go = -G.Gamma * navigation(q1, {4: (q4, c[1, 4])}, [q4], G).gradient[0]
    assert np.linalg.norm(go) > 0 and go @ (np.array(DESIRED_3_5[1]) - q1) > 0  # towards its place


def test_the_chosen_formation_satisfies_assumptions_3_3_and_3_4() -> None:
    c = offsets(DESIRED_3_5, PAIRS_3_5)
    norms = {p: float(np.linalg.norm(c[p])) for p in PAIRS_3_5}
    assert norms == pytest.approx({(1, 4): 5 * math.sqrt(5), (2, 5): 5 * math.sqrt(5), (4, 6): 5 * math.sqrt(5),
                                   (5, 6): 5 * math.sqrt(5), (2, 3): 10.0})
    assert all(np.array_equal(c[j, i], -c[i, j]) for i, j in PAIRS_3_5)
    assert load(SCENARIOS / "formation_stopgo.toml").params.offsets  # the model's own checks of 3.3-3.4 pass on it
    data = raw("formation_stopgo")
    data["formation"]["offsets"]["2-3"] = [-3, 0]  # |c23| = 3 < delta_1
    with pytest.raises(ScenarioError, match=r"formation.offsets.\"2-3\": \[-3(\.0)?, 0(\.0)?\] -- delta_1 = 5 < \|c_ij\| < R_s - delta_2 = 20 "
                                              r"\(Assumption 3.4\); \|c_23\| = 3"):
        parse(data, "squeezed.toml")
