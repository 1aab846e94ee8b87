"""The numbers the literature's theorems bound, computed from a scenario of the linear models: the
Laplacian's lambda_2 and lambda_n, the closed-loop rate, Yang et al. 2016's bound for time_decay. The
conditions themselves are contracts/conditions.py's. Pure.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from etswarm.contracts.conditions import Condition, below


def laplacian_spectrum(L: np.ndarray) -> tuple[float, float]:
    """lambda_2 (the algebraic connectivity) and lambda_n (the largest eigenvalue) of a symmetric Laplacian."""
    from etswarm.models.consensus.sampled_loop import symmetric_eigenvalues

    lam = np.sort(symmetric_eigenvalues(L))
    return (float(lam[1]) if len(lam) > 1 else 0.0), float(lam[-1])


def yang_time_decay(spec: Any, rate: float, theorem: str, label: str) -> list[Condition]:
    """Yang et al. 2016 Theorem 1 for time_decay: 0 < alpha < the closed-loop rate (`label` says which), and
    c0 = 0 for asymptotic consensus (c0 > 0 gives only a bounded error)."""
    return [below("trigger.alpha", spec["alpha"], rate, theorem, label=label),
            Condition("trigger.c0", spec["c0"], "= 0 (c0 > 0: the error stays bounded, it does not vanish)", spec["c0"] == 0, theorem)]


def closed_loop_rate(A: np.ndarray, BK: np.ndarray, eigenvalues: np.ndarray) -> float:
    """-max Re eig(A - lambda BK) over the graph eigenvalues `lambda` (complex for a directed graph): the
    decay rate of the error dynamics e' = (I (x) A - H (x) BK) e under u_i = K sum_j (x_j - x_i), and the
    bound Yang et al. 2016 Theorem 1 puts on alpha (with their u_i = cK_Y sum_j a_ij (x_i - x_j), BK = -c B K_Y
    and Pi = I (x) A + c Delta (x) B K_Y over the nonzero eigenvalues Delta of L)."""
    worst = max(float(np.max(np.linalg.eigvals(A - lam * BK).real)) for lam in np.atleast_1d(eigenvalues))
    return -worst
