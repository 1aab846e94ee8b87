"""The arithmetic every role and model shares, written so that it gives the same bits wherever it runs:
zero-order-hold discretisation, and products and norms of the rows of a matrix in a fixed order (the
plant, an agent bank and the event clock's replica of one agent must agree bit for bit). Pure.

Whether a linear scenario's sampled loop is stable is the consensus model's (models/consensus/sampled_loop.py).
"""
from __future__ import annotations

import numpy as np


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: Ad = expm(A dt), Bd = int_0^dt expm(A s) ds B, both blocks
    of expm([[A, B], [0, 0]] dt) (what scipy.signal.cont2discrete(method="zoh") computes; tests/test_plant.py)."""
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = expm_fixed(block * dt)
    return phi[:n, :n].copy(), phi[:n, n:].copy()


TAYLOR_TERMS = 30  # at most; the series of a matrix scaled to norm <= 1/2 is below double precision well before


def matmul_fixed(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """X Y with every entry summed over k in ascending order, elementwise, without BLAS (whose kernels,
    chosen by the CPU, round differently: an AVX-512 and an AVX2 machine gave Bd one ulp apart): every
    row of X times Y^T, which is apply_rows' arithmetic."""
    return apply_rows(X, np.ascontiguousarray(Y.T))


def expm_fixed(M: np.ndarray) -> np.ndarray:
    """expm(M) by scaling and squaring of its Taylor series, every product by matmul_fixed: the same bits
    on every machine, so that a run's discretised matrices (and with them its broadcast counts and
    baselines) do not depend on the CPU it runs on; scipy.linalg.expm's agree to a few ulps (tests/test_plant.py).
    M is scaled by 2^-s to an infinity norm of at most 1/2 (exact: a power of two), its series summed until a
    term no longer changes the sum, then squared s times."""
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or not np.isfinite(M).all():
        raise ValueError(f"expm_fixed: a square matrix of finite numbers, not shape {M.shape}")
    norm = max((sum(abs(float(v)) for v in row) for row in M.tolist()), default=0.0)
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M * (0.5 ** s)
    E = np.eye(len(M))
    term = np.eye(len(M))
    for k in range(1, TAYLOR_TERMS + 1):
        term = matmul_fixed(term, X) / k
        before = E
        E = E + term
        if np.array_equal(E, before):
            break
    for _ in range(s):
        E = matmul_fixed(E, E)
    return E


SMALL_PRODUCT = 64  # entries of M up to which one row's product is computed on Python floats
FEW_ROWS = 32  # rows up to which one broadcast multiply (fewer numpy calls) beats a multiply per column
MANY_ROWS = 256  # rows per output from which 1-D products on contiguous columns beat strided 2-D ones (3x at 3072 x 2)


def apply_rows(X: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Every row x of X times M (M x, for x a row of X): written out column by column, multiplies and
    adds in a fixed order with no fused multiply-add, so that a row's result does not depend on the
    other rows, on how many there are, or on the machine's BLAS. The plant (plant/linear.py) and the
    agents (models/consensus/bank.py) step with it, so a host's replica of one agent computes the plant's bits.

    One row times a small matrix (a bank of one, as the event clock runs it) is the same products and
    sums in the same order on Python floats (IEEE binary64, no fused multiply-add either): the same
    bits, in a third of the time numpy's calls on 1 x n arrays take. A few rows take every product in one
    broadcast multiply and then the same sums in the same order, and many rows are computed an output
    column at a time on contiguous copies of the input columns: the same bits again, in fewer calls or
    on faster memory."""
    xs, ms = X.shape, M.shape
    if len(xs) != 2 or len(ms) != 2 or xs[1] != ms[1]:  # (broadcasting would silently compute something else)
        raise ValueError(f"apply_rows: rows of length {M.shape[-1]} expected, found an array of shape {X.shape}")
    rows, width = xs
    if rows == 1 and M.size <= SMALL_PRODUCT and width >= 1:
        x = X[0].tolist()
        out_row = []
        for row in M.tolist():
            acc = x[0] * row[0]
            for j in range(1, len(x)):
                acc = acc + x[j] * row[j]
            out_row.append(acc)
        return np.array([out_row], dtype=float).reshape(1, M.shape[0])
    if rows <= FEW_ROWS:  # every product in one call, then summed over j in ascending order
        products = X[:, :, None] * M.T  # products[r, j, i] = x_rj m_ij
        if width == 1:
            return products[:, 0]
        out = products[:, 0] + products[:, 1]
        for j in range(2, width):
            np.add(out, products[:, j], out=out)
        return out
    if rows >= MANY_ROWS * ms[0]:  # one output column at a time, on contiguous input columns
        columns = X.T.copy()
        out = np.empty((X.shape[0], M.shape[0]))
        for i in range(M.shape[0]):
            acc = columns[0] * M[i, 0]
            for j in range(1, M.shape[1]):
                acc += columns[j] * M[i, j]
            out[:, i] = acc
        return out
    out = X[:, 0:1] * M[:, 0]
    if M.shape[1] > 1:
        term = np.empty_like(out)  # (in place: the same operations, hence the same bits, as out = out + X_j M_j)
        for j in range(1, M.shape[1]):
            np.multiply(X[:, j:j + 1], M[:, j], out=term)
            np.add(out, term, out=out)
    return out


def row_dots(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """The dot product of every row of X with the same row of Y, the products summed in column order (as apply_rows)."""
    products = X * Y
    total: np.ndarray = products[:, 0]
    if X.shape[1] > 1:
        total = total + products[:, 1]
        for j in range(2, X.shape[1]):
            np.add(total, products[:, j], out=total)
    return total


def row_squares(X: np.ndarray) -> np.ndarray:
    """The squared Euclidean norm of every row, its squares summed in column order (as apply_rows)."""
    return row_dots(X, X)


def row_norms(X: np.ndarray) -> np.ndarray:
    """The Euclidean norm of every row, its squares summed in column order (as apply_rows)."""
    out: np.ndarray = np.sqrt(row_squares(X))
    return out
