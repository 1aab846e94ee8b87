"""Gain design and the certified trigger threshold (docs/scenarios.md, "How the certified threshold is chosen").

Chapter 4 (one leader, fixed or switching topology): Riccati inequality (4-5)/(4-50), K = B^T P (4-6),
k1..k3 of 4.3.5 (with S_max, correcting 4.2's S_min, docs/scenarios.md), c_i of (4-20)/(4-57), bound (4-32).
Chapter 5 (several leaders, fixed topology): (5-7), k1 (5-24), k2 (5-25), c_i of (5-22), bound (5-39).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from etswarm.contracts.sampling import matmul_fixed
from etswarm.models.consensus.sampled_loop import symmetric_eigenvalues

if TYPE_CHECKING:
    from etswarm.contracts.scenario import Scenario

DELTA1_FRACTION = 0.99  # delta_1 <= 0.99 delta_min keeps delta_2 = delta_min - delta_1 of (4-29) positive
SYMMETRY_TOL = 1e-9
DEFAULT_SIGMA = 0.5  # sigma_i of (4-20) where the scenario gives none


def smax(m: np.ndarray) -> float:
    from scipy.linalg import svdvals  # SciPy only where a design is computed: `etswarm --help` starts without it

    return float(svdvals(m)[0])


def smin(m: np.ndarray) -> float:
    from scipy.linalg import svdvals

    return float(svdvals(m)[-1])


def riccati_residual(P: np.ndarray, A: np.ndarray, B: np.ndarray, delta: float) -> np.ndarray:
    """P A + A^T P - 2 delta P B B^T P + delta I of (4-5); negative definite when P is admissible."""
    return P @ A + A.T @ P - 2.0 * delta * P @ B @ B.T @ P + delta * np.eye(A.shape[0])


def p_problems(P: np.ndarray, A: np.ndarray, B: np.ndarray, delta: float) -> list[str]:
    """Why P is not admissible for (4-5)/(4-50)/(5-7) at delta, or [] when it is."""
    scale = max(1.0, float(np.abs(P).max()))
    if not np.allclose(P, P.T, rtol=0.0, atol=SYMMETRY_TOL * scale):
        return [f"a symmetric P; P[0][1] = {P[0, 1]:g} but P[1][0] = {P[1, 0]:g}" if P.shape[0] > 1 else "a symmetric P"]
    eig = np.linalg.eigvalsh((P + P.T) / 2)
    if eig.min() <= 0:
        return [f"a positive definite P; its smallest eigenvalue is {eig.min():.6g}"]
    res = np.linalg.eigvalsh(riccati_residual(P, A, B, delta))
    if res.max() >= 0:
        return [f"a P that satisfies P A + A^T P - 2 delta P B B^T P + delta I < 0 at delta = {delta:.6g}; "
                f"the residual has eigenvalue {res.max():.6g} >= 0"]
    return []


def design_p(A: np.ndarray, B: np.ndarray, delta: float, margin: float) -> np.ndarray:
    """Solve the ARE with Q = (delta + margin) I, R = I / (2 delta): its P meets (4-5) with residual -margin I."""
    from scipy.linalg import solve_continuous_are

    n, m = B.shape
    P = solve_continuous_are(A, B, (delta + margin) * np.eye(n), np.eye(m) / (2.0 * delta))
    return machine_independent((P + P.T) / 2)


SIGNIFICANT = 12  # digits a designed number keeps


def significant(v: float) -> float:
    """`v` rounded to SIGNIFICANT digits. LAPACK's last bits depend on the kernels the CPU selects (an
    AVX-512 and an AVX2 machine gave the Riccati P and the certified c apart in the 15th digit), and a
    run that uses them (K, the thresholds) would then count other broadcasts on another machine; rounded,
    every machine runs the same numbers (the design table's Riccati residual is the rounded P's)."""
    return float(f"{v:.{SIGNIFICANT}g}")


def machine_independent(values: np.ndarray) -> np.ndarray:
    """Every entry of `values` rounded by `significant`."""
    return np.array([significant(v) for v in np.asarray(values, dtype=float).ravel()]).reshape(np.shape(values))


def stabilizable(A: np.ndarray, B: np.ndarray) -> bool:
    """PBH test: rank [A - lambda I, B] = n for every eigenvalue with Re(lambda) >= 0."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if lam.real >= -1e-12 and np.linalg.matrix_rank(np.hstack([A - lam * np.eye(n), B]), tol=1e-9) < n:
            return False
    return True


