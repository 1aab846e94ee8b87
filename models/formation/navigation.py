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
section 3.5): models/formation/bank.py calls `navigation_rows` on what the agents of a host sense.
"""
from __future__ import annotations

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


def b_rows(d: np.ndarray, g: NavigationGains) -> np.ndarray:
    """(3-8), elementwise: keeps a formation neighbour inside the sensing range (1 inside R_s - delta_2,
    a quadratic down to 0 at R_s, 0 beyond)."""
    s = d + 2.0 * g.delta_2 - g.R_s
    return np.where(d < g.R_s - g.delta_2, 1.0, np.where(d > g.R_s, 0.0, -s * s / g.delta_2**2 + 2.0 * s / g.delta_2))


def db_rows(d: np.ndarray, g: NavigationGains) -> np.ndarray:
    """d b / d d: -2 (d + delta_2 - R_s) / delta_2^2 in the band, 0 elsewhere (so (3-12) = db * (q_i - q_j) / d)."""
    return np.where((d < g.R_s - g.delta_2) | (d >= g.R_s), 0.0, -2.0 * (d + g.delta_2 - g.R_s) / g.delta_2**2)


def B_rows(d: np.ndarray, g: NavigationGains) -> np.ndarray:
    """Collision avoidance (after (3-8)), elementwise: 0 at contact, 1 beyond delta_1 (and for an agent not
    sensed, d = NaN: the event clock's placeholder for one that is certainly beyond it)."""
    return np.where(d <= g.delta_1, -d * d / g.delta_1**2 + 2.0 * d / g.delta_1, 1.0)


def dB_rows(d: np.ndarray, g: NavigationGains) -> np.ndarray:
    """d B / d d = 2 (delta_1 - d) / delta_1^2 inside delta_1, 0 outside."""
    return np.where(d <= g.delta_1, 2.0 * (g.delta_1 - d) / g.delta_1**2, 0.0)


def b(d: float, g: NavigationGains) -> float:
    return float(b_rows(np.asarray(d, dtype=float), g))


def B(d: float, g: NavigationGains) -> float:
    return float(B_rows(np.asarray(d, dtype=float), g))


@dataclass(frozen=True)
class Navigation:
    """phi_i and its gradient for each agent of a bank (row a: agent a), given where each believes everyone is."""

    value: np.ndarray  # phi_i (3-5), in [0, 1]
    gradient: np.ndarray  # grad_qi phi_i (3-10), a row per agent
    gamma: np.ndarray
    beta: np.ndarray


def _distances(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """||v|| and v / ||v|| (0 where v = 0) of every vector of V (..., 2)."""
    d = np.hypot(V[..., 0], V[..., 1])
    u = np.divide(V, d[..., None], out=np.zeros_like(V), where=d[..., None] > 0)
    return d, u


def _last(accumulated: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return accumulated[:, -1] if accumulated.shape[1] else np.zeros(shape)


def navigation_rows(q: np.ndarray, formation: np.ndarray, offsets: np.ndarray, in_formation: np.ndarray,
                    others: np.ndarray, in_others: np.ndarray, g: NavigationGains) -> Navigation:
    """phi_i (3-5) and its gradient (3-10) of m agents at once.

    q (m, 2): the agents; formation (m, F, 2): where each believes its formation neighbours are, with
    offsets (m, F, 2) the c_ij and in_formation (m, F) which slots hold a neighbour (rows have F slots,
    the others padding); others (m, O, 2): every other agent and obstacle each must keep clear of
    (only those within delta_1, "the collision region", act: beyond it a slot multiplies by 1 and adds
    +0.0, whatever its position, and a NaN position, an agent not sensed, is beyond it), in_others
    (m, O) which slots are real. Every sum and product runs along the slots in order, so an agent's
    bits do not depend on the other rows or on the padding (a padded slot adds 0 and multiplies by 1).
    grad beta_i is the product rule of the expression before (3-11), each factor's gradient times the
    product of the others (the prefix and suffix products of the factors)."""
    m = len(q)
    r = np.where(in_formation[..., None], (q[:, None, :] - formation) - offsets, 0.0)  # q_i - q_j - c_ij
    gamma = _last(np.add.accumulate(r[..., 0] * r[..., 0] + r[..., 1] * r[..., 1], axis=1), (m,))  # (3-6)
    grad_gamma = _last(np.add.accumulate(2.0 * r, axis=1), (m, 2))
    d_f, u_f = _distances(np.where(in_formation[..., None], q[:, None, :] - formation, 0.0))
    V_o = q[:, None, :] - others
    d_o = np.hypot(V_o[..., 0], V_o[..., 1])
    near = in_others & (d_o <= g.delta_1)  # only these act: B = 1 and grad B = +0.0 exactly for the others
    factors = np.where(in_formation, b_rows(d_f, g), 1.0)
    grads = np.where(in_formation, db_rows(d_f, g), 0.0)[..., None] * u_f
    acting = np.count_nonzero(near)
    if acting:
        u_o = np.divide(V_o, d_o[..., None], out=np.zeros_like(V_o), where=d_o[..., None] > 0)
        factors = np.concatenate([factors, np.where(near, B_rows(d_o, g), 1.0)], axis=1)
        grads = np.concatenate([grads, np.where(near[..., None], dB_rows(d_o, g)[..., None] * u_o, 0.0)], axis=1)
    # (else every other slot would multiply by 1.0 and add +0.0: the same bits without them, but for one + 0.0 below)
    ones = np.ones((m, 1))
    prefix = np.multiply.accumulate(np.concatenate([ones, factors], axis=1), axis=1)  # prefix[:, h] = f_0 ... f_{h-1}
    suffix = np.multiply.accumulate(np.concatenate([ones, factors[:, ::-1]], axis=1), axis=1)[:, ::-1]  # suffix[:, h] = f_h ... f_last
    beta = prefix[:, -1]  # (3-7)
    without = prefix[:, :-1] * suffix[:, 1:]  # the product of every factor but h
    grad_beta = _last(np.add.accumulate(grads * without[..., None], axis=1), (m, 2))
    if not acting and others.shape[1]:
        grad_beta = grad_beta + 0.0  # what the other slots' +0.0 terms do: -0.0 becomes +0.0
    base = gamma**g.k + beta
    if (base <= 0.0).any():  # gamma = beta = 0 at once: excluded by Assumption 3.4
        raise ValueError("gamma_i and beta_i are both zero (Assumption 3.4 violated: the goal lies in a constraint region)")
    value = gamma / base ** (1.0 / g.k)
    gradient = (g.k * beta[:, None] * grad_gamma - gamma[:, None] * grad_beta) / (g.k * base ** (1.0 / g.k + 1.0))[:, None]
    return Navigation(value, gradient, gamma, beta)


def navigation(q_i: Point, formation: Mapping[int, tuple[Point, Point]], others: Sequence[Point],
               g: NavigationGains) -> Navigation:
    """One agent's phi_i and gradient (a bank of one, as rows of length 1): `formation` maps neighbour
    j -> (q_j, c_ij); `others` are the positions of every other agent and obstacle (formation
    neighbours included: they must not collide either)."""
    nf, no = len(formation), len(others)
    Qf = np.array([q for q, _ in formation.values()], dtype=float).reshape(1, nf, 2)
    C = np.array([c for _, c in formation.values()], dtype=float).reshape(1, nf, 2)
    Qo = np.array(others, dtype=float).reshape(1, no, 2)
    return navigation_rows(np.asarray(q_i, dtype=float).reshape(1, 2), Qf, C, np.ones((1, nf), dtype=bool), Qo,
                           np.ones((1, no), dtype=bool), g)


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
