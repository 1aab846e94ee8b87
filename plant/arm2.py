"""The two-link revolute direct-drive arm of chapter 2 ((2-1) and section 2.6 of the dissertation),
pure: no I/O, no clock.

M(q) q'' + V_m(q, q') q' + F q' = tau + tau_d, in the horizontal plane (no gravity), with
  M(q) = [[p1 + 2 p3 cos q2, p2 + p3 cos q2], [p2 + p3 cos q2, p2]],
  V_m(q, q') = [[-p3 sin q2 q2', -p3 sin q2 (q1' + q2')], [p3 sin q2 q1', 0]],
  F = diag(fd1, fd2), theta = [p1, p2, p3, fd1, fd2].
The state is x = (q1, q2, q1', q2'); `dynamics(theta)` is the f(t, x, tau) that plant/integrators.py
steps with tau held over a sample. The parameter vector switches between THETA_1 and THETA_2 with the
switching signal; the controller's best guesses are THETA_1_HAT and THETA_2_HAT (section 2.6).
This module is the arm's core; the controller, the switching signals and the scenarios of the
chapter-2 experiment are not built yet.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Theta:
    p1: float
    p2: float
    p3: float
    fd1: float
    fd2: float


THETA_1 = Theta(3.473, 0.196, 0.242, 5.3, 1.1)
THETA_2 = Theta(3.6, 0.4, 0.4, 3.3, 1.1)
THETA_1_HAT = Theta(3.7, 0.22, 0.22, 4.8, 1.0)
THETA_2_HAT = Theta(3.3, 0.36, 0.44, 3.0, 1.0)


def inertia(q2: float, th: Theta) -> np.ndarray:
    c = math.cos(q2)
    return np.array([[th.p1 + 2.0 * th.p3 * c, th.p2 + th.p3 * c], [th.p2 + th.p3 * c, th.p2]])


def coriolis(q2: float, qd: np.ndarray, th: Theta) -> np.ndarray:
    """V_m(q, q') of (2-1); V_m q' is the Coriolis and centripetal torque."""
    s = th.p3 * math.sin(q2)
    return np.array([[-s * qd[1], -s * (qd[0] + qd[1])], [s * qd[0], 0.0]])


def friction(th: Theta) -> np.ndarray:
    return np.diag([th.fd1, th.fd2])


def dynamics(th: Theta, disturbance: Callable[[float], np.ndarray] | None = None) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
    """f(t, x, tau) = (q', M^-1 (tau + tau_d(t) - V_m q' - F q')) for x = (q, q')."""
    F = friction(th)

    def f(t: float, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        q2, qd = x[1], x[2:]
        rhs = tau - coriolis(q2, qd, th) @ qd - F @ qd
        if disturbance is not None:
            rhs = rhs + disturbance(t)
        return np.concatenate([qd, np.linalg.solve(inertia(q2, th), rhs)])

    return f


def kinetic_energy(x: np.ndarray, th: Theta) -> float:
    """1/2 q'^T M(q) q': with F = 0 and tau = 0 it is constant (M' - 2 V_m is skew-symmetric)."""
    qd = x[2:]
    return 0.5 * float(qd @ inertia(x[1], th) @ qd)


def inertia_eigenvalue_range(th: Theta, points: int = 3601) -> tuple[float, float]:
    """The smallest and the largest eigenvalue of M(q) over q2 in [0, 2 pi) (a grid of `points`)."""
    eig = np.array([np.linalg.eigvalsh(inertia(q2, th)) for q2 in np.linspace(0.0, 2 * math.pi, points)])
    return float(eig.min()), float(eig.max())


def inertia_ratio(th_i: Theta, th_j: Theta, points: int = 3601) -> float:
    """max over q2 of the largest eigenvalue of M_i^-1 M_j: how much V_j = 1/2 q'^T M_j q' can exceed
    V_i at one state, the sharper mu of the dwell time (2-48) from the two Lyapunov functions' inertia
    terms (estimated on a grid of q2; M depends on q2 only)."""
    best = 0.0
    for q2 in np.linspace(0.0, 2 * math.pi, points):
        best = max(best, float(np.max(np.linalg.eigvals(np.linalg.solve(inertia(q2, th_i), inertia(q2, th_j))).real)))
    return best