@dataclass
class Design:
    theory: str  # "chapter4" or "chapter5"
    lambda_min: dict[str, float]  # per graph: lambda_min(H_p) or lambda_min(L_F)
    delta_min: float
    P: np.ndarray
    P_source: str  # "given" or "designed"
    riccati_eigenvalues: list[float]
    K: np.ndarray
    delta1: float
    k: dict[str, float]  # k1, k2 (, k3)
    beta: float
    c_bar: float  # max(c_bar_0, c_bar_1) of (4-33) / Theorem 5.2
    c_certified: dict[int, float]
    tau_bound_s: dict[int, float]  # (4-32) / (5-39) with each agent's certified c
    feasible: bool
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "theory": self.theory, "lambda_min": self.lambda_min, "delta_min": self.delta_min,
            "P": self.P.tolist(), "P_source": self.P_source, "riccati_eigenvalues": self.riccati_eigenvalues,
            "K": self.K.tolist(), "delta1": self.delta1, **self.k, "beta": self.beta, "c_bar": self.c_bar,
            "c_certified": {str(i): v for i, v in self.c_certified.items()},
            "tau_bound_s": {str(i): v for i, v in self.tau_bound_s.items()},
            "feasible": self.feasible, "notes": self.notes,
        }


def follower_matrices(s: Scenario) -> dict[str, np.ndarray]:
    return {name: g.follower_matrix(s.followers) for name, g in s.graphs.items()}


def lambda_mins(s: Scenario) -> dict[str, float]:
    return {name: float(symmetric_eigenvalues(h).min()) for name, h in follower_matrices(s).items()}


def _constants(theory: str, hs: list[np.ndarray], M: np.ndarray, n: int, d1: float) -> dict[str, float]:
    """k1..k3 (4.3.5, S_max, docs/scenarios.md) or k1, k2 of (5-24)/(5-25); M = 2 P B B^T P.

    H (or L_F) and M are symmetric, so every Kronecker sum below is diagonalised by U (x) V (H = U L U^T,
    M = V D V^T) and its singular values are |f(lambda_i, mu_j)| over all pairs: the same numbers as an
    SVD of the Nn x Nn matrix (tests/test_design.py checks it), at the cost of two small eigh."""
    mu = np.linalg.eigvalsh(M)
    lams = [symmetric_eigenvalues(h) for h in hs]
    if theory == "chapter4":
        return {
            "k1": min(d1 / float(lam.max()) ** 2 for lam in lams),  # d1 S_min(H^-2) = d1 / lambda_max(H)^2
            "k2": max(float(lam.max()) * float(np.abs(mu).max()) - d1 for lam in lams),  # S_max(H (x) M) - d1
            "k3": max(float(np.abs(mu[None, :] - 2 * d1 / lam[:, None]).max()) for lam in lams),
        }
    (lam,) = lams
    return {"k1": float(np.abs(lam[:, None] ** 3 * mu[None, :] - lam[:, None] ** 2 * d1).max()),
            "k2": 0.5 * float(np.abs(2 * d1 * lam[:, None] - lam[:, None] ** 2 * mu[None, :]).max())}


def _abg(theory: str, k: dict[str, float], d1: float) -> tuple[float, float, float]:
    """c^2 = sigma (a - b / beta) / (g + b beta): (k1, k3, k2) in (4-20), (delta1, k2, k1) in (5-22)."""
    return (k["k1"], k["k3"], k["k2"]) if theory == "chapter4" else (d1, k["k2"], k["k1"])


def _c2_over_sigma(a: float, b: float, g: float, beta: float) -> float:
    if a <= 0 or beta <= b / a or g + b * beta <= 0:
        return 0.0
    return (a - b / beta) / (g + b * beta)


def best_beta(a: float, b: float, g: float) -> float:
    """The beta > b / a maximising (a - b/beta)/(g + b beta): root of a beta^2 - 2 b beta - g = 0."""
    return (b + math.sqrt(b * b + a * g)) / a


