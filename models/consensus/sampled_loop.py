"""The sampled closed loop: zero-order-hold discretisation, and whether a scenario's loop is stable at
its dt even when every follower broadcasts at every sample (docs/semantics.md). Pure.

Under continuous broadcast every estimate is the true state at each sample, so with e the stacked
errors to the leader (chapter 4) or to the containment target (chapter 5) and H = L + D (or L_F),
u = K z gives e(k+1) = (I (x) Ad - H (x) Bd K) e(k). H is symmetric, H = U diag(lambda) U^T, so the
spectral radius is the largest of rho(Ad - lambda Bd K) over the eigenvalues lambda of every graph's H.
Event triggering only adds the estimate errors to this loop: if it is unstable here, no trigger helps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from etswarm.contracts.sampling import zoh


@dataclass(frozen=True)
class SampledLoop:
    radius: float  # spectral radius of the sampled closed loop under continuous broadcast
    graph: str  # the graph where it is largest
    eigenvalue: float  # the eigenvalue lambda of that graph's H where it is largest

    @property
    def stable(self) -> bool:
        return self.radius < 1.0


_EIGENVALUES: dict[bytes, np.ndarray] = {}  # the last few graphs' eigenvalues, by their matrix
_SAME: list[tuple[np.ndarray, np.ndarray]] = []  # (read-only matrix, its eigenvalues), found by identity


def symmetric_eigenvalues(h: np.ndarray) -> np.ndarray:
    """The eigenvalues of a symmetric matrix (a graph's H, L_F or L), ascending, computed once per
    matrix: the design and the checks ask for those of every graph many times (stable_dt halves dt 30
    times), and at N = 1024 each costs a tenth of a second."""
    import hashlib

    for held, known in _SAME:  # the very matrix asked for before (a graph's follower_matrix is made once, read-only)
        if held is h:
            return known
    h = np.ascontiguousarray(h, dtype=float)
    key = hashlib.blake2b(h.tobytes(), digest_size=16).digest() + repr(h.shape).encode()
    lam = _EIGENVALUES.get(key)
    if lam is None:
        if len(_EIGENVALUES) >= 16:
            _EIGENVALUES.pop(next(iter(_EIGENVALUES)))
        lam = _EIGENVALUES[key] = np.linalg.eigvalsh(h)
        lam.flags.writeable = False
    if not h.flags.writeable:  # nobody can change it under the cache
        _SAME.append((h, lam))
        del _SAME[:-16]
    return lam


def sampled_loop(A: np.ndarray, B: np.ndarray, K: np.ndarray, dt: float, hs: dict[str, np.ndarray]) -> SampledLoop:
    Ad, Bd = zoh(A, B, dt)
    BK = Bd @ K
    worst = SampledLoop(-1.0, "", 0.0)
    for name, h in hs.items():
        for lam in symmetric_eigenvalues(h):
            rho = float(np.abs(np.linalg.eigvals(Ad - lam * BK)).max())
            if rho > worst.radius:
                worst = SampledLoop(rho, name, float(lam))
    return worst


def stable_dt(A: np.ndarray, B: np.ndarray, K: np.ndarray, dt: float, hs: dict[str, np.ndarray]) -> float | None:
    """The largest dt / 2^j (j <= 30) at which the sampled loop is stable; None when none is."""
    for j in range(1, 31):
        if sampled_loop(A, B, K, dt / 2**j, hs).stable:
            return dt / 2**j
    return None
