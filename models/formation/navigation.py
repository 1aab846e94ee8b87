"""Chapter 3's decentralized navigation function and hybrid Stop-Go controller, pure math (no I/O).

For agent i at q_i in the plane (3-1), with formation neighbours N_i^f (desired offsets c_ij = q_i* - q_j*),
the other agents and the obstacles it must keep clear of:
- goal function gamma_i = sum_j ||q_i - q_j - c_ij||^2 (3-6);
- connectivity b_ij(d_ij) (3-8): 1 inside R_s - delta_2, a quadratic down to 0 at R_s, 0 beyond;
- collision B_ik(d_ik) (after (3-8)): -d^2/delta_1^2 + 2 d/delta_1 inside delta_1, 1 outside;
- constraint beta_i = prod_j b_ij prod_k B_ik (3-7), over formation neighbours and over every other
  agent and obstacle (B = 1 beyond delta_1, so "those within the collision region" is the same set);
- navigation function phi_i = gamma_i / (gamma_i^k + beta_i)^(1/k) (3-5), its gradient (3-10) with
  grad beta_i by the product rule (the expression before (3-11)) and grad b_ij of (3-12);
- Stop-Go (3-9): u_i = -Gamma grad phi_i while agent i senses every formation neighbour, else 0.
This module is the pure core of the formation_stopgo model (models/formation/model.py, chapter 3,
section 3.5): models/formation/agents.py calls `navigation` on what each agent senses.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

Point = np.ndarray  # shape (2,)


@dataclass(frozen=True)
class NavigationGains:
    """The constants of (3-5)-(3-9); section 3.5 prints R_s = 25, delta_1 = delta_2 = 5, k = 0.1, Gamma = 500."""

    R_s: float = 25.0  # sensing (feedback) range
    delta_1: float = 5.0  # collision hazard disk, where B_ik acts
    delta_2: float = 5.0  # width of the band below R_s where b_ij acts
    k: float = 0.1
    Gamma: float = 500.0


def b(d: float, g: NavigationGains) -> float:
    """(3-8): keeps a formation neighbour inside the sensing range."""
    if d < g.R_s - g.delta_2:
        return 1.0
    if d > g.R_s:
        return 0.0
    s = d + 2.0 * g.delta_2 - g.R_s
    return -s * s / g.delta_2**2 + 2.0 * s / g.delta_2


def db(d: float, g: NavigationGains) -> float:
    """d b / d d: -2 (d + delta_2 - R_s) / delta_2^2 in the band, 0 elsewhere (so (3-12) = db * (q_i - q_j) / d)."""
    if d < g.R_s - g.delta_2 or d >= g.R_s:
        return 0.0
    return -2.0 * (d + g.delta_2 - g.R_s) / g.delta_2**2


def B(d: float, g: NavigationGains) -> float:
    """Collision avoidance: 0 at contact, 1 from delta_1 on."""
    if d > g.delta_1:
        return 1.0
    return -d * d / g.delta_1**2 + 2.0 * d / g.delta_1


def dB(d: float, g: NavigationGains) -> float:
    """d B / d d = 2 (delta_1 - d) / delta_1^2 inside delta_1, 0 outside."""
    return 2.0 * (g.delta_1 - d) / g.delta_1**2 if d <= g.delta_1 else 0.0


def _unit(v: np.ndarray) -> tuple[float, np.ndarray]:
    d = float(math.hypot(v[0], v[1]))
    return d, (v / d if d > 0 else np.zeros(2))


@dataclass(frozen=True)
class Navigation:
    """phi_i and its gradient for one agent, given where it believes everyone is."""

    value: float  # phi_i (3-5), in [0, 1]
    gradient: np.ndarray  # grad_qi phi_i (3-10)
    gamma: float
    beta: float


def navigation(q_i: Point, formation: Mapping[int, tuple[Point, Point]], others: Sequence[Point],
               g: NavigationGains) -> Navigation:
    """`formation`: neighbour j -> (q_j, c_ij); `others`: positions of every other agent and obstacle
    (formation neighbours included: they must not collide either)."""
    gamma = 0.0
    grad_gamma = np.zeros(2)
    for q_j, c_ij in formation.values():
        r = q_i - q_j - c_ij
        gamma += float(r @ r)
        grad_gamma += 2.0 * r
    factors: list[tuple[float, np.ndarray]] = []  # (value, gradient) of every b_ij and B_ik
    for q_j, _c in formation.values():
        d, u = _unit(q_i - q_j)
        factors.append((b(d, g), db(d, g) * u))
    for q_k in others:
        d, u = _unit(q_i - q_k)
        factors.append((B(d, g), dB(d, g) * u))
    beta = math.prod(f for f, _ in factors)
    grad_beta = np.zeros(2)
    for h, (_f, grad) in enumerate(factors):  # the product rule of the expression before (3-11)
        if grad.any():
            grad_beta += grad * math.prod(f for m, (f, _) in enumerate(factors) if m != h)
    base = gamma**g.k + beta
    if base <= 0.0:  # gamma = beta = 0 at once: excluded by Assumption 3.4
        raise ValueError("gamma_i and beta_i are both zero (Assumption 3.4 violated: the goal lies in a constraint region)")
    value = gamma / base ** (1.0 / g.k)
    gradient = (g.k * beta * grad_gamma - gamma * grad_beta) / (g.k * base ** (1.0 / g.k + 1.0))
    return Navigation(value, gradient, gamma, beta)


def stop_go(q_i: Point, formation: Mapping[int, tuple[Point, Point]], others: Sequence[Point], senses_all: bool,
            g: NavigationGains) -> np.ndarray:
    """(3-9): -Gamma grad phi_i when agent i senses every formation neighbour (i in V_f), else 0 (V_u)."""
    if not senses_all:
        return np.zeros(2)
    return -g.Gamma * navigation(q_i, formation, others, g).gradient


# -- the formation of section 3.5 -------------------------------------------------------------------------
PAIRS_3_5 = ((1, 4), (2, 5), (4, 6), (5, 6), (2, 3))  # the formation graph, the path 3-2-5-6-4-1
DESIRED_3_5 = {  # the text prints only the norms: |c14| = |c25| = |c46| = |c56| = 5 sqrt 5, |c23| = 10
    6: (0.0, 0.0), 4: (-5.0, 10.0), 5: (5.0, 10.0), 1: (-15.0, 15.0), 2: (15.0, 15.0), 3: (25.0, 15.0)}


def offsets(desired: Mapping[int, tuple[float, float]], pairs: Sequence[tuple[int, int]]) -> dict[tuple[int, int], np.ndarray]:
    """c_ij = q_i* - q_j* for both directions of every pair (c_ji = -c_ij, Assumption 3.3)."""
    out = {}
    for i, j in pairs:
        c = np.array(desired[i], dtype=float) - np.array(desired[j], dtype=float)
        out[i, j], out[j, i] = c, -c
    return out


def formation_problems(desired: Mapping[int, tuple[float, float]], pairs: Sequence[tuple[int, int]],
                       g: NavigationGains) -> list[str]:
    """What keeps a desired formation from satisfying Assumptions 3.3-3.4 (empty: it does): every
    delta_1 < |c_ij| < R_s - delta_2, and at the goal no two agents closer than delta_1 (beta_i > 0
    where gamma_i = 0)."""
    out = []
    for (i, j), c in offsets(desired, pairs).items():
        n = float(np.linalg.norm(c))
        if i < j and not g.delta_1 < n < g.R_s - g.delta_2:
            out.append(f"|c_{i}{j}| = {n:.4g}: expected delta_1 = {g.delta_1:g} < |c_ij| < R_s - delta_2 = {g.R_s - g.delta_2:g}")
    ids = sorted(desired)
    for a, i in enumerate(ids):
        for j in ids[a + 1:]:
            d = float(np.linalg.norm(np.subtract(desired[i], desired[j])))
            if d <= g.delta_1:
                out.append(f"agents {i} and {j} are {d:.4g} apart in the formation: expected more than delta_1 = {g.delta_1:g}")
    return out