def design(s: Scenario) -> Design:
    """The full design table of `etswarm design` for a valid scenario."""
    lams = lambda_mins(s)
    delta_min = min(lams.values())
    theory = "chapter4" if len(s.leaders) == 1 else "chapter5"
    notes: list[str] = []
    if s.params.gains.P is not None:
        P, source = s.params.gains.P, "given"
    else:
        P, source = design_p(s.params.A, s.params.B, delta_min, s.params.gains.margin), "designed"
    K = matmul_fixed(np.ascontiguousarray(s.params.B.T), P)  # (not BLAS: its kernels round by CPU)
    M = 2.0 * P @ s.params.B @ s.params.B.T @ P
    n = s.params.A.shape[0]
    hs = list(follower_matrices(s).values())
    if theory == "chapter5" and len(hs) > 1:
        notes.append("chapter 5 analyses a fixed topology; constants are taken over the first graph only")
        hs = hs[:1]

    from scipy.optimize import minimize_scalar  # only the orchestrator designs; keep processes' start-up light

    def c2(d1: float, beta: float | None) -> tuple[float, float, dict[str, float]]:
        k = _constants(theory, hs, M, n, d1)
        a, b, g = _abg(theory, k, d1)
        if a <= 0:
            return 0.0, float("nan"), k
        chosen = beta if beta is not None else best_beta(a, b, g)
        return _c2_over_sigma(a, b, g, chosen), chosen, k

    upper = DELTA1_FRACTION * delta_min
    if s.params.trigger.estimate.delta1 is not None:
        d1 = s.params.trigger.estimate.delta1
        if not 0 < d1 < delta_min:
            notes.append(f"trigger.delta1 = {d1} is outside (0, delta_min = {delta_min:.6g})")
    else:
        res = minimize_scalar(lambda d: -c2(d, s.params.trigger.estimate.beta)[0], bounds=(1e-6 * delta_min, upper),
                              method="bounded", options={"xatol": 1e-10 * delta_min})
        d1 = float(res.x) if -res.fun >= c2(upper, s.params.trigger.estimate.beta)[0] else upper
    value, beta, k = c2(d1, s.params.trigger.estimate.beta)
    feasible = value > 0 and 0 < d1 < delta_min and all(v > 0 for v in k.values())
    if s.params.trigger.estimate.beta is not None and value <= 0:
        a, b, _ = _abg(theory, k, d1)
        notes.append(f"trigger.beta = {s.params.trigger.estimate.beta} does not satisfy beta > {b / a if a > 0 else float('inf'):.6g} ((4-21)/(5-23))")
    sigmas = {i: s.params.trigger.estimate.sigma.get(i, DEFAULT_SIGMA) for i in s.followers}
    c_cert = {i: significant(math.sqrt(sigmas[i] * value)) if value > 0 else 0.0 for i in s.followers}
    c_bar = _c_bar(theory, s.params.A, s.params.B, K, hs)
    count = len(s.followers)
    tau = {i: math.log(c / count + 1.0) / c_bar for i, c in c_cert.items()}
    return Design(theory, lams, delta_min, P, source,
                  [float(v) for v in np.linalg.eigvalsh(riccati_residual(P, s.params.A, s.params.B, delta_min))], K, d1, k,
                  float(beta), c_bar, c_cert, tau, feasible, notes)


def _c_bar(theory: str, A: np.ndarray, B: np.ndarray, K: np.ndarray, hs: list[np.ndarray]) -> float:
    """max(c_bar_0, c_bar_1) of (4-30)/(4-31)/(4-68)/(4-69), or (5-37)/(5-38).

    With H = U diag(lambda) U^T, (U (x) I) turns I (x) A + H (x) BK into blockdiag(A + lambda_i BK), an
    orthogonal change of basis, so S_max is the largest S_max of the n x n blocks; likewise
    S_max(H (x) BK) = lambda_max(H) S_max(BK) and S_max(I (x) X) = S_max(X)."""
    BK = B @ K
    c1 = max(max(smax(A + lam * BK) for lam in symmetric_eigenvalues(h)) + float(np.abs(symmetric_eigenvalues(h)).max()) * smax(BK)
             + smax(A) for h in hs)
    c0 = smax(A) if theory == "chapter4" else smax(BK)
    return max(c0, c1)
