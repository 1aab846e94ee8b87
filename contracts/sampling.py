"""The arithmetic every role and model shares, written so that it gives the same bits wherever it runs:
zero-order-hold discretisation, and products and norms of the rows of a matrix in a fixed order (the
plant, an agent bank and the event clock's replica of one agent must agree bit for bit). Pure.

Whether a linear scenario's sampled loop is stable is the consensus model's (models/consensus/sampled_loop.py).
"""
from __future__ import annotations

import numpy as np


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: Ad = expm(A dt), Bd = int_0^dt expm(A s) ds B."""
    from scipy.linalg import expm  # scipy.signal.cont2discrete gives the same (tests/test_plant.py) at 0.66 s of import

    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = expm(block * dt)
    return phi[:n, :n].copy(), phi[:n, n:].copy()


def apply_rows(X: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Every row x of X times M (M x, for x a row of X): written out column by column, multiplies and
    adds in a fixed order with no fused multiply-add, so that a row's result does not depend on the
    other rows, on how many there are, or on the machine's BLAS. The plant (plant/linear.py) and the
    agents (models/consensus/bank.py) step with it, so a host's replica of one agent computes the plant's bits."""
    out = X[:, 0:1] * M[:, 0]
    if M.shape[1] > 1:
        term = np.empty_like(out)  # (in place: the same operations, hence the same bits, as out = out + X_j M_j)
        for j in range(1, M.shape[1]):
            np.multiply(X[:, j:j + 1], M[:, j], out=term)
            np.add(out, term, out=out)
    return out


def row_squares(X: np.ndarray) -> np.ndarray:
    """The squared Euclidean norm of every row, its squares summed in column order (as apply_rows)."""
    total: np.ndarray = X[:, 0] * X[:, 0]
    for j in range(1, X.shape[1]):
        total = total + X[:, j] * X[:, j]
    return total


def row_norms(X: np.ndarray) -> np.ndarray:
    """The Euclidean norm of every row, its squares summed in column order (as apply_rows)."""
    out: np.ndarray = np.sqrt(row_squares(X))
    return out
